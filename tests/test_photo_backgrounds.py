"""Real photographs (scikit-image's) behind the synthetic hand, through MJPG, vignetting and drift.

The validation's motorcycle photo stays out of the project's own scenes, so the validation stays a test.
"""

import cv2
import numpy as np
import pytest

import handpin
from handpin.io.capture import StereoFrame
from handpin.synthetic import SyntheticScene
from handpin.synthetic.camera_effects import CameraEffects, jpeg_roundtrip, vignette
from handpin.synthetic.images import photo_background, sample_photo
from handpin.tracker import Tracker, TrackerConfig
from handpin.vision.candidates import CandidateDetector
from handpin.vision.chroma import ChromaModel
from handpin.vision.colors import load_colors
from handpin.vision.marker_gate import MarkerGate

pytest.importorskip("skimage.data")  # the sample photos (a test extra)

PHOTOS = ("astronaut", "coffee", "chelsea", "rocket", "immunohistochemistry")
# (gain, blue, red) of the drift's range: auto exposure +-25 %, white balance +-12 %
SWEEP = ((1.0, 1.0, 1.0), (0.75, 1.12, 0.88), (1.25, 0.88, 1.12), (1.25, 1.12, 1.12), (0.75, 0.88, 0.88))


def _muted(image, sat_max):
    """The photo's colours with their saturation scaled to at most ``sat_max``: pastel, beige, muted, grey."""
    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV).astype(np.float32)
    hsv[..., 1] *= sat_max
    return cv2.cvtColor(np.clip(hsv, 0, 255).astype(np.uint8), cv2.COLOR_HSV2BGR)


def _camera(image, gain, blue, red):
    """The image as a drifting camera with a wide lens sends it as MJPG."""
    adjusted = cv2.transform(image, np.diag([gain * blue, gain, gain * red]))
    return jpeg_roundtrip(vignette(adjusted, 0.3), 85)


@pytest.mark.parametrize("name", PHOTOS)
def test_muted_surfaces_of_a_photo_never_become_coloured_markers(name):
    """A photo at saturation 0.3 (pastel, beige, skin-like, grey) gives no candidate of a coloured marker."""
    backdrop = photo_background(_muted(sample_photo(name), 0.3))
    gate = MarkerGate(0.01, 554.0)
    for setting in SWEEP:
        image = _camera(backdrop, *setting)
        for colors in (ChromaModel(), handpin.ColorLUT.default()):
            for _ in range(6):  # the adaptive model's balance and level settle
                colors.observe(image)
            found = CandidateDetector(colors, gate).detect(image)
            coloured = [c for k in range(1, 6) for c in found.accepted[k]]
            assert coloured == [], f"{name} {setting} {type(colors).__name__}: {coloured[:3]}"


def test_a_photo_backdrop_is_cut_to_the_image_and_shifted_for_the_right_camera():
    photo = sample_photo("coffee")  # 600 x 400: scaled up to cover 640 x 480
    left, right = photo_background(photo, (640, 480)), photo_background(photo, (640, 480), -12)
    assert left.shape == right.shape == (480, 640, 3)
    np.testing.assert_array_equal(left[:, :-12], right[:, 12:])
    with pytest.raises(handpin.InputError, match="backdrop photo"):
        photo_background(photo[..., 0])
    assert CameraEffects(jpeg_quality=85, vignetting=0.3).active
    with pytest.raises(handpin.InputError, match="jpeg_quality"):
        CameraEffects(jpeg_quality=0)


def _track_on_photo(name, seed, marker_offset):
    """A neutral hold and a slow flexion over a photo; per frame the triangulated markers and their error [m].

    The error of a marker placed from one image is its distance from the ray it was placed on.
    """
    scene_hand = handpin.load_hand(marker_offset=marker_offset)  # the beads' real size; the tracker's is nominal
    effects = CameraEffects(jpeg_quality=85, vignetting=0.3)
    scene = SyntheticScene(scene_hand, seed=seed, backdrop=sample_photo(name), effects=effects)
    tracker = Tracker(handpin.load_hand(), scene.rig, load_colors(), config=TrackerConfig(hold_frames=15))
    q0 = np.zeros(len(scene_hand.joint_names))
    flex = np.array([0.6 if j.endswith(("_mp_pitch", "_pip")) and not j.startswith("thumb") else 0.0
                     for j in scene_hand.joint_names])  # fmt: skip
    rows = []
    for i in range(40):
        q = q0 if i < 20 else q0 + flex * min(1.0, (i - 20) / 15.0)
        left, right, truth = scene.render(q, i, i / 30.0)
        tracker.step(StereoFrame(i, i / 30.0, left, right))
        s = tracker.stats
        error = np.linalg.norm(s.points_cam - truth.markers_camera, axis=1)
        # a marker placed from one image has the model's depth: it is the right blob when on the true marker's ray
        for k in np.flatnonzero(s.one):
            centre = scene.rig.centres[0 if s.seen_left[k] else 1]
            ray = (s.points_cam[k] - centre) / np.linalg.norm(s.points_cam[k] - centre)
            error[k] = np.linalg.norm(np.cross(truth.markers_camera[k] - centre, ray))
        both = truth.visible_left & truth.visible_right
        rows.append((tracker.registered, s.triangulated.copy(), error, both))
    return rows


# Known gaps (issue 18), kept as strict expected failures so that a fix shows: 8 mm beads on the astronaut lose
# the index ("too little in view"), 14 mm beads on the rocket lose wrist and thumb, and the white fur of the cat
# keeps the wrist from pairing. (The coffee photo's one wrong index during the flexion is gone since a filled-in
# marker the fit cannot meet is dropped.)
_GAPS = {
    "astronaut": "8 mm beads: index lost",
    "rocket": "14 mm beads: wrist and thumb lost",
    "chelsea": "wrist lost on white fur",
}
CASES = [
    pytest.param(n, i, 0.004 + 0.001 * i, marks=[pytest.mark.xfail(strict=True, reason=_GAPS[n])] if n in _GAPS else [])
    for i, n in enumerate(PHOTOS)
]


@pytest.mark.slow
@pytest.mark.parametrize(("name", "seed", "marker_offset"), CASES)
def test_markers_of_any_size_are_found_on_a_photo_and_none_is_taken_from_it(name, seed, marker_offset):
    rows = _track_on_photo(name, seed, marker_offset)
    assert rows[19][0], f"{name}: not registered after the 20-frame hold"
    wrong = [(i, k) for i, (_, tri, err, _) in enumerate(rows) for k in range(6) if tri[k] and err[k] > 0.01]
    assert wrong == [], f"{name}: markers taken from the photo (frame, marker): {wrong}"
    seen = sum(int((tri & both).sum()) for reg, tri, _, both in rows if reg)
    visible = sum(int(both.sum()) for reg, _, _, both in rows if reg)
    assert seen >= 0.95 * visible, f"{name}: {seen} of {visible} visible markers measured"


def test_the_markers_are_found_on_a_photo_through_mjpg(hand):
    rows = _track_on_photo("immunohistochemistry", 1, 0.006)  # 12 mm beads for a nominal 10 mm
    assert rows[19][0]
    assert all(not tri[k] or err[k] <= 0.01 for _, tri, err, _ in rows for k in range(6))
