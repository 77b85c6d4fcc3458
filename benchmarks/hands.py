"""``scripts/benchmark.py hands``: hands of real proportions, registered from the neutral hold and calibrated.

Two populations of right hands up to ``--spread`` off the default proportions per
segment: :func:`~handpin.synthetic.population.random_shape` (population A, on which the
registration's thresholds were chosen) and :func:`~handpin.synthetic.population.joint_shape`
(population B: joint placements, segment lengths and size perturbed independently; the
thresholds are shown on it). Each hand, at marker level (markers projected into the
virtual rig's cameras, pixel noise added and triangulated again: about 1 mm, deepest along
the view):

- its neutral hold (q near 0: each joint a few degrees off) goes through the
  tracker's :class:`~handpin.registration.registrar.NeutralRegistrar`: registered or
  not; the same hold of its mirror image (a left hand given as right) and of the cameras
  given the wrong way round must be refused with the right hint;
- the protocol's range of motion, in another placement (another session), is fitted by
  :func:`handpin.calibrate_shape` (``calibrate.py hand``) and its phase check run;
- a natural motion is tracked by the CCD, warm-started, with four models: the default
  proportions (registered by a scaled similarity, the paper's way), the coarse proportions
  the registrar fitted, the calibrated shape (registered from the hold as ``track.py
  --shape`` does) and the true shape (the true registration). Keypoint errors are measured
  in the camera frame against the truth.

Gap closed = (err default - err model) / (err default - err true), of the population's means.
"""

from __future__ import annotations

import argparse
import functools
import math
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import TYPE_CHECKING, Any

import numpy as np

from handpin.cli import positive_float, seed_int

if TYPE_CHECKING:
    import pinocchio as pin

    from handpin.model import HandModel
    from handpin.registration.similarity import Registration
    from handpin.stages.config import TrackerConfig
    from handpin.types import BoolArray, FloatArray
    from handpin.vision.stereo import StereoRig

FPS = 30.0
HOLD = 2.0  # [s] the neutral hold at the start of the tracked motion: registration only, not scored
POPULATIONS = ("random_shape", "joint_shape")
MODELS = ("default", "coarse", "calibrated", "true")
MIRROR_HINT = "use --side left"  # how the refusal of a left hand given as right ends
QUICK_FRAMES = 60  # frames calibrate_shape fits with --quick (calibrate.py hand: MAX_FRAMES)
MIN_SECONDS = 6.0  # [s] the shortest natural motion that plays each of its five motions once
QUICK_SECONDS = MIN_SECONDS  # [s] of natural motion tracked with --quick
GOAL_REGISTERED = 0.95
GOAL_COARSE = 0.50
GOAL_CALIBRATED = 0.75


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``benchmark.py hands``."""
    parser.add_argument("--hands", type=int, default=20, help="hands in all, half from each population (default 20)")
    parser.add_argument(
        "--spread", type=float, default=0.2, help="segments drawn up to this fraction off the defaults (default 0.2)"
    )
    parser.add_argument("--seed", type=seed_int, default=0, help="seed of the hands, motions and noise (default 0)")
    parser.add_argument(
        "--pixel-noise",
        type=float,
        default=0.2,
        metavar="PX",
        help="centroid noise per image coordinate [px] before triangulation (default 0.2: about 1 mm in 3-D)",
    )
    parser.add_argument(
        "--off",
        type=float,
        default=2.0,
        metavar="DEG",
        help="how far each joint is off q = 0 in the neutral hold, at most [deg] (default 2)",
    )
    parser.add_argument(
        "--seconds", type=positive_float, default=10.0, help="length of the tracked natural motion [s] (default 10)"
    )
    parser.add_argument("--jobs", type=int, default=2, help="hands measured in parallel processes (default 2)")
    parser.add_argument(
        "--quick",
        action="store_true",
        help="a smoke test: 6 s of tracking, the protocol at twice its speed, 60 frames fitted",
    )


# ---------------------------------------------------------------- the world, at marker level
def _placement(hand: HandModel, rng: np.random.Generator) -> tuple[StereoRig, pin.SE3]:
    """The virtual rig aimed at the hand and the model's placement in it, turned and moved a little (seeded)."""
    import pinocchio as pin

    from handpin.synthetic.rig import rig_for_hand

    rig, cMm = rig_for_hand(hand)
    return rig, cMm * pin.SE3(pin.exp3(rng.normal(size=3) * 0.04), rng.normal(size=3) * 0.01)


def _camera_points(hand: HandModel, q: FloatArray, cMm: pin.SE3, keypoints: bool = False) -> FloatArray:
    """(F, 6, 3) markers (or (F, 21, 3) keypoints) of the poses q (F, 27) in the left camera frame [m]."""
    at = hand.keypoint_positions if keypoints else hand.marker_positions
    points = np.array([at(x) for x in q])
    return points @ cMm.rotation.T + cMm.translation


def _sighted(
    rig: StereoRig, points: FloatArray, noise_px: float, rng: np.random.Generator, *, swapped: bool = False
) -> tuple[FloatArray, BoolArray]:
    """What the tracker triangulates of the points (F, 6, 3) [m], seen with ``noise_px`` of centroid noise.

    Returns the (F, 6, 3) points held to the tracker's stereo thresholds (NaN: rejected),
    and per frame whether they fit the epipolar geometry only with the images exchanged
    (the detector's camera-order rule, on the markers' centroids). ``swapped``: the
    images given the wrong way round (the right one as the left).
    """
    from handpin.stages.config import TrackerConfig
    from handpin.stages.stereo_markers import fits_only_swapped
    from handpin.stages.triangulation import triangulate_pairs

    cfg = TrackerConfig()
    out = np.full(points.shape, np.nan)
    only_swapped = np.zeros(len(points), dtype=bool)
    for f, frame in enumerate(points):
        uv_l, uv_r = rig.project(frame)
        uv_l = uv_l + rng.normal(0.0, noise_px, uv_l.shape)
        uv_r = uv_r + rng.normal(0.0, noise_px, uv_r.shape)
        if swapped:
            uv_l, uv_r = uv_r, uv_l
        out[f], valid = triangulate_pairs(rig, uv_l, uv_r, None, cfg.max_reprojection_px, cfg.max_epipolar_px)
        exchanged = functools.partial(_fitted_exchanged, rig, uv_l, uv_r, cfg)  # called only when it matters
        only_swapped[f] = fits_only_swapped(len(frame), int(valid.sum()), exchanged)
    return out, only_swapped


def _fitted_exchanged(rig: StereoRig, uv_l: FloatArray, uv_r: FloatArray, cfg: TrackerConfig) -> int:
    """How many markers meet the tracker's stereo thresholds with the two images exchanged."""
    tri = rig.triangulate_checked(
        uv_r, uv_l, max_reprojection_px=cfg.max_reprojection_px, max_epipolar_px=cfg.max_epipolar_px
    )
    return int(tri.valid.sum())


def _near_neutral(hand: HandModel, q: FloatArray, n: int, rng: np.random.Generator, off_deg: float) -> FloatArray:
    """Q with its first ``n`` frames (the neutral hold) only near q = 0: each joint off by up to ``off_deg``.

    A person's neutral pose is not the model's: every finger joint stays off by a seeded
    angle uniform in +-``off_deg`` for the whole hold (the elbow and wrist by half), within
    the limits.
    """
    from handpin.model import ELBOW_JOINTS, WRIST_JOINTS

    q = np.array(q, dtype=float)
    off = rng.uniform(-1.0, 1.0, hand.nq) * math.radians(off_deg)
    off[[hand.q_index[j] for j in ELBOW_JOINTS + WRIST_JOINTS]] *= 0.5
    q[:n] += off
    return hand.clip(q)


# ---------------------------------------------------------------- registration and tracking
def _register(
    hand: HandModel, rig: StereoRig, hold: tuple[FloatArray, BoolArray], with_scale: bool
) -> tuple[Registration | None, str | None]:
    """A hold (:func:`_sighted`) through the tracker's registrar: (the registration, or None and the last problem).

    An accepted registration comes with the marker it left out as off, if any (else None).

    As in the tracker, markers that fit only with the images exchanged for ``SWAP_FRAMES``
    frames are reported as swapped cameras.
    """
    from handpin.registration.registrar import NeutralRegistrar
    from handpin.stages.config import TrackerConfig
    from handpin.stages.stereo_markers import SWAP_FRAMES
    from handpin.stages.triangulation import swapped_points
    from handpin.tracker import SPARE_MARKERS, SWAPPED_MESSAGE

    cfg = TrackerConfig()
    registrar = NeutralRegistrar(
        hand,
        rig.centres,
        lambda message: None,
        frames=cfg.hold_frames,
        spread=cfg.hold_spread,
        spare=SPARE_MARKERS,
        with_scale=with_scale,
        max_rms_mm=cfg.max_registration_rms_mm,
        swap=lambda points: swapped_points(rig, points),
    )
    reasons = (None,) * len(hand.marker_names)
    streak = 0
    for f, (frame, only_swapped) in enumerate(zip(*hold, strict=True)):
        streak = streak + 1 if only_swapped else 0
        if streak >= SWAP_FRAMES:
            registrar.report(SWAPPED_MESSAGE, f)
        fit = registrar.add(frame, f, reasons)
        if fit is not None:
            off = None if registrar.off is None else f"the {hand.marker_names[registrar.off[0]]} marker left out as off"
            return fit.registration, off
    return None, registrar.problem


def _track(hand: HandModel, registration: Registration, markers_cam: FloatArray) -> FloatArray:
    """(F, 21, 3) keypoints [m, camera frame] of the CCD's warm-started solutions to the markers (F, 6, 3)."""
    from handpin.ik.ccd import solve_ccd

    q = hand.neutral()
    out = np.empty((len(markers_cam), len(hand.keypoint_names), 3))
    for f, frame in enumerate(markers_cam):
        q = solve_ccd(hand, registration.apply(frame), q0=q).q
        out[f] = registration.inverse_apply(hand.keypoint_positions(q))
    return out


def _calibrated(shape: Any, rng: np.random.Generator, noise_px: float, quick: bool) -> tuple[HandModel, bool, float]:
    """``calibrate.py hand`` on the protocol, in its own session: (the fitted model, phase check passed, mm RMS)."""
    from handpin.calibration.phase_check import protocol_problem
    from handpin.calibration.shape_fit import MAX_FRAMES, calibrate_shape
    from handpin.model import load_hand
    from handpin.synthetic.population import range_of_motion

    true = load_hand(shape=shape)
    rig, cMm = _placement(true, rng)
    q_rom, phases = range_of_motion(true, rng=rng, speed=2.0 if quick else 1.0)
    markers, _ = _sighted(rig, _camera_points(true, q_rom, cMm), noise_px, rng)
    fit = calibrate_shape(markers, shape.side, phases, max_frames=QUICK_FRAMES if quick else MAX_FRAMES)
    passed = protocol_problem(fit.q, phases, shape.side, markers, fit.shape) is None
    return load_hand(shape=fit.shape), passed, fit.residual_mm


def _shape(population: str, rng: np.random.Generator, spread: float) -> Any:
    """One right hand of the population."""
    from handpin.synthetic.population import joint_shape, random_shape

    draw = random_shape if population == "random_shape" else joint_shape
    return draw(rng, spread=spread)


def _refusals(
    shape: Any, default: HandModel, rng: np.random.Generator, noise_px: float, off: float
) -> tuple[str | None, str | None]:
    """What the registrar said to the mirror image and to the cameras swapped (None: it accepted them)."""
    from handpin.model import load_hand

    n = int(round(HOLD * FPS))
    said = []
    for hand, swapped in ((load_hand(shape=shape.mirrored()), False), (load_hand(shape=shape), True)):
        rig, cMm = _placement(hand, rng)
        hold = _near_neutral(hand, np.zeros((n, hand.nq)), n, rng, off)
        sighted = _sighted(rig, _camera_points(hand, hold, cMm), noise_px, rng, swapped=swapped)
        registration, problem = _register(default, rig, sighted, True)
        said.append(None if registration is not None else problem or "no hold")
    return said[0], said[1]


def measure_hand(population: str, index: int, args: argparse.Namespace) -> dict[str, Any]:
    """One hand: registration, refusals, calibration and tracking with the four models (seeded by its index)."""
    from handpin.model import load_hand
    from handpin.registration.neutral_check import SWAPPED_HINT
    from handpin.registration.neutral_fit import estimate_registration
    from handpin.registration.proportions import registration_shape
    from handpin.registration.similarity import Registration
    from handpin.synthetic.population import natural_motion

    rng = np.random.default_rng([args.seed, POPULATIONS.index(population), index])
    shape = _shape(population, rng, args.spread)
    true, default = load_hand(shape=shape), load_hand(side=shape.side)
    rig, cMm = _placement(true, rng)
    n_hold = int(round(HOLD * FPS))
    seconds = QUICK_SECONDS if args.quick else args.seconds
    q = _near_neutral(true, natural_motion(true, HOLD + seconds, FPS, rng, neutral_hold=HOLD), n_hold, rng, args.off)
    exact = _camera_points(true, q, cMm)
    markers, only_swapped = _sighted(rig, exact, args.pixel_noise, rng)
    hold = (markers[:n_hold], only_swapped[:n_hold])
    truth = _camera_points(true, q, cMm, keypoints=True)
    out: dict[str, Any] = {"noise_mm": float(np.sqrt(np.nanmean(np.sum((markers - exact) ** 2, axis=2)))) * 1e3}
    coarse, out["problem"] = _register(default, rig, hold, True)
    out["registered"] = coarse is not None
    out["left_out"] = coarse is not None and out["problem"] is not None
    calibrated, out["phase_check"], out["residual_mm"] = _calibrated(shape, rng, args.pixel_noise, args.quick)
    calibrated_registration, out["calibrated_problem"] = _register(calibrated, rig, hold, False)
    out["calibrated_registered"] = calibrated_registration is not None
    R = cMm.rotation.T
    models: dict[str, tuple[HandModel, Registration | None]] = {
        "default": (default, estimate_registration(default, markers[:n_hold], with_scale=True).registration),
        "coarse": (default if coarse is None else load_hand(shape=registration_shape(coarse)), coarse),
        "calibrated": (calibrated, calibrated_registration),
        "true": (true, Registration(1.0, R, -R @ cMm.translation, shape.hand_length, shape.side)),
    }
    for name, (hand, registration) in models.items():
        if registration is None:
            out[name] = math.nan
            continue
        kp = _track(hand, registration, markers)
        out[name] = float(np.linalg.norm(kp[n_hold:] - truth[n_hold:], axis=2).mean()) * 1e3
    out["mirror_problem"], out["swap_problem"] = _refusals(shape, default, rng, args.pixel_noise, args.off)
    out["mirror_refused"] = (out["mirror_problem"] or "").endswith(MIRROR_HINT)
    out["swap_refused"] = (out["swap_problem"] or "").endswith(SWAPPED_HINT)
    return out


def _one(job: tuple[str, int, argparse.Namespace]) -> dict[str, Any]:
    """measure_hand of one (population, index, args): what the worker processes run."""
    return measure_hand(*job)


# ---------------------------------------------------------------- the table
def summarise(results: list[dict[str, Any]]) -> dict[str, float]:
    """A population's shares, mean keypoint errors (of the hands every model registered) and gaps closed."""
    n = len(results)
    complete = [r for r in results if all(math.isfinite(r[m]) for m in MODELS)]
    out = {
        "hands": float(n),
        "complete": float(len(complete)),
        "registered": sum(r["registered"] for r in results) / n,
        "left_out": sum(r["left_out"] for r in results) / n,
        "mirror_refused": sum(r["mirror_refused"] for r in results) / n,
        "swap_refused": sum(r["swap_refused"] for r in results) / n,
        "calibrated_registered": sum(r["calibrated_registered"] for r in results) / n,
        "phase_check": sum(r["phase_check"] for r in results) / n,
        "noise_mm": float(np.mean([r["noise_mm"] for r in results])),
    }
    for m in MODELS:
        out[m] = float(np.mean([r[m] for r in complete])) if complete else math.nan
    gap = out["default"] - out["true"]
    for m in ("coarse", "calibrated"):
        out[f"gap_{m}"] = (out["default"] - out[m]) / gap if gap > 1e-9 else math.nan
    return out


ROWS = (  # (key, label, format, goal or None)
    ("registered", "registered from the neutral hold alone", "share", GOAL_REGISTERED),
    ("default", "keypoint error, default proportions (scaled) [mm]", "mm", None),
    ("coarse", "keypoint error, coarse proportions (registration) [mm]", "mm", None),
    ("calibrated", "keypoint error, calibrated shape (calibrate.py hand) [mm]", "mm", None),
    ("true", "keypoint error, true shape [mm]", "mm", None),
    ("gap_coarse", "gap closed by the coarse proportions", "share", GOAL_COARSE),
    ("gap_calibrated", "gap closed by calibrate.py hand", "share", GOAL_CALIBRATED),
    ("mirror_refused", f"mirrored hands refused with '{MIRROR_HINT}'", "share", 1.0),
    ("swap_refused", "swapped cameras refused with the camera-order hint", "share", 1.0),
    ("left_out", "registered without a marker taken for off (none is)", "share", None),
    ("calibrated_registered", "calibrated shape registered from the hold (track.py --shape)", "share", None),
    ("phase_check", "calibrations passing the phase check", "share", None),
)


def _cell(value: float, kind: str) -> str:
    """A value as a table cell: a percentage or millimetres."""
    if not math.isfinite(value):
        return "n/a"
    return f"{value:.0%}" if kind == "share" else f"{value:.2f}"


def format_table(summaries: dict[str, dict[str, float]]) -> str:
    """The Markdown table: one row per measure, a column per population, the goal and whether each met it."""
    names = list(summaries)
    header = ["", *(f"{chr(65 + k)}: {p}" for k, p in enumerate(names)), "goal", "met"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for key, label, kind, goal in ROWS:
        values = [summaries[p][key] for p in names]
        met = "" if goal is None else " / ".join("yes" if v >= goal - 1e-9 else "no" for v in values)
        goal_text = "" if goal is None else f">= {goal:.0%}"
        lines.append("| " + " | ".join([label, *(_cell(v, kind) for v in values), goal_text, met]) + " |")
    counts = " / ".join(f"{int(summaries[p]['complete'])} of {int(summaries[p]['hands'])}" for p in names)
    lines.append(f"\nkeypoint errors: the hands every model registered ({counts})")
    return "\n".join(lines)


def _measure_all(jobs: list[tuple[str, int, argparse.Namespace]], processes: int) -> list[dict[str, Any]]:
    """Every hand's results, in the order of ``jobs``, measured in ``processes`` processes; progress on stderr."""
    import sys

    def done(k: int) -> None:
        print(f"  {k} of {len(jobs)} hands measured", file=sys.stderr, flush=True)

    if processes == 1:
        results = []
        for job in jobs:
            results.append(_one(job))
            done(len(results))
        return results
    out: dict[int, dict[str, Any]] = {}
    with ProcessPoolExecutor(max_workers=processes) as pool:
        futures = {pool.submit(_one, job): k for k, job in enumerate(jobs)}
        for future in as_completed(futures):
            out[futures[future]] = future.result()
            done(len(out))
    return [out[k] for k in range(len(jobs))]


def failures(r: dict[str, Any]) -> list[str]:
    """What went wrong with one hand, a line each: not registered, a refusal without its hint or none."""
    lines = [f"registered, {r['problem']}"] if r["left_out"] else []
    if not r["registered"]:
        lines.append(f"not registered: {r['problem']}")
    if not r["calibrated_registered"]:
        lines.append(f"calibrated shape not registered: {r['calibrated_problem']}")
    if not r["mirror_refused"]:
        lines.append(f"mirror image {'accepted' if r['mirror_problem'] is None else 'refused: ' + r['mirror_problem']}")
    if not r["swap_refused"]:
        lines.append(f"cameras swapped {'accepted' if r['swap_problem'] is None else 'refused: ' + r['swap_problem']}")
    return lines


def run(args: argparse.Namespace) -> int:
    """Measure every hand of both populations; print the table."""
    from handpin.exceptions import InputError

    if not 2 <= args.hands <= 200:
        raise InputError(f"--hands must be between 2 and 200 (half from each population), got {args.hands}")
    if not 0 <= args.spread <= 0.3:
        raise InputError(f"--spread must be a fraction in [0, 0.3], got {args.spread}")
    if not 0 <= args.pixel_noise <= 5 or not 0 <= args.off <= 10:
        raise InputError("--pixel-noise takes pixels in [0, 5] and --off degrees in [0, 10]")
    if args.seconds < MIN_SECONDS:
        raise InputError(f"--seconds must be at least {MIN_SECONDS:g} (each natural motion once), got {args.seconds:g}")
    if not 1 <= args.jobs <= 16:
        raise InputError(f"--jobs must be between 1 and 16 processes, got {args.jobs}")
    per = args.hands // 2
    seconds = QUICK_SECONDS if args.quick else args.seconds
    jobs = [(p, i, args) for p in POPULATIONS for i in range(per)]
    print(
        f"Hands benchmark: {per} right hands from each population, segments up to +-{args.spread:.0%} off the "
        f"defaults (seed {args.seed}); markers triangulated with {args.pixel_noise:g} px centroid noise; the "
        f"joints up to {args.off:g} deg off q = 0 in the neutral hold; {seconds:g} s of natural "
        f"motion tracked by the CCD at 30 fps, keypoints scored in the camera frame{' (--quick)' if args.quick else ''}"
    )
    results = _measure_all(jobs, args.jobs)
    summaries = {p: summarise([r for (q, _, _), r in zip(jobs, results, strict=True) if q == p]) for p in POPULATIONS}
    print(format_table(summaries))
    noise = " / ".join(f"{summaries[p]['noise_mm']:.2f}" for p in POPULATIONS)
    print(f"marker noise after triangulation: {noise} mm RMS; A's thresholds chosen, B's shown")
    for (p, i, _), r in zip(jobs, results, strict=True):
        for line in failures(r):
            print(f"{p} hand {i + 1}: {line}")
    return 0
