"""Parameter recovery: render frames with known truth, perturb the start, fit, measure.

Used by the recovery tests and the fitting benchmark. Thresholds have no unique "true"
value for rendered pixels, so threshold recovery uses a teacher: the lane mask the
pipeline itself produces in hard mode at known thresholds; the fit must find those
thresholds again from a start 30 % off. Geometry is recovered from the labelled
polylines against the scene's exact camera.
"""

from __future__ import annotations

import copy
import dataclasses

import torch

from lanetorch.checkpoint import Band, Checkpoint, from_camera
from lanetorch.geometry.camera import apply_homography
from lanetorch.threshold.lane_binary import LaneBinary
from training.dataset import render_frames
from training.evaluate import score_detection, synthetic_frames
from training.fit import BAND_RANGES, FitConfig, fit


def steady_scenario(name: str):
    """The scenario without pitch/roll jitter, so the true pose is one number."""
    from synthetic_data import SCENARIOS

    s = SCENARIOS[name]
    return dataclasses.replace(s, camera=dataclasses.replace(
        s.camera, pitch_jitter_rad=0.0, roll_jitter_rad=0.0))


def truth_checkpoint(scenario, base: Checkpoint, thresholds: dict[str, tuple]) -> Checkpoint:
    """``base`` with the scenario's exact camera and the given band edges."""
    c = scenario.camera
    camera = {"fx": c.fx, "fy": c.fy, "cx": c.cx, "cy": c.cy, "pitch": c.pitch_rad, "yaw": 0.0,
              "roll": 0.0, "height_m": c.height_m}
    th = copy.deepcopy(base.thresholds)
    for name, (lo, hi) in thresholds.items():
        setattr(th, name, Band(lo, hi, True))
    b = scenario.bev
    return from_camera(f"{base.name}-truth", base.image_size, b.bev_size, b.metres_per_pixel,
                       b.z_near_m, camera, thresholds=th, roi=base.roi, line_fit=base.line_fit)


def perturbed(truth: Checkpoint, pitch_rad: float, height_m: float,
              threshold_scale: float) -> Checkpoint:
    """The truth moved by ``pitch_rad`` and ``height_m``, every band edge scaled."""
    camera = dict(truth.camera)
    z_near = camera.pop("z_near_m")
    camera["pitch"] += pitch_rad
    camera["height_m"] += height_m
    th = copy.deepcopy(truth.thresholds)
    for name, top in BAND_RANGES.items():
        band = getattr(th, name)
        if band.enabled:
            setattr(th, name, Band(min(band.low * threshold_scale, top - 1),
                                   min(band.high * threshold_scale, top), True))
    return from_camera(f"{truth.name}-perturbed", truth.image_size, truth.bev_size,
                       truth.metres_per_pixel, z_near, camera, thresholds=th, roi=truth.roi,
                       line_fit=truth.line_fit)


def ground_error_m(ckpt: Checkpoint, truth: Checkpoint, distance_m: float,
                   lateral_m=(-2.0, 0.0, 2.0)) -> float:
    """Largest distance (m) between where ``ckpt`` and ``truth`` put the image points of
    road points ``distance_m`` ahead."""
    mx, my = truth.metres_per_pixel
    wb, hb = truth.bev_size
    z_near = truth.camera["z_near_m"]
    bev = torch.tensor([[x / mx + wb / 2, hb - (distance_m - z_near) / my] for x in lateral_m],
                       dtype=torch.float64)
    img = apply_homography(torch.linalg.inv(torch.tensor(truth.image_to_bev)), bev)
    a = apply_homography(torch.tensor(ckpt.image_to_bev), img)
    return float(((a - bev) * torch.tensor([mx, my], dtype=torch.float64)).norm(dim=1).max())


def teach(frames, truth: Checkpoint) -> None:
    """Replace each frame's lane mask by the truth's own hard-mode binary (in place)."""
    from training.features import feature_names, soft_binary

    names = feature_names(truth.thresholds)
    bounds = {n: torch.tensor([getattr(truth.thresholds, n).low, getattr(truth.thresholds, n).high])
              for n in BAND_RANGES if getattr(truth.thresholds, n).enabled}
    roi = LaneBinary(truth).roi[0, 0].bool().numpy()
    for f in frames:
        binary = soft_binary(f.features, names, truth.thresholds, bounds, 1.0, mode="hard")
        lane = (binary > 0.5).numpy() & roi
        f.lane = torch.from_numpy(lane)
        # the teacher's mask is exact: every pixel in the region of interest counts
        f.care = torch.from_numpy(roi)


def determined_edges(frames, truth: Checkpoint, min_pixels: int = 500,
                     window: float = 0.05) -> dict[str, list[bool]]:
    """Which band edges the frames can pin down: an edge is determined when at least
    ``min_pixels`` pixels of the region of interest lie within ``window`` (share of the
    band's range) on each side of it. Elsewhere the loss is flat: any value in the empty
    stretch gives the same mask (blends of yellow and grey keep the hue of yellow, and a
    band edge at 255 is equivalent to any edge above the brightest pixel)."""
    from training.features import feature_names

    names = feature_names(truth.thresholds)
    out = {}
    for n, top in BAND_RANGES.items():
        band = getattr(truth.thresholds, n)
        if not band.enabled:
            continue
        values = torch.cat([f.features[names.index(n)][f.care].float() for f in frames])
        edges = []
        for edge in (band.low, band.high):
            below = int(((values >= edge - window * top) & (values < edge)).sum())
            above = int(((values > edge) & (values <= edge + window * top)).sum())
            edges.append(min(below, above) >= min_pixels)
        out[n] = edges
    return out


def run_case(scenario_name: str, seed: int, truth_bands: dict[str, tuple], pitch_rad: float,
             height_m: float, threshold_scale: float, conditions=None, params=None,
             n_fit: int = 24, n_eval: int = 12, steps: int = 300, thresholds=None,
             **config) -> dict:
    """One recovery case; returns the errors and the detection scores before and after.

    ``thresholds``: the truth's other threshold settings (the bands not in
    ``truth_bands``, the gradient's mode and scale); default the scenario's hand-set
    start's."""
    from lanetorch.checkpoint import load_preset

    scenario = steady_scenario(scenario_name)
    base = load_preset(f"{scenario_name}-handset")
    if thresholds is not None:
        base = dataclasses.replace(base, thresholds=copy.deepcopy(thresholds))
    truth = truth_checkpoint(scenario, base, truth_bands)
    start = perturbed(truth, pitch_rad, height_m, threshold_scale)
    frames = render_frames(scenario, n_fit, seed, start, conditions, params)
    teach(frames, truth)
    result = fit(start, frames, FitConfig(steps=steps, seed=seed, **config), progress=False)
    got = result.checkpoint
    determined = determined_edges(frames, truth)
    band_error = {}
    for n, (lo, hi) in truth_bands.items():
        fitted = getattr(got.thresholds, n)
        errs = [abs(fitted.low - lo) / BAND_RANGES[n], abs(fitted.high - hi) / BAND_RANGES[n]]
        band_error[n] = [e if ok else None for e, ok in zip(errs, determined[n], strict=True)]

    def held_out():
        return synthetic_frames(scenario, n_eval, seed + 1000, conditions, params)

    return {"ground_error_10m": ground_error_m(got, truth, 10.0),
            "ground_error_20m": ground_error_m(got, truth, 20.0),
            "start_ground_error_20m": ground_error_m(start, truth, 20.0),
            "band_error": band_error, "seconds": result.seconds,
            "start_score": score_detection(start, held_out()),
            "fitted_score": score_detection(got, held_out()),
            "fitted": got, "truth": truth}
