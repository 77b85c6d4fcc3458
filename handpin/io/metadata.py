"""The records a poses file carries besides its frames: the run's header, and each registration.

``{"type": "header", ...}`` is what is known at the start (handpin version, the hand model with
its whole shape, joint, keypoint and marker names, units, the rig file, the source's nominal
rate); ``{"type": "registration", ...}`` is written whenever a registration is made (or given),
with the similarity and the coarse proportions it fitted. JSONL writes them as lines of their
own, CSV as ``#`` comment lines; frame records have no ``type``. :func:`hand_from_metadata`
builds the model a file was tracked with back from them (``convert.py``, the BVH output).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from handpin._version import __version__
from handpin.exceptions import InputError
from handpin.model import KEYPOINT_NAMES
from handpin.registration.proportions import PROPORTION_NAMES, registration_shape
from handpin.registration.similarity import Registration
from handpin.shape.hand import DIGITS, HandShape

if TYPE_CHECKING:
    from handpin.model import HandModel
    from handpin.registration.neutral_fit import RegistrationFit

HEADER = "header"
REGISTRATION = "registration"
UNITS = {
    "t": "s",
    "t_cams": "s",
    "q": "rad",
    "markers": "m, model frame",
    "marker_error_mm": "mm",
    "ms": "ms",
    "skew_ms": "ms",
    "keypoints": "m, left camera frame",
}


def shape_dict(shape: HandShape) -> dict[str, Any]:
    """A shape as the mapping its YAML file holds (:meth:`HandShape.from_dict` reads it back exactly)."""
    return {
        "side": shape.side,
        "hand_length": shape.hand_length,
        "forearm_length": shape.forearm_length,
        "marker_offset": shape.marker_offset,
        "digits": {
            d: {
                "base": list(shape.digits[d].base),
                "lengths": list(shape.digits[d].lengths),
                "dip_pip_ratio": shape.digits[d].dip_pip_ratio,
            }
            for d in DIGITS
        },
    }


def header_record(
    hand: HandModel,
    *,
    shape_file: str | None = None,
    rig_file: str | None = None,
    fps: float | None = None,
    source: str | None = None,
) -> dict[str, Any]:
    """The header record of a run tracked with ``hand`` (before any registration changes it)."""
    return {
        "type": HEADER,
        "handpin": __version__,
        "hand": {
            "hand_length": hand.hand_length,
            "side": hand.side,
            "shape_file": shape_file,
            "shape": shape_dict(hand.shape),
        },
        "joint_names": list(hand.joint_names),
        "keypoint_names": list(KEYPOINT_NAMES),
        "marker_names": list(hand.marker_names),
        "units": dict(UNITS),
        "rig": rig_file,
        "fps": fps,
        "source": source,
    }


def registration_record(
    registration: Registration,
    fit: RegistrationFit | None = None,
    *,
    frame: int | None = None,
    t: float | None = None,
    given: str | None = None,
    marker_names: tuple[str, ...] | None = None,
) -> dict[str, Any]:
    """A registration record: the similarity, its proportions and (when fitted) how well it fitted.

    ``frame`` / ``t``: the frame it was made at (None for one ``given`` from a file at the start).
    """
    proportions = registration.proportions
    record: dict[str, Any] = {
        "type": REGISTRATION,
        "frame": frame,
        "t": t,
        "given": given,
        "scale": registration.scale,
        "rotation": registration.rotation.tolist(),
        "translation": registration.translation.tolist(),
        "hand_length": registration.hand_length,
        "side": registration.side,
        "proportions": None if proportions is None else dict(zip(PROPORTION_NAMES, proportions, strict=True)),
        "rms_mm": None,
        "marker_residual_mm": None,
    }
    if fit is not None:
        record["rms_mm"] = _finite(fit.rms_mm)
        residual = [_finite(v) for v in np.asarray(fit.marker_residual_mm, dtype=np.float64)]
        names = marker_names or tuple(f"marker_{k}" for k in range(len(residual)))
        record["marker_residual_mm"] = dict(zip(names, residual, strict=True))
    return record


def _finite(value: float) -> float | None:
    value = float(value)
    return value if np.isfinite(value) else None


def registration_from_record(record: Mapping[str, Any]) -> Registration:
    """The :class:`Registration` of a registration record; InputError if it is malformed."""
    try:
        proportions = record.get("proportions")
        factors = None if proportions is None else tuple(float(proportions[n]) for n in PROPORTION_NAMES)
        return Registration(
            float(record["scale"]),
            np.array(record["rotation"], dtype=np.float64),
            np.array(record["translation"], dtype=np.float64),
            record.get("hand_length"),
            record.get("side"),
            factors,
        )
    except (KeyError, TypeError, ValueError, InputError) as exc:
        raise InputError(f"a registration record that cannot be read: {exc}") from None


def hand_from_metadata(header: Mapping[str, Any] | None, registration: Mapping[str, Any] | None = None) -> HandModel:
    """The model a file was tracked with: the header's shape, or the registration's coarse proportions.

    As the tracker does: a registration with proportions replaces the model by the proportioned
    one. No header (a file written before them): the default model.
    """
    from handpin.model import load_hand

    shape = None
    if header is not None:
        hand = header.get("hand") or {}
        try:
            shape = HandShape.from_dict(hand["shape"]) if hand.get("shape") is not None else None
        except Exception as exc:  # noqa: BLE001 - a ModelError or a malformed mapping alike
            raise InputError(f"the header's hand shape cannot be read: {exc}") from None
        if shape is None:
            shape = HandShape.default(float(hand.get("hand_length") or 0.20), str(hand.get("side") or "right"))
    if registration is not None:
        proportioned = registration_shape(registration_from_record(registration))
        if proportioned is not None:
            shape = proportioned
    return load_hand(shape=shape)
