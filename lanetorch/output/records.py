"""Per-frame lane records (one JSON object per line of ``lanes.jsonl``)."""

from __future__ import annotations

import math

import numpy as np

from lanetorch.checkpoint import Checkpoint
from lanetorch.lanes import measure
from lanetorch.lanes.extrapolate import lane_x_px, support_rows
from lanetorch.lanes.tracker import TrackResult

ROW_STEP_PX = 10


def lane_image_points(coeffs: np.ndarray, ckpt: Checkpoint,
                      row_step_px: int = ROW_STEP_PX,
                      support_rows_px: tuple[float, float] | None = None
                      ) -> list[list[float]]:
    """Image-pixel points of a bird's-eye fit, one per ``row_step_px`` image rows from the
    bottom row up to the top of the bird's-eye region: the curve on the bird's-eye rows
    ``support_rows_px`` (default: the whole view) and its tangent beyond them
    (:func:`lanetorch.lanes.extrapolate.lane_x_px`), also below the view's bottom row down
    to the image's."""
    wb, hb = ckpt.bev_size
    w, h = ckpt.image_size
    bev_to_image = ckpt.bev_to_image
    # sample the curve densely, extended below the bird's-eye bottom to reach the image bottom
    v = np.linspace(0.0, 4.0 * hb, 8 * hb)
    u = lane_x_px(coeffs, v, support_rows_px or (0.0, hb - 1.0))
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = bev_to_image
    pz = m20 * u + m21 * v + m22
    front = pz > 1e-9
    xs_img = (m00 * u[front] + m01 * v[front] + m02) / pz[front]
    ys_img = (m10 * u[front] + m11 * v[front] + m12) / pz[front]
    if len(xs_img) < 2:
        return []
    top = min((m10 * x + m12) / (m20 * x + m22) for x in (0.0, float(wb)))
    if not np.all(np.diff(ys_img) > 0):  # image rows usually grow with v; else sort
        order = np.argsort(ys_img)
        ys_img, xs_img = ys_img[order], xs_img[order]
    rows = np.arange(h - 1, max(top, 0.0) - 1e-9, -row_step_px, dtype=np.float64)
    rows = rows[(rows >= ys_img[0]) & (rows <= ys_img[-1])]
    xs = np.interp(rows, ys_img, xs_img)
    return [[round(x, 2), y] for x, y in zip(xs.tolist(), rows.tolist(), strict=True)]


def _finite(x: float | None) -> float | None:
    if x is None or not math.isfinite(x):
        return None
    return round(float(x), 4)


def frame_record(result: TrackResult, ckpt: Checkpoint) -> dict:
    """The record of one frame, without ``frame``/``source``/``stamp_ns`` (added by callers).

    ``curvature_m`` is ``null`` for a straight road (infinite radius).
    """
    hb = ckpt.bev_size[1]
    z_near = float((ckpt.camera or {}).get("z_near_m") or 0.0)

    supports = support_rows(result, hb)

    def lane(coeffs, seen, support):
        if coeffs is None:
            return None
        # where this frame's pixels of the lane lie (null when none carried it: held from
        # earlier frames, or put at the lane width); beyond them the curve is extrapolated
        ys = seen.ys if seen is not None and result.status == "fitted" else ()
        span = measure.seen_range_m(ys, hb, ckpt.metres_per_pixel[1], z_near)
        return {"bev_coeffs": [float(c) for c in coeffs],
                "points": lane_image_points(coeffs, ckpt, support_rows_px=support),
                "seen_m": None if span is None else list(span)}

    fit = result.fit
    return {"detected": result.detected, "status": result.status,
            "left": lane(result.left, fit.left if fit is not None else None, supports[0]),
            "right": lane(result.right, fit.right if fit is not None else None, supports[1]),
            "curvature_m": _finite(result.curvature_m), "offset_m": _finite(result.offset_m),
            "reason": result.reason, "inferred": result.inferred}


def full_record(frame: int, source: str, stamp_ns: int | None, record: dict) -> dict:
    """Prepend the frame index, the input it came from and the stamp (ns) if known."""
    return {"frame": frame, "source": source, "stamp_ns": stamp_ns, **record}
