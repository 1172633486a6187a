"""The camera's response in the varied world: exposure, white balance and vignetting (one
gain map), sun glare and flare, sensor noise, a tone curve (gamma), the optics' blur, and
JPEG or video-codec compression.

Real frames differ from one another in all of these, and a threshold fitted on frames
that share one response learns that response: an S band that only works at one white
balance, a gradient band that only works on perfectly sharp, noise-free edges.

The per-sequence maps are built once; :meth:`CameraResponse.apply` runs per frame:

    linear float RGB -> x gain map (+ glare) + noise -> uint8 -> tone LUT -> blur -> codec
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import torch

from synthetic_data.world import Photometric


class CameraResponse:
    """The response of one sequence for images of ``size`` (W, H) px."""

    def __init__(self, photo: Photometric, size: tuple[int, int], cx: float, cy: float):
        self.p = photo
        w, h = size
        self.size = size
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        corner = math.hypot(max(cx, w - cx), max(cy, h - cy))
        rho2 = ((xx - cx) ** 2 + (yy - cy) ** 2) / corner ** 2
        vign = 1.0 - photo.vignetting * rho2 * (0.6 + 0.4 * rho2)
        gains = photo.gain * np.asarray(photo.white_balance, dtype=np.float32)
        self.gain_map = torch.from_numpy(np.ascontiguousarray(
            vign[..., None] * gains[None, None, :]).astype(np.float32))
        self.glare_map = None
        if photo.glare is not None:
            gx, gy, strength = photo.glare
            d = np.sqrt((xx - gx) ** 2 + (yy - gy) ** 2)
            glow = strength * (np.exp(-d / (0.12 * w)) + 0.25 * np.exp(-d / (0.5 * w)))
            # flare ghosts on the line from the source through the image centre
            for k, r, a in ((0.6, 0.05, 0.12), (1.3, 0.09, 0.08), (1.8, 0.03, 0.15)):
                qx, qy = cx + (cx - gx) * (k - 1.0), cy + (cy - gy) * (k - 1.0)
                dq = np.sqrt((xx - qx) ** 2 + (yy - qy) ** 2)
                glow += strength * a * np.clip((r * w - dq) / (0.01 * w), 0.0, 1.0)
            tint = np.array([1.0, 0.96, 0.86], dtype=np.float32)
            self.glare_map = torch.from_numpy(
                np.ascontiguousarray(glow[..., None] * tint).astype(np.float32))
        levels = np.arange(256, dtype=np.float64) / 255.0
        self.lut = np.clip(np.rint(255.0 * levels ** (1.0 / photo.gamma)), 0, 255).astype(
            np.uint8)

    def _buffers(self, shape) -> tuple[np.ndarray, np.ndarray]:
        bufs = getattr(self, "_bufs", None)
        if bufs is None or bufs[0].shape != tuple(shape):
            bufs = self._bufs = (np.empty(shape, np.uint8), np.empty(shape, np.uint8))
        return bufs

    def apply(self, out: torch.Tensor, noise: torch.Tensor | None) -> np.ndarray:
        """``out`` (H, W, 3) float32 0-255 (consumed) -> (H, W, 3) uint8 RGB.

        ``noise`` (H, W, 3) holds the sensor noise plus 0.5 (rounding to nearest).
        """
        if noise is not None:
            torch.addcmul(noise, out, self.gain_map, out=out)
        else:
            out.mul_(self.gain_map).add_(0.5)
        if self.glare_map is not None:
            out.add_(self.glare_map)
        # saturating cast in one pass (|x|: the few values the noise pushes below 0 come
        # back as 0-2 instead of 0); the stages write into buffers kept between frames
        a, b = self._buffers(out.shape)
        cv2.convertScaleAbs(out.numpy(), dst=a)
        p = self.p
        blur = p.blur_sigma_px > 0.3
        # (the caller keeps the frame: the last stage writes a new array, not a buffer)
        last = p.codec == "none"
        img = cv2.LUT(a, self.lut) if last and not blur else cv2.LUT(a, self.lut, dst=b)
        if blur:
            k = 3 if p.blur_sigma_px <= 0.8 else 5
            img = (cv2.GaussianBlur(img, (k, k), p.blur_sigma_px) if last else
                   cv2.GaussianBlur(img, (k, k), p.blur_sigma_px, dst=a))
        if last:
            return img
        if p.codec == "jpeg":
            img = _jpeg(img, p.quality)
        elif p.codec == "video":
            # a small, coarsely compressed frame scaled back up (linear both ways, as a
            # cheap video pipeline does)
            w, h = self.size
            small = cv2.resize(img, (int(round(w * p.video_scale)), int(round(h * p.video_scale))),
                               interpolation=cv2.INTER_LINEAR)
            img = cv2.resize(_jpeg(small, p.quality), (w, h), interpolation=cv2.INTER_LINEAR)
        return img


def _jpeg(rgb: np.ndarray, quality: int) -> np.ndarray:
    """A JPEG round trip (OpenCV's encoder: 4:2:0 chroma) of an RGB image."""
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),
                           [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:          # pragma: no cover - OpenCV always encodes a uint8 image
        return rgb
    # (the decoder writes RGB itself: no conversion pass)
    return cv2.imdecode(buf, cv2.IMREAD_COLOR_RGB)
