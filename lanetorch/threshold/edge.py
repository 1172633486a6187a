"""Road-edge filter: how different the road is either side of a pixel, over windows laid
out in metres (see :mod:`lanetorch.threshold.marking` for the row windows).

A kerb, the edge of the asphalt against grass or gravel, or a sidewalk bounds a lane as
a painted line does, but it is a step, not a stripe, and often a soft one that a 3x3
Sobel hardly sees. For each row the filter compares the mean grey level over ``s``
pixels left of ``u - a`` and right of ``u + a`` (``s`` = ``marking_side_m``, ``a`` = half
the narrowest marking) as a step in percent of the brighter side plus ``dark_offset``::

    q = 100 * |R - L| / (max(L, R) + dark_offset),  clipped to [0, 255]

It fires on both sides of a painted line too, and on the lateral edges of shadows; which
of them count is for the fitted band and the bird's-eye length filter to say.

Why hand-written: the windows change size with the row (Kornia's and OpenCV's filters
have one size per image); the sums are the marking filter's exact prefix sums.

Example:
    >>> import numpy as np
    >>> grey = np.full((2, 64), 100, np.uint8); grey[:, 32:] = 150
    >>> q = edge_strength_np(grey, [(0, 2, 0, 4, 6)], dark_offset=50.0)
    >>> int(q[0, 31]), int(q[0, 10])
    (25, 0)
"""

from __future__ import annotations

import numpy as np
import torch

from lanetorch.threshold.band import band
from lanetorch.threshold.marking import checkpoint_windows, row_filter, row_filter_np


def _step(left, right, dark_offset: float, lib=np):
    return (100.0 * (right - left).__abs__() / (lib.maximum(left, right) + dark_offset)
            ).clip(0.0, 255.0)


def edge_windows(a: int, b: int, s: int) -> list[tuple[int, int]]:
    """The edge filter's windows: left and right of the pixel (column offsets)."""
    return [(-a - s, -a - 1), (a + 1, a + s)]


def edge_strength_np(grey: np.ndarray, groups, dark_offset: float,
                     rows: tuple[int, int] | None = None,
                     cols: tuple[int, int] | None = None) -> np.ndarray:
    """The filter on a (H, W) uint8 grey image: float32 in [0, 255] over the window
    ``rows`` x ``cols`` (default the whole image)."""
    return row_filter_np(grey, groups, edge_windows,
                         lambda left, right: _step(left, right, dark_offset), rows, cols)


def edge_strength(grey: torch.Tensor, groups, dark_offset: float,
                  mode: str = "hard") -> torch.Tensor:
    """The filter on grey (B, 1, H, W) on 0-255 -> (B, 1, H, W) in [0, 255]; hard mode
    floors, as the uint8 features do."""
    out = row_filter(grey, groups, edge_windows,
                     lambda left, right: _step(left, right, dark_offset, torch))
    return torch.floor(out) if mode == "hard" else out


def edge_response(rgb: torch.Tensor, groups, dark_offset: float,
                  mode: str = "hard") -> torch.Tensor:
    """:func:`edge_strength` of the grey level of RGB (B, 3, H, W) in [0, 1]."""
    from lanetorch.threshold.color import grey_255  # Kornia: not for the OpenCV path

    return edge_strength(grey_255(rgb, mode), groups, dark_offset, mode)


class EdgeThreshold(torch.nn.Module):
    """The ``edge`` band on :func:`edge_response`, with learnable band edges.

    Example:
        >>> from lanetorch.checkpoint import load_preset
        >>> op = EdgeThreshold(load_preset("highway"))
        >>> op(torch.zeros(1, 3, 375, 1242)).shape
        torch.Size([1, 1, 375, 1242])
    """

    def __init__(self, ckpt, band=None):
        super().__init__()
        th = ckpt.thresholds
        b = th.edge if band is None else band   # another band on the filter: ``border``
        self.low = torch.nn.Parameter(torch.tensor(float(b.low)))
        self.high = torch.nn.Parameter(torch.tensor(float(b.high)))
        self.groups = checkpoint_windows(ckpt)
        self.dark_offset, self.temperature = th.dark_offset, th.temperature

    def forward(self, rgb: torch.Tensor, mode: str = "hard") -> torch.Tensor:
        q = edge_response(rgb, self.groups, self.dark_offset, mode)
        return band(q, self.low, self.high, mode, self.temperature)
