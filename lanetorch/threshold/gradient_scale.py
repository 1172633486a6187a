"""Constants of the relative gradient scale (``Thresholds.gradient_scale = "relative"``),
shared by the tensor op (:mod:`lanetorch.threshold.gradient`) and the OpenCV backend
without loading Kornia.

Example:
    >>> step_gain(3), mean_window(3)
    (4.0, 3)
"""

from __future__ import annotations

import functools

import cv2


@functools.lru_cache(maxsize=8)
def step_gain(ksize: int) -> float:
    """Sobel response to a sharp unit step: the positive weights of OpenCV's kernel (4 for
    ksize 3), so that ``strength / step_gain`` is the step in grey levels."""
    d, s = (k.ravel() for k in cv2.getDerivKernels(1, 0, ksize))
    return float(d[d > 0].sum() * s.sum())


def mean_window(ksize: int) -> int:
    """Side (px) of the square over which the local grey level of a relative gradient is
    taken: the Sobel kernel's support."""
    return max(3, ksize)
