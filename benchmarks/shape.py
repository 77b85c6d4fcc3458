"""``scripts/benchmark.py shape``: tracking other hands with the default, the calibrated and the true shape.

For each hand of a seeded population (:func:`handpin.synthetic.population.population`,
segments up to +-15 % off the defaults): a range of motion following the calibration
protocol is rendered to markers in a camera frame (a seeded rigid registration plus
Gaussian noise) and :func:`handpin.calibrate_shape` fits the shape to it; a separate
natural motion is then tracked by the CCD, warm-started, with three models: the
default proportions sized by the neutral pose (registered rigidly on its neutral
hold), the calibrated shape (with the calibration's registration) and the true shape
(with the true registration). Keypoint and tip errors are measured in the camera
frame against the truth. Also: the fitted-vs-true segment and MP / CM errors, and
:func:`handpin.fit_shape` on the true keypoints plus noise.
"""

from __future__ import annotations

import argparse
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from handpin.cli import positive_float, seed_int

if TYPE_CHECKING:
    from handpin.model import HandModel
    from handpin.registration.similarity import Registration
    from handpin.shape.hand import HandShape
    from handpin.types import FloatArray

HOLD = 1.0  # [s] neutral hold at the start of the tracked motion; registration only, not scored
MODELS = ("default", "calibrated", "true")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``benchmark.py shape``."""
    parser.add_argument("--hands", type=int, default=5, help="hands in the population (default 5)")
    parser.add_argument(
        "--spread", type=float, default=0.15, help="segments drawn up to this fraction off the defaults (default 0.15)"
    )
    parser.add_argument("--seed", type=seed_int, default=0, help="seed of the hands, motions and noise (default 0)")
    parser.add_argument(
        "--noise",
        type=float,
        default=1.0,
        metavar="MM",
        help="marker noise, standard deviation per coordinate [mm] (default 1)",
    )
    parser.add_argument(
        "--keypoint-noise", type=float, default=2.0, metavar="MM", help="keypoint noise for fit_shape [mm] (default 2)"
    )
    parser.add_argument(
        "--seconds", type=positive_float, default=10.0, help="length of the tracked natural motion [s] (default 10)"
    )


def _camera(rng: np.random.Generator) -> tuple[FloatArray, FloatArray]:
    """A seeded rigid camera -> model transform (R, t): the hand about 0.6 m in front of the camera."""
    import pinocchio as pin

    R = pin.exp3(rng.normal(size=3) * 0.6)
    return R, np.array([0.1, -0.05, 0.6]) + rng.normal(size=3) * 0.05


def _to_camera(points: FloatArray, R: FloatArray, t: FloatArray) -> FloatArray:
    """Model-frame points (..., 3) -> camera frame, for ``p_model = R p_cam + t``."""
    return (points - t) @ R


def _track(
    hand: HandModel, registration: Registration, markers_cam: FloatArray, n_hold: int
) -> tuple[FloatArray, list[float]]:
    """Keypoints (F, 21, 3) in the camera frame of the CCD's warm-started solutions, and the ms per solve."""
    from handpin.ik.ccd import solve_ccd

    R, t = registration.rotation, registration.translation
    q = hand.neutral()
    out = np.empty((len(markers_cam), len(hand.keypoint_names), 3))
    ms = []
    for f, frame in enumerate(markers_cam):
        targets = registration.apply(frame)
        t0 = time.perf_counter()
        q = solve_ccd(hand, targets, q0=q).q
        if f >= n_hold:
            ms.append((time.perf_counter() - t0) * 1e3)
        out[f] = _to_camera(hand.keypoint_positions(q), R, t)
    return out, ms


def _segment_errors(fitted: HandShape, true: HandShape) -> tuple[float, float, float]:
    """(mean, max |segment error|, max MP / CM position error) [mm]."""
    a, b = fitted.segment_lengths(), true.segment_lengths()
    seg = np.array([abs(a[k] - b[k]) for k in b]) * 1e3
    base = (
        max(float(np.linalg.norm(np.subtract(fitted.digits[d].base, true.digits[d].base))) for d in true.digits) * 1e3
    )
    return float(seg.mean()), float(seg.max()), base


def measure_hand(
    shape: HandShape, rng: np.random.Generator, noise_mm: float, keypoint_noise_mm: float, seconds: float
) -> dict[str, Any]:
    """One hand: calibration, tracking with the three models, fitted-vs-true shape errors."""
    from handpin.calibration.keypoint_fit import fit_shape
    from handpin.calibration.shape_fit import calibrate_shape
    from handpin.model import load_hand
    from handpin.registration.neutral_fit import estimate_registration
    from handpin.registration.similarity import Registration
    from handpin.synthetic.population import natural_motion, range_of_motion

    true = load_hand(shape=shape)
    R, t = _camera(rng)
    noise = noise_mm * 1e-3
    q_rom, phases = range_of_motion(true, rng=rng)
    rom_cam = _to_camera(np.array([true.marker_positions(q) for q in q_rom]), R, t)
    t0 = time.perf_counter()
    fit = calibrate_shape(rom_cam + rng.normal(0.0, noise, rom_cam.shape), shape.side, phases)
    calib_s = time.perf_counter() - t0
    q_nat = natural_motion(true, HOLD + seconds, 30.0, rng, neutral_hold=HOLD)
    n_hold = int(round(HOLD * 30.0))
    nat_cam = _to_camera(np.array([true.marker_positions(q) for q in q_nat]), R, t)
    nat_cam = nat_cam + rng.normal(0.0, noise, nat_cam.shape)
    kp_true = _to_camera(np.array([true.keypoint_positions(q) for q in q_nat]), R, t)
    default = load_hand(hand_length=fit.shape.hand_length, side=shape.side)
    reg_default = estimate_registration(default, nat_cam[:n_hold], with_scale=False).registration
    models = {
        "default": (default, reg_default),
        "calibrated": (load_hand(shape=fit.shape), fit.registration),
        "true": (true, Registration(1.0, R, t, shape.hand_length, shape.side)),
    }
    tips = [true.keypoint_names.index(f"{d}_tip") for d in shape.digits]
    out: dict[str, Any] = {"calib_s": calib_s, "residual_mm": fit.residual_mm, "undetermined": fit.undetermined}
    for name, (hand, registration) in models.items():
        kp, ms = _track(hand, registration, nat_cam, n_hold)
        err = np.linalg.norm(kp[n_hold:] - kp_true[n_hold:], axis=2) * 1e3
        out[name] = (float(err.mean()), float(err[:, tips].mean()), float(np.median(ms)))
    out["seg_default"] = _segment_errors(default.shape, shape)
    out["seg_calibrated"] = _segment_errors(fit.shape, shape)
    kp_all = np.concatenate([_to_camera(np.array([true.keypoint_positions(q) for q in q_rom]), R, t), kp_true])
    noisy = kp_all + rng.normal(0.0, keypoint_noise_mm * 1e-3, kp_all.shape)
    out["seg_keypoints"] = _segment_errors(fit_shape(noisy, shape.side), shape)
    return out


HEADER = (
    "hand",
    "kp default mm",
    "kp calibrated mm",
    "kp true mm",
    "gap closed",
    "tip default mm",
    "tip calibrated mm",
    "tip true mm",
    "IK ms default / calibrated",
    "segments default mean/max mm",
    "segments calibrated mean/max mm",
    "MP/CM calibrated max mm",
    "fit_shape segments max mm",
    "fit_shape MP/CM max mm",
    "calibrate s",
    "residual mm",
)


def _row(label: str, r: dict[str, Any]) -> str:
    """One Markdown table row of a hand's (or the mean's) results."""
    kd, kc, kt = r["default"][0], r["calibrated"][0], r["true"][0]
    closed = (kd - kc) / (kd - kt) if kd - kt > 1e-9 else float("nan")
    cells = [
        label,
        f"{kd:.2f}",
        f"{kc:.2f}",
        f"{kt:.2f}",
        f"{closed:.0%}",
        f"{r['default'][1]:.2f}",
        f"{r['calibrated'][1]:.2f}",
        f"{r['true'][1]:.2f}",
        f"{r['default'][2]:.3f} / {r['calibrated'][2]:.3f}",
        f"{r['seg_default'][0]:.2f} / {r['seg_default'][1]:.2f}",
        f"{r['seg_calibrated'][0]:.2f} / {r['seg_calibrated'][1]:.2f}",
        f"{r['seg_calibrated'][2]:.2f}",
        f"{r['seg_keypoints'][1]:.2f}",
        f"{r['seg_keypoints'][2]:.2f}",
        f"{r['calib_s']:.1f}",
        f"{r['residual_mm']:.2f}",
    ]
    return "| " + " | ".join(cells) + " |"


def _mean(results: list[dict[str, Any]]) -> dict[str, Any]:
    """The per-key mean over the hands (tuples element-wise)."""
    out: dict[str, Any] = {}
    for key, value in results[0].items():
        if isinstance(value, tuple) and value and isinstance(value[0], float):
            out[key] = tuple(float(np.mean([r[key][i] for r in results])) for i in range(len(value)))
        elif isinstance(value, float):
            out[key] = float(np.mean([r[key] for r in results]))
    return out


def format_table(results: list[dict[str, Any]]) -> str:
    """The Markdown table: one row per hand and their mean."""
    lines = ["| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
    lines += [_row(str(i + 1), r) for i, r in enumerate(results)]
    lines.append(_row("mean", _mean(results)))
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Calibrate and track every hand of the population; print the table."""
    from handpin.exceptions import InputError
    from handpin.synthetic.population import population

    if not 1 <= args.hands <= 100:
        raise InputError(f"--hands must be between 1 and 100, got {args.hands}")
    if not 0 <= args.noise < 100 or not 0 <= args.keypoint_noise < 100:
        raise InputError("--noise and --keypoint-noise take standard deviations in mm in [0, 100)")
    shapes = population(args.hands, args.seed, spread=args.spread)
    rng = np.random.default_rng(args.seed + 1)
    print(
        f"Shape benchmark: {args.hands} hands up to +-{args.spread:.0%} off the default proportions "
        f"(seed {args.seed}); calibrate_shape on the protocol's range of motion, then CCD tracking of a "
        f"{args.seconds:g} s natural motion at 30 fps with {args.noise:g} mm marker noise; keypoint and tip "
        f"errors in the camera frame; fit_shape from all true keypoints with {args.keypoint_noise:g} mm noise"
    )
    results = [measure_hand(s, rng, args.noise, args.keypoint_noise, args.seconds) for s in shapes]
    print(format_table(results))
    undetermined = sorted({name for r in results for name in r["undetermined"]})
    print(f"undetermined by the range of motion (in any hand): {', '.join(undetermined) or 'none'}")
    return 0
