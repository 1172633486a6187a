"""Thresholds fitted on the frames' own confident detections (self-training).

The head's confident lanes (:mod:`training.road_calibration.detections`) become labels:
each lane's fitted curve is drawn into the image as a marking
:data:`MARKING_WIDTH_M` wide (the width it has on the road at each row), on the pixels
of the curve where paint is seen (the marking-width filter's contrast over
:data:`PAINT_CONTRAST` %, so the gaps of a dashed line stay road), and the curves are the
frame's ego polylines. Background counts only in the ego lane's corridor, out to
:data:`CORRIDOR_MARGIN_M` beyond each lane: the neighbour lanes' paint is paint too, and
must not teach the bands to miss it. Then the fit of :mod:`training.fit` on these frames
(which bands are on and their edges, soft bands annealed, then detection in the loop)
with the geometry held (:meth:`training.road_calibration.calibrate.RoadCalibrator.fit_thresholds`
keeps the result only if it finds confident lanes in more of all the frames than the start
did: the pseudo-labels are the start's own lanes, and a tie is no evidence for the change).
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import torch

from lanetorch.checkpoint import Checkpoint
from lanetorch.threshold.marking import checkpoint_windows, lateral_px_per_m, marking_strength_np
from training.dataset import FitFrame, make_fit_frame
from training.road_calibration.detections import Detection, curve_polylines

MARKING_WIDTH_M = 0.15
PAINT_CONTRAST = 15.0
CORRIDOR_MARGIN_M = 1.0


def _lane_mask(bgr: np.ndarray, polylines, ckpt: Checkpoint) -> np.ndarray:
    """(H, W) bool: the drawn markings of ``polylines`` where paint is seen."""
    w, h = ckpt.image_size
    ppm = lateral_px_per_m(ckpt.image_to_bev, ckpt.metres_per_pixel, ckpt.image_size)
    band = np.zeros((h, w), np.uint8)
    for pts in polylines:
        for (x0, y0), (x1, y1) in zip(pts[:-1], pts[1:], strict=True):
            row = int(np.clip(round(0.5 * (y0 + y1)), 0, h - 1))
            t = max(1, int(round(MARKING_WIDTH_M * ppm[row])))
            cv2.line(band, (int(round(x0)), int(round(y0))), (int(round(x1)), int(round(y1))),
                     1, t)
    th = ckpt.thresholds
    grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    paint = marking_strength_np(grey, checkpoint_windows(ckpt), th.dark_offset) >= PAINT_CONTRAST
    # the filter answers at a marking's centre: grow it over the marking's width
    paint = cv2.dilate(paint.astype(np.uint8), np.ones((1, 5), np.uint8)) > 0
    return (band > 0) & paint


def _corridor(d: Detection, ckpt: Checkpoint) -> np.ndarray:
    """(H, W) bool: the image pixels of the ego lane and :data:`CORRIDOR_MARGIN_M` beyond."""
    wb, hb = ckpt.bev_size
    margin = CORRIDOR_MARGIN_M / ckpt.metres_per_pixel[0]
    v = np.arange(hb, dtype=np.float64)
    left = np.polyval(d.left, v) - margin
    right = np.polyval(d.right, v) + margin
    poly = np.r_[np.c_[left, v], np.c_[right, v][::-1]]
    bev = np.zeros((hb, wb), np.uint8)
    cv2.fillPoly(bev, [np.round(poly).astype(np.int32)], 1)
    w, h = ckpt.image_size
    return cv2.warpPerspective(bev, ckpt.bev_to_image, (w, h), flags=cv2.INTER_NEAREST) > 0


def training_frames(frames: list[np.ndarray], dets: list[Detection], ckpt: Checkpoint,
                    features_ckpt: Checkpoint, lane_width_m: float, max_frames: int,
                    sources: list[str]) -> list[FitFrame]:
    """:class:`training.dataset.FitFrame` of up to ``max_frames`` confident detections
    (spread over the drive), with features for ``features_ckpt``'s bands."""
    conf = [d for d in dets if d.confident]
    if len(conf) > max_frames:
        conf = [conf[int(i)] for i in np.linspace(0, len(conf) - 1, max_frames).round()]
    out = []
    for d in conf:
        polylines = curve_polylines(d, ckpt, n=60)
        lane = _lane_mask(frames[d.index], polylines, ckpt)
        entry = dict(ego=polylines, width=lane_width_m, bev=None, ego_bev=None, camera=None,
                     heading=None)
        f = make_fit_frame(frames[d.index], lane, entry, features_ckpt, sources[d.index])
        care = f.care & torch.from_numpy(_corridor(d, ckpt))
        out.append(dataclasses.replace(f, care=care))
    return out
