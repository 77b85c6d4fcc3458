"""Blender's own BVH importer reads the BVH output: every joint a bone, every frame, the model's joint positions.

Runs Debian's ``blender`` headless (skipped when it is not on PATH, as on CI): the Blender-side
script below imports the file with ``bpy.ops.import_anim.bvh`` and prints what Blender made of it
as one JSON line; the test compares that with the file and with the model's forward kinematics.
"""

import json
import re
import shutil
import subprocess

import numpy as np
import pytest

import handpin
from handpin.io.bvh import BvhSink, BvhSkeleton
from handpin.io.frame import FrameRecord
from handpin.io.metadata import header_record

BLENDER = shutil.which("blender")
pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(BLENDER is None, reason="no `blender` on PATH (Debian: apt-get install blender)"),
]

TOLERANCE = 0.5e-3  # [m] the bar (Blender works in float32: about 0.1 um here)
FPS = 25.0
MARK = "HANDPIN-BLENDER-JSON "
# Blender's importer turns a Y-up file into its Z-up world by default (forward -Z, up Y): p_blender = C p_bvh.
DEFAULT_AXES = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])

# Runs inside Blender (its own Python; only bpy and the standard library).
PROBE = r"""
import builtins, json, sys
import bpy

_open = builtins.open


def _open_without_u(file, mode="r", *args, **kwargs):  # Blender 3.4's importer opens with 'rU' (gone in 3.11)
    return _open(file, mode.replace("U", ""), *args, **kwargs)


builtins.open = _open_without_u
config = json.loads(sys.argv[sys.argv.index("--") + 1])
scene = bpy.context.scene
out = {}
for label, axes in config["imports"].items():
    before = {o.name for o in bpy.data.objects}
    result = bpy.ops.import_anim.bvh(
        filepath=config["path"], rotate_mode="NATIVE", update_scene_fps=True, **axes
    )
    (arm,) = [o for o in bpy.data.objects if o.name not in before]
    action = arm.animation_data.action
    got = {
        "result": sorted(result),
        "type": arm.type,
        "bones": [[b.name, b.parent.name if b.parent else None] for b in arm.data.bones],
        "frame_range": list(action.frame_range),
        "keyframes": sorted({len(c.keyframe_points) for c in action.fcurves}),
        "fps": scene.render.fps / scene.render.fps_base,
        "heads": {},
        "tails": {},
    }
    for frame in config["frames"]:
        scene.frame_set(frame)
        pose = arm.evaluated_get(bpy.context.evaluated_depsgraph_get()).pose
        world = arm.matrix_world
        got["heads"][frame] = {b.name: list(world @ b.head) for b in pose.bones}
        got["tails"][frame] = {b.name: list(world @ b.tail) for b in pose.bones if not b.children}
    out[label] = got
print("HANDPIN-BLENDER-JSON " + json.dumps(out), flush=True)
"""


def blender_import(path, frames, imports):
    """What Blender's importer makes of ``path``: per import (label -> axis options), bones, frames, positions."""
    config = {"path": str(path), "frames": list(frames), "imports": imports}
    argv = [BLENDER, "--background", "--factory-startup", "--python-exit-code", "1", "--python-expr", PROBE]
    proc = subprocess.run([*argv, "--", json.dumps(config)], capture_output=True, text=True, timeout=240)
    lines = [line for line in proc.stdout.splitlines() if line.startswith(MARK)]
    assert proc.returncode == 0 and len(lines) == 1, f"blender: {proc.returncode}\n{proc.stdout}\n{proc.stderr}"
    return json.loads(lines[0][len(MARK) :])


def _record(hand, k, q, registered):
    return FrameRecord(
        frame=k,
        t=k / FPS,
        q=q,
        joint_names=hand.joint_names,
        markers=np.full((6, 3), np.nan),
        marker_error=np.full(6, np.nan),
        registered=registered,
    )


def write_run(hand, path, seed):
    """A short run through the project's BVH sink: rest before registration, the limits, random poses."""
    rng = np.random.default_rng(seed)
    qs = [np.zeros(hand.nq), hand.upper, hand.lower, *rng.uniform(hand.lower, hand.upper, size=(9, hand.nq))]
    with BvhSink(path) as sink:
        sink.start(header_record(hand, fps=FPS))
        sink.write(_record(hand, 0, np.full(hand.nq, np.nan), registered=False))
        for k, q in enumerate(qs, start=1):
            sink.write(_record(hand, k, q, registered=True))
    return [np.zeros(hand.nq), *qs]


def expected_positions(hand, q):
    """Bone name -> (head, tail or None): the joint keypoints (the elbow at the origin), the tips as tails."""
    keypoints = {"elbow": np.zeros(3), **hand.keypoints(q)}
    out = {}
    for joint in BvhSkeleton(hand).joints:
        tip = joint.name.replace("_dip", "_tip").replace("thumb_ip", "thumb_tip") if joint.end_site else None
        out[joint.name] = (keypoints[joint.name], None if tip is None else keypoints[tip])
    return out


@pytest.mark.parametrize(
    "make", [lambda: handpin.load_hand(), lambda: handpin.load_hand(0.17, "left")], ids=["default", "left-0.17"]
)
def test_blender_imports_every_joint_as_a_bone_every_frame_at_the_models_forward_kinematics(make, tmp_path):
    hand = make()
    path = tmp_path / "hand.bvh"
    qs = write_run(hand, path, seed=5)
    text = path.read_text()
    file_joints = re.findall(r"^\s*(?:ROOT|JOINT) (\S+)$", text, flags=re.MULTILINE)
    frames = int(re.search(r"^Frames: (\d+)$", text, flags=re.MULTILINE).group(1))
    assert frames == len(qs)
    skeleton = BvhSkeleton(hand)
    parents = {j.name: None if j.parent is None else skeleton.joints[j.parent].name for j in skeleton.joints}
    sampled = range(1, frames + 1)  # Blender frame f is the file's motion line f - 1
    got = blender_import(path, sampled, {"model_axes": {"axis_forward": "Y", "axis_up": "Z"}, "default_axes": {}})
    for label, axes in (("model_axes", np.eye(3)), ("default_axes", DEFAULT_AXES)):
        blender = got[label]
        assert blender["result"] == ["FINISHED"] and blender["type"] == "ARMATURE"
        assert [name for name, _ in blender["bones"]] == file_joints  # every joint a bone, same names, file order
        assert dict(blender["bones"]) == parents
        assert blender["frame_range"] == [1.0, float(frames)] and blender["keyframes"] == [frames]
        assert blender["fps"] == pytest.approx(FPS)
        worst = 0.0
        for f, q in zip(sampled, qs, strict=True):
            heads, tails = blender["heads"][str(f)], blender["tails"][str(f)]
            assert set(heads) == set(file_joints)
            assert set(tails) == {n for n in file_joints if n.endswith(("_dip", "_ip"))}  # the End Sites
            for name, (head, tip) in expected_positions(hand, q).items():
                worst = max(worst, float(np.linalg.norm(np.array(heads[name]) - axes @ head)))
                if tip is not None:
                    worst = max(worst, float(np.linalg.norm(np.array(tails[name]) - axes @ tip)))
        assert worst < TOLERANCE, f"{label}: Blender's bones are {worst * 1000:.3f} mm from the model's joints"
