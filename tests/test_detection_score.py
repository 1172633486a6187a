"""The detection stage's score (training.detection): lanes judged in the image as TuSimple
judges them, and fit frames of real labels also seen through a camera pitched up and
down."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from lanetorch.checkpoint import load_preset
from lanetorch.evaluation.tusimple import lane_angle_rad
from training.dataset import render_frames
from training.detection import DetectionScorer, image_tolerance_px
from training.features import feature_names
from training.fit import FitConfig, Fitter, candidate_thresholds


@pytest.fixture(scope="module")
def scene():
    ckpt = load_preset("highway")
    feats = dataclasses.replace(ckpt, thresholds=candidate_thresholds(
        ckpt.thresholds, FitConfig().candidate_bands))
    frames = render_frames("highway", 2, 4, feats, params={"left_lanes": 1,
                                                            "right_lanes": 1})
    return ckpt, frames, feature_names(feats.thresholds)


def _shift_near_rows(frames, share: float, k: float):
    """Copies of the frames as real labels (no road-plane truth) whose ego labels are
    moved outwards by ``k`` times TuSimple's tolerance for each lane (20 px per 1280 px
    over the cosine of the lane's slant) on the lowest ``share`` of their rows: wrong near
    the car, right further on."""
    out = []
    for f in frames:
        w = 1242.0
        lanes = []
        for side, pts in zip((-1, 1), f.ego, strict=True):
            pts = np.array(pts, np.float64)
            tol = image_tolerance_px(w) / np.cos(lane_angle_rad(pts[:, 0], pts[:, 1]))
            cut = np.quantile(pts[:, 1], 1 - share)
            pts[pts[:, 1] >= cut, 0] += side * k * tol
            lanes.append(pts)
        out.append(dataclasses.replace(f, ego=tuple(lanes), ego_bev=None))
    return out


def test_image_score_counts_label_rows_within_tusimple_tolerance(scene):
    ckpt, frames, names = scene
    th = ckpt.thresholds
    tol_px = image_tolerance_px(ckpt.image_size[0])
    assert tol_px == pytest.approx(20.0 * 1242 / 1280)

    def score(k, share=0.5):
        return DetectionScorer(ckpt, _shift_near_rows(frames, share, k), names,
                               tol_px=tol_px).scores(th)

    exact = score(0.0)
    assert np.all(exact > 0.95), exact
    # within the tolerance: still a hit; 1.5 tolerances off on the lower half of the
    # rows: those rows are misses, the rest hits
    assert np.all(score(0.5) > 0.95)
    near = score(1.5)
    assert np.all(np.abs(near - exact * 0.5) < 0.1), (near, exact)
    assert np.all(score(1.5, share=1.0) < 0.05)


def test_pitch_jitter_scores_each_frame_through_three_poses(scene):
    ckpt, frames, names = scene
    real = _shift_near_rows(frames, 0.5, 0.0)
    plain = DetectionScorer(ckpt, real, names, tol_px=20.0)
    jittered = DetectionScorer(ckpt, real, names, tol_px=20.0, pitch_jitter_rad=0.01)
    assert len(jittered.scored) == 3 * len(plain.scored)
    views = {tuple(np.round(f.H, 6).ravel()) for f in jittered.frames[:3]}
    assert len(views) == 3
    # the lanes are still found through a half-degree pitch error
    assert jittered.score(ckpt.thresholds) > 0.8


def test_fit_judges_real_labels_in_the_image_with_pitch_jitter(scene, monkeypatch):
    ckpt, frames, names = scene
    seen = {}

    class Spy(DetectionScorer):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            seen["tol_px"], seen["frames"] = self.tol_px, len(self.scored)

    import training.detection
    monkeypatch.setattr(training.detection, "DetectionScorer", Spy)
    cfg = FitConfig(steps=0, fit_geometry=False, coarse_step=0.0, polish_iterations=0,
                    tune_detection=True)
    Fitter(ckpt, _shift_near_rows(frames, 0.5, 0.0), cfg).run(progress=False)
    assert seen == {"tol_px": image_tolerance_px(ckpt.image_size[0]), "frames": 6}
    # synthetic frames (road truth, one pose): no jitter; "road" keeps the metric score
    Fitter(ckpt, frames, dataclasses.replace(cfg, detection_score="road")).run(
        progress=False)
    assert seen == {"tol_px": None, "frames": 2}
    with pytest.raises(ValueError, match="detection_score"):
        Fitter(ckpt, frames, dataclasses.replace(cfg, detection_score="pixels")).run(
            progress=False)


def test_area_score_is_the_ego_lane_area_f_measure(scene):
    # the ego lane's borders as real labels: the lanes the head finds on these frames give
    # nearly the labelled area; borders moved outwards on the near half of the rows (a
    # kerb beyond the paint) lose area there, and more the further they move
    ckpt, frames, names = scene
    th = ckpt.thresholds

    def score(k):
        return DetectionScorer(ckpt, _shift_near_rows(frames, 0.5, k), names,
                               area=True).scores(th)

    exact, off, far_off = score(0.0), score(3.0), score(10.0)
    assert np.all(exact > 0.95), exact
    assert np.all(off < exact) and np.all(far_off < off), (exact, off, far_off)


def test_ego_area_f_counts_rows_without_a_prediction_as_missed():
    from training.detection import ego_area_f

    lab = [np.array([[100.0, 200], [100, 299]]), np.array([[300.0, 200], [300, 299]])]
    assert ego_area_f(lab, lab) == pytest.approx(1.0)
    # predicted over the lower half of the rows only (and the 5 rows a prediction's end
    # reaches, as in eval): 55 of the 100 rows found, none false
    half = [np.array([[p[0, 0], 250.0], [p[1, 0], 299.0]]) for p in lab]
    assert ego_area_f(half, lab) == pytest.approx(2 * 55 / (100 + 55))
    # a lane one border too far: 100 px of 200 right, 100 px false
    wide = [lab[0], lab[1] + [100.0, 0.0]]
    assert ego_area_f(wide, lab) == pytest.approx(2 * 200 / (200 + 300))
