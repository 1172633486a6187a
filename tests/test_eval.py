"""`lanetorch eval`: pairing predictions with labels, outputs, real CULane / TuSimple labels."""

from __future__ import annotations

import csv
import json

import cv2
import numpy as np
import pytest
from conftest import shared_path

from lanetorch.cli import main
from lanetorch.errors import InputError
from lanetorch.evaluation.evaluate import evaluate, pair_records, read_predictions
from lanetorch.io.labels import read_labels


def _write_synthetic(root, n=3):
    """n 400x300 frames with ego lanes x = 120 and 280 (vertical) and one other lane."""
    root.mkdir(parents=True, exist_ok=True)
    lines = []
    ys = np.arange(299, 100, -10.0)
    for i in range(n):
        cv2.imwrite(str(root / f"f{i}.png"), np.full((300, 400, 3), 60, np.uint8))
        lanes = [{"id": 0, "role": "ego_left", "points_px": [[120.0, y] for y in ys]},
                 {"id": 1, "role": "ego_right", "points_px": [[280.0, y] for y in ys]},
                 {"id": 2, "role": "other", "points_px": [[20.0, y] for y in ys]}]
        lines.append(json.dumps({"image": f"f{i}.png", "lanes": lanes}))
    (root / "labels.jsonl").write_text("\n".join(lines) + "\n")
    return ys


def _record(i, source, left_x, right_x, ys):
    def lane(x):
        return None if x is None else {"bev_coeffs": [0, 0, 0],
                                       "points": [[float(x), float(y)] for y in ys]}
    return {"frame": i, "source": source, "detected": True, "left": lane(left_x),
            "right": lane(right_x), "curvature_m": 1000.0, "offset_m": 0.0}


def test_eval_cli_writes_csv_summary_and_picture(tmp_path, capsys):
    ys = _write_synthetic(tmp_path / "data")
    # at 400 px wide: TuSimple threshold 20 * 400 / 1280 = 6.25 px, CULane width 7 px
    preds = [_record(0, "/elsewhere/f0.png", 120, 280, ys),   # perfect
             _record(1, "/elsewhere/f1.png", 122, None, ys),  # right lane missing
             _record(2, "/elsewhere/f2.png", 150, 280, ys)]   # left 30 px off
    pred = tmp_path / "det" / "lanes.jsonl"
    pred.parent.mkdir()
    pred.write_text("".join(json.dumps(r) + "\n" for r in preds))
    out = tmp_path / "ev"
    assert main(["eval", "--pred", str(pred), "--labels", str(tmp_path / "data"),
                 "--format", "synthetic", "--out", str(out), "--worst", "2"]) == 0
    summary = json.loads((out / "eval_summary.json").read_text())
    rows = list(csv.DictReader((out / "eval_frames.csv").open()))
    assert [r["frame"] for r in rows] == ["0", "1", "2"]
    ego = [float(r["tusimple_acc_ego"]) for r in rows]
    assert ego == [1.0, 0.5, 0.5]
    assert summary["tusimple"]["ego"]["accuracy"] == pytest.approx(2 / 3, abs=1e-4)
    # CULane, ego: TP 2 + 1 + 1, FP 0 + 0 + 1, FN 0 + 1 + 1
    cu = summary["culane"]["ego"]
    assert (cu["tp"], cu["fp"], cu["fn"]) == (4, 1, 2)
    # all lanes add the "other" lane as one FN per frame
    assert summary["culane"]["all"]["fn"] == 5
    assert summary["ego_x_error_px"]["mean"] == pytest.approx((0 + 2 + 15) / 3, abs=1e-3)
    pic = cv2.imread(str(out / "eval_worst.png"))
    assert pic is not None and pic.shape[1] == 1280
    assert "ego" in capsys.readouterr().out
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temp files left


def test_pairing_by_frame_name_never_by_order(tmp_path):
    ys = _write_synthetic(tmp_path)
    frames = read_labels(tmp_path, "synthetic")
    recs = [_record(i, f"run/f{i}.jpg", 120, 280, ys) for i in (2, 0)]
    paired = pair_records(recs, frames)
    assert [None if r is None else r["frame"] for r in paired] == [0, None, 2]
    # records that name no frame are refused even when the counts agree
    unnamed = [_record(i, None, 120, 280, ys) for i in range(3)]
    with pytest.raises(InputError, match="cannot be paired"):
        pair_records(unnamed, frames, "p.jsonl")
    others = [_record(i, f"other/g{i}.png", 120, 280, ys) for i in range(3)]
    with pytest.raises(InputError, match="names any labelled frame"):
        pair_records(others, frames, "p.jsonl")


def test_bad_prediction_file_names_line(tmp_path):
    p = tmp_path / "lanes.jsonl"
    p.write_text('{"frame": 0, "left": null, "right": null}\n{"frame": 1, "left": {"x": 1}}\n')
    with pytest.raises(InputError, match=r"lanes\.jsonl: line 2: 'left' needs 'points'"):
        read_predictions(p)
    assert main(["eval", "--pred", str(p), "--labels", str(tmp_path), "--format",
                 "culane"]) == 2


def _label_predictions(frames, shift_px=0.0):
    """Records that predict each frame's labelled ego lanes, right lane shifted."""
    recs = []
    def lane(fr, idx, dx):
        return None if idx is None else {"points": (fr.lanes[idx] + [dx, 0]).tolist()}
    for i, fr in enumerate(frames):
        recs.append({"frame": i, "source": str(fr.image_path),
                     "left": lane(fr, fr.ego_left, 0.0),
                     "right": lane(fr, fr.ego_right, shift_px)})
    return recs


@pytest.mark.parametrize("fmt,parts", [("culane", ("culane", "06030819_0755")),
                                       ("tusimple-masks", ("tusimple_lanenet",))])
def test_labels_as_predictions_score_perfect_on_ego_lanes(fmt, parts):
    frames = read_labels(shared_path(*parts), fmt)
    s = evaluate(_label_predictions(frames), frames).summary
    assert s["tusimple"]["ego"]["accuracy"] == 1.0
    assert s["culane"]["ego"]["f1"] == 1.0
    assert s["ego_x_error_px"]["mean"] == 0.0
    # two of the (usually four) labelled lanes: all-lane recall is about half, precision 1
    assert s["culane"]["all"]["precision"] == 1.0 and s["culane"]["all"]["recall"] < 0.7
    # the right lane moved by 1.5 lane widths: it misses, the left one still scores
    w = frames[0].image_size[0]
    s = evaluate(_label_predictions(frames, 1.5 * 30 * w / 1640), frames).summary
    assert s["culane"]["ego"]["precision"] == pytest.approx(0.5, abs=0.02)
    assert 0.45 < s["tusimple"]["ego"]["accuracy"] < 0.8


def test_pred_size_rescales_points_from_a_resized_run(tmp_path):
    ys = _write_synthetic(tmp_path / "data")
    # detect ran on copies resized to 200x150: points at half the labelled 400x300 size
    half = [_record(i, f"f{i}.png", 60, 140, ys / 2) for i in range(3)]
    pred = tmp_path / "lanes.jsonl"
    pred.write_text("".join(json.dumps(r) + "\n" for r in half))
    out = tmp_path / "ev"
    args = ["eval", "--pred", str(pred), "--labels", str(tmp_path / "data"), "--format",
            "synthetic", "--out", str(out), "--worst", "0"]
    assert main(args) == 0
    assert json.loads((out / "eval_summary.json").read_text())["culane"]["ego"]["tp"] == 0
    assert main(args + ["--pred-size", "200x150"]) == 0
    summary = json.loads((out / "eval_summary.json").read_text())
    assert summary["culane"]["ego"]["f1"] == 1.0
    assert summary["tusimple"]["ego"]["accuracy"] == 1.0
    assert main(args + ["--pred-size", "200"]) == 2


def test_only_predicted_scores_the_subset_that_was_detected(tmp_path):
    ys = _write_synthetic(tmp_path / "data")
    pred = tmp_path / "lanes.jsonl"
    pred.write_text(json.dumps(_record(0, "f1.png", 120, 280, ys)) + "\n")
    out = tmp_path / "ev"
    args = ["eval", "--pred", str(pred), "--labels", str(tmp_path / "data"), "--format",
            "synthetic", "--out", str(out), "--worst", "0"]
    assert main(args) == 0
    s = json.loads((out / "eval_summary.json").read_text())
    assert s["frames"] == 3 and s["culane"]["ego"]["fn"] == 4  # two frames without records
    assert main(args + ["--only-predicted"]) == 0
    s = json.loads((out / "eval_summary.json").read_text())
    assert s["frames"] == 1 and s["culane"]["ego"]["f1"] == 1.0
