"""HandShape: the default is today's model, the file round-trips, bad files are one-line errors.

And the model follows the shape: joint positions, segment lengths, skin and masses.
"""

import os
import pickle
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import handpin
from handpin.exceptions import InputError, ModelError
from handpin.model import KEYPOINT_NAMES, XACRO_PATH, render_urdf
from handpin.shape.hand import DIGITS, FINGERS, SEGMENTS, DigitShape, HandShape
from handpin.synthetic.population import random_shape

CUSTOM = random_shape(np.random.default_rng(3))


def _xacro_model(**args):
    """The Pinocchio model of the xacro rendered by xacro's Python API with these arguments."""
    import xacro

    doc = xacro.process_file(str(XACRO_PATH), mappings={k: str(v) for k, v in args.items()})
    return pin.buildModelFromXML(doc.toprettyxml(indent="  "))


def _frame_positions(model, q, names):
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    return np.array([data.oMf[model.getFrameId(n)].translation for n in names])


def _xacro_exe():
    exe = Path(sys.executable).parent / "xacro"
    return str(exe) if exe.exists() else shutil.which("xacro")


# -- the default is today's model ------------------------------------------------------


@pytest.mark.parametrize("hand_length, side", [(0.20, "right"), (0.17, "left")])
def test_default_shape_gives_the_model_of_the_xacro_without_a_shape(hand_length, side):
    hand = handpin.load_hand(hand_length, side)
    assert hand.shape == HandShape.default(hand_length, side) and hand.shape.is_default()
    plain = _xacro_model(hand_length=hand_length, side=side)  # no shape:= at all
    frames = [f.name for f in hand.model.frames]
    assert [f.name for f in plain.frames] == frames
    rng = np.random.default_rng(0)
    for q in [hand.neutral()] + [hand.random_q(rng) for _ in range(20)]:
        np.testing.assert_allclose(
            hand.keypoint_positions(q),
            _frame_positions(plain, q, [hand.model.frames[int(i)].name for i in hand.keypoint_frame_ids]),
            atol=1e-12,
        )
        np.testing.assert_allclose(
            _frame_positions(hand.model, q, frames), _frame_positions(plain, q, frames), atol=1e-12
        )
    for a, b in zip(hand.model.inertias, plain.inertias, strict=True):
        assert a.mass == pytest.approx(b.mass, rel=1e-12, abs=1e-15)


def test_default_mirrors_to_the_default_left_hand():
    assert HandShape.default(0.19).mirrored() == HandShape.default(0.19, "left")
    assert HandShape.default(0.19, "left").mirrored() == HandShape.default(0.19)
    assert CUSTOM.mirrored().mirrored() == CUSTOM


# -- the file ----------------------------------------------------------------------------


def test_save_and_load_round_trip_exactly(tmp_path):
    path = tmp_path / "my_hand.yaml"
    for shape in (HandShape.default(), CUSTOM, CUSTOM.mirrored(), CUSTOM.replace(marker_offset=1e-6)):
        shape.save(path)
        back = HandShape.load(path)
        assert back == shape and hash(back) == hash(shape)
        assert back.segment_lengths() == shape.segment_lengths()
    assert pickle.loads(pickle.dumps(CUSTOM)) == CUSTOM
    text = path.read_text()
    assert "side: right" in text and "digits:" in text and "%YAML" not in text  # plain YAML, no OpenCV header


def test_segment_lengths_name_the_models_links():
    lengths = CUSTOM.segment_lengths()
    assert len(lengths) == 15 and set(lengths) == {f"{d}_{s}" for d in DIGITS for s in SEGMENTS[d]}
    assert set(lengths) <= set(handpin.load_hand(shape=CUSTOM).frame_names)
    assert CUSTOM.dip_pip_ratios() == {f: CUSTOM.digits[f].dip_pip_ratio for f in FINGERS}


def _write(tmp_path, edit):
    """A shape file of CUSTOM with one line changed by ``edit`` (old, new), or text appended."""
    text = CUSTOM.to_yaml()
    old, new = edit
    if old is None:
        text += new
    else:
        assert old in text, old
        text = text.replace(old, new, 1)
    path = tmp_path / "my_hand.yaml"
    path.write_text(text)
    return path


def _line(shape, name, key):
    """The YAML line of a digit's key as CUSTOM.to_yaml writes it."""
    values = getattr(shape.digits[name], key)
    from handpin.shape._fields import yaml_float

    return f"    {key}: [{', '.join(map(yaml_float, values))}]"


LENGTHS = _line(CUSTOM, "index", "lengths")
INDEX_BASE = _line(CUSTOM, "index", "base")
THUMB_BASE = _line(CUSTOM, "thumb", "base")


@pytest.mark.parametrize(
    "edit, match",
    [
        (
            (LENGTHS, LENGTHS.replace("[", "[-0.02, ").rsplit(",", 1)[0] + "]"),
            r"digits\.index\.lengths\[0\] must be a positive number of metres, got -0\.02",
        ),
        ((LENGTHS, "    lengths: [0.05, 0.0, 0.02]"), r"digits\.index\.lengths\[1\] must be a positive number"),
        (
            (LENGTHS, "    lengths: [0.05, abc, 0.02]"),
            r"digits\.index\.lengths\[1\] must be a number of metres, got 'abc'",
        ),
        ((LENGTHS, "    lengths: [0.05, 2e-2, 0.02]"), r"digits\.index\.lengths\[1\] .*write 1\.0e-3"),
        ((LENGTHS, "    lengths: [0.05, 0.02]"), r"digits\.index\.lengths must be a list of 3 numbers"),
        ((LENGTHS, "    lengths: [0.05, 0.2, 0.02]"), r"digits\.index\.lengths\[1\] \(index middle\) must be between"),
        ((INDEX_BASE, "    base: [0.2, 0.02, 0.0]"), r"digits\.index\.base\[0\] must lie within the palm"),
        (
            (THUMB_BASE, "    base: [0.015, -0.018, 0.0]"),
            r"digits\.thumb\.base\[1\] .*a left hand's value\? side is right",
        ),
        (("side: right", "side: up"), r"side must be one of \('right', 'left'\), got 'up'"),
        (("hand_length: ", "hand_length: 190 #"), r"hand_length must be .* got 190 \(did you give millimetres\?\)"),
        (("marker_offset: ", "marker_offset: true #"), r"marker_offset must be a number of metres .* got True"),
        (("forearm_length: ", "forearm_length: -1 #"), r"forearm_length must be a number of metres in \(0, 1"),
        ((None, "colour: red\n"), r"colour is not a field of a hand shape \(expected side, hand_length"),
        (("  ring:", "  pinky:"), r"digits\.pinky is not a field of a hand shape \(expected thumb, index"),
        (("    dip_pip_ratio", "    dip_pip_rate"), r"digits\.thumb\.dip_pip_rate is not a field"),
        (
            ("    dip_pip_ratio: 0", "    dip_pip_ratio: 3.0 #"),
            r"digits\.thumb\.dip_pip_ratio must be a number between 0",
        ),
        (("forearm_length: ", "#"), r"forearm_length is missing"),
        ((INDEX_BASE, ""), r"digits\.index\.base is missing"),
        (("side: right", "side: [right"), r"not a valid YAML file \(line \d+\)"),
        # xacro's unit tags are refused whether or not xacro has registered them with PyYAML yet
        (("marker_offset: ", "marker_offset: !millimeters 5 #"), r"not a valid YAML file .*'!millimeters'"),
    ],
)
def test_bad_values_are_one_line_errors_naming_file_and_field(tmp_path, edit, match):
    path = _write(tmp_path, edit)
    with pytest.raises(InputError, match=match) as exc:
        HandShape.load(path)
    message = str(exc.value)
    assert message.startswith(f"{path}: ") and len(message.splitlines()) == 1


def test_a_file_that_is_missing_or_not_a_shape(tmp_path):
    with pytest.raises(ModelError, match=r"cannot read the hand shape .*nope\.yaml"):
        HandShape.load(tmp_path / "nope.yaml")
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    with pytest.raises(ModelError, match=r"list\.yaml: expected a mapping of side, hand_length"):
        HandShape.load(tmp_path / "list.yaml")
    with pytest.raises(ModelError, match="must be a HandShape or the path"):
        handpin.load_hand(shape=42)


def test_shapes_built_in_code_are_checked_too():
    with pytest.raises(ModelError, match=r"lengths\[2\] must be a positive number of metres, got 0"):
        DigitShape((0.09, 0.02, 0.0), (0.05, 0.03, 0))
    with pytest.raises(ModelError, match=r"digits\.index\.lengths\[0\] must be a positive"):
        CUSTOM.with_digit("index", lengths=(-0.05, 0.03, 0.02))
    with pytest.raises(ModelError, match=r"digits\.little is missing"):
        CUSTOM.replace(digits={d: CUSTOM.digits[d] for d in DIGITS[:-1]})
    with pytest.raises(ModelError, match="side must be"):
        HandShape.default(0.2, "up")


# -- the model follows the shape ---------------------------------------------------------


def _in_palm(hand, q, points):
    oMp = hand.frame_placement(q, "palm")
    return (points - oMp.translation) @ oMp.rotation


RAISED = CUSTOM.with_digit("thumb", base=(*CUSTOM.digits["thumb"].base[:2], -0.006)).with_digit(
    "ring", base=(*CUSTOM.digits["ring"].base[:2], 0.003)
)  # bases off the palm plane


@pytest.mark.parametrize(
    "shape", [CUSTOM, CUSTOM.mirrored(), random_shape(np.random.default_rng(4), 0.16, "left"), RAISED]
)
def test_the_model_has_the_shapes_joint_positions_and_segment_lengths(shape):
    hand = handpin.load_hand(shape=shape)
    assert hand.shape == shape and hand.side == shape.side and hand.hand_length == shape.hand_length
    q = hand.neutral()
    kp = dict(zip(KEYPOINT_NAMES, _in_palm(hand, q, hand.keypoint_positions(q)), strict=True))
    chains = {
        "thumb": ("thumb_cm", "thumb_mp", "thumb_ip", "thumb_tip"),
        **{f: (f"{f}_mp", f"{f}_pip", f"{f}_dip", f"{f}_tip") for f in FINGERS},
    }
    for digit, names in chains.items():
        np.testing.assert_allclose(kp[names[0]], shape.digits[digit].base, atol=1e-12)
        bones = [np.linalg.norm(kp[b] - kp[a]) for a, b in zip(names, names[1:], strict=False)]
        np.testing.assert_allclose(bones, shape.digits[digit].lengths, atol=1e-12)
    np.testing.assert_allclose(hand.forearm_length, shape.forearm_length, atol=1e-12)


def test_skin_and_mass_follow_the_lengths():
    default, custom = handpin.load_hand(), handpin.load_hand(shape=CUSTOM)
    for name, length in CUSTOM.segment_lengths().items():
        ratio = length / default.shape.segment_lengths()[name]
        a = default.model.inertias[default.model.frames[default.frame_id(name)].parentJoint]
        b = custom.model.inertias[custom.model.frames[custom.frame_id(name)].parentJoint]
        extra = 2e-6 if name.endswith("_distal") else 0.0  # the body of a distal bone holds its tip and marker
        assert b.mass - extra == pytest.approx((a.mass - extra) * ratio, rel=1e-9), name
        # the bone's skin cylinder ends where its rounded end begins, the end sphere at the next joint
        geoms = [g for g in custom.visual_model.geometryObjects if g.name.startswith(name + "_")]
        cylinder = next(g for g in geoms if "Cylinder" in type(g.geometry).__name__)
        sphere = next(g for g in geoms if "Sphere" in type(g.geometry).__name__)
        assert cylinder.geometry.halfLength * 2 + sphere.geometry.radius == pytest.approx(length, rel=1e-12), name


def test_load_hand_with_a_shape_file_and_its_argument_checks(tmp_path):
    path = tmp_path / "my_hand.yaml"
    CUSTOM.save(path)
    hand = handpin.load_hand(shape=path)
    assert hand.shape == CUSTOM and "own shape" in repr(hand)
    assert handpin.load_hand(shape=str(path), side="right", hand_length=CUSTOM.hand_length).shape == CUSTOM
    moved = handpin.load_hand(shape=path, forearm_length=0.3, marker_offset=0.0)  # these replace the file's
    assert moved.forearm_length == pytest.approx(0.3) and moved.marker_offset == 0.0
    assert moved.shape.digits == CUSTOM.digits
    with pytest.raises(ModelError, match=r"side 'left' disagrees with the right hand's shape of .*my_hand\.yaml"):
        handpin.load_hand(side="left", shape=path)
    with pytest.raises(ModelError, match=r"hand_length 0\.17 disagrees with the shape"):
        handpin.load_hand(0.17, shape=CUSTOM)
    bad = _write(tmp_path, ("side: right", "side: up"))
    with pytest.raises(ModelError, match=r"my_hand\.yaml: side must be"):
        handpin.load_hand(shape=bad)


def test_rendering_is_cached_per_shape_value():
    handpin.load_hand(shape=CUSTOM)
    before = render_urdf.cache_info()
    same = random_shape(np.random.default_rng(3))  # equal values, a different object
    assert same == CUSTOM and same is not CUSTOM
    handpin.load_hand(shape=same)
    mid = render_urdf.cache_info()
    assert mid.hits == before.hits + 1 and mid.misses == before.misses
    handpin.load_hand(shape=CUSTOM.with_digit("index", dip_pip_ratio=0.6))  # another shape: rendered anew
    assert render_urdf.cache_info().misses == mid.misses + 1


# -- the xacro command -------------------------------------------------------------------


def test_xacro_command_renders_the_shape_file(tmp_path):
    exe = _xacro_exe()
    assert exe, "the xacro command comes with the xacro package"
    CUSTOM.save(tmp_path / "my_hand.yaml")
    # a relative path, as a user types it in the folder of the file
    env = dict(os.environ, PWD=str(tmp_path))
    out = subprocess.run(
        [exe, str(XACRO_PATH), "shape:=my_hand.yaml"],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=tmp_path,
        env=env,
        check=True,
    ).stdout
    model = pin.buildModelFromXML(out)
    ours = handpin.load_hand(shape=CUSTOM)
    frames = [f.name for f in ours.model.frames]
    rng = np.random.default_rng(5)
    for q in (ours.neutral(), ours.random_q(rng), ours.random_q(rng)):
        np.testing.assert_allclose(
            _frame_positions(model, q, frames), _frame_positions(ours.model, q, frames), atol=1e-12
        )
    bad = subprocess.run(
        [exe, str(XACRO_PATH), f"shape:={tmp_path / 'my_hand.yaml'}", "side:=left"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert bad.returncode != 0 and "disagrees with the shape file's side" in bad.stderr
