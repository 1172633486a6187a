"""Pinhole camera over a flat road: the exact image <-> bird's-eye homography.

Conventions (shared by the generator, the checkpoints and the fitter):

* Road frame: ``X`` lateral metres (right positive), ``Z`` forward metres from the
  camera, the road plane is ``Y = +height_m`` below the camera (y down).
* Camera angles in radians: ``pitch`` positive looks down, ``yaw`` positive looks
  right, ``roll`` positive turns the image clockwise.
* Metric bird's-eye view of ``bev_size = (W, H)`` pixels: column ``u`` maps to
  ``X = (u - W/2) * mx`` and row ``v`` to ``Z = z_near_m + (H - v) * my``; the bottom
  row is nearest, the camera's centre line is the middle column.

Every function accepts torch tensors (differentiable, used by the fitter) and the
numpy wrappers return float64 arrays.
"""

from __future__ import annotations

import math

import numpy as np
import torch


def rotation_level_to_camera(pitch: torch.Tensor, yaw: torch.Tensor,
                             roll: torch.Tensor) -> torch.Tensor:
    """Rotation ``R`` (3, 3) taking level-frame vectors into camera coordinates."""
    cp, sp = torch.cos(pitch), torch.sin(pitch)
    cy, sy = torch.cos(yaw), torch.sin(yaw)
    cr, sr = torch.cos(roll), torch.sin(roll)
    one, zero = torch.ones_like(cp), torch.zeros_like(cp)
    rx = torch.stack([one, zero, zero, zero, cp, -sp, zero, sp, cp]).reshape(3, 3)
    ry = torch.stack([cy, zero, -sy, zero, one, zero, sy, zero, cy]).reshape(3, 3)
    rz = torch.stack([cr, sr, zero, -sr, cr, zero, zero, zero, one]).reshape(3, 3)
    return rz @ rx @ ry


def intrinsics(fx: torch.Tensor, fy: torch.Tensor, cx: torch.Tensor,
               cy: torch.Tensor) -> torch.Tensor:
    """Camera matrix ``K`` (3, 3) in pixels."""
    zero, one = torch.zeros_like(fx), torch.ones_like(fx)
    return torch.stack([fx, zero, cx, zero, fy, cy, zero, zero, one]).reshape(3, 3)


def ground_to_image(K: torch.Tensor, R: torch.Tensor, height_m: torch.Tensor) -> torch.Tensor:
    """Homography (3, 3) from road coordinates ``(X, Z, 1)`` in metres to image pixels."""
    e1 = torch.tensor([1.0, 0.0, 0.0], dtype=K.dtype)
    e3 = torch.tensor([0.0, 0.0, 1.0], dtype=K.dtype)
    e2h = torch.stack([torch.zeros_like(height_m), height_m, torch.zeros_like(height_m)])
    return K @ R @ torch.stack([e1, e3, e2h], dim=1)


def bev_to_ground(bev_size: tuple[int, int], metres_per_pixel: tuple[float, float],
                  z_near_m: float, dtype=torch.float64) -> torch.Tensor:
    """Affine map (3, 3) from bird's-eye pixels ``(u, v, 1)`` to road metres ``(X, Z, 1)``."""
    w, h = bev_size
    mx, my = metres_per_pixel
    return torch.tensor([[mx, 0.0, -mx * w / 2.0],
                         [0.0, -my, z_near_m + my * h],
                         [0.0, 0.0, 1.0]], dtype=dtype)


def image_to_bev_from_pose(fx, fy, cx, cy, pitch, yaw, roll, height_m,
                           bev_size: tuple[int, int], metres_per_pixel: tuple[float, float],
                           z_near_m: float) -> torch.Tensor:
    """Homography (3, 3) from image pixels to bird's-eye pixels, normalised so ``H[2, 2] = 1``.

    All camera arguments are 0-d tensors (or floats); gradients flow to every one.
    """
    args = [torch.as_tensor(a, dtype=torch.float64) for a in
            (fx, fy, cx, cy, pitch, yaw, roll, height_m)]
    fx, fy, cx, cy, pitch, yaw, roll, height_m = args
    K = intrinsics(fx, fy, cx, cy)
    R = rotation_level_to_camera(pitch, yaw, roll)
    bev_to_image = ground_to_image(K, R, height_m) @ bev_to_ground(bev_size, metres_per_pixel,
                                                                   z_near_m)
    H = torch.linalg.inv(bev_to_image)
    return H / H[2, 2]


def apply_homography(H: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Map ``points`` (..., 2) through ``H`` (3, 3)."""
    ones = torch.ones_like(points[..., :1])
    p = torch.cat([points, ones], dim=-1) @ H.transpose(-1, -2)
    return p[..., :2] / p[..., 2:3]


def default_dst_points(bev_size: tuple[int, int]) -> np.ndarray:
    """The 4 bird's-eye corners used as ``dst_points``: bottom-left, bottom-right,
    top-right, top-left, at a quarter of the width in from each side."""
    w, h = bev_size
    return np.array([[0.25 * w, h], [0.75 * w, h], [0.75 * w, 0.0], [0.25 * w, 0.0]])


def src_points_from_homography(image_to_bev: np.ndarray, dst_points: np.ndarray) -> np.ndarray:
    """Image points (4, 2) that ``image_to_bev`` sends to ``dst_points``."""
    H = torch.as_tensor(np.linalg.inv(np.asarray(image_to_bev, dtype=np.float64)))
    return apply_homography(H, torch.as_tensor(dst_points, dtype=torch.float64)).numpy()


def horizon_row(fy: float, cy: float, pitch: float) -> float:
    """Image row (px) of the horizon of a level road for a camera with no roll."""
    return cy - fy * np.tan(pitch)


def ground_to_image_np(camera: dict[str, float]) -> np.ndarray:
    """:func:`ground_to_image` (3, 3) float64 of a checkpoint ``camera`` block."""
    t = {k: torch.tensor(float(camera[k]), dtype=torch.float64)
         for k in ("fx", "fy", "cx", "cy", "pitch", "yaw", "roll", "height_m")}
    K = intrinsics(t["fx"], t["fy"], t["cx"], t["cy"])
    R = rotation_level_to_camera(t["pitch"], t["yaw"], t["roll"])
    return ground_to_image(K, R, t["height_m"]).numpy()


def ground_distance_m(camera: dict[str, float], u_px: float, v_px: float) -> float:
    """Forward distance ``Z`` (m) of the road point seen at image pixel ``(u, v)``; inf
    where the pixel's ray does not meet the road in front of the camera (sky)."""
    G = ground_to_image_np(camera)
    p = np.linalg.solve(G, np.array([u_px, v_px, 1.0]))
    if abs(p[2]) < 1e-12:
        return float("inf")
    x, z = p[0] / p[2], p[1] / p[2]
    depth = (G @ np.array([x, z, 1.0]))[2]   # K's last row is (0, 0, 1): camera depth
    return float(z) if depth > 0 and z > 0 else float("inf")


def bev_range_m(camera: dict[str, float], image_size: tuple[int, int],
                hood_rows_px: int = 0, dash_m: float = 3.0,
                rows_per_dash: float = 4.0) -> tuple[float, float]:
    """``(z_near_m, z_far_m)`` of a bird's-eye view that this camera fills.

    Near: where the lowest image row that sees the road (above ``hood_rows_px`` rows of
    bonnet) meets it, at the image's centre column: a nearer start would be black, a
    farther one throws away the widest, best-resolved rows. Far: where a dash of
    ``dash_m`` still spans ``rows_per_dash`` image rows (rows per metre of road fall as
    ``f h / Z**2``); beyond it dashes and gaps blur together and a lane's pixels no longer
    tell its curve. Near rounded to, far down to, 0.1 m.

    Example:
        >>> kitti = {"fx": 721.5, "fy": 721.5, "cx": 609.6, "cy": 172.9, "pitch": 0.0,
        ...          "yaw": 0.0, "roll": 0.0, "height_m": 1.65}
        >>> bev_range_m(kitti, (1242, 375))
        (5.9, 29.9)
    """
    w, h = image_size
    bottom = h - 1 - int(hood_rows_px) + 0.5
    z_near = ground_distance_m(camera, w / 2.0, bottom)
    if not math.isfinite(z_near):
        raise ValueError("the camera does not see the road at the bottom of the image "
                         "(pitched up too far?)")
    G = ground_to_image_np(camera)

    def row(z: float) -> float:
        p = G @ np.array([0.0, z, 1.0])
        return float(p[1] / p[2])

    def rows_per_dash_at(z: float) -> float:
        return abs(row(z + dash_m / 2) - row(z - dash_m / 2))

    # rows per dash fall monotonically with distance: bisect for the far edge
    lo, hi = z_near + dash_m, 1000.0
    if rows_per_dash_at(lo) < rows_per_dash:
        z_far = lo
    else:
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if rows_per_dash_at(mid) >= rows_per_dash else (lo, mid)
        z_far = lo
    return round(z_near, 1), math.floor(z_far * 10.0 + 1e-9) / 10.0


def front_sign(image_to_bev: np.ndarray) -> float:
    """The sign of ``w`` in ``image_to_bev @ (u, v, 1)`` for image points in front of the
    camera. A homography is defined up to scale, so after normalising ``H[2, 2] = 1`` the
    road may lie on either side; the bird's-eye view's own pixels are in front."""
    H = np.asarray(image_to_bev, np.float64)
    p = np.linalg.solve(H, np.array([0.0, 0.0, 1.0]))
    return 1.0 if p[2] > 0 else -1.0


def image_points_to_bev(image_to_bev: np.ndarray, points_px: np.ndarray) -> np.ndarray:
    """Bird's-eye pixels (N, 2) of image points (N, 2); NaN for points that do not lie on
    the road in front of the camera (above the horizon)."""
    H = np.asarray(image_to_bev, np.float64)
    pts = np.asarray(points_px, np.float64).reshape(-1, 2)
    p = np.c_[pts, np.ones(len(pts))] @ H.T
    ok = p[:, 2] * front_sign(H) > 1e-12
    out = np.full((len(pts), 2), np.nan)
    out[ok] = p[ok, :2] / p[ok, 2:3]
    return out
