"""Compensation of the camera delay: one camera's centroids, or its candidate blobs, brought to another instant.

:func:`compensate` moves each marker's centroid along its own recent sightings (quadratic through two, linear
through one); :func:`compensate_candidates` moves each candidate blob through its own blobs of the frames before,
so a marker whose stereo pair failed in the frame before can still be checked at the other camera's instant.
The derivation is in ``docs/vision.md``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from collections.abc import Sequence

    from handpin.types import ArrayLike, BoolArray, FloatArray, IntArray
    from handpin.vision.candidate import CameraCandidates, Candidate

__all__ = ["compensate", "compensate_candidates"]


def _lagrange(t_target: float, t0: float, t1: FloatArray, t2: FloatArray) -> tuple[FloatArray, ...]:
    """Weights at ``t_target`` of the quadratic through samples at ``t0``, ``t1`` and ``t2`` [s] (per row)."""
    return (
        (t_target - t1) * (t_target - t2) / ((t0 - t1) * (t0 - t2)),
        (t_target - t0) * (t_target - t2) / ((t1 - t0) * (t1 - t2)),
        (t_target - t0) * (t_target - t1) / ((t2 - t0) * (t2 - t1)),
    )


def _bring(
    now: FloatArray,
    t_now: float,
    first: FloatArray,
    t_first: FloatArray,
    second: FloatArray,
    t_second: FloatArray,
    t_target: float,
) -> FloatArray:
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


def compensate(
    uv_now: ArrayLike,
    t_now: float,
    uv_history: ArrayLike,
    t_history: ArrayLike,
    t_target: float,
    max_horizon_s: float = math.inf,
) -> tuple[FloatArray, BoolArray]:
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
        now[moved] = _bring(
            now[moved],
            float(t_now),
            sightings[0][moved],
            t_seen[0][moved],
            sightings[1][moved],
            t_seen[1][moved],
            float(t_target),
        )
    return now, moved


def _mutual_nearest(a: FloatArray, b: FloatArray, max_step_px: float) -> tuple[IntArray, BoolArray]:
    """For each point of ``a`` (M, 2) its nearest in ``b`` (K, 2), and whether each is the other's, within the step."""
    d = np.hypot(a[:, None, 0] - b[None, :, 0], a[:, None, 1] - b[None, :, 1])  # (a, b)
    nearest, back = np.argmin(d, axis=1), np.argmin(d, axis=0)
    rows = np.arange(len(a))
    return nearest, (back[nearest] == rows) & (d[rows, nearest] <= max_step_px)


def compensate_candidates(
    now: CameraCandidates,
    t_now: float,
    before: Sequence[tuple[CameraCandidates, float]],
    t_target: float,
    max_step_px: float,
) -> tuple[CameraCandidates, tuple[tuple[bool, ...], ...]]:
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
        uv = _bring(
            a, float(t_now), b[nearest], np.full(m, float(t_first)), second, np.full(m, t_second), float(t_target)
        )
        accepted.append(
            tuple(
                dataclasses.replace(c, uv=(float(uv[i, 0]), float(uv[i, 1]))) if mutual[i] else c
                for i, c in enumerate(cands)
            )
        )
        moved.append(tuple(bool(x) for x in mutual))
    return dataclasses.replace(now, accepted=tuple(accepted)), tuple(moved)
