"""Known virtual stereo rigs and chessboard images rendered through them.

A board is rendered as a flat texture warped by the homography of its plane
(``cv2.warpPerspective``), at 3x resolution then area-averaged down, so the
corners are anti-aliased. A homography cannot bend lines, so rendered boards
are exact only for cameras without distortion.
"""

from __future__ import annotations

import cv2
import numpy as np

from handpin.vision.calibration import Chessboard
from handpin.vision.stereo import StereoRig

IMAGE_SIZE = (640, 480)  # (width, height) px


def make_rig(distortion: bool = True) -> StereoRig:
    """Two cameras 120 mm apart, slightly toed in, different intrinsics."""
    K1 = np.array([[600.0, 0.0, 322.0], [0.0, 598.0, 243.0], [0.0, 0.0, 1.0]])
    K2 = np.array([[612.0, 0.0, 315.0], [0.0, 609.0, 238.0], [0.0, 0.0, 1.0]])
    if distortion:
        D1 = np.array([-0.12, 0.06, 0.0008, -0.0005, 0.0])
        D2 = np.array([-0.09, 0.03, -0.0006, 0.0004, 0.0])
    else:
        D1 = D2 = np.zeros(5)
    R, _ = cv2.Rodrigues(np.array([0.01, -0.08, 0.004]))  # ~4.6 degrees toe-in
    T = np.array([-0.12, 0.003, 0.005])  # right camera ~120 mm to the left camera's +x
    return StereoRig(IMAGE_SIZE, K1, D1, K2, D2, R, T)


def board_texture(board: Chessboard, pixels_per_square: int):
    """A white-bordered board image and the homography board-plane metres -> texture px."""
    pps = pixels_per_square
    squares = np.indices((board.rows + 1, board.cols + 1)).sum(axis=0) % 2  # 0 = black top-left
    texture = np.kron(squares, np.ones((pps, pps))).astype(np.uint8) * 255
    texture = cv2.copyMakeBorder(texture, pps, pps, pps, pps, cv2.BORDER_CONSTANT, value=255)
    # Inner corner (0, 0) is at texture pixel 2*pps - 0.5 (edges sit between pixel centres).
    scale = pps / board.square
    offset = 2 * pps - 0.5
    plane_to_texture = np.array([[scale, 0.0, offset], [0.0, scale, offset], [0.0, 0.0, 1.0]])
    return texture, plane_to_texture


def render_board(
    board: Chessboard,
    K: np.ndarray,
    rvec: np.ndarray,
    tvec: np.ndarray,
    image_size=IMAGE_SIZE,
    background: int = 150,
    supersample: int = 3,
) -> np.ndarray:
    """A grey image of ``board`` at pose (rvec, tvec) seen by a distortion-free camera ``K``."""
    texture, plane_to_texture = board_texture(board, pixels_per_square=48)
    s = supersample
    # Output pixel u covers supersampled pixels s*u .. s*u + s-1, centred at s*u + (s-1)/2.
    K_s = K.copy()
    K_s[:2] *= s
    K_s[:2, 2] += (s - 1) / 2
    R, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64))
    plane_to_image = K_s @ np.column_stack([R[:, 0], R[:, 1], np.ravel(tvec)])
    H = plane_to_image @ np.linalg.inv(plane_to_texture)
    w, h = image_size
    big = cv2.warpPerspective(
        texture, H, (w * s, h * s), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=background
    )
    return cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA)


def board_outline(board: Chessboard) -> np.ndarray:
    """(4, 3) corners of the printed board (white border included), board frame, m."""
    lo, hi = -2 * board.square, np.array([board.cols + 1, board.rows + 1]) * board.square
    return np.array([[lo, lo, 0], [hi[0], lo, 0], [hi[0], hi[1], 0], [lo, hi[1], 0]], dtype=np.float64)


def random_board_poses(rig: StereoRig, board: Chessboard, count: int, seed: int = 0, margin: float = 15.0):
    """``count`` board poses (rvec, tvec) in the left frame, fully visible in both images."""
    rng = np.random.default_rng(seed)
    center = np.array([(board.cols - 1) / 2, (board.rows - 1) / 2, 0.0]) * board.square
    outline = board_outline(board)
    poses = []
    while len(poses) < count:
        angles = np.radians([rng.uniform(-35, 35), rng.uniform(-35, 35), rng.uniform(-20, 20)])
        R, _ = cv2.Rodrigues(angles)
        position = np.array([rng.uniform(-0.05, 0.1), rng.uniform(-0.06, 0.06), rng.uniform(0.45, 0.8)])
        t = position - R @ center
        corners_left = outline @ R.T + t
        uv_l, uv_r = rig.project(corners_left)
        w, h = rig.image_size
        inside = all(
            np.all(np.isfinite(uv))
            and uv[:, 0].min() > margin
            and uv[:, 1].min() > margin
            and uv[:, 0].max() < w - margin
            and uv[:, 1].max() < h - margin
            for uv in (uv_l, uv_r)
        )
        if inside:
            poses.append((cv2.Rodrigues(R)[0].ravel(), t))
    return poses


def render_pairs(rig: StereoRig, board: Chessboard, count: int, seed: int = 0):
    """``count`` (left, right) grey images of the board in random poses; rig must be distortion-free."""
    assert not rig.D1.any() and not rig.D2.any(), "warpPerspective cannot render lens distortion"
    pairs = []
    for rvec, t in random_board_poses(rig, board, count, seed):
        R_board = cv2.Rodrigues(rvec)[0]
        R_right = rig.R @ R_board
        t_right = rig.R @ t + rig.T
        left = render_board(board, rig.K1, rvec, t)
        right = render_board(board, rig.K2, cv2.Rodrigues(R_right)[0].ravel(), t_right)
        pairs.append((left, right))
    return pairs


def rotation_angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """Angle of the rotation taking Rb to Ra (degrees)."""
    cos = (np.trace(Ra @ Rb.T) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
