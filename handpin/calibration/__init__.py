"""Subject calibration: measuring a hand's shape, and the guided protocol of ``calibrate.py hand``.

- :mod:`~handpin.calibration.protocol`: the protocol's phases, their held joints and timing;
- :mod:`~handpin.calibration.keypoint_fit`: ``fit_shape``, the shape from 3-D keypoints;
- :mod:`~handpin.calibration.shape_fit`: ``calibrate_shape``, shape, registration and poses from a
  range of motion of the six markers (with the private ``_chain`` and ``_solver``);
- :mod:`~handpin.calibration.session`: the protocol run through a source and a ``Tracker``, its
  prompts, and whether its frames can be fitted.

The reasoning is in ``docs/shape.md``.
"""
