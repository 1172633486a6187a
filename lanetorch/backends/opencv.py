"""OpenCV + NumPy implementation of the hard-mode image ops, for fast inference.

``OpenCVBackend(ckpt).binary_bev(frames)`` gives the same binary bird's-eye images as the
torch ops in hard mode (``lanetorch.pipeline.TorchBackend``) for the checkpoint's fitted
parameters: denoise, grey (OpenCV's fixed point), Sobel (OpenCV's kernels, reflect-101
border) scaled per frame to 0-255 and truncated as ``np.uint8(255 * g / g.max())``,
the colour bands (HLS S / HSV S / LAB b, white HLS L, yellow hue with a saturation floor),
OR, the region of interest, opening and small-blob removal, then the bird's-eye warp
(bilinear, zeros outside, a pixel is on where the interpolated mask is >= 0.5).

Where the two differ (by design, on a small share of pixels): OpenCV's remap looks up
source positions on a 1/32 px grid while ``grid_sample`` uses exact positions, so a warped
pixel whose interpolated value is within ~1/32 of 0.5 can flip; OpenCV's 8-bit HLS/HSV
conversions and Kornia's float LAB round a few colours differently.

Speed comes from doing only what the bird's-eye view needs: the per-frame gradient peak
is taken over the whole frame (as the assignment does), but thresholds, morphology and
the warp run only on the rows and columns that the region of interest and the warp's
footprint cover.

Example:
    >>> import numpy as np
    >>> from lanetorch.checkpoint import load_preset
    >>> be = OpenCVBackend(load_preset("gem"))
    >>> be.binary_bev([np.zeros((480, 640, 3), np.uint8)]).shape
    (1, 500, 400)
"""

from __future__ import annotations

import cv2
import numpy as np

from lanetorch.checkpoint import Checkpoint
from lanetorch.geometry.perspective import source_positions
from lanetorch.threshold.border import border_enabled, border_length_px
from lanetorch.threshold.edge import edge_strength_np
from lanetorch.threshold.gradient_scale import mean_window, step_gain
from lanetorch.threshold.marking import checkpoint_windows, marking_strength_np
from lanetorch.threshold.morphology import bev_length_filter, bev_length_px, remove_small_blobs
from lanetorch.threshold.roi import roi_mask_u8

# Sobel of uint8 grey fits int16 up to ksize 5 (|sum of 5x5 weights| * 255 = 24480)
_INT16_MAX_KSIZE = 5
# cv2.remap puts source positions on a 1/32 px grid: the bilinear value of a 0/1 mask can
# be off by up to 1/32 (8 of 255) plus rounding; warped pixels within this many levels of
# the midpoint are recomputed at the exact positions
_REMAP_DOUBT_LEVELS = 12


def _ceil_f32(x: float) -> np.float32:
    return np.float32(np.ceil(np.float32(x)))


class OpenCVBackend:
    """BGR uint8 frames -> binary bird's-eye (B, Hb, Wb) uint8 in {0, 1}, and BGR warps.

    Args:
        ckpt: the camera's checkpoint (its image size, thresholds, ROI, morphology,
            denoise and ``image_to_bev``).
    """

    def __init__(self, ckpt: Checkpoint):
        self.ckpt = ckpt
        t = ckpt.thresholds
        self.image_size = tuple(ckpt.image_size)
        self.bev_size = tuple(ckpt.bev_size)
        # floor(q) in [low, high]  <=>  ceil(low) <= q < floor(high) + 1 for the float32 q
        self._grad_lo = _ceil_f32(t.gradient.low)
        self._grad_hi = np.float32(np.floor(np.float32(t.gradient.high)) + 1)
        self._bev_len_px = bev_length_px(ckpt)
        self._grey_cache: tuple[np.ndarray, np.ndarray] | None = None
        # relative gradient: step in percent of the local level (threshold/gradient.py)
        k = mean_window(t.sobel_kernel)
        self._box_area, self._relative_gain = k * k, 100.0 / step_gain(t.sobel_kernel)
        self._border = border_enabled(ckpt)
        self._border_len_px = border_length_px(ckpt)
        self._metric_groups = checkpoint_windows(ckpt) \
            if t.marking.enabled or t.edge.enabled or self._border else []
        # the same source positions as the torch warp (beyond the horizon: far outside)
        map_x, map_y = source_positions(ckpt.image_to_bev, self.bev_size)
        roi = roi_mask_u8(self.image_size, ckpt.roi)
        self._crop = self._work_window(map_x, map_y, roi)
        x0, y0, x1, y1 = self._crop
        self._roi = roi[y0:y1, x0:x1].copy()
        self._roi_all = bool(self._roi.all())
        self._full_maps = cv2.convertMaps(map_x.astype(np.float32), map_y.astype(np.float32),
                                          cv2.CV_16SC2)
        cx, cy = map_x - x0, map_y - y0
        self._crop_maps = cv2.convertMaps(cx.astype(np.float32), cy.astype(np.float32),
                                          cv2.CV_16SC2)
        # cv2.warpPerspective finds the same source positions (to the same 1/32 px) faster
        # than remap reads them from maps, but it mirrors points beyond the horizon: use it
        # only when every bird's-eye pixel lies in front of the camera
        self._crop_homography = None
        if bool((map_x > -1e5).all()):
            shift = np.array([[1.0, 0.0, x0], [0.0, 1.0, y0], [0.0, 0.0, 1.0]])
            self._crop_homography = np.asarray(ckpt.image_to_bev, np.float64) @ shift
        self._exact = _BilinearTaps(cx.ravel(), cy.ravel(), (x1 - x0, y1 - y0))

    def _work_window(self, map_x, map_y, roi) -> tuple[int, int, int, int]:
        """(x0, y0, x1, y1): the part of the frame the bird's-eye view can depend on."""
        w, h = self.image_size
        ys, xs = np.nonzero(roi)
        if len(xs) == 0:
            return 0, 0, 1, 1
        box = [xs.min(), ys.min(), xs.max() + 1, ys.max() + 1]
        if self.ckpt.morphology.min_blob_px <= 0:
            # blob sizes are global, so only without blob removal can the window shrink to
            # the warp's footprint; keep a margin for bilinear neighbours and the opening
            ok = (map_x > -2) & (map_x < w + 1) & (map_y > -2) & (map_y < h + 1)
            if ok.any():
                m = 2 + max(self.ckpt.morphology.open_kernel_px, 0)
                fx0 = int(np.floor(map_x[ok].min())) - m
                fy0 = int(np.floor(map_y[ok].min())) - m
                fx1 = int(np.ceil(map_x[ok].max())) + m + 1
                fy1 = int(np.ceil(map_y[ok].max())) + m + 1
                box = [max(box[0], fx0), max(box[1], fy0), min(box[2], fx1), min(box[3], fy1)]
        x0, y0 = max(0, int(box[0])), max(0, int(box[1]))
        x1, y1 = min(w, int(box[2])), min(h, int(box[3]))
        return (x0, y0, x1, y1) if x1 > x0 and y1 > y0 else (0, 0, 1, 1)

    # ------------------------------------------------------------------ stages

    def condition(self, bgr: np.ndarray) -> np.ndarray:
        """The checkpoint's denoise stage on a BGR uint8 frame."""
        d = self.ckpt.denoise
        if d.kind == "median":
            return cv2.medianBlur(bgr, d.kernel_size)
        if d.kind == "gaussian" and d.kernel_size > 1:
            # the torch op blurs floats, then the hard colour ops round to 0-255
            f = cv2.GaussianBlur(bgr.astype(np.float32), (d.kernel_size, d.kernel_size),
                                 d.sigma, borderType=cv2.BORDER_REFLECT_101)
            return np.clip(np.round(f), 0, 255).astype(np.uint8)
        return bgr

    def _grey(self, bgr: np.ndarray) -> np.ndarray:
        """Grey of the frame, converted once per frame however many bands ask for it."""
        cached = self._grey_cache
        if cached is not None and cached[0] is bgr:
            return cached[1]
        grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
        self._grey_cache = (bgr, grey)
        return grey

    def gradient_mask(self, bgr: np.ndarray) -> np.ndarray:
        """Gradient band on the work window (uint8 0/1); the frame-max peak is over the
        whole frame (a relative gradient needs only the window's rows and their
        neighbours)."""
        t = self.ckpt.thresholds
        grey = self._grey(bgr)
        k = t.sobel_kernel
        depth = cv2.CV_16S if k <= _INT16_MAX_KSIZE else cv2.CV_32F
        x0, y0, x1, y1 = self._crop
        if t.gradient_scale == "relative":
            # rows of the window and a kernel's reach around it: the rows the window reads
            r = mean_window(k) // 2
            top = max(0, y0 - r)
            grey = grey[top:min(grey.shape[0], y1 + r)]
            y0, y1 = y0 - top, y1 - top
        gx = cv2.Sobel(grey, depth, 1, 0, ksize=k, borderType=cv2.BORDER_REFLECT_101)
        if t.gradient_mode == "x":
            strength = np.abs(gx).astype(np.float32)
            gy = None
        else:
            gy = cv2.Sobel(grey, depth, 0, 1, ksize=k, borderType=cv2.BORDER_REFLECT_101)
            # integer-valued gradients: float32 squares and sums are exact, sqrt is rounded
            # once, as in torch
            strength = cv2.magnitude(gx.astype(np.float32), gy.astype(np.float32))
        if t.gradient_scale == "relative":
            q = _relative_levels(strength[y0:y1, x0:x1], self._box_sum(grey)[y0:y1, x0:x1],
                                 self._relative_gain, self._box_area, t.dark_offset)
            mask = cv2.inRange(q, float(self._grad_lo), float(self._grad_hi) - 1.0)
        else:
            peak = np.float32(max(float(strength.max()), 1e-6))
            # the band on q = 255 * strength / peak (float32, as torch) is a band on the
            # strength itself, with edges found once per frame: q is monotone in the strength
            lo = _least_strength(peak, self._grad_lo)
            hi = _least_strength(peak, self._grad_hi)
            mask = cv2.inRange(strength[y0:y1, x0:x1], float(lo),
                               float(np.nextafter(hi, np.float32(0))))
        mask = (mask >> 7).view(np.uint8)  # 255 -> 1
        if t.gradient_mode == "direction" and gy is not None:
            ax = np.abs(gx[y0:y1, x0:x1].astype(np.float32))
            ay = np.abs(gy[y0:y1, x0:x1].astype(np.float32))
            direction = np.arctan2(ay, ax)
            lo, hi = np.float32(t.direction_rad.low), np.float32(t.direction_rad.high)
            mask &= ((direction >= lo) & (direction <= hi)).view(np.uint8)
        return mask

    def _box_sum(self, grey: np.ndarray) -> np.ndarray:
        """Sums of grey over the relative gradient's window (exact in float32)."""
        k = mean_window(self.ckpt.thresholds.sobel_kernel)
        return cv2.boxFilter(grey, cv2.CV_32F, (k, k), normalize=False,
                             borderType=cv2.BORDER_REFLECT_101)

    def metric_mask(self, bgr: np.ndarray, name: str, band=None) -> np.ndarray:
        """The ``marking`` (:mod:`threshold.marking`) or ``edge`` (:mod:`threshold.edge`)
        band on the work window (uint8 0/1); ``band``: another band on that filter (the
        ``border`` band on the edge filter)."""
        x0, y0, x1, y1 = self._crop
        t = self.ckpt.thresholds
        grey = self._grey(bgr)
        strength = marking_strength_np if name == "marking" else edge_strength_np
        q = strength(grey, self._metric_groups, t.dark_offset, rows=(y0, y1), cols=(x0, x1))
        # floor(q) in [low, high], as the torch op
        q = np.floor(q, out=q)
        b = getattr(t, name) if band is None else band
        lo, hi = _ceil_f32(b.low), np.float32(np.floor(np.float32(b.high)))
        mask = cv2.inRange(q, float(lo), float(hi)) >> 7
        if name == "marking" and band is None and t.marking_s.enabled:
            hls = cv2.cvtColor(bgr[y0:y1, x0:x1], cv2.COLOR_BGR2HLS)
            mask &= _channel_band(hls, 2, t.marking_s.low, t.marking_s.high) >> 7
        return mask

    def color_mask(self, bgr: np.ndarray) -> np.ndarray:
        """OR of the enabled colour bands on the work window (uint8 0/1)."""
        t = self.ckpt.thresholds
        x0, y0, x1, y1 = self._crop
        crop = bgr[y0:y1, x0:x1]
        out = np.zeros(crop.shape[:2], np.uint8)
        hls = None
        if t.color.enabled or t.white_l.enabled or t.yellow_h.enabled:
            if t.color_space == "hls" or t.white_l.enabled or t.yellow_h.enabled:
                hls = cv2.cvtColor(crop, cv2.COLOR_BGR2HLS)
        # each band is one cv2.inRange over the 3 channels (the others unrestricted)
        if t.color.enabled:
            if t.color_space == "hls":
                out |= _channel_band(hls, 2, t.color.low, t.color.high)
            elif t.color_space == "hsv":
                hsv = cv2.cvtColor(crop, cv2.COLOR_BGR2HSV)
                out |= _channel_band(hsv, 1, t.color.low, t.color.high)
            else:
                lab_b = _lab_b_255(crop).astype(np.float32)
                out |= cv2.inRange(lab_b, float(np.float32(t.color.low)),
                                   float(np.float32(t.color.high)))
        if t.white_l.enabled:
            out |= _channel_band(hls, 1, t.white_l.low, t.white_l.high)
        if t.yellow_h.enabled:
            out |= _channel_band(hls, 0, t.yellow_h.low, t.yellow_h.high,
                                 (2, t.yellow_s_min, 255.0))
        return out >> 7  # 0/255 -> 0/1

    def binary(self, bgr: np.ndarray) -> np.ndarray:
        """Combined binary (H, W) uint8 0/1 of one BGR frame (zero outside the window)."""
        w, h = self.image_size
        full = np.zeros((h, w), np.uint8)
        x0, y0, x1, y1 = self._crop
        full[y0:y1, x0:x1] = self._window_binary(self.condition(bgr))
        return full

    def _window_binary(self, bgr: np.ndarray) -> np.ndarray:
        t = self.ckpt.thresholds
        m = self.color_mask(bgr)  # zeros when no colour band is enabled
        if t.gradient.enabled:
            m |= self.gradient_mask(bgr)
        for name in ("marking", "edge"):
            if getattr(t, name).enabled:
                m |= self.metric_mask(bgr, name)
        if not self._roi_all:
            m &= self._roi
        k = self.ckpt.morphology.open_kernel_px
        if k > 1:
            # the torch opening: erosion window [-r0, r1], dilation window [-r1, r0]
            r0 = (k - 1) // 2
            r1 = k - 1 - r0
            kernel = np.ones((k, k), np.uint8)
            m = cv2.erode(m, kernel, anchor=(r0, r0))
            m = cv2.dilate(m, kernel, anchor=(r1, r1))
        if self.ckpt.morphology.min_blob_px > 0:
            m = remove_small_blobs(m, self.ckpt.morphology.min_blob_px)
        return m

    def _check(self, bgr: np.ndarray) -> None:
        w, h = self.image_size
        if bgr.shape[:2] != (h, w) or bgr.ndim != 3 or bgr.dtype != np.uint8:
            raise ValueError(f"frame {bgr.shape} {bgr.dtype} does not match the checkpoint's "
                             f"{w}x{h} BGR uint8")

    def border_mask(self, bgr: np.ndarray) -> np.ndarray:
        """The ``border`` band (:mod:`lanetorch.threshold.border`) on the work window,
        inside the region of interest (uint8 0/1)."""
        m = self.metric_mask(bgr, "edge", self.ckpt.thresholds.border)
        return m if self._roi_all else m & self._roi

    def _warp_mask(self, m: np.ndarray, dst: np.ndarray) -> None:
        """Warp a work-window 0/1 mask into the bird's-eye ``dst`` (Hb, Wb) uint8 0/1."""
        wb, hb = self.bev_size
        # 0/255 so the 8-bit bilinear result can be cut at the midpoint (>= 0.5)
        if self._crop_homography is not None:
            bev = cv2.warpPerspective(m * np.uint8(255), self._crop_homography, (wb, hb),
                                      flags=cv2.INTER_LINEAR,
                                      borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        else:
            bev = cv2.remap(m * np.uint8(255), *self._crop_maps, cv2.INTER_LINEAR,
                            borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        cv2.threshold(bev, 127, 1, cv2.THRESH_BINARY, dst=dst)
        doubt = cv2.inRange(bev, 128 - _REMAP_DOUBT_LEVELS, 128 + _REMAP_DOUBT_LEVELS)
        if cv2.countNonZero(doubt):
            where = np.flatnonzero(doubt.ravel().view(bool))
            dst.ravel()[where] = self._exact.sample(m, where) >= 0.5

    def binary_bev(self, frames_bgr: list[np.ndarray], with_border: bool = True) -> np.ndarray:
        """Binary bird's-eye views (B, Hb, Wb) uint8: the lane binary in {0, 1}, with the
        border pixels as bit 1 where the checkpoint has them and ``with_border``
        (:mod:`lanetorch.threshold.border`; else :meth:`border_bev` gives them)."""
        wb, hb = self.bev_size
        out = np.empty((len(frames_bgr), hb, wb), np.uint8)
        for i, bgr in enumerate(frames_bgr):
            self._check(bgr)
            bgr = self.condition(bgr)
            self._warp_mask(self._window_binary(bgr), out[i])
            if self._bev_len_px > 1:
                out[i] = bev_length_filter(out[i], self._bev_len_px)
            if self._border and with_border:
                out[i] |= self._border_bev(bgr) << 1
        return out

    def border_bev(self, frame_bgr: np.ndarray) -> np.ndarray:
        """The road-border pixels (:mod:`lanetorch.threshold.border`) of one BGR uint8
        frame in the bird's-eye view: (Hb, Wb) uint8 0/1 after their length filter (zeros
        when the checkpoint has none)."""
        self._check(frame_bgr)
        if not self._border:
            wb, hb = self.bev_size
            return np.zeros((hb, wb), np.uint8)
        return self._border_bev(self.condition(frame_bgr))

    def _border_bev(self, bgr: np.ndarray) -> np.ndarray:
        wb, hb = self.bev_size
        border = np.empty((hb, wb), np.uint8)
        self._warp_mask(self.border_mask(bgr), border)
        if self._border_len_px > 1:
            border = bev_length_filter(border, self._border_len_px)
        return border

    def warp(self, frame_bgr: np.ndarray) -> np.ndarray:
        """Bird's-eye BGR uint8 (Hb, Wb, 3) of a frame, bilinear, black outside."""
        self._check(frame_bgr)
        return cv2.remap(frame_bgr, *self._full_maps, cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=0)


class _BilinearTaps:
    """Exact bilinear sampling (zeros outside) of an (H, W) image at fixed positions, as
    ``grid_sample(align_corners=True)``; evaluated only at the requested positions."""

    def __init__(self, xs: np.ndarray, ys: np.ndarray, size: tuple[int, int]):
        w, h = size
        xs = np.clip(xs, -2.0, w + 1.0)
        ys = np.clip(ys, -2.0, h + 1.0)
        x0, y0 = np.floor(xs), np.floor(ys)
        fx, fy = xs - x0, ys - y0
        index, weight = [], []
        for dy, dx, wt in ((0, 0, (1 - fx) * (1 - fy)), (0, 1, fx * (1 - fy)),
                           (1, 0, (1 - fx) * fy), (1, 1, fx * fy)):
            iy, ix = y0 + dy, x0 + dx
            inside = (iy >= 0) & (iy < h) & (ix >= 0) & (ix < w)
            # a tap outside the image reads pixel 0 with weight 0: it adds exactly 0, as
            # the zero padding of grid_sample does
            index.append(np.where(inside, iy * w + ix, 0).astype(np.int64))
            weight.append(np.where(inside, wt, 0.0))
        # (N, 4): the four taps of a position side by side, gathered in one go
        self.index, self.weight = np.stack(index, axis=1), np.stack(weight, axis=1)

    def sample(self, image: np.ndarray, where: np.ndarray) -> np.ndarray:
        flat = np.ascontiguousarray(image).ravel()
        taps = self.weight[where] * flat[self.index[where]]
        return ((taps[:, 0] + taps[:, 1]) + taps[:, 2]) + taps[:, 3]  # left to right


# sRGB level -> linear RGB, as kornia.color.rgb_to_linear_rgb (float32)
_LEVELS = np.arange(256, dtype=np.float32) / np.float32(255.0)
_LINEAR = np.where(_LEVELS > 0.04045, ((_LEVELS + 0.055) / 1.055) ** 2.4,
                   _LEVELS / 12.92).astype(np.float32)


def _lab_b_255(bgr: np.ndarray) -> np.ndarray:
    """LAB b* + 128 rounded (float32 (H, W)), Kornia's ``rgb_to_lab`` formula (D65).

    OpenCV's own float Lab approximates the sRGB curve and differs by up to 0.3."""
    b, g, r = (_LINEAR[bgr[..., i]] for i in range(3))
    y = (np.float32(0.212671) * r + np.float32(0.715160) * g + np.float32(0.072169) * b)
    z = (np.float32(0.019334) * r + np.float32(0.119193) * g + np.float32(0.950227) * b)
    z /= np.float32(1.08883)

    def f(t):
        return np.where(t > 0.008856, np.cbrt(np.maximum(t, np.float32(0.008856))),
                        np.float32(7.787) * t + np.float32(4.0 / 29.0))
    return np.clip(np.round(np.float32(200.0) * (f(y) - f(z)) + np.float32(128.0)), 0, 255)


def _relative_levels(strength: np.ndarray, box_sum: np.ndarray, gain: float, area: int,
                     dark_offset: float) -> np.ndarray:
    """floor(min(gain * s / (sum / area + offset), 255)) in float32, the torch op's
    ``scale_relative`` step for step."""
    level = box_sum / np.float32(area)
    level += np.float32(dark_offset)
    q = np.float32(gain) * strength
    q /= level
    np.minimum(q, np.float32(255.0), out=q)
    return np.floor(q, out=q)


def _least_strength(peak: np.float32, level: np.float32) -> np.float32:
    """The least float32 ``s >= 0`` with ``255 * s / peak >= level`` in float32 arithmetic
    (inf if none). ``q(s)`` is monotone in ``s`` and non-negative float32 values are
    ordered like their bit patterns: start from the real-number answer and step to the
    exact one (a few ulps), or bisect on the bit patterns if that does not settle."""
    def q(bits: int) -> np.float32:
        return np.float32(np.uint32(bits).view(np.float32) * np.float32(255.0)) / peak

    inf_bits = int(np.float32(np.inf).view(np.uint32))  # q(inf) = inf >= any level
    if q(0) >= level:
        return np.float32(0.0)
    with np.errstate(over="ignore"):
        guess = np.float32(level) * peak / np.float32(255.0)
    bits = min(int(np.float32(guess).view(np.uint32)), inf_bits)
    for _ in range(16):  # the answer is the first bits with q(bits) >= level
        if q(bits) >= level:
            if bits == 0 or q(bits - 1) < level:
                return np.uint32(bits).view(np.float32)
            bits -= 1
        else:
            bits += 1
    lo, hi = 0, inf_bits
    while hi - lo > 1:  # q(lo) < level <= q(hi)
        mid = (lo + hi) // 2
        if q(mid) >= level:
            hi = mid
        else:
            lo = mid
    return np.uint32(hi).view(np.float32)


def _channel_band(img: np.ndarray, channel: int, low: float, high: float,
                  also: tuple[int, float, float] | None = None) -> np.ndarray:
    """``low <= img[..., channel] <= high`` (and ``also``: (channel, low, high)) on an
    (H, W, 3) uint8 image, as uint8 0/255. On integer levels the float band ``[low,
    high]`` is the integer band ``[ceil(low), floor(high)]``."""
    lower, upper = [0, 0, 0], [255, 255, 255]
    for c, lo, hi in [(channel, low, high)] + ([also] if also else []):
        lo_i = int(np.ceil(np.float32(lo)))
        hi_i = int(np.floor(np.float32(hi)))
        if lo_i > hi_i or lo_i > 255 or hi_i < 0:
            return np.zeros(img.shape[:2], np.uint8)
        lower[c], upper[c] = max(lower[c], lo_i), min(upper[c], hi_i)
    return cv2.inRange(img, tuple(lower), tuple(upper))
