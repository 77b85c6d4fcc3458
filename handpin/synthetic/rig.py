"""A virtual stereo rig placed over the hand's working volume.

Two pinhole cameras with mild radial distortion look at the back of the hand
from above and in front of the fingertips, one beside the other along the left
camera's x axis (the baseline), both aimed at the same target point, so the
flat hand at q = 0 and the reach of the natural motions are seen by both.
:class:`Camera` is one camera of such a pair (K, D and its own ``cMm``), as
the renderer needs it.

Frames: the model frame ``m`` is the hand's (origin at the elbow, forearm and
open hand along +x, back of the hand +z, see ``models/hand.urdf.xacro``); the
left camera frame ``c`` is OpenCV's (x right, y down, z forward along the
optical axis) and is the stereo world frame. ``cMm`` is the placement of the
model frame in the left camera frame, ``p_c = cMm * p_m``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Sequence

import cv2
import numpy as np
import pinocchio as pin

from handpin.exceptions import InputError
from handpin.vision.stereo import StereoRig

if TYPE_CHECKING:
    from handpin.model import HandModel
    from handpin.types import ArrayLike, FloatArray

# Where the cameras aim [m, model frame]: the middle of the volume the natural motions
# (handpin.synthetic.motions) sweep with the default right hand (forearm 0.26 m, hand 0.20 m):
# x 0.21..0.46, y -0.14..0.25 (the forearm swings toward the thumb side), z -0.16..0.18.
DEFAULT_TARGET = (0.34, 0.05, 0.0)
# Where the cameras stand (see virtual_rig): a little toward the little finger's side, since
# in a grasp the ring and little nails turn away from a camera straight ahead (docs/synthetic.md).
DEFAULT_ELEVATION_DEG = 45.0
DEFAULT_AZIMUTH_DEG = -30.0
DEFAULT_REACH = 0.46  # [m] elbow to middle fingertip of that hand; rig_for_hand scales by it
# Mild barrel distortion, OpenCV order (k1, k2, p1, p2, k3); the right camera's differs a little.
MILD_DISTORTION = ((-0.08, 0.02, 0.0005, -0.0003, 0.0), (-0.06, 0.015, -0.0004, 0.0002, 0.0))
_UP = np.array([0.0, 0.0, 1.0])  # the table's normal, model frame


@dataclass(frozen=True, eq=False)
class Camera:
    """One pinhole camera looking at the hand.

    Attributes:
        K: (3, 3) intrinsic matrix [px]; D: OpenCV distortion coefficients.
        cMm: placement of the model frame in this camera's frame.
        image_size: (width, height) [px].
    """

    K: FloatArray
    D: FloatArray
    cMm: pin.SE3
    image_size: tuple[int, int] = (640, 480)

    def __post_init__(self) -> None:
        K, D = np.asarray(self.K, dtype=float), np.asarray(self.D, dtype=float).ravel()
        if K.shape != (3, 3):
            raise InputError(f"Camera.K must be a 3x3 intrinsic matrix, got shape {K.shape}")
        if not isinstance(self.cMm, pin.SE3):
            raise InputError(f"Camera.cMm must be a pinocchio.SE3, got {type(self.cMm).__name__}")
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "D", D)
        object.__setattr__(self, "image_size", (int(self.image_size[0]), int(self.image_size[1])))

    @classmethod
    def stereo_pair(cls, rig: StereoRig, cMm: pin.SE3) -> tuple[Camera, Camera]:
        """The (left, right) cameras of a stereo rig whose left camera sees the model at ``cMm``."""
        rMl = pin.SE3(np.array(rig.R), np.array(rig.T))
        return (cls(rig.K1, rig.D1, cMm, rig.image_size), cls(rig.K2, rig.D2, rMl * cMm, rig.image_size))

    def project(self, points_m: ArrayLike) -> FloatArray:
        """(N, 3) model-frame points [m] -> (N, 2) distorted pixels; NaN rows behind the camera."""
        pc = np.asarray(points_m, dtype=float) @ self.cMm.rotation.T + self.cMm.translation
        return project_camera_frame(pc, self.K, self.D)


def project_camera_frame(pc: FloatArray, K: FloatArray, D: FloatArray) -> FloatArray:
    """(N, 3) camera-frame points [m] -> (N, 2) distorted pixels (OpenCV model); NaN rows behind the camera."""
    out = np.full((len(pc), 2), np.nan)
    ok = pc[:, 2] > 0
    if ok.any():
        uv, _ = cv2.projectPoints(pc[ok].reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)
        out[ok] = uv.reshape(-1, 2)
    return out


def look_at(eye: ArrayLike, target: ArrayLike) -> pin.SE3:
    """The placement ``mMc`` of an OpenCV camera at ``eye`` aimed at ``target`` (both m, model frame).

    The camera's x axis (image right) is horizontal, i.e. perpendicular to the
    table normal +z, and its y axis (image down) points downward-ish, so the
    image is not rolled. The camera must not look straight up or down.
    """
    eye_m = np.asarray(eye, dtype=float)
    z = np.asarray(target, dtype=float) - eye_m
    if not np.linalg.norm(z) > 0:
        raise InputError("the camera's eye and target must be different points")
    z /= np.linalg.norm(z)
    x = np.cross(z, _UP)
    if np.linalg.norm(x) < 1e-9:
        raise InputError("the camera must not look straight up or down (its image roll is undefined)")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return pin.SE3(np.column_stack([x, y, z]), eye_m)


def intrinsics(
    image_size: Sequence[int], fov_deg: float, principal_offset: Sequence[float] = (0.0, 0.0), focal_scale: float = 1.0
) -> FloatArray:
    """A (3, 3) pinhole matrix for a horizontal field of view ``fov_deg`` [deg] (square pixels).

    The principal point is the image centre ((w - 1) / 2, (h - 1) / 2) px plus
    ``principal_offset`` px; ``focal_scale`` multiplies the focal length.
    """
    w, h = image_size
    if not 1.0 < fov_deg < 170.0:
        raise InputError(f"fov_deg must be a horizontal field of view in degrees in (1, 170), got {fov_deg!r}")
    f = focal_scale * (w / 2.0) / math.tan(math.radians(fov_deg) / 2.0)
    return np.array(
        [[f, 0.0, (w - 1) / 2.0 + principal_offset[0]], [0.0, f, (h - 1) / 2.0 + principal_offset[1]], [0.0, 0.0, 1.0]]
    )


def virtual_rig(
    baseline: float = 0.12,
    distance: float = 0.5,
    image_size: Sequence[int] = (640, 480),
    fov_deg: float = 60.0,
    distortion: ArrayLike = MILD_DISTORTION,
    elevation_deg: float = DEFAULT_ELEVATION_DEG,
    azimuth_deg: float = DEFAULT_AZIMUTH_DEG,
    target: ArrayLike = DEFAULT_TARGET,
) -> tuple[StereoRig, pin.SE3]:
    """Two cameras over the hand; returns ``(rig, cMm)``.

    Args:
        baseline: distance between the optical centres [m]; the right camera
            sits on the left camera's +x axis (image right) and is turned to
            look at the same target.
        distance: from the left camera's centre to ``target`` [m].
        image_size: (width, height) of both images [px].
        fov_deg: horizontal field of view of the left camera [deg]; the right
            camera's focal length is 1 % longer and its principal point 3 px
            off, so left/right mix-ups show.
        distortion: (D1, D2) OpenCV distortion coefficients of the cameras,
            or one sequence used for both; zeros for ideal pinholes.
        elevation_deg: angle of the line of sight above the table plane
            [deg]; 90 would be straight down (not allowed).
        azimuth_deg: where the cameras stand around the target, about the
            model's +z [deg]: 0 in front of the fingertips (on the +x side,
            looking back toward the elbow), 90 on the thumb side (+y) of a right hand.
        target: the point both cameras look at [m, model frame].

    Returns:
        ``rig``: a :class:`~handpin.vision.stereo.StereoRig` (left camera = world frame).
        ``cMm``: the placement of the model frame in the left camera frame.
    """
    if not 0.0 < baseline < distance:
        raise InputError(f"baseline must be in metres in (0, distance={distance}), got {baseline!r}")
    if not 0.0 < distance <= 10.0:
        raise InputError(f"distance must be in metres in (0, 10], got {distance!r}")
    if not 0.0 < elevation_deg < 90.0:
        raise InputError(f"elevation_deg must be in (0, 90) degrees above the table, got {elevation_deg!r}")
    d1, d2 = _distortion_pair(distortion)
    aim = np.asarray(target, dtype=float)
    if aim.shape != (3,):
        raise InputError(f"target must be a 3-D point in metres (model frame), got shape {aim.shape}")

    el, az = math.radians(elevation_deg), math.radians(azimuth_deg)
    toward_eye = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    mMl = look_at(aim + distance * toward_eye, aim)
    eye_right = mMl.act(np.array([baseline, 0.0, 0.0]))
    mMr = look_at(eye_right, aim)
    rMl = mMr.actInv(mMl)  # left-camera coordinates -> right-camera coordinates

    K1 = intrinsics(image_size, fov_deg)
    K2 = intrinsics(image_size, fov_deg, principal_offset=(3.0, -2.0), focal_scale=1.01)
    width, height = image_size
    rig = StereoRig(image_size=(width, height), K1=K1, D1=d1, K2=K2, D2=d2, R=rMl.rotation, T=rMl.translation)
    return rig, mMl.inverse()


def rig_for_hand(
    hand: HandModel, distance: float = 0.5, baseline: float = 0.12, **kwargs: Any
) -> tuple[StereoRig, pin.SE3]:
    """:func:`virtual_rig` aimed at this hand's working volume; returns ``(rig, cMm)``.

    The default target and ``distance`` [m] are scaled by the hand's reach
    (forearm + hand length) over the default hand's 0.46 m, so a hand of any
    size fills the images alike, and the target and the azimuth are mirrored
    (y -> -y) for a left hand; ``baseline`` [m] and the other arguments pass
    through unchanged.
    """
    scale = (hand.forearm_length + hand.hand_length) / DEFAULT_REACH
    mirror = 1.0 if hand.side == "right" else -1.0
    x, y, z = DEFAULT_TARGET
    target = scale * np.array([x, mirror * y, z])
    kwargs.setdefault("azimuth_deg", mirror * DEFAULT_AZIMUTH_DEG)
    return virtual_rig(baseline=baseline, distance=scale * distance, target=target, **kwargs)


def _distortion_pair(distortion: ArrayLike) -> tuple[FloatArray, FloatArray]:
    arr = np.asarray(distortion, dtype=float)
    if arr.ndim == 1:
        return arr, arr
    if arr.ndim == 2 and arr.shape[0] == 2:
        return arr[0], arr[1]
    raise InputError(f"distortion must be one coefficient vector or a pair (D1, D2), got shape {arr.shape}")
