"""Per-pixel features the thresholds act on, computed once per frame.

The scaled gradient and the colour channels do not depend on the parameters being
fitted, only the bands applied to them do. So fitting computes them once (as uint8,
exactly what hard mode thresholds at inference) and each optimisation step only evaluates
soft bands on them. This is what makes a 64-frame fit take seconds rather than minutes.
"""

from __future__ import annotations

import torch

from lanetorch.checkpoint import Thresholds
from lanetorch.threshold.band import band, union
from lanetorch.threshold.color import hls_saturation
from lanetorch.threshold.color_threshold import color_channels, color_mask
from lanetorch.threshold.edge import edge_response
from lanetorch.threshold.gradient import gradient_response
from lanetorch.threshold.marking import marking_response


def feature_names(th: Thresholds) -> list[str]:
    """Names of the planes :func:`compute_features` returns, in order."""
    dummy = torch.zeros(1, 3, 1, 1)
    metric = [n for n in ("marking", "edge") if getattr(th, n).enabled]
    gate = ["marking_s"] if th.marking.enabled and th.marking_s.enabled else []
    return ["gradient", *color_channels(dummy, th, "hard"), *metric, *gate]


@torch.no_grad()
def compute_features(rgb: torch.Tensor, th: Thresholds,
                     marking_windows: list | None = None) -> torch.Tensor:
    """(B, 3, H, W) float RGB -> (B, F, H, W) uint8 planes named by :func:`feature_names`.

    ``marking_windows``: the row windows of the marking-width filter
    (:func:`lanetorch.threshold.marking.checkpoint_windows`), needed when it is enabled."""
    grad, _ = gradient_response(rgb, th.gradient_mode, th.sobel_kernel, "hard",
                                th.gradient_scale, th.dark_offset)
    planes = [grad, *color_channels(rgb, th, "hard").values()]
    if (th.marking.enabled or th.edge.enabled) and marking_windows is None:
        raise ValueError("the marking and edge bands need the camera's row windows")
    if th.marking.enabled:
        planes.append(marking_response(rgb, marking_windows, th.dark_offset, "hard"))
    if th.edge.enabled:
        planes.append(edge_response(rgb, marking_windows, th.dark_offset, "hard"))
    if th.marking.enabled and th.marking_s.enabled:
        planes.append(hls_saturation(rgb, "hard"))
    return torch.cat(planes, dim=1).clamp(0, 255).to(torch.uint8)


def soft_binary(features: torch.Tensor, names: list[str], th: Thresholds,
                bounds: dict[str, torch.Tensor], temperature: float,
                mode: str = "soft") -> torch.Tensor:
    """Combined binary from precomputed features (planes along dim 0 or 1 as ``names``).

    ``bounds`` maps ``gradient``, ``color``, ``white_l``, ``yellow_h`` to (2,) tensors.
    """
    dim = 0 if features.shape[0] == len(names) and features.dim() != 4 else 1
    planes = {n: features.select(dim, i).float() for i, n in enumerate(names)}
    th.temperature = temperature
    masks = []
    if th.gradient.enabled:
        masks.append(band(planes["gradient"], bounds["gradient"][0], bounds["gradient"][1],
                          mode, temperature))
    c = color_mask(planes, th, mode, {k: (v[0], v[1]) for k, v in bounds.items()})
    if c is not None:
        masks.append(c)
    for name in ("marking", "edge"):
        if getattr(th, name).enabled:
            m = band(planes[name], bounds[name][0], bounds[name][1], mode, temperature)
            if name == "marking" and th.marking_s.enabled and "marking_s" in planes:
                m = m * band(planes["marking_s"], bounds["marking_s"][0],
                             bounds["marking_s"][1], mode, temperature)
            masks.append(m)
    if not masks:      # only a gate is on: nothing passes
        return torch.zeros_like(planes[names[0]])
    return union(masks, mode)
