"""The hand-like group: which of the markers' pairs form a hand, when nothing predicts where the markers are.

With no prediction the stereo assignment (:func:`~handpin.vision.assignment.assign`) takes, per marker, the
pair near the centre of the hand the pairs form (:func:`hand_center`), and with a template of the expected
pose the pairs that best fit it under a similarity (:func:`fit_template`). :func:`place_template` puts the
template onto the markers found, so the tracker knows where the others should be. The rules are in
``docs/tracking.md``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from handpin.types import ArrayLike, FloatArray, IntArray

__all__ = ["TEMPLATE_MAX_M", "TEMPLATE_OPTIONS", "fit_template", "hand_center", "place_template"]

TEMPLATE_OPTIONS = 4  # pairs per marker (nearest the hand's centre) tried against the template
TEMPLATE_MAX_M = 0.06  # a marker this far from where the template, fitted to the others, puts it is dropped


def hand_center(pts: FloatArray, mk: IntArray, span: float) -> FloatArray:
    """The centre of the hand that pairs form: their (P, 3) points ``pts`` [m], of the (P,) markers ``mk``.

    Every pair is tried as a seed: per marker the pair nearest it within
    ``span``; the seed gathering most markers (then the tightest group)
    wins; then twice the centre becomes the median of the group and the group
    is taken again around it.
    """
    d = np.linalg.norm(pts[:, None] - pts[None], axis=2)  # (S, P) seed -> pair
    markers = np.unique(mk).tolist()
    nearest = np.stack([np.where(mk == k, d, np.inf).min(axis=1) for k in markers])  # (M, S)
    within = nearest <= span
    count = within.sum(axis=0)
    spread = np.where(within, nearest, 0.0).sum(axis=0)
    center: FloatArray = pts[int(np.lexsort((spread, -count))[0])]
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


def fit_template(
    points: FloatArray, markers: IntArray, rows: IntArray, d: FloatArray, template: FloatArray
) -> tuple[dict[int, int], list[int]]:
    """Per marker the pair near the hand that best fits ``template``, and the markers dropped as unlike the hand.

    ``points``, ``markers``: (P, 3) [m] and (P,) of every pair; ``rows`` are the usable
    pairs near the hand, ``d`` their distances from its centre. Starts from each
    marker's pair nearest the centre; then, twice over the markers, each marker's
    pair is the one (of its ``TEMPLATE_OPTIONS`` nearest the centre) that gives the
    smallest similarity-fit residual with the others' current pairs. Last, while more
    than 3 remain and the fit of all leaves one more than a third of
    ``TEMPLATE_MAX_M`` off, the odd one out (the marker without which the others fit
    best) is dropped if it is more than ``TEMPLATE_MAX_M`` from where the template
    fitted to the others puts it, and the others' pairs are chosen again without it.

    Returns:
        ``{marker: pair}`` of the markers kept, and the markers dropped, in order.
    """
    options: dict[int, list[int]] = {}
    for k in np.unique(markers[rows]).tolist():
        mine = rows[markers[rows] == k]
        options[k] = [int(p) for p in mine[np.argsort(d[markers[rows] == k])][:TEMPLATE_OPTIONS]]
    choice = {k: tried[0] for k, tried in options.items()}
    dropped: list[int] = []
    if len(choice) >= 3:
        _descend(points, template, options, choice)
        # the odd one out: the marker whose absence fits the rest best (none is, while all fit the whole well: a
        # marker that far off leaves a large residual in the fit of all); the others are chosen again without it
        # (a wrong pair of it may have drawn another marker's choice to a wrong pair that fits it)
        while len(choice) > 3:
            odd = _odd_one_out(points, template, choice)
            if odd is None:
                break
            del choice[odd], options[odd]
            dropped.append(odd)
            _descend(points, template, options, choice)
    return choice, dropped


def _descend(points: FloatArray, template: FloatArray, options: dict[int, list[int]], choice: dict[int, int]) -> None:
    """Twice over the markers, each one's pair (in place) the one of its options that fits the others best."""
    for _ in range(2):
        for k, tried in options.items():
            if len(tried) > 1:
                fits = []
                for p in tried:
                    choice[k] = p
                    fits.append(float(_residuals(points[list(choice.values())], template[list(choice)]).sum()))
                choice[k] = tried[int(np.argmin(fits))]


def _odd_one_out(points: FloatArray, template: FloatArray, choice: dict[int, int]) -> int | None:
    """The marker of ``choice`` to drop: the one without which the others fit best, if far off; else None."""
    whole = _residuals(points[list(choice.values())], template[list(choice)])
    if whole.max() <= TEMPLATE_MAX_M / 3:
        return None
    best: tuple[float, int, float] | None = None  # (rest's RMS, marker, its distance)
    for k in choice:
        rest = {j: p for j, p in choice.items() if j != k}
        residual = _residuals(points[list(rest.values())], template[list(rest)], points[choice[k]], template[k])
        rms = float(np.sqrt(np.mean(residual[:-1] ** 2)))
        if best is None or rms < best[0]:
            best = (rms, k, float(residual[-1]))
    assert best is not None
    return None if best[2] <= TEMPLATE_MAX_M else best[1]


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


def _residuals(
    src: FloatArray, dst: FloatArray, extra_src: FloatArray | None = None, extra_dst: FloatArray | None = None
) -> FloatArray:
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
