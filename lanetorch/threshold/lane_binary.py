"""The combined binary of the assignment, (gradient OR colour), OR the marking-width and
road-edge filters, inside the ROI, denoised."""

from __future__ import annotations

import torch
from torch import nn

from lanetorch.checkpoint import Checkpoint
from lanetorch.threshold.band import union
from lanetorch.threshold.color_threshold import ColorThreshold
from lanetorch.threshold.edge import EdgeThreshold
from lanetorch.threshold.gradient import GradientThreshold
from lanetorch.threshold.marking import MarkingThreshold
from lanetorch.threshold.morphology import RemoveNoise
from lanetorch.threshold.roi import RegionOfInterest


class LaneBinary(nn.Module):
    """RGB (B, 3, H, W) in [0, 1] -> lane-pixel mask (B, 1, H, W) in [0, 1].

    Example:
        >>> from lanetorch.checkpoint import load_preset
        >>> op = LaneBinary(load_preset("gem"))
        >>> op(torch.zeros(2, 3, 480, 640)).shape
        torch.Size([2, 1, 480, 640])
    """

    def __init__(self, ckpt: Checkpoint):
        super().__init__()
        self.gradient = GradientThreshold(ckpt.thresholds)
        self.color = ColorThreshold(ckpt.thresholds)
        self.use_gradient = ckpt.thresholds.gradient.enabled
        self.use_color = len(self.color.bounds) > 0
        self.use_marking = ckpt.thresholds.marking.enabled
        self.marking = MarkingThreshold(ckpt) if self.use_marking else None
        self.use_edge = ckpt.thresholds.edge.enabled
        self.edge = EdgeThreshold(ckpt) if self.use_edge else None
        # the road borders without paint, kept apart (lanetorch.threshold.border)
        self.use_border = ckpt.thresholds.border.enabled
        self.border_edge = EdgeThreshold(ckpt, ckpt.thresholds.border) \
            if self.use_border else None
        self.region = RegionOfInterest(ckpt.image_size, ckpt.roi)
        self.noise = RemoveNoise(ckpt.morphology.open_kernel_px, ckpt.morphology.min_blob_px)

    @property
    def roi(self) -> torch.Tensor:
        """(1, 1, H, W) region-of-interest mask."""
        return self.region.mask

    def set_temperature(self, temperature: float) -> None:
        """Soft-mode sigmoid temperature on the 0-255 scale (annealed while fitting)."""
        self.gradient.temperature = temperature
        self.color.params.temperature = temperature
        for op in (self.marking, self.edge):
            if op is not None:
                op.temperature = temperature

    def forward(self, rgb: torch.Tensor, mode: str = "hard") -> torch.Tensor:
        masks = []
        if self.use_gradient:
            masks.append(self.gradient(rgb, mode))
        if self.use_color:
            masks.append(self.color(rgb, mode))
        if self.use_marking:
            masks.append(self.marking(rgb, mode))
        if self.use_edge:
            masks.append(self.edge(rgb, mode))
        binary = union(masks, mode) if masks else torch.zeros_like(rgb[:, :1])
        if self.roi.shape[-2:] != binary.shape[-2:]:
            raise ValueError(f"frame size {tuple(binary.shape[-2:][::-1])} does not match the "
                             f"region of interest {tuple(self.roi.shape[-2:][::-1])}")
        return self.noise(self.region(binary), mode)

    def border(self, rgb: torch.Tensor, mode: str = "hard") -> torch.Tensor:
        """RGB (B, 3, H, W) -> the ``border`` band (B, 1, H, W) inside the region of
        interest (:mod:`lanetorch.threshold.border`; not denoised: its length filter in
        the bird's-eye view does that); zeros where the checkpoint has none."""
        if not self.use_border:
            return torch.zeros_like(rgb[:, :1])
        return self.region(self.border_edge(rgb, mode))
