"""The head's own lanes on the calibration frames, and the confident ones as labels.

A detection is *confident* when the frame's own fit (not one held from earlier frames,
not a lane inferred at the lane width) passed the head's sanity checks with both lanes
found over a good part of the bird's-eye view. Its lanes then stand in for labels: as
image polylines through the lane pixels the head kept (binned along the road, so the
geometry fit sees the paint, not the head's parallel model), for the camera's pose
(:mod:`training.road_calibration.pose_fit`) and the dash period
(:mod:`training.road_calibration.focal`); and drawn as markings for the thresholds
(:mod:`training.road_calibration.thresholds`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lanetorch.checkpoint import Checkpoint
from lanetorch.lanes import measure
from lanetorch.pipeline import LaneDetector

# each lane's pixels span at least this share of the bird's-eye rows
MIN_ROW_SPAN = 0.35
# the bird's-eye rows are cut into this many bins along the road for the label points
LABEL_BINS = 16
MIN_BIN_PIXELS = 5
MIN_LABEL_POINTS = 4
# how far the lanes stray from their chords over the view (m; across the road, which the
# focal length does not scale, unlike a radius: a 1 km bend strays 8 cm over 25 m, a
# 300 m bend 26 cm): straight, for the dash period, which follows the lanes beyond the
# view; and gentle enough for the pose (tangents, :mod:`.lane_lines`), beyond which the
# head's parabolas are more often wrong than bent
STRAIGHT_SAGITTA_M = 0.15
GENTLE_SAGITTA_M = 0.6


@dataclass
class Detection:
    """The head's result on one calibration frame (bird's-eye pixels of ``ckpt``)."""
    index: int
    status: str
    reason: str
    left: np.ndarray | None            # own-fit coefficients, or None
    right: np.ndarray | None
    left_px: tuple[np.ndarray, np.ndarray] | None    # (xs, ys) lane pixels kept
    right_px: tuple[np.ndarray, np.ndarray] | None
    confident: bool
    radius_m: float = float("inf")
    width_m: float | None = None
    sagitta_m: float = float("inf")   # the lanes' largest departure from their chords

    @property
    def straight(self) -> bool:
        return self.confident and self.sagitta_m <= STRAIGHT_SAGITTA_M

    @property
    def gentle(self) -> bool:
        return self.confident and self.sagitta_m <= GENTLE_SAGITTA_M


def _confident(track, bev_size) -> bool:
    fit = track.fit
    if track.status != "fitted" or track.inferred is not None or fit is None or \
            fit.left is None or fit.right is None or \
            fit.method.startswith(("inferred", "snapped")):
        # a lane put at the width, or fitted to a worn line's scraps, is no evidence of
        # the pose
        return False
    hb = bev_size[1]
    return all(len(line.ys) > 0 and np.ptp(line.ys) >= MIN_ROW_SPAN * hb
               for line in (fit.left, fit.right))


def detect(ckpt: Checkpoint, frames: list[np.ndarray], sequence: bool,
           batch: int = 8) -> list[Detection]:
    """Run the head of ``ckpt`` over BGR ``frames`` (in order; ``sequence``: one drive,
    tracked across frames, else each frame alone)."""
    det = LaneDetector(ckpt, quiet=True)
    out: list[Detection] = []
    wb, hb = ckpt.bev_size
    mpp = ckpt.metres_per_pixel
    step = batch if sequence else 1
    for start in range(0, len(frames), step):
        if not sequence:
            det.reset()
        for k, res in enumerate(det.process(frames[start:start + step])):
            t = res.track
            fit = t.fit
            ok = _confident(t, ckpt.bev_size)
            d = Detection(start + k, t.status, t.reason,
                          fit.left.coeffs if ok else None, fit.right.coeffs if ok else None,
                          (fit.left.xs, fit.left.ys) if ok else None,
                          (fit.right.xs, fit.right.ys) if ok else None, ok)
            if ok:
                radii = [measure.curvature_radius_m(c, hb, mpp) for c in (d.left, d.right)]
                d.radius_m = float(min(radii))
                d.width_m = float(np.median(measure.lane_width_m(
                    d.left, d.right, np.linspace(0, hb, 5), mpp[0])))
                d.sagitta_m = max(sagitta_px(c, hb) for c in (d.left, d.right)) * mpp[0]
            out.append(d)
    return out


def sagitta_px(coeffs: np.ndarray, hb: int) -> float:
    """The largest distance (bird's-eye columns) of the curve ``x = a v^2 + b v + c`` over
    rows 0..hb from the chord between its ends: for a parabola, ``|a| hb^2 / 4``."""
    return abs(float(coeffs[0])) * hb * hb / 4.0


def label_polylines(d: Detection, ckpt: Checkpoint) -> tuple[np.ndarray, np.ndarray] | None:
    """Image polylines (N, 2), bottom-up, of a confident detection's two lanes: per bin of
    bird's-eye rows, the median column of the lane's pixels; None when a lane has fewer
    than :data:`MIN_LABEL_POINTS` bins with pixels."""
    if not d.confident:
        return None
    hb = ckpt.bev_size[1]
    edges = np.linspace(0, hb, LABEL_BINS + 1)
    Hinv = ckpt.bev_to_image
    out = []
    for xs, ys in (d.left_px, d.right_px):
        pts = []
        for b in range(LABEL_BINS - 1, -1, -1):
            sel = (ys >= edges[b]) & (ys < edges[b + 1])
            if sel.sum() >= MIN_BIN_PIXELS:
                pts.append((float(np.median(xs[sel])), float(np.mean(ys[sel]))))
        if len(pts) < MIN_LABEL_POINTS:
            return None
        uv = np.c_[np.asarray(pts), np.ones(len(pts))] @ Hinv.T
        out.append(uv[:, :2] / uv[:, 2:3])
    return out[0], out[1]


def curve_polylines(d: Detection, ckpt: Checkpoint, n: int = 40
                    ) -> tuple[np.ndarray, np.ndarray] | None:
    """Image polylines (n, 2), bottom-up, along a confident detection's fitted curves over
    the bird's-eye view's rows."""
    if not d.confident:
        return None
    hb = ckpt.bev_size[1]
    v = np.linspace(hb - 0.5, 0.0, n)
    out = []
    for c in (d.left, d.right):
        uv = np.c_[np.polyval(c, v), v, np.ones(n)] @ ckpt.bev_to_image.T
        out.append(uv[:, :2] / uv[:, 2:3])
    return out[0], out[1]


def summary(dets: list[Detection]) -> dict:
    """Counts of the detections: frames, fitted, confident, straight, and why the others
    were not fitted (reason -> frames)."""
    reasons: dict[str, int] = {}
    for d in dets:
        if d.status != "fitted":
            key = d.reason.split(" (")[0] if d.reason else d.status
            key = "lane width outside the range" if key.startswith("lane width") else key
            reasons[key] = reasons.get(key, 0) + 1
    return {"frames": len(dets), "fitted": sum(d.status == "fitted" for d in dets),
            "confident": sum(d.confident for d in dets),
            "gentle": sum(d.gentle for d in dets), "straight": sum(d.straight for d in dets),
            "not_fitted": reasons}
