"""Marking-width filter: how much brighter a pixel's neighbourhood is than the road on both
sides of it, at the width a painted line has on the road (metres, not pixels).

On a flat road an image row is a line of constant distance, so one row's pixels all
cover the same width of road: ``px_per_m(v)``, from the checkpoint's homography. For
each row the filter compares three windows along the row, laid out in metres:

* the centre ``[u - a, u + a]``, ``a`` = half the narrowest marking,
* the left side ``[u - b - s + 1, u - b]`` and the right side ``[u + b, u + b + s - 1]``,
  ``b`` = half the widest marking plus a pixel, ``s`` = ``side_m``.

The response is the contrast of the centre over the brighter side, in percent of that
side's level plus ``dark_offset`` (grey levels, so that dark asphalt's noise is not
blown up)::

    q = 100 * (C - max(L, R)) / (max(L, R) + dark_offset),  clipped to [0, 255]

A painted line narrower than ``2 b`` lights it up; a kerb, a shadow's edge, the sky or a
car (one side as bright as the centre) and asphalt texture do not. A shadow darkens the
centre and the sides alike, so the contrast holds in it; so does a change of exposure.

Why hand-written: Kornia and OpenCV filters have one kernel size per image, and this one
changes with the row. Window sums come from integer prefix sums along each row (exact),
for groups of rows that share their window sizes; the torch and OpenCV backends do the
same exact sums and the same float32 arithmetic, so their results are identical.

Example:
    >>> import numpy as np
    >>> grey = np.full((4, 64), 80, np.uint8); grey[:, 30:34] = 200
    >>> q = marking_strength_np(grey, [(0, 4, 1, 3, 6)], dark_offset=20.0)
    >>> int(q[0, 31]), int(q[0, 10])
    (120, 0)
"""

from __future__ import annotations

import cv2
import numpy as np
import torch

from lanetorch.geometry.camera import front_sign


def lateral_px_per_m(image_to_bev: np.ndarray, metres_per_pixel: tuple[float, float],
                     image_size: tuple[int, int]) -> np.ndarray:
    """(H,) image pixels per metre of road across each row, measured at the image's centre
    column through the checkpoint's homography; 0 for rows above the horizon."""
    w, h = image_size
    H = np.asarray(image_to_bev, np.float64)
    mx, my = metres_per_pixel
    v = np.arange(h, dtype=np.float64)
    ends = [np.stack([np.full(h, w / 2.0 + du), v, np.ones(h)], axis=1) @ H.T
            for du in (-0.5, 0.5)]
    front = front_sign(H)
    ok = (ends[0][:, 2] * front > 1e-12) & (ends[1][:, 2] * front > 1e-12)
    out = np.zeros(h)
    a = ends[0][ok, :2] / ends[0][ok, 2:3]
    b = ends[1][ok, :2] / ends[1][ok, 2:3]
    dist_m = np.hypot((b[:, 0] - a[:, 0]) * mx, (b[:, 1] - a[:, 1]) * my)
    out[ok] = 1.0 / np.maximum(dist_m, 1e-12)
    return out


def row_windows(px_per_m: np.ndarray, width_m: tuple[float, float], side_m: float
                ) -> list[tuple[int, int, int, int, int]]:
    """Groups ``(v0, v1, a, b, s)`` of consecutive rows ``v0 <= v < v1`` sharing their
    window sizes (see the module docstring). Rows where the widest marking is under a
    pixel (near the horizon) are left out: no width can be told there."""
    lo_m, hi_m = width_m
    groups: list[tuple[int, int, int, int, int]] = []
    for v, ppm in enumerate(px_per_m):
        if ppm * hi_m < 1.0:
            continue
        a = int(np.floor(0.5 * lo_m * ppm))
        b = max(a + 1, int(np.ceil(0.5 * hi_m * ppm)) + 1)
        s = max(1, int(round(side_m * ppm)))
        if groups and groups[-1][1] == v and groups[-1][2:] == (a, b, s):
            g = groups[-1]
            groups[-1] = (g[0], v + 1, a, b, s)
        else:
            groups.append((v, v + 1, a, b, s))
    return groups


def _contrast(c, left, right, dark_offset: float, lib=np):
    side = lib.maximum(left, right)
    return (100.0 * (c - side) / (side + dark_offset)).clip(0.0, 255.0)


def _contrast_inplace(c: np.ndarray, left: np.ndarray, right: np.ndarray,
                      dark_offset: float) -> np.ndarray:
    """:func:`_contrast` for float32 arrays, overwriting them (the same float32 operations
    in the same order, without temporaries)."""
    side = np.maximum(left, right, out=left)
    num = np.subtract(c, side, out=c)
    num *= np.float32(100.0)
    side += np.float32(dark_offset)
    num /= side
    return np.clip(num, 0.0, 255.0, out=num)


def row_filter_np(grey: np.ndarray, groups, windows, formula,
                  rows: tuple[int, int] | None = None,
                  cols: tuple[int, int] | None = None) -> np.ndarray:
    """A filter of window means along the rows of a (H, W) uint8 image.

    ``windows(a, b, s)`` gives the windows ``[(lo, hi), ...]`` of a group of rows (column
    offsets from the pixel, inclusive); ``formula(*means)`` combines the (n, w) float32
    means of the windows. Means are exact integer sums (reflect-101 border) divided once
    in float32. Returns float32 for the window ``rows`` (y0, y1) x ``cols`` (x0, x1)
    (default the whole image), 0 on rows outside the groups."""
    h, w = grey.shape
    y0, y1 = rows if rows is not None else (0, h)
    x0, x1 = cols if cols is not None else (0, w)
    reach = max((g[3] + g[4] for g in groups), default=0)
    r = min(reach, w - 1)
    live = [(max(v0, y0), min(v1, y1), a, b, s) for v0, v1, a, b, s in groups
            if min(v1, y1) > max(v0, y0)]
    if not live:
        return np.zeros((y1 - y0, x1 - x0), np.float32)
    r0, r1 = live[0][0], live[-1][1]
    band = cv2.copyMakeBorder(grey[r0:r1], 0, 0, r, r, cv2.BORDER_REFLECT_101) if r else \
        grey[r0:r1]
    # prefix sums: P[:, k] = sum of the first k padded pixels (exact in int32)
    P = np.zeros((r1 - r0, band.shape[1] + 1), np.int32)
    np.cumsum(band, axis=1, dtype=np.int32, out=P[:, 1:])
    n_win = len(windows(1, 2, 1))
    sums = [np.zeros((r1 - r0, x1 - x0), np.int32) for _ in range(n_win)]
    counts = [np.ones((r1 - r0, 1), np.float32) for _ in range(n_win)]
    for v0, v1, a, b, s in live:
        Pg = P[v0 - r0:v1 - r0]
        for k, (lo, hi) in enumerate(windows(a, b, s)):
            lo, hi = max(lo, -r), min(hi, r)
            np.subtract(Pg[:, r + hi + 1 + x0:r + hi + 1 + x1], Pg[:, r + lo + x0:r + lo + x1],
                        out=sums[k][v0 - r0:v1 - r0])
            counts[k][v0 - r0:v1 - r0] = hi - lo + 1
    means = []
    for t, c in zip(sums, counts, strict=True):
        m = t.astype(np.float32)
        m /= c
        means.append(m)
    out = np.zeros((y1 - y0, x1 - x0), np.float32)
    out[r0 - y0:r1 - y0] = formula(*means)
    # rows between groups (none today: groups are contiguous) stay 0
    return out


def row_filter(grey: torch.Tensor, groups, windows, formula) -> torch.Tensor:
    """:func:`row_filter_np` on (B, 1, H, W) float grey on 0-255 -> float32, in torch
    (differentiable in ``grey``); the same exact sums and float32 arithmetic."""
    w = grey.shape[-1]
    out = torch.zeros_like(grey, dtype=torch.float32)
    reach = max((g[3] + g[4] for g in groups), default=0)
    r = min(reach, w - 1)
    g64 = grey.to(torch.float64)
    padded = torch.nn.functional.pad(g64, (r, r, 0, 0), mode="reflect") if r > 0 else g64
    P = torch.nn.functional.pad(torch.cumsum(padded, dim=-1), (1, 0))
    for v0, v1, a, b, s in groups:
        rows = P[..., v0:v1, :]
        means = []
        for lo, hi in windows(a, b, s):
            lo, hi = max(lo, -r), min(hi, r)
            total = rows[..., r + hi + 1:r + hi + 1 + w] - rows[..., r + lo:r + lo + w]
            means.append(total.to(torch.float32) / float(hi - lo + 1))
        out[..., v0:v1, :] = formula(*means)
    return out


def marking_windows(a: int, b: int, s: int) -> list[tuple[int, int]]:
    """The marking filter's windows: centre, left side, right side (column offsets)."""
    return [(-a, a), (-b - s + 1, -b), (b, b + s - 1)]


def marking_strength_np(grey: np.ndarray, groups, dark_offset: float,
                        rows: tuple[int, int] | None = None,
                        cols: tuple[int, int] | None = None) -> np.ndarray:
    """The filter on a (H, W) uint8 grey image: float32 in [0, 255] over the window
    ``rows`` x ``cols`` (default the whole image), 0 on rows not in ``groups``."""
    return row_filter_np(grey, groups, marking_windows,
                         lambda c, left, right: _contrast_inplace(c, left, right, dark_offset),
                         rows, cols)


def marking_strength(grey: torch.Tensor, groups, dark_offset: float,
                     mode: str = "hard") -> torch.Tensor:
    """The filter on grey (B, 1, H, W) on 0-255 -> (B, 1, H, W) in [0, 255]; hard mode
    floors, as the uint8 features do. Differentiable in ``grey`` in soft mode."""
    out = row_filter(grey, groups, marking_windows,
                     lambda c, left, right: _contrast(c, left, right, dark_offset, torch))
    return torch.floor(out) if mode == "hard" else out


def marking_response(rgb: torch.Tensor, groups, dark_offset: float,
                     mode: str = "hard") -> torch.Tensor:
    """:func:`marking_strength` of the grey level of RGB (B, 3, H, W) in [0, 1]."""
    from lanetorch.threshold.color import grey_255  # Kornia: not for the OpenCV path

    return marking_strength(grey_255(rgb, mode), groups, dark_offset, mode)


def checkpoint_windows(ckpt) -> list[tuple[int, int, int, int, int]]:
    """:func:`row_windows` of a checkpoint's geometry and marking widths."""
    th = ckpt.thresholds
    ppm = lateral_px_per_m(ckpt.image_to_bev, ckpt.metres_per_pixel, ckpt.image_size)
    return row_windows(ppm, th.marking_width_m, th.marking_side_m)


class MarkingThreshold(torch.nn.Module):
    """The ``marking`` band on :func:`marking_response`, with learnable band edges.

    Example:
        >>> from lanetorch.checkpoint import load_preset
        >>> op = MarkingThreshold(load_preset("highway"))
        >>> op(torch.zeros(1, 3, 375, 1242)).shape
        torch.Size([1, 1, 375, 1242])
    """

    def __init__(self, ckpt):
        super().__init__()
        th = ckpt.thresholds
        self.low = torch.nn.Parameter(torch.tensor(float(th.marking.low)))
        self.high = torch.nn.Parameter(torch.tensor(float(th.marking.high)))
        self.groups = checkpoint_windows(ckpt)
        self.dark_offset, self.temperature = th.dark_offset, th.temperature
        # the saturation gate (Thresholds.marking_s): None when off
        self.s_band = (torch.nn.Parameter(torch.tensor([float(th.marking_s.low),
                                                        float(th.marking_s.high)]))
                       if th.marking_s.enabled else None)

    def forward(self, rgb: torch.Tensor, mode: str = "hard") -> torch.Tensor:
        from lanetorch.threshold.band import band
        from lanetorch.threshold.color import hls_saturation

        q = marking_response(rgb, self.groups, self.dark_offset, mode)
        out = band(q, self.low, self.high, mode, self.temperature)
        if self.s_band is not None:
            out = out * band(hls_saturation(rgb, mode), self.s_band[0], self.s_band[1], mode,
                             self.temperature)
        return out
