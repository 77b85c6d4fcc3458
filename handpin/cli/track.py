"""scripts/track.py: track a hand live from two cameras, from two video files, or in the demo scene.

    python scripts/track.py --cams 0 1                            # live, with ./rig.yaml
    python scripts/track.py --cams l.avi r.avi --calib rig.yaml --no-viz --out poses.jsonl
    python scripts/track.py --demo                                # synthetic stereo scene

Prints the viewer URL, then a status line (fps, per-stage milliseconds, markers
seen, residual). Outputs are flushed and closed on Ctrl-C, SIGTERM, a camera
that stops, and at the end of a video.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, NoReturn, Sequence

from handpin.cli import EXIT_ERROR, EXIT_INTERRUPTED, EXIT_OK, ArgumentParser, parse, positive_float, positive_int, run
from handpin.exceptions import CaptureError, InputError

if TYPE_CHECKING:
    from handpin.cli.status import StatusLine
    from handpin.io.capture import StereoFrame, StereoSource
    from handpin.io.recording import StereoRecorder
    from handpin.io.sinks import MultiSink
    from handpin.model import HandModel
    from handpin.registration import Registration
    from handpin.synthetic.demo import DemoRun
    from handpin.tracker import Tracker, TrackerConfig
    from handpin.vision.stereo import StereoRig
    from handpin.viz.viewer import HandViewer

EXIT_TERMINATED = 143  # SIGTERM, after outputs were flushed
DEFAULT_CALIB = "rig.yaml"  # what scripts/calibrate.py stereo is told to write in the README
DEMO_SECONDS = 20.0


class Terminated(BaseException):
    """SIGTERM arrived; unwinds like Ctrl-C so every output is closed."""


def build_parser() -> ArgumentParser:
    """The options of ``track.py``."""
    p = ArgumentParser(prog="track.py", description=__doc__.split("\n\n")[0],
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       epilog="\n\n".join(__doc__.split("\n\n")[1:]))
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--cams", nargs=2, metavar=("LEFT", "RIGHT"),
                     help="two camera device indices (0 1) or two video files (left.avi right.avi)")
    src.add_argument("--demo", action="store_true", help="the built-in synthetic stereo scene instead of cameras")
    p.add_argument("--calib", metavar="RIG.yaml", help="stereo calibration (scripts/calibrate.py stereo); "
                   f"default with --cams: ./{DEFAULT_CALIB} if it exists")
    p.add_argument("--colors", metavar="LUT.npz", help="marker colour table (scripts/calibrate.py colors); "
                   "default: the default marker colours")
    p.add_argument("--registration", metavar="REG.yaml",
                   help="camera -> model registration; default: hold the neutral pose at the start")
    p.add_argument("--save-registration", metavar="REG.yaml", help="write the registration estimated at the start")
    p.add_argument("--hand-length", type=positive_float, default=None,
                   help="your wrist-crease-to-middle-fingertip length [m] (default 0.20; when given, "
                        "the registration keeps scale 1)")
    p.add_argument("--side", choices=("right", "left"), default="right")
    p.add_argument("--out", metavar="POSES.jsonl|.csv", help="write one record per frame")
    p.add_argument("--udp", metavar="HOST:PORT", help="send one JSON datagram per frame")
    p.add_argument("--record", metavar="DIR", help="record both camera streams (replay with --cams DIR/left.avi "
                   "DIR/right.avi)")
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
    p.add_argument("--paper", action="store_true",
                   help="the 2004 paper's pipeline: full-table lookup, previous centroid, plain CCD")
    p.add_argument("--seconds", type=positive_float, default=None,
                   help=f"length of the demo sequence [s] (default {DEMO_SECONDS:g})")
    p.add_argument("--seed", type=int, default=None, help="random seed of the demo scene (default 0)")
    p.add_argument("--realtime", dest="realtime", action="store_true", default=None,
                   help="play the demo at its frame rate (default when the viewer is on)")
    p.add_argument("--fast", dest="realtime", action="store_false", help="run the demo as fast as possible")
    return p


def _check_args(args: argparse.Namespace) -> None:
    if args.cams and (args.seconds is not None or args.seed is not None or args.realtime is not None):
        raise InputError("--seconds, --seed, --realtime and --fast are for --demo; cameras and video files "
                         "run at their own pace")
    if args.save_registration:
        folder = Path(args.save_registration).resolve().parent
        if not folder.is_dir() or not os.access(folder, os.W_OK):
            raise InputError(f"cannot write --save-registration {args.save_registration}: "
                             f"{folder} is not a writable folder")
    if args.cams and not args.calib:
        if not Path(DEFAULT_CALIB).is_file():
            raise InputError(f"--cams needs a stereo calibration: no --calib given and no ./{DEFAULT_CALIB} "
                             f"(make one with scripts/calibrate.py stereo --out {DEFAULT_CALIB})")
        args.calib = DEFAULT_CALIB
        print(f"using the stereo calibration ./{DEFAULT_CALIB}", file=sys.stderr)
    if args.demo and args.calib:
        raise InputError("--calib is for --cams; the demo scene brings its own calibrated rig")
    if args.registration and args.save_registration:
        raise InputError("--save-registration writes the registration estimated at the start; with --registration "
                         "none is estimated, give one of them")
    if args.viz_url and args.no_viz:
        raise InputError("--viz-url and --no-viz contradict each other; give one")


def _tracker_config(args: argparse.Namespace, live: bool) -> TrackerConfig:
    from handpin.tracker import SmoothingConfig, TrackerConfig

    smooth = live if args.smooth is None else args.smooth
    smoothing = SmoothingConfig() if smooth else None
    registration_scale = args.hand_length is None
    if args.paper:
        return TrackerConfig.paper(smoothing=smoothing, registration_scale=registration_scale)
    return TrackerConfig(occlusion=args.occlusion, max_gap=3, smoothing=smoothing,
                         registration_scale=registration_scale)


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
    """What one run wires together: a source, the tracker, and where its records go."""

    source: StereoSource
    tracker: Tracker
    status: StatusLine
    outputs: MultiSink | None = None
    recorder: StereoRecorder | None = None
    viewer: HandViewer | None = None
    demo: DemoRun | None = None
    realtime: bool = False  # pace the frames at the source's frame rate
    max_frames: int | None = None
    cameras_shown: bool = False


def track(args: argparse.Namespace) -> int:
    """Open the source, the outputs and the viewer the options name, and track until the end."""
    _check_args(args)
    from handpin.cli.status import StatusLine
    from handpin.model import load_hand
    from handpin.registration import Registration
    from handpin.tracker import Tracker
    from handpin.vision.lut import ColorLUT

    hand = load_hand(args.hand_length or 0.20, args.side)
    lut = ColorLUT.load(args.colors) if args.colors else ColorLUT.default()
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
            source = stack.enter_context(VideoStereoSource(*args.cams))
        if tuple(source.image_size) != tuple(rig.image_size):
            raise InputError(f"the cameras give {source.image_size[0]}x{source.image_size[1]} images but "
                             f"{args.calib or 'the rig'} was calibrated at {rig.image_size[0]}x{rig.image_size[1]}")
        outputs = _open_outputs(args, stack)
        recorder = None
        if args.record:
            from handpin.io.recording import StereoRecorder

            recorder = stack.enter_context(StereoRecorder(args.record, source.fps or 30.0, source.image_size))
        viewer = _open_viewer(args, hand, stack)
        status = StatusLine(None if source.live else source.frame_count)
        stack.callback(status.close)
        tracker = Tracker(hand, rig, lut, registration, _tracker_config(args, source.live), log=status.message)
        realtime = args.demo and (args.realtime if args.realtime is not None else viewer is not None)
        code = _loop(_Run(source, tracker, status, outputs, recorder, viewer, demo, realtime, args.max_frames))
        if args.save_registration and tracker.registration is not None and registration is None:
            tracker.registration.save(args.save_registration)
            status.message(f"registration written to {args.save_registration}")
    if demo is not None and code == EXIT_OK:
        print(demo.report(), file=sys.stderr)
    return code


def _loop(run: _Run) -> int:
    """Track every frame of the source; the exit code says how the run ended."""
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
        status.message(f"track.py: error: {exc} (the {status.frames} frames tracked so far are saved)")
        code = EXIT_ERROR
    except KeyboardInterrupt:
        status.message(f"track.py: interrupted after {status.frames} frames; outputs saved")
        code = EXIT_INTERRUPTED
    except Terminated:
        status.message(f"track.py: terminated after {status.frames} frames; outputs saved")
        code = EXIT_TERMINATED
    finally:
        signal.signal(signal.SIGTERM, previous)
    if code == EXIT_OK and not run.tracker.registered:
        status.message("track.py: warning: the hand was never registered (no steady neutral pose with all "
                       "six markers seen); no joint angles were measured")
    return code


def _step(run: _Run, frame: StereoFrame) -> None:
    """One frame: record it, track it, and hand the record to every output."""
    tracker = run.tracker
    if run.recorder is not None:
        run.recorder.write(frame)
    record = tracker.step(frame)
    if run.outputs is not None:
        run.outputs.write(record)
    if run.viewer is not None:
        run.viewer.submit(record.q, record.markers)
        if tracker.registration is not None and not run.cameras_shown and run.viewer.running:
            _show_cameras(run.viewer, tracker.registration, tracker.rig)
            run.cameras_shown = True
    if run.demo is not None:
        run.demo.observe(record, tracker.q)
    run.status.update(record)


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
