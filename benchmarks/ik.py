"""``scripts/benchmark.py ik``: CCD against damped least squares on natural motions.

Seeded natural motions (:mod:`handpin.synthetic.motions`) at 30 fps, each after a
short hold at q = 0; targets are the six markers by Pinocchio FK plus Gaussian
noise per coordinate; every frame is warm-started from the previous solution. All
solvers run interleaved per frame on the same targets, so a busy machine slows
them alike. Per solver and noise level: milliseconds per frame, the marker
residual, keypoint errors against the truth (the paper's Fig. 7), joint-angle
error and iterations. ``ccd`` is the default CCD, ``ccd-arm`` the earlier arm
steps, ``ccd-paper`` the paper's plain CCD.
"""

from __future__ import annotations

import argparse
import time
from typing import TYPE_CHECKING, Any, Callable, Sequence

import numpy as np

from handpin.cli import positive_float, seed_int

if TYPE_CHECKING:
    from handpin.ik.problem import IKResult
    from handpin.model import HandModel
    from handpin.types import FloatArray

    Solver = tuple[Callable[..., IKResult], Any]  # (solve function, its config)
    Row = tuple[str, float, float, float, float, float, float, float, float]

SOLVERS = ("ccd", "ccd-arm", "ccd-paper", "dls", "dls-plain")
NOISE_MM = (0.0, 1.0, 2.0)
HOLD = 0.5  # [s] at q = 0 before each motion; run but not scored


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``benchmark.py ik``."""
    parser.add_argument(
        "--seconds", type=positive_float, default=4.0, help="length of each motion after the hold [s] (default 4)"
    )
    parser.add_argument("--seed", type=seed_int, default=0, help="seed of the motions and the noise (default 0)")
    parser.add_argument(
        "--noise",
        type=float,
        nargs="+",
        default=list(NOISE_MM),
        metavar="MM",
        help="marker noise levels, standard deviation per coordinate [mm] (default 0 1 2)",
    )
    parser.add_argument(
        "--solvers", nargs="+", choices=SOLVERS, default=list(SOLVERS), help="solvers to compare (default all)"
    )
    parser.add_argument(
        "--motions",
        nargs="+",
        default=None,
        metavar="NAME",
        help="motions to run (default all of handpin.synthetic.motions.MOTIONS)",
    )
    parser.add_argument("--hand-length", type=positive_float, default=0.20, help="hand length [m] (default 0.20)")


def _solvers(names: Sequence[str]) -> dict[str, Solver]:
    from handpin.ik.ccd import solve_ccd
    from handpin.ik.config import CCDConfig
    from handpin.ik.dls import DLSConfig, solve_dls

    table: dict[str, Solver] = {
        "ccd": (solve_ccd, CCDConfig()),
        # the earlier default: soft coupling, arm steps on the tips as the digits' priors place them
        "ccd-arm": (solve_ccd, CCDConfig(palm_steps=False, hard_coupling=False, settled=0.0)),
        "ccd-paper": (solve_ccd, CCDConfig.paper()),
        "dls": (solve_dls, DLSConfig()),
        "dls-plain": (solve_dls, DLSConfig.plain()),
    }
    return {name: table[name] for name in names}


def _sequences(hand: HandModel, names: Sequence[str] | None, seconds: float, seed: int) -> list[tuple[str, FloatArray]]:
    from handpin.synthetic.motions import MOTIONS, natural_sequence

    chosen = list(MOTIONS) if names is None else names
    rng = np.random.default_rng(seed)
    return [
        (name, natural_sequence(hand, HOLD + 0.8 + seconds, 30.0, rng, neutral_hold=HOLD, names=[name]))
        for name in chosen
    ]


def measure(
    hand: HandModel, solvers: dict[str, Solver], sequences: list[tuple[str, FloatArray]], noise_mm: float, seed: int
) -> dict[str, dict[str, FloatArray]]:
    """Per solver: dict of arrays over the scored frames (times [s], errors [m], angles [rad])."""
    rng = np.random.default_rng(seed + 1)
    kp_ids = hand.keypoint_frame_ids
    tips = np.array(
        [hand.keypoint_names.index(n) for n in ("thumb_tip", "index_tip", "middle_tip", "ring_tip", "little_tip")]
    )
    out: dict[str, dict[str, list[Any]]] = {
        name: {"ms": [], "marker": [], "kp": [], "tip": [], "joint": [], "iters": []} for name in solvers
    }
    n_hold = int(round(HOLD * 30.0))
    for _, truth in sequences:
        markers = np.array([hand.marker_positions(q) for q in truth])
        targets = markers + rng.normal(0.0, noise_mm * 1e-3, markers.shape)
        kp_true = np.array([hand.frame_positions(q, kp_ids) for q in truth])
        q_est = {name: truth[0].copy() for name in solvers}
        for f in range(len(truth)):
            for name, (solve, cfg) in solvers.items():
                t0 = time.perf_counter()
                res = solve(hand, targets[f], q0=q_est[name], config=cfg)
                dt = time.perf_counter() - t0
                q_est[name] = res.q
                if f < n_hold:
                    continue
                rec = out[name]
                rec["ms"].append(dt * 1e3)
                rec["marker"].extend(res.marker_error)
                kp = np.linalg.norm(hand.frame_positions(res.q, kp_ids) - kp_true[f], axis=1)
                rec["kp"].append(kp.mean())
                rec["tip"].append(kp[tips].mean())
                rec["joint"].append(np.abs(res.q - truth[f]).mean())
                rec["iters"].append(res.iterations)
    return {name: {k: np.asarray(v) for k, v in rec.items()} for name, rec in out.items()}


def table_rows(results: dict[str, dict[str, FloatArray]], noise_mm: float) -> list[Row]:
    """One row per solver: timings, errors and iterations over the scored frames."""
    rows: list[Row] = []
    for name, r in results.items():
        rows.append(
            (
                name,
                noise_mm,
                float(np.median(r["ms"])),
                float(np.percentile(r["ms"], 95)),
                float(np.median(r["marker"]) * 1e3),
                float(r["kp"].mean() * 1e3),
                float(r["tip"].mean() * 1e3),
                float(np.degrees(r["joint"].mean())),
                float(r["iters"].mean()),
            )
        )
    return rows


HEADER = ("solver", "noise mm", "median ms", "p95 ms", "marker mm", "keypoint mm", "tip mm", "joint deg", "iters")


def format_table(rows: list[Row]) -> str:
    """A Markdown table of :func:`table_rows`."""
    lines = ["| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
    for name, noise, med, p95, marker, kp, tip, joint, iters in rows:
        lines.append(
            f"| {name} | {noise:g} | {med:.3f} | {p95:.3f} | {marker:.3f} | {kp:.2f} | {tip:.2f} "
            f"| {joint:.2f} | {iters:.1f} |"
        )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Solve every motion with every solver at every noise level; print the table."""
    import handpin
    from handpin.exceptions import InputError
    from handpin.synthetic.motions import MOTIONS

    if args.motions is not None:
        unknown = [m for m in args.motions if m not in MOTIONS]
        if unknown:
            raise InputError(f"unknown motion(s) {unknown}; motions are {', '.join(MOTIONS)}")
    if any(not 0 <= n < 100 for n in args.noise):
        raise InputError(f"--noise takes standard deviations in mm in [0, 100), got {args.noise}")
    hand = handpin.load_hand(hand_length=args.hand_length)
    solvers = _solvers(args.solvers)
    sequences = _sequences(hand, args.motions, args.seconds, args.seed)
    n_frames = sum(len(s) for _, s in sequences)
    print(
        f"IK benchmark: {len(sequences)} motions ({', '.join(n for n, _ in sequences)}), {n_frames} frames "
        f"at 30 fps per noise level, seed {args.seed}, hand_length {args.hand_length} m; warm-started; "
        f"the first {HOLD} s of each motion (q = 0) not scored"
    )
    rows = []
    for noise in args.noise:
        rows += table_rows(measure(hand, solvers, sequences, noise, args.seed), noise)
    print(format_table(rows))
    return 0
