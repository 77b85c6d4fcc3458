"""scripts/export_urdf.py through main(argv) and as a real subprocess."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import handpin
from handpin.cli.export_urdf import main
from handpin.shape.hand import HandShape
from handpin.synthetic.population import random_shape

SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "export_urdf.py"


def test_writes_a_loadable_urdf_with_the_chosen_arguments(tmp_path, capsys):
    out = tmp_path / "sub" / "hand.urdf"
    assert main(["--hand-length", "0.19", "--side", "left", "-o", str(out), "--summary"]) == 0
    model = pin.buildModelFromUrdf(str(out))
    assert model.nq == 27
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    wrist = data.oMf[model.getFrameId("wrist_pitch")].translation
    tip = data.oMf[model.getFrameId("middle_tip")].translation
    assert abs(((tip - wrist) ** 2).sum() ** 0.5 - 0.19) < 0.02 * 0.19
    assert data.oMf[model.getFrameId("thumb_tip")].translation[1] < 0  # left hand: thumb toward -y
    err = capsys.readouterr().err
    assert "wrote" in err and "thumb_ip" in err


def test_stdout_by_default(capsys):
    assert main([]) == 0
    assert capsys.readouterr().out.lstrip().startswith("<?xml")


@pytest.mark.parametrize(
    "argv, match",
    [
        (["--hand-length", "-0.2"], "--hand-length: expected a positive number"),
        (["--hand-length", "abc"], "--hand-length: expected a positive number"),
        (["--hand-length", "190"], "millimetres"),
        (["--side", "up"], "--side: invalid choice"),
        (["--marker-offset", "0.5"], "marker_offset"),
    ],
)
def test_bad_arguments_exit_2_with_one_line(argv, match, capsys):
    with pytest.raises(SystemExit) as exc:
        code = main(argv)
        raise SystemExit(code)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert match in err and len(err.splitlines()) == 1


def test_unwritable_path_exits_2(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["-o", str(blocker / "hand.urdf")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("export_urdf.py: error: cannot write") and len(err.splitlines()) == 1


def test_as_a_subprocess(tmp_path):
    ok = subprocess.run(
        [sys.executable, str(SCRIPT), "-o", str(tmp_path / "h.urdf")], capture_output=True, text=True, timeout=120
    )
    assert ok.returncode == 0 and (tmp_path / "h.urdf").stat().st_size > 10_000
    bad = subprocess.run([sys.executable, str(SCRIPT), "--side", "middle"], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr


def test_shape_file_gives_the_persons_urdf(tmp_path, capsys):
    shape = random_shape(np.random.default_rng(2), 0.18, "left")
    shape.save(tmp_path / "my_hand.yaml")
    out = tmp_path / "my_hand.urdf"
    assert main(["--shape", str(tmp_path / "my_hand.yaml"), "-o", str(out)]) == 0
    assert "shape" in capsys.readouterr().err
    model = pin.buildModelFromUrdf(str(out))
    ours = handpin.load_hand(shape=shape).model
    for a, b in zip(model.jointPlacements, ours.jointPlacements, strict=True):
        assert np.allclose(a.translation, b.translation, atol=1e-12)
    assert np.allclose(
        model.jointPlacements[model.getJointId("index_pip")].translation,
        [shape.digits["index"].lengths[0], 0, 0],
        atol=1e-12,
    )


@pytest.mark.parametrize(
    "text, extra, match",
    [
        ("side: right\n", [], "my_hand.yaml: hand_length is missing"),
        (None, ["--side", "left"], "side 'left' disagrees with the right hand's shape"),
        ("not: [valid\n", [], "my_hand.yaml: not a valid YAML file"),
    ],
)
def test_bad_shape_file_exits_2_with_one_line(tmp_path, capsys, text, extra, match):
    path = tmp_path / "my_hand.yaml"
    if text is None:
        HandShape.default().save(path)
    else:
        path.write_text(text)
    assert main(["--shape", str(path), "-o", str(tmp_path / "h.urdf")] + extra) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("export_urdf.py: error: ") and match in err and len(err.splitlines()) == 1
    assert main(["--shape", str(tmp_path / "none.yaml")]) == 2
    assert "cannot read the hand shape" in capsys.readouterr().err
