"""Region-of-interest polygon mask."""

from __future__ import annotations

import cv2
import numpy as np
import torch


def roi_mask(image_size: tuple[int, int], polygon: np.ndarray | None) -> torch.Tensor:
    """Mask (1, 1, H, W) that is 1 inside ``polygon`` ((N, 2) image pixels), all ones if None.

    Example:
        >>> roi_mask((4, 4), np.array([[0, 0], [1, 0], [1, 1], [0, 1]])).sum().item()
        4.0
    """
    w, h = image_size
    return torch.from_numpy(roi_mask_u8(image_size, polygon)).float().view(1, 1, h, w)


def roi_mask_u8(image_size: tuple[int, int], polygon: np.ndarray | None) -> np.ndarray:
    """:func:`roi_mask` as an (H, W) uint8 0/1 array (for the OpenCV path).

    Example:
        >>> int(roi_mask_u8((4, 4), np.array([[0, 0], [1, 0], [1, 1], [0, 1]])).sum())
        4
    """
    w, h = image_size
    if polygon is None:
        return np.ones((h, w), np.uint8)
    mask = np.zeros((h, w), np.uint8)
    cv2.fillPoly(mask, [np.round(polygon).astype(np.int32)], 1)
    return mask


class RegionOfInterest(torch.nn.Module):
    """Multiply (B, C, H, W) by a fixed polygon mask (see :func:`roi_mask`).

    Example:
        >>> op = RegionOfInterest((4, 4), np.array([[0, 0], [1, 0], [1, 1], [0, 1]]))
        >>> op(torch.ones(1, 1, 4, 4)).sum().item()
        4.0
    """

    def __init__(self, image_size: tuple[int, int], polygon: np.ndarray | None):
        super().__init__()
        self.register_buffer("mask", roi_mask(image_size, polygon))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.mask
