"""The starting checkpoint for a camera found on the road: the real-road bands and head of
:mod:`training.handset` over a bird's-eye view chosen from the camera and the frame size.

The view is 12 m wide (the ego lane and half of each neighbour: a solid line one lane out
must not win the histogram over a dashed ego line) at 3 cm per column; along the road it
runs from where the lowest road row meets the road to where a 3 m dash still spans 4
image rows (:func:`lanetorch.geometry.camera.bev_range_m`), at 5 cm per row, or coarser
when that would take more than :data:`MAX_BEV_ROWS` rows. The region of interest is the
image below that far edge, above the bonnet.
"""

from __future__ import annotations

import numpy as np

from lanetorch.checkpoint import Checkpoint, Morphology, Thresholds, from_camera
from lanetorch.geometry.camera import bev_range_m, ground_to_image_np
from training.handset import real_road_head, real_road_thresholds

BEV_HALF_WIDTH_M = 6.0
BEV_MPP = (0.03, 0.05)
MAX_BEV_ROWS = 640
# rows above the bird's-eye view's far edge that the region of interest keeps
ROI_MARGIN_PX = 4


def far_row_px(camera: dict[str, float], z_m: float) -> float:
    """Image row of the road point ``z_m`` ahead on the camera's centre line."""
    p = ground_to_image_np(camera) @ np.array([0.0, z_m, 1.0])
    return float(p[1] / p[2])


def road_checkpoint(camera: dict[str, float], image_size: tuple[int, int], name: str,
                    hood_rows_px: int = 0, thresholds: Thresholds | None = None,
                    line_fit=None, notes: str = "") -> Checkpoint:
    """A checkpoint for ``camera`` (fx, fy, cx, cy, pitch, yaw, roll, height_m) and frames of
    ``image_size`` (W, H) with ``hood_rows_px`` rows of bonnet at the bottom.

    Example:
        >>> cam = {"fx": 721.5, "fy": 721.5, "cx": 609.6, "cy": 172.9, "pitch": 0.0,
        ...        "yaw": 0.0, "roll": 0.0, "height_m": 1.65}
        >>> ck = road_checkpoint(cam, (1242, 375), "kitti")
        >>> ck.bev_size, ck.camera["z_near_m"]
        ((400, 480), 5.9)
    """
    w, h = image_size
    cam = {k: float(camera[k]) for k in ("fx", "fy", "cx", "cy", "pitch", "yaw", "roll",
                                          "height_m")}
    z_near, z_far = bev_range_m(cam, image_size, hood_rows_px)
    mx, my = BEV_MPP
    my = max(my, (z_far - z_near) / MAX_BEV_ROWS)
    bev_size = (int(round(2 * BEV_HALF_WIDTH_M / mx)), max(8, int(round((z_far - z_near) / my))))
    top = float(np.clip(far_row_px(cam, z_far) - ROI_MARGIN_PX, 0, h - 2))
    bottom = h - 1 - int(hood_rows_px)
    roi = np.array([[0, bottom], [w - 1, bottom], [w - 1, top], [0, top]], float)
    return from_camera(name, (w, h), bev_size, (mx, my), z_near, cam,
                       thresholds=thresholds or real_road_thresholds(),
                       line_fit=line_fit or real_road_head(), roi=roi,
                       morphology=Morphology(bev_min_length_m=0.5), notes=notes)
