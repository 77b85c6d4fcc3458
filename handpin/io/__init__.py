"""Input and output: frame sources, recordings, pose records and their sinks, rig files."""
