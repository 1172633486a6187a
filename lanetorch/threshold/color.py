"""Colour channels on the 0-255 scale, through ``kornia.color``.

Hard mode reproduces OpenCV's 8-bit conversions, checked on all 2^24 8-bit colours
(``tests/test_kornia_ops.py``):

* grey: ``kornia.color.rgb_to_grayscale`` with the fixed-point weights of Kornia's own
  uint8 path (OpenCV's ``COLOR_RGB2GRAY``), bit for bit;
* HLS L and S: ``kornia.color.rgb_to_hls`` of the 8-bit levels, bit for bit;
* HSV S: ``kornia.color.rgb_to_hsv`` (OpenCV divides through an integer table for 8-bit
  HSV, so about 1 % of colours differ by one level, as before);
* LAB b*: ``kornia.color.rgb_to_lab`` (OpenCV's 8-bit LAB uses lookup tables: one level
  at most);
* hue: hand-written, because Kornia's hue, in radians, rounds on the other side of a
  half-level for 16 times as many colours as OpenCV's own formula does (see
  :func:`hue_180`).

Soft mode gives the same quantities unrounded and differentiable; Kornia guards its
divisions where max == min, so grey pixels give finite values and gradients.
"""

from __future__ import annotations

import weakref

import kornia
import numpy as np
import torch

_EPS = 1e-6

# OpenCV's COLOR_RGB2GRAY weights for 8-bit images, 0.299, 0.587 and 0.114 in units of
# 2^-15 (the weights of kornia.color.rgb_to_grayscale for uint8 input). On the 0-255
# levels every product and sum is exact in float32, so floor(grey + 0.5) is the uint8
# result, without Kornia's slower int32 path.
_GREY_WEIGHTS_8BIT = torch.tensor([9798.0, 19235.0, 3735.0]) / 32768.0


def _to_255(rgb: torch.Tensor, mode: str) -> torch.Tensor:
    x = rgb * 255.0
    return torch.round(x) if mode == "hard" else x


def grey_255(rgb: torch.Tensor, mode: str = "hard") -> torch.Tensor:
    """Grey level (B, 1, H, W) on 0-255 from RGB (B, 3, H, W) in [0, 1].

    hard: OpenCV's ``COLOR_RGB2GRAY`` of the 8-bit levels, bit for bit; soft:
    ``0.299 R + 0.587 G + 0.114 B``.
    """
    x = _to_255(rgb, mode)
    if mode == "hard":
        weights = _GREY_WEIGHTS_8BIT.to(x.dtype)
        return torch.floor(kornia.color.rgb_to_grayscale(x, rgb_weights=weights) + 0.5)
    return kornia.color.rgb_to_grayscale(x)


_INV_255 = float(np.float32(1.0 / 255.0))


def _unit(rgb: torch.Tensor, mode: str) -> torch.Tensor:
    """Hard mode: the 8-bit levels times float32(1/255), as OpenCV's 8-bit colour
    conversions do; ``u8 / 255`` differs in the last bit and flips L, S and H levels that
    sit on a rounding tie (7 % of L values on a real frame)."""
    return torch.round(rgb * 255.0) * _INV_255 if mode == "hard" else rgb


_last_hls: tuple | None = None  # (weakref to the input, its version, hard-mode HLS)


def _hls(rgb: torch.Tensor, mode: str) -> torch.Tensor:
    """``kornia.color.rgb_to_hls`` (B, 3, H, W): H in rad, L and S in [0, 1]. Hard mode
    with ``eps=0``: then S is OpenCV's ``diff / (max + min)`` (or ``2 - max - min``).

    Kornia computes all three channels at once (about twice the time of S alone), so the
    hard-mode result for the last input is kept: the colour bands ask for S and L of the
    same frames in turn. The input is held by a weak reference and its version counter,
    so a new or changed tensor is never served an old result."""
    global _last_hls
    if mode != "hard":
        return kornia.color.rgb_to_hls(rgb, eps=_EPS)
    if _last_hls is not None:
        ref, version, hls = _last_hls
        if ref() is rgb and rgb._version == version:
            return hls
    with torch.no_grad():
        hls = kornia.color.rgb_to_hls(_unit(rgb, mode), eps=0.0)
    _last_hls = (weakref.ref(rgb), rgb._version, hls)
    return hls


def hls_lightness(rgb: torch.Tensor, mode: str = "hard") -> torch.Tensor:
    """HLS L (B, 1, H, W) on 0-255, as OpenCV's ``COLOR_RGB2HLS`` for 8-bit input."""
    lum = _hls(rgb, mode)[:, 1:2] * 255.0
    return torch.round(lum) if mode == "hard" else lum


def hls_saturation(rgb: torch.Tensor, mode: str = "hard") -> torch.Tensor:
    """HLS S (B, 1, H, W) on 0-255, as OpenCV's ``COLOR_RGB2HLS`` for 8-bit input."""
    s = _hls(rgb, mode)[:, 2:3] * 255.0
    return torch.round(s) if mode == "hard" else s


def hsv_saturation(rgb: torch.Tensor, mode: str = "hard") -> torch.Tensor:
    """HSV S (B, 1, H, W) on 0-255, as OpenCV's ``COLOR_RGB2HSV`` (to one level)."""
    hsv = kornia.color.rgb_to_hsv(_unit(rgb, mode), eps=0.0 if mode == "hard" else _EPS)
    s = hsv[:, 1:2] * 255.0
    return torch.round(s) if mode == "hard" else s


def hue_180(rgb: torch.Tensor, mode: str = "hard") -> torch.Tensor:
    """Hue (B, 1, H, W) on OpenCV's 0-180 scale; 0 for grey pixels.

    Hand-written rather than ``kornia.color.rgb_to_hls``: Kornia's hue is
    ``((g - b) / diff mod 6) * pi / 3`` radians, and scaled back to OpenCV's half-degrees
    it falls on the other side of a .5 rounding tie for 103,598 of the 2^24 8-bit colours;
    OpenCV's own ``(g - b) * 60 / diff`` here differs from ``cv2.cvtColor`` on 6,320
    (``tests/test_kornia_ops.py::test_hue_kornia_rounds_differently``).
    """
    rgb = _unit(rgb, mode)
    r, g, b = rgb[:, 0:1], rgb[:, 1:2], rgb[:, 2:3]
    vmax = rgb.amax(dim=1, keepdim=True)
    vmin = rgb.amin(dim=1, keepdim=True)
    diff = (vmax - vmin).clamp_min(_EPS)
    h = torch.where(vmax == r, (g - b) * 60.0 / diff,
                    torch.where(vmax == g, (b - r) * 60.0 / diff + 120.0,
                                (r - g) * 60.0 / diff + 240.0))
    h = torch.where(h < 0, h + 360.0, h)
    h = torch.where(vmax - vmin > _EPS, h, torch.zeros_like(h)) * 0.5
    return torch.round(h) if mode == "hard" else h


def lab_b_255(rgb: torch.Tensor, mode: str = "hard") -> torch.Tensor:
    """LAB b* + 128 (B, 1, H, W), OpenCV's 8-bit LAB b channel (high for yellow)."""
    b = kornia.color.rgb_to_lab(rgb.clamp(0, 1))[:, 2:3] + 128.0
    return torch.round(b).clamp(0, 255) if mode == "hard" else b
