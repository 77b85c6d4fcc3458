"""Subject calibration: a hand's shape, its registration and every frame's pose from six markers.

:func:`calibrate_shape` fits, over a range of motion that follows
:data:`~handpin.calibration.protocol.PROTOCOL`, the shape parameters (per digit the MP / CM
position and three segment lengths, each finger's DIP/PIP ratio, the forearm
length), the rigid camera -> model registration and each frame's 27 joint angles
together: one sparse least-squares problem solved by Levenberg-Marquardt, whose
normal equations have one 27 x 27 block per frame bordered by the shared
parameters, reduced to the shared ones by a Schur complement. The default
proportions are a weak prior, so what the motion does not show stays anatomical;
the protocol's held joints are priors on each phase's frames. The derivation:
``docs/shape.md``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from handpin.calibration._chain import PARAMETERS, ShapeChain, shape_vector, vector_shape
from handpin.calibration._combinations import at_prior, complement, determined_combinations, together
from handpin.calibration._solver import (
    GAUGE,
    N_SHAPE,
    UNDETERMINED,
    Problem,
    hold_sigmas,
    levenberg_marquardt,
    posterior_cov,
    posterior_std,
)
from handpin.calibration.protocol import HELD, STILL, check_phases, default_phases, phase_frames
from handpin.exceptions import InputError
from handpin.model import MARKER_NAMES, SIDES, load_hand
from handpin.registration.proportions import coarse_registration, registration_shape
from handpin.registration.similarity import Registration, umeyama
from handpin.shape.hand import HandShape

if TYPE_CHECKING:
    from handpin.calibration._solver import State
    from handpin.model import HandModel
    from handpin.types import ArrayLike, BoolArray, FloatArray, IntArray

LENGTH_PRIOR = 0.10  # the prior's standard deviation of a segment, as a fraction of its default
BASE_PRIOR = 0.05  # [hand lengths] the prior's standard deviation of a base coordinate in the palm plane
BASE_Z_PRIOR = 0.015  # [hand lengths] and across it: the MP and CM joints lie close to the palm's plane
RATIO_PRIOR = 0.10  # of a DIP/PIP ratio
FOREARM_PRIOR = 0.10  # of the forearm length, as a fraction
LENGTH_BOUNDS = (0.6, 1.8)  # a fitted segment or forearm within these factors of its default
BASE_BOUND = 0.12  # [hand lengths] a fitted base within this of its default, per coordinate
RATIO_BOUNDS = (0.3, 1.0)
GAUGE_SIGMA = 1e-6  # [m]
ROLL_IGNORED = math.radians(0.5)  # a fitted palm roll smaller than this is left as it is ...
ROLL_EXPLAINS = 0.8  # ... and one that explains less than this share of the bases' heights' departure from the prior
MAX_FRAMES = 300  # frames fitted at most (evenly subsampled beyond)
MAX_ITERATIONS = 60
OUTLIER = 0.015  # [m] a marker this far from the first pass's hand is a misdetection (noise ~1 mm, shape error < 5)


@dataclass(frozen=True)
class ShapeFit:
    """The result of :func:`calibrate_shape`.

    Attributes:
        shape: the fitted :class:`~handpin.shape.hand.HandShape`.
        registration: camera -> model (rigid, scale 1), for a model built from ``shape``.
        residual_mm: RMS marker residual over all fitted frames [mm].
        q: (F, 27) each frame's joint angles [rad], within the limits.
        undetermined: shape parameters the motion could not determine, alone or with others:
            exactly at the prior.
        std: each shape parameter's standard deviation (``PARAMETERS`` order, metres or
            ratios): from the fit for the determined ones, the prior's for the others.
        prior: the prior's values (``PARAMETERS`` order): the default proportions of the size.
        combined: shape parameters the motion determined only in combination with others
            (a finger's segments through its reach, say): moved by what was determined,
            in the prior's proportions, their split exactly the prior's.
        held: (K, ``N_SHAPE``) the combinations held exactly at the prior, in prior standard
            deviations: each ``row @ ((value - prior) / prior_std)`` is 0.
        together: each of ``combined`` with the parameters it was determined together with
            (name, partners): what they determine is shared among them, their split is the prior's.
        palm_roll: (3, 3) the roll of the palm about its x axis taken out of the fitted bases
            (which six markers cannot see), or None; ``held`` is of the bases before it.
    """

    shape: HandShape
    registration: Registration
    residual_mm: float
    q: FloatArray
    undetermined: tuple[str, ...]
    std: FloatArray
    prior: FloatArray
    combined: tuple[str, ...] = ()
    held: FloatArray = field(default_factory=lambda: np.zeros((0, N_SHAPE)))
    together: tuple[tuple[str, tuple[str, ...]], ...] = ()
    palm_roll: FloatArray | None = None

    def parameters(self) -> dict[str, float]:
        """{shape parameter: its fitted value}, every parameter of ``PARAMETERS``."""
        return {name: float(v) for name, v in zip(PARAMETERS, shape_vector(self.shape), strict=True)}

    def uncertainty(self) -> dict[str, float]:
        """{shape parameter: its standard deviation}, every parameter of ``PARAMETERS``."""
        return {name: float(v) for name, v in zip(PARAMETERS, self.std, strict=True)}


def _markers(markers_cam: ArrayLike) -> FloatArray:
    """``markers_cam`` as an (F, 6, 3) float array, or an InputError saying what is wrong."""
    try:
        arr = np.asarray(markers_cam, dtype=float)
    except (TypeError, ValueError):
        raise InputError("markers_cam must be an (F, 6, 3) array of marker positions in metres") from None
    if arr.ndim != 3 or arr.shape[1:] != (len(MARKER_NAMES), 3) or len(arr) == 0:
        raise InputError(
            f"markers_cam must have shape (F, 6, 3) (frames, {', '.join(MARKER_NAMES)}, xyz), got {arr.shape}"
        )
    arr = np.where(np.isfinite(arr).all(axis=2, keepdims=True), arr, np.nan)
    if not np.isfinite(arr).any():
        raise InputError("markers_cam has no finite marker: nothing to calibrate from")
    return arr


def _prior_sigma(shape: HandShape) -> FloatArray:
    """The standard deviation of the weak prior of each shape parameter."""
    theta0 = shape_vector(shape)
    sigma = np.empty(N_SHAPE)
    for i, name in enumerate(PARAMETERS):
        if name in GAUGE:
            sigma[i] = GAUGE_SIGMA
        elif name.endswith("_base_z"):
            sigma[i] = BASE_Z_PRIOR * shape.hand_length
        elif "_base_" in name:
            sigma[i] = BASE_PRIOR * shape.hand_length
        elif name.endswith("_dip_pip_ratio"):
            sigma[i] = RATIO_PRIOR
        elif name == "forearm_length":
            sigma[i] = FOREARM_PRIOR * theta0[i]
        else:
            sigma[i] = LENGTH_PRIOR * theta0[i]
    return sigma


def _bounds(shape: HandShape) -> tuple[FloatArray, FloatArray]:
    """Lower and upper bounds of the shape parameters: well inside what a HandShape accepts."""
    theta0 = shape_vector(shape)
    lo, hi = theta0.copy(), theta0.copy()
    for i, name in enumerate(PARAMETERS):
        if "_base_" in name:
            lo[i] -= BASE_BOUND * shape.hand_length
            hi[i] += BASE_BOUND * shape.hand_length
        elif name.endswith("_dip_pip_ratio"):
            lo[i], hi[i] = RATIO_BOUNDS
        else:
            lo[i], hi[i] = LENGTH_BOUNDS[0] * theta0[i], LENGTH_BOUNDS[1] * theta0[i]
    return lo, hi


def _neutral(markers: FloatArray, phases: list[tuple[str, int, int]]) -> FloatArray:
    """(6, 3) per-marker median over the neutral phase (or the first frames without one)."""
    rows = phase_frames(markers, phases, "neutral")
    if not len(rows):
        rows = markers[: min(len(markers), 30)]
    with np.errstate(all="ignore"):
        neutral = np.nanmedian(rows, axis=0) if np.isfinite(rows).any() else rows[0]
    if np.isfinite(neutral).all(axis=1).sum() < 3:
        raise InputError("the neutral phase must show at least 3 markers for the registration")
    return neutral


def _start(
    markers: FloatArray, side: str, hand_length: float | None, phases: list[tuple[str, int, int]]
) -> tuple[HandModel, HandShape, FloatArray, FloatArray]:
    """The prior's model (default proportions), the start's shape and its rigid registration (R, t).

    The start is the coarse proportions that the tracker's registration fits to the neutral
    hold (each digit's reach, the fingertips' spacing, the size about the prior's): from the
    default proportions a hand whose reaches are far from them can settle in another basin
    (a digit's base moved to make up for its segments). The prior stays the default
    proportions: the neutral hold is part of the data the fit sees already.
    """
    neutral = _neutral(markers, phases)
    if hand_length is None:  # the size of the default hand whose neutral markers fit best
        ref = load_hand(0.20, side)
        s, _, _ = umeyama(neutral, ref.marker_positions(ref.neutral()), with_scale=True)
        hand_length = float(np.clip(0.20 / s, 0.10, 0.30))  # s maps the measured hand onto the 0.20 m one
    hand = load_hand(hand_length, side)
    registration = coarse_registration(hand, neutral, with_scale=False).registration
    start = registration_shape(registration) or hand.shape  # (a coarse registration always has proportions)
    return hand, start, registration.rotation, registration.translation


def _initial_q(hand: HandModel, markers: FloatArray, R: FloatArray, t: FloatArray) -> FloatArray:
    """Each frame's q by the tracker's CCD, warm-started, in the starting model."""
    from handpin.ik.ccd import solve_ccd

    q = np.zeros((len(markers), hand.nq))
    prev = hand.neutral()
    for f, frame in enumerate(markers):
        prev = solve_ccd(hand, frame @ R.T + t, q0=prev).q
        q[f] = prev
    return q


def _held(phases: list[tuple[str, int, int]], n_frames: int, hand: HandModel) -> tuple[FloatArray, IntArray, int]:
    """Per frame and joint: the prior's standard deviation about 0 (F, 27); the index of its still centre, or -1."""
    held = np.zeros((n_frames, hand.nq), dtype=bool)
    neutral = np.zeros(n_frames, dtype=bool)
    still = np.full((n_frames, hand.nq), -1, dtype=int)
    n = 0
    for name, a, b in phases:
        if HELD[name]:
            held[a:b, hand.joint_indices(HELD[name])] = True
        neutral[a:b] |= name == "neutral"
        for j in hand.joint_indices(STILL[name]):
            still[a:b, j] = n
            n += 1
    return hold_sigmas(held, neutral), still, n


def _centers(still: IntArray, n: int, q: FloatArray) -> FloatArray:
    """The mean q of each still joint over its frames: the centres' start."""
    centers = np.zeros(n)
    for c in range(n):
        centers[c] = q[still == c].mean() if (still == c).any() else 0.0
    return centers


def _check_options(hand_length: float | None, max_frames: int) -> None:
    """An InputError for a ``hand_length`` or ``max_frames`` of :func:`calibrate_shape` out of its range."""
    if hand_length is not None and (not isinstance(hand_length, (int, float)) or not 0.05 <= hand_length <= 0.4):
        raise InputError(f"hand_length must be None or in metres between 0.05 and 0.4, got {hand_length!r}")
    if not isinstance(max_frames, int) or max_frames < 10:
        raise InputError(f"max_frames must be an integer >= 10, got {max_frames!r}")


def _fitted_frames(markers: FloatArray, max_frames: int) -> IntArray:
    """The indices of the frames fitted: those showing a marker, at most ``max_frames`` of them evenly spread."""
    seen = np.any(np.isfinite(markers).all(axis=2), axis=1)
    frames = np.flatnonzero(seen)
    if len(frames) > max_frames:
        frames = frames[np.unique(np.linspace(0, len(frames) - 1, max_frames).round().astype(int))]
    return frames


def calibrate_shape(
    markers_cam: ArrayLike,
    side: str = "right",
    phases: Sequence[tuple[str, int, int]] | None = None,
    *,
    hand_length: float | None = None,
    max_frames: int = MAX_FRAMES,
    progress: Callable[[float], None] | None = None,
) -> ShapeFit:
    """Fit a hand's shape, its registration and each frame's q to a range of motion of the six markers.

    Args:
        markers_cam: (F, 6, 3) [m] the markers in ``MARKER_NAMES`` order in the left-camera
            frame, as triangulated; a NaN row is a marker not seen in that frame.
        side: ``"right"`` or ``"left"``.
        phases: [(phase name, first frame, end frame), ...] of
            :data:`~handpin.calibration.protocol.PROTOCOL`; None = its default timing at 30 fps
            from frame 0. Frames outside every phase are fitted without held joints.
        hand_length: [m] the size of the prior's default proportions (and the start's,
            within a few per cent); None = from the neutral phase.
        max_frames: at most this many frames are fitted, evenly spread (the poses of the
            others come from the tracker's CCD in the fitted model).
        progress: called now and then with the share of the fit done (0 to 1).

    Returns:
        :class:`ShapeFit`.

    Raises:
        InputError: markers_cam not (F, 6, 3) or with no finite marker, an unknown side,
            bad phases, or a neutral phase showing fewer than 3 markers.
    """
    if side not in SIDES:
        raise InputError(f"side must be one of {SIDES}, got {side!r}")
    markers = _markers(markers_cam)
    n_frames = len(markers)
    phase_list = default_phases(n_frames) if phases is None else check_phases(phases, n_frames)
    _check_options(hand_length, max_frames)
    hand, start, R, t = _start(markers, side, hand_length, phase_list)
    q_sigma, still_all, n_centers = _held(phase_list, n_frames, hand)
    q_all = _initial_q(load_hand(shape=start), markers, R, t)
    q_all[still_all >= 0] = 0.0  # the arm held still starts where the neutral pose had it (the CCD turns it)
    frames = _fitted_frames(markers, max_frames)
    chain = ShapeChain(hand)
    theta0 = shape_vector(hand.shape)
    sigma0 = _prior_sigma(hand.shape)
    problem = Problem(chain, markers[frames], q_sigma[frames], still_all[frames], n_centers, theta0, sigma0)
    q = hand.clip(q_all[frames])
    lo, hi = _bounds(hand.shape)
    state = (np.clip(shape_vector(start), lo, hi), R, t, _centers(still_all[frames], n_centers, q), q)
    state, std, held, whole, alone, err2 = _two_passes(problem, state, (lo, hi), progress)
    undetermined, combined, groups = _classified(held, whole, alone)
    theta, R, t, _, q = state
    seen_rows = np.asarray(problem.w > 0, dtype=bool)
    shape, roll = _without_palm_roll(vector_shape(theta, hand.shape), hand.shape)
    residual_mm = float(np.sqrt(np.mean(err2[seen_rows]))) * 1000.0
    if roll is not None:  # the elbow's roll takes the palm's back: every q is the CCD's again, the registration holds
        frames, q = frames[:0], q[:0]
    q_out = _final_q(shape, markers, R, t, frames, q)
    registration = Registration(1.0, R, t, shape.hand_length, side)
    return ShapeFit(shape, registration, residual_mm, q_out, undetermined, std, theta0, combined, held, groups, roll)


def _classified(
    held: FloatArray, whole: BoolArray, alone: BoolArray
) -> tuple[tuple[str, ...], tuple[str, ...], tuple[tuple[str, tuple[str, ...]], ...]]:
    """The parameters held whole at the prior, those determined only together with others, and their partners.

    "Together": neither held whole, determined alone nor a gauge; the partners are :func:`together`'s.
    """
    gauge = np.isin(PARAMETERS, GAUGE)
    undetermined = tuple(n for n, w in zip(PARAMETERS, whole, strict=True) if w)
    combined = tuple(n for n, w, a, g in zip(PARAMETERS, whole, alone, gauge, strict=True) if not (w or a or g))
    return undetermined, combined, together(held, whole | gauge, combined)


def _without_palm_roll(shape: HandShape, prior: HandShape) -> tuple[HandShape, FloatArray | None]:
    """The fitted shape with its palm's roll about the palm's x axis taken out, and that rotation (None if none).

    The x axis runs from the wrist through the middle finger's MP joint, and the wrist marker sits on it:
    a roll of the MP and CM joints about it is undone exactly by the elbow's roll, so six markers cannot
    tell it, and a fit lets the data's noise (or a renderer's other forearm) put it there (the validation's
    other hand came out rolled 22 degrees, and a neutral hold, at q = 0, then registers it tilted as much).
    The roll is the one that best aligns the bases with the prior's in the (y, z) plane; it is removed when
    it explains ``ROLL_EXPLAINS`` of the bases' heights' departure from the prior (what else the heights
    show is the hand's, an arch for one). Every base turns with it; the camera -> model registration is
    unchanged (the elbow's roll absorbs the palm's).
    """
    fitted = np.array([shape.digits[d].base for d in shape.digits])
    default = np.array([prior.digits[d].base for d in shape.digits])
    # the 2-D rotation (y, z) -> (y', z') nearest the prior: atan2 of the cross and dot sums
    y, z, y0, z0 = fitted[:, 1], fitted[:, 2], default[:, 1], default[:, 2]
    angle = math.atan2(float(np.sum(y * z0 - z * y0)), float(np.sum(y * y0 + z * z0)))
    c, s = math.cos(angle), math.sin(angle)
    before = float(np.sum((z - z0) ** 2))
    after = float(np.sum((s * y + c * z - z0) ** 2))
    if abs(angle) < ROLL_IGNORED or after > (1.0 - ROLL_EXPLAINS) * before:
        return shape, None
    roll = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    digits = {}
    for name, digit in shape.digits.items():
        bx, by, bz = (float(v) for v in roll @ np.asarray(digit.base))
        digits[name] = replace(digit, base=(bx, by, bz))
    return shape.replace(digits=digits), roll


def _two_passes(
    problem: Problem,
    state: State,
    bounds: tuple[FloatArray, FloatArray],
    progress: Callable[[float], None] | None,
) -> tuple[State, FloatArray, FloatArray, BoolArray, BoolArray, FloatArray]:
    """The fit, then the combinations of the shape it did not determine held exactly at the prior, the rest refitted.

    Returns the state, each shape parameter's standard deviation (the first pass's for one not
    determined on its own, the prior's for one held whole), the held combinations (K, N_SHAPE)
    in prior standard deviations (:mod:`~handpin.calibration._combinations`), which parameters are
    held whole and which the first pass determined on their own, and the squared marker residuals (F, 6).
    """
    lo, hi = bounds
    theta0, sigma0 = problem.theta0, problem.sigma0
    tick = _ticks(progress, 2 * MAX_ITERATIONS)
    state, (A, B, C, err2) = levenberg_marquardt(problem, state, lo, hi, MAX_ITERATIONS, tick)
    seen_rows = np.asarray(problem.w > 0, dtype=bool)
    cov = posterior_cov(A, B, C, err2, seen_rows)
    determined, whole = determined_combinations(cov, sigma0)
    # a marker this far from the fitted hand is another blob taken for it: left out of the second pass
    problem.w = np.where(err2 > OUTLIER**2, 0.0, problem.w)
    problem.basis = sigma0[:, None] * determined.T  # the shape moves only along what was determined
    state = (at_prior(state[0], theta0, sigma0, determined), *state[1:])
    state, (A, B, C, err2) = levenberg_marquardt(problem, state, lo, hi, MAX_ITERATIONS, _shifted(tick, MAX_ITERATIONS))
    state = (at_prior(state[0], theta0, sigma0, determined), *state[1:])
    seen_rows = np.asarray(problem.w > 0, dtype=bool)
    first = np.sqrt(np.maximum(np.diag(cov), 0.0))
    std = posterior_std(A, B, C, err2, seen_rows, problem.basis)
    alone = first <= UNDETERMINED * sigma0
    std = np.where(alone, std, first)  # what only a combination shows keeps its own spread
    std = np.where(whole, sigma0, std)
    problem.basis = None
    return state, std, complement(determined), whole, alone, err2


def _ticks(progress: Callable[[float], None] | None, total: int) -> Callable[[int], None] | None:
    """The solver's iteration number as the fit's share done, for ``progress``."""
    if progress is None:
        return None
    report = progress
    return lambda k: report(min(k / total, 1.0))


def _shifted(tick: Callable[[int], None] | None, by: int) -> Callable[[int], None] | None:
    """``tick`` for the second pass: its iterations counted after the first's."""
    return None if tick is None else (lambda k: tick(k + by))


def _final_q(
    shape: HandShape, markers: FloatArray, R: FloatArray, t: FloatArray, frames: IntArray, q_fit: FloatArray
) -> FloatArray:
    """(F, 27): the fitted frames' q, and the CCD's in the fitted model for the others; within the limits."""
    fitted = load_hand(shape=shape)
    q = np.zeros((len(markers), fitted.nq))
    q[frames] = q_fit
    done = np.zeros(len(markers), dtype=bool)
    done[frames] = True
    if not done.all():
        from handpin.ik.ccd import solve_ccd

        prev = fitted.neutral()
        for f in range(len(markers)):
            if done[f]:
                prev = q[f]
                continue
            prev = q[f] = solve_ccd(fitted, markers[f] @ R.T + t, q0=fitted.clip(prev)).q
    return fitted.clip(q)


__all__ = ["PARAMETERS", "ShapeFit", "calibrate_shape"]
