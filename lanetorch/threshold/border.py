"""Road borders without paint: the step of the road-edge filter that runs on along the
road, kept apart from the lane binary.

Many urban lanes are bounded on one side by a kerb, a gutter or the edge of the asphalt,
with no line. The paint bands do not see them, and the sliding windows then take the
next line-like thing beyond: the foot of a wall or the edge of a hedge across the
pavement, a lane two metres too wide. Adding the road-edge filter (:mod:`.edge`) to the
lane binary does find the kerb, but also the sides of every painted line, shadow and
car, and costs the frames with paint as much as it gains the frames without.

So the border pixels travel beside the lane binary: the ``border`` band
(``Thresholds.border``, on the edge filter's step) inside the region of interest, warped
to the bird's-eye view and kept only in runs along the road of at least
``Morphology.border_min_length_m`` (a kerb runs on for metres; texture and the lateral
edges of shadows do not). The head (:class:`lanetorch.lanes.tracker.LaneTracker`) fits
the painted lines first and turns to paint plus borders only where that gives a lane of
a more plausible width (``LineFitParams.border_width_gain_m``) or none at all.

Both go in one bird's-eye image: bit 0 (:data:`PAINT`) the lane binary, bit 1
(:data:`BORDER`) the border pixels. Or the border pixels come on demand
(:class:`LazyBorders`): the detector computes them only for the frames where the head
turns to them, so that frames whose paint gives a lane of plausible width do not pay for
a second filter and warp (``lanetorch detect``'s default).

Example:
    >>> import numpy as np
    >>> paint = np.array([[1, 0, 0]], np.uint8); border = np.array([[0, 1, 1]], np.uint8)
    >>> packed = pack(paint, border)
    >>> packed.tolist()
    [[1, 2, 2]]
    >>> [m.tolist() for m in split(packed)]
    [[[1, 0, 0]], [[1, 1, 1]]]
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

PAINT = 1
BORDER = 2


def border_enabled(ckpt) -> bool:
    """Whether a checkpoint carries border pixels beside its lane binary."""
    return bool(ckpt.thresholds.border.enabled)


def border_length_px(ckpt) -> int:
    """``morphology.border_min_length_m`` in bird's-eye rows."""
    return int(round(ckpt.morphology.border_min_length_m / ckpt.metres_per_pixel[1]))


def pack(paint: np.ndarray, border: np.ndarray) -> np.ndarray:
    """One (Hb, Wb) uint8 bird's-eye image of the 0/1 lane binary ``paint`` (bit 0) and
    the 0/1 ``border`` pixels (bit 1)."""
    return paint | (border << 1)


def split(binary: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """The lane binary (0/1) of a bird's-eye image and, where it carries border pixels,
    the lane binary with them (0/1); None when it carries none."""
    if binary.size == 0 or int(binary.max()) <= PAINT:
        return binary, None
    return binary & PAINT, (binary > 0).astype(np.uint8)


class LazyBorders:
    """The lane binary with a frame's road-border pixels, computed the first time they are
    asked for.

    Args:
        paint: (Hb, Wb) uint8 0/1 lane binary of the frame.
        compute: function of no arguments giving the frame's (Hb, Wb) uint8 0/1 border
            pixels.

    Example:
        >>> calls = []
        >>> lazy = LazyBorders(np.array([[1, 0]], np.uint8),
        ...                    lambda: calls.append(1) or np.array([[0, 1]], np.uint8))
        >>> lazy.packed().tolist(), len(calls)
        ([[1, 0]], 0)
        >>> lazy().tolist(), lazy.packed().tolist(), len(calls)
        ([[1, 1]], [[1, 2]], 1)
    """

    def __init__(self, paint: np.ndarray, compute: Callable[[], np.ndarray]):
        self.paint, self._compute = paint, compute
        self.border: np.ndarray | None = None

    @property
    def computed(self) -> bool:
        return self.border is not None

    def __call__(self) -> np.ndarray | None:
        """The lane binary with the border pixels (0/1); None when there are none."""
        if self.border is None:
            self.border = self._compute()
        return split(pack(self.paint, self.border))[1]

    def packed(self) -> np.ndarray:
        """:func:`pack` of the lane binary and the border pixels if they were computed."""
        return self.paint if self.border is None else pack(self.paint, self.border)
