"""The scoring commands of docs/evaluation.md, run as written, score what they say:
`detect` (with or without --resize) writes points in the pixels of the images it read, so
`eval` needs no --pred-size; --pred-size is only for predictions made on resized copies."""

from __future__ import annotations

import json
import os

import cv2
from conftest import shared_path

from lanetorch.cli import main

FRAMES = ["02700", "03060", "03240", "04320", "04500", "05040"]  # of frames 30-59


def _score(tmp_path, name, images, labels, extra=()):
    out = tmp_path / name
    assert main(["detect", *map(str, images), "--preset", "culane", "--out", str(out),
                 *(["--resize"] if "resize" in name else [])]) == 0
    ev = out / "eval"
    assert main(["eval", "--pred", str(out / "lanes.jsonl"), "--labels", str(labels),
                 "--format", "culane", "--only-predicted", "--worst", "0", "--out", str(ev),
                 *extra]) == 0
    return json.loads((ev / "eval_summary.json").read_text())


def _half_size_copies(src, frames, folder):
    """The frames at 820x295 with their labels scaled to match."""
    folder.mkdir()
    for f in frames:
        img = cv2.imread(str(src / f"{f}.jpg"))
        cv2.imwrite(str(folder / f"{f}.jpg"), cv2.resize(img, (820, 295),
                                                         interpolation=cv2.INTER_AREA))
        lines = []
        for line in (src / f"{f}.lines.txt").read_text().splitlines():
            vals = [float(v) / 2 for v in line.split()]
            lines.append(" ".join(f"{v:.3f}" for v in vals))
        (folder / f"{f}.lines.txt").write_text("\n".join(lines) + "\n")
    return folder


def test_documented_commands_score_resized_runs_without_scaling_twice(tmp_path):
    src = shared_path("culane", "06030819_0755")
    direct = _score(tmp_path, "direct", [src / f"{f}.jpg" for f in FRAMES], src)
    err = direct["ego_x_error_px"]["median"]
    assert direct["frames_with_prediction"] == len(FRAMES) and err is not None and err < 40

    # detect --resize on half-size frames: points come out in the half-size pixels, so they
    # score against the half-size labels as they are, the same as the direct run
    half = _half_size_copies(src, FRAMES, tmp_path / "half")
    resized = _score(tmp_path, "resize", sorted(half.glob("*.jpg")), half)
    assert abs(2 * resized["ego_x_error_px"]["median"] - err) < 0.25 * err + 4
    # ... while scaling them as the old docs said (as if at the checkpoint's 1640x590)
    # halves them again: nothing matches
    twice = _score(tmp_path, "resize_twice", sorted(half.glob("*.jpg")), half,
                   ["--pred-size", "1640x590"])
    assert resized["tusimple"]["ego"]["accuracy"] > 0.2
    assert twice["tusimple"]["ego"]["accuracy"] < 0.25 * resized["tusimple"]["ego"]["accuracy"]

    # --pred-size is for exactly this: predictions from the half-size copies scored
    # against the full-size labels
    labels = tmp_path / "labels_full"
    labels.mkdir()
    for f in FRAMES:
        for ext in (".jpg", ".lines.txt"):
            os.symlink(src / f"{f}{ext}", labels / f"{f}{ext}")
    ev = tmp_path / "resize" / "eval_full"
    assert main(["eval", "--pred", str(tmp_path / "resize" / "lanes.jsonl"), "--labels",
                 str(labels), "--format", "culane", "--worst", "0", "--out", str(ev),
                 "--pred-size", "820x295"]) == 0
    full = json.loads((ev / "eval_summary.json").read_text())
    assert abs(full["ego_x_error_px"]["median"] - err) < 0.25 * err + 4
