"""KITTI road ego-lane labels and the area scores of `lanetorch eval --format kitti-road`."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import shared_path

from lanetorch.cli import main
from lanetorch.evaluation import kitti_road
from lanetorch.io.labels import kitti_area_masks, read_labels


@pytest.fixture(scope="module")
def frames():
    return read_labels(shared_path("kitti_road"), "kitti-road")


def test_every_frame_has_its_two_borders_on_the_mask_edge(frames):
    assert len(frames) == 48
    for f in frames:
        left, right = (f.lanes[i] for i in (f.ego_left, f.ego_right))
        ego, _ = kitti_area_masks(f.area_mask)
        y = int(left[0, 1])
        inside = np.flatnonzero(ego[y])
        assert abs(left[0, 0] - (inside.min() - 0.5)) < 1e-6 or left[0, 1] != y
        assert np.all(np.interp(left[:, 1], right[::-1, 1], right[::-1, 0]) > left[:, 0])
        assert f.image_path.name == f.area_mask.name.replace("_lane_", "_")


def _record_from_labels(f, shift_px: float = 0.0) -> dict:
    lanes = [f.lanes[f.ego_left], f.lanes[f.ego_right]]
    return {"source": str(f.image_path), "detected": True,
            **{side: {"points": (p + [shift_px, 0]).tolist()}
               for side, p in zip(("left", "right"), lanes, strict=True)}}


def test_the_labels_own_borders_score_near_one_and_a_shift_less(frames):
    f = frames[7]
    ego, valid = kitti_area_masks(f.area_mask)
    exact = kitti_road.score_frame(_record_from_labels(f), ego, valid)
    assert exact.image.f_measure > 0.97 and exact.bev.f_measure > 0.95
    shifted = kitti_road.score_frame(_record_from_labels(f, 60.0), ego, valid)
    assert shifted.image.f_measure < exact.image.f_measure - 0.1
    empty = kitti_road.score_frame({"left": None, "right": None}, ego, valid)
    assert empty.image.tp == 0 and empty.image.fn == int((ego & valid).sum())


def test_bev_grid_is_the_benchmarks(frames):
    H, size = kitti_road.bev_homography((1242, 375))
    assert size == (400, 800)
    # a road point 10 m ahead, on the centre line, lands on its cell
    from lanetorch.geometry.camera import apply_homography, ground_to_image_np
    G = ground_to_image_np(kitti_road.KITTI_CAMERA)
    p = G @ np.array([0.0, 10.0, 1.0])
    import torch
    uv = apply_homography(torch.as_tensor(H), torch.tensor([[p[0] / p[2], p[1] / p[2]]],
                                                           dtype=torch.float64))[0]
    assert uv[0].item() == pytest.approx(200.0, abs=0.01)
    assert uv[1].item() == pytest.approx(800 - (10.0 - 6.0) / 0.05, abs=0.01)


def test_eval_cli_reports_the_area_scores(tmp_path, frames, capsys):
    pred = tmp_path / "lanes.jsonl"
    recs = [dict(_record_from_labels(f), frame=i) for i, f in enumerate(frames[:10])]
    pred.write_text("".join(json.dumps(r) + "\n" for r in recs))
    assert main(["eval", "--pred", str(pred), "--labels", str(shared_path("kitti_road")),
                 "--format", "kitti-road", "--only-predicted", "--out", str(tmp_path / "e"),
                 "--worst", "0"]) == 0
    out = capsys.readouterr().out
    assert "KITTI road ego-lane area (10 of 10 frames with lanes)" in out
    summary = json.loads((tmp_path / "e" / "eval_summary.json").read_text())
    assert summary["kitti_road"]["image"]["f"] > 0.97
