"""Priors on the joint angles that resolve what six markers cannot.

Six points do not pin down 27 angles: each finger has four joints and one
marker, the thumb six and one, and a wrist pitch moves the fingertips much as a
common MP flexion does. The paper (Fujiki et al. 2004) relies on the joint
limits and the warm start alone. These priors add what is known about hands;
both solvers (:mod:`handpin.ik.ccd`, :mod:`handpin.ik.dls`) minimise the same objective

    E(q) = sum_k w_k |p_k(q) - g_k|^2                          data    [m^2]
         + rest_weight^2   sum_j s_j (q_j - rest_j)^2          rest    [m^2]
         + smooth_weight^2 sum_j (q_j - q_prev_j)^2            smooth  [m^2]
         + coupling_weight^2 sum_f (dip_f - ratio * pip_f)^2   coupling [m^2]

within the joint limits. Each weight is in metres per radian: a deviation of
1 rad costs as much as that many metres of marker error, so ``rest_weight =
0.005`` trades 1 rad of departure from rest against 5 mm at a marker.

Sources:
    * DIP-PIP coupling, DIP ~ 2/3 PIP: Rijpkema & Girard, "Computer animation of
      knowledge-based human grasping", SIGGRAPH 1991; a soft prior, since
      Roda-Sales et al. (2022) measure 6-14 deg deviations in daily tasks.
    * Rest pose: a relaxed, lightly flexed hand (MP and PIP flexed 20-25 deg,
      DIP 2/3 of PIP, thumb resting beside the index) -- rounded typical values,
      not a measurement; the weight is small so it only breaks ties. The arm
      joints get no rest pull (s_j = 0): where the forearm lies is the data's.
    * Temporal smoothness: a pull toward the previous frame's solution, the
      discrete form of a penalty on joint velocity (a constant-position motion
      model); it keeps the unobservable part of the pose from wandering.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass

import numpy as np

from handpin.checks import is_nonnegative
from handpin.exceptions import InputError
from handpin.model import ELBOW_JOINTS, FINGERS, JOINT_LIMITS_DEG

DIP_PIP_RATIO = 2.0 / 3.0  # Rijpkema & Girard 1991

# Relaxed rest pose [deg]; joints not listed rest at 0.
REST_POSE_DEG = {
    **{f"{f}_mp_pitch": -20.0 for f in FINGERS},
    **{f"{f}_pip": -25.0 for f in FINGERS},
    **{f"{f}_dip": -25.0 * DIP_PIP_RATIO for f in FINGERS},
    "thumb_cm_yaw": -5.0, "thumb_cm_pitch": 15.0, "thumb_mp_pitch": -10.0, "thumb_ip": -10.0,
}
REST_FREE_JOINTS = ELBOW_JOINTS  # no rest pull on the arm


def _weight(name, value):
    if not is_nonnegative(value):
        raise InputError(f"{name} must be a finite weight >= 0 in metres per radian, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class Priors:
    """Which priors to use and how strongly (weights in metres per radian; 0 = off).

    Attributes:
        dip_pip_ratio: DIP / PIP of the coupling, or None for no coupling.
        coupling_weight: [m/rad] soft strength of the coupling.
        rest_weight: [m/rad] pull toward ``rest_pose_deg`` (default :data:`REST_POSE_DEG`).
        smooth_weight: [m/rad] pull toward the previous frame's q (``q_prev``).
        rest_pose_deg: joint name -> rest angle [deg] overriding :data:`REST_POSE_DEG`.
    """

    dip_pip_ratio: float | None = DIP_PIP_RATIO
    coupling_weight: float = 0.02
    rest_weight: float = 0.005
    smooth_weight: float = 0.02
    rest_pose_deg: tuple[tuple[str, float], ...] | None = None

    def __post_init__(self):
        if self.dip_pip_ratio is not None and (
                not isinstance(self.dip_pip_ratio, (int, float)) or not 0 <= self.dip_pip_ratio <= 1.5):
            raise InputError(f"dip_pip_ratio must be None or a ratio in [0, 1.5], got {self.dip_pip_ratio!r}")
        for name in ("coupling_weight", "rest_weight", "smooth_weight"):
            _weight(name, getattr(self, name))
        if self.rest_pose_deg is not None:
            pose = dict(self.rest_pose_deg) if not isinstance(self.rest_pose_deg, dict) else self.rest_pose_deg
            unknown = sorted(set(pose) - set(JOINT_LIMITS_DEG))
            if unknown:
                raise InputError(f"rest_pose_deg names unknown joints {unknown}; joints are {', '.join(JOINT_LIMITS_DEG)}")
            object.__setattr__(self, "rest_pose_deg", tuple(sorted((k, float(v)) for k, v in pose.items())))

    @classmethod
    def none(cls) -> "Priors":
        """No priors: the paper's plain objective (limits and warm start only)."""
        return cls(dip_pip_ratio=None, coupling_weight=0.0, rest_weight=0.0, smooth_weight=0.0)

    @property
    def coupled(self) -> bool:
        """Whether DIP and PIP are coupled (CCD then also moves them together as one coordinate)."""
        return self.dip_pip_ratio is not None


def rest_pose(hand, priors: Priors) -> np.ndarray:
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
    ratio, lam_coupling [m^2/rad^2]: the coupling term lam_coupling (dip - ratio pip)^2.
    """

    lam: np.ndarray
    center: np.ndarray
    pairs: tuple[tuple[int, int], ...]
    ratio: float
    lam_coupling: float

    def cost(self, q) -> float:
        """The prior part of E at ``q`` [m^2], up to a constant."""
        q = np.asarray(q, dtype=float)
        c = float(np.dot(self.lam, (q - self.center) ** 2))
        for pip, dip in self.pairs:
            c += self.lam_coupling * (q[dip] - self.ratio * q[pip]) ** 2
        return c


_STATIC: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _static(hand, priors):
    """Per (hand, priors): lam_rest (27,), lam_rest * rest (27,), the coupled (pip, dip) pairs."""
    per_hand = _STATIC.setdefault(hand, {})
    if priors not in per_hand:
        lam_rest = np.full(hand.nq, priors.rest_weight ** 2)
        lam_rest[hand.joint_indices(REST_FREE_JOINTS)] = 0.0
        pairs = ()
        if priors.coupled:
            pairs = tuple((hand.q_index[f"{f}_pip"], hand.q_index[f"{f}_dip"]) for f in FINGERS)
        per_hand[priors] = (lam_rest, lam_rest * rest_pose(hand, priors), pairs)
    return per_hand[priors]


def prior_terms(hand, priors: Priors, q_prev=None) -> PriorTerms:
    """Combine rest and smoothness into one quadratic per joint (``q_prev`` None: no smoothness)."""
    lam_rest, lam_rest_rest, pairs = _static(hand, priors)
    if q_prev is None or priors.smooth_weight == 0:
        lam, weighted = lam_rest, lam_rest_rest
    else:
        lam_smooth = priors.smooth_weight ** 2
        lam = lam_rest + lam_smooth
        weighted = lam_rest_rest + lam_smooth * np.asarray(q_prev, dtype=float)
    center = np.divide(weighted, lam, out=np.zeros(hand.nq), where=lam > 0)
    return PriorTerms(lam, center, pairs, float(priors.dip_pip_ratio or 0.0),
                      priors.coupling_weight ** 2 if pairs else 0.0)
