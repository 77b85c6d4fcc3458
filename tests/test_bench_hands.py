"""``benchmark.py hands``: its command line, its table's arithmetic, and a smoke run on two hands (slow)."""

import math

import pytest

from benchmarks import main
from benchmarks.hands import GOAL_CALIBRATED, ROWS, format_table, summarise


def _hand(default, coarse, calibrated, true, **flags):
    """One hand's results as measure_hand returns them, everything accepted or refused as it should be."""
    r = {"default": default, "coarse": coarse, "calibrated": calibrated, "true": true, "noise_mm": 1.0}
    r |= {"registered": True, "left_out": False, "calibrated_registered": True, "phase_check": True}
    r |= {"mirror_refused": True, "swap_refused": True, "problem": None, "calibrated_problem": None}
    r |= {"mirror_problem": "... use --side left", "swap_problem": "... --cams RIGHT LEFT"}
    return r | flags


def test_hands_is_a_benchmark_subcommand_with_its_options(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["hands", "--help"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    for option in ("--hands", "--spread", "--seed", "--quick", "--jobs", "--pixel-noise", "--off"):
        assert option in out


@pytest.mark.parametrize(
    ("argv", "named"),
    [(["--hands", "1"], "--hands"), (["--seconds", "3"], "--seconds"), (["--spread", "0.5"], "--spread")],
)
def test_hands_refuses_bad_options_in_one_line(capsys, argv, named):
    assert main(["hands", *argv]) == 2
    err = capsys.readouterr().err
    assert named in err and "\n" not in err.rstrip("\n")


def test_the_gap_closed_is_of_the_population_means_and_unregistered_hands_are_left_out():
    results = [
        _hand(10.0, 6.0, 4.0, 2.0),
        _hand(14.0, 8.0, 5.0, 4.0),
        _hand(30.0, math.nan, 9.0, 1.0, registered=False, mirror_refused=False),
    ]
    s = summarise(results)
    assert s["complete"] == 2 and s["registered"] == pytest.approx(2 / 3)
    assert s["mirror_refused"] == pytest.approx(2 / 3) and s["swap_refused"] == 1.0
    assert (s["default"], s["coarse"], s["calibrated"], s["true"]) == (12.0, 7.0, 4.5, 3.0)
    assert s["gap_coarse"] == pytest.approx(5 / 9) and s["gap_calibrated"] == pytest.approx(7.5 / 9)


def test_the_table_has_a_row_per_measure_and_says_which_goals_each_population_met():
    a = summarise([_hand(12.0, 7.0, 4.5, 3.0)])
    b = summarise([_hand(12.0, 10.0, 8.0, 3.0, swap_refused=False)])
    table = format_table({"random_shape": a, "joint_shape": b})
    lines = {line.split(" | ")[0].lstrip("| "): line for line in table.splitlines() if line.startswith("| ")}
    assert all(label in lines for _, label, _, _ in ROWS)
    assert lines["gap closed by calibrate.py hand"].endswith(f">= {GOAL_CALIBRATED:.0%} | yes / no |")
    assert "| 83% | 44% |" in lines["gap closed by calibrate.py hand"]
    assert lines["swapped cameras refused with the camera-order hint"].endswith("| yes / no |")
    assert "A: random_shape" in table and "B: joint_shape" in table


@pytest.mark.slow
def test_a_quick_run_on_two_hands_prints_the_table(capsys):
    assert main(["hands", "--quick", "--hands", "2", "--jobs", "1"]) == 0
    out = capsys.readouterr().out
    assert all(label in out for _, label, _, _ in ROWS)
    assert "registered from the neutral hold alone | 100% | 100% |" in out


@pytest.mark.slow
def test_a_hand_of_population_a_registers_from_its_hold_with_its_calibrated_shape():
    """Hand 9 of A (seed 0): the fit once took its neutral mismatch into the held joints (5.7 mm at the hold)."""
    import numpy as np

    from benchmarks import hands as H
    from handpin.model import load_hand
    from handpin.synthetic.population import natural_motion

    rng = np.random.default_rng([0, H.POPULATIONS.index("random_shape"), 8])  # as measure_hand draws it
    shape = H._shape("random_shape", rng, 0.2)
    true = load_hand(shape=shape)
    rig, cMm = H._placement(true, rng)
    n = int(round(H.HOLD * H.FPS))
    q = H._near_neutral(true, natural_motion(true, H.HOLD + 10.0, H.FPS, rng, neutral_hold=H.HOLD), n, rng, 2.0)
    markers, only_swapped = H._sighted(rig, H._camera_points(true, q, cMm), 0.2, rng)
    calibrated, passed, _ = H._calibrated(shape, rng, 0.2, False)
    registration, problem = H._register(calibrated, rig, (markers[:n], only_swapped[:n]), False)
    assert passed and registration is not None, problem
