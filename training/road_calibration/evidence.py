"""Per-frame lane evidence without a camera, and the first camera it gives.

For every frame: the line segments, their vanishing point and the slopes of the ego
lane's two lines through it (:mod:`lanetorch.geometry.vanishing`). A frame is *strong*
when lines meet in one point from both sides and both ego lines are found; the horizon,
the vanishing point's column and the camera's height come from the strong frames whose
vanishing point agrees with the others (robust median; a bump, a crest or a bend moves
it). The focal length is not in this evidence (see :mod:`training.road_calibration.focal`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from lanetorch.geometry.vanishing import ego_slopes, line_segments, vanishing_point

# a strong frame's lines are at least this long in all (share of the image height)
MIN_SUPPORT_SHARE = 0.5
# vanishing points further than this many robust standard deviations from the median row
# (or, for the column, of the median column) do not count
OUTLIER_SIGMAS = 3.0


@dataclass
class FrameEvidence:
    """One frame's evidence; ``vp`` is None when no vanishing point was found."""
    index: int
    vp: tuple[float, float] | None = None
    support_px: float = 0.0
    both_sides: bool = False
    k_left: float | None = None
    k_right: float | None = None
    brightness: float = 0.0          # median grey level of the lower half (0-255)
    segments: np.ndarray | None = field(default=None, repr=False)
    inliers: np.ndarray | None = field(default=None, repr=False)

    @property
    def strong(self) -> bool:
        return (self.vp is not None and self.both_sides and self.k_left is not None
                and self.k_right is not None and self.k_right - self.k_left > 0.1)


def frame_evidence(bgr: np.ndarray, index: int, rng: np.random.Generator,
                   keep_segments: bool = False) -> FrameEvidence:
    """The evidence of one BGR (H, W, 3) uint8 frame."""
    h, w = bgr.shape[:2]
    grey_low = bgr[h // 2:].mean(axis=2)
    ev = FrameEvidence(index, brightness=float(np.median(grey_low)))
    seg = line_segments(bgr)
    vp = vanishing_point(seg, (w, h), rng)
    if keep_segments:
        ev.segments = seg
    if vp is None:
        return ev
    ev.vp = (vp.u, vp.v)
    ev.support_px, ev.both_sides = vp.support_px, vp.both_sides
    if keep_segments:
        ev.inliers = vp.inliers
    if vp.support_px >= MIN_SUPPORT_SHARE * h:
        ev.k_left, ev.k_right = ego_slopes(seg, vp)
    return ev


def _robust_keep(values: np.ndarray, floor: float) -> np.ndarray:
    """Values within OUTLIER_SIGMAS robust standard deviations (at least ``floor``) of the
    median."""
    med = np.median(values)
    sigma = max(1.4826 * float(np.median(np.abs(values - med))), floor)
    return np.abs(values - med) <= OUTLIER_SIGMAS * sigma


# the width's mode is looked for with this bandwidth (share of the median)
WIDTH_BANDWIDTH = 0.04


def width_mode(values: np.ndarray) -> float:
    """The most common of per-frame lane widths (over the camera height): the peak of
    their Gaussian kernel density (bandwidth :data:`WIDTH_BANDWIDTH` of the median), then
    the median of the values within a bandwidth of it. The head's lanes are the ego lane's
    in most frames, but in some the line it takes beyond the ego lane (a kerb, the foot of
    a wall, the next lane's line) is a different line each time: those frames spread out,
    the ego lane's pile up. For one pile it is the median.

    Example:
        >>> round(width_mode(np.array([2.1, 2.12, 2.14, 2.1, 2.8, 2.9, 3.3, 2.6, 2.7])), 2)
        2.11
    """
    values = np.asarray(values, float)
    bw = WIDTH_BANDWIDTH * float(np.median(values))
    grid = np.linspace(values.min(), values.max(), 400)
    density = np.exp(-0.5 * ((grid[:, None] - values[None]) / bw) ** 2).sum(1)
    peak = grid[int(np.argmax(density))]
    near = np.abs(values - peak) <= bw
    return float(np.median(values[near]))


def _mad(values: np.ndarray) -> float:
    return float(1.4826 * np.median(np.abs(values - np.median(values))))


@dataclass
class Horizon:
    """What a set of frames agrees on: the road's vanishing point ``(u, v)`` (px, medians),
    the robust spread of the frames' own (``spread_u_px``, ``spread_v_px``), the most
    common lane width over camera height ``width_over_height`` (the difference of the ego
    lines' slopes, :func:`width_mode`), the horizon's tilt ``tilt`` (dv/du, None when the
    vanishing points do not move enough across the image to tell it) and the frames that
    count."""
    u: float
    v: float
    spread_u_px: float
    spread_v_px: float
    width_over_height: float | None
    tilt: float | None
    frames: list[int]


# the horizon's tilt is told only when the vanishing points spread over this share of the
# width (10th to 90th percentile): with the noise of a frame's row (the car pitches), a
# narrower spread leaves the roll to within degrees
TILT_SPREAD_SHARE = 0.15


def consensus(points: list[tuple[int, float, float, float | None]],
              image_size: tuple[int, int]) -> Horizon | None:
    """The :class:`Horizon` of per-frame ``(index, u, v, width_over_height)``: frames whose
    vanishing point lies within :data:`OUTLIER_SIGMAS` robust deviations of the median
    row and column count; None with fewer than 3."""
    w, h = image_size
    if len(points) < 3:
        return None
    idx = np.array([p[0] for p in points])
    us = np.array([p[1] for p in points], float)
    vs = np.array([p[2] for p in points], float)
    keep = _robust_keep(vs, 0.004 * h) & _robust_keep(us, 0.01 * w)
    if keep.sum() < 3:
        keep = _robust_keep(vs, 0.004 * h)
    if keep.sum() < 3:
        return None
    widths = np.array([p[3] if p[3] is not None else np.nan for p in points], float)
    has = keep & np.isfinite(widths)
    if has.sum() >= 3:
        # a lane bounded by a kerb one frame and by paint the next: the width's outliers
        # are other lines than the ego lane's (still parallel: their crossing counts)
        ok = np.zeros_like(keep)
        ok[has] = _robust_keep(widths[has], 0.02 * float(np.median(widths[has])))
        widths = widths[ok]
    else:
        widths = widths[has]
    tilt = None
    lo, hi = np.percentile(us[keep], [10, 90])
    if keep.sum() >= 8 and hi - lo >= TILT_SPREAD_SHARE * w:
        # Theil-Sen: the median of the pairwise slopes
        uu, vv = us[keep], vs[keep]
        i, j = np.triu_indices(len(uu), 1)
        du = uu[j] - uu[i]
        ok = np.abs(du) > 0.02 * w
        if ok.sum() >= 10:
            tilt = float(np.median((vv[j] - vv[i])[ok] / du[ok]))
    return Horizon(float(np.median(us[keep])), float(np.median(vs[keep])), _mad(us[keep]),
                   _mad(vs[keep]), width_mode(widths) if len(widths) else None, tilt,
                   [int(i) for i in idx[keep]])


def horizon_from(evidence: list[FrameEvidence], image_size: tuple[int, int]) -> Horizon | None:
    """The :func:`consensus` of the strong frames' segment evidence."""
    return consensus([(e.index, e.vp[0], e.vp[1], e.k_right - e.k_left)
                      for e in evidence if e.strong], image_size)


def camera_from_horizon(hz: Horizon, fx: float, fy: float, cx: float, cy: float,
                        lane_width_m: float) -> dict[str, float]:
    """The camera whose road vanishing point is the horizon's and whose ego lane,
    ``lane_width_m`` wide, has the measured slopes: roll from the tilt
    (``dv/du = -tan(roll)``, level when it is unknown), then pitch and yaw that put the
    vanishing point at ``(u, v)`` (for a level camera ``v = cy - fy tan(pitch)`` and
    ``u = cx - fx tan(yaw) / cos(pitch)``; with roll, solved by Newton steps), and the
    height ``w cos(pitch) / (k_r - k_l)`` (1.5 m when the slopes are missing)."""
    roll = -math.atan(hz.tilt) if hz.tilt is not None else 0.0
    pitch = math.atan((cy - hz.v) / fy)
    yaw = math.atan(-(hz.u - cx) * math.cos(pitch) / fx)
    cam = {"fx": float(fx), "fy": float(fy), "cx": float(cx), "cy": float(cy),
           "pitch": pitch, "yaw": yaw, "roll": roll, "height_m": 1.5}
    if roll != 0.0:
        for _ in range(8):
            err = np.array(vanishing_point_of(cam)) - (hz.u, hz.v)
            eps = 1e-6
            J = np.zeros((2, 2))
            for j, key in enumerate(("yaw", "pitch")):
                moved = dict(cam, **{key: cam[key] + eps})
                J[:, j] = (np.array(vanishing_point_of(moved)) - (hz.u, hz.v) - err) / eps
            step = np.linalg.solve(J, -err)
            cam["yaw"] += float(step[0])
            cam["pitch"] += float(step[1])
    if hz.width_over_height:
        cam["height_m"] = float(lane_width_m * math.cos(cam["pitch"]) / hz.width_over_height)
    return cam


def vanishing_point_of(camera: dict[str, float]) -> tuple[float, float]:
    """Image point (px) of the road's direction (straight ahead along the road) for a
    camera block."""
    from lanetorch.geometry.camera import ground_to_image_np

    p = ground_to_image_np(camera) @ np.array([0.0, 1.0, 0.0])
    return float(p[0] / p[2]), float(p[1] / p[2])
