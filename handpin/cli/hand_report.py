"""What ``calibrate.py hand`` prints and adds to the shape file: the fitted shape against the default proportions.

With a range-of-motion fit, each value's standard deviation, what the motion did not
determine (exactly the default, the fit's prior) and what it determined only together with
others (their split the default's).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from handpin.model import DIGITS, FINGERS
from handpin.shape.hand import SEGMENTS, HandShape

if TYPE_CHECKING:
    from handpin.calibration.shape_fit import ShapeFit
    from handpin.types import FloatArray


def shape_report(shape: HandShape, fit: ShapeFit | None = None) -> str:
    """The fitted shape next to the default proportions of its hand length, as lines of text.

    With ``fit`` (``calibrate_shape``): also each value's standard deviation, the marker residual
    and what the motion could not determine (marked ``*``: exactly the default, the fit's prior).
    """
    default = HandShape.default(shape.hand_length, shape.side)
    undetermined = set(fit.undetermined) if fit is not None else set()
    combined = set(fit.combined) if fit is not None else set()
    std = fit.uncertainty() if fit is not None else {}

    def mark(*names: str) -> str:
        return " *" if undetermined.intersection(names) else " ~" if combined.intersection(names) else ""

    def pm(*names: str) -> str:
        return f"{1000 * max(std[n] for n in names):>6.1f}" if std else ""

    lines = [
        f"hand length {1000 * shape.hand_length:.1f} mm (the default proportions compared with are of it)",
        "",
        f"{'segment':<18} {'default mm':>10} {'fitted mm':>10}{' +- mm' if std else ''} {'change %':>9}",
    ]
    for d in DIGITS:
        for segment, ref, value in zip(SEGMENTS[d], default.digits[d].lengths, shape.digits[d].lengths, strict=True):
            name = f"{d}_{segment}"
            change = 100 * (value / ref - 1)
            lines.append(f"{name:<18} {1000 * ref:>10.1f} {1000 * value:>10.1f}{pm(name)} {change:>+9.1f}" + mark(name))
    lines += [
        "",
        f"{'joint (palm frame)':<18} {'default x, y, z mm':>22} {'fitted x, y, z mm':>22}{' +- mm' if std else ''}"
        f" {'moved mm':>9}",
    ]
    for d in DIGITS:
        base_ref, base = np.array(default.digits[d].base), np.array(shape.digits[d].base)
        name = f"{d}_{'cm' if d == 'thumb' else 'mp'}"
        moved = 1000 * np.linalg.norm(base - base_ref)
        coords = [f"{d}_base_{c}" for c in "xyz"]
        lines.append(f"{name:<18} {_xyz(base_ref):>22} {_xyz(base):>22}{pm(*coords)} {moved:>9.1f}" + mark(*coords))
    ratios = ", ".join(
        f"{f} {shape.digits[f].dip_pip_ratio:.2f}"
        + (f" +- {std[f'{f}_dip_pip_ratio']:.2f}" if std else "")
        + mark(f"{f}_dip_pip_ratio")
        for f in FINGERS
    )
    lines += ["", f"DIP/PIP ratio: {ratios} (default {default.digits['index'].dip_pip_ratio:.2f})"]
    if fit is not None:
        lines += _fit_lines(fit)
    return "\n".join(lines)


def _fit_lines(fit: ShapeFit) -> list[str]:
    """The lines under the tables: the residual, and what the motion did not determine, or only together."""
    lines = [
        f"residual: {fit.residual_mm:.2f} mm RMS (the markers from the fitted hand, over the fitted frames); "
        "+- is one standard deviation from the fit (the largest coordinate's for a joint)"
    ]
    if fit.undetermined:
        lines.append(
            "* not determined by the motion (exactly the default, +- the prior's spread): "
            + ", ".join(fit.undetermined)
        )
    else:
        lines.append("every shape parameter was determined by the motion")
    if fit.combined:
        lines.append(
            "~ determined only together with others (what they add up to is fitted, the split among them "
            "is exactly the default proportions'): "
            + "; ".join(f"{name} with {', '.join(partners)}" for name, partners in fit.together)
        )
    return lines


def append_uncertainty(path: Path, fit: ShapeFit) -> None:
    """Add to the shape file, as comments, each parameter's standard deviation and whether the motion determined it."""
    from handpin.calibration.shape_fit import PARAMETERS

    undetermined, combined = set(fit.undetermined), dict(fit.together)
    lines = [
        "# calibrate.py hand: one standard deviation of each value from the fit [m, ratios]; 'prior' marks",
        "# what the motion did not determine: exactly the default proportions of hand_length (+- the prior's);",
        "# 'combined' what it determined only together with others: their sum fitted, their split the default's.",
    ]
    values, std = fit.parameters(), fit.uncertainty()
    for name in PARAMETERS:
        value, sd = values[name], std[name]
        tag = "  prior" if name in undetermined else ""
        if name in combined:
            tag = f"  combined with {', '.join(combined[name])}"
        lines.append(f"#   {name}: {value:.5f} +- {sd:.5f}{tag}")
    with open(path, "a", encoding="utf-8") as f:
        f.write("\n".join(lines) + "\n")


def _xyz(v: FloatArray) -> str:
    """(3,) metres as 'x, y, z' millimetres."""
    return ", ".join(f"{1000 * c:.1f}" for c in v)
