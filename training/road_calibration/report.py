"""What a person checks after ``lanetorch calibrate-road``: the report (JSON), the horizon and
vanishing point drawn on a frame, and the bird's-eye view of a straight stretch.

* ``OUT.report.json``: the fitted values with their spread over frame blocks, how many
  frames carried each part, the focal length's source, the thresholds, the warnings.
* ``OUT.horizon.png``: a straight frame with the line segments that meet in the
  vanishing point (green; the others grey), the ego lane's two lines (yellow) through
  the vanishing point (magenta), the fitted camera's horizon (cyan) and the values.
* ``OUT.birdseye.png``: the same frame warped to the checkpoint's bird's-eye view, with
  a metric grid (1 m across, 5 m along the road) and the lanes the checkpoint finds: on
  a good calibration they run straight up the view, parallel, one lane width apart.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np

from lanetorch.geometry.camera import ground_to_image_np
from lanetorch.io.atomic import atomic_path, atomic_write_text
from lanetorch.pipeline import LaneDetector
from training.road_calibration.calibrate import RoadCalibration

SEG_BGR, OTHER_BGR = (0, 220, 0), (150, 150, 150)
LANE_BGR, VP_BGR, HORIZON_BGR = (0, 230, 255), (255, 0, 255), (255, 255, 0)
GRID_BGR, TEXT_BGR = (90, 90, 90), (255, 255, 255)


def _text_box(img: np.ndarray, lines: list[str], origin=(0, 0)) -> None:
    scale = max(img.shape[0] / 900.0, 0.38)
    thick = max(1, int(round(1.6 * scale)))
    font = cv2.FONT_HERSHEY_SIMPLEX
    sizes = [cv2.getTextSize(t, font, scale, thick)[0] for t in lines]
    step = int(max(s[1] for s in sizes) * 1.7)
    pad = int(8 * scale) + 2
    x0, y0 = origin
    x1 = min(img.shape[1], x0 + 2 * pad + max(s[0] for s in sizes))
    y1 = min(img.shape[0], y0 + pad + step * len(lines))
    img[y0:y1, x0:x1] = cv2.convertScaleAbs(img[y0:y1, x0:x1], alpha=0.35)
    for i, t in enumerate(lines):
        cv2.putText(img, t, (x0 + pad, y0 + pad + step * i + sizes[i][1]), font, scale,
                    TEXT_BGR, thick, cv2.LINE_AA)


def pick_frame(result: RoadCalibration) -> int:
    """The straight frame whose own vanishing point is nearest the consensus."""
    est = result.final
    hz = est.horizon
    kept = set(hz.frames)
    pairs = [p for p in est.pairs if p.index in kept] or est.pairs
    best = min(pairs, key=lambda p: math.hypot(p.u - hz.u, p.v - hz.v))
    return best.index


def _pm(report: dict, key: str, fmt: str) -> str:
    value = report["camera"][key]
    spread = report["uncertainty"].get(key)
    return f"{value:{fmt}}" + (f" +- {spread:{fmt}}" if spread is not None else "")


def horizon_picture(frame: np.ndarray, result: RoadCalibration, index: int) -> np.ndarray:
    """BGR picture of ``frame`` (the calibration frame ``index``), see the module."""
    img = frame.copy()
    h, w = img.shape[:2]
    line_w = max(1, int(round(w / 640)))
    ev = result.evidence[index]
    if ev.segments is not None:
        inl = ev.inliers if ev.inliers is not None else np.zeros(len(ev.segments), bool)
        for s, ok in zip(ev.segments, inl, strict=True):
            cv2.line(img, (int(s[0]), int(s[1])), (int(s[2]), int(s[3])),
                     SEG_BGR if ok else OTHER_BGR, line_w + (1 if ok else 0), cv2.LINE_AA)
    cam = result.final.camera
    G = ground_to_image_np(cam)
    vp = G @ np.array([0.0, 1.0, 0.0])
    u0, v0 = vp[0] / vp[2], vp[1] / vp[2]
    # the horizon: the vanishing points of every direction on the road
    far = [G @ np.array([np.sin(a), np.cos(a), 0.0]) for a in (-1.2, 1.2)]
    pts = [(p[0] / p[2], p[1] / p[2]) for p in far]
    slope = (pts[1][1] - pts[0][1]) / (pts[1][0] - pts[0][0])
    cv2.line(img, (0, int(round(v0 - slope * u0))), (w - 1, int(round(v0 + slope * (w - 1 - u0)))),
             HORIZON_BGR, line_w + 1, cv2.LINE_AA)
    pair = next((p for p in result.final.pairs if p.index == index), None)
    if pair is not None:
        for a, b in (pair.left, pair.right):
            cv2.line(img, (int(round(a * (h - 1) + b)), h - 1),
                     (int(round(a * pair.v + b)), int(round(pair.v))), LANE_BGR, line_w + 1,
                     cv2.LINE_AA)
    r = max(6, w // 120)
    cv2.circle(img, (int(round(u0)), int(round(v0))), r, VP_BGR, line_w + 1, cv2.LINE_AA)
    cv2.drawMarker(img, (int(round(u0)), int(round(v0))), VP_BGR, cv2.MARKER_CROSS, 3 * r,
                   line_w)
    rep = result.report
    fl = rep["focal_length"]
    lines = [f"horizon row {_pm(rep, 'horizon_row_px', '.1f')} px, vanishing point "
             f"({u0:.0f}, {v0:.0f})",
             f"pitch {_pm(rep, 'pitch_deg', '.2f')} deg, yaw {_pm(rep, 'yaw_deg', '.2f')} deg, "
             f"roll {rep['camera']['roll_deg']:.2f} deg",
             f"height {_pm(rep, 'height_m', '.3f')} m (lane {rep['lane_width_m']:g} m)",
             f"focal length {rep['camera']['fx_px']:.0f}"
             + (f" +- {rep['uncertainty']['fx_px']:.0f}" if "fx_px" in rep["uncertainty"]
                else "") + f" px ({fl['source'].split(' (')[0]})",
             f"{rep['frames']['carried_the_pose']} of {rep['frames']['read']} frames carried "
             f"the pose; frame {index}"]
    _text_box(img, lines)
    return img


def birdseye_picture(frame: np.ndarray, result: RoadCalibration) -> np.ndarray:
    """BGR bird's-eye picture of ``frame`` through the calibrated checkpoint, see the
    module docstring."""
    ck = result.checkpoint
    wb, hb = ck.bev_size
    mx, my = ck.metres_per_pixel
    z_near = ck.camera["z_near_m"]
    bev = cv2.warpPerspective(frame, ck.image_to_bev, (wb, hb), flags=cv2.INTER_LINEAR)
    # square metres: the rows are coarser than the columns; stretch to 1 px = mx m
    scale = my / mx
    bev = cv2.resize(bev, (wb, int(round(hb * scale))), interpolation=cv2.INTER_LINEAR)
    H = bev.shape[0]
    for x_m in range(-int(wb * mx / 2), int(wb * mx / 2) + 1):
        u = int(round(wb / 2 + x_m / mx))
        cv2.line(bev, (u, 0), (u, H - 1), GRID_BGR, 2 if x_m == 0 else 1)
    z = math.ceil(z_near / 5.0) * 5.0
    while z < z_near + hb * my:
        v = int(round(H - (z - z_near) / mx))
        cv2.line(bev, (0, v), (wb - 1, v), GRID_BGR, 1)
        cv2.putText(bev, f"{z:.0f} m", (4, v - 3), cv2.FONT_HERSHEY_SIMPLEX, 0.4, TEXT_BGR, 1,
                    cv2.LINE_AA)
        z += 5.0
    det = LaneDetector(ck, quiet=True)
    track = det.process([frame])[0].track
    lines = ["bird's-eye view, 1 m grid"]
    if track.detected:
        v = np.linspace(0, hb - 1, 60)
        for c in (track.left, track.right):
            # ticks beside the lane, not over it: the paint stays visible
            for side in (-1, 1):
                pts = np.c_[np.polyval(c, v) + side * 0.25 / mx, v * scale]
                cv2.polylines(bev, [pts.round().astype(np.int32)], False, LANE_BGR, 1,
                              cv2.LINE_AA)
        widths = (np.polyval(track.right, [hb - 1, 0]) - np.polyval(track.left, [hb - 1, 0])) * mx
        lines.append(f"lane {widths[0]:.2f} m near, {widths[1]:.2f} m far")
    else:
        lines.append("no lanes found in this frame")
    _text_box(bev, lines)
    return bev


def _write_png(path: Path, img: np.ndarray) -> None:
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), img):
            raise OSError(f"{path}: cannot write picture")


def write_outputs(result: RoadCalibration, frames: list[np.ndarray], out: str | Path,
                  extra: dict | None = None) -> list[Path]:
    """Write the checkpoint ``out``, ``OUT.report.json``, ``OUT.horizon.png`` and
    ``OUT.birdseye.png`` (each atomically); returns their paths."""
    out = Path(out)
    stem = out.with_suffix("")
    index = pick_frame(result)
    report = dict(result.report, checkpoint=str(out), picture_frame=index, **(extra or {}))
    paths = [out, Path(f"{stem}.report.json"), Path(f"{stem}.horizon.png"),
             Path(f"{stem}.birdseye.png")]
    _write_png(paths[2], horizon_picture(frames[index], result, index))
    _write_png(paths[3], birdseye_picture(frames[index], result))
    atomic_write_text(paths[1], json.dumps(report, indent=2) + "\n")
    result.checkpoint.save(out)
    return paths
