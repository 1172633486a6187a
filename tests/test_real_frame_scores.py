"""The shipped presets on the real frames in ../shared/data, scored as a user would score
them (``lanetorch detect`` then ``lanetorch eval``): a change that loses real roads fails
here, whatever it does on synthetic frames.

The floors are issue 12's targets where the preset meets them (``highway`` on KITTI road,
``culane`` on frames 30-59) and a little under today's figure where it does not yet (the
TuSimple recipe), so that a regression shows; the figures themselves come from
``benchmarks/bench_eval.py`` (docs/evaluation.md).
"""

from __future__ import annotations

import json

from conftest import REPO, shared_path

from lanetorch.cli import main


def _detect_and_eval(tmp_path, preset: str, images, labels, fmt: str) -> dict:
    out = tmp_path / preset
    assert main(["detect", "--preset", preset, "--out", str(out), str(images)]) == 0
    assert main(["eval", "--pred", str(out / "lanes.jsonl"), "--labels", str(labels),
                 "--format", fmt, "--only-predicted", "--out", str(out / "eval")]) == 0
    return json.loads((out / "eval" / "eval_summary.json").read_text())


def test_highway_fitted_on_synthetic_frames_finds_the_ego_lane_on_kitti(tmp_path):
    """Issue 12's target for the synthetic-only preset: ego-lane area pixel F >= 0.80 with
    lanes in >= 90 % of the 48 KITTI road frames (0.901, 48 of 48 today; 0.880 before the
    head searched lane changes in the view sheared for the car's heading, 0.865, 47 of 48,
    before its fit took the road borders)."""
    root = shared_path("kitti_road")
    s = _detect_and_eval(tmp_path, "highway", root / "training" / "image_2", root,
                         "kitti-road")["kitti_road"]
    assert s["frames"] == 48
    assert s["frames_with_lanes"] >= 0.9 * 48, s
    assert s["image"]["f"] >= 0.80, s["image"]


def test_kitti_fitted_on_kitti_keeps_its_in_sample_score(tmp_path):
    """The ``kitti`` preset was fitted on these 48 frames: F 0.906 and lanes in all of
    them today (0.880 when it was fitted from an older ``highway``); below 0.89 its fit or
    the head has regressed."""
    root = shared_path("kitti_road")
    s = _detect_and_eval(tmp_path, "kitti", root / "training" / "image_2", root,
                         "kitti-road")["kitti_road"]
    assert s["frames_with_lanes"] == 48, s
    assert s["image"]["f"] >= 0.89, s["image"]


def test_culane_preset_on_the_frames_it_was_not_fitted_on(tmp_path):
    """``culane`` was fitted on frames 0-29 of the shared drive; on 30-59 it scores CULane
    ego F1 0.764 today, the target 0.75 (docs/evaluation.md); 0.691 before a worn line
    near the place a lane is inferred was taken (``line_fit.infer_snap_m``), 0.727 before
    a lane went on along its tangent beyond where it was seen
    (``lanetorch/lanes/extrapolate.py``: near the car, where the lines are widest in
    the image, the parabola had bent them off the paint)."""
    root = shared_path("culane", "06030819_0755")
    held = tmp_path / "held"
    held.mkdir()
    frames = sorted(root.glob("*.jpg"))
    assert len(frames) == 60
    for image in frames[30:]:
        label = image.with_name(image.stem + ".lines.txt")
        (held / image.name).symlink_to(image)
        (held / label.name).symlink_to(label)
    s = _detect_and_eval(tmp_path, "culane", held, held, "culane")
    assert s["frames_with_lanes_predicted"] >= 26, s
    assert s["culane"]["ego"]["f1"] >= 0.75, s["culane"]["ego"]


def test_highway_finds_lanes_in_the_assignments_bag_frames(tmp_path):
    """The 24 frames of bags 0011 and 0056 (the KITTI car): lanes that pass the checks in
    all 24 today (by eye, on the ego lane in 22: docs/evaluation.md)."""
    root = shared_path("mp1", "bag_frames")
    frames = tmp_path / "frames"
    frames.mkdir()
    for image in sorted(root.glob("0011_*.png")) + sorted(root.glob("0056_*.png")):
        (frames / image.name).symlink_to(image)
    assert len(list(frames.iterdir())) == 24
    out = tmp_path / "out"
    assert main(["detect", "--preset", "highway", "--out", str(out), str(frames)]) == 0
    records = [json.loads(line) for line in (out / "lanes.jsonl").read_text().splitlines()]
    assert len(records) == 24
    assert sum(r["detected"] for r in records) >= 22, \
        [r["source"] for r in records if not r["detected"]]


def test_kitti_recipe_fitted_on_half_the_frames_holds_on_the_other_half(tmp_path):
    """The real-label fit on frames it did not see: the ``kitti`` recipe
    (``benchmarks/bench_eval.py: KITTI_RECIPE``) fitted on frames 0-23, scored on 24-47:
    ego-lane area F 0.896 today (0.892 the other way round: docs/evaluation.md; 0.875 and
    0.862 before the head searched lane changes in the view sheared for the car's
    heading); issue 12's target, 0.88, is the floor. ~2 min."""
    root = shared_path("kitti_road")
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "bench_eval", REPO / "benchmarks" / "bench_eval.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    ck = tmp_path / "kitti_0_23.json"
    assert main(["fit", "--data", str(root), "--format", "kitti-road", "--frames", "24",
                 *bench.KITTI_RECIPE, "--out", str(ck)]) == 0
    held = tmp_path / "held"
    held.mkdir()
    for i in range(24, 48):
        (held / f"um_{i:06d}.png").symlink_to(root / "training" / "image_2" / f"um_{i:06d}.png")
    out = tmp_path / "det"
    assert main(["detect", "--checkpoint", str(ck), "--out", str(out), str(held)]) == 0
    assert main(["eval", "--pred", str(out / "lanes.jsonl"), "--labels", str(root),
                 "--format", "kitti-road", "--only-predicted", "--out", str(out / "eval")]) == 0
    s = json.loads((out / "eval" / "eval_summary.json").read_text())["kitti_road"]
    assert s["frames"] == 24 and s["frames_with_lanes"] == 24, s
    assert s["image"]["f"] >= 0.88, s["image"]


def test_a_new_camera_fitted_on_three_tusimple_frames_holds_on_the_other_three(tmp_path):
    """The new-camera recipe (``fit --init highway`` on 3 labelled frames, the bands by the
    lanes the head finds) fitted on each of the 20 ways to take 3 of the 6 TuSimple frames
    and scored on the other 3 (``benchmarks/bench_eval.py``, as its table does): mean ego
    accuracy 0.758 today, lanes in all 60 held-out frames (the target, 0.90, is not met:
    docs/evaluation.md); below 0.74 the recipe has regressed. Fitted on frames 0-2,
    frames 3-5 score 0.861 (floor 0.82). Two fits alone would not do: on 3 frames one
    changed step of the detection search changes which lanes a held-out frame keeps
    (frames 3-5 -> 0-2: 0.847 before the tangent rule, 0.529 with it, 0.493 since highway
    has road borders, 0.697 since the search may not take a base peak share above 0.2;
    over the 20, 0.718, 0.716, 0.695 and 0.758). ~4 min."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "bench_eval", REPO / "benchmarks" / "bench_eval.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    bench.TUSIMPLE = shared_path("tusimple_lanenet")   # skips, saying why, when absent
    scores = bench.tusimple_split_scores(tmp_path)
    assert len(scores) == 20
    mean = sum(v["accuracy"] for v in scores.values()) / 20
    assert mean >= 0.74, scores
    assert scores["012"]["found"] == 3 and scores["012"]["accuracy"] >= 0.82, scores
