"""A person's hand shape from 21 3-D keypoints: :func:`fit_shape`.

:func:`fit_shape` reads the shape off 3-D keypoints in any frame (motion capture, a
markerless tracker, a hand scan): each frame's ``palm`` frame from the wrist and the
MP joints, the MP / CM positions in it and the segment lengths, robustly averaged
over the frames; each finger's DIP/PIP ratio from its flexed frames.
:func:`~handpin.calibration.shape_fit.calibrate_shape` fits it from a range of
motion with only the six markers, following
:data:`~handpin.calibration.protocol.PROTOCOL`. How to measure one's own hand
either way: ``docs/shape.md``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from handpin.exceptions import InputError
from handpin.model import DIGITS, FINGERS, KEYPOINT_NAMES, SIDES
from handpin.shape.hand import DigitShape, HandShape

if TYPE_CHECKING:
    from handpin.types import ArrayLike, FloatArray

_K = {name: i for i, name in enumerate(KEYPOINT_NAMES)}
# each digit's chain of keypoints, palm outward: base, then the end of each segment
CHAINS = {
    "thumb": ("thumb_cm", "thumb_mp", "thumb_ip", "thumb_tip"),
    **{f: (f"{f}_mp", f"{f}_pip", f"{f}_dip", f"{f}_tip") for f in FINGERS},
}
MIDDLE_FRACTION = 0.446 + 0.266 + 0.170 + 0.108  # wrist to middle tip / hand length, default proportions
PALM_RANGE = (0.02, 0.20)  # [m] plausible wrist to middle-MP distances
MIN_FLEXED = 10  # frames with the PIP flexed needed to fit a finger's DIP/PIP ratio
FLEXED = math.radians(25.0)  # a PIP flexed at least this much shows the ratio
RATIO_BOUNDS = (0.3, 1.0)


def _keypoints(keypoints: ArrayLike) -> FloatArray:
    """``keypoints`` as (F, 21, 3) floats with NaN rows for anything not finite; InputError if unusable."""
    try:
        arr = np.asarray(keypoints, dtype=float)
    except (TypeError, ValueError):
        raise InputError("keypoints must be an (F, 21, 3) array of positions in metres") from None
    if arr.ndim == 2 and arr.shape == (len(KEYPOINT_NAMES), 3):
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[1:] != (len(KEYPOINT_NAMES), 3) or len(arr) == 0:
        raise InputError(
            f"keypoints must have shape (F, {len(KEYPOINT_NAMES)}, 3) in KEYPOINT_NAMES order, got {arr.shape}"
        )
    return np.where(np.isfinite(arr).all(axis=2, keepdims=True), arr, np.nan)


def palm_frames(kp: FloatArray, side: str) -> tuple[FloatArray, FloatArray]:
    """Each frame's ``palm`` frame from its keypoints: (R (F, 3, 3) palm axes as columns, origin (F, 3)).

    x from the wrist toward the middle MP joint, z normal to x and the index-to-little
    MP direction (out of the back of the hand), y = z x x; NaN where a point is missing.
    """
    s = 1.0 if side == "right" else -1.0
    wrist = kp[:, _K["wrist"]]
    x = kp[:, _K["middle_mp"]] - wrist
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    across = kp[:, _K["index_mp"]] - kp[:, _K["little_mp"]]
    z = s * np.cross(x, across)
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=2), wrist


def _robust_center(points: FloatArray) -> FloatArray:
    """Per column, the median of the rows after dropping those far (> 4 robust sigmas) from a first median."""
    med = np.nanmedian(points, axis=0)
    dev = np.abs(points - med)
    mad = 1.4826 * np.nanmedian(dev, axis=0)
    keep = np.all((dev <= 4.0 * np.maximum(mad, 1e-5)) | np.isnan(points), axis=tuple(range(1, points.ndim)))
    return np.nanmedian(points[keep], axis=0) if keep.sum() >= 3 else med


def _flexion(a: FloatArray, b: FloatArray) -> FloatArray:
    """Angle [rad] between the segment vectors a and b (F, 3), per frame."""
    c = np.einsum("fi,fi->f", a, b) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
    return np.arccos(np.clip(c, -1.0, 1.0))


def _ratio(kp: FloatArray, finger: str, default: float) -> float:
    """DIP / PIP flexion of a finger, by least squares over the frames whose PIP is flexed."""
    mp, pip, dip, tip = (kp[:, _K[n]] for n in CHAINS[finger])
    with np.errstate(invalid="ignore"):
        a_pip = _flexion(pip - mp, dip - pip)
        a_dip = _flexion(dip - pip, tip - dip)
    ok = np.isfinite(a_pip) & np.isfinite(a_dip) & (a_pip > FLEXED)
    if ok.sum() < MIN_FLEXED:
        return default
    x, y = a_pip[ok], a_dip[ok]
    k = float(np.dot(x, y) / np.dot(x, x))
    residual = np.abs(y - k * x)
    inliers = residual <= 3.0 * 1.4826 * np.median(residual) + 1e-9  # drop outlier frames, refit
    if inliers.sum() >= MIN_FLEXED:
        x, y = x[inliers], y[inliers]
        k = float(np.dot(x, y) / np.dot(x, x))
    return float(np.clip(k, *RATIO_BOUNDS))


def _segment_lengths(kp: FloatArray, sigma: float) -> dict[str, tuple[float, ...]]:
    """Per digit, its three segments' lengths [m]: robust medians of the keypoint distances, the noise's bias out.

    ``sigma``: the keypoints' noise per coordinate [m].
    """
    lengths: dict[str, tuple[float, ...]] = {}
    for d in DIGITS:
        chain = [_K[n] for n in CHAINS[d]]
        out = []
        for a, b in zip(chain[:-1], chain[1:], strict=True):
            dist = np.linalg.norm(kp[:, b] - kp[:, a], axis=1)
            dist = dist[np.isfinite(dist)]
            if len(dist) == 0:
                raise InputError(f"keypoints: no frame shows both {KEYPOINT_NAMES[a]} and {KEYPOINT_NAMES[b]}")
            med = float(_robust_center(dist[:, None])[0])
            # |L e + n| with n ~ N(0, 2 sigma^2 I): the median is about L + 2 sigma^2 ln 2 / L
            out.append(max(med - 2.0 * sigma**2 * math.log(2.0) / med, 0.5 * med))
        lengths[d] = tuple(out)
    return lengths


def fit_shape(keypoints: ArrayLike, side: str = "right") -> HandShape:
    """A hand's shape from 3-D keypoints of the 21 ``KEYPOINT_NAMES``.

    Args:
        keypoints: (F, 21, 3) [m] in ``KEYPOINT_NAMES`` order, in any frame (each frame
            may be in its own); a row with NaN is a keypoint not seen. Frames that are
            wrong as a whole (a few) are outvoted: every value is a robust average.
        side: ``"right"`` or ``"left"``.

    Returns:
        The :class:`~handpin.shape.hand.HandShape`: segment lengths from the distances between
        consecutive keypoints (the noise's bias taken out), MP / CM positions in the
        ``palm`` frame, each finger's DIP/PIP ratio when it flexes enough (else the
        default), and the nominal hand length they imply (the forearm and the marker
        offset are the defaults for it).

    Raises:
        InputError: a wrong shape or side, no frame with the wrist and the MP joints, or
            positions that are not metres.
    """
    if side not in SIDES:
        raise InputError(f"side must be one of {SIDES}, got {side!r}")
    kp = _keypoints(keypoints)
    R, origin = palm_frames(kp, side)
    framed = np.isfinite(R).all(axis=(1, 2))
    if not framed.any():
        raise InputError(
            "keypoints: no frame shows the wrist and the index, middle and little MP joints (needed for the palm frame)"
        )
    palm = float(np.nanmedian(np.linalg.norm(kp[framed, _K["middle_mp"]] - origin[framed], axis=1)))
    lo, hi = PALM_RANGE
    if not lo <= palm <= hi:
        hint = " (millimetres? keypoints must be in metres)" if palm > hi else ""
        raise InputError(f"keypoints: the wrist is {palm:.4g} from the middle MP joint, expected {lo}-{hi} m{hint}")
    bases_kp = [_K[CHAINS[d][0]] for d in DIGITS]
    local = np.einsum("fji,fkj->fki", R[framed], kp[framed][:, bases_kp] - origin[framed, None])  # (F, 5, 3)
    bases = _robust_center(local)
    # noise per coordinate, from the scatter of the rigid palm points around their centres
    with np.errstate(invalid="ignore"):
        sigma = float(np.nanmedian(1.4826 * np.nanmedian(np.abs(local - bases), axis=0)))
    sigma = sigma if math.isfinite(sigma) else 0.0
    lengths = _segment_lengths(kp, sigma)
    middle = float(bases[DIGITS.index("middle")][0]) + sum(lengths["middle"])
    hand_length = float(np.clip(middle / MIDDLE_FRACTION, 0.05, 0.40))
    default = HandShape.default(hand_length, side)
    digits = {}
    for i, d in enumerate(DIGITS):
        ratio = _ratio(kp, d, default.digits[d].dip_pip_ratio) if d in FINGERS else default.digits[d].dip_pip_ratio
        digits[d] = DigitShape(tuple(float(v) for v in bases[i]), lengths[d], ratio)  # type: ignore[arg-type]
    return default.replace(digits=digits)
