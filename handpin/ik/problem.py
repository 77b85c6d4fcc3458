"""What both IK solvers share: the inputs checked at the door, and the result.

:func:`prepare` turns the user's ``targets`` / ``frames`` / ``q0`` / ``q_prev``
into an :class:`IKProblem` (or raises an :class:`~handpin.exceptions.InputError`
naming the expected shape or the valid frames); :func:`finish` measures the
returned q by Pinocchio forward kinematics into an :class:`IKResult`.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from handpin.exceptions import InputError

if TYPE_CHECKING:
    from handpin.model import HandModel
    from handpin.types import ArrayLike, BoolArray, FloatArray


@dataclass(frozen=True)
class IKResult:
    """One IK solve.

    Attributes:
        q: (27,) joint angles [rad], always within the limits.
        marker_error: (K,) distance from each target to its frame at ``q`` [m],
            by Pinocchio FK; NaN where the target was missing.
        iterations: sweeps (CCD) or Levenberg-Marquardt iterations (DLS) run.
        converged: every seen target within the solver's ``tol``.
        wall_time: seconds spent in the solver, checks and final FK included.
        frames: the K frame (or keypoint) names the rows of ``targets`` aimed at.
        targets: (K, 3) [m] the targets ``marker_error`` is measured to (NaN rows: missing); a
            row that aimed at a ray (:func:`~handpin.ik.ccd.solve_ccd`'s ``rays``) holds the ray's
            point it ended at. None from a result built without them.
    """

    q: FloatArray
    marker_error: FloatArray
    iterations: int
    converged: bool
    wall_time: float
    frames: tuple[str, ...] = field(default=())
    targets: FloatArray | None = None

    @property
    def max_error(self) -> float:
        """Largest error over the seen targets [m] (NaN if none was seen)."""
        seen = self.marker_error[np.isfinite(self.marker_error)]
        return float(seen.max()) if seen.size else float("nan")


@dataclass(frozen=True)
class IKProblem:
    """Validated inputs: K targets, which are seen, their frame ids, the start and previous q."""

    targets: FloatArray  # (K, 3) [m], model frame; rows not seen are NaN
    seen: BoolArray  # (K,)
    frame_ids: tuple[int, ...]
    frame_names: tuple[str, ...]
    q0: FloatArray  # (27,) [rad] within the limits
    q_prev: FloatArray | None  # (27,) [rad] or None
    weights: FloatArray  # (K,) >= 0
    t_start: float


def _clip(hand: HandModel, q: FloatArray) -> FloatArray:
    """``q`` into the limits (np.clip is several times slower on 27 numbers)."""
    return np.minimum(np.maximum(q, hand.lower), hand.upper)


def _marker_frames(hand: HandModel) -> tuple[tuple[int, ...], tuple[str, ...]]:
    """The default frames: the ids and names of the six ``<marker>_marker`` frames."""
    return tuple(int(i) for i in hand.marker_frame_ids), tuple(f"{m}_marker" for m in hand.marker_names)


def _frames(hand: HandModel, frames: Sequence[str] | None) -> tuple[Sequence[int], tuple[str, ...]]:
    """Frame ids and names of ``frames`` (None: the markers), or an InputError."""
    if frames is None:
        return hand.memo("ik.marker_frames", lambda: _marker_frames(hand))
    if isinstance(frames, str):
        raise InputError(f"frames must be a sequence of keypoint or frame names, got the string {frames!r}")
    names = tuple(frames)
    if not names:
        raise InputError("frames must name at least one keypoint or frame")
    return hand.frame_ids(names).tolist(), names


def _q(hand: HandModel, q: ArrayLike, what: str) -> FloatArray:
    """``q`` checked and clipped into the limits; an error names the argument ``what``."""
    try:
        return _clip(hand, hand.check_q(q))
    except InputError as exc:
        raise InputError(f"{what}: {exc}") from None


def prepare(
    hand: HandModel,
    targets: ArrayLike,
    q0: ArrayLike | None = None,
    frames: Sequence[str] | None = None,
    q_prev: ArrayLike | None = None,
    weights: ArrayLike | None = None,
) -> IKProblem:
    """Check and normalise one solve's inputs.

    ``targets`` (K, 3) [m] in the model frame; a row with a NaN (or inf) is a
    target not seen this frame. ``frames``: K keypoint or frame names (default
    the six ``<marker>_marker`` frames). ``q0``: start (default q = 0), clipped
    into the limits. ``weights``: (K,) per-target weights >= 0 (default 1).
    """
    t_start = time.perf_counter()
    ids, names = _frames(hand, frames)
    k = len(ids)
    arr = np.asarray(targets, dtype=float) if not isinstance(targets, np.ndarray) else targets.astype(float, copy=True)
    if arr.shape != (k, 3):
        raise InputError(
            f"targets must have shape (K, 3) = ({k}, 3), one row [m] per frame ({', '.join(names)}), got {arr.shape}"
        )
    seen = np.all(np.isfinite(arr), axis=1)
    arr[~seen] = np.nan
    q0_in = q0
    q0 = hand.neutral() if q0 is None else _q(hand, q0, "q0")
    q_prev = None if q_prev is None else q0 if q_prev is q0_in else _q(hand, q_prev, "q_prev")
    if weights is None:
        w = np.ones(k)
    else:
        w = np.asarray(weights, dtype=float)
        if w.shape != (k,) or not np.all(np.isfinite(w)) or np.any(w < 0):
            raise InputError(f"weights must be ({k},) finite values >= 0, one per target, got shape {w.shape}")
    return IKProblem(arr, seen, tuple(int(i) for i in ids), names, q0, q_prev, w, t_start)


def errors_at(hand: HandModel, problem: IKProblem, q: FloatArray) -> FloatArray:
    """(K,) distances [m] from the targets to their frames at ``q`` by Pinocchio FK (NaN if not seen)."""
    pin.framesForwardKinematics(hand.model, hand.data, q)
    oMf = hand.data.oMf
    pos = np.array([oMf[i].translation for i in problem.frame_ids])
    return np.linalg.norm(pos - problem.targets, axis=1)


def finish(hand: HandModel, problem: IKProblem, q: ArrayLike, iterations: int, tol: float) -> IKResult:
    """The result at ``q`` (clipped into the limits), errors recomputed by Pinocchio FK."""
    q = _clip(hand, np.asarray(q, dtype=float))
    err = errors_at(hand, problem, q)
    seen = err[problem.seen]
    converged = bool(seen.size == 0 or np.all(seen < tol))
    elapsed = time.perf_counter() - problem.t_start
    return IKResult(q, err, int(iterations), converged, elapsed, problem.frame_names, problem.targets)
