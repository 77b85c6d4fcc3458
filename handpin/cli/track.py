"""scripts/track.py: track a hand live from two cameras, from two video files, or in the demo scene.

    python scripts/track.py --cams 0 1                            # live, with ./rig.yaml
    python scripts/track.py --cams l.avi r.avi --calib rig.yaml --no-viz --out poses.jsonl
    python scripts/track.py --demo --record rec                   # synthetic stereo scene, recorded
    python scripts/track.py --cams rec --no-viz --out poses.jsonl  # replay a recording folder

Prints the viewer URL, then a status line (fps, per-stage milliseconds, markers
seen and missing, residual), and at the end one line saying what was written
where. Outputs are flushed and closed on Ctrl-C, SIGTERM, a camera that stops,
and at the end of a video. A run that measured nothing -- the hand never
registered, or no marker ever triangulated -- exits 1 with the likely cause.
A recording folder (--record DIR) holds both videos, their timestamps, the rig
and, once known, the registration; --cams DIR replays it with all of them.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Callable, NoReturn, Sequence

from handpin.cli import EXIT_ERROR, EXIT_INTERRUPTED, EXIT_OK, ArgumentParser, parse, positive_float, positive_int, run
from handpin.exceptions import CaptureError, InputError

if TYPE_CHECKING:
    from handpin.cli.status import StatusLine
    from handpin.io.capture import CameraControls, StereoFrame, StereoSource
    from handpin.io.recording import StereoRecorder
    from handpin.io.sinks import MultiSink
    from handpin.model import HandModel
    from handpin.registration.similarity import Registration
    from handpin.synthetic.demo import DemoRun
    from handpin.tracker import Tracker, TrackerConfig
    from handpin.types import IntArray, PathLike
    from handpin.vision.stereo import StereoRig
    from handpin.viz.viewer import HandViewer

EXIT_TERMINATED = 143  # SIGTERM, after outputs were flushed
DEFAULT_CALIB = "rig.yaml"  # what scripts/calibrate.py stereo is told to write in the README
DEMO_SECONDS = 20.0
WORKING_RANGE = (0.25, 1.5)  # [m] TrackerConfig's default
DEBUG_FIRST_SECONDS = 2.0  # --debug-images: every frame this long (registration happens here), then 1 in N
DEBUG_EVERY = 10
DEBUG_MAX_IMAGES = 500  # bounds the folder's size on a long run


class Terminated(BaseException):
    """SIGTERM arrived; unwinds like Ctrl-C so every output is closed."""


def build_parser() -> ArgumentParser:
    """The options of ``track.py``."""
    p = ArgumentParser(prog="track.py", description=__doc__.split("\n\n")[0],
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       epilog="\n\n".join(__doc__.split("\n\n")[1:]))
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--cams", nargs="+", metavar="SOURCE",
                     help="two camera device indices (0 1), two video files (left.avi right.avi), or one "
                          "recording folder (made with --record; its rig and registration are used unless "
                          "--calib / --registration are given)")
    src.add_argument("--demo", action="store_true", help="the built-in synthetic stereo scene instead of cameras")
    cams = p.add_argument_group("camera settings (--cams with device indices; set when the cameras open, lock "
                                "them so the marker colours stay put)")
    cams.add_argument("--exposure", type=float, default=None, metavar="E",
                      help="a fixed exposure in the camera driver's units (Linux V4L2: steps of 100 us, e.g. 100; "
                           "Windows: log2 seconds, e.g. -6); turns auto exposure off")
    cams.add_argument("--white-balance", type=positive_float, default=None, metavar="K",
                      help="a fixed white balance [K], e.g. 4500; turns auto white balance off")
    cams.add_argument("--auto-exposure", choices=("on", "off"), default=None,
                      help="the camera's auto exposure on or off (off: the driver's manual exposure; "
                           "--exposure chooses it)")
    p.add_argument("--calib", metavar="RIG.yaml", help="stereo calibration (scripts/calibrate.py stereo); "
                   f"default with --cams: ./{DEFAULT_CALIB} if it exists")
    p.add_argument("--colors", metavar="LUT.npz", help="marker colour table (scripts/calibrate.py colors), used "
                   "as it is; default: the default marker colours by chromaticity, the white relative to the scene, "
                   "each camera's learnt online from confirmed markers (holds under auto exposure and white balance)")
    p.add_argument("--fixed-colors", action="store_true",
                   help="the default colours as a fixed table (as --paper), not learnt")
    p.add_argument("--registration", metavar="REG.yaml",
                   help="camera -> model registration; default: hold the neutral pose at the start")
    p.add_argument("--save-registration", metavar="REG.yaml", help="write the registration estimated at the start")
    p.add_argument("--hand-length", type=positive_float, default=None,
                   help="your wrist-crease-to-middle-fingertip length [m] (default 0.20; when given, "
                        "the registration keeps scale 1)")
    p.add_argument("--side", choices=("right", "left"), default=None, help="the hand you track (default: right, "
                   "or the side of --shape)")
    p.add_argument("--shape", metavar="HAND.yaml", help="your own hand's shape (scripts/calibrate.py hand); "
                   "the registration then keeps scale 1")
    p.add_argument("--out", metavar="POSES.jsonl|.csv", help="write one record per frame")
    p.add_argument("--udp", metavar="HOST:PORT", help="send one JSON datagram per frame")
    p.add_argument("--record", metavar="DIR", help="record both camera streams, their timestamps, the rig and "
                   "(once registered) the registration in DIR; replay with --cams DIR")
    p.add_argument("--debug-images", metavar="DIR", help="write annotated frames to DIR: every marker-colour "
                   "candidate of both cameras, rejected ones with the reason, the pairs chosen")
    p.add_argument("--debug-every", type=positive_int, default=None, metavar="N",
                   help=f"with --debug-images: every frame for the first {DEBUG_FIRST_SECONDS:g} s, then one in N "
                        f"(default {DEBUG_EVERY}); at most {DEBUG_MAX_IMAGES} images")
    p.add_argument("--no-viz", action="store_true", help="no meshcat viewer")
    p.add_argument("--viz-url", metavar="URL", help="attach to a running meshcat server (its zmq URL) "
                   "instead of starting one")
    p.add_argument("--max-frames", type=positive_int, default=None, help="stop after N frames")
    smooth = p.add_mutually_exclusive_group()
    smooth.add_argument("--smooth", dest="smooth", action="store_true", default=None,
                        help="One Euro filter on the joint angles (default for live cameras)")
    smooth.add_argument("--no-smooth", dest="smooth", action="store_false",
                        help="raw joint angles (default for video files and the demo)")
    p.add_argument("--occlusion", choices=("predict", "previous", "none"), default="predict",
                   help="a marker lost by a camera: predicted for a few frames (default), the previous "
                        "centroid (the paper), or missing")
    p.add_argument("--working-range", type=positive_float, nargs=2, default=WORKING_RANGE, metavar=("NEAR", "FAR"),
                   help="nearest and farthest distance of the hand from the cameras [m] (default "
                        f"{WORKING_RANGE[0]:g} {WORKING_RANGE[1]:g}): blobs too large or too small for a marker "
                        "anywhere in it are not markers")
    p.add_argument("--delay-ms", "--skew-ms", dest="delay_ms", type=_delay_ms, default=None, metavar="MS",
                   help="the right camera's exposure is MS milliseconds after the left one's (negative: before): "
                        "compensated, not estimated; 0 for cameras with a shared shutter (default: estimated "
                        "from the marker tracks and compensated; the status line and every record show it)")
    p.add_argument("--no-background", action="store_true",
                   help="do not learn static blobs of the marker colours as background")
    p.add_argument("--paper", action="store_true",
                   help="the 2004 paper's pipeline: full-table lookup, previous centroid, plain CCD")
    p.add_argument("--seconds", type=positive_float, default=None,
                   help=f"length of the demo sequence [s] (default {DEMO_SECONDS:g})")
    p.add_argument("--seed", type=int, default=None, help="random seed of the demo scene (default 0)")
    p.add_argument("--realtime", dest="realtime", action="store_true", default=None,
                   help="play the demo at its frame rate (default when the viewer is on)")
    p.add_argument("--fast", dest="realtime", action="store_false", help="run the demo as fast as possible")
    return p


def _delay_ms(text: str) -> float:
    """``--delay-ms``: a finite delay within +-1000 ms."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a delay in milliseconds, got {text!r}") from None
    if not abs(value) < 1000.0:  # NaN compares False
        raise argparse.ArgumentTypeError(f"expected a delay in milliseconds within +-1000, got {text!r}")
    return value


def _check_args(args: argparse.Namespace) -> None:
    """Refuse contradictory options; fill the defaults that depend on the source (each one said aloud)."""
    args.recording = None
    if args.cams and (args.seconds is not None or args.seed is not None or args.realtime is not None):
        raise InputError("--seconds, --seed, --realtime and --fast are for --demo; cameras and video files "
                         "run at their own pace")
    if args.cams:
        _check_cams(args)
    args.controls = _camera_controls(args)
    if args.save_registration:
        _check_writable_folder("--save-registration", args.save_registration, Path(args.save_registration).parent)
    if args.fixed_colors and args.colors:
        raise InputError("--fixed-colors is the fixed default table and --colors your own: give one of them")
    if args.demo and args.calib:
        raise InputError("--calib is for --cams; the demo scene brings its own calibrated rig")
    if args.registration and args.save_registration:
        raise InputError("--save-registration writes the registration estimated at the start; with --registration "
                         "none is estimated, give one of them")
    if args.viz_url and args.no_viz:
        raise InputError("--viz-url and --no-viz contradict each other; give one")
    if args.cams and not args.calib:
        args.calib = _default_calib(args)
    if args.debug_every is not None and not args.debug_images:
        raise InputError("--debug-every is for --debug-images DIR")
    if args.debug_images:  # last: it creates the folder
        _check_writable_folder("--debug-images", args.debug_images, Path(args.debug_images), create=True)
    recording = args.recording
    if recording is not None and recording.registration is not None and not args.registration:
        if args.save_registration:
            print(f"--save-registration: the registration is estimated again ({recording.registration} is "
                  "not used)", file=sys.stderr)
        else:
            args.registration = str(recording.registration)
            print(f"using the recording's registration {recording.registration}", file=sys.stderr)


def _check_cams(args: argparse.Namespace) -> None:
    """``--cams``: two cameras or video files, or one recording folder (``args.recording``)."""
    from handpin.io.recording import find_recording

    if len(args.cams) == 1:
        (source,) = args.cams
        if source.strip().isdigit():
            raise InputError(f"--cams {source}: give two camera indices (--cams 0 1), two video files, or one "
                             "recording folder")
        args.recording = find_recording(source)
        args.cams = [str(args.recording.left), str(args.recording.right)]
    elif len(args.cams) != 2:
        raise InputError(f"--cams takes two cameras (0 1), two video files or one recording folder, "
                         f"got {len(args.cams)} sources")


def _camera_controls(args: argparse.Namespace) -> CameraControls | None:
    """``--exposure``, ``--white-balance``, ``--auto-exposure`` for two cameras; an InputError for any other source."""
    given = [option for option, value in (("--exposure", args.exposure), ("--white-balance", args.white_balance),
                                          ("--auto-exposure", args.auto_exposure)) if value is not None]
    if not given:
        return None
    if not args.cams or not all(str(c).strip().isdigit() for c in args.cams):
        source = "--demo" if args.demo else "video files"
        raise InputError(f"{', '.join(given)} set{'s' if len(given) == 1 else ''} live cameras (--cams 0 1); "
                         f"{source} cannot change {'their' if not args.demo else 'its'} exposure or white balance")
    from handpin.io.capture import CameraControls

    auto = None if args.auto_exposure is None else args.auto_exposure == "on"
    return CameraControls(auto_exposure=auto, exposure=args.exposure, white_balance=args.white_balance)


def _default_calib(args: argparse.Namespace) -> str:
    """The rig file when ``--cams`` has no ``--calib``: the recording's, else ./rig.yaml (said on stderr)."""
    recording = args.recording
    if recording is not None:
        if recording.rig is None:
            raise InputError(f"the recording {recording.directory} has no rig.yaml; give the stereo calibration "
                             "it was recorded with: --calib RIG.yaml")
        print(f"using the recording's stereo calibration {recording.rig}", file=sys.stderr)
        return str(recording.rig)
    if not Path(DEFAULT_CALIB).is_file():
        folder = Path(args.cams[0]).parent
        hint = f"; {folder} holds a recording's rig.yaml: replay it with --cams {folder}" \
            if (folder / "rig.yaml").is_file() and Path(args.cams[1]).parent == folder else ""
        raise InputError(f"--cams needs a stereo calibration: no --calib given and no ./{DEFAULT_CALIB} "
                         f"(make one with scripts/calibrate.py stereo --out {DEFAULT_CALIB}){hint}")
    print(f"using the stereo calibration ./{DEFAULT_CALIB}", file=sys.stderr)
    return DEFAULT_CALIB


def _check_writable_folder(option: str, given: str, folder: Path, create: bool = False) -> None:
    """InputError unless ``folder`` is a writable folder (with ``create``: made if its parent is one)."""
    folder = folder.resolve()
    if create and not folder.exists() and folder.parent.is_dir() and os.access(folder.parent, os.W_OK):
        folder.mkdir()
    if not folder.is_dir() or not os.access(folder, os.W_OK):
        raise InputError(f"cannot write {option} {given}: {folder} is not a writable folder")


def _tracker_config(args: argparse.Namespace, live: bool) -> TrackerConfig:
    from handpin.tracker import SmoothingConfig, TrackerConfig

    smooth = live if args.smooth is None else args.smooth
    smoothing = SmoothingConfig() if smooth else None
    registration_scale = args.hand_length is None and args.shape is None
    working_range = (float(args.working_range[0]), float(args.working_range[1]))
    if args.paper:  # the paper leaves the delay alone unless it is given
        extra = {} if args.delay_ms is None else {"delay": args.delay_ms}
        return TrackerConfig.paper(smoothing=smoothing, registration_scale=registration_scale,
                                   working_range=working_range, **extra)
    return TrackerConfig(occlusion=args.occlusion, max_gap=3, smoothing=smoothing,
                         registration_scale=registration_scale, working_range=working_range,
                         background=not args.no_background,
                         delay="estimate" if args.delay_ms is None else args.delay_ms)


def _open_outputs(args: argparse.Namespace, stack: contextlib.ExitStack) -> MultiSink | None:
    from handpin.io.sinks import MultiSink, UdpSink, sink_for_path

    sinks = []
    if args.out:
        sinks.append(stack.enter_context(sink_for_path(args.out)))
    if args.udp:
        sinks.append(stack.enter_context(UdpSink(args.udp)))
    return MultiSink(sinks) if sinks else None


def _open_viewer(args: argparse.Namespace, hand: HandModel, stack: contextlib.ExitStack) -> HandViewer | None:
    if args.no_viz:
        return None
    from handpin.viz.viewer import HandViewer

    viewer = stack.enter_context(HandViewer(hand, url=args.viz_url))
    viewer.start()
    print(f"viewer: {viewer.url}", file=sys.stderr, flush=True)
    return viewer


@dataclass
class _Run:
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

    def __init__(self, folder: PathLike, every: int, fps: float | None, log: Callable[[str], None],
                 limit: int = DEBUG_MAX_IMAGES) -> None:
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
        image = draw_stereo(frame.left, frame.right, stats.candidates, stats.uv_left, stats.uv_right,
                            reasons=stats.assignment_reasons, names=tracker.hand.marker_names,
                            title=f"frame {frame.index}  t {frame.t:.3f} s  "
                                  f"{'registered' if tracker.registered else 'not registered'}")
        path = self.folder / f"frame_{frame.index:06d}.png"
        with opencv_quiet():
            written = cv2.imwrite(str(path), image)
        if not written:  # a full disk: tracking goes on without them
            self.stopped = True
            self.log(f"track.py: warning: cannot write the debug image {path}; no more debug images")
            return
        self.written += 1
        if self.written >= self.limit:
            self.stopped = True
            self.log(f"debug images: {self.written} written to {self.folder}, the most one run writes")


def track(args: argparse.Namespace) -> int:
    """Open the source, the outputs and the viewer the options name, and track until the end."""
    _check_args(args)
    from handpin.cli.status import StatusLine
    from handpin.model import load_hand
    from handpin.registration.similarity import Registration
    from handpin.tracker import Tracker
    from handpin.vision.colors import load_colors

    hand = load_hand(args.hand_length, args.side, shape=args.shape)
    lut = load_colors(args.colors, fixed=args.paper or args.fixed_colors)
    registration = Registration.load(args.registration) if args.registration else None
    demo = None
    with contextlib.ExitStack() as stack:
        source: StereoSource
        if args.demo:
            from handpin.synthetic.demo import DemoRun

            demo = DemoRun(hand, seconds=args.seconds or DEMO_SECONDS, seed=args.seed or 0)
            rig, source = demo.rig, stack.enter_context(demo.source())
        else:
            from handpin.io.capture import VideoStereoSource
            from handpin.vision.stereo import StereoRig

            rig = StereoRig.load(args.calib)
            source = stack.enter_context(VideoStereoSource(
                args.cams[0], args.cams[1], controls=args.controls,
                log=lambda warning: print(f"track.py: {warning}", file=sys.stderr)))
        if tuple(source.image_size) != tuple(rig.image_size):
            raise InputError(f"the cameras give {source.image_size[0]}x{source.image_size[1]} images but "
                             f"{args.calib or 'the rig'} was calibrated at {rig.image_size[0]}x{rig.image_size[1]}")
        status = StatusLine(None if source.live else source.frame_count)
        try:
            tracker = Tracker(hand, rig, lut, registration, _tracker_config(args, source.live), log=status.message)
        except InputError as exc:  # a registration of another side or hand length: name its file
            raise InputError(f"{args.registration}: {exc}" if registration is not None else str(exc)) from None
        outputs = _open_outputs(args, stack)
        recorder = None
        if args.record:
            from handpin.io.recording import StereoRecorder

            recorder = stack.enter_context(StereoRecorder(args.record, source.fps or 30.0, source.image_size,
                                                          rig=rig))
        debug = DebugImages(args.debug_images, args.debug_every or DEBUG_EVERY, source.fps, status.message) \
            if args.debug_images else None
        viewer = _open_viewer(args, hand, stack)
        realtime = args.demo and (args.realtime if args.realtime is not None else viewer is not None)
        run = _Run(source, tracker, status, outputs, recorder, viewer, demo, debug, realtime, args.max_frames)
        try:
            code = _loop(run)
        finally:
            status.close()  # the last progress line, before anything said about the run as a whole
        if run.ending is not None:
            print(run.ending, file=sys.stderr)
        if args.save_registration and tracker.registration is not None and registration is None:
            tracker.registration.save(args.save_registration)
            print(f"registration written to {args.save_registration}", file=sys.stderr)
        if recorder is not None and tracker.registration is not None:
            recorder.save_registration(tracker.registration)
    # every output is flushed and closed here
    print(_closing_line(args, run), file=sys.stderr)
    if demo is not None and code == EXIT_OK:
        print(demo.report(), file=sys.stderr)
    failure = _failure(args, run) if code == EXIT_OK else None
    if failure is not None:
        print(f"track.py: error: {failure}", file=sys.stderr)
        return EXIT_ERROR
    return code


def _closing_line(args: argparse.Namespace, run: _Run) -> str:
    """One line: how many frames went where."""
    frames = f"{run.status.frames} frames ({run.registered_frames} registered)"
    where = []
    if args.out:
        where.append(str(args.out))
    if args.udp:
        where.append(f"UDP {args.udp}")
    if run.recorder is not None:
        files = "videos, timestamps, rig" + (", registration" if run.tracker.registration is not None else "")
        where.append(f"the recording {run.recorder.directory} ({files})")
    line = f"track.py: wrote {frames} to {' and '.join(where)}" if where else \
        f"track.py: tracked {frames}; nothing written (no --out, --udp or --record)"
    if run.debug is not None:
        line += f"; {run.debug.written} debug images to {run.debug.folder}"
    return line


def _failure(args: argparse.Namespace, run: _Run) -> str | None:
    """Why a run that ended normally measured nothing, in one line; None if it measured something."""
    tracker, frames = run.tracker, max(run.status.frames, 1)
    if not tracker.ever_triangulated:
        rig = args.calib or "the demo's rig"
        blind = [camera for camera, found in zip(("left", "right"), run.found, strict=True) if not found]
        cameras = f"the {' and '.join(blind)} camera{'s' if len(blind) > 1 else ''}"
        also = (f" (and {cameras} found no marker-like blob in any frame: check the lighting and --colors with "
                "calibrate.py colors --check IMAGE)") if blind else ""
        return (f"no marker was ever triangulated in both cameras in {run.status.frames} frames: the calibration "
                f"{rig} likely does not belong to these cameras/videos (calibrate them with calibrate.py stereo, "
                f"and give --cams in the calibration's left, right order){also}")
    if tracker.registered:
        return None
    problem = tracker.registration_problem
    hold = tracker.config.hold_frames
    if problem is None and run.status.frames < hold:
        problem = (f"the run ended after {run.status.frames} frames, before a neutral-pose hold of {hold} frames "
                   "could complete (give --registration REG.yaml for short runs)")
    if problem is None:
        names = tracker.hand.marker_names
        rare = [f"{name} {100 * n / frames:.0f} %" for name, n in zip(names, run.triangulated, strict=True)
                if n < 0.5 * frames]
        problem = ("no steady neutral pose with at least five of the six markers was seen: hold the hand still, "
                   "flat with straight fingers, all six markers in view of both cameras, for the first seconds "
                   "(or give --registration REG.yaml)")
        if rare:
            problem += f"; markers triangulated in few frames: {', '.join(rare)}"
    return f"the hand was never registered, no joint angles were measured: {problem}"


def _loop(run: _Run) -> int:
    """Track every frame of the source; the exit code says how the run ended (``run.ending`` why, if early)."""
    status = run.status
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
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
        run.ending = f"track.py: error: {exc} (the {status.frames} frames tracked so far are saved)"
        code = EXIT_ERROR
    except KeyboardInterrupt:
        run.ending = f"track.py: interrupted after {status.frames} frames; outputs saved"
        code = EXIT_INTERRUPTED
    except Terminated:
        run.ending = f"track.py: terminated after {status.frames} frames; outputs saved"
        code = EXIT_TERMINATED
    finally:
        signal.signal(signal.SIGTERM, previous)
    return code


def _step(run: _Run, frame: StereoFrame) -> None:
    """One frame: record it, track it, and hand the record to every output."""
    tracker = run.tracker
    if run.recorder is not None:
        run.recorder.write(frame)
    record = tracker.step(frame)
    if run.outputs is not None:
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
            _show_cameras(run.viewer, tracker.registration, tracker.rig)
            run.cameras_shown = True
    if run.demo is not None:
        run.demo.observe(record, tracker.q)
    run.status.update(record, missing=tracker.missing(), problem=tracker.registration_problem,
                      drifted=tracker.color_drift())


def _show_cameras(viewer: HandViewer, registration: Registration, rig: StereoRig) -> None:
    """Draw both cameras' frustums in the model frame (from the registration and the rig)."""
    import numpy as np

    # p_model = s R p_left + t: each camera's centre goes through the whole similarity (the
    # right camera's centre is -R_rig^T T in the left frame), its axes through the rotation only.
    mMl = np.eye(4)
    mMl[:3, :3], mMl[:3, 3] = registration.rotation, registration.translation
    mMr = np.eye(4)
    mMr[:3, :3] = registration.rotation @ rig.R.T
    mMr[:3, 3] = registration.apply((-rig.R.T @ rig.T)[None])[0]
    viewer.show_camera("left", mMl, rig.K1, rig.image_size)
    viewer.show_camera("right", mMr, rig.K2, rig.image_size)


def _raise_terminated(signum: int, frame: FrameType | None) -> NoReturn:
    raise Terminated()


def main(argv: Sequence[str] | None = None) -> int:
    """``track.py [options]``; returns the exit code (0 done, 1 runtime failure, 2 user mistake, 130, 143)."""
    args = parse(build_parser(), argv)
    return run("track.py", lambda: track(args))
