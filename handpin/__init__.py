"""handpin: real-time 27-DoF hand pose from two cameras and six colour markers.

The public names are imported lazily, so ``import handpin`` is fast and a
command that needs only the model does not load OpenCV or meshcat.
"""

from importlib import import_module

__version__ = "0.1.0"

_EXPORTS = {
    "load_hand": "handpin.model",
    "HandModel": "handpin.model",
    "MARKER_NAMES": "handpin.model",
    "JOINT_LIMITS_DEG": "handpin.model",
    "solve_ccd": "handpin.ik.ccd",
    "CCDConfig": "handpin.ik.ccd",
    "IKResult": "handpin.ik.ccd",
    "solve_dls": "handpin.ik.dls",
    "DLSConfig": "handpin.ik.dls",
    "StereoRig": "handpin.vision.stereo",
    "ColorLUT": "handpin.vision.markers",
    "Registration": "handpin.registration",
    "Tracker": "handpin.tracker",
    "HandpinError": "handpin.exceptions",
    "InputError": "handpin.exceptions",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'handpin' has no attribute {name!r}")
    value = getattr(import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
