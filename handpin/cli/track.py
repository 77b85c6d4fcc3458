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
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

from handpin.cli import EXIT_ERROR, EXIT_OK, ArgumentParser, doc_parser, parse, run
from handpin.cli.camera_options import camera_controls, fit_rig
from handpin.cli.track_options import DEFAULT_CALIB, DEMO_SECONDS, add_options
from handpin.cli.track_run import (
    DEBUG_EVERY,
    DebugImages,
    TrackRun,
    closing_line,
    keep_viewer_open,
    run_failure,
    track_loop,
    track_prog,
)
from handpin.exceptions import InputError

if TYPE_CHECKING:
    from handpin.io.capture import StereoSource
    from handpin.io.recording import StereoRecorder
    from handpin.io.sinks import MultiSink
    from handpin.model import HandModel
    from handpin.registration.similarity import Registration
    from handpin.synthetic.demo import DemoRun
    from handpin.tracker import Tracker, TrackerConfig
    from handpin.vision.stereo import StereoRig
    from handpin.viz.viewer import HandViewer


def build_parser() -> ArgumentParser:
    """The options of ``track.py``."""
    p = doc_parser("track.py", __doc__)
    add_options(p)
    return p


def _check_pairs(args: argparse.Namespace) -> None:
    """Refuse options that contradict each other, or that need another option."""
    if args.fixed_colors and args.colors:
        raise InputError("--fixed-colors is the fixed default table and --colors your own: give one of them")
    if args.demo and args.calib:
        raise InputError("--calib is for --cams; the demo scene brings its own calibrated rig")
    if args.registration and args.save_registration:
        raise InputError(
            "--save-registration writes the registration estimated at the start; with --registration "
            "none is estimated, give one of them"
        )
    if args.viz_url and args.no_viz:
        raise InputError("--viz-url and --no-viz contradict each other; give one")
    if args.keep_viewer and args.no_viz:
        raise InputError("--keep-viewer keeps the viewer open after the run; with --no-viz there is none")
    if args.lsl_wait is not None and not args.lsl:
        raise InputError("--lsl-wait is for --lsl NAME")
    if args.debug_every is not None and not args.debug_images:
        raise InputError("--debug-every is for --debug-images DIR")


def _check_args(args: argparse.Namespace) -> None:
    """Refuse contradictory options; fill the defaults that depend on the source (each one said aloud)."""
    args.recording = None
    if args.cams and (args.seconds is not None or args.seed is not None or args.realtime is not None):
        raise InputError(
            "--seconds, --seed, --realtime and --fast are for --demo; cameras and video files run at their own pace"
        )
    if args.cams:
        _check_cams(args)
    args.controls = camera_controls(args, args.cams, args.demo)
    _check_outputs(args)
    if args.save_registration:
        _check_writable_folder("--save-registration", args.save_registration, Path(args.save_registration).parent)
    _check_pairs(args)
    if args.cams and not args.calib:
        args.calib = _default_calib(args)
    if args.debug_images:  # last: it creates the folder
        _check_writable_folder("--debug-images", args.debug_images, Path(args.debug_images), create=True)
    recording = args.recording
    model = [o for o, v in (("--shape", args.shape), ("--hand-length", args.hand_length), ("--side", args.side)) if v]
    if recording is not None and recording.registration is not None and not args.registration:
        if model:
            print(
                f"{' and '.join(model)} given: registering again from the recording's neutral hold "
                f"({recording.registration} is for the model it was recorded with)",
                file=sys.stderr,
            )
        elif args.save_registration:
            print(
                f"--save-registration: the registration is estimated again ({recording.registration} is not used)",
                file=sys.stderr,
            )
        else:
            args.registration = str(recording.registration)
            print(f"using the recording's registration {recording.registration}", file=sys.stderr)


def _check_outputs(args: argparse.Namespace) -> None:
    """No existing output file or non-empty output folder is replaced without ``--force``; formats known."""
    from handpin.io.output_paths import check_distinct, check_output_file, check_output_folder
    from handpin.io.outputs import output_format

    args.out = args.out or []
    for out in args.out:
        output_format(out)
        check_output_file(out, "--out", args.force)
    if args.save_registration:
        check_output_file(args.save_registration, "--save-registration", args.force)
    check_distinct([("--out", out) for out in args.out] + [("--save-registration", args.save_registration)])
    if args.record:
        check_output_folder(args.record, "--record", args.force)
    if args.debug_images:
        check_output_folder(args.debug_images, "--debug-images", args.force)


def _check_cams(args: argparse.Namespace) -> None:
    """``--cams``: two cameras or video files, or one recording folder (``args.recording``)."""
    from handpin.io.recording import find_recording

    if len(args.cams) == 1:
        (source,) = args.cams
        if source.strip().isdigit():
            raise InputError(
                f"--cams {source}: give two camera indices (--cams 0 1), two video files, or one recording folder"
            )
        args.recording = find_recording(source)
        args.cams = [str(args.recording.left), str(args.recording.right)]
    elif len(args.cams) != 2:
        raise InputError(
            f"--cams takes two cameras (0 1), two video files or one recording folder, got {len(args.cams)} sources"
        )


def _default_calib(args: argparse.Namespace) -> str:
    """The rig file when ``--cams`` has no ``--calib``: the recording's, else ./rig.yaml (said on stderr)."""
    recording = args.recording
    if recording is not None:
        if recording.rig is None:
            raise InputError(
                f"the recording {recording.directory} has no rig.yaml; give the stereo calibration "
                "it was recorded with: --calib RIG.yaml"
            )
        print(f"using the recording's stereo calibration {recording.rig}", file=sys.stderr)
        return str(recording.rig)
    if not Path(DEFAULT_CALIB).is_file():
        folder = Path(args.cams[0]).parent
        hint = (
            f"; {folder} holds a recording's rig.yaml: replay it with --cams {folder}"
            if (folder / "rig.yaml").is_file() and Path(args.cams[1]).parent == folder
            else ""
        )
        raise InputError(
            f"--cams needs a stereo calibration: no --calib given and no ./{DEFAULT_CALIB} "
            f"(make one with scripts/calibrate.py stereo --out {DEFAULT_CALIB}){hint}"
        )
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
        return TrackerConfig.paper(
            smoothing=smoothing, registration_scale=registration_scale, working_range=working_range, **extra
        )
    return TrackerConfig(
        occlusion=args.occlusion,
        max_gap=3,
        smoothing=smoothing,
        registration_scale=registration_scale,
        working_range=working_range,
        background=not args.no_background,
        delay="estimate" if args.delay_ms is None else args.delay_ms,
    )


def _open_outputs(
    args: argparse.Namespace, tracker: Tracker, fps: float | None, stack: contextlib.ExitStack
) -> MultiSink | None:
    from handpin.io.outputs import open_output
    from handpin.io.sinks import MultiSink, UdpSink

    sinks = [stack.enter_context(open_output(out, tracked=tracker)) for out in args.out]
    if args.udp:
        sinks.append(stack.enter_context(UdpSink(args.udp)))
    if args.lsl:
        from handpin.io.lsl_outlet import LslSink

        if args.lsl_wait:
            print(f"--lsl {args.lsl}: waiting up to {args.lsl_wait:g} s for a consumer", file=sys.stderr)
        sinks.append(
            stack.enter_context(LslSink(args.lsl, tracker.hand.joint_names, fps, args.lsl_wait or 0.0, tracker.log))
        )
    return MultiSink(sinks) if sinks else None


def _start_outputs(
    args: argparse.Namespace,
    outputs: MultiSink | None,
    hand: HandModel,
    source: StereoSource,
    registration: Registration | None,
) -> None:
    """The header record (and a given registration's record) to every output, before any frame."""
    if outputs is None:
        return
    from handpin.io.metadata import header_record, registration_record

    where = "demo" if args.demo else " ".join(args.cams)
    outputs.start(header_record(hand, shape_file=args.shape, rig_file=args.calib, fps=source.fps, source=where))
    if registration is not None:
        outputs.registered(registration_record(registration, given=args.registration))


def _open_viewer(args: argparse.Namespace, hand: HandModel, stack: contextlib.ExitStack) -> HandViewer | None:
    if args.no_viz:
        return None
    from handpin.viz.viewer import HandViewer

    viewer = stack.enter_context(HandViewer(hand, url=args.viz_url))
    viewer.start()
    print(f"viewer: {viewer.url}", file=sys.stderr, flush=True)
    return viewer


def track(args: argparse.Namespace) -> int:
    """Open the source, the outputs and the viewer the options name, and track until the end."""
    _check_args(args)
    from handpin.cli.status import StatusLine
    from handpin.model import load_hand
    from handpin.registration.proportions import registration_shape
    from handpin.registration.similarity import Registration
    from handpin.tracker import Tracker
    from handpin.vision.colors import load_colors

    registration = Registration.load(args.registration) if args.registration else None
    own = None if registration is None or args.shape or args.hand_length else registration_shape(registration)
    if own is not None and args.side is None:  # the registration's coarse proportions are the model
        hand = load_hand(shape=own)
    else:
        hand = load_hand(args.hand_length, args.side, shape=args.shape)
    lut = load_colors(args.colors, fixed=args.paper or args.fixed_colors)
    with contextlib.ExitStack() as kept:  # the viewer: closed after the outputs, so --keep-viewer can hold it
        with contextlib.ExitStack() as stack:
            demo, rig, source = _open_source(args, hand, stack)
            ends = [n for n in (None if source.live else source.frame_count, args.max_frames) if n]
            status = StatusLine(min(ends) if ends else None)  # the progress bar ends where the run will
            try:
                tracker = Tracker(hand, rig, lut, registration, _tracker_config(args, source.live), log=status.message)
            except InputError as exc:  # a registration of another side or hand length: name its file
                raise InputError(f"{args.registration}: {exc}" if registration is not None else str(exc)) from None
            outputs = _open_outputs(args, tracker, source.fps, stack)
            _start_outputs(args, outputs, hand, source, registration)
            recorder = _open_recorder(args, source, rig, stack)
            debug = (
                DebugImages(args.debug_images, args.debug_every or DEBUG_EVERY, source.fps, status.message)
                if args.debug_images
                else None
            )
            viewer = _open_viewer(args, hand, kept)
            realtime = args.demo and (args.realtime if args.realtime is not None else viewer is not None)
            run = TrackRun(source, tracker, status, outputs, recorder, viewer, demo, debug, realtime, args.max_frames)
            run.written_registration = registration
            try:
                code = track_loop(run)
            finally:
                status.close()  # the last progress line, before anything said about the run as a whole
            if run.ending is not None:
                print(run.ending, file=sys.stderr)
            _save_registration(args, run, given=registration is not None)
        # every output is flushed and closed here
        print(closing_line(args, run), file=sys.stderr)
        if demo is not None and code == EXIT_OK:
            print(demo.report(), file=sys.stderr)
        failure = run_failure(args, run) if code == EXIT_OK else None
        if failure is not None:
            print(f"{track_prog()}: error: {failure}", file=sys.stderr)
        if args.keep_viewer and viewer is not None and code == EXIT_OK:
            keep_viewer_open(viewer, lambda line: print(line, file=sys.stderr, flush=True))
    return EXIT_ERROR if failure is not None else code


def _open_source(
    args: argparse.Namespace, hand: HandModel, stack: contextlib.ExitStack
) -> tuple[DemoRun | None, StereoRig, StereoSource]:
    """The demo scene (its run, rig and source) or the cameras / video files with the rig file; sizes checked."""
    demo = None
    source: StereoSource
    if args.demo:
        from handpin.synthetic.demo import DemoRun

        demo = DemoRun(hand, seconds=args.seconds or DEMO_SECONDS, seed=args.seed or 0)
        rig, source = demo.rig, stack.enter_context(demo.source())
    else:
        from handpin.io.camera_source import VideoStereoSource
        from handpin.vision.stereo import StereoRig

        rig = StereoRig.load(args.calib)
        source = stack.enter_context(
            VideoStereoSource(
                args.cams[0],
                args.cams[1],
                controls=args.controls,
                log=lambda line: print(f"{track_prog()}: {line}", file=sys.stderr),
            )
        )
    rig = fit_rig(rig, source.image_size, args.calib or "the rig", "track.py", source.live)
    return demo, rig, source


def _open_recorder(
    args: argparse.Namespace, source: StereoSource, rig: StereoRig, stack: contextlib.ExitStack
) -> StereoRecorder | None:
    if not args.record:
        return None
    from handpin.io.recording import StereoRecorder

    return stack.enter_context(
        StereoRecorder(args.record, source.fps or 30.0, source.image_size, rig=rig, overwrite=args.force)
    )


def _save_registration(args: argparse.Namespace, run: TrackRun, given: bool) -> None:
    """``--save-registration`` and the recording's registration, once the run estimated one (none if ``given``)."""
    estimated = run.tracker.registration
    if args.save_registration and estimated is not None and not given:
        estimated.save(args.save_registration)
        print(f"registration written to {args.save_registration}", file=sys.stderr)
    if run.recorder is not None and estimated is not None:
        run.recorder.save_registration(estimated)


def main(argv: Sequence[str] | None = None) -> int:
    """``track.py [options]``; returns the exit code (0 done, 1 runtime failure, 2 user mistake, 130, 143)."""
    args = parse(build_parser(), argv)
    return run("track.py", lambda: track(args))
