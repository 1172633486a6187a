"""Parameter recovery: from a start 3 degrees of pitch, 0.3 m of height and 30 % of every
threshold away from the truth, fitting finds the truth again, and detection on held-out
frames is better than at the start. Both scenarios, several seeds, straight, curved and
shadowed roads."""

from __future__ import annotations

import math

import pytest

from lanetorch.checkpoint import Thresholds
from synthetic_data import SCENARIOS
from training.recovery import run_case


@pytest.fixture(autouse=True)
def plain_highway(monkeypatch):
    """Recovery compares the fit with one true camera pose per scenario
    (``training.recovery.steady_scenario`` only removes the per-frame jitter). The highway
    scenario's default varied world mounts the camera differently in every sequence
    (pitch +-1 degree, roll +-0.5, height +-8 cm, recorded in each label), so there the
    scenario's pose is not the truth of the frames: these cases run on the plain world."""
    monkeypatch.setitem(SCENARIOS, "highway", SCENARIOS["highway"].replace(world="plain"))

PITCH = math.radians(3.0)
TRUTH = {"highway": {"gradient": (30.0, 110.0), "white_l": (170.0, 230.0)},
         "gem": {"white_l": (170.0, 240.0), "yellow_h": (20.0, 36.0)}}
# the assignment's bands (Sobel magnitude scaled per frame, HLS S on) around the truth's
# for highway; gem's own hand-set bands
OTHER_BANDS = {"highway": Thresholds(), "gem": None}

CASES = [
    # scenario, seed, pitch, height, threshold scale, conditions, scene params
    ("highway", 1, -PITCH, -0.3, 0.7, None, {"radius_m": 0.0}),
    ("highway", 2, PITCH, 0.3, 1.3, None, {"radius_m": 250.0}),
    ("highway", 3, PITCH, -0.3, 0.7, {"shadow": 0.7}, {"radius_m": -400.0}),
    ("gem", 1, PITCH, 0.3, 1.3, None, {"radius_m": 0.0}),
    ("gem", 2, -PITCH, -0.3, 0.7, None, {"radius_m": -100.0}),
    ("gem", 3, -PITCH, 0.3, 1.3, {"shadow": 0.7}, {"radius_m": 300.0}),
]


@pytest.mark.slow
@pytest.mark.parametrize("scenario,seed,pitch,height,scale,conditions,params", CASES,
                         ids=[f"{c[0]}-seed{c[1]}" for c in CASES])
def test_fit_recovers_truth(scenario, seed, pitch, height, scale, conditions, params):
    r = run_case(scenario, seed, TRUTH[scenario], pitch, height, scale, conditions, params,
                 n_fit=20, n_eval=10, steps=250, thresholds=OTHER_BANDS[scenario])
    assert r["start_ground_error_20m"] > 1.0  # the start really is off
    assert r["ground_error_10m"] < 0.05, r
    assert r["ground_error_20m"] < 0.1, r
    checked = 0
    for name, errors in r["band_error"].items():
        for err in errors:
            if err is not None:  # None: the frames do not determine this edge
                assert err < 0.05, (name, r["band_error"])
                checked += 1
    assert checked >= 2
    start, fitted = r["start_score"], r["fitted_score"]
    assert fitted.point_accuracy > start.point_accuracy + 0.2, (start, fitted)
    assert fitted.detected_rate >= start.detected_rate


@pytest.mark.slow
def test_fit_recovers_the_real_road_bands():
    """The marking-width filter and the relative lateral gradient of the real-road start
    are recovered like the assignment's bands."""
    from lanetorch.checkpoint import load_preset

    truth = {"gradient": (45.0, 200.0), "marking": (35.0, 180.0)}
    r = run_case("highway", 4, truth, PITCH, -0.3, 1.3, {"shadow": 0.5}, {"radius_m": 500.0},
                 n_fit=20, n_eval=10, steps=250,
                 thresholds=load_preset("highway-handset").thresholds)
    assert r["ground_error_20m"] < 0.1, r
    checked = [e for errors in r["band_error"].values() for e in errors if e is not None]
    assert len(checked) >= 2 and max(checked) < 0.05, r["band_error"]
