"""One ``track.py`` run: what it wires together, the loop over the frames, and what it says at the end.

:func:`track_loop` steps the tracker on every frame of the source and hands each record to the
outputs, the recorder, the viewer and the debug images; :func:`closing_line` and :func:`run_failure`
say what was written where and why a run that ended normally measured nothing.
"""

from __future__ import annotations

import argparse
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable

from handpin.cli import (
    EXIT_ERROR,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_TERMINATED,
    Terminated,
    command_name,
    raise_terminated,
)
from handpin.exceptions import CaptureError

if TYPE_CHECKING:
    from handpin.cli.status import StatusLine
    from handpin.io.capture import StereoFrame, StereoSource
    from handpin.io.recording import StereoRecorder
    from handpin.io.sinks import MultiSink
    from handpin.registration.similarity import Registration
    from handpin.synthetic.demo import DemoRun
    from handpin.tracker import Tracker
    from handpin.types import IntArray, PathLike
    from handpin.vision.stereo import StereoRig
    from handpin.viz.viewer import HandViewer

DEBUG_FIRST_SECONDS = 2.0  # --debug-images: every frame this long (registration happens here), then 1 in N
DEBUG_EVERY = 10
DEBUG_MAX_IMAGES = 500  # bounds the folder's size on a long run


def track_prog() -> str:
    """How ``track.py``'s messages name it: ``track.py``, or ``handpin-track`` through the entry point."""
    return command_name("track.py")


@dataclass
class TrackRun:
    """What one run wires together: a source, the tracker, where its records go, and what it saw."""

    source: StereoSource
    tracker: Tracker
    status: StatusLine
    outputs: MultiSink | None = None
    recorder: StereoRecorder | None = None
    viewer: HandViewer | None = None
    demo: DemoRun | None = None
    debug: DebugImages | None = None
    realtime: bool = False  # pace the frames at the source's frame rate
    max_frames: int | None = None
    cameras_shown: bool = False
    registered_frames: int = 0
    found: list[int] = field(default_factory=lambda: [0, 0])  # frames in which each camera found a marker-like blob
    triangulated: IntArray = field(default_factory=lambda: _counts((6,)))  # frames each marker was triangulated in
    ending: str | None = None  # how the run stopped early (Ctrl-C, SIGTERM, a camera lost), said at the end
    written_registration: Registration | None = None  # the last registration the outputs were given


def _counts(shape: tuple[int, ...]) -> IntArray:
    import numpy as np

    return np.zeros(shape, np.intp)


class DebugImages:
    """``--debug-images DIR``: annotated stereo frames, every frame for the first seconds, then one in ``every``.

    Args:
        folder: an existing writable folder.
        every: after the first :data:`DEBUG_FIRST_SECONDS`, write one frame in ``every``.
        fps: the source's frame rate [Hz] (how many frames the first seconds are).
        log: says when the images stop (the limit reached, or a file that cannot be written).
        limit: the most images written in one run.
    """

    def __init__(
        self, folder: PathLike, every: int, fps: float | None, log: Callable[[str], None], limit: int = DEBUG_MAX_IMAGES
    ) -> None:
        self.folder = Path(folder)
        self.every = every
        self.first = int(round(DEBUG_FIRST_SECONDS * (fps or 30.0)))
        self.log = log
        self.limit = limit
        self.written = 0
        self.stopped = False

    def wanted(self, index: int) -> bool:
        """Whether frame ``index`` (0-based, in the run) gets an image."""
        return not self.stopped and (index < self.first or (index - self.first) % self.every == 0)

    def write(self, frame: StereoFrame, tracker: Tracker) -> None:
        """Draw what the tracker saw and chose in ``frame`` and write it as ``DIR/frame_NNNNNN.png``."""
        import cv2

        from handpin.io.capture import opencv_quiet
        from handpin.vision.debug import draw_stereo

        stats = tracker.stats
        image = draw_stereo(
            frame.left,
            frame.right,
            stats.candidates,
            stats.uv_left,
            stats.uv_right,
            reasons=stats.assignment_reasons,
            names=tracker.hand.marker_names,
            title=f"frame {frame.index}  t {frame.t:.3f} s  {'registered' if tracker.registered else 'not registered'}",
        )
        path = self.folder / f"frame_{frame.index:06d}.png"
        with opencv_quiet():
            written = cv2.imwrite(str(path), image)
        if not written:  # a full disk: tracking goes on without them
            self.stopped = True
            self.log(f"{track_prog()}: warning: cannot write the debug image {path}; no more debug images")
            return
        self.written += 1
        if self.written >= self.limit:
            self.stopped = True
            self.log(f"debug images: {self.written} written to {self.folder}, the most one run writes")


def closing_line(args: argparse.Namespace, run: TrackRun) -> str:
    """One line: how many frames went where."""
    frames = f"{run.status.frames} frames ({run.registered_frames} registered)"
    where: list[str] = []
    where.extend(str(out) for out in args.out or ())
    if args.udp:
        where.append(f"UDP {args.udp}")
    if args.lsl:
        where.append(f"the LSL outlet {args.lsl}")
    if run.recorder is not None:
        files = "videos, timestamps, rig" + (", registration" if run.tracker.registration is not None else "")
        where.append(f"the recording {run.recorder.directory} ({files})")
    line = (
        f"{track_prog()}: wrote {frames} to {' and '.join(where)}"
        if where
        else f"{track_prog()}: tracked {frames}; nothing written (no --out, --udp, --lsl or --record)"
    )
    if run.debug is not None:
        line += f"; {run.debug.written} debug images to {run.debug.folder}"
    return line


def run_failure(args: argparse.Namespace, run: TrackRun) -> str | None:
    """Why a run that ended normally measured nothing, in one line; None if it measured something."""
    tracker, frames = run.tracker, max(run.status.frames, 1)
    if not tracker.ever_triangulated:
        rig = args.calib or "the demo's rig"
        blind = [camera for camera, found in zip(("left", "right"), run.found, strict=True) if not found]
        cameras = f"the {' and '.join(blind)} camera{'s' if len(blind) > 1 else ''}"
        also = (
            (
                f" (and {cameras} found no marker-like blob in any frame: check the lighting and --colors with "
                "calibrate.py colors --check IMAGE)"
            )
            if blind
            else ""
        )
        return (
            f"no marker was ever triangulated in both cameras in {run.status.frames} frames: the calibration "
            f"{rig} likely does not belong to these cameras/videos (calibrate them with calibrate.py stereo, "
            f"and give --cams in the calibration's left, right order){also}"
        )
    if tracker.registered:
        return None
    problem = tracker.registration_problem
    hold = tracker.config.hold_frames
    if problem is None and run.status.frames < hold:
        problem = (
            f"the run ended after {run.status.frames} frames, before a neutral-pose hold of {hold} frames "
            "could complete (give --registration REG.yaml for short runs)"
        )
    if problem is None:
        names = tracker.hand.marker_names
        rare = [
            f"{name} {100 * n / frames:.0f} %"
            for name, n in zip(names, run.triangulated, strict=True)
            if n < 0.5 * frames
        ]
        problem = (
            "no steady neutral pose with at least five of the six markers was seen: hold the hand still, "
            "flat with straight fingers, all six markers in view of both cameras, for the first seconds "
            "(or give --registration REG.yaml)"
        )
        if rare:
            problem += f"; markers triangulated in few frames: {', '.join(rare)}"
    return f"the hand was never registered, no joint angles were measured: {problem}"


def track_loop(run: TrackRun) -> int:
    """Track every frame of the source; the exit code says how the run ended (``run.ending`` why, if early)."""
    status = run.status
    previous = signal.signal(signal.SIGTERM, raise_terminated)
    start = time.perf_counter()
    code = EXIT_OK
    try:
        for frame in run.source:
            _step(run, frame)
            if run.max_frames and status.frames >= run.max_frames:
                break
            if run.realtime and run.source.fps:
                delay = start + (frame.index + 1) / run.source.fps - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
    except CaptureError as exc:
        run.ending = f"{track_prog()}: error: {exc} (the {status.frames} frames tracked so far are saved)"
        code = EXIT_ERROR
    except KeyboardInterrupt:
        run.ending = f"{track_prog()}: interrupted after {status.frames} frames; outputs saved"
        code = EXIT_INTERRUPTED
    except Terminated:
        run.ending = f"{track_prog()}: terminated after {status.frames} frames; outputs saved"
        code = EXIT_TERMINATED
    finally:
        signal.signal(signal.SIGTERM, previous)
    return code


def _step(run: TrackRun, frame: StereoFrame) -> None:
    """One frame: record it, track it, and hand the record to every output."""
    tracker = run.tracker
    if run.recorder is not None:
        run.recorder.write(frame)
    record = tracker.step(frame)
    if run.outputs is not None:
        if tracker.registration is not None and tracker.registration is not run.written_registration:
            _write_registration(run, record.frame, record.t)
        run.outputs.write(record)
    stats = tracker.stats
    if stats.candidates is not None:
        for k, candidates in enumerate(stats.candidates):
            run.found[k] += any(candidates.accepted)
    else:  # the paper's pipeline: the largest blob of each colour
        run.found[0] += bool(stats.seen_left.any())
        run.found[1] += bool(stats.seen_right.any())
    run.triangulated += stats.triangulated
    run.registered_frames += tracker.registered
    if run.debug is not None and run.debug.wanted(run.status.frames):
        run.debug.write(frame, tracker)
    if run.viewer is not None:
        run.viewer.submit(record.q, record.markers)
        if tracker.registration is not None and not run.cameras_shown and run.viewer.running:
            show_cameras(run.viewer, tracker.registration, tracker.rig)
            run.cameras_shown = True
    if run.demo is not None:
        run.demo.observe(record, tracker.q)
    run.status.update(
        record, missing=tracker.missing(), problem=tracker.registration_problem, drifted=tracker.color_drift()
    )


def _write_registration(run: TrackRun, frame: int, t: float) -> None:
    """The tracker's new registration (and the fit it came from) to the outputs, before the frame it applies to."""
    from handpin.io.metadata import registration_record

    tracker = run.tracker
    assert run.outputs is not None and tracker.registration is not None
    run.written_registration = tracker.registration
    fit = tracker.registration_fit
    if fit is not None and fit.registration is not tracker.registration:
        fit = None
    run.outputs.registered(
        registration_record(tracker.registration, fit, frame=frame, t=t, marker_names=tracker.hand.marker_names)
    )


def show_cameras(viewer: HandViewer, registration: Registration, rig: StereoRig) -> None:
    """Draw both cameras' frustums in the model frame (from the registration and the rig)."""
    import numpy as np

    # p_model = s R p_left + t: each camera's centre goes through the whole similarity (the
    # right camera's centre is -R_rig^T T in the left frame), its axes through the rotation only.
    mMl = np.eye(4)
    mMl[:3, :3], mMl[:3, 3] = registration.rotation, registration.translation
    mMr = np.eye(4)
    mMr[:3, :3] = registration.rotation @ rig.R.T
    mMr[:3, 3] = registration.apply(rig.centres[1:])[0]
    viewer.show_camera("left", mMl, rig.K1, rig.image_size)
    viewer.show_camera("right", mMr, rig.K2, rig.image_size)


def keep_viewer_open(
    viewer: HandViewer, say: Callable[[str], None], sleep: Callable[[float], None] = time.sleep
) -> None:
    """``--keep-viewer``: the run is complete; hold the viewer open until Ctrl-C or SIGTERM (then return)."""
    say(
        f"{track_prog()}: the run is complete and its outputs are written; the viewer stays open at {viewer.url} "
        "(--keep-viewer): press Ctrl-C to close it"
    )
    previous = signal.signal(signal.SIGTERM, raise_terminated)
    try:
        while True:
            time.sleep(1.0)
    except (KeyboardInterrupt, Terminated):
        say(f"{track_prog()}: viewer closed; the run was complete, so this is not an interruption (exit 0)")
    finally:
        signal.signal(signal.SIGTERM, previous)
