"""Fitting which bands are on: from a start whose only band cannot see white paint, the fit
switches on a band that does, and the bird's-eye range follows the camera."""

from __future__ import annotations

import copy
import dataclasses

import pytest

from lanetorch.checkpoint import Band, load_preset
from lanetorch.geometry.camera import bev_range_m
from training.dataset import render_frames
from training.fit import FitConfig, Fitter, candidate_thresholds


@pytest.fixture(scope="module")
def start():
    ckpt = copy.deepcopy(load_preset("highway-handset"))
    t = ckpt.thresholds
    # yellow only (HLS S): blind to white lines, which most of these frames have
    t.gradient.enabled = t.marking.enabled = t.edge.enabled = False
    t.color = Band(150.0, 255.0, True)
    return ckpt


def test_selection_switches_on_a_band_for_white_paint(start):
    cfg = FitConfig(steps=0, select_bands=True, polish_iterations=0, seed=3)
    feats = dataclasses.replace(start, thresholds=candidate_thresholds(
        start.thresholds, cfg.candidate_bands))
    frames = render_frames("highway", 6, 5, feats, params={"left_lanes": 1,
                                                            "right_lanes": 1})
    fitter = Fitter(start, frames, cfg)
    samples = fitter._pixel_samples()
    before = fitter._hard_loss(samples)
    steps = fitter.select_bands()
    after = fitter._hard_loss(samples)
    assert steps and after < before - 0.2, (before, after, steps)
    on = set(fitter.active_bands())
    assert on & {"white_l", "marking", "gradient"}, steps
    ckpt = fitter.checkpoint()
    for name in ("gradient", "color", "white_l", "yellow_h", "marking"):
        assert getattr(ckpt.thresholds, name).enabled == (name in on)


def test_frames_without_the_candidate_planes_are_refused(start):
    frames = render_frames("highway", 1, 5, start)
    with pytest.raises(ValueError, match="candidate_thresholds"):
        Fitter(start, frames, FitConfig(steps=0, select_bands=True))


def test_camera_range_starts_at_the_bottom_row():
    cam = dict(load_preset("highway").camera)
    z_near, z_far = bev_range_m(cam, (1242, 375))
    # the bottom row of a level KITTI camera 1.66 m up sees the road ~5.9 m ahead
    assert 5.5 < z_near < 6.2 and 25.0 < z_far < 35.0
    hooded, _ = bev_range_m(cam, (1242, 375), hood_rows_px=40)
    assert hooded > z_near + 0.5
    with pytest.raises(ValueError, match="does not see the road"):
        bev_range_m(dict(cam, pitch=-0.6), (1242, 375))
