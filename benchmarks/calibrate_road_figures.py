"""The figures of docs/calibrate-road.md, measured in one run: `lanetorch calibrate-road` on
synthetic drives with a known camera, on the Udacity video against hand-written labels and
fits with labels, and on the shared KITTI road frames against fits with labels.

    .venv/bin/python benchmarks/calibrate_road_figures.py [--out runs/calibrate_road]

Accuracy, not speed (it is not one of `make bench`'s scripts); the seconds of each command
are printed too. Needs ../shared/data for the Udacity and KITTI parts (skipped without).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import shutil
import sys
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parent.parent
DATA = REPO.parent / "shared" / "data"
LABELS = REPO / "docs" / "examples" / "solidWhiteRight-labels"
DRIVES = {   # as tests/test_calibrate_road.py
    "highway": (dict(fx=1100.0, fy=1100.0, cx=621.0, cy=187.5, pitch_rad=math.radians(1.5),
                     height_m=1.35), dict(radius_m=800.0, lane_width_m=3.6), 3.6),
    "gem": (dict(pitch_rad=math.radians(4.0), height_m=1.9), dict(radius_m=0.0), 4.4),
}


def cli(*argv) -> float | None:
    """Seconds the command took, None (and a line) when it failed."""
    from lanetorch.cli import main

    t = time.perf_counter()
    code = main([str(a) for a in argv])
    if code != 0:
        print(f"  lanetorch {' '.join(map(str, argv))} failed (exit {code})")
        return None
    return time.perf_counter() - t


def report(path: Path) -> dict:
    return json.loads(path.with_suffix(".report.json").read_text())


def records(ckpt: Path, frames, sequence=True) -> list[dict]:
    from lanetorch.checkpoint import load
    from lanetorch.pipeline import LaneDetector

    det = LaneDetector(load(ckpt), quiet=True)
    out = []
    for f in frames:
        if not sequence:
            det.reset()
        out.append(det.process([f])[0].record)
    return out


def synthetic() -> None:
    from synthetic_data import render_sequence
    from synthetic_data.scenarios import SCENARIOS
    from training.road_calibration.calibrate import RoadCalibrationConfig, calibrate_road

    print("synthetic drives (40 frames, dash period 12 m, thresholds not fitted)")
    print("  drive    pitch deg true/found  height m true/found  fx px true/found/prior"
          "  horizon px true/found")
    for name, (changes, params, width) in DRIVES.items():
        scn = SCENARIOS[name]
        cam = dataclasses.replace(scn.camera, **changes)
        frames = [np.ascontiguousarray(f.rgb[..., ::-1]) for f in
                  render_sequence(scn.replace(camera=cam), 40, seed=3, params=params,
                                  world="plain")]
        r = calibrate_road(frames, RoadCalibrationConfig(lane_width_m=width, dash_period_m=12.0,
                                                         fit_thresholds=False), progress=False)
        c = r.report["camera"]
        true_h = cam.cy - cam.fy * math.tan(cam.pitch_rad)
        prior = r.report["focal_length"]["fx_before_px"]
        print(f"  {name:8s} {math.degrees(cam.pitch_rad):6.2f} / {c['pitch_deg']:6.3f}"
              f"        {cam.height_m:5.3f} / {c['height_m']:6.4f}"
              f"     {cam.fx:6.1f} / {c['fx_px']:6.1f} / {prior:6.1f}"
              f"   {true_h:6.2f} / {c['horizon_row_px']:6.2f}")


def varied(seeds=range(8)) -> None:
    """The highway variant above in the varied world: the truth from the frames' labels
    (the world moves the camera per drive), the ego lane's width and dash period given."""
    from synthetic_data import render_sequence
    from synthetic_data.scenarios import SCENARIOS
    from training.road_calibration.calibrate import (
        RoadCalibrationConfig,
        RoadCalibrationError,
        calibrate_road,
    )

    changes, _, _ = DRIVES["highway"]
    scn = SCENARIOS["highway"]
    cam = dataclasses.replace(scn.camera, **changes)
    print("varied world (40 frames per drive; truth from the labels)")
    print("  seed  road      horizon px true/found  pitch deg true/found  height m true/found"
          "  fx px true/found")
    for seed in seeds:
        got = list(render_sequence(scn.replace(camera=cam), 40, seed=seed, world="varied"))
        labels = [f.label for f in got]
        pitch_rad = float(np.median([lab["camera"]["pitch"] for lab in labels]))
        pitch = math.degrees(pitch_rad)
        horizon = cam.cy - cam.fy * math.tan(pitch_rad)
        height = float(np.median([lab["camera"]["height_m"] for lab in labels]))
        ego = [m for m in labels[0]["params"]["layout"]["markings"]
               if m["role"] in ("ego_left", "ego_right") and m["dashed"]]
        period = ego[0]["dash_m"] + ego[0]["gap_m"] if ego else None
        kind = labels[0]["params"].get("world", {}).get("kind", "?")
        cfg = RoadCalibrationConfig(lane_width_m=labels[0]["lane_width_m"],
                                    dash_period_m=period, fit_thresholds=False)
        try:
            r = calibrate_road([np.ascontiguousarray(f.rgb[..., ::-1]) for f in got], cfg,
                               progress=False)
        except RoadCalibrationError as exc:
            print(f"  {seed:4d}  {kind:8s}  failed: {exc}")
            continue
        c = r.report["camera"]
        fx = f"{c['fx_px']:6.0f}" if r.report["focal_length"]["source"] == \
            "broken-line period" else "     - (no broken ego line)" if period is None \
            else "     - (not measured)"
        print(f"  {seed:4d}  {kind:8s}  {horizon:6.1f} / {c['horizon_row_px']:6.1f}"
              f"         {pitch:6.2f} / {c['pitch_deg']:6.2f}"
              f"        {height:5.3f} / {c['height_m']:5.3f}       {cam.fx:6.0f} / {fx}")


def udacity(out: Path) -> None:
    from lanetorch.io.labels import read_culane_lines

    video = DATA / "udacity" / "p1_videos" / "solidWhiteRight.mp4"
    if not video.exists():
        print(f"skipped Udacity: {video} is absent")
        return
    cap = cv2.VideoCapture(str(video))
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f)
    labdir = out / "swr_labels"
    labdir.mkdir(parents=True, exist_ok=True)
    labels = {}
    for p in sorted(LABELS.glob("*.lines.txt")):
        i = int(p.name.split(".")[0])
        cv2.imwrite(str(labdir / f"{i:05d}.png"), frames[i])
        shutil.copy(p, labdir)
        labels[i] = read_culane_lines(p)
    runs = {"self": out / "swr.json", "labels": out / "swr_labels.json",
            "fit": out / "swr_fit.json"}
    secs = {"self": cli("calibrate-road", video, "--out", runs["self"]),
            "labels": cli("calibrate-road", "--labels", labdir, "--format", "culane",
                          "--out", runs["labels"]),
            "fit": cli("fit", "--data", labdir, "--format", "culane", "--init", "gem-handset",
                       "--out", runs["fit"])}
    runs = {k: v for k, v in runs.items() if secs[k] is not None}
    recs = {k: records(v, frames) for k, v in runs.items()}
    rows = np.arange(360, 540)
    print(f"Udacity solidWhiteRight.mp4 ({len(frames)} frames; {len(labels)} hand-labelled)")
    for k in runs:
        ious = []
        for i, (left, right) in labels.items():
            r = recs[k][i]
            if not r["detected"]:
                ious.append(0.0)
                continue
            pl, pr = (np.asarray(r[s]["points"], float) for s in ("left", "right"))
            cov = (rows >= max(pl[:, 1].min(), pr[:, 1].min())) & \
                (rows <= min(pl[:, 1].max(), pr[:, 1].max()))
            xl, xr = (np.interp(rows, p[::-1, 1], p[::-1, 0]) for p in (pl, pr))
            gl, gr = (np.interp(rows, p[::-1, 1], p[::-1, 0]) for p in (left, right))
            inter = np.clip(np.minimum(xr, gr) - np.maximum(xl, gl), 0, None) * cov
            ious.append(float(inter.sum() / ((gr - gl) + np.where(cov, xr - xl, 0) - inter).sum()))
        ious = np.array(ious)
        det = sum(r["detected"] for r in recs[k])
        line = (f"  {k:6s} {secs[k]:5.1f} s: lanes in {det}/{len(frames)} frames; ego lane "
                f"(lower-third IoU >= 0.8) in {int((ious >= 0.8).sum())}/{len(ious)} labelled "
                f"frames, IoU median {np.median(ious):.3f}, min {ious.min():.3f}")
        if k != "self":
            d = np.array([a["offset_m"] - b["offset_m"] for a, b in zip(recs["self"], recs[k],
                                                                          strict=True)
                          if a["offset_m"] is not None and b["offset_m"] is not None])
            line += (f"; self-calibrated offset - this one's: median |d| "
                     f"{np.median(np.abs(d)):.3f} m, max {np.abs(d).max():.3f} m ({len(d)} frames)")
        print(line)
    for k in ("self", "labels"):
        c = report(runs[k])["camera"]
        print(f"  {k:6s} horizon {c['horizon_row_px']:.1f} px, height {c['height_m']:.3f} m, "
              f"fx {c['fx_px']:.0f} px")


def kitti(out: Path) -> None:
    from lanetorch.evaluation import kitti_road
    from lanetorch.io.frames import read_image
    from lanetorch.io.labels import kitti_area_masks, read_labels

    root = DATA / "kitti_road"
    if not root.exists():
        print(f"skipped KITTI: {root} is absent")
        return
    labels = read_labels(root, "kitti-road")
    frames = [read_image(f.image_path) for f in labels]
    runs = {"self": out / "kitti.json", "labels-geometry": out / "kitti_labels_geometry.json",
            "labels": out / "kitti_labels.json", "fit": out / "kitti_fit.json"}
    secs = {"self": cli("calibrate-road", root / "training" / "image_2", "--out", runs["self"]),
            "labels-geometry": cli("calibrate-road", "--labels", root, "--format",
                                   "kitti-road", "--geometry-only", "--out",
                                   runs["labels-geometry"]),
            "labels": cli("calibrate-road", "--labels", root, "--format", "kitti-road",
                          "--out", runs["labels"]),
            "fit": cli("fit", "--data", root, "--format", "kitti-road", "--out", runs["fit"])}
    runs = {k: v for k, v in runs.items() if secs[k] is not None}
    print("KITTI road (48 separate frames; the published camera height is 1.65 m)")
    for k, path in runs.items():
        scores = []
        for f, rec in zip(labels, records(path, frames, sequence=False), strict=True):
            ego, valid = kitti_area_masks(f.area_mask)
            scores.append(kitti_road.score_frame(rec, ego, valid))
        s = kitti_road.summarise(scores)
        cam = json.loads(path.read_text())["camera"]
        horizon = cam["cy"] - cam["fy"] * math.tan(cam["pitch"])
        print(f"  {k:15s} {secs[k]:5.1f} s: horizon row {horizon:6.1f} px, height "
              f"{cam['height_m']:.3f} m, fx {cam['fx']:.0f} px; ego-lane F image "
              f"{s['image']['f']:.3f}, bird's-eye {s['bev']['f']:.3f} "
              f"({s['frames_with_lanes']}/48 frames with lanes)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="runs/calibrate_road", help="folder for the outputs")
    ap.add_argument("--only", nargs="*", choices=["synthetic", "varied", "udacity", "kitti"],
                    default=None, help="parts to run (default: all)")
    args = ap.parse_args()
    import torch
    torch.set_num_threads(1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    parts = args.only or ["synthetic", "varied", "udacity", "kitti"]
    for part in parts:
        {"synthetic": synthetic, "varied": varied, "udacity": lambda: udacity(out),
         "kitti": lambda: kitti(out)}[part]()
        sys.stdout.flush()


if __name__ == "__main__":
    main()
