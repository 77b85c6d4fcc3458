"""``scripts/benchmark.py ik``: CCD against damped least squares on natural motions.

Seeded natural motions (:mod:`handpin.synthetic.motions`: grasp, tapping, opposition,
wrist, forearm) at 30 fps, each after a short hold at q = 0 where tracking
starts; targets are the six markers by Pinocchio FK plus Gaussian noise of
0, 1 and 2 mm per coordinate; every frame is warm-started from the previous
frame's solution (the smoothness prior pulls toward it too). ``ccd`` is the default
CCD (palm steps, hard DIP-PIP coupling), ``ccd-arm`` the earlier arm steps,
``ccd-paper`` the paper's plain CCD. All solvers run in
the same process on the same targets, interleaved per frame, so a busy machine
slows them alike. Per solver and noise level it prints the median and p95
milliseconds per frame, the median marker error (the residual the solver
reports), the mean keypoint position error over the 21 keypoints and at the 5
tips (against ground truth; the paper's Fig. 7 measure), the mean joint-angle
error and the mean iterations (CCD sweeps / LM iterations).
"""

from __future__ import annotations

import time

import numpy as np

from handpin.cli import positive_float

SOLVERS = ("ccd", "ccd-arm", "ccd-paper", "dls", "dls-plain")
NOISE_MM = (0.0, 1.0, 2.0)
HOLD = 0.5  # [s] at q = 0 before each motion; run but not scored


def add_arguments(parser):
    parser.add_argument("--seconds", type=positive_float, default=4.0,
                        help="length of each motion after the hold [s] (default 4)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the motions and the noise (default 0)")
    parser.add_argument("--noise", type=float, nargs="+", default=list(NOISE_MM), metavar="MM",
                        help="marker noise levels, standard deviation per coordinate [mm] (default 0 1 2)")
    parser.add_argument("--solvers", nargs="+", choices=SOLVERS, default=list(SOLVERS),
                        help="solvers to compare (default all)")
    parser.add_argument("--motions", nargs="+", default=None, metavar="NAME",
                        help="motions to run (default all of handpin.synthetic.motions.MOTIONS)")
    parser.add_argument("--hand-length", type=positive_float, default=0.20, help="hand length [m] (default 0.20)")


def _solvers(names):
    from handpin.ik.ccd import CCDConfig, solve_ccd
    from handpin.ik.dls import DLSConfig, solve_dls

    table = {
        "ccd": (solve_ccd, CCDConfig()),
        # the earlier default: soft coupling, arm steps on the tips as the digits' priors place them
        "ccd-arm": (solve_ccd, CCDConfig(palm_steps=False, hard_coupling=False, settled=0.0)),
        "ccd-paper": (solve_ccd, CCDConfig.paper()),
        "dls": (solve_dls, DLSConfig()),
        "dls-plain": (solve_dls, DLSConfig.plain()),
    }
    return {name: table[name] for name in names}


def _sequences(hand, names, seconds, seed):
    from handpin.synthetic.motions import MOTIONS, natural_sequence

    names = list(MOTIONS) if names is None else names
    rng = np.random.default_rng(seed)
    return [(name, natural_sequence(hand, HOLD + 0.8 + seconds, 30.0, rng, neutral_hold=HOLD, names=[name]))
            for name in names]


def measure(hand, solvers, sequences, noise_mm, seed):
    """Per solver: dict of arrays over the scored frames (times [s], errors [m], angles [rad])."""
    rng = np.random.default_rng(seed + 1)
    kp_ids = hand.keypoint_frame_ids
    tips = np.array([hand.keypoint_names.index(n) for n in ("thumb_tip", "index_tip", "middle_tip",
                                                            "ring_tip", "little_tip")])
    out = {name: {"ms": [], "marker": [], "kp": [], "tip": [], "joint": [], "iters": []} for name in solvers}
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


def table_rows(results, noise_mm):
    rows = []
    for name, r in results.items():
        rows.append((name, noise_mm, np.median(r["ms"]), np.percentile(r["ms"], 95), np.median(r["marker"]) * 1e3,
                     r["kp"].mean() * 1e3, r["tip"].mean() * 1e3, np.degrees(r["joint"].mean()), r["iters"].mean()))
    return rows


HEADER = ("solver", "noise mm", "median ms", "p95 ms", "marker mm", "keypoint mm", "tip mm", "joint deg", "iters")


def format_table(rows):
    lines = ["| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
    for name, noise, med, p95, marker, kp, tip, joint, iters in rows:
        lines.append(f"| {name} | {noise:g} | {med:.3f} | {p95:.3f} | {marker:.3f} | {kp:.2f} | {tip:.2f} "
                     f"| {joint:.2f} | {iters:.1f} |")
    return "\n".join(lines)


def run(args) -> int:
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
    print(f"IK benchmark: {len(sequences)} motions ({', '.join(n for n, _ in sequences)}), {n_frames} frames "
          f"at 30 fps per noise level, seed {args.seed}, hand_length {args.hand_length} m; warm-started; "
          f"the first {HOLD} s of each motion (q = 0) not scored")
    rows = []
    for noise in args.noise:
        rows += table_rows(measure(hand, solvers, sequences, noise, args.seed), noise)
    print(format_table(rows))
    return 0
