"""The focal length from the period of dashed lane lines.

Straight lane lines do not tell the focal length: a line ``X`` metres to the side is the
image line ``u - u0 = X cos(p) / h (v - v0)`` through the vanishing point, whatever the
focal length, so the lane width fixes the height and the vanishing point the horizon,
and a wrong focal length only stretches the road along its length. So does everything
that moves along the road in a video: the speed is not known either. What fixes it is a
length along the road: the period of the dashes of a broken lane line, which road
authorities set (:data:`DASH_PERIODS_M`). With the camera's horizon and height right and
its focal length ``f0`` wrong, every distance along the road comes out ``f0 / f`` times the
true one, so

    f = f0 * P_standard / P_measured.

``P_measured``: along each confident straight lane, the contrast of the paint against the
road beside it is sampled every 5 cm of road (in the metres of the current camera) out to
where the road still has :data:`ROWS_PER_M` image rows per metre; broken lines (paint over
10-75 % of the length) add their mean-free profile's autocorrelation to one sum over all
frames; the period is its first peak between :data:`MIN_PERIOD_M` and 80 % of the span that
is nearly as high as the highest (its multiples correlate as well).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import cv2
import numpy as np

from lanetorch.checkpoint import Checkpoint
from lanetorch.geometry.camera import bev_range_m, ground_to_image_np
from training.road_calibration.detections import Detection, curve_polylines

# broken-line periods (dash + gap) of some road authorities, metres; the default is the US
# one (MUTCD: 10 ft dashes, 30 ft gaps)
DASH_PERIODS_M = {"us": 12.19, "de-motorway": 18.0, "de-urban": 9.0, "uk-motorway": 11.0,
                  "cn-expressway": 15.0}
DEFAULT_DASH_PERIOD_M = DASH_PERIODS_M["us"]
STEP_M = 0.05
ROWS_PER_M = 0.75
MIN_PERIOD_M = 4.0
MAX_PERIOD_SHARE = 0.8
PAINT_HALF_M = 0.08      # the paint is sampled across this half width (the brightest)
SIDE_M = (0.35, 0.6)     # and the road beside it this far either side (the mean)
MIN_CONTRAST = 12.0      # grey levels: the 90th percentile of a lane's paint contrast
MIN_PEAK = 0.2           # normalised autocorrelation of the period's peak
HARMONIC_SHARE = 0.8     # a multiple of the period correlates about as well as the period


@dataclass
class DashPeriod:
    """The broken lines' period in the current camera's metres (None: no broken lines
    found), the autocorrelation's peak value, how many lane profiles and frames gave it,
    and the summed autocorrelation (lags in m) for the report."""
    period_m: float | None
    peak: float
    lanes: int
    frames: int
    lags_m: np.ndarray
    autocorrelation: np.ndarray


def _far_limit_m(camera: dict, z_near: float) -> float:
    """Distance (m) at which one metre of road spans :data:`ROWS_PER_M` image rows."""
    G = ground_to_image_np(camera)

    def row(z):
        p = G @ np.array([0.0, z, 1.0])
        return p[1] / p[2]

    z = z_near + 1.0
    while z < 300.0 and abs(row(z) - row(z + 1.0)) >= ROWS_PER_M:
        z += 0.5
    return z


def _sample(grey: np.ndarray, G: np.ndarray, x: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Grey levels (bilinear) at road points ``(x, z)`` (m) through ``G``; NaN outside."""
    p = np.c_[x, z, np.ones_like(x)] @ G.T
    u = (p[:, 0] / p[:, 2]).astype(np.float32)
    v = (p[:, 1] / p[:, 2]).astype(np.float32)
    out = cv2.remap(grey, u[None], v[None], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                    borderValue=-1.0)[0]
    h, w = grey.shape
    out[(u < 0) | (u > w - 1) | (v < 0) | (v > h - 1)] = np.nan
    return out


def with_horizon(camera: dict, v_px: float) -> dict:
    """``camera`` pitched so that the road's vanishing point is on row ``v_px``."""
    return dict(camera, pitch=math.atan((camera["cy"] - v_px) / camera["fy"]))


def lane_profiles(camera: dict, image_size, frames: list[np.ndarray], dets: list[Detection],
                  ckpt: Checkpoint, hood_rows_px: int = 0,
                  horizons: dict[int, float] | None = None) -> tuple[np.ndarray, list]:
    """Paint contrast along each lane of the straight confident detections: the distances
    (n,) m and a list of (frame index, (n,) contrast) with NaN where unseen. ``horizons``
    (frame index -> row) are the frames' own vanishing point rows: the car pitches over
    bumps by a few tenths of a degree, which moves the far road by metres."""
    z_near, _ = bev_range_m(camera, image_size, hood_rows_px)
    z_far = _far_limit_m(camera, z_near)
    z = np.arange(z_near, z_far, STEP_M)
    out = []
    for d in dets:
        if not d.straight:
            continue
        cam = camera if not horizons or d.index not in horizons else \
            with_horizon(camera, horizons[d.index])
        G = ground_to_image_np(cam)
        Ginv = np.linalg.inv(G)
        grey = cv2.cvtColor(frames[d.index], cv2.COLOR_BGR2GRAY).astype(np.float32)
        for pts in curve_polylines(d, ckpt):
            g = np.c_[pts, np.ones(len(pts))] @ Ginv.T
            xz = g[:, :2] / g[:, 2:3]
            ok = np.isfinite(xz).all(1) & (xz[:, 1] > 0)
            if ok.sum() < 5:
                continue
            coeffs = np.polyfit(xz[ok, 1], xz[ok, 0], 2)
            x = np.polyval(coeffs, z)
            with warnings.catch_warnings():
                # rows out of the frame are NaN in every sample: NaN is the answer there
                warnings.simplefilter("ignore", RuntimeWarning)
                paint = np.nanmax([_sample(grey, G, x + dx, z) for dx in
                                   np.linspace(-PAINT_HALF_M, PAINT_HALF_M, 5)], axis=0)
                sides = [np.nanmean([_sample(grey, G, x + s * dx, z) for dx in
                                     np.linspace(*SIDE_M, 3)], axis=0) for s in (-1, 1)]
            out.append((d.index, paint - np.fmax(sides[0], sides[1])))
    return z, out


def _broken(c: np.ndarray) -> bool:
    seen = c[np.isfinite(c)]
    if len(seen) < 100:
        return False
    top = np.percentile(seen, 90)
    if top < MIN_CONTRAST:
        return False
    on = np.mean(seen > 0.5 * top)
    return 0.1 <= on <= 0.75


def dash_period(z: np.ndarray, profiles: list, frames: set[int] | None = None) -> DashPeriod:
    """The period of the broken lines among ``profiles`` (of the frames in ``frames``, all
    when None); see the module docstring."""
    n = len(z)
    max_lag = int(MAX_PERIOD_SHARE * n)
    lags = np.arange(max_lag) * STEP_M
    num = np.zeros(max_lag)
    den = np.zeros(max_lag)
    used_lanes, used_frames = 0, set()
    for index, c in profiles:
        if frames is not None and index not in frames or not _broken(c):
            continue
        ok = np.isfinite(c)
        s = np.where(ok, c - np.nanmean(c), 0.0)
        s /= max(float(np.sqrt(np.mean(s[ok] ** 2))), 1e-6)
        m = ok.astype(np.float64)
        # sums of s(z) s(z + L) and of the pairs seen, for every lag at once
        size = 1 << int(math.ceil(math.log2(2 * n)))
        fs, fm = np.fft.rfft(s, size), np.fft.rfft(m, size)
        num += np.fft.irfft(fs * np.conj(fs), size)[:max_lag]
        den += np.fft.irfft(fm * np.conj(fm), size)[:max_lag]
        used_lanes += 1
        used_frames.add(index)
    r = np.where(den > 50, num / np.maximum(den, 1e-9), 0.0)
    lo = int(MIN_PERIOD_M / STEP_M)
    if used_lanes == 0 or max_lag <= lo + 2:
        return DashPeriod(None, 0.0, used_lanes, len(used_frames), lags, r)
    seg = r[lo:max_lag - 1]
    peaks = [i for i in range(1, len(seg) - 1) if seg[i] >= seg[i - 1] and seg[i] >= seg[i + 1]]
    if not peaks:
        return DashPeriod(None, 0.0, used_lanes, len(used_frames), lags, r)
    # a periodic profile correlates at every multiple of its period: the period is the
    # first peak nearly as high as the highest
    top = max(seg[j] for j in peaks)
    if top < MIN_PEAK:
        return DashPeriod(None, float(top), used_lanes, len(used_frames), lags, r)
    i = min(j for j in peaks if seg[j] >= HARMONIC_SHARE * top)
    a, b, c = seg[i - 1], seg[i], seg[i + 1]
    shift = 0.5 * (a - c) / (a - 2 * b + c) if (a - 2 * b + c) < 0 else 0.0
    period = (lo + i + shift) * STEP_M
    peak = float(seg[i])
    if peak < MIN_PEAK:
        return DashPeriod(None, peak, used_lanes, len(used_frames), lags, r)
    return DashPeriod(float(period), peak, used_lanes, len(used_frames), lags, r)


def refocus(camera: dict, fx: float) -> dict:
    """``camera`` with focal length ``fx`` (and ``fy`` scaled alike) and the same horizon
    row, vanishing point column and lane slopes: pitch and yaw move so that the road's
    vanishing point stays where it was, the height by ``cos(pitch)``."""
    s = fx / camera["fx"]
    fy = camera["fy"] * s
    v0 = camera["cy"] - camera["fy"] * math.tan(camera["pitch"])
    u0 = camera["cx"] - camera["fx"] * math.tan(camera["yaw"]) / math.cos(camera["pitch"])
    pitch = math.atan((camera["cy"] - v0) / fy)
    yaw = math.atan(-(u0 - camera["cx"]) * math.cos(pitch) / fx)
    height = camera["height_m"] * math.cos(pitch) / math.cos(camera["pitch"])
    return dict(camera, fx=float(fx), fy=float(fy), pitch=pitch, yaw=yaw, height_m=height)
