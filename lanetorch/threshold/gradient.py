"""Gradient threshold: Sobel on grey (``kornia.filters.filter2d`` with OpenCV's kernels),
scaled per frame to 0-255 or relative to the local grey level, then a band.

Example:
    >>> import torch
    >>> img = torch.zeros(1, 3, 8, 8); img[..., 4:] = 1.0
    >>> gradient_threshold(img, 25, 100).shape
    torch.Size([1, 1, 8, 8])
"""

from __future__ import annotations

import functools

import cv2
import kornia
import torch
from torch import nn

from lanetorch.checkpoint import Thresholds
from lanetorch.threshold.band import band
from lanetorch.threshold.color import grey_255
from lanetorch.threshold.gradient_scale import mean_window, step_gain

_EPS = 1e-6


@functools.lru_cache(maxsize=8)
def sobel_kernels(ksize: int) -> torch.Tensor:
    """(2, k, k) float32: the x and y kernels of ``cv2.Sobel`` of size ``ksize`` (1, 3, 5
    or 7; 1 is OpenCV's 3x1 / 1x3 derivative, centred in a 3x3). For 3 these are Kornia's
    ``get_spatial_gradient_kernel2d("sobel", 1)``; Kornia has no larger first-order
    Sobel, so those come from ``cv2.getDerivKernels``."""
    if ksize == 3:
        return kornia.filters.get_spatial_gradient_kernel2d("sobel", 1).to(torch.float32)
    d, s = (torch.from_numpy(k.ravel()).to(torch.float32) for k in cv2.getDerivKernels(1, 0, ksize))
    n = max(len(d), len(s))
    d, s = (torch.nn.functional.pad(k, ((n - len(k)) // 2, (n - len(k)) // 2)) for k in (d, s))
    # x derivative: derivative along columns, smoothing along rows (and vice versa for y)
    return torch.stack([torch.outer(s, d), torch.outer(d, s)])


def sobel_xy(grey: torch.Tensor, ksize: int = 3) -> tuple[torch.Tensor, torch.Tensor]:
    """Sobel derivatives ``(gx, gy)``, each (B, 1, H, W), of ``grey`` (B, 1, H, W):
    ``kornia.filters.filter2d`` with OpenCV's kernels and its default
    ``BORDER_REFLECT_101`` border (Kornia's ``"reflect"``). On integer grey levels this is
    ``cv2.Sobel`` bit for bit: every partial sum is an integer that float32 holds exactly.

    Example:
        >>> grey = torch.zeros(1, 1, 5, 5); grey[..., 3:] = 10.0
        >>> gx, gy = sobel_xy(grey)
        >>> gx[0, 0, 2].tolist(), float(gy.abs().max())
        ([0.0, 0.0, 40.0, 40.0, 0.0], 0.0)
    """
    kernels = sobel_kernels(ksize)
    b, _, h, w = grey.shape
    # both derivatives in one grouped convolution: each frame twice, one kernel per copy
    # (a batch of frames through one kernel runs several times slower on CPU)
    pair = grey.expand(b, 2, h, w).reshape(2 * b, 1, h, w)
    out = kornia.filters.filter2d(pair, kernels.repeat(b, 1, 1), border_type="reflect")
    out = out.view(b, 2, h, w)
    return out[:, :1], out[:, 1:]


def scale_to_255(x: torch.Tensor, mode: str = "hard") -> torch.Tensor:
    """``255 * x / max(x)`` per frame; hard mode truncates as ``np.uint8`` does."""
    peak = x.flatten(1).amax(dim=1).clamp_min(_EPS).view(-1, 1, 1, 1)
    scaled = 255.0 * x / peak
    return torch.floor(scaled) if mode == "hard" else scaled


def scale_relative(strength: torch.Tensor, grey: torch.Tensor, ksize: int,
                   dark_offset: float, mode: str = "hard") -> torch.Tensor:
    """``100 * step / (local grey + dark_offset)``, clipped to 255: the edge's step in
    percent of the level around it. ``grey`` (B, 1, H, W) on 0-255; the local level is the
    mean over :func:`mean_window` (reflect-101 border, as OpenCV's ``boxFilter``). Hard
    mode floors; the sums are exact and the arithmetic float32, step for step as in the
    OpenCV backend, so both give the same levels."""
    k = mean_window(ksize)
    r = k // 2
    # exact integer sums (float32 holds them): Kornia's box_blur divides first
    padded = torch.nn.functional.pad(grey, (r, r, r, r), mode="reflect")
    total = torch.nn.functional.avg_pool2d(padded, k, stride=1, divisor_override=1)
    level = total.to(torch.float32) / float(k * k) + float(dark_offset)
    q = (100.0 / step_gain(ksize)) * strength.to(torch.float32) / level
    q = q.clamp(max=255.0).to(strength.dtype)
    return torch.floor(q) if mode == "hard" else q


def gradient_response(rgb: torch.Tensor, gradient_mode: str = "magnitude", ksize: int = 3,
                      mode: str = "hard", scale: str = "frame_max",
                      dark_offset: float = 20.0) -> tuple[torch.Tensor, torch.Tensor]:
    """Scaled gradient (B, 1, H, W) on 0-255 and direction ``atan2(|gy|, |gx|)`` in rad.

    ``scale``: ``"frame_max"`` (``255 * g / max(g)`` per frame, the assignment's) or
    ``"relative"`` (:func:`scale_relative`)."""
    grey = grey_255(rgb, mode)
    gx, gy = sobel_xy(grey, ksize)
    if gradient_mode == "x":
        strength = gx.abs()
    else:
        # the epsilon keeps d|g|/dg finite where the gradient is exactly zero
        strength = torch.sqrt(gx * gx + gy * gy + (0.0 if mode == "hard" else _EPS))
    direction = torch.atan2(gy.abs(), gx.abs() + (0.0 if mode == "hard" else _EPS))
    if scale == "relative":
        return scale_relative(strength, grey, ksize, dark_offset, mode), direction
    return scale_to_255(strength, mode), direction


def gradient_threshold(rgb: torch.Tensor, low, high, gradient_mode: str = "magnitude",
                       ksize: int = 3, mode: str = "hard", temperature: float = 4.0,
                       direction_band: tuple | None = None,
                       direction_temperature: float = 0.05, scale: str = "frame_max",
                       dark_offset: float = 20.0) -> torch.Tensor:
    """Binary (B, 1, H, W) of pixels whose scaled gradient lies in ``[low, high]``.

    Args:
        rgb: (B, 3, H, W) float RGB in [0, 1].
        low, high: band on the 0-255 scale (assignment default 25, 100).
        gradient_mode: ``"magnitude"``, ``"x"`` or ``"direction"`` (magnitude band AND
            ``direction_band`` in radians).
        scale, dark_offset: see :func:`gradient_response`.
    """
    scaled, direction = gradient_response(rgb, gradient_mode, ksize, mode, scale, dark_offset)
    out = band(scaled, low, high, mode, temperature)
    if gradient_mode == "direction" and direction_band is not None:
        out = out * band(direction, direction_band[0], direction_band[1], mode,
                         direction_temperature)
    return out


class GradientThreshold(nn.Module):
    """:func:`gradient_threshold` with learnable band edges (0-255 scale)."""

    def __init__(self, params: Thresholds):
        super().__init__()
        self.low = nn.Parameter(torch.tensor(float(params.gradient.low)))
        self.high = nn.Parameter(torch.tensor(float(params.gradient.high)))
        self.gradient_mode = params.gradient_mode
        self.ksize = params.sobel_kernel
        self.direction = ((params.direction_rad.low, params.direction_rad.high)
                          if params.gradient_mode == "direction" else None)
        self.temperature = params.temperature
        self.scale, self.dark_offset = params.gradient_scale, params.dark_offset

    def forward(self, rgb: torch.Tensor, mode: str = "hard") -> torch.Tensor:
        return gradient_threshold(rgb, self.low, self.high, self.gradient_mode, self.ksize,
                                  mode, self.temperature, self.direction, scale=self.scale,
                                  dark_offset=self.dark_offset)
