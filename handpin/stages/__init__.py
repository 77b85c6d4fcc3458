"""The tracker's stages: each owns its own per-frame state; :class:`~handpin.tracker.Tracker` owns their order."""
