"""``argparse`` types that refuse nonsense before any work starts.

Each factory returns a callable for ``type=``: it parses the text, checks the range and
raises ``argparse.ArgumentTypeError`` (argparse prints ``usage`` and the option's name and
exits with 2). Nothing here imports numpy or torch.

Example:
    >>> import argparse
    >>> p = argparse.ArgumentParser()
    >>> _ = p.add_argument("--fps", type=FPS)
    >>> p.parse_args(["--fps", "25"]).fps
    25.0
"""

from __future__ import annotations

import argparse
import math


def int_range(low: int, high: int | None = None, what: str = "an integer"):
    """An integer in ``[low, high]`` (``high`` None: no upper bound)."""
    def parse(text: str) -> int:
        try:
            value = int(text.strip(), 10)
        except (ValueError, AttributeError):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if value < low or (high is not None and value > high):
            span = f"at least {low}" if high is None else f"from {low} to {high}"
            raise argparse.ArgumentTypeError(f"expected {what} {span}, got {value}")
        return value
    parse.__name__ = what  # argparse names the type in its messages
    return parse


def float_range(low: float, high: float, what: str = "a number",
                low_inclusive: bool = True):
    """A finite float in ``[low, high]`` (``(low, high]`` unless ``low_inclusive``)."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except (ValueError, TypeError):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"expected {what} (a finite number), got {text!r}")
        too_low = value < low if low_inclusive else value <= low
        if too_low or value > high:
            opening = "from" if low_inclusive else "above"
            raise argparse.ArgumentTypeError(
                f"expected {what} {opening} {low:g} to {high:g}, got {text}")
        return value
    parse.__name__ = what
    return parse


def size_wxh(max_side: int = 16384, what: str = "a size WxH"):
    """``WxH`` (e.g. ``1242x375``) -> ``(W, H)``, both from 1 to ``max_side``."""
    def parse(text: str) -> tuple[int, int]:
        try:
            w, h = (int(v, 10) for v in text.lower().split("x"))
        except (ValueError, AttributeError):
            raise argparse.ArgumentTypeError(
                f"expected {what} such as 1242x375, got {text!r}") from None
        if not (1 <= w <= max_side and 1 <= h <= max_side):
            raise argparse.ArgumentTypeError(
                f"expected {what} with sides from 1 to {max_side}, got {text!r}")
        return w, h
    parse.__name__ = what
    return parse


# The numbers the sub-commands take. Limits are what a real run can use: beyond them a
# value is a typo (a batch of 10**6 frames, a frame rate of 1e-9), not a wish.
FPS = float_range(0.1, 1000.0, "a frame rate in frames/s")
BATCH_SIZE = int_range(1, 256, "a batch size")
WORKERS = int_range(1, 256, "a number of worker processes")
STEPS = int_range(1, 1_000_000, "a number of steps")
FRAMES = int_range(1, 1_000_000, "a number of frames")
# a fit holds its frames' features in memory (about 2 MB per 1242x375 frame)
FIT_FRAMES = int_range(1, 2000, "a number of frames")
SKIP = int_range(0, None, "a number of frames to skip")
SEED = int_range(0, 2**32 - 1, "a seed")
LANE_WIDTH_M = float_range(1.0, 10.0, "a lane width in metres")
FOCAL_PX = float_range(10.0, 100_000.0, "a focal length in pixels")
SECONDS = float_range(0.0, 3600.0, "a duration in seconds", low_inclusive=False)
WORST_FRAMES = int_range(0, 1000, "a number of frames")
TILE_WIDTH_PX = int_range(1, 4096, "a width in pixels")
MAX_WIDTH_PX = int_range(16, 16384, "a width in pixels")
LOG_EVERY_S = float_range(0.0, 86400.0, "an interval in seconds", low_inclusive=False)
