"""Temporal smoothing of the pose stream: the One Euro filter, and a jitter measure.

The One Euro filter (Casiez, Roussel & Vogel, CHI 2012) is a first-order
low-pass whose cutoff rises with the signal's speed: at rest a low cutoff
removes jitter, in motion a higher one removes lag. Its equations and the
tuning recipe are in ``docs/tracking.md``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Literal, overload

import numpy as np

from handpin.checks import is_real
from handpin.exceptions import InputError

if TYPE_CHECKING:
    from handpin.types import ArrayLike, BoolArray, FloatArray


class OneEuroFilter:
    """A One Euro filter over an array of independent channels (e.g. the 27 joint angles).

    Args:
        min_cutoff: cutoff frequency at zero speed [Hz] (> 0). Lower = less jitter, more lag.
        beta: speed coefficient [Hz per unit/s, i.e. 1/rad for angles] (>= 0): the
            cutoff rises by ``beta`` Hz for every unit/s of (filtered) speed.
        d_cutoff: cutoff of the low-pass on the speed estimate [Hz] (> 0).

    Call :meth:`filter` with each sample and its timestamp. The array shape is
    fixed by the first call (any shape; channels are the elements).

    Timestamps drive the filter, so frames may arrive at any rate; they must
    strictly increase (an InputError otherwise).

    Missing values (NaN): a NaN input channel gives NaN in the output for that
    sample and leaves the channel's state untouched. The next finite sample is
    filtered against the last estimate with ``dt`` spanning the gap, so a short
    gap is smoothed over and a long one (``dt`` >> 1 / cutoff) nearly passes
    through. A channel's first finite sample passes through unchanged, as does
    every channel's first sample after :meth:`reset`.
    """

    def __init__(self, min_cutoff: float = 1.0, beta: float = 0.0, d_cutoff: float = 1.0) -> None:
        for name, value, lowest in (
            ("min_cutoff", min_cutoff, "> 0 Hz"),
            ("beta", beta, ">= 0"),
            ("d_cutoff", d_cutoff, "> 0 Hz"),
        ):
            if not is_real(value) or (value < 0 if name == "beta" else value <= 0):
                raise InputError(f"OneEuroFilter {name} must be a finite number {lowest}, got {value!r}")
        self.min_cutoff = float(min_cutoff)
        self.beta = float(beta)
        self.d_cutoff = float(d_cutoff)
        self.reset()

    def __repr__(self) -> str:
        return f"OneEuroFilter(min_cutoff={self.min_cutoff}, beta={self.beta}, d_cutoff={self.d_cutoff})"

    def reset(self) -> None:
        """Forget the past: the next sample passes through unchanged."""
        self._shape: tuple[int, ...] | None = None  # None until the first sample
        self._x_hat: FloatArray = np.empty(0)  # (n,) filtered value
        self._x_prev: FloatArray = np.empty(0)  # (n,) last finite raw sample
        self._dx_hat: FloatArray = np.empty(0)  # (n,) filtered speed [unit/s]
        self._t_prev: FloatArray = np.empty(0)  # (n,) time of the channel's last finite sample [s], NaN = never
        self._t_last = -math.inf  # time of the last call [s]

    def filter(self, x: ArrayLike, t: float) -> FloatArray:
        """Filter one sample.

        Args:
            x: the sample, an array of the shape of the first call (float; NaN = missing).
            t: its timestamp [s], greater than the previous call's.

        Returns:
            The filtered sample, a new float64 array of the same shape.
        """
        sample = np.asarray(x, dtype=np.float64)
        t = float(t)
        if not math.isfinite(t):
            raise InputError(f"OneEuroFilter timestamp must be finite seconds, got {t!r}")
        if self._shape is None:
            self._shape = sample.shape
            n = sample.size
            self._x_hat = np.full(n, np.nan)
            self._x_prev = np.full(n, np.nan)
            self._dx_hat = np.zeros(n)
            self._t_prev = np.full(n, np.nan)
        elif sample.shape != self._shape:
            raise InputError(f"OneEuroFilter was started on shape {self._shape}, got a sample of shape {sample.shape}")
        elif not t > self._t_last:
            raise InputError(f"OneEuroFilter timestamps must increase: got t={t!r} s after t={self._t_last!r} s")
        self._t_last = t

        flat = sample.reshape(-1)
        valid = np.isfinite(flat)
        first = valid & np.isnan(self._t_prev)
        update = valid & ~first
        if update.all():  # the usual case: no gap, no new channel
            self._step(flat, t, slice(None))
        elif update.any():
            self._step(flat[update], t, update)
        if first.any():
            self._x_hat[first] = flat[first]
            self._x_prev[first] = flat[first]
            self._dx_hat[first] = 0.0
            self._t_prev[first] = t
        out = self._x_hat.copy()
        out[~valid] = np.nan
        return out.reshape(self._shape)

    __call__ = filter

    def _step(self, x: FloatArray, t: float, index: slice | BoolArray) -> None:
        """One filter step for the channels ``index`` (their finite samples ``x``)."""
        dt = t - self._t_prev[index]
        x_hat = self._x_hat[index]
        dx_hat = self._dx_hat[index]
        dx_hat = dx_hat + _alpha(self.d_cutoff, dt) * ((x - self._x_prev[index]) / dt - dx_hat)
        cutoff = self.min_cutoff + self.beta * np.abs(dx_hat)
        self._x_hat[index] = x_hat + _alpha(cutoff, dt) * (x - x_hat)
        self._dx_hat[index] = dx_hat
        self._x_prev[index] = x
        self._t_prev[index] = t


def _alpha(cutoff: float | FloatArray, dt: FloatArray) -> FloatArray:
    """Smoothing factor of a first-order low-pass with ``cutoff`` [Hz] over ``dt`` [s]."""
    return 1.0 / (1.0 + 1.0 / (2.0 * math.pi * cutoff * dt))


@overload
def jitter_rms_deg(q_series: ArrayLike, per_joint: Literal[False] = False) -> float: ...


@overload
def jitter_rms_deg(q_series: ArrayLike, per_joint: Literal[True]) -> FloatArray: ...


def jitter_rms_deg(q_series: ArrayLike, per_joint: bool = False) -> float | FloatArray:
    """RMS deviation of each joint angle from its mean over a window, in degrees.

    Meant for a window in which the hand rests: what is left is jitter.

    Args:
        q_series: (T, J) joint angles [rad], T >= 2 frames; NaN entries are skipped.
        per_joint: return the (J,) per-joint RMS instead of one number.

    Returns:
        The RMS over all joints and frames [deg] (a float), or (J,) [deg]
        (NaN for a joint with fewer than 2 finite frames).
    """
    q = np.asarray(q_series, dtype=np.float64)
    if q.ndim != 2 or q.shape[0] < 2:
        raise InputError(f"q_series must be (T, J) joint angles in rad with T >= 2 frames, got shape {q.shape}")
    finite = np.isfinite(q)
    counts = finite.sum(axis=0)
    if not np.any(counts >= 2):
        raise InputError("q_series has no joint with 2 or more finite frames")
    usable = counts >= 2
    mean = np.where(usable, np.where(finite, q, 0.0).sum(axis=0) / np.maximum(counts, 1), np.nan)
    sq = np.where(finite & usable, (q - mean) ** 2, 0.0)
    if per_joint:
        out = np.full(q.shape[1], np.nan)
        out[usable] = np.sqrt(sq.sum(axis=0)[usable] / counts[usable])
        return np.degrees(out)
    return float(np.degrees(np.sqrt(sq.sum() / counts[usable].sum())))
