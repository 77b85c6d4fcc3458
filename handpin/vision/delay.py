"""The delay between two free-running cameras: estimated from the marker tracks, and compensated.

Two unsynchronised cameras expose at different instants; a marker moving
across the image is then triangulated from two different positions. The
delay is the one that makes the tracks agree with the rig's epipolar
geometry: bring the right camera's centroids to the left camera's instants by
linear interpolation between neighbouring right frames, and the mean squared
distance to the epipolar lines of the left centroids is least at the true
delay. :class:`DelayEstimator` keeps a short history of both tracks, fits the
delay every few frames (a grid over +-1 frame, then a golden-section search),
smooths the fits and keeps its estimate while the hand is too still to tell;
:meth:`DelayEstimator.compensate` brings the later camera's centroids to the
earlier camera's instant before triangulation. The derivation and its limits
are in ``docs/vision.md``.

Times: the left camera's exposure of a frame is at its time stamp
``t_left``; the right one's at ``t_right + offset_s``. The delay of a frame
pair (``delay_s``) is ``t_right - t_left + offset_s``; for two video files
(equal time stamps) it is the offset itself.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from handpin.exceptions import InputError
from handpin.minimize import golden_section

if TYPE_CHECKING:
    from collections.abc import Sequence

    from handpin.types import ArrayLike, BoolArray, FloatArray, IntArray
    from handpin.vision.candidates import CameraCandidates, Candidate
    from handpin.vision.stereo import StereoRig

__all__ = ["DelayEstimator", "DelayFit", "DelayPacing", "compensate", "compensate_candidates", "fit_delay"]

_GRID = 9  # grid points over the search range before the golden-section refinement
_TOLERANCE = 5e-5  # [s] golden-section stopping width of the final pass
_COARSE = 0.02  # the first pass stops at this fraction of the search range
_MAX_GAP_FRAMES = 2.5  # right frames further apart than this (dropped frames) are not interpolated between
_CORRELATION = 2.0  # neighbouring samples share a right frame's noise: the variance is inflated by this


@dataclass(frozen=True)
class DelayFit:
    """One fit of the clock offset on a history of both tracks.

    Attributes:
        offset_s: the right camera exposes at ``t_right + offset_s`` on the left camera's time line [s].
        uncertainty_s: its standard error [s] (inf when the tracks cannot tell).
        motion_px_s: RMS speed of the markers across the epipolar lines [px/s]: only this motion
            tells the delay (motion along the lines is a change of depth).
        residual_px: RMS epipolar distance at the fit [px, undistorted].
        samples: (left frame, marker) pairs used.
    """

    offset_s: float
    uncertainty_s: float
    motion_px_s: float
    residual_px: float
    samples: int


def fit_delay(t_left: ArrayLike, uv_left: ArrayLike, t_right: ArrayLike, uv_right: ArrayLike, F: ArrayLike,
             search_s: tuple[float, float], *, outlier_px: float = 3.0) -> DelayFit | None:
    """Fit the offset of the right track's time stamps that minimises the epipolar error.

    Two passes: a fit over the whole range with capped distances, then, without the centroids
    that disagree with the other camera's track by more than ``outlier_px`` at that fit (wrong
    pairs, which interpolation would spread over the neighbouring frames), a fit near it.

    Args:
        t_left: (H,) the left camera's time stamps [s], increasing.
        uv_left: (H, N, 2) its undistorted centroids [px], NaN = not seen.
        t_right: (H,) the right camera's time stamps [s], increasing.
        uv_right: (H, N, 2) its undistorted centroids [px], NaN = not seen.
        F: (3, 3) fundamental matrix, ``u_r^T F u_l = 0``.
        search_s: (lowest, highest) offset searched [s].
        outlier_px: squared distances are capped at this many pixels (wrong pairs do not pull).

    Returns:
        The fit, or None when no left sample has right frames around it over the whole range.
    """
    tl = np.asarray(t_left, dtype=np.float64)
    tr = np.asarray(t_right, dtype=np.float64)
    L = np.asarray(uv_left, dtype=np.float64)
    R = np.asarray(uv_right, dtype=np.float64)
    F = np.asarray(F, dtype=np.float64)
    lo, hi = float(search_s[0]), float(search_s[1])
    if len(tr) < 4 or len(tl) < 4 or not lo < hi:
        return None
    first = _fit_once(tl, L, tr, R, F, lo, hi, outlier_px, True, _COARSE * (hi - lo))
    if first is None:
        return None
    offset = first.offset_s
    # drop right centroids off the epipolar lines of the left track brought to their instants, and left
    # centroids whose lines the right track brought to their instants misses
    R_clean, L_clean = R.copy(), L.copy()
    R_clean[_line_distance(F, _interpolate(tl, L, tr + offset), R) > outlier_px] = np.nan
    L_clean[_line_distance(F, L, _interpolate(tr, R, tl - offset)) > outlier_px] = np.nan
    reach = 0.5 * (hi - lo) / (_GRID - 1)
    second = _fit_once(tl, L_clean, tr, R_clean, F, max(lo, offset - reach), min(hi, offset + reach), outlier_px,
                       False, _TOLERANCE)
    return first if second is None else second


def _interpolate(times: FloatArray, track: FloatArray, query: FloatArray) -> FloatArray:
    """(Q, N, 2) the (H, N, 2) ``track`` at the ``query`` times, Catmull-Rom; NaN where it cannot tell."""
    j = np.searchsorted(times, query, side="right") - 1
    ok = (j >= 1) & (j <= len(times) - 3)
    j = np.clip(j, 1, len(times) - 3)
    a = ((query - times[j]) / (times[j + 1] - times[j]))[:, None, None]
    a2, a3 = a * a, a * a * a
    out = (0.5 * (2 * a2 - a - a3) * track[j - 1] + 0.5 * (2 - 5 * a2 + 3 * a3) * track[j]
           + 0.5 * (a + 4 * a2 - 3 * a3) * track[j + 1] + 0.5 * (a3 - a2) * track[j + 2])
    out[~ok] = np.nan
    return out


def _line_distance(F: FloatArray, left: FloatArray, right: FloatArray) -> FloatArray:
    """(..., N) distance of each right point to the epipolar line of its left partner [px]; NaN if either is."""
    lines = left[..., 0, None] * F[:, 0] + left[..., 1, None] * F[:, 1] + F[:, 2]
    return np.abs(lines[..., 0] * right[..., 0] + lines[..., 1] * right[..., 1] + lines[..., 2]) \
        / np.hypot(lines[..., 0], lines[..., 1])


def _fit_once(tl: FloatArray, L: FloatArray, tr: FloatArray, R: FloatArray, F: FloatArray, lo: float, hi: float,
              outlier_px: float, coarse: bool, tolerance: float) -> DelayFit | None:
    """One pass of :func:`fit_delay` over the offsets [lo, hi], to ``tolerance`` [s].

    ``coarse``: a grid and golden-section search over the whole range, the offset alone; else
    parabolic steps from the middle of the range (which must hold the minimum), with the statistics.
    """
    if not lo < hi:
        return None
    period = float(np.median(np.diff(tr)))
    if not period > 0:
        return None
    # the right frames that bracket each left instant, for every offset of the range
    first = np.searchsorted(tr, tl - hi, side="right") - 1
    last = np.searchsorted(tr, tl - lo, side="left")
    # cubic (Catmull-Rom) interpolation needs one more right frame on each side of the bracket
    first, last = first - 1, last + 1
    usable = (first >= 0) & (last <= len(tr) - 1)
    # markers seen in every right frame of the bracket (cumulative count of misses)
    missing = np.concatenate([np.zeros((1, R.shape[1]), np.intp),
                              np.cumsum(~np.isfinite(R).all(axis=2), axis=0)])
    k = np.flatnonzero(usable)
    if not len(k):
        return None
    a, b = first[k], last[k]
    seen = ((missing[b + 1] - missing[a]) == 0) & np.isfinite(L[k]).all(axis=2)  # (K, N)
    gaps = np.diff(tr) <= _MAX_GAP_FRAMES * period
    gap_ok = np.array([gaps[i:j].all() for i, j in zip(a.tolist(), b.tolist(), strict=True)], bool)
    seen &= gap_ok[:, None]
    kk, mm = np.nonzero(seen)
    if len(kk) < 2:
        return None
    rows = k[kk]
    hom = np.column_stack([L[rows, mm], np.ones(len(rows))])
    lines = hom @ F.T  # epipolar lines in the right image
    lines /= np.hypot(lines[:, 0], lines[:, 1])[:, None]
    s0 = tl[rows]
    cap = float(outlier_px) ** 2

    # the cubic of each sample's distance to its line, for each right interval its bracket may use:
    # e(alpha) = c0 + c1 alpha + c2 alpha^2 + c3 alpha^3 (Catmull-Rom through right frames j - 1 .. j + 2,
    # exact for cubic motion, so a fingertip's acceleration between frames does not bias the delay)
    j_first = a[kk] + 1  # the first interval that may hold a sample's instant
    n_cand = int((b[kk] - a[kk] - 2).max())
    j_cand = np.minimum(j_first[:, None] + np.arange(n_cand), len(tr) - 3)  # (S, C)
    frames = j_cand[..., None] + np.arange(-1, 3)  # (S, C, 4)
    points = R[frames, mm[:, None, None]]  # (S, C, 4, 2)
    d = lines[:, None, None, 0] * points[..., 0] + lines[:, None, None, 1] * points[..., 1]  # (S, C, 4)
    coefs = 0.5 * np.stack([2 * d[..., 1], d[..., 2] - d[..., 0], 2 * d[..., 0] - 5 * d[..., 1] + 4 * d[..., 2]
                            - d[..., 3], -d[..., 0] + 3 * d[..., 1] - 3 * d[..., 2] + d[..., 3]], axis=-1)
    coefs[..., 0] += lines[:, None, 2]
    coefs = coefs.reshape(-1, 4)
    c0, c1, c2, c3 = coefs[:, 0].copy(), coefs[:, 1].copy(), coefs[:, 2].copy(), coefs[:, 3].copy()
    base = np.arange(len(kk)) * n_cand - j_first
    top = len(tr) - 3

    def residuals(offset: float) -> FloatArray:
        """Each sample's squared epipolar distance at ``offset``, over its noise variance [px^2]."""
        s = s0 - offset
        j = np.minimum(np.searchsorted(tr, s, side="right") - 1, top)
        alpha = (s - tr[j]) / (tr[j + 1] - tr[j])
        at = base + j
        e = ((c3[at] * alpha + c2[at]) * alpha + c1[at]) * alpha + c0[at]
        # the interpolated point's noise variance, relative to one centroid's, plus the left one's:
        # dividing by it removes the pull toward mid-frame (where interpolation averages the noise)
        a2 = alpha * alpha
        a3 = a2 * alpha
        w0, w3 = 2 * a2 - alpha - a3, a3 - a2
        w1, w2 = 2 - 5 * a2 + 3 * a3, alpha + 4 * a2 - 3 * a3
        var = 0.25 * (w0 * w0 + w1 * w1 + w2 * w2 + w3 * w3) + 1.0
        return e * e / var

    def cost(offset: float) -> float:
        r2 = residuals(offset)
        return float(np.minimum(r2, cap).sum()) / len(r2)

    if coarse:  # a grid, then golden-section search around its best point, to ``tolerance``
        offsets = np.linspace(lo, hi, _GRID)
        best = int(np.argmin([cost(float(o)) for o in offsets]))
        step = float(offsets[1] - offsets[0])
        x0, x3 = max(lo, float(offsets[best]) - step), min(hi, float(offsets[best]) + step)
        return DelayFit(offset_s=golden_section(cost, x0, x3, tolerance), uncertainty_s=math.inf, motion_px_s=math.nan,
                       residual_px=math.nan, samples=len(kk))
    # near the minimum the cost is a parabola: two parabolic steps, each on a narrower bracket
    offset, h = 0.5 * (lo + hi), 0.25 * (hi - lo)
    while h > tolerance:
        f_minus, f_0, f_plus = cost(offset - h), cost(offset), cost(offset + h)
        bend = f_minus - 2.0 * f_0 + f_plus
        if bend > 0:
            offset += float(np.clip(0.5 * h * (f_minus - f_plus) / bend, -h, h))
        elif f_minus < f_0 or f_plus < f_0:
            offset += -h if f_minus < f_plus else h
        offset = min(max(offset, lo), hi)
        h *= 0.2
    r2 = residuals(offset)
    inliers = r2 < cap
    n = int(inliers.sum())
    j_min = cost(offset)
    # curvature of the cost at the fit -> standard error of the offset (Gauss-Newton)
    h = 0.05 * period
    curvature = (cost(offset + h) - 2.0 * j_min + cost(offset - h)) / (h * h)
    sigma2 = float(np.mean(r2[inliers])) if n else cap
    uncertainty = (math.sqrt(_CORRELATION * 2.0 * sigma2 / (n * curvature))
                   if n and curvature > 0 else math.inf)
    # speed across the epipolar lines, from the right frames that bracket each sample's range (not
    # from neighbouring frames, whose centroid noise alone looks like motion)
    span = tr[b[kk]] - tr[a[kk]]
    velocity = (R[b[kk], mm] - R[a[kk], mm]) / np.maximum(span, 1e-9)[:, None]
    across = velocity[:, 0] * lines[:, 0] + velocity[:, 1] * lines[:, 1]
    motion = float(np.sqrt(np.mean(across[inliers] ** 2))) if n else 0.0
    return DelayFit(offset_s=offset, uncertainty_s=uncertainty, motion_px_s=motion,
                   residual_px=math.sqrt(sigma2), samples=n)


def _lagrange(t_target: float, t0: float, t1: FloatArray, t2: FloatArray) -> tuple[FloatArray, ...]:
    """Weights at ``t_target`` of the quadratic through samples at ``t0``, ``t1`` and ``t2`` [s] (per row)."""
    return ((t_target - t1) * (t_target - t2) / ((t0 - t1) * (t0 - t2)),
            (t_target - t0) * (t_target - t2) / ((t1 - t0) * (t1 - t2)),
            (t_target - t0) * (t_target - t1) / ((t2 - t0) * (t2 - t1)))


def _bring(now: FloatArray, t_now: float, first: FloatArray, t_first: FloatArray, second: FloatArray,
           t_second: FloatArray, t_target: float) -> FloatArray:
    """(N, 2) points at ``t_target``: quadratic through three sightings, linear where the oldest is NaN.

    Args:
        now: (N, 2) this frame's points.
        t_now: their time [s].
        first: (N, 2) each one's latest earlier sighting.
        t_first: (N,) its time [s], before ``t_now``.
        second: (N, 2) the one before that; NaN rows = none.
        t_second: (N,) its time [s], before ``t_first`` (any where ``second`` is NaN).
        t_target: the instant wanted [s].
    """
    out = now + ((t_target - t_now) / (t_now - t_first))[:, None] * (now - first)
    three = np.isfinite(second).all(axis=1)
    if three.any():
        w0, w1, w2 = _lagrange(t_target, t_now, t_first[three], t_second[three])
        out[three] = w0[:, None] * now[three] + w1[:, None] * first[three] + w2[:, None] * second[three]
    return out


def compensate(uv_now: ArrayLike, t_now: float, uv_history: ArrayLike, t_history: ArrayLike,
               t_target: float, max_horizon_s: float = math.inf) -> tuple[FloatArray, BoolArray]:
    """Bring one camera's centroids from its instant ``t_now`` to ``t_target`` [s], marker by marker.

    Quadratic through each marker's two latest earlier sightings in ``uv_history``
    (a marker on a parabola lands on it); linear through the latest where only
    one serves. A sighting serves if it is at most ``max_horizon_s`` before
    ``t_now``. For a target between this frame and the one before it is an
    interpolation, and at the frame before it is that sighting.

    Args:
        uv_now: (N, 2) this frame's centroids [px], NaN = not seen.
        t_now: this frame's time [s], on the same time line as ``t_history`` and ``t_target``.
        uv_history: (K, N, 2) earlier frames' centroids, oldest first.
        t_history: (K,) their times [s], each before ``t_now``.
        t_target: the instant wanted [s].
        max_horizon_s: the oldest sighting used [s before ``t_now``].

    Returns:
        (N, 2) the centroids at ``t_target`` (unchanged where no earlier sighting serves), and the
        (N,) mask of the rows moved.
    """
    now = np.array(uv_now, dtype=np.float64)
    hist = np.asarray(uv_history, dtype=np.float64).reshape(-1, *now.shape)
    times = np.asarray(t_history, dtype=np.float64)
    n = len(now)
    sightings = [np.full((n, 2), np.nan), np.full((n, 2), np.nan)]  # each marker's latest two earlier ones
    t_seen = [np.full(n, np.nan), np.full(n, np.nan)]
    count = np.zeros(n, np.int64)
    count[~np.isfinite(now).all(axis=1)] = 2  # nothing to move
    for i in range(len(hist) - 1, -1, -1):
        dt = float(t_now) - float(times[i])
        if (count == 2).all() or dt > max_horizon_s:
            break
        if not dt > 0:
            continue
        seen = np.isfinite(hist[i]).all(axis=1)
        for j, take in enumerate((seen & (count == 0), seen & (count == 1))):
            sightings[j][take], t_seen[j][take] = hist[i][take], times[i]
        count[seen & (count < 2)] += 1
    moved = np.isfinite(sightings[0]).all(axis=1)
    if moved.any():
        now[moved] = _bring(now[moved], float(t_now), sightings[0][moved], t_seen[0][moved], sightings[1][moved],
                            t_seen[1][moved], float(t_target))
    return now, moved


def _mutual_nearest(a: FloatArray, b: FloatArray, max_step_px: float) -> tuple[IntArray, BoolArray]:
    """For each point of ``a`` (M, 2) its nearest in ``b`` (K, 2), and whether each is the other's, within the step."""
    d = np.hypot(a[:, None, 0] - b[None, :, 0], a[:, None, 1] - b[None, :, 1])  # (a, b)
    nearest, back = np.argmin(d, axis=1), np.argmin(d, axis=0)
    rows = np.arange(len(a))
    return nearest, (back[nearest] == rows) & (d[rows, nearest] <= max_step_px)


def compensate_candidates(now: CameraCandidates, t_now: float, before: Sequence[tuple[CameraCandidates, float]],
                          t_target: float, max_step_px: float) -> tuple[CameraCandidates, tuple[tuple[bool, ...], ...]]:
    """Bring each candidate blob of one camera to ``t_target`` [s] through its own blobs of that camera's frames before.

    ``before``: the camera's candidates of the frame before and its time [s], then those of
    the frame before that (optional). A candidate's blob before is the candidate of the
    same colour in the frame before that is its nearest and whose nearest it is, at most
    ``max_step_px`` away, and so on back; through its blobs the candidate moves as
    :func:`compensate` moves a marker (quadratic through two blobs before, linear through one).
    Unlike the chosen centroids of the markers, the blobs do not depend on the other
    camera: a marker whose stereo pair failed in the frame before (it moved further
    off its epipolar line than the raw pair's check allows) is still brought to the
    other camera's instant, and its pair can be checked there. Static blobs stay put.

    Returns:
        The candidates, moved, and per marker colour and candidate whether it moved.
    """
    accepted: list[tuple[Candidate, ...]] = []
    moved: list[tuple[bool, ...]] = []
    (first, t_first), *older = before
    t_second = older[0][1] if older else math.nan
    for k, cands in enumerate(now.accepted):
        previous = first.accepted[k] if k < len(first.accepted) else ()
        if not cands or not previous or not float(t_now) > float(t_first):
            accepted.append(cands)
            moved.append((False,) * len(cands))
            continue
        a = np.array([c.uv for c in cands], dtype=np.float64)
        b = np.array([c.uv for c in previous], dtype=np.float64)
        nearest, mutual = _mutual_nearest(a, b, max_step_px)
        second = np.full_like(a, np.nan)
        oldest = older[0][0].accepted[k] if older and k < len(older[0][0].accepted) else ()
        if oldest and float(t_first) > t_second:
            c_uv = np.array([c.uv for c in oldest], dtype=np.float64)
            back, linked = _mutual_nearest(b, c_uv, max_step_px)
            second = np.where(linked[nearest][:, None], c_uv[back[nearest]], np.nan)
        m = len(a)
        uv = _bring(a, float(t_now), b[nearest], np.full(m, float(t_first)), second, np.full(m, t_second),
                    float(t_target))
        accepted.append(tuple(dataclasses.replace(c, uv=(float(uv[i, 0]), float(uv[i, 1]))) if mutual[i] else c
                              for i, c in enumerate(cands)))
        moved.append(tuple(bool(x) for x in mutual))
    return dataclasses.replace(now, accepted=tuple(accepted)), tuple(moved)


class DelayEstimator:
    """The delay of the right camera behind the left, estimated online from the chosen marker tracks.

    Feed it every frame in order with :meth:`update` (the centroids the stereo
    assignment chose, NaN where none, and the frame's two time stamps), then
    call :meth:`compensate` on the centroids to be triangulated.

    Args:
        rig: the calibrated pair (undistortion and the fundamental matrix).
        fixed_s: a known delay of the right camera's exposure behind the left one's [s]; then
            nothing is estimated and every frame pair has this delay (time stamps are not used).
        history_s: the tracks fitted [s].
        min_history_s: the first fit waits for this much history [s].
        update_every: frames between fits.
        search_frames: the offsets searched span +- this many frame periods.
        smoothing: weight of a new fit against the current estimate (1 = take each fit).
        min_motion_px_s: a fit counts only if the markers move at least this fast across the
            epipolar lines (RMS) [px/s]; a still hand tells nothing.
        max_uncertainty_s: and only if its standard error is at most this [s].
        horizon_frames: :meth:`compensate` uses sightings at most this many frame periods old.

    Attributes:
        offset_s: the estimated clock offset (see the module), None until the first good fit.
        delay_s: the delay of the last frame pair [s] (None while unknown).
        last_fit: the last fit, good or not (None before the first).
        compensated: (N,) the rows the last :meth:`compensate` moved.
    """

    def __init__(self, rig: StereoRig, fixed_s: float | None = None, *, history_s: float = 2.0,
                 min_history_s: float = 1.0, update_every: int = 10, search_frames: float = 1.1,
                 smoothing: float = 0.5, min_motion_px_s: float = 20.0, max_uncertainty_s: float = 0.002,
                 horizon_frames: float = 2.5) -> None:
        if fixed_s is not None and not (isinstance(fixed_s, (int, float)) and math.isfinite(fixed_s)
                                        and abs(fixed_s) < 1.0):
            raise InputError(f"the fixed camera delay must be a number of seconds within +-1 s, got {fixed_s!r}")
        for name, value in (("history_s", history_s), ("search_frames", search_frames),
                            ("max_uncertainty_s", max_uncertainty_s), ("horizon_frames", horizon_frames)):
            if not (isinstance(value, (int, float)) and value > 0):
                raise InputError(f"{name} must be a positive number, got {value!r}")
        if not 0 <= min_history_s <= history_s:
            raise InputError(f"min_history_s must be in [0, history_s], got {min_history_s!r}")
        if isinstance(update_every, bool) or not isinstance(update_every, int) or update_every < 1:
            raise InputError(f"update_every must be a whole number of frames >= 1, got {update_every!r}")
        if not 0 < smoothing <= 1:
            raise InputError(f"smoothing must be in (0, 1], got {smoothing!r}")
        if not min_motion_px_s >= 0:
            raise InputError(f"min_motion_px_s must be >= 0 px/s, got {min_motion_px_s!r}")
        self.rig = rig
        self.fixed_s = None if fixed_s is None else float(fixed_s)
        self.history_s, self.min_history_s, self.update_every = float(history_s), float(min_history_s), update_every
        self.search_frames, self.smoothing = float(search_frames), float(smoothing)
        self.min_motion_px_s, self.max_uncertainty_s = float(min_motion_px_s), float(max_uncertainty_s)
        self.horizon_frames = float(horizon_frames)
        self.reset()

    def reset(self) -> None:
        """Forget the tracks and the estimate (a fixed delay stays)."""
        self._frames: deque[tuple[float, float, FloatArray, FloatArray, FloatArray, FloatArray]] = deque()
        self._count = 0
        self.offset_s: float | None = None
        self.last_fit: DelayFit | None = None
        self.compensated: BoolArray = np.zeros(0, bool)

    # ------------------------------------------------------------ the estimate
    @property
    def fixed(self) -> bool:
        """Whether the delay was given rather than estimated."""
        return self.fixed_s is not None

    @property
    def delay_s(self) -> float | None:
        """The delay of the right camera's exposure behind the left's in the last frame pair [s]."""
        if not self._frames:
            return self.fixed_s
        return self._delay_at(*self._frames[-1][:2])

    def _delay_at(self, t_left: float, t_right: float) -> float | None:
        """The delay [s] in a frame pair with these time stamps: the fixed one, or the stamps' plus the offset."""
        if self.fixed_s is not None:
            return self.fixed_s
        if self.offset_s is None:
            return None
        return float(t_right) - float(t_left) + self.offset_s

    @property
    def delay_ms(self) -> float | None:
        """:attr:`delay_s` in milliseconds (None while unknown)."""
        delay = self.delay_s
        return None if delay is None else 1e3 * delay

    @property
    def period_s(self) -> float | None:
        """The left camera's median frame period over the history [s] (None with under two frames)."""
        if len(self._frames) < 2:
            return None
        return float(np.median(np.diff([f[0] for f in self._frames])))

    def update(self, uv_left: ArrayLike, uv_right: ArrayLike, t_left: float, t_right: float) -> float | None:
        """Add one frame's chosen centroids ((N, 2) px each, NaN = none) and refit when due.

        Returns:
            :attr:`delay_s` after this frame.
        """
        raw_l = _points(uv_left, "uv_left")
        raw_r = _points(uv_right, "uv_right")
        if raw_l.shape != raw_r.shape:
            raise InputError(f"uv_left and uv_right must have the same shape, got {raw_l.shape} and {raw_r.shape}")
        tl, tr = float(t_left), float(t_right)
        if not (math.isfinite(tl) and math.isfinite(tr)):
            raise InputError(f"the frame's time stamps must be finite seconds, got {t_left!r}, {t_right!r}")
        if self._frames and (tl <= self._frames[-1][0] or tr <= self._frames[-1][1]
                             or raw_l.shape != self._frames[-1][2].shape):
            offset = self.offset_s
            self.reset()  # the time went back (a video restarted) or the markers changed: new tracks
            self.offset_s = offset
        self._frames.append((tl, tr, raw_l, raw_r, self.rig.undistort(raw_l, "left"),
                             self.rig.undistort(raw_r, "right")))
        while self._frames[0][0] < tl - self.history_s:
            self._frames.popleft()
        self._count += 1
        if self.fixed_s is None and self._count % self.update_every == 0 \
                and tl - self._frames[0][0] >= self.min_history_s:
            self._refit()
        return self.delay_s

    def _refit(self) -> None:
        """Fit the history; take the fit into the estimate if the motion was enough to tell."""
        period = self.period_s
        if period is None or not period > 0:
            return
        frames = list(self._frames)
        t_left = np.array([f[0] for f in frames])
        t_right = np.array([f[1] for f in frames])
        # offsets around the one the time stamps suggest: the delay itself within +- search_frames
        centre = -float(np.median(t_right - t_left))
        reach = self.search_frames * period
        fit = fit_delay(t_left, np.stack([f[4] for f in frames]), t_right, np.stack([f[5] for f in frames]),
                       self.rig.F, (centre - reach, centre + reach))
        self.last_fit = fit
        if fit is None or fit.motion_px_s < self.min_motion_px_s or not fit.uncertainty_s <= self.max_uncertainty_s:
            return  # a still hand, too few markers: keep the estimate
        if self.offset_s is None:
            self.offset_s = fit.offset_s
        else:
            self.offset_s += self.smoothing * (fit.offset_s - self.offset_s)

    # ------------------------------------------------------------ compensation
    def later(self, t_left: float, t_right: float) -> tuple[int, float] | None:
        """The later camera of a frame pair (0 left, 1 right) and the earlier one's exposure on its time line [s].

        None while the delay is unknown, or zero.
        """
        delay = self._delay_at(t_left, t_right)
        if delay is None or delay == 0.0:
            return None
        return (1, float(t_right) - delay) if delay > 0 else (0, float(t_left) + delay)

    @property
    def horizon_s(self) -> float:
        """The oldest sighting compensation uses [s before the frame]."""
        period = self.period_s
        return math.inf if period is None else self.horizon_frames * period

    def compensate(self, uv_left: ArrayLike, uv_right: ArrayLike,
                   known: ArrayLike | None = None) -> tuple[FloatArray, FloatArray]:
        """This frame's centroids, the later camera's brought to the earlier camera's exposure instant.

        Call it after :meth:`update` of the same frame, with the centroids to triangulate (e.g.
        after the occlusion fill-in). With a positive delay the right camera's centroids move back
        to the left camera's instant; with a negative one the left camera's move back to the right
        camera's. Markers the moving camera did not see in its recent frames stay as they are;
        :attr:`compensated` says which moved. With no estimate yet nothing moves.

        Args:
            uv_left: (N, 2) the left camera's centroids [px], NaN = none.
            uv_right: (N, 2) the right camera's.
            known: (N, 2) the later camera's centroids already brought to the earlier camera's
                instant (e.g. through their blobs' own frame before,
                :func:`compensate_candidates`), NaN rows = from the chosen centroids' history.
        """
        left = _points(uv_left, "uv_left").copy()
        right = _points(uv_right, "uv_right").copy()
        self.compensated = np.zeros(len(right), bool)
        if not self._frames:
            return left, right
        t_left, t_right = self._frames[-1][:2]
        later = self.later(t_left, t_right)
        frames = list(self._frames)[:-1]  # the earlier frames; the last is this one
        if later is None:
            return left, right
        camera, target = later
        moving = (left, right)[camera]
        if frames:
            hist = np.stack([f[2 + camera] for f in frames])
            times = np.array([f[camera] for f in frames])
            moving, self.compensated = compensate(moving, (t_left, t_right)[camera], hist, times, target,
                                                  self.horizon_s)
        if known is not None:
            given = _points(known, "known")
            rows = np.isfinite(given).all(axis=1) & np.isfinite(moving).all(axis=1)
            moving[rows] = given[rows]
            self.compensated = self.compensated | rows
        return (moving, right) if camera == 0 else (left, moving)


class DelayPacing:
    """How the tracker uses a :class:`DelayEstimator`: its refits paced, small delays ignored, a wider assignment.

    Args:
        estimator: the estimator (its ``update_every`` is the pace until the estimate settles).
        min_s: an estimated delay under this [s] is taken as none (neither
            compensated nor widening the assignment's stereo checks).
        settle_frames: once an estimate has stood this many frames, the delay is
            refitted only every ``settled_every`` frames (or ``update_every`` if larger).
        settled_every: see ``settle_frames``.
    """

    def __init__(self, estimator: DelayEstimator, *, min_s: float, settle_frames: int, settled_every: int) -> None:
        self.estimator = estimator
        self.min_s = min_s
        self.settle_frames = settle_frames
        self.settled_every = settled_every
        self._every = estimator.update_every  # until the estimate settles
        self._since: int | None = None  # frame count when the estimate was first there

    def reset(self) -> None:
        """Forget the estimate (a fixed delay stays) and its pace."""
        self.estimator.reset()
        self.estimator.update_every, self._since = self._every, None

    def update(self, uv_left: FloatArray, uv_right: FloatArray, t_left: float, t_right: float, frame: int) -> None:
        """Feed the frame's chosen centroids to the estimator, then refit less often once settled."""
        delay = self.estimator
        delay.update(uv_left, uv_right, t_left, t_right)
        if delay.fixed or delay.offset_s is None:
            return
        if self._since is None:
            self._since = frame
        elif frame - self._since >= self.settle_frames:
            delay.update_every = max(self._every, self.settled_every)

    def delay(self) -> float:
        """The delay to compensate [s]: 0 with none known, or an estimate under ``min_s``."""
        delay = self.estimator.delay_s
        if delay is None or (not self.estimator.fixed and abs(delay) < self.min_s):
            return 0.0
        return delay

    def later(self, t_left: float, t_right: float) -> tuple[int, float] | None:
        """:meth:`DelayEstimator.later` of a frame pair; None while :meth:`delay` is 0."""
        return None if self.delay() == 0.0 else self.estimator.later(t_left, t_right)

    def allowance(self, last: Sequence[FloatArray], prev: Sequence[FloatArray], max_px: float) -> float:
        """How much further off its epipolar line a late camera's true pair may be [px], before compensation.

        The image motion of the fastest marker over the delay, from the chosen
        centroids of the last two frames (``last``, ``prev``: (N, 2) px per
        camera); at most ``max_px`` (a marker that jumped to another blob must
        not open the gate for all). The compensated pairs are to be checked
        again with the tracker's own thresholds.
        """
        delay = self.delay()
        period = None if delay == 0.0 else self.estimator.period_s
        if period is None or not period > 0:
            return 0.0
        steps = np.concatenate([a - b for a, b in zip(last, prev, strict=True)])
        speed = np.hypot(steps[:, 0], steps[:, 1])  # [px per frame]
        speed = speed[np.isfinite(speed)]
        if not len(speed):
            return 0.0
        return min(float(speed.max()) * abs(delay) / period, max_px)


def _points(uv: ArrayLike, name: str) -> FloatArray:
    """``uv`` as an (N, 2) float64 array, or :class:`InputError`."""
    array = np.asarray(uv, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 2:
        raise InputError(f"{name} must be (N, 2) pixels with a NaN row for a marker not seen, got shape {array.shape}")
    return array
