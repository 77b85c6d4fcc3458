"""Annotated candidate images: what handpin.vision.debug draws, and ``track.py --debug-images``."""

import re
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from handpin.cli.track import main
from handpin.vision.candidate import CameraCandidates, Candidate
from handpin.vision.debug import MARKER_BGR, REJECTED_BGR, draw_candidates, draw_stereo

THUMB, INDEX = 1, 2


def _candidates():
    """Two accepted thumb blobs and a rejected index blob (a book)."""
    near = Candidate(THUMB, (50.0, 60.0), 100, (45, 55, 11, 11), 0.9, 1.0, 0.5)
    far = Candidate(THUMB, (150.0, 60.0), 64, (146, 56, 9, 9), 0.9, 1.0, 0.5)
    book = Candidate(INDEX, (230.0, 120.0), 2400, (200, 100, 60, 40), 0.6, 1.5, 0.4, "too large")
    accepted = tuple((near, far) if k == THUMB else () for k in range(6))
    return CameraCandidates(accepted, (book,))


def _near(image, x, y, bgr, tolerance=40, radius=1):
    """Whether a pixel within ``radius`` of (x, y) has about the colour ``bgr``."""
    patch = image[y - radius : y + radius + 1, x - radius : x + radius + 1].astype(int)
    return bool((np.abs(patch - np.array(bgr)).max(axis=2) <= tolerance).any())


def test_chosen_accepted_and_rejected_candidates_are_drawn_apart():
    image = np.full((200, 320, 3), 90, np.uint8)
    chosen = np.full((6, 2), np.nan)
    chosen[THUMB] = (50.0, 60.0)
    drawn = draw_candidates(image, _candidates(), chosen)
    assert drawn.shape == image.shape and drawn.dtype == np.uint8
    assert (image == 90).all()  # the input is not drawn on
    ring = 10  # the chosen blob's radius (sqrt(100 / pi) = 5.6 -> 6) plus 4
    assert _near(drawn, 50 + ring, 60, MARKER_BGR[THUMB]) and _near(drawn, 50 - ring, 60, MARKER_BGR[THUMB])
    assert _near(drawn, 150 + 5, 60, MARKER_BGR[THUMB])  # the other accepted blob: a thin circle of its size
    assert _near(drawn, 230, 100, REJECTED_BGR, tolerance=10)  # the rejected blob's box ...
    assert _near(drawn, 200, 120, REJECTED_BGR, tolerance=10)
    assert (drawn[96:100, 200:260] != 90).any()  # ... and its "index: too large" label above it
    assert (drawn[170:200, 0:40] == 90).all()  # nothing elsewhere


def test_without_candidates_only_the_chosen_centroids_are_drawn():
    image = np.full((200, 320, 3), 90, np.uint8)
    chosen = np.full((6, 2), np.nan)
    chosen[INDEX] = (100.0, 100.0)
    drawn = draw_candidates(image, None, chosen)
    assert _near(drawn, 109, 100, MARKER_BGR[INDEX])  # the default ring of a predicted marker
    assert (drawn[:, 200:] == 90).all()
    assert (draw_candidates(image, None, None) == image).all()


def test_stereo_image_has_both_cameras_side_by_side_with_a_title_and_a_line_per_marker():
    left = np.full((200, 320, 3), 90, np.uint8)
    right = np.full((200, 320, 3), 60, np.uint8)
    uv = np.full((6, 2), np.nan)
    uv[THUMB] = (50.0, 60.0)
    reasons = (None, None, "no epipolar pair", None, None, None)
    both = draw_stereo(left, right, (_candidates(), CameraCandidates.empty()), uv, uv, reasons=reasons, title="frame 7")
    assert both.shape[1] == 640 and both.shape[0] > 200 + 6 * 16
    header = both.shape[0] - 200 - (6 * 16 + 6)
    assert (both[header + 150, 330:600] == 60).all() and (both[header + 190, 100:300] == 90).all()
    assert (both[:header] != 0).any() and (both[header + 200 :] != 0).any()  # title and marker lines


@pytest.mark.slow
def test_track_writes_a_bounded_number_of_debug_images(tmp_path, capsys):
    folder = tmp_path / "debug"  # created: its parent exists
    code = main(
        [
            "--demo",
            "--no-viz",
            "--fast",
            "--seconds",
            "8",
            "--max-frames",
            "70",
            "--debug-images",
            str(folder),
            "--debug-every",
            "5",
        ]
    )
    assert code == 0
    files = sorted(p.name for p in folder.iterdir())
    # every frame of the first 2 s (60 frames at 30 fps), then one in 5
    assert files == [f"frame_{i:06d}.png" for i in [*range(60), 60, 65]]
    image = cv2.imread(str(folder / "frame_000065.png"))
    assert image.shape[1] == 2 * 640 and image.shape[0] > 480
    assert re.search(rf"; 62 debug images to {re.escape(str(folder))}$", capsys.readouterr().err.strip(), re.M)


def test_the_debug_folder_is_checked_before_the_run(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    for folder in (blocker, blocker / "sub", tmp_path / "a" / "b"):
        with pytest.raises(SystemExit) as exc:
            raise SystemExit(main(["--demo", "--no-viz", "--debug-images", str(folder)]))
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and f"cannot write --debug-images {folder}" in err


# what DebugImages reads of a tracker
_FakeTracker = SimpleNamespace(
    hand=SimpleNamespace(marker_names=("wrist", "thumb", "index", "middle", "ring", "little")),
    stats=SimpleNamespace(
        candidates=None,
        uv_left=np.full((6, 2), np.nan),
        uv_right=np.full((6, 2), np.nan),
        assignment_reasons=(None,) * 6,
    ),
    registered=False,
)


def test_debug_images_stop_at_their_limit_and_on_a_file_that_cannot_be_written(tmp_path):
    from handpin.cli.track_run import DebugImages
    from handpin.io.capture import StereoFrame

    said = []
    image = np.zeros((48, 64, 3), np.uint8)
    debug = DebugImages(tmp_path, every=4, fps=2.0, log=said.append, limit=5)  # the first 2 s = 4 frames
    assert [i for i in range(12) if debug.wanted(i)] == [0, 1, 2, 3, 4, 8]
    for i in range(12):
        if debug.wanted(i):
            debug.write(StereoFrame(i, i / 2.0, image, image), _FakeTracker)
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"frame_{i:06d}.png" for i in range(5)]
    assert said == [f"debug images: 5 written to {tmp_path}, the most one run writes"]

    gone = tmp_path / "gone"
    gone.mkdir()
    debug = DebugImages(gone, every=1, fps=30.0, log=said.append)
    gone.rmdir()
    debug.write(StereoFrame(0, 0.0, image, image), _FakeTracker)
    assert debug.stopped and not debug.wanted(1) and "cannot write the debug image" in said[-1]
