"""Priors on the joint angles that resolve what six markers cannot pin down.

Both solvers (:mod:`handpin.ik.ccd`, :mod:`handpin.ik.dls`) minimise the weighted
squared target error plus these quadratic terms -- a pull toward a relaxed rest
pose, toward the previous frame's q, and DIP toward a fixed ratio of PIP -- within
the joint limits; the paper (Fujiki et al. 2004) relies on the limits and the warm
start alone. The DIP/PIP ratio is each finger's own, from the hand's shape
(``hand.shape``, fitted by :func:`handpin.calibrate_shape`), unless the priors
give one for all. The objective and the sources: ``docs/ik.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from handpin.checks import is_nonnegative
from handpin.exceptions import InputError
from handpin.model import ELBOW_JOINTS, FINGERS, JOINT_LIMITS_DEG

if TYPE_CHECKING:
    from handpin.model import HandModel
    from handpin.types import ArrayLike, FloatArray

    _Static = tuple[FloatArray, FloatArray, tuple[tuple[int, int], ...], tuple[float, ...]]

# DIP ~ 2/3 PIP: Rijpkema & Girard, "Computer animation of knowledge-based human grasping",
# SIGGRAPH 1991. A soft prior by default: Roda-Sales et al. (2022) measure 6-14 deg
# deviations from it in daily tasks. The default of every finger of HandShape.default.
DIP_PIP_RATIO = 2.0 / 3.0
FROM_SHAPE = "shape"  # Priors.dip_pip_ratio: each finger's ratio from hand.shape

# Relaxed rest pose [deg]: a lightly flexed hand, thumb beside the index; rounded typical
# values, not a measurement (the rest weight is small, it only breaks ties). Joints not
# listed rest at 0.
REST_POSE_DEG = {
    **{f"{f}_mp_pitch": -20.0 for f in FINGERS},
    **{f"{f}_pip": -25.0 for f in FINGERS},
    **{f"{f}_dip": -25.0 * DIP_PIP_RATIO for f in FINGERS},
    "thumb_cm_yaw": -5.0,
    "thumb_cm_pitch": 15.0,
    "thumb_mp_pitch": -10.0,
    "thumb_ip": -10.0,
}
REST_FREE_JOINTS = ELBOW_JOINTS  # no rest pull on the arm


def _weight(name: str, value: float) -> float:
    """``value`` as a weight [m/rad], or an InputError naming ``name``."""
    if not is_nonnegative(value):
        raise InputError(f"{name} must be a finite weight >= 0 in metres per radian, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class Priors:
    """Which priors to use and how strongly (weights in metres per radian; 0 = off).

    A weight in metres per radian prices a deviation of 1 rad like that many metres of
    marker error: ``rest_weight = 0.005`` trades 1 rad of departure from rest against
    5 mm at a marker.

    Attributes:
        dip_pip_ratio: DIP / PIP of the coupling: ``"shape"`` (default) each finger's own
            ratio from ``hand.shape``; a number for every finger; None for no coupling.
        coupling_weight: [m/rad] soft strength of the coupling.
        rest_weight: [m/rad] pull toward ``rest_pose_deg`` (default :data:`REST_POSE_DEG`).
        smooth_weight: [m/rad] pull toward the previous frame's q (``q_prev``).
        rest_pose_deg: joint name -> rest angle [deg] overriding :data:`REST_POSE_DEG`
            (a dict or pairs; stored as sorted pairs).
    """

    dip_pip_ratio: float | str | None = FROM_SHAPE
    coupling_weight: float = 0.02
    rest_weight: float = 0.005
    smooth_weight: float = 0.02
    rest_pose_deg: tuple[tuple[str, float], ...] | None = None

    def __post_init__(self) -> None:
        ratio = self.dip_pip_ratio
        if (
            ratio is not None
            and ratio != FROM_SHAPE
            and (not isinstance(ratio, (int, float)) or isinstance(ratio, bool) or not 0 <= ratio <= 1.5)
        ):
            raise InputError(f"dip_pip_ratio must be None, {FROM_SHAPE!r} or a ratio in [0, 1.5], got {ratio!r}")
        for name in ("coupling_weight", "rest_weight", "smooth_weight"):
            _weight(name, getattr(self, name))
        if self.rest_pose_deg is not None:
            pose = dict(self.rest_pose_deg) if not isinstance(self.rest_pose_deg, dict) else self.rest_pose_deg
            unknown = sorted(set(pose) - set(JOINT_LIMITS_DEG))
            if unknown:
                raise InputError(
                    f"rest_pose_deg names unknown joints {unknown}; joints are {', '.join(JOINT_LIMITS_DEG)}"
                )
            object.__setattr__(self, "rest_pose_deg", tuple(sorted((k, float(v)) for k, v in pose.items())))

    @classmethod
    def none(cls) -> Priors:
        """No priors: the paper's plain objective (limits and warm start only)."""
        return cls(dip_pip_ratio=None, coupling_weight=0.0, rest_weight=0.0, smooth_weight=0.0)

    @property
    def coupled(self) -> bool:
        """Whether DIP and PIP are coupled (CCD then also moves them together as one coordinate)."""
        return self.dip_pip_ratio is not None


def rest_pose(hand: HandModel, priors: Priors) -> FloatArray:
    """(27,) rest pose [rad] in q order, clipped into the limits."""
    pose = dict(REST_POSE_DEG)
    if priors.rest_pose_deg is not None:
        pose.update(dict(priors.rest_pose_deg))
    q = np.zeros(hand.nq)
    for name, deg in pose.items():
        q[hand.q_index[name]] = math.radians(deg)
    return hand.clip(q)


@dataclass(frozen=True)
class PriorTerms:
    """The priors of one solve as per-joint quadratics: sum_j lam_j (q_j - center_j)^2 + coupling.

    lam: (27,) [m^2/rad^2]; center: (27,) [rad]; pairs: ((pip index, dip index), ...) in q;
    ratio: per joint (27,) the DIP/PIP ratio of its finger at its PIP and DIP index (0
    elsewhere); lam_coupling [m^2/rad^2]: the coupling terms lam_coupling (dip - ratio pip)^2.
    """

    lam: FloatArray
    center: FloatArray
    pairs: tuple[tuple[int, int], ...]
    ratio: tuple[float, ...]
    lam_coupling: float

    def cost(self, q: ArrayLike) -> float:
        """The prior part of E at ``q`` [m^2], up to a constant."""
        q = np.asarray(q, dtype=float)
        c = float(np.dot(self.lam, (q - self.center) ** 2))
        for pip, dip in self.pairs:
            c += self.lam_coupling * (q[dip] - self.ratio[pip] * q[pip]) ** 2
        return c


def finger_ratios(hand: HandModel, priors: Priors) -> dict[str, float]:
    """Finger -> the DIP/PIP ratio of the coupling (empty without coupling)."""
    ratio = priors.dip_pip_ratio
    if ratio is None:
        return {}
    if ratio == FROM_SHAPE:
        return {f: float(hand.shape.digits[f].dip_pip_ratio) for f in FINGERS}
    return {f: float(ratio) for f in FINGERS}


def _static(hand: HandModel, priors: Priors) -> _Static:
    """Lam_rest (27,), lam_rest * rest (27,), the coupled (pip, dip) pairs and the per-joint ratio."""
    lam_rest = np.full(hand.nq, priors.rest_weight**2)
    lam_rest[hand.joint_indices(REST_FREE_JOINTS)] = 0.0
    pairs: tuple[tuple[int, int], ...] = ()
    ratio = [0.0] * hand.nq
    for f, k in finger_ratios(hand, priors).items():
        pip, dip = hand.q_index[f"{f}_pip"], hand.q_index[f"{f}_dip"]
        pairs += ((pip, dip),)
        ratio[pip] = ratio[dip] = k
    return lam_rest, lam_rest * rest_pose(hand, priors), pairs, tuple(ratio)


def prior_terms(hand: HandModel, priors: Priors, q_prev: ArrayLike | None = None) -> PriorTerms:
    """Combine rest and smoothness into one quadratic per joint (``q_prev`` None: no smoothness)."""
    lam_rest, lam_rest_rest, pairs, ratio = hand.memo(("ik.priors", priors), lambda: _static(hand, priors))
    if q_prev is None or priors.smooth_weight == 0:
        lam, weighted = lam_rest, lam_rest_rest
    else:
        lam_smooth = priors.smooth_weight**2
        lam = lam_rest + lam_smooth
        weighted = lam_rest_rest + lam_smooth * np.asarray(q_prev, dtype=float)
    center = np.divide(weighted, lam, out=np.zeros(hand.nq), where=lam > 0)
    return PriorTerms(lam, center, pairs, ratio, priors.coupling_weight**2 if pairs else 0.0)
