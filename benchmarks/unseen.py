"""``scripts/benchmark.py unseen``: the 15 joints six markers cannot see, tracked with the person's own shape.

For each recording of 21 keypoints (F, 21, 3) with a neutral hold at its start: the
hold registers the model rigidly (its keypoints at q = 0 onto the hold's median
keypoints), :func:`handpin.fit_shape` fits the shape to the first half of the motion
after the hold, and the second half is tracked from a cold start by
:func:`handpin.solve_ccd` (its default configuration, which is also the tracker's:
:class:`~handpin.stages.pose.PoseSolver` warm-starts it the same way and its output
filter is off by default) with six targets, the wrist and the five fingertips, as
keypoint frames (``--targets keypoints``) or the six marker frames aimed at the
recording's markers (``--targets markers``). The error of the other 15 keypoints
(MP, PIP, DIP joints and the thumb's CM, MP, IP) is measured in the recording's frame,
with three shapes: the default proportions at the fitted hand length, the fitted
shape, and the true shape (the project's own hands) or the shape fitted to the whole
motion (recordings whose true shape is not in the model's terms).

Recordings: the validation scenes' truth (``../shared/validation/*/truth.npz`` beside the checkout,
rendered by another generator: data the project did not make) and a seeded population
of the project's own hands (:func:`handpin.synthetic.population.population`) doing its
natural motions.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from handpin.cli import positive_float, seed_int

if TYPE_CHECKING:
    from handpin.model import HandModel
    from handpin.registration.similarity import Registration
    from handpin.shape.hand import HandShape
    from handpin.types import FloatArray

VALIDATION = Path(__file__).resolve().parents[2] / "shared" / "validation"  # beside the checkout, as score.py is
HOLD_FRAMES = 45  # the validation scenes' neutral hold [frames]
FINGER_NAMES = ("index", "middle", "ring", "little")
SIX = ("wrist", "thumb_tip", "index_tip", "middle_tip", "ring_tip", "little_tip")
# the 15 keypoints the six targets leave to the model and its priors, by joint type
TYPES = {
    "MP": tuple(f"{f}_mp" for f in FINGER_NAMES),
    "PIP": tuple(f"{f}_pip" for f in FINGER_NAMES),
    "DIP": tuple(f"{f}_dip" for f in FINGER_NAMES),
    "thumb": ("thumb_cm", "thumb_mp", "thumb_ip"),
}
COLUMNS = ("unseen", "tips", *TYPES)
SHAPES = ("default", "fitted", "true")
MIN_SECONDS = 7.0  # [s] the shortest synthetic motion that holds each of the natural motions


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``benchmark.py unseen``."""
    parser.add_argument("--hands", type=int, default=5, help="hands of the project's population (default 5; 0: none)")
    parser.add_argument("--seed", type=seed_int, default=0, help="seed of the hands, motions and noise (default 0)")
    parser.add_argument(
        "--seconds", type=positive_float, default=12.0, help="motion per synthetic hand after its hold [s] (default 12)"
    )
    parser.add_argument(
        "--noise",
        type=float,
        default=1.0,
        metavar="MM",
        help="synthetic keypoint noise, per coordinate [mm] (default 1)",
    )
    parser.add_argument(
        "--targets", choices=("keypoints", "markers"), default="keypoints", help="what the six targets are"
    )
    parser.add_argument(
        "--validation", type=Path, default=VALIDATION, help=f"the validation scenes' folder (default {VALIDATION})"
    )


@dataclass(frozen=True)
class Recording:
    """One recording: keypoints (F, 21, 3) [m] (and the six markers (F, 6, 3), or None), its hold and hand."""

    label: str
    keypoints: FloatArray
    markers: FloatArray | None
    hold: int
    side: str
    true_shape: HandShape | None = None


def joint_errors(estimated: FloatArray, truth: FloatArray) -> dict[str, float]:
    """Mean keypoint error [mm] of (F, 21, 3) estimates [m] against the truth: unseen, tips and per joint type."""
    from handpin.model import KEYPOINT_NAMES

    index = {n: i for i, n in enumerate(KEYPOINT_NAMES)}
    err = np.linalg.norm(np.asarray(estimated) - np.asarray(truth), axis=2) * 1e3
    unseen = [i for n, i in index.items() if n not in SIX]
    out = {"unseen": float(err[:, unseen].mean()), "tips": float(err[:, [index[n] for n in SIX[1:]]].mean())}
    out |= {t: float(err[:, [index[n] for n in names]].mean()) for t, names in TYPES.items()}
    return out


def neutral_registration(hand: HandModel, hold: FloatArray) -> Registration:
    """The rigid camera -> model registration putting the hold's median keypoints (F, 21, 3) on the model's at q = 0."""
    from handpin.registration.similarity import Registration, umeyama

    s, R, t = umeyama(np.nanmedian(hold, axis=0), hand.keypoint_positions(hand.neutral()), with_scale=False)
    return Registration(s, R, t, hand.hand_length, hand.side)


def track(hand: HandModel, rec: Recording, first: int, targets: str) -> FloatArray:
    """The keypoints (F', 21, 3) [m, the recording's frame] of tracking ``rec`` from frame ``first`` on, cold start."""
    from handpin.ik.ccd import solve_ccd

    registration = neutral_registration(hand, rec.keypoints[: rec.hold])
    six = [hand.keypoint_names.index(n) for n in SIX]
    use_markers = targets == "markers"
    if use_markers and rec.markers is None:
        raise ValueError(f"{rec.label} has no markers")
    seq = rec.markers if use_markers else rec.keypoints[:, six]
    assert seq is not None
    frames = None if use_markers else SIX
    q = None
    out = np.empty((len(rec.keypoints) - first, len(hand.keypoint_names), 3))
    for i, f in enumerate(range(first, len(rec.keypoints))):
        q = solve_ccd(hand, registration.apply(seq[f]), q0=q, frames=frames).q
        out[i] = registration.inverse_apply(hand.keypoint_positions(q))
    return out


def measure(rec: Recording, targets: str) -> dict[str, dict[str, float]]:
    """Shape name -> :func:`joint_errors` of tracking the second half of ``rec``'s motion with that shape."""
    from handpin.calibration.keypoint_fit import fit_shape
    from handpin.model import load_hand

    motion = rec.keypoints[rec.hold :]
    half = len(motion) // 2
    first = rec.hold + half
    fitted = fit_shape(motion[:half], side=rec.side)
    true = rec.true_shape if rec.true_shape is not None else fit_shape(motion, side=rec.side)
    shapes = {
        "default": load_hand(hand_length=fitted.hand_length, side=rec.side),
        "fitted": load_hand(shape=fitted),
        "true": load_hand(shape=true),
    }
    truth = rec.keypoints[first:]
    return {name: joint_errors(track(hand, rec, first, targets), truth) for name, hand in shapes.items()}


def validation_recordings(folder: Path) -> list[Recording]:
    """The validation scenes' truth as recordings (none if the folder is missing)."""
    import json

    scenes_file = folder / "scenes.json"
    if not scenes_file.is_file():
        return []
    scenes = json.loads(scenes_file.read_text())
    out = []
    for name, scene in scenes.items():
        truth = folder / name / "truth.npz"
        if not truth.is_file():
            continue
        with np.load(truth) as d:
            kp, markers = np.array(d["keypoints"]), np.array(d["markers"])
        args = scene.get("track_args", [])
        side = args[args.index("--side") + 1] if "--side" in args else ("left" if "left" in name else "right")
        out.append(Recording(name, kp, markers, int(scene.get("neutral_hold_frames", HOLD_FRAMES)), side))
    return out


def synthetic_recordings(n: int, seed: int, seconds: float, noise_mm: float) -> list[Recording]:
    """``n`` hands of the project's population doing its natural motions: keypoints and markers plus noise."""
    from handpin.model import load_hand
    from handpin.synthetic.population import natural_motion, population

    rng = np.random.default_rng(seed + 1)
    out = []
    hold_s, fps = 1.0, 30.0
    for i, shape in enumerate(population(n, seed) if n else []):
        hand = load_hand(shape=shape)
        q = natural_motion(hand, hold_s + seconds, fps, rng, neutral_hold=hold_s)
        kp = np.array([hand.keypoint_positions(qi) for qi in q])
        markers = np.array([hand.marker_positions(qi) for qi in q])
        kp += rng.normal(0.0, noise_mm * 1e-3, kp.shape)
        markers += rng.normal(0.0, noise_mm * 1e-3, markers.shape)
        out.append(Recording(f"hand {i + 1}", kp, markers, int(hold_s * fps), shape.side, shape))
    return out


def format_rows(label: str, result: dict[str, dict[str, float]]) -> list[str]:
    """Markdown rows of one recording (or mean): one per shape."""
    return [
        "| " + " | ".join([label, shape] + [f"{result[shape][c]:.2f}" for c in COLUMNS]) + " |"
        for shape in SHAPES
        if shape in result
    ]


def mean_result(results: list[dict[str, dict[str, float]]]) -> dict[str, dict[str, float]]:
    """The per shape and column mean over recordings."""
    return {s: {c: float(np.mean([r[s][c] for r in results])) for c in COLUMNS} for s in results[0]}


def table(title: str, labelled: list[tuple[str, dict[str, dict[str, float]]]]) -> str:
    """A Markdown table of recordings and their mean."""
    lines = [title, "", "| recording | shape | " + " | ".join(f"{c} mm" for c in COLUMNS) + " |"]
    lines.append("|" + "---|" * (2 + len(COLUMNS)))
    for label, result in labelled:
        lines += format_rows(label, result)
    lines += format_rows("mean", mean_result([r for _, r in labelled]))
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Measure the validation scenes and the population; print the tables."""
    from handpin.exceptions import InputError

    if not 0 <= args.hands <= 100:
        raise InputError(f"--hands must be between 0 and 100, got {args.hands}")
    if not 0 <= args.noise < 100:
        raise InputError(f"--noise takes a standard deviation in mm in [0, 100), got {args.noise}")
    if args.seconds < MIN_SECONDS:
        raise InputError(f"--seconds must be at least {MIN_SECONDS} (every natural motion once), got {args.seconds}")
    print(
        f"Unseen joints: fit_shape on the first half of each motion, {args.targets} of the wrist and the tips "
        "tracked over the second half (solve_ccd's default configuration, the tracker's); mean errors [mm]"
    )
    validation = validation_recordings(args.validation)
    if validation:
        rows = [(r.label, measure(r, args.targets)) for r in validation]
        print(table(f"\nValidation truth ({args.validation}; 'true' = fit_shape on the whole motion)", rows))
    else:
        print(f"\nno validation scenes in {args.validation}")
    synthetic = synthetic_recordings(args.hands, args.seed, args.seconds, args.noise)
    if synthetic:
        rows = [(r.label, measure(r, args.targets)) for r in synthetic]
        print(table(f"\nThe project's population (seed {args.seed}, {args.noise:g} mm keypoint noise)", rows))
    return 0
