"""handpin: real-time 27-DoF hand pose from two cameras and six colour markers.

The public names are imported lazily, so ``import handpin`` is fast and a
command that needs only the model does not load OpenCV or meshcat. Type
checkers and IDEs see them through the ``TYPE_CHECKING`` imports below.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING

from handpin._version import __version__ as __version__

if TYPE_CHECKING:
    from handpin.calibration.keypoint_fit import fit_shape
    from handpin.calibration.shape_fit import ShapeFit, calibrate_shape
    from handpin.exceptions import HandpinError, InputError
    from handpin.ik.ccd import solve_ccd
    from handpin.ik.config import CCDConfig
    from handpin.ik.dls import DLSConfig, solve_dls
    from handpin.ik.problem import IKResult
    from handpin.model import JOINT_LIMITS_DEG, KEYPOINT_NAMES, MARKER_NAMES, HandModel, load_hand
    from handpin.registration.similarity import Registration
    from handpin.shape.hand import HandShape
    from handpin.tracker import Tracker
    from handpin.vision.chroma import ChromaModel
    from handpin.vision.lut import ColorLUT
    from handpin.vision.stereo import StereoRig


# public name -> the module that defines it (imported on first use)
_EXPORTS = {
    "load_hand": "handpin.model",
    "HandModel": "handpin.model",
    "MARKER_NAMES": "handpin.model",
    "KEYPOINT_NAMES": "handpin.model",
    "JOINT_LIMITS_DEG": "handpin.model",
    "solve_ccd": "handpin.ik.ccd",
    "CCDConfig": "handpin.ik.config",
    "IKResult": "handpin.ik.problem",
    "solve_dls": "handpin.ik.dls",
    "DLSConfig": "handpin.ik.dls",
    "StereoRig": "handpin.vision.stereo",
    "ColorLUT": "handpin.vision.lut",
    "ChromaModel": "handpin.vision.chroma",
    "Registration": "handpin.registration.similarity",
    "HandShape": "handpin.shape.hand",
    "fit_shape": "handpin.calibration.keypoint_fit",
    "calibrate_shape": "handpin.calibration.shape_fit",
    "ShapeFit": "handpin.calibration.shape_fit",
    "Tracker": "handpin.tracker",
    "HandpinError": "handpin.exceptions",
    "InputError": "handpin.exceptions",
}

__all__ = [  # the keys of _EXPORTS
    "CCDConfig",
    "ChromaModel",
    "ColorLUT",
    "DLSConfig",
    "HandModel",
    "HandShape",
    "HandpinError",
    "IKResult",
    "InputError",
    "JOINT_LIMITS_DEG",
    "KEYPOINT_NAMES",
    "MARKER_NAMES",
    "Registration",
    "ShapeFit",
    "StereoRig",
    "Tracker",
    "calibrate_shape",
    "fit_shape",
    "load_hand",
    "solve_ccd",
    "solve_dls",
]


def __getattr__(name: str) -> object:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'handpin' has no attribute {name!r}")
    value = getattr(import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
