"""Snow: the snow checkpoints on synthetic snow with known lanes, and the real snow frame."""

from __future__ import annotations

import cv2
import pytest
from conftest import shared_path

from lanetorch.checkpoint import load_preset
from lanetorch.conditioning.snow_study import render, score_sequences, snow_checkpoint
from lanetorch.pipeline import LaneDetector


def _plain_highway():
    """The snow checkpoints were derived and fitted on synthetic snow of the plain highway
    world (before the varied world was the default); what these tests claim about them
    holds for that world. On the varied world they are to be refitted."""
    from synthetic_data import SCENARIOS
    return SCENARIOS["highway"].replace(world="plain")


@pytest.fixture(scope="module")
def snowy_drive():
    pytest.importorskip("synthetic_data")
    return [render(seed=5, n_frames=12, snow=1.0, scenario=_plain_highway())]


def test_shipped_snow_checkpoint_is_the_derived_one():
    shipped, highway = load_preset("snow"), load_preset("highway")
    derived = snow_checkpoint(highway, "paint")
    assert shipped.image_size == highway.image_size
    assert shipped.bev_size == highway.bev_size
    assert shipped.denoise == derived.denoise and shipped.denoise.kind == "median"
    assert shipped.morphology == derived.morphology
    th, want = shipped.thresholds, derived.thresholds
    assert th.white_l == want.white_l
    assert not th.color.enabled and not th.gradient.enabled  # S and gradient off


def test_snow_checkpoint_finds_painted_lines_the_highway_one_misses(snowy_drive):
    snow = score_sequences(load_preset("snow"), snowy_drive)
    highway = score_sequences(load_preset("highway"), snowy_drive)
    assert snow["frames"] == 12
    assert snow["correct_pct"] > highway["correct_pct"]


def test_wheel_track_mode_finds_the_lane_centre_on_synthetic_snow(snowy_drive):
    res = score_sequences(snow_checkpoint(load_preset("highway"), "ruts"), snowy_drive)
    assert res["detected_pct"] >= 50.0
    assert res["median_centre_error_px"] < 6.0
    assert res["median_offset_error_m"] < 0.1
    # its left/right are the wheel tracks, inside the paint: far from the painted lines
    assert res["median_error_px"] > 25.0


def test_real_snow_frame_has_no_paint_to_find():
    bgr = cv2.imread(str(shared_path("mp1", "frames", "test_snow.png")))
    assert bgr.shape[:2] == (374, 1242)  # one row less than the 1242x375 presets
    road = cv2.cvtColor(bgr[260:, 300:950], cv2.COLOR_BGR2HLS)
    # no colour left on the road: the assignment's S band (>= 100) keeps < 0.1 % of it
    assert (road[..., 2] >= 100).mean() < 0.001
    det = LaneDetector(load_preset("snow"), resize=True, quiet=True)
    record = det.process([bgr])[0].record
    assert record["detected"] is False  # no lanes made up from ruts or snow banks


def test_snow_fitted_beats_hand_set_snow_on_held_out_synthetic_snow():
    """The checkpoint fitted on synthetic snow finds the painted lines of a drive it has
    not seen far more often than the hand-set one (measured 59 % vs 5 % of label points)."""
    from training.evaluate import score_detection, synthetic_frames

    scores = {name: score_detection(load_preset(name),
                                    synthetic_frames(_plain_highway(), 12, 99, "snow:1.0"),
                                    sequence=True).point_accuracy
              for name in ("snow", "snow-fitted")}
    assert scores["snow-fitted"] > scores["snow"] + 0.2, scores
