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
same integer arithmetic and the same float64 division, so their results are identical.

Example:
    >>> import numpy as np
    >>> grey = np.full((4, 64), 80, np.uint8); grey[:, 30:34] = 200
    >>> q = marking_strength_np(grey, [(0, 4, 1, 3, 6)], dark_offset=20.0)
    >>> int(q[0, 31]), int(q[0, 10])
    (120, 0)
"""

from __future__ import annotations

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


def _window_np(P: np.ndarray, r: int, w: int, lo: int, hi: int) -> np.ndarray:
    """Mean over ``[u + lo, u + hi]`` for every column ``u``, from the prefix sums ``P`` of
    rows padded by ``r`` (offsets clipped to the padding)."""
    lo, hi = max(lo, -r), min(hi, r)
    return (P[:, r + hi + 1:r + hi + 1 + w] - P[:, r + lo:r + lo + w]) / float(hi - lo + 1)


def row_filter_np(grey: np.ndarray, groups, combine, rows: tuple[int, int] | None = None
                  ) -> np.ndarray:
    """Apply ``combine(mean, a, b, s)`` to every group of rows of a (H, W) uint8 image:
    ``mean(lo, hi)`` is the (n, W) float64 mean over ``[u + lo, u + hi]`` of each pixel
    ``u`` of the group's rows (reflect-101 border; exact integer sums). Returns float64
    (H, W), 0 on rows outside the groups or ``rows`` (y0, y1)."""
    h, w = grey.shape
    y0, y1 = rows if rows is not None else (0, h)
    out = np.zeros((h, w), np.float64)
    reach = max((g[3] + g[4] for g in groups), default=0)
    r = min(reach, w - 1)
    for v0, v1, a, b, s in groups:
        v0, v1 = max(v0, y0), min(v1, y1)
        if v1 <= v0:
            continue
        band = grey[v0:v1]
        if r > 0:
            band = np.pad(band, ((0, 0), (r, r)), mode="reflect")
        # prefix sums: P[:, k] = sum of the first k padded pixels (exact in int64)
        P = np.zeros((v1 - v0, band.shape[1] + 1), np.int64)
        np.cumsum(band, axis=1, out=P[:, 1:])
        out[v0:v1] = combine(lambda lo, hi, P=P: _window_np(P, r, w, lo, hi), a, b, s)
    return out


def row_filter(grey: torch.Tensor, groups, combine) -> torch.Tensor:
    """:func:`row_filter_np` on (B, 1, H, W) float grey on 0-255 -> float64, in torch
    (differentiable in ``grey``); the same sums and float64 arithmetic."""
    w = grey.shape[-1]
    out = torch.zeros_like(grey, dtype=torch.float64)
    reach = max((g[3] + g[4] for g in groups), default=0)
    r = min(reach, w - 1)
    g64 = grey.to(torch.float64)
    padded = torch.nn.functional.pad(g64, (r, r, 0, 0), mode="reflect") if r > 0 else g64
    P = torch.nn.functional.pad(torch.cumsum(padded, dim=-1), (1, 0))
    for v0, v1, a, b, s in groups:
        rows = P[..., v0:v1, :]

        def mean(lo: int, hi: int, rows=rows) -> torch.Tensor:
            lo, hi = max(lo, -r), min(hi, r)
            return (rows[..., r + hi + 1:r + hi + 1 + w] - rows[..., r + lo:r + lo + w]) \
                / float(hi - lo + 1)

        out[..., v0:v1, :] = combine(mean, a, b, s)
    return out


def marking_strength_np(grey: np.ndarray, groups, dark_offset: float,
                        rows: tuple[int, int] | None = None) -> np.ndarray:
    """The filter on a (H, W) uint8 grey image: float64 (H, W) in [0, 255], 0 on rows not
    in ``groups``. ``rows`` (y0, y1): compute only those rows (others stay 0)."""
    def combine(mean, a, b, s):
        return _contrast(mean(-a, a), mean(-b - s + 1, -b), mean(b, b + s - 1), dark_offset)
    return row_filter_np(grey, groups, combine, rows)


def marking_strength(grey: torch.Tensor, groups, dark_offset: float,
                     mode: str = "hard") -> torch.Tensor:
    """The filter on grey (B, 1, H, W) on 0-255 -> (B, 1, H, W) in [0, 255]; hard mode
    floors, as the uint8 features do. Differentiable in ``grey`` in soft mode."""
    def combine(mean, a, b, s):
        return _contrast(mean(-a, a), mean(-b - s + 1, -b), mean(b, b + s - 1), dark_offset,
                         torch)
    out = row_filter(grey, groups, combine).to(grey.dtype)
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

    def forward(self, rgb: torch.Tensor, mode: str = "hard") -> torch.Tensor:
        from lanetorch.threshold.band import band

        q = marking_response(rgb, self.groups, self.dark_offset, mode)
        return band(q, self.low, self.high, mode, self.temperature)
