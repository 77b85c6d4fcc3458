"""The user's own hand: its shape (segment lengths, MP/CM positions, DIP/PIP ratios), below the model.

:class:`~handpin.shape.hand.HandShape` is the geometry the model is built from
(:mod:`~handpin.shape.hand`); measuring it from keypoints or from a range of
motion of the six markers is :mod:`handpin.calibration`'s. The reasoning is in
``docs/shape.md``.
"""
