"""Perspective transform to the bird's-eye view, differentiable in the source points.

The matrix comes from ``kornia.geometry.transform.get_perspective_transform`` and the warp
is ``kornia.geometry.transform.warp_perspective`` where the whole view lies in front of
the camera. Where part of it lies beyond the horizon (a pose far off while fitting, a view
reaching behind the camera) the sampling positions are computed here, because there
``warp_perspective``, like ``cv2.warpPerspective``, divides by a negative ``w`` and samples
the mirror image of the road behind the camera; this module samples nothing there
(``tests/test_kornia_ops.py::test_warp_beyond_the_horizon_samples_nothing``).

Kornia is imported inside the functions: the OpenCV inference path uses
:func:`source_positions` and never needs it (~0.15 s).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn


def perspective_matrices(src_points: torch.Tensor, dst_points: torch.Tensor
                         ) -> tuple[torch.Tensor, torch.Tensor]:
    """``M`` (3, 3) taking image pixels to bird's-eye pixels, and ``Minv``.

    The same matrix as ``cv2.getPerspectiveTransform(src, dst)``; differentiable.
    """
    import kornia  # imported here: the OpenCV inference path never needs it (~0.15 s)

    src = src_points.to(torch.float64).unsqueeze(0)
    dst = dst_points.to(torch.float64).unsqueeze(0)
    M = kornia.geometry.transform.get_perspective_transform(src, dst)[0]
    M = M / M[2, 2]
    Minv = torch.linalg.inv(M)
    return M, Minv / Minv[2, 2]


def sampling_grid(image_to_bev: torch.Tensor, image_size: tuple[int, int],
                  bev_size: tuple[int, int]) -> torch.Tensor:
    """``grid_sample`` grid (1, Hb, Wb, 2): for each bird's-eye pixel, where it comes from
    in the image, in normalised [-1, 1] coordinates (pixel centres, align_corners=True);
    beyond the horizon far outside, so that it samples nothing."""
    import kornia

    wb, hb = bev_size
    w, h = image_size
    Minv = torch.linalg.inv(image_to_bev.to(torch.float64))
    # scaled so the bird's-eye origin has w = 1: then w <= 0 means beyond the horizon
    Minv = Minv / Minv[2, 2]
    v, u = torch.meshgrid(torch.arange(hb, dtype=torch.float64),
                          torch.arange(wb, dtype=torch.float64), indexing="ij")
    p = torch.stack([u, v, torch.ones_like(u)], dim=-1) @ Minv.T
    xy = p[..., :2] / p[..., 2:3]
    # points beyond the horizon must sample nothing
    xy = torch.where(p[..., 2:3] > 0, xy, torch.full_like(xy, -1e6))
    return kornia.geometry.conversions.normalize_pixel_coordinates(xy, h, w).unsqueeze(0)


def in_front_of_camera(image_to_bev: torch.Tensor, bev_size: tuple[int, int]) -> bool:
    """Whether every bird's-eye pixel of ``bev_size`` comes from in front of the camera:
    the homogeneous ``w`` of ``image_to_bev^-1 (u, v, 1)`` is affine in ``(u, v)``, so its
    sign at the four corners decides."""
    wb, hb = bev_size
    Minv = torch.linalg.inv(image_to_bev.detach().to(torch.float64))
    Minv = Minv / Minv[2, 2]
    corners = torch.tensor([[0.0, 0.0, 1.0], [wb - 1.0, 0.0, 1.0], [0.0, hb - 1.0, 1.0],
                            [wb - 1.0, hb - 1.0, 1.0]], dtype=torch.float64)
    return bool(((corners @ Minv[2]) > 0).all())


def source_positions(image_to_bev: np.ndarray, bev_size: tuple[int, int]
                     ) -> tuple[np.ndarray, np.ndarray]:
    """(map_x, map_y), each (Hb, Wb) float64: the image pixel each bird's-eye pixel comes
    from, as :func:`sampling_grid` in pixels (NumPy, for ``cv2.remap``); beyond the
    horizon -1e6, which samples nothing."""
    wb, hb = bev_size
    m_inv = np.linalg.inv(np.asarray(image_to_bev, np.float64))
    m_inv = m_inv / m_inv[2, 2]
    v, u = np.meshgrid(np.arange(hb, dtype=np.float64), np.arange(wb, dtype=np.float64),
                       indexing="ij")
    p = np.stack([u, v, np.ones_like(u)], axis=-1) @ m_inv.T
    front = p[..., 2] > 0
    z = np.where(front, p[..., 2], 1.0)
    map_x = np.where(front, p[..., 0] / z, -1e6)
    map_y = np.where(front, p[..., 1] / z, -1e6)
    return map_x, map_y


def warp_to_bev(image: torch.Tensor, image_to_bev: torch.Tensor, bev_size: tuple[int, int],
                grid: torch.Tensor | None = None) -> torch.Tensor:
    """Warp (B, C, H, W) to the bird's-eye view (B, C, Hb, Wb), bilinear, zeros outside,
    as ``cv2.warpPerspective(img, M, bev_size)``: ``kornia.geometry.transform.
    warp_perspective`` when the whole view is in front of the camera, else
    ``kornia.geometry.transform.remap`` over :func:`sampling_grid` (nothing beyond the
    horizon). Pass a precomputed ``grid`` to skip recomputing it (hard mode, fixed
    geometry)."""
    import kornia

    h, w = image.shape[-2:]
    wb, hb = bev_size
    if grid is None and in_front_of_camera(image_to_bev, bev_size):
        M = image_to_bev.to(image.dtype).expand(image.shape[0], 3, 3)
        return kornia.geometry.transform.warp_perspective(
            image, M, (hb, wb), mode="bilinear", padding_mode="zeros", align_corners=True)
    if grid is None:
        grid = sampling_grid(image_to_bev, (w, h), bev_size)
    grid = grid.to(image.dtype).expand(image.shape[0], -1, -1, -1)
    return kornia.geometry.transform.remap(image, grid[..., 0], grid[..., 1], mode="bilinear",
                                           padding_mode="zeros", align_corners=True,
                                           normalized_coordinates=True)


class PerspectiveTransform(nn.Module):
    """Bird's-eye warp with learnable ``src_points`` (4, 2) image pixels; fixed
    ``dst_points``. For a fixed camera in hard mode the sampling grid is cached."""

    def __init__(self, src_points, dst_points, image_size, bev_size):
        super().__init__()
        self.src_points = nn.Parameter(torch.as_tensor(src_points, dtype=torch.float64).clone())
        self.register_buffer("dst_points", torch.as_tensor(dst_points, dtype=torch.float64))
        self.image_size, self.bev_size = tuple(image_size), tuple(bev_size)
        self._grid = None

    def matrices(self) -> tuple[torch.Tensor, torch.Tensor]:
        return perspective_matrices(self.src_points, self.dst_points)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        M, _ = self.matrices()
        if self.src_points.requires_grad and torch.is_grad_enabled():
            return warp_to_bev(image, M, self.bev_size)
        if self._grid is None:
            self._grid = sampling_grid(M.detach(), self.image_size, self.bev_size)
        return warp_to_bev(image, M, self.bev_size, self._grid)
