"""The neutral-pose hold: unbroken still frames, and one spare marker when allowed."""

import numpy as np
import pytest

from handpin.exceptions import InputError
from handpin.registration.hold import NeutralHold


def test_neutral_hold_needs_unbroken_still_frames():
    rng = np.random.default_rng(1)
    base = rng.normal(size=(6, 3))
    hold = NeutralHold(frames=5, max_spread=0.004)
    for _ in range(4):
        assert not hold.add(base + rng.normal(0, 1e-4, (6, 3)))
    broken = base.copy()
    broken[2] = np.nan
    assert not hold.add(broken) and hold.collected == 0  # a lost marker restarts the hold
    results = [hold.add(base + rng.normal(0, 1e-4, (6, 3))) for _ in range(5)]
    assert results == [False] * 4 + [True]
    moving = NeutralHold(frames=5)
    assert not any(moving.add(base + 0.01 * i) for i in range(20))  # 1 cm per frame is not a hold
    with pytest.raises(InputError):
        NeutralHold(frames=0)


def test_neutral_hold_with_a_spare_marker_prefers_all_six():
    rng = np.random.default_rng(2)
    base = rng.normal(size=(6, 3))

    def frame(missing=(), jitter=None):
        points = base + rng.normal(0, 1e-4, (6, 3))
        points[list(missing)] = np.nan
        if jitter is not None:
            points[jitter] += rng.normal(0, 0.01, 3)
        return points

    # a marker lost in one frame: no restart, and the hold completes with all six once that frame left the window
    hold = NeutralHold(frames=5, spare=1)
    results = [hold.add(frame(missing=[2]))] + [hold.add(frame()) for _ in range(5)]
    assert results == [False] * 5 + [True] and hold.left_out is None and np.isfinite(hold.samples()).all()
    # a marker never seen: it waits half a hold more for it (5 // 2 frames), then settles for the other five
    hold = NeutralHold(frames=5, spare=1)
    results = [hold.add(frame(missing=[4])) for _ in range(7)]
    assert results == [False] * 6 + [True] and hold.left_out == 4 and hold.collected == 5
    samples = hold.samples()
    assert np.isnan(samples[:, 4]).all() and np.isfinite(np.delete(samples, 4, axis=1)).all()
    assert hold.why_left_out() == "not triangulated in 5 of the 5 frames of the hold"
    # a marker that is not still: the same
    hold = NeutralHold(frames=5, spare=1)
    results = [hold.add(frame(jitter=1)) for _ in range(7)]
    assert results == [False] * 6 + [True] and hold.left_out == 1 and np.isnan(hold.samples()[:, 1]).all()
    assert hold.why_left_out().startswith("not still in the hold: ")
    # two markers missing restart it; two not still never make a hold
    assert not hold.add(frame(missing=[0, 3])) and hold.collected == 0 and hold.left_out is None
    assert not any(hold.add(frame(jitter=[1, 5])) for _ in range(20))
    with pytest.raises(InputError, match="spare must be 0 or 1"):
        NeutralHold(spare=2)
