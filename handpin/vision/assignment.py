"""Stereo assignment: which left and right blob is each marker.

Each camera reports several candidate blobs per marker colour
(:class:`~handpin.vision.candidate.CameraCandidates`). :func:`assign` pairs
them: a left/right pair of a marker's colour is a possible marker if it meets
the epipolar constraint, triangulates in front of both cameras inside the
working volume and, when the tracker predicts the marker, lies near the
prediction. Of the possible pairs the one nearest the prediction is chosen,
or, with no prediction, the one that fits the hand the other markers form.
No blob is ever two markers, and a marker with no pair that fits is missing:
a background blob must never stand in for it. The pairs and their checks are
:mod:`~handpin.vision.candidate_pairs`'s, the hand-like group
:mod:`~handpin.vision.hand_group`'s; the rules are in ``docs/tracking.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from handpin.exceptions import InputError
from handpin.model import MARKER_NAMES
from handpin.vision.candidate_pairs import Pairs, all_pairs
from handpin.vision.hand_group import fit_template, hand_center
from handpin.vision.one_camera import one_camera_choices

if TYPE_CHECKING:
    from handpin.types import ArrayLike, BoolArray, FloatArray, IntArray
    from handpin.vision.candidate import CameraCandidates
    from handpin.vision.stereo import StereoRig

__all__ = ["DEPTH_MARGIN", "Assignment", "AssignmentLimits", "assign"]

DEPTH_MARGIN = 0.1  # a pair may lie this fraction beyond either end of the working range (depth)

# Why a marker has no pair, most basic first (Assignment.reasons).
NOT_SEEN = "not in either image"
NOT_LEFT = "not in the left image"
NOT_RIGHT = "not in the right image"
NO_EPIPOLAR = "no epipolar pair"
OUTSIDE = "outside the working volume"
OVERSIZE = "blob too large for its distance"
FAR_PREDICTION = "far from the prediction"
FAR_HAND = "far from the hand"
UNLIKE_HAND = "does not fit the hand"
TAKEN = "blob used by another marker"
FEW = "too few markers for a hand"


@dataclass(frozen=True)
class AssignmentLimits:
    """What a pair must meet to be a marker, and how large a hand is.

    Attributes:
        working_range: (near, far) depth along the left camera's optical axis
            [m] the hand may be at (with ``DEPTH_MARGIN`` either side).
        max_epipolar_px: the largest epipolar distance of a pair [px], as in
            :meth:`~handpin.vision.stereo.StereoRig.triangulate_checked`.
        max_reprojection_px: the largest reprojection error of a pair [px].
        hand_span_m: the farthest a marker without a prediction may be from
            the centre of the hand (the median of the markers) [m].
        min_markers: with no prediction at all, fewer markers than this in the
            hand-like group means no hand is in view: none is assigned.
        marker_diameter_m: the marker's diameter [m]; given, a pair whose blob
            in either image is too large for the marker at the pair's distance
            (:data:`~handpin.vision.candidate_pairs.MAX_AREA_RATIO`, allowing for
            motion smear) is not the marker.
        shown_diameter_m: the markers' diameter [m] recent frames showed: the size check's in a frame with too
            few pairs to measure it (:func:`~handpin.vision.candidate_pairs.all_pairs`); None = the nominal one.
    """

    working_range: tuple[float, float] = (0.25, 1.5)
    max_epipolar_px: float = 4.0
    max_reprojection_px: float = 3.0
    hand_span_m: float = 0.35
    min_markers: int = 1
    marker_diameter_m: float | None = None
    shown_diameter_m: float | None = None

    def __post_init__(self) -> None:
        near, far = (float(v) for v in self.working_range)
        if not 0 < near < far:
            raise InputError(
                f"working_range must be (near, far) metres with 0 < near < far, got {self.working_range!r}"
            )
        if not self.hand_span_m > 0:
            raise InputError(f"hand_span_m must be a positive distance in metres, got {self.hand_span_m!r}")
        if self.marker_diameter_m is not None and not self.marker_diameter_m > 0:
            raise InputError(f"marker_diameter_m must be a positive diameter in metres, got {self.marker_diameter_m!r}")
        if self.shown_diameter_m is not None and not self.shown_diameter_m > 0:
            raise InputError(f"shown_diameter_m must be a positive diameter in metres, got {self.shown_diameter_m!r}")
        object.__setattr__(self, "working_range", (near, far))


@dataclass(frozen=True)
class Assignment:
    """Per marker (``MARKER_NAMES`` order) the chosen left/right candidates and their 3-D point.

    Attributes:
        uv_left, uv_right: (6, 2) chosen centroids [px], NaN = none. A marker
            may have a centroid in one camera only: with a prediction, its
            candidate near it in one camera when the other has none that can
            be the marker (:mod:`~handpin.vision.one_camera`; the tracker then
            places it on that camera's ray, or fills the other camera in for a
            short occlusion); its ``points`` row stays NaN.
        points: (6, 3) triangulated [m, left-camera frame], NaN = missing.
        index_left, index_right: index into ``CameraCandidates.accepted[k]`` of
            the chosen candidate per marker, None = none.
        reasons: per marker None = assigned (a 3-D point); else why not.
        epipolar_px, reprojection_px: (6,) the stereo checks' measures of the
            chosen pairs (as :class:`~handpin.vision.stereo.Triangulation` has
            them), NaN where no pair; so a caller with stricter thresholds need
            not triangulate the same pairs again.
    """

    uv_left: FloatArray
    uv_right: FloatArray
    points: FloatArray
    index_left: tuple[int | None, ...]
    index_right: tuple[int | None, ...]
    reasons: tuple[str | None, ...]
    epipolar_px: FloatArray | None = None
    reprojection_px: FloatArray | None = None

    @property
    def assigned(self) -> np.ndarray:
        """(6,) bool: the marker has a 3-D point."""
        return np.isfinite(self.points[:, 0])


def assign(
    rig: StereoRig,
    left: CameraCandidates,
    right: CameraCandidates,
    limits: AssignmentLimits = AssignmentLimits(),
    *,
    predicted: ArrayLike | None = None,
    gate_m: float | ArrayLike = 0.05,
    reach: tuple[ArrayLike, ArrayLike] | None = None,
    template: ArrayLike | None = None,
    motion_px: tuple[FloatArray, FloatArray] | None = None,
    views_differ_px: FloatArray | None = None,
) -> Assignment:
    """Choose each marker's left/right candidate pair (see the module docstring).

    Args:
        rig: the calibrated pair.
        left: the accepted candidates of the left camera.
        right: those of the right camera.
        limits: what a pair must meet, and the hand's size.
        predicted: (6, 3) where the tracker expects each marker [m, left-camera
            frame], NaN rows = no prediction; None = no prediction at all.
        gate_m: how far from its prediction a marker may be [m]; a number or (6,).
        reach: ``(centers, radii)``, (6, 3) [m, left-camera frame] and (6,) [m]:
            a predicted marker may also be anywhere within ``radii[k]`` of
            ``centers[k]`` (e.g. the base of its finger, for a marker lost for a
            while); NaN rows = no such region.
        template: (6, 3) the markers of the pose the hand is expected in, in
            any frame [m] (before registration: the model's neutral pose). With
            no prediction at all, of each marker's pairs near the hand the ones
            that best fit it under a similarity are chosen, and a marker still
            far from where the others put it is dropped.
        motion_px: per camera (6,) [px] each marker's image motion in a frame (NaN = unknown): the most smear its
            blobs may claim (:func:`~handpin.vision.candidate_pairs.motion_smear`); None = unknown for all.
        views_differ_px: (6,) [left px] how far each marker's motions in its two views differ (NaN, None: unknown).

    Returns:
        The :class:`Assignment`.
    """
    if not isinstance(limits, AssignmentLimits):
        raise InputError(f"limits must be an AssignmentLimits, got {type(limits).__name__}")
    n = len(MARKER_NAMES)
    pred = _prediction(predicted, n)
    gates = _gates(gate_m, n)
    shape = _template(template, n)
    pairs = _pairs(rig, left, right, limits, (motion_px, views_differ_px))
    # numpy's stubs type .all(axis=...) as "bool or array"
    has_pred: BoolArray = np.isfinite(pred).all(axis=1)  # type: ignore[assignment]
    level, cost, free = _by_prediction(pairs, pred, has_pred, gates, reach)
    predicted_k = has_pred.tolist()
    reasons = _reasons(left, right, level, predicted_k)
    if free:
        _choose_free(pairs, np.array(free), pred, has_pred, reasons, cost, limits.hand_span_m, shape)

    chosen, reasons = _final(_choose(pairs, cost, left, right, n), reasons, predicted is None, limits.min_markers)
    out_l, out_r, points, index_l, index_r, epipolar, reprojection = _chosen_rows(pairs, chosen, left, right, reasons)
    if bool(has_pred.any()) and any(c is None and predicted_k[k] for k, c in enumerate(chosen)):
        rows = (points, (out_l, out_r), (index_l, index_r))
        _one_camera(rig, pred, gates, (left, right), rows, pairs.diameter, motion_px)
    return Assignment(out_l, out_r, points, tuple(index_l), tuple(index_r), tuple(reasons), epipolar, reprojection)


def _final(
    chosen: list[int | None], reasons: list[str | None], no_prediction: bool, min_markers: int
) -> tuple[list[int | None], list[str | None]]:
    """The chosen pairs and the reasons, completed.

    A marker whose pairs other markers took is ``TAKEN``; with no prediction at all, fewer than ``min_markers``
    markers are no hand (``FEW``).
    """
    reasons = [TAKEN if c is None and r is None else r for c, r in zip(chosen, reasons, strict=True)]
    if no_prediction and 0 < sum(c is not None for c in chosen) < min_markers:
        return [None] * len(chosen), [r or FEW for r in reasons]
    return chosen, reasons


def _pairs(
    rig: StereoRig,
    left: CameraCandidates,
    right: CameraCandidates,
    limits: AssignmentLimits,
    motion: tuple[tuple[FloatArray, FloatArray] | None, FloatArray | None],
) -> Pairs:
    """All pairs checked against ``limits``, the working range widened by ``DEPTH_MARGIN`` at either end.

    ``motion``: ``assign``'s ``motion_px`` and ``views_differ_px``.
    """
    near, far = limits.working_range
    depth = (near * (1 - DEPTH_MARGIN), far * (1 + DEPTH_MARGIN))
    d, eps, rep = limits.marker_diameter_m, limits.max_epipolar_px, limits.max_reprojection_px
    return all_pairs(rig, left, right, depth, eps, rep, d, motion[0], motion[1], limits.shown_diameter_m)


def _gates(gate_m: float | ArrayLike, n: int) -> FloatArray:
    """The (n,) gates [m], checked."""
    gates = np.full(n, float(gate_m)) if np.ndim(gate_m) == 0 else np.asarray(gate_m, dtype=np.float64)  # type: ignore[arg-type]
    if gates.shape != (n,):
        raise InputError(f"gate_m must be a distance in metres or ({n},) of them, got shape {gates.shape}")
    if not (gates > 0).all():  # NaN compares False
        raise InputError(f"gate_m must be positive distances in metres, got {gate_m!r}")
    return gates


def _template(template: ArrayLike | None, n: int) -> FloatArray | None:
    """The (n, 3) template, checked; None for None."""
    shape = None if template is None else np.asarray(template, dtype=np.float64)
    if shape is not None and (shape.shape != (n, 3) or not np.isfinite(shape).all()):
        raise InputError(f"template must be ({n}, 3) finite metres, got shape {shape.shape}")
    return shape


def _by_prediction(
    pairs: Pairs, pred: FloatArray, has_pred: BoolArray, gates: FloatArray, reach: tuple[ArrayLike, ArrayLike] | None
) -> tuple[list[int], list[float], list[int]]:
    """How far each marker's best pair got, the costs of the predicted markers' pairs, and the free pairs.

    Per marker its level: 0 no pair, 1 epipolar, 2 consistent, 3 in the volume, 4 of the
    marker's size there, 5 near its prediction (or within its reach). A usable pair of a
    predicted marker near it costs its distance from the prediction [m] (else inf); the
    usable pairs of markers without a prediction are the free ones.
    """
    n = len(pred)
    any_pred = bool(has_pred.any())
    predicted_k = has_pred.tolist()
    gate_k = gates.tolist()
    marker_p = pairs.marker.tolist()
    d_pred: list[float] = []  # [m] per pair, from its marker's prediction (NaN without one)
    if any_pred:
        pred_k = pred.tolist()
        for k, (x, y, z) in zip(marker_p, pairs.point_rows, strict=True):
            px, py, pz = pred_k[k]
            dx, dy, dz = x - px, y - py, z - pz
            d_pred.append(math.sqrt(dx * dx + dy * dy + dz * dz))
    in_reach = [False] * len(d_pred)
    if reach is not None and any_pred:
        centers, radii = _reach(reach, n)
        d_center = np.linalg.norm(pairs.points - centers[pairs.marker], axis=1)
        in_reach = (d_center <= radii[pairs.marker]).tolist()  # False for NaN rows
    level = [0] * n
    cost = [math.inf] * len(pairs.marker)
    free: list[int] = []
    for p, (k, epi, ok, inside, sized) in enumerate(
        zip(marker_p, pairs.epipolar_ok, pairs.stereo_ok, pairs.inside, pairs.sized, strict=True)
    ):
        level[k] = max(level[k], 0 if not epi else 1 if not ok else 2 if not inside else 3 if not sized else 4)
        if not (ok and inside and sized):
            continue
        if predicted_k[k]:
            if d_pred[p] <= gate_k[k] or in_reach[p]:
                level[k] = 5
                cost[p] = d_pred[p]
        else:
            free.append(p)
    return level, cost, free


def _reasons(
    left: CameraCandidates, right: CameraCandidates, level: list[int], predicted_k: list[bool]
) -> list[str | None]:
    """Per marker why its best pair is not usable (None = it is), from its level (:func:`_by_prediction`)."""
    reasons: list[str | None] = []
    for k, best in enumerate(level):
        n_left, n_right = len(left.accepted[k]), len(right.accepted[k])
        if n_left == 0 or n_right == 0:
            reasons.append(NOT_SEEN if n_left == n_right else NOT_LEFT if n_left == 0 else NOT_RIGHT)
        else:
            # epipolar but not consistent = behind a camera (or a bad reprojection): not in the volume either
            reasons.append(
                (NO_EPIPOLAR, OUTSIDE, OUTSIDE, OVERSIZE, FAR_PREDICTION if predicted_k[k] else None, None)[best]
            )
    return reasons


def _chosen_rows(
    pairs: Pairs, chosen: list[int | None], left: CameraCandidates, right: CameraCandidates, reasons: list[str | None]
) -> tuple[FloatArray, FloatArray, FloatArray, list[int | None], list[int | None], FloatArray, FloatArray]:
    """The chosen pairs' centroids, points, candidate indices and stereo measures (reasons cleared in place)."""
    # the outputs built as lists of rows: a handful of numpy calls instead of a fancy-indexed one per field
    n = len(chosen)
    nan = math.nan
    rows_l: list[tuple[float, float]] = [(nan, nan)] * n
    rows_r: list[tuple[float, float]] = [(nan, nan)] * n
    rows_p: list[tuple[float, float, float] | list[float]] = [(nan, nan, nan)] * n
    epi_k, rep_k = [nan] * n, [nan] * n
    index_l: list[int | None] = [None] * n
    index_r: list[int | None] = [None] * n
    for k, pair in enumerate(chosen):
        if pair is not None:
            i, j = pairs.index_rows[pair]
            rows_l[k], rows_r[k] = left.accepted[k][i].uv, right.accepted[k][j].uv
            rows_p[k], epi_k[k] = pairs.point_rows[pair], pairs.epipolar_rows[pair]
            rep_k[k] = pairs.reprojection_rows[pair]
            index_l[k], index_r[k], reasons[k] = i, j, None
    return (
        np.array(rows_l, dtype=np.float64),
        np.array(rows_r, dtype=np.float64),
        np.array(rows_p, dtype=np.float64),
        index_l,
        index_r,
        np.array(epi_k, dtype=np.float64),
        np.array(rep_k, dtype=np.float64),
    )


def _prediction(predicted: ArrayLike | None, n: int) -> FloatArray:
    """The (n, 3) prediction, all NaN for None."""
    if predicted is None:
        return np.full((n, 3), np.nan)
    pred = np.asarray(predicted, dtype=np.float64)
    if pred.shape != (n, 3):
        raise InputError(
            f"predicted must be ({n}, 3) metres in the left-camera frame, NaN rows = unknown, got shape {pred.shape}"
        )
    return pred


def _reach(reach: tuple[ArrayLike, ArrayLike], n: int) -> tuple[FloatArray, FloatArray]:
    """The (n, 3) centres and (n,) radii of the reach regions, checked."""
    centers = np.asarray(reach[0], dtype=np.float64)
    radii = np.asarray(reach[1], dtype=np.float64)
    if centers.shape != (n, 3) or radii.shape != (n,):
        raise InputError(
            f"reach must be ({n}, 3) centres and ({n},) radii in metres, got shapes {centers.shape} and {radii.shape}"
        )
    return centers, radii


def _choose_free(
    pairs: Pairs,
    free: IntArray,
    pred: FloatArray,
    has_pred: BoolArray,
    reasons: list[str | None],
    cost: list[float],
    span: float,
    template: FloatArray | None,
) -> None:
    """Costs (in place) of the usable pairs of markers without a prediction: the hand-like rule.

    The cost is the distance from the hand's centre: the median of the markers
    chosen by their prediction, else :func:`~handpin.vision.hand_group.hand_center`;
    pairs farther than ``span`` are not usable. With a template (and no
    prediction at all) only the pairs that fit it best keep a cost
    (:func:`~handpin.vision.hand_group.fit_template`).
    """
    chosen_pred = has_pred & np.array([r is None for r in reasons])
    if chosen_pred.any():
        center: FloatArray = np.median(pred[chosen_pred], axis=0)
    else:
        center = hand_center(pairs.points[free], pairs.marker[free], span)
    d = np.linalg.norm(pairs.points[free] - center, axis=1)
    near = d <= span
    for k in set(pairs.marker[free].tolist()) - set(pairs.marker[free[near]].tolist()):
        if reasons[k] is None:
            reasons[k] = FAR_HAND
    if template is not None and not has_pred.any():
        rows = free[near]
        choice, dropped = fit_template(pairs.points, pairs.marker, rows, d[near], template)
        for k in dropped:
            reasons[k] = UNLIKE_HAND
        distance = dict(zip(rows.tolist(), d[near].tolist(), strict=True))
        for p in choice.values():
            cost[p] = distance[p]
        return
    for p, dp in zip(free[near].tolist(), d[near].tolist(), strict=True):
        cost[p] = dp


def _choose(
    pairs: Pairs, cost: list[float], left: CameraCandidates, right: CameraCandidates, n: int
) -> list[int | None]:
    """Greedy by cost: per marker its cheapest pair whose blobs no other marker uses; pair index or None."""
    chosen: list[int | None] = [None] * n
    used_l: set[tuple[float, float]] = set()
    used_r: set[tuple[float, float]] = set()
    usable = sorted((c, p) for p, c in enumerate(cost) if c < math.inf)
    marker = pairs.marker.tolist()
    for _, p in usable:
        k = marker[p]
        if chosen[k] is not None:
            continue
        i, j = pairs.index_rows[p]
        key_l = left.accepted[k][i].uv
        key_r = right.accepted[k][j].uv
        if key_l in used_l or key_r in used_r:
            continue
        chosen[k] = p
        used_l.add(key_l)
        used_r.add(key_r)
    return chosen


def _one_camera(
    rig: StereoRig,
    pred: FloatArray,
    gates: FloatArray,
    cameras: tuple[CameraCandidates, CameraCandidates],
    chosen: tuple[FloatArray, tuple[FloatArray, FloatArray], tuple[list[int | None], list[int | None]]],
    diameter: float | None,
    motion_px: tuple[FloatArray, FloatArray] | None,
) -> None:
    """For each predicted marker with no pair, its candidate in one camera (in place; :mod:`.one_camera`).

    ``chosen``: the points, the chosen centroids (left, right) and their candidate indices (left, right).
    """
    points, out, index = chosen
    todo = np.flatnonzero(np.isnan(points[:, 0]) & np.isfinite(pred).all(axis=1)).tolist()
    used = {(float(u), float(v)) for u, v in np.vstack(out).tolist() if math.isfinite(u)}
    for k, (camera, j) in one_camera_choices(rig, pred, gates, cameras, todo, used, diameter, motion_px).items():
        out[camera][k], index[camera][k] = cameras[camera].accepted[k][j].uv, j
