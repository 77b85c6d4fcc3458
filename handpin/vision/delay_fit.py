"""One fit of the delay between two cameras' marker tracks: the clock offset that best meets the epipolar geometry.

:func:`fit_delay` brings the right track to the left camera's instants (Catmull-Rom between neighbouring right
frames) and finds the offset of its time stamps at which the mean squared distance to the epipolar lines of the
left centroids is least: a grid over the search range and a golden-section search first, then, without the
outliers, parabolic steps near it with the fit's statistics. The derivation is in ``docs/vision.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from handpin.minimize import golden_section

if TYPE_CHECKING:
    from handpin.types import ArrayLike, FloatArray, IntArray

__all__ = ["DelayFit", "fit_delay"]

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


def fit_delay(
    t_left: ArrayLike,
    uv_left: ArrayLike,
    t_right: ArrayLike,
    uv_right: ArrayLike,
    F: ArrayLike,
    search_s: tuple[float, float],
    *,
    outlier_px: float = 3.0,
) -> DelayFit | None:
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
    first = _fit_coarse(tl, L, tr, R, F, lo, hi, outlier_px, _COARSE * (hi - lo))
    if first is None:
        return None
    offset = first.offset_s
    # drop right centroids off the epipolar lines of the left track brought to their instants, and left
    # centroids whose lines the right track brought to their instants misses
    R_clean, L_clean = R.copy(), L.copy()
    R_clean[_line_distance(F, _interpolate(tl, L, tr + offset), R) > outlier_px] = np.nan
    L_clean[_line_distance(F, L, _interpolate(tr, R, tl - offset)) > outlier_px] = np.nan
    reach = 0.5 * (hi - lo) / (_GRID - 1)
    second = _fit_fine(
        tl, L_clean, tr, R_clean, F, max(lo, offset - reach), min(hi, offset + reach), outlier_px, _TOLERANCE
    )
    return first if second is None else second


def _interpolate(times: FloatArray, track: FloatArray, query: FloatArray) -> FloatArray:
    """(Q, N, 2) the (H, N, 2) ``track`` at the ``query`` times, Catmull-Rom; NaN where it cannot tell."""
    j = np.searchsorted(times, query, side="right") - 1
    ok = (j >= 1) & (j <= len(times) - 3)
    j = np.clip(j, 1, len(times) - 3)
    a = ((query - times[j]) / (times[j + 1] - times[j]))[:, None, None]
    a2, a3 = a * a, a * a * a
    out = (
        0.5 * (2 * a2 - a - a3) * track[j - 1]
        + 0.5 * (2 - 5 * a2 + 3 * a3) * track[j]
        + 0.5 * (a + 4 * a2 - 3 * a3) * track[j + 1]
        + 0.5 * (a3 - a2) * track[j + 2]
    )
    out[~ok] = np.nan
    return out


def _line_distance(F: FloatArray, left: FloatArray, right: FloatArray) -> FloatArray:
    """(..., N) distance of each right point to the epipolar line of its left partner [px]; NaN if either is."""
    lines = left[..., 0, None] * F[:, 0] + left[..., 1, None] * F[:, 1] + F[:, 2]
    return np.abs(lines[..., 0] * right[..., 0] + lines[..., 1] * right[..., 1] + lines[..., 2]) / np.hypot(
        lines[..., 0], lines[..., 1]
    )


@dataclass(frozen=True)
class _Samples:
    """The (left frame, marker) samples of one pass, each with its epipolar line and its distance cubics.

    A sample's distance to its line, for each right interval its bracket may use, is
    ``e(alpha) = c0 + c1 alpha + c2 alpha^2 + c3 alpha^3`` (Catmull-Rom through right frames
    j - 1 .. j + 2, exact for cubic motion, so a fingertip's acceleration between frames does not
    bias the delay).
    """

    tr: FloatArray  # (H,) the right camera's time stamps [s]
    s0: FloatArray  # (S,) the samples' left instants [s]
    base: IntArray  # (S,) row of a sample's first interval's cubic, less that interval's index
    top: int  # the last interval that may be used
    c0: FloatArray  # (S * C,) the cubics' coefficients, per sample and interval
    c1: FloatArray
    c2: FloatArray
    c3: FloatArray
    cap: float  # [px^2] the cap on a sample's squared distance
    period: float  # [s] the right camera's median frame period
    lines: FloatArray  # (S, 3) the samples' epipolar lines in the right image, normalised
    first: IntArray  # (S,) the first right frame of a sample's bracket ...
    last: IntArray  # ... and the last
    marker: IntArray  # (S,) the sample's marker

    def residuals(self, offset: float) -> FloatArray:
        """Each sample's squared epipolar distance at ``offset``, over its noise variance [px^2]."""
        tr = self.tr
        s = self.s0 - offset
        j = np.minimum(np.searchsorted(tr, s, side="right") - 1, self.top)
        alpha = (s - tr[j]) / (tr[j + 1] - tr[j])
        at = self.base + j
        e = ((self.c3[at] * alpha + self.c2[at]) * alpha + self.c1[at]) * alpha + self.c0[at]
        # the interpolated point's noise variance, relative to one centroid's, plus the left one's:
        # dividing by it removes the pull toward mid-frame (where interpolation averages the noise)
        a2 = alpha * alpha
        a3 = a2 * alpha
        w0, w3 = 2 * a2 - alpha - a3, a3 - a2
        w1, w2 = 2 - 5 * a2 + 3 * a3, alpha + 4 * a2 - 3 * a3
        var = 0.25 * (w0 * w0 + w1 * w1 + w2 * w2 + w3 * w3) + 1.0
        result: FloatArray = e * e / var
        return result

    def cost(self, offset: float) -> float:
        """The mean capped residual at ``offset``."""
        r2 = self.residuals(offset)
        return float(np.minimum(r2, self.cap).sum()) / len(r2)


def _samples(
    tl: FloatArray, L: FloatArray, tr: FloatArray, R: FloatArray, F: FloatArray, lo: float, hi: float, outlier_px: float
) -> _Samples | None:
    """The samples a pass over the offsets [lo, hi] can use: right frames around them at every offset; or None."""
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
    missing = np.concatenate([np.zeros((1, R.shape[1]), np.intp), np.cumsum(~np.isfinite(R).all(axis=2), axis=0)])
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
    j_first = a[kk] + 1  # the first interval that may hold a sample's instant
    n_cand = int((b[kk] - a[kk] - 2).max())
    top = len(tr) - 3
    coefs = _distance_cubics(R, mm, lines, j_first, n_cand, top)
    return _Samples(
        tr,
        tl[rows],
        np.arange(len(kk)) * n_cand - j_first,
        top,
        coefs[:, 0].copy(),
        coefs[:, 1].copy(),
        coefs[:, 2].copy(),
        coefs[:, 3].copy(),
        float(outlier_px) ** 2,
        period,
        lines,
        a[kk],
        b[kk],
        mm,
    )


def _distance_cubics(
    R: FloatArray, mm: IntArray, lines: FloatArray, j_first: IntArray, n_cand: int, top: int
) -> FloatArray:
    """(S * C, 4) the cubics ``c0 .. c3`` of each sample's distance to its line, per sample and interval.

    Sample s (marker ``mm[s]``, normalised line ``lines[s]``) has the C = ``n_cand`` right intervals
    from ``j_first[s]`` on, none past ``top``; interval j is Catmull-Rom through right frames j - 1 .. j + 2.
    """
    j_cand = np.minimum(j_first[:, None] + np.arange(n_cand), top)  # (S, C)
    frames = j_cand[..., None] + np.arange(-1, 3)  # (S, C, 4)
    points = R[frames, mm[:, None, None]]  # (S, C, 4, 2)
    d = lines[:, None, None, 0] * points[..., 0] + lines[:, None, None, 1] * points[..., 1]  # (S, C, 4)
    coefs = 0.5 * np.stack(
        [
            2 * d[..., 1],
            d[..., 2] - d[..., 0],
            2 * d[..., 0] - 5 * d[..., 1] + 4 * d[..., 2] - d[..., 3],
            -d[..., 0] + 3 * d[..., 1] - 3 * d[..., 2] + d[..., 3],
        ],
        axis=-1,
    )
    coefs[..., 0] += lines[:, None, 2]
    result: FloatArray = coefs.reshape(-1, 4)
    return result


def _fit_coarse(
    tl: FloatArray,
    L: FloatArray,
    tr: FloatArray,
    R: FloatArray,
    F: FloatArray,
    lo: float,
    hi: float,
    outlier_px: float,
    tolerance: float,
) -> DelayFit | None:
    """The first pass of :func:`fit_delay`: a grid over [lo, hi], then golden-section search, the offset alone."""
    samples = _samples(tl, L, tr, R, F, lo, hi, outlier_px)
    if samples is None:
        return None
    cost = samples.cost
    offsets = np.linspace(lo, hi, _GRID)
    best = int(np.argmin([cost(float(o)) for o in offsets]))
    step = float(offsets[1] - offsets[0])
    x0, x3 = max(lo, float(offsets[best]) - step), min(hi, float(offsets[best]) + step)
    return DelayFit(
        offset_s=golden_section(cost, x0, x3, tolerance),
        uncertainty_s=math.inf,
        motion_px_s=math.nan,
        residual_px=math.nan,
        samples=len(samples.s0),
    )


def _fit_fine(
    tl: FloatArray,
    L: FloatArray,
    tr: FloatArray,
    R: FloatArray,
    F: FloatArray,
    lo: float,
    hi: float,
    outlier_px: float,
    tolerance: float,
) -> DelayFit | None:
    """The second pass of :func:`fit_delay`: parabolic steps to ``tolerance`` [s], with the fit's statistics.

    The steps start from the middle of [lo, hi], which must hold the minimum.
    """
    samples = _samples(tl, L, tr, R, F, lo, hi, outlier_px)
    if samples is None:
        return None
    cost, cap = samples.cost, samples.cap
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
    r2 = samples.residuals(offset)
    inliers = r2 < cap
    n = int(inliers.sum())
    j_min = cost(offset)
    # curvature of the cost at the fit -> standard error of the offset (Gauss-Newton)
    h = 0.05 * samples.period
    curvature = (cost(offset + h) - 2.0 * j_min + cost(offset - h)) / (h * h)
    sigma2 = float(np.mean(r2[inliers])) if n else cap
    uncertainty = math.sqrt(_CORRELATION * 2.0 * sigma2 / (n * curvature)) if n and curvature > 0 else math.inf
    # speed across the epipolar lines, from the right frames that bracket each sample's range (not
    # from neighbouring frames, whose centroid noise alone looks like motion)
    a, b, mm, lines = samples.first, samples.last, samples.marker, samples.lines
    span = tr[b] - tr[a]
    velocity = (R[b, mm] - R[a, mm]) / np.maximum(span, 1e-9)[:, None]
    across = velocity[:, 0] * lines[:, 0] + velocity[:, 1] * lines[:, 1]
    motion = float(np.sqrt(np.mean(across[inliers] ** 2))) if n else 0.0
    return DelayFit(
        offset_s=offset, uncertainty_s=uncertainty, motion_px_s=motion, residual_px=math.sqrt(sigma2), samples=n
    )
