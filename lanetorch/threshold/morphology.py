"""Noise removal on the combined binary: morphological opening and small-blob removal."""

from __future__ import annotations

import cv2
import numpy as np
import torch
import torch.nn.functional as F


def opening(binary: torch.Tensor, kernel_px: int) -> torch.Tensor:
    """Grey opening (erode then dilate) of (B, 1, H, W) with a square ``kernel_px`` window.

    On 0/1 input it equals ``cv2.morphologyEx(MORPH_OPEN)`` with a rectangular kernel;
    on soft input it is a min/max filter through which gradients flow.
    """
    if kernel_px <= 1:
        return binary
    r0 = (kernel_px - 1) // 2
    r1 = kernel_px - 1 - r0
    # erosion pads with 1 and dilation with 0, as OpenCV's default border for morphology
    eroded = -F.max_pool2d(F.pad(-binary, (r0, r1, r0, r1), value=-1.0), kernel_px, stride=1)
    return F.max_pool2d(F.pad(eroded, (r1, r0, r1, r0), value=0.0), kernel_px, stride=1)


def remove_small_blobs(binary: np.ndarray, min_blob_px: int) -> np.ndarray:
    """Drop 8-connected components smaller than ``min_blob_px`` from a (H, W) 0/1 uint8."""
    if min_blob_px <= 0:
        return binary
    n, labels, stats, _ = cv2.connectedComponentsWithStats(binary, connectivity=8)
    keep = stats[:, cv2.CC_STAT_AREA] >= min_blob_px
    keep[0] = False
    return keep[labels].astype(np.uint8)


def bev_length_filter(bev: np.ndarray, min_length_px: int) -> np.ndarray:
    """Keep the pixels of a (Hb, Wb) 0/1 uint8 bird's-eye mask that lie in a vertical run
    (along the road) of at least ``min_length_px``: an opening with a vertical line, as
    ``cv2.morphologyEx(MORPH_OPEN)`` with a (1, k) kernel (rows beyond the view count as
    on for the erosion, so a run that leaves the view is kept).

    Example:
        >>> m = np.zeros((10, 3), np.uint8); m[1:8, 0] = 1; m[4:6, 2] = 1
        >>> bev_length_filter(m, 4).sum(axis=0).tolist()
        [7, 0, 0]
    """
    if min_length_px <= 1:
        return bev
    kernel = np.ones((int(min_length_px), 1), np.uint8)
    return cv2.morphologyEx(bev, cv2.MORPH_OPEN, kernel)


def bev_length_px(ckpt) -> int:
    """A checkpoint's ``morphology.bev_min_length_m`` in bird's-eye rows."""
    return int(round(ckpt.morphology.bev_min_length_m / ckpt.metres_per_pixel[1]))


def remove_noise(binary: torch.Tensor, open_kernel_px: int, min_blob_px: int,
                 mode: str = "hard") -> torch.Tensor:
    """Opening, then (hard mode only, it is not differentiable) small-blob removal."""
    out = opening(binary, open_kernel_px)
    if mode == "hard" and min_blob_px > 0:
        arrays = [remove_small_blobs(m[0].to(torch.uint8).numpy(), min_blob_px) for m in out]
        out = torch.from_numpy(np.stack(arrays)[:, None]).to(binary.dtype)
    return out


class RemoveNoise(torch.nn.Module):
    """:func:`remove_noise` with its parameters (a checkpoint's ``morphology`` block)."""

    def __init__(self, open_kernel_px: int = 0, min_blob_px: int = 0):
        super().__init__()
        self.open_kernel_px, self.min_blob_px = open_kernel_px, min_blob_px

    def forward(self, binary: torch.Tensor, mode: str = "hard") -> torch.Tensor:
        return remove_noise(binary, self.open_kernel_px, self.min_blob_px, mode)
