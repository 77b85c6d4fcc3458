"""``benchmark.py unseen``: its error arithmetic on tiny cases, its registration, its command line, a smoke run."""

import numpy as np
import pytest

from benchmarks import main
from benchmarks.unseen import SIX, TYPES, Recording, joint_errors, measure, neutral_registration
from handpin.ik.priors import Priors, rest_pose
from handpin.model import KEYPOINT_NAMES, load_hand


def _moved(names, mm, frames=2):
    """(frames, 21, 3) truth at zero and an estimate with ``names`` moved ``mm`` along x."""
    truth = np.zeros((frames, len(KEYPOINT_NAMES), 3))
    est = truth.copy()
    for n in names:
        est[:, KEYPOINT_NAMES.index(n), 0] = mm * 1e-3
    return est, truth


def test_the_unseen_error_is_the_mean_over_the_fifteen_other_keypoints():
    assert len(SIX) + sum(len(v) for v in TYPES.values()) == len(KEYPOINT_NAMES)
    est, truth = _moved(["index_pip", "thumb_ip"], 15.0)
    err = joint_errors(est, truth)
    assert err["unseen"] == pytest.approx(2.0)  # 2 x 15 mm over 15 keypoints
    assert err["PIP"] == pytest.approx(15.0 / 4) and err["thumb"] == pytest.approx(5.0)
    assert err["MP"] == err["DIP"] == err["tips"] == 0.0


def test_the_targets_errors_count_as_tips_not_unseen():
    est, truth = _moved(["thumb_tip", "wrist"], 10.0)
    err = joint_errors(est, truth)
    assert err["tips"] == pytest.approx(2.0)  # the five tips, the wrist not among them
    assert err["unseen"] == 0.0


def test_the_neutral_registration_undoes_a_known_rigid_motion():
    hand = load_hand()
    angle = 0.4
    R = np.array([[np.cos(angle), -np.sin(angle), 0.0], [np.sin(angle), np.cos(angle), 0.0], [0.0, 0.0, 1.0]])
    t = np.array([0.1, -0.2, 0.6])
    model = hand.keypoint_positions(hand.neutral())
    camera = (model - t) @ R  # p_model = R p_cam + t
    registration = neutral_registration(hand, np.stack([camera, camera]))
    np.testing.assert_allclose(registration.apply(camera), model, atol=1e-9)


def test_a_recording_of_the_model_at_its_rest_pose_is_tracked_with_its_own_shape():
    hand = load_hand()
    q = np.tile(rest_pose(hand, Priors()), (30, 1))  # at the priors' centre the six targets' null space is right
    q[:10] = 0.0  # the neutral hold
    kp = np.array([hand.keypoint_positions(qi) for qi in q])
    result = measure(Recording("model", kp, None, 10, "right", hand.shape), "keypoints")
    assert result["true"]["unseen"] < 0.5 and result["true"]["tips"] < 0.5


def test_unseen_is_a_benchmark_subcommand_with_its_options(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["unseen", "--help"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    for option in ("--hands", "--seed", "--seconds", "--noise", "--targets", "--validation"):
        assert option in out


@pytest.mark.parametrize(
    ("argv", "named"),
    [(["--hands", "101"], "--hands"), (["--seconds", "6"], "--seconds"), (["--noise", "-1"], "--noise")],
)
def test_unseen_refuses_bad_options_in_one_line(capsys, argv, named):
    assert main(["unseen", *argv]) == 2
    err = capsys.readouterr().err
    assert named in err and "\n" not in err.rstrip("\n")


def test_one_hand_without_validation_scenes_prints_its_table(capsys, tmp_path):
    assert main(["unseen", "--hands", "1", "--seconds", "7", "--validation", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "no validation scenes" in out
    assert out.count("| hand 1 |") == 3 and "| mean | fitted |" in out
