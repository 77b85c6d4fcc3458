"""The user's own hand: its shape (segment lengths, MP/CM positions, DIP/PIP ratios) and how to measure it.

:class:`HandShape` is the geometry the model is built from (:mod:`~handpin.shape.hand`);
:func:`~handpin.shape.fit.fit_shape` measures it from 3-D keypoints and
:func:`~handpin.shape.calibrate.calibrate_shape` from a range of motion seen through the six
markers (:mod:`~handpin.shape.protocol`). The reasoning is in ``docs/shape.md``.
"""

from handpin.shape.hand import DIGITS, DigitShape, HandShape

__all__ = ["DIGITS", "DigitShape", "HandShape"]
