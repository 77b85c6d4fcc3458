"""Stereo assignment: which left and right blob is each marker.

Each camera reports several candidate blobs per marker colour
(:class:`~handpin.vision.candidates.CameraCandidates`). :func:`assign` pairs
them: a left/right pair of a marker's colour is a possible marker if it meets
the epipolar constraint, triangulates in front of both cameras inside the
working volume and, when the tracker predicts the marker, lies near the
prediction. Of the possible pairs the one nearest the prediction is chosen,
or, with no prediction, the one that fits the hand the other markers form.
No blob is ever two markers, and a marker with no pair that fits is missing:
a background blob must never stand in for it. The rules are in
``docs/tracking.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from handpin.exceptions import InputError
from handpin.model import MARKER_NAMES

if TYPE_CHECKING:
    from handpin.types import ArrayLike, BoolArray, FloatArray, IntArray
    from handpin.vision.candidates import CameraCandidates
    from handpin.vision.stereo import StereoRig

__all__ = ["DEPTH_MARGIN", "Assignment", "assign", "place_template"]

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

# With the marker's diameter given, a blob may be at most this many times the area of the marker's disc at the
# pair's distance, times what a linear motion smear of the blob's elongation adds (docs/tracking.md): larger is a
# marker merged with a blob of its colour behind it, whose centroid is off.
MAX_AREA_RATIO = 1.4
# Both cameras see the same smear: the smear a blob's elongation claims counts only up to the other camera's
# smear plus this many marker diameters (the two views of one motion differ by the angle between the cameras'
# rays, a small fraction of the smear; docs/vision.md). An elongated blob beside a round one is a merged blob.
SMEAR_SLACK = 1.0
TEMPLATE_OPTIONS = 4  # pairs per marker (nearest the hand's centre) tried against the template
TEMPLATE_MAX_M = 0.06  # a marker this far from where the template, fitted to the others, puts it is dropped


@dataclass(frozen=True)
class Assignment:
    """Per marker (``MARKER_NAMES`` order) the chosen left/right candidates and their 3-D point.

    Attributes:
        uv_left, uv_right: (6, 2) chosen centroids [px], NaN = none. A marker
            may have a centroid in one camera only: with a prediction, the one
            candidate near it in a camera whose partner is missing (the
            tracker then fills the other camera in for a short occlusion);
            its ``points`` row stays NaN.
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


@dataclass
class _Pairs:
    """Every left x right candidate pair of every marker, flat, with what the checks found."""

    marker: np.ndarray  # (P,) marker index
    il: np.ndarray  # (P,) index into the left candidates of that marker
    ir: np.ndarray  # (P,) into the right ones
    uv_l: FloatArray  # (P, 2) [px]
    uv_r: FloatArray
    points: FloatArray  # (P, 3) [m] left-camera frame (NaN where the pair failed the stereo checks)
    epipolar_px: FloatArray  # (P,) [px] as Triangulation has them
    reprojection_px: FloatArray  # (P,) [px]
    epipolar_ok: list[bool]  # per pair
    stereo_ok: list[bool]  # the stereo checks (epipolar, reprojection, in front)
    inside: list[bool]  # the depth is inside the working volume
    sized: list[bool]  # the blobs' areas fit the marker at that distance (True without a diameter)
    # the same as Python rows, for the per-pair loops (numpy's per-call cost would dominate on a few pairs)
    index_rows: list[tuple[int, int]]  # (il, ir) per pair
    point_rows: list[list[float]]  # points
    epipolar_rows: list[float]
    reprojection_rows: list[float]


def assign(rig: StereoRig, left: CameraCandidates, right: CameraCandidates, *,
           predicted: ArrayLike | None = None, gate_m: float | ArrayLike = 0.05,
           working_range: tuple[float, float] = (0.25, 1.5),
           max_epipolar_px: float = 4.0, max_reprojection_px: float = 3.0,
           hand_span_m: float = 0.35, min_markers: int = 1, template: ArrayLike | None = None,
           reach: tuple[ArrayLike, ArrayLike] | None = None, marker_diameter_m: float | None = None) -> Assignment:
    """Choose each marker's left/right candidate pair (see the module docstring).

    Args:
        rig: the calibrated pair.
        left: the accepted candidates of the left camera.
        right: those of the right camera.
        predicted: (6, 3) where the tracker expects each marker [m, left-camera
            frame], NaN rows = no prediction; None = no prediction at all.
        gate_m: how far from its prediction a marker may be [m]; a number or (6,).
        working_range: (near, far) depth along the left camera's optical axis
            [m] the hand may be at (with ``DEPTH_MARGIN`` either side).
        max_epipolar_px: the largest epipolar distance of a pair [px], as in
            :meth:`~handpin.vision.stereo.StereoRig.triangulate_checked`.
        max_reprojection_px: the largest reprojection error of a pair [px].
        hand_span_m: the farthest a marker without a prediction may be from
            the centre of the hand (the median of the markers) [m].
        min_markers: with no prediction at all, fewer markers than this in the
            hand-like group means no hand is in view: none is assigned.
        template: (6, 3) the markers of the pose the hand is expected in, in
            any frame [m] (before registration: the model's neutral pose). With
            no prediction at all, of each marker's pairs near the hand the ones
            that best fit it under a similarity are chosen, and a marker still
            far from where the others put it is dropped.
        reach: ``(centers, radii)``, (6, 3) [m, left-camera frame] and (6,) [m]:
            a predicted marker may also be anywhere within ``radii[k]`` of
            ``centers[k]`` (e.g. the base of its finger, for a marker lost for a
            while); NaN rows = no such region.
        marker_diameter_m: the marker's diameter [m]; given, a pair whose blob
            in either image is too large for the marker at the pair's distance
            (``MAX_AREA_RATIO``, allowing for motion smear) is not the marker.

    Returns:
        The :class:`Assignment`.
    """
    n = len(MARKER_NAMES)
    pred = _prediction(predicted, n)
    gates = np.full(n, float(gate_m)) if np.ndim(gate_m) == 0 else np.asarray(gate_m, dtype=np.float64)  # type: ignore[arg-type]
    if gates.shape != (n,):
        raise InputError(f"gate_m must be a distance in metres or ({n},) of them, got shape {gates.shape}")
    if not (gates > 0).all():  # NaN compares False
        raise InputError(f"gate_m must be positive distances in metres, got {gate_m!r}")
    near, far = (float(v) for v in working_range)
    if not 0 < near < far:
        raise InputError(f"working_range must be (near, far) metres with 0 < near < far, got {working_range!r}")
    if not hand_span_m > 0:
        raise InputError(f"hand_span_m must be a positive distance in metres, got {hand_span_m!r}")
    shape = None if template is None else np.asarray(template, dtype=np.float64)
    if shape is not None and (shape.shape != (n, 3) or not np.isfinite(shape).all()):
        raise InputError(f"template must be ({n}, 3) finite metres, got shape {shape.shape}")
    if marker_diameter_m is not None and not marker_diameter_m > 0:
        raise InputError(f"marker_diameter_m must be a positive diameter in metres, got {marker_diameter_m!r}")

    pairs = _all_pairs(rig, left, right, (near * (1 - DEPTH_MARGIN), far * (1 + DEPTH_MARGIN)),
                       max_epipolar_px, max_reprojection_px, marker_diameter_m)
    # numpy's stubs type .all(axis=...) as "bool or array"
    has_pred: BoolArray = np.isfinite(pred).all(axis=1)  # type: ignore[assignment]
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
    # how far each marker's best pair got: 0 none, 1 epipolar, 2 consistent, 3 in the volume, 4 of the marker's
    # size there, 5 near its prediction
    level = [0] * n
    cost = [math.inf] * len(pairs.marker)
    free: list[int] = []  # usable pairs of markers without a prediction
    for p, (k, epi, ok, inside, sized) in enumerate(zip(marker_p, pairs.epipolar_ok, pairs.stereo_ok, pairs.inside,
                                                        pairs.sized, strict=True)):
        level[k] = max(level[k], 0 if not epi else 1 if not ok else 2 if not inside else 3 if not sized else 4)
        if not (ok and inside and sized):
            continue
        if predicted_k[k]:
            if d_pred[p] <= gate_k[k] or in_reach[p]:
                level[k] = 5
                cost[p] = d_pred[p]
        else:
            free.append(p)
    reasons: list[str | None] = []
    for k in range(n):
        n_left, n_right = len(left.accepted[k]), len(right.accepted[k])
        if n_left == 0 or n_right == 0:
            reasons.append(NOT_SEEN if n_left == n_right else NOT_LEFT if n_left == 0 else NOT_RIGHT)
        else:
            # epipolar but not consistent = behind a camera (or a bad reprojection): not in the volume either
            reasons.append((NO_EPIPOLAR, OUTSIDE, OUTSIDE, OVERSIZE, FAR_PREDICTION if predicted_k[k] else None,
                            None)[level[k]])
    if free:
        _choose_free(pairs, np.array(free), pred, has_pred, reasons, cost, hand_span_m, shape)

    chosen = _choose(pairs, cost, left, right, n)
    for k in range(n):
        if chosen[k] is None and reasons[k] is None:
            reasons[k] = TAKEN
    if predicted is None and 0 < sum(c is not None for c in chosen) < min_markers:
        chosen = [None] * n
        reasons = [r or FEW for r in reasons]

    # the outputs built as lists of rows: a handful of numpy calls instead of a fancy-indexed one per field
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
    out_l, out_r = np.array(rows_l, dtype=np.float64), np.array(rows_r, dtype=np.float64)
    points = np.array(rows_p, dtype=np.float64)
    epipolar, reprojection = np.array(epi_k, dtype=np.float64), np.array(rep_k, dtype=np.float64)
    if any_pred and any(c is None and predicted_k[k] for k, c in enumerate(chosen)):
        _one_camera(rig, pred, gates, left, right, points, out_l, out_r, index_l, index_r)
    return Assignment(out_l, out_r, points, tuple(index_l), tuple(index_r), tuple(reasons), epipolar, reprojection)


def _prediction(predicted: ArrayLike | None, n: int) -> FloatArray:
    """The (n, 3) prediction, all NaN for None."""
    if predicted is None:
        return np.full((n, 3), np.nan)
    pred = np.asarray(predicted, dtype=np.float64)
    if pred.shape != (n, 3):
        raise InputError(f"predicted must be ({n}, 3) metres in the left-camera frame, NaN rows = unknown, "
                         f"got shape {pred.shape}")
    return pred


def _reach(reach: tuple[ArrayLike, ArrayLike], n: int) -> tuple[FloatArray, FloatArray]:
    """The (n, 3) centres and (n,) radii of the reach regions, checked."""
    centers = np.asarray(reach[0], dtype=np.float64)
    radii = np.asarray(reach[1], dtype=np.float64)
    if centers.shape != (n, 3) or radii.shape != (n,):
        raise InputError(f"reach must be ({n}, 3) centres and ({n},) radii in metres, got shapes "
                         f"{centers.shape} and {radii.shape}")
    return centers, radii


def _all_pairs(rig: StereoRig, left: CameraCandidates, right: CameraCandidates, depth: tuple[float, float],
               max_epipolar_px: float, max_reprojection_px: float, diameter: float | None) -> _Pairs:
    """Every marker's left x right pairs, triangulated and checked in one call."""
    marker, il, ir, uv_l, uv_r = [], [], [], [], []
    area: list[float] = []  # [px] of the left blobs; and their elongations, and the right blobs' both
    elongation: list[float] = []
    right_area: list[float] = []
    right_elongation: list[float] = []
    for k, (a, b) in enumerate(zip(left.accepted, right.accepted, strict=True)):
        for i, cl in enumerate(a):
            for j, cr in enumerate(b):
                marker.append(k)
                il.append(i)
                ir.append(j)
                uv_l.append(cl.uv)
                uv_r.append(cr.uv)
                area.append(cl.area)
                elongation.append(cl.elongation)
                right_area.append(cr.area)
                right_elongation.append(cr.elongation)
    if not marker:
        empty = np.zeros(0, np.intp)
        return _Pairs(empty, empty, empty, np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 3)), np.zeros(0),
                      np.zeros(0), [], [], [], [], [], [], [], [])
    uvs_l, uvs_r = np.array(uv_l, dtype=np.float64), np.array(uv_r, dtype=np.float64)
    tri = rig.triangulate_checked(uvs_l, uvs_r, max_reprojection_px=max_reprojection_px,
                                  max_epipolar_px=max_epipolar_px)
    # per pair in plain Python: a frame has a few pairs, and numpy's per-call cost would dominate
    near, far = depth
    valid = tri.valid.tolist()
    inside, sized = [], []
    r0, r1, r2 = rig.R[2].tolist()
    tz = float(rig.T[2])
    f_left, f_right = float(rig.K1[0, 0]), float(rig.K2[0, 0])
    point_rows = tri.points.tolist()
    for p, (x, y, z) in enumerate(point_rows):
        inside.append(near <= z <= far)  # False for NaN (failed) rows
        if diameter is None or not valid[p]:
            sized.append(True)
            continue
        z_right = r0 * x + r1 * y + r2 * z + tz
        smear_l, smear_r = _smear(elongation[p]), _smear(right_elongation[p])
        sized.append(area[p] <= _largest_area(f_left * diameter / z, min(smear_l, smear_r + SMEAR_SLACK))
                     and right_area[p] <= _largest_area(f_right * diameter / z_right,
                                                        min(smear_r, smear_l + SMEAR_SLACK)))
    epipolar = tri.epipolar_px.tolist()
    return _Pairs(np.array(marker), np.array(il), np.array(ir), uvs_l, uvs_r, tri.points, tri.epipolar_px,
                  tri.reprojection_px, [e <= max_epipolar_px for e in epipolar], valid, inside, sized,
                  list(zip(il, ir, strict=True)), point_rows, epipolar, tri.reprojection_px.tolist())


def _smear(elongation: float) -> float:
    """The smear length over the diameter, ``L / d``, of a blob of this elongation (0 for NaN or round).

    A disc of diameter d smeared over a length L has second moments that give
    an elongation e with ``L / d = sqrt(3 (e^2 - 1)) / 2``.
    """
    e2 = elongation * elongation if elongation > 1.0 else 1.0  # NaN compares False
    return math.sqrt(3.0 * (e2 - 1.0)) / 2.0


def _largest_area(diameter_px: float, smear: float) -> float:
    """The largest area [px] a marker of this apparent diameter may have, smeared over ``smear`` diameters.

    A disc of diameter d smeared over a length L covers ``pi d^2 / 4 + d L``:
    the smear multiplies the disc's area by ``1 + (4 / pi) L / d``.
    """
    return MAX_AREA_RATIO * (math.pi / 4.0) * diameter_px ** 2 * (1.0 + (4.0 / math.pi) * smear)


def _choose_free(pairs: _Pairs, free: IntArray, pred: FloatArray, has_pred: BoolArray, reasons: list[str | None],
                 cost: list[float], span: float, template: FloatArray | None) -> None:
    """Costs (in place) of the usable pairs of markers without a prediction: the hand-like rule.

    The cost is the distance from the hand's centre (:func:`_hand_center`);
    pairs farther than ``span`` are not usable. With a template (and no
    prediction at all) only the pairs that fit it best keep a cost
    (:func:`_fit_template`).
    """
    chosen_pred = has_pred & np.array([r is None for r in reasons])
    center = _hand_center(pairs, free, pred[chosen_pred] if chosen_pred.any() else None, span)
    d = np.linalg.norm(pairs.points[free] - center, axis=1)
    near = d <= span
    for k in set(pairs.marker[free].tolist()) - set(pairs.marker[free[near]].tolist()):
        if reasons[k] is None:
            reasons[k] = FAR_HAND
    if template is not None and not has_pred.any():
        _fit_template(pairs, free[near], d[near], template, reasons, cost)
        return
    for p, dp in zip(free[near].tolist(), d[near].tolist(), strict=True):
        cost[p] = dp


def _hand_center(pairs: _Pairs, free: IntArray, anchors: FloatArray | None, span: float) -> FloatArray:
    """The centre of the hand the ``free`` pairs (and the predicted markers, ``anchors``) form.

    With anchors (markers chosen by their prediction) their median is the centre.
    Else every usable pair is tried as a seed: per marker the pair nearest it
    within ``span``; the seed gathering most markers (then the tightest group)
    wins; then twice the centre becomes the median of the group and the group
    is taken again around it.
    """
    if anchors is not None:
        center: FloatArray = np.median(anchors, axis=0)
        return center
    pts, mk = pairs.points[free], pairs.marker[free]
    d = np.linalg.norm(pts[:, None] - pts[None], axis=2)  # (S, P) seed -> pair
    markers = np.unique(mk).tolist()
    nearest = np.stack([np.where(mk == k, d, np.inf).min(axis=1) for k in markers])  # (M, S)
    within = nearest <= span
    count = within.sum(axis=0)
    spread = np.where(within, nearest, 0.0).sum(axis=0)
    center = pts[int(np.lexsort((spread, -count))[0])]
    for _ in range(2):
        dc = np.linalg.norm(pts - center, axis=1)
        group = []
        for k in markers:
            mine = np.flatnonzero(mk == k)
            j = mine[np.argmin(dc[mine])]
            if dc[j] <= span:
                group.append(pts[j])
        center = np.median(np.stack(group), axis=0)  # the seed's own pair is always in its group
    return center


def _fit_template(pairs: _Pairs, rows: IntArray, d: FloatArray, template: FloatArray, reasons: list[str | None],
                  cost: list[float]) -> None:
    """Costs (in place) that keep, per marker, the pair near the hand that best fits ``template``.

    ``rows`` are the usable pairs near the hand, ``d`` their distances from its
    centre. Starts from each marker's pair nearest the centre; then, twice over
    the markers, each marker's pair is the one (of its ``TEMPLATE_OPTIONS``
    nearest the centre) that gives the smallest similarity-fit residual with
    the others' current pairs. Last, while more than 3 remain and the fit of
    all leaves one more than a third of ``TEMPLATE_MAX_M`` off, the odd one
    out (the marker without which the others fit best) is dropped if it is
    more than ``TEMPLATE_MAX_M`` from where the template fitted to the others
    puts it (its reason set).
    """
    options: dict[int, list[int]] = {}
    distance = dict(zip(rows.tolist(), d.tolist(), strict=True))
    for k in np.unique(pairs.marker[rows]).tolist():
        mine = rows[pairs.marker[rows] == k]
        options[k] = [int(p) for p in mine[np.argsort(d[pairs.marker[rows] == k])][:TEMPLATE_OPTIONS]]
    choice = {k: tried[0] for k, tried in options.items()}
    if len(choice) >= 3:
        for _ in range(2):
            for k, tried in options.items():
                if len(tried) > 1:
                    fits = []
                    for p in tried:
                        choice[k] = p
                        fits.append(float(_residuals(pairs.points[list(choice.values())],
                                                     template[list(choice)]).sum()))
                    choice[k] = tried[int(np.argmin(fits))]
        # the odd one out: the marker whose absence fits the rest best (none is, while all fit the whole well: a
        # marker that far off leaves a large residual in the fit of all)
        while len(choice) > 3:
            whole = _residuals(pairs.points[list(choice.values())], template[list(choice)])
            if whole.max() <= TEMPLATE_MAX_M / 3:
                break
            best: tuple[float, int, float] | None = None  # (rest's RMS, marker, its distance)
            for k in choice:
                rest = {j: p for j, p in choice.items() if j != k}
                residual = _residuals(pairs.points[list(rest.values())], template[list(rest)],
                                      pairs.points[choice[k]], template[k])
                rms = float(np.sqrt(np.mean(residual[:-1] ** 2)))
                if best is None or rms < best[0]:
                    best = (rms, k, float(residual[-1]))
            assert best is not None
            if best[2] <= TEMPLATE_MAX_M:
                break
            del choice[best[1]]
            reasons[best[1]] = UNLIKE_HAND
    for p in choice.values():
        cost[p] = distance[p]


def place_template(points: ArrayLike, template: ArrayLike) -> FloatArray | None:
    """The template placed on the points: its (6, 3) markers in the points' frame [m], or None.

    The least-squares similarity (Umeyama, with scale) of the template's rows
    onto the finite rows of ``points`` (at least 3), applied to every template
    row: where the markers that were not found should be, if the hand is in the
    template's pose.
    """
    pts = np.asarray(points, dtype=np.float64)
    shape = np.asarray(template, dtype=np.float64)
    seen = np.isfinite(pts).all(axis=1)
    if seen.sum() < 3:
        return None
    scale, R, mean_src, mean_dst = _similarity(shape[seen], pts[seen])
    placed: FloatArray = scale * (shape - mean_src) @ R.T + mean_dst
    return placed


def _similarity(src: FloatArray, dst: FloatArray) -> tuple[float, FloatArray, FloatArray, FloatArray]:
    """``(s, R, mean_src, mean_dst)`` of the least-squares ``dst ~ s R (src - mean_src) + mean_dst`` (Umeyama)."""
    mean_src, mean_dst = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - mean_src, dst - mean_dst
    U, S, Vt = np.linalg.svd(b.T @ a / len(a))
    sign = 1.0 if np.linalg.det(U) * np.linalg.det(Vt) > 0 else -1.0
    R = U @ np.diag([1.0, 1.0, sign]) @ Vt
    scale = float((S[0] + S[1] + sign * S[2]) / max(float(np.mean(np.sum(a * a, axis=1))), 1e-12))
    return scale, R, mean_src, mean_dst


def _residuals(src: FloatArray, dst: FloatArray, extra_src: FloatArray | None = None,
               extra_dst: FloatArray | None = None) -> FloatArray:
    """(m,) distances [m, src units] of ``src`` from ``dst`` after the least-squares similarity onto it.

    With ``extra_src``/``extra_dst`` one more point, not fitted, is appended:
    its distance from where the fit puts its ``extra_dst``.
    """
    scale, R, mean_src, mean_dst = _similarity(src, dst)
    a, b = src - mean_src, dst - mean_dst
    if extra_src is not None and extra_dst is not None:
        a = np.vstack([a, extra_src - mean_src])
        b = np.vstack([b, extra_dst - mean_dst])
    residual: FloatArray = np.linalg.norm(scale * a @ R.T - b, axis=1) / max(scale, 1e-12)
    return residual


def _choose(pairs: _Pairs, cost: list[float], left: CameraCandidates, right: CameraCandidates,
            n: int) -> list[int | None]:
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


def _one_camera(rig: StereoRig, pred: FloatArray, gates: FloatArray, left: CameraCandidates,
                right: CameraCandidates, points: FloatArray, out_l: FloatArray, out_r: FloatArray,
                index_l: list[int | None], index_r: list[int | None]) -> None:
    """For a predicted marker with no pair: the one candidate near its prediction in exactly one camera.

    Near = within the gate's size in pixels at the prediction's depth around
    its projection; and no candidate of that colour near it in the other
    camera (then the pair failed for a reason a short fill-in would not cure).
    """
    todo = np.flatnonzero(np.isnan(points[:, 0]) & np.isfinite(pred).all(axis=1))
    used = {(float(u), float(v)) for u, v in np.vstack([out_l, out_r]).tolist() if math.isfinite(u)}
    found: list[list[int | None]] = []
    for camera, cands in (("left", left), ("right", right)):
        proj = rig.project_camera(pred[todo], camera)
        depth = pred[todo, 2] if camera == "left" else pred[todo] @ rig.R[2] + rig.T[2]
        K = rig.K1 if camera == "left" else rig.K2
        gate_px = K[0, 0] * gates[todo] / np.maximum(depth, 1e-6)
        row: list[int | None] = []
        for i, k in enumerate(todo.tolist()):
            uvs = cands.uv(k)
            if not len(uvs) or not np.isfinite(proj[i, 0]):
                row.append(None)
                continue
            d = np.linalg.norm(uvs - proj[i], axis=1)
            j = int(np.argmin(d))
            row.append(j if d[j] <= gate_px[i] and cands.accepted[k][j].uv not in used else None)
        found.append(row)
    for i, k in enumerate(todo.tolist()):
        jl, jr = found[0][i], found[1][i]
        if jl is not None and jr is None:
            out_l[k], index_l[k] = left.accepted[k][jl].uv, jl
        elif jr is not None and jl is None:
            out_r[k], index_r[k] = right.accepted[k][jr].uv, jr
