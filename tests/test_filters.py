"""One Euro filter: known answers for constants, noise, ramps and timestamps; the jitter measure."""

from __future__ import annotations

import math

import numpy as np
import pytest

from handpin.exceptions import InputError
from handpin.filters import OneEuroFilter, jitter_rms_deg


def run(filt, xs, ts):
    return np.array([filt.filter(x, t) for x, t in zip(xs, ts, strict=True)])


def irregular_times(n, rate=30.0, seed=0):
    """Timestamps at ``rate`` with +-30 % jitter in dt, like a real camera."""
    rng = np.random.default_rng(seed)
    return np.cumsum(rng.uniform(0.7, 1.3, n) / rate)


def test_a_constant_signal_passes_unchanged_and_the_first_sample_passes_through():
    rng = np.random.default_rng(0)
    c = rng.uniform(-1, 1, 27)
    filt = OneEuroFilter(min_cutoff=0.5, beta=2.0)
    out = run(filt, [c] * 50, irregular_times(50))
    np.testing.assert_array_equal(out[0], c)
    np.testing.assert_allclose(out, np.tile(c, (50, 1)), rtol=0, atol=1e-15)


def test_white_noise_at_rest_is_attenuated_as_a_first_order_low_pass_predicts():
    rng = np.random.default_rng(1)
    n, rate, fc = 3000, 30.0, 1.0
    noise = rng.normal(0.0, 0.01, (n, 27))  # 0.01 rad ~ 0.6 deg
    out = run(OneEuroFilter(min_cutoff=fc, beta=0.0), 0.3 + noise, np.arange(n) / rate)
    a = 1 / (1 + 1 / (2 * math.pi * fc / rate))
    expected = math.sqrt(a / (2 - a))  # variance gain of y = y + a (x - y) on white noise: 0.31
    ratio = (out[100:] - 0.3).std() / noise[100:].std()
    assert ratio == pytest.approx(expected, rel=0.05)
    assert jitter_rms_deg(out[100:]) < 0.35 * jitter_rms_deg(0.3 + noise[100:])


@pytest.mark.parametrize("beta", [0.0, 2.0, 10.0])
def test_a_ramp_is_followed_with_the_lag_the_cutoff_predicts(beta):
    slope, fc = 0.5, 1.0  # [rad/s], [Hz]
    ts = irregular_times(240, rate=60.0)  # 4 s, irregular frames
    xs = slope * ts[:, None] * np.ones(27)
    out = run(OneEuroFilter(min_cutoff=fc, beta=beta), xs, ts)
    lag = xs[-1] - out[-1]
    # Steady state of the 1st-order filter on a ramp, whatever the dt: slope / (2 pi cutoff).
    np.testing.assert_allclose(lag, slope / (2 * math.pi * (fc + beta * slope)), rtol=0.01)


def test_larger_beta_means_smaller_lag():
    ts = np.arange(120) / 30.0
    xs = 1.0 * ts[:, None]
    lags = [float(xs[-1, 0] - run(OneEuroFilter(min_cutoff=1.0, beta=b), xs, ts)[-1, 0]) for b in (0.0, 1.0, 10.0)]
    assert lags[0] > 1.9 * lags[1] and lags[1] > 5 * lags[2] > 0


def test_dt_comes_from_the_timestamps():
    fc = 1.0
    for dt in (0.01, 0.1, 0.5):
        filt = OneEuroFilter(min_cutoff=fc, beta=0.0)
        filt.filter(np.zeros(3), 7.0)
        step = filt.filter(np.ones(3), 7.0 + dt)
        np.testing.assert_allclose(step, 1 / (1 + 1 / (2 * math.pi * fc * dt)))


def test_nan_gives_nan_keeps_the_state_and_other_channels_are_unaffected():
    filt = OneEuroFilter(min_cutoff=1.0, beta=0.0)
    ref = OneEuroFilter(min_cutoff=1.0, beta=0.0)
    ts = np.arange(6) / 30.0
    xs = np.array([[0.0, 0.0, np.nan]] + [[1.0, 1.0, 2.0]] * 5)
    xs[2:4, 1] = np.nan  # channel 1 lost for two frames
    out = run(filt, xs, ts)
    clean = run(ref, xs[:, :1], ts)
    np.testing.assert_array_equal(out[:, 0], clean[:, 0])  # channel 0 as if alone
    assert np.isnan(out[2:4, 1]).all()
    # Back after the gap: one step from the last estimate with dt spanning the gap (3 frames).
    a_gap = 1 / (1 + 1 / (2 * math.pi * 1.0 * 3 / 30.0))
    assert out[4, 1] == pytest.approx(out[1, 1] + a_gap * (1.0 - out[1, 1]))
    assert np.isnan(out[0, 2]) and out[1, 2] == 2.0  # first finite sample of channel 2 passes through


def test_reset_forgets_the_past_and_shapes_are_any():
    filt = OneEuroFilter()
    filt.filter(np.zeros((6, 3)), 0.0)
    assert filt.filter(np.ones((6, 3)), 0.1).max() < 1.0
    filt.reset()
    np.testing.assert_array_equal(filt.filter(np.full(4, 2.0), 0.0), np.full(4, 2.0))  # new shape, t again


def test_refusals():
    filt = OneEuroFilter()
    filt.filter(np.zeros(27), 1.0)
    with pytest.raises(InputError, match=r"timestamps must increase: got t=1.0 s after t=1.0 s"):
        filt.filter(np.zeros(27), 1.0)
    with pytest.raises(InputError, match=r"started on shape \(27,\), got a sample of shape \(26,\)"):
        filt.filter(np.zeros(26), 2.0)
    with pytest.raises(InputError, match="min_cutoff must be a finite number > 0 Hz"):
        OneEuroFilter(min_cutoff=0.0)
    with pytest.raises(InputError, match="beta must be a finite number >= 0"):
        OneEuroFilter(beta=-1.0)


def test_jitter_rms_deg_known_answers():
    q = np.zeros((10, 3))
    q[:, 0] = 0.2 + 0.01 * np.array([1, -1] * 5)  # +-0.01 rad about 0.2: RMS 0.01 rad
    q[:, 2] = np.radians(np.arange(10.0))  # a sweep, RMS deviation sqrt(8.25) deg
    per_joint = jitter_rms_deg(q, per_joint=True)
    np.testing.assert_allclose(per_joint, [math.degrees(0.01), 0.0, math.sqrt(8.25)])
    assert jitter_rms_deg(q) == pytest.approx(math.sqrt((math.degrees(0.01) ** 2 + 8.25) / 3))
    q[3, 0] = np.nan  # skipped, not propagated
    assert math.isfinite(jitter_rms_deg(q))
    with pytest.raises(InputError, match=r"\(T, J\) .* T >= 2 frames, got shape \(1, 27\)"):
        jitter_rms_deg(np.zeros((1, 27)))
