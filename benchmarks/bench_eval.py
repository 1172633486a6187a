"""Scores on the real labelled frames: ``lanetorch detect`` then ``lanetorch eval`` on the
CULane drive (60 frames) and the TuSimple frames (6), for each checkpoint.

    .venv/bin/python benchmarks/bench_eval.py [--out DIR] [--backend opencv] [--json OUT]

Checkpoints tried:

* the shipped presets ``highway`` (KITTI camera) and ``gem`` (simulator camera) with
  ``--resize``: other cameras, so their bird's-eye geometry does not fit these frames;
* ``label-geometry``: the ``highway-handset`` preset (the assignment's thresholds) with its
  four perspective points moved onto
  the median ego lanes of labelled frames (at a row near the bottom and at the highest
  row, down to 55 % of the height, where half the frames still have both ego lanes),
  the ROI set to the road rows and the lane width set to 3.5 m. On CULane the points come
  from frames 0-29 and the scores from frames 30-59 only; on TuSimple the 6 frames are
  both (in-sample). Thresholds, lane bases (the highest histogram peak of each half) and
  everything else stay the assignment's;
* ``checkpoints/culane.json`` (the fitter's) when it exists, scored on CULane frames 30-59.

Needs ``../shared/data`` (skips the sets that are absent).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(REPO))

DATA = REPO.parent / "shared" / "data"
SETS = {
    "culane": (DATA / "culane" / "06030819_0755", "culane"),
    "tusimple": (DATA / "tusimple_lanenet", "tusimple-masks"),
}
LANE_WIDTH_M = 3.5


def label_geometry_checkpoint(frames, image_size, name: str, out: Path) -> Path:
    """The highway preset with its perspective points on the median labelled ego lanes."""
    from lanetorch.checkpoint import from_json, load_preset
    from lanetorch.evaluation.tusimple import sample_lane

    w, h = image_size
    ego = [(f.lanes[f.ego_left], f.lanes[f.ego_right]) for f in frames
           if f.ego_left is not None and f.ego_right is not None]
    # the far row: the highest row (at most 55 % of the height) where half of the frames
    # still have both ego lanes labelled, so the bird's-eye view reaches far
    candidates = np.round(h * np.arange(0.55, 0.9, 0.01))
    far = next((y for y in candidates
                if sum((sample_lane(lf, [y])[0] >= 0) and (sample_lane(rt, [y])[0] >= 0)
                       for lf, rt in ego) >= len(ego) / 2), None)
    if far is None:
        raise SystemExit(f"{name}: too few frames with both ego lanes labelled")
    rows = np.array([np.round(h * 0.98), far])  # near and far rows of the trapezoid
    lefts, rights = [], []
    for lf, rt in ego:
        left, right = sample_lane(lf, rows), sample_lane(rt, rows)
        if (left >= 0).all() and (right >= 0).all():
            lefts.append(left)
            rights.append(right)
    left, right = np.median(lefts, axis=0), np.median(rights, axis=0)
    src = np.array([[left[0], rows[0]], [right[0], rows[0]], [right[1], rows[1]],
                    [left[1], rows[1]]])
    # the hand-set preset: the assignment's thresholds, not those fitted to synthetic frames
    d = load_preset("highway-handset").to_json()
    dst = np.asarray(d["dst_points"], dtype=np.float32)
    top = max(0.0, rows[1] - 0.02 * h)
    d.update(name=name, image_size=[w, h], src_points=src.tolist(), camera=None,
             image_to_bev=cv2.getPerspectiveTransform(np.float32(src), dst).tolist(),
             roi=[[0, h - 1], [w - 1, h - 1], [w - 1, top], [0, top]],
             metres_per_pixel=[LANE_WIDTH_M / float(dst[1, 0] - dst[0, 0]),
                               d["metres_per_pixel"][1]],
             notes="perspective points on the median labelled ego lanes (bench_eval.py)")
    # the assignment's lane bases, the highest histogram peak of each half: on CULane
    # the colour band fills half the bird's-eye view, and the nearest-peak rule for dashed
    # ego lanes (base_peak_share 0.1) then starts both searches in the middle
    d["line_fit"]["base_peak_share"] = 1.0
    d["line_fit"]["couple_windows"] = False  # and the assignment's windows
    path = out / f"{name}.json"
    from_json(d, name).save(path)
    return path


def subset_folder(frames, folder: Path) -> Path:
    """A folder of links to the frames' images (detect takes folders)."""
    folder.mkdir(parents=True, exist_ok=True)
    for f in frames:
        link = folder / f.image_path.name
        if not link.exists():
            link.symlink_to(f.image_path.resolve())
    return folder


def detect_and_eval(images: Path, labels: Path, fmt: str, ckpt_args: list[str],
                    pred_size: str | None, out: Path, backend: str) -> dict:
    from lanetorch.cli import main

    rc = main(["detect", *ckpt_args, "--backend", backend, "--out", str(out), str(images)])
    if rc != 0:
        raise SystemExit(f"detect failed ({rc}) for {ckpt_args}")
    args = ["eval", "--pred", str(out / "lanes.jsonl"), "--labels", str(labels), "--format",
            fmt, "--out", str(out / "eval"), "--only-predicted", "--worst", "4",
            "--tile-width", "400"]
    if pred_size:
        args += ["--pred-size", pred_size]
    if main(args) != 0:
        raise SystemExit(f"eval failed for {ckpt_args}")
    return json.loads((out / "eval" / "eval_summary.json").read_text())


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", help="keep the detections and evaluations here")
    p.add_argument("--backend", default="opencv", choices=["opencv", "torch"])
    p.add_argument("--json", help="also write the figures here")
    a = p.parse_args(argv)

    import torch
    torch.set_num_threads(2)

    from lanetorch.io.labels import read_labels

    tmp = tempfile.TemporaryDirectory(prefix="bench_eval_")
    out = Path(a.out) if a.out else Path(tmp.name)
    out.mkdir(parents=True, exist_ok=True)
    results = []
    for set_name, (root, fmt) in SETS.items():
        if not root.exists():
            print(f"{set_name}: {root} absent, skipped")
            continue
        frames = read_labels(root, fmt)
        size = frames[0].image_size
        all_images = root if fmt == "culane" else root / "image"
        runs = []
        for preset in ("highway", "gem"):
            # detect --resize writes points in the input's pixels: no --pred-size
            runs.append((f"preset {preset} (--resize)", all_images, ["--preset", preset,
                                                                     "--resize"],
                         None, f"all {len(frames)}"))
        if set_name == "culane":
            fit, held = frames[:30], frames[30:]
            ck = label_geometry_checkpoint(fit, size, "culane-label-geometry", out)
            held_dir = subset_folder(held, out / "culane_frames_30_59")
            runs.append(("label geometry (frames 0-29)", held_dir, ["--checkpoint", str(ck)],
                         None, "30-59"))
            fitted = REPO / "checkpoints" / "culane.json"
            if fitted.is_file():
                runs.append(("checkpoints/culane.json", held_dir, ["--checkpoint",
                                                                   str(fitted)],
                             None, "30-59"))
        else:
            ck = label_geometry_checkpoint(frames, size, "tusimple-label-geometry", out)
            runs.append(("label geometry (same 6 frames)", all_images,
                         ["--checkpoint", str(ck)], None, f"all {len(frames)} (in-sample)"))
        for i, (name, images, ckpt_args, pred_size, scored) in enumerate(runs):
            s = detect_and_eval(images, root, fmt, ckpt_args, pred_size,
                                out / f"{set_name}_{i}", a.backend)
            results.append({"set": set_name, "checkpoint": name, "frames": scored,
                            "summary": s, "dir": str(out / f"{set_name}_{i}")})

    print(f"\n{'set':9s} {'checkpoint':32s} {'frames':18s} {'TuS acc ego/all':>16s} "
          f"{'FP ego':>7s} {'FN ego':>7s} {'CULane F1 ego/all':>18s} {'ego dx px':>9s}")
    for r in results:
        s = r["summary"]
        te, ta = s["tusimple"]["ego"], s["tusimple"]["all"]
        ce, ca = s["culane"]["ego"], s["culane"]["all"]
        dx = s["ego_x_error_px"]["median"]
        print(f"{r['set']:9s} {r['checkpoint']:32s} {r['frames']:18s} "
              f"{te['accuracy'] or 0:7.3f}/{ta['accuracy'] or 0:.3f} {te['fp'] or 0:7.3f} "
              f"{te['fn'] or 0:7.3f} {ce['f1']:9.3f}/{ca['f1']:.3f} "
              f"{'-' if dx is None else f'{dx:.0f}':>9s}")
    if a.json:
        Path(a.json).write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
