"""The real-frame table: every shipped checkpoint on the real frames in ``../shared/data``,
and the real-label fits scored on frames they were not fitted on.

    .venv/bin/python benchmarks/bench_eval.py [--out DIR] [--json OUT] [--pictures DIR]
        [--only kitti,bags,tusimple,culane]

Runs ``lanetorch detect`` / ``lanetorch eval`` / ``lanetorch fit`` exactly as a user would:

* **KITTI road** (48 ``um`` frames, ego-lane masks): ``highway`` (fitted on synthetic
  frames only), ``highway-handset`` (the start, unfitted) and ``kitti`` (fitted on all 48
  real frames: in-sample); then the ``kitti`` recipe fitted on frames 0-23 and scored on
  24-47, and the other way round. Scores: the ego-lane area's pixel F-measure, precision,
  recall and IoU, in the image and in the benchmark's bird's-eye grid, counts summed
  over the frames (``lanetorch/evaluation/kitti_road.py``).
* **The assignment's bags** (``mp1/bag_frames``): ``0011`` and ``0056`` (KITTI urban
  drives, 24 frames) with ``highway`` and ``kitti``, the snowfall ``0484`` (11 frames) with
  ``snow`` and ``snow-fitted``: frames with lanes. There are no labels: ``--pictures``
  writes contact sheets to look at (``bag_frames.jpg``, ``snow_frames.jpg``) and the
  KITTI lane changes with ``highway`` (``kitti_lane_changes.jpg``).
* **TuSimple** (6 frames): the recipe for a new camera fitted on 3 frames, scored on the
  other 3, both ways round (ego-lane accuracy); then fitted on each of the 20 ways to take
  3 of the 6, the mean over the 20 (~4 min).
* **CULane** (one drive, 60 frames): ``culane`` (fitted on frames 0-29) on frames 30-59.

Needs ``../shared/data``; each set that is absent is skipped with a line saying so.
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
KITTI = DATA / "kitti_road"
BAGS = DATA / "mp1" / "bag_frames"
TUSIMPLE = DATA / "tusimple_lanenet"
CULANE = DATA / "culane" / "06030819_0755"
BANDS = "gradient,marking,edge,marking_s"
README_BAG_FRAMES = ("0011_100", "0011_350", "0056_150", "0056_500")
# a new camera from a few labelled frames: its geometry from the labels, the bands of the
# synthetic-only preset refined by the lanes they find (docs/fitting.md)
NEW_CAMERA = ["--init", "highway", "--bands", BANDS, "--threshold-fit", "detection"]
# the KITTI camera is the highway preset's: the bands only, judged by the ego-lane area
# as the KITTI road benchmark scores it
KITTI_RECIPE = NEW_CAMERA + ["--thresholds-only", "--detection-score", "area"]


def run(args: list[str]) -> None:
    from lanetorch.cli import main

    rc = main(args)
    if rc != 0:
        raise SystemExit(f"`lanetorch {' '.join(args)}` failed ({rc})")


def links(images: list[Path], folder: Path) -> Path:
    """A folder of links to the images (detect takes folders)."""
    folder.mkdir(parents=True, exist_ok=True)
    for p in images:
        link = folder / p.name
        if not link.exists():
            link.symlink_to(p.resolve())
    return folder


def detect(images: Path, ckpt_args: list[str], out: Path) -> Path:
    run(["detect", *ckpt_args, "--out", str(out), str(images)])
    return out / "lanes.jsonl"


def evaluate(pred: Path, labels: Path, fmt: str, out: Path) -> dict:
    run(["eval", "--pred", str(pred), "--labels", str(labels), "--format", fmt, "--out",
         str(out), "--only-predicted", "--worst", "4", "--tile-width", "400"])
    return json.loads((out / "eval_summary.json").read_text())


def lanes_found(pred: Path) -> tuple[int, int]:
    records = [json.loads(line) for line in pred.read_text().splitlines() if line.strip()]
    return sum(bool(r.get("detected")) for r in records), len(records)


# KITTI road frames of a lane change (the car 20-25 degrees off the road): docs/evaluation.md
LANE_CHANGE_FRAMES = ("um_000010", "um_000045")


def side_by_side(stems: tuple[str, ...], det: Path, path: Path, width: int = 1240) -> None:
    """Each frame's annotated picture beside its bird's-eye picture, one row per frame."""
    rows = []
    for stem in stems:
        a = cv2.imread(str(det / "annotated" / f"{stem}.png"))
        b = cv2.imread(str(det / "birdseye" / f"{stem}.png"))
        b = cv2.resize(b, (int(b.shape[1] * a.shape[0] / b.shape[0]), a.shape[0]))
        row = np.hstack([a, b])
        rows.append(cv2.resize(row, (width, int(row.shape[0] * width / row.shape[1]))))
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.vstack(rows), [cv2.IMWRITE_JPEG_QUALITY, 80])


def kitti_rows(out: Path, pictures: Path | None = None) -> list[dict]:
    from lanetorch.io.labels import read_labels

    frames = read_labels(KITTI, "kitti-road")
    images = [f.image_path for f in frames]
    halves = {"0-23": images[:24], "24-47": images[24:]}
    rows = []
    for name in ("highway", "highway-handset", "kitti"):
        pred = detect(links(images, out / "kitti_all"), ["--preset", name],
                      out / f"kitti_{name}")
        s = evaluate(pred, KITTI, "kitti-road", out / f"kitti_{name}" / "eval")
        scope = "in-sample (fitted on all 48)" if name == "kitti" else \
            ("synthetic frames only" if name == "highway" else "unfitted start")
        rows.append({"set": "KITTI road", "checkpoint": name, "scope": scope,
                     "kitti": s["kitti_road"]})
        if pictures is not None and name == "highway":
            side_by_side(LANE_CHANGE_FRAMES, out / f"kitti_{name}",
                         pictures / "kitti_lane_changes.jpg")
    counts = None
    for fit_on, score_on in (("0-23", "24-47"), ("24-47", "0-23")):
        skip = 0 if fit_on == "0-23" else 24
        ck = out / f"kitti_fit_{fit_on}.json"
        run(["fit", "--data", str(KITTI), "--format", "kitti-road", "--skip", str(skip),
             "--frames", "24", *KITTI_RECIPE, "--out", str(ck)])
        pred = detect(links(halves[score_on], out / f"kitti_{score_on}"),
                      ["--checkpoint", str(ck)], out / f"kitti_cross_{score_on}")
        s = evaluate(pred, KITTI, "kitti-road", out / f"kitti_cross_{score_on}" / "eval")
        rows.append({"set": "KITTI road", "checkpoint": f"kitti recipe, fitted on {fit_on}",
                     "scope": f"frames {score_on} (not fitted)", "kitti": s["kitti_road"]})
        k = s["kitti_road"]["image"]
        counts = [a + b for a, b in zip(counts or [0, 0, 0], (k["tp"], k["fp"], k["fn"]),
                                        strict=True)]
    tp, fp, fn = counts
    p, r = tp / max(tp + fp, 1), tp / max(tp + fn, 1)
    rows.append({"set": "KITTI road", "checkpoint": "kitti recipe, both ways round",
                 "scope": "each frame scored by the fit that did not see it",
                 "kitti": {"frames": 48, "image": {"precision": round(p, 4),
                                                   "recall": round(r, 4),
                                                   "f": round(2 * p * r / max(p + r, 1e-9), 4),
                                                   "iou": round(tp / max(tp + fp + fn, 1), 4)},
                           "frames_with_lanes": sum(x["kitti"]["frames_with_lanes"]
                                                    for x in rows[-2:])}})
    return rows


def contact_sheet(annotated: list[Path], path: Path, columns: int = 4,
                  width: int = 480) -> None:
    tiles = []
    for p in annotated:
        img = cv2.imread(str(p))
        img = cv2.resize(img, (width, int(img.shape[0] * width / img.shape[1])))
        cv2.putText(img, p.stem, (8, img.shape[0] - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.6,
                    (0, 255, 255), 2, cv2.LINE_AA)
        tiles.append(img)
    h = max(t.shape[0] for t in tiles)
    tiles = [cv2.copyMakeBorder(t, 0, h - t.shape[0], 0, 0, cv2.BORDER_CONSTANT) for t in tiles]
    while len(tiles) % columns:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.hstack(tiles[i:i + columns]) for i in range(0, len(tiles), columns)]
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.vstack(rows), [cv2.IMWRITE_JPEG_QUALITY, 80])


def bag_rows(out: Path, pictures: Path | None) -> list[dict]:
    rows = []
    kitti_bags = sorted(BAGS.glob("00[15]*_*.png"),
                        key=lambda p: (p.stem.split("_")[0], int(p.stem.split("_")[1])))
    snow = sorted(BAGS.glob("0484_*.png"), key=lambda p: int(p.stem.split("_")[1]))
    for name, images, presets in (("bags 0011/0056", kitti_bags, ("highway", "kitti")),
                                  ("snowfall bag 0484", snow, ("highway", "snow", "snow-fitted"))):
        for preset in presets:
            tag = f"{name.split()[-1].replace('/', '_')}_{preset}"
            pred = detect(links(images, out / f"bag_{name.split()[-1].replace('/', '_')}"),
                          ["--preset", preset], out / tag)
            found, total = lanes_found(pred)
            rows.append({"set": name, "checkpoint": preset, "found": found, "frames": total})
            if pictures is None or preset == "kitti":
                continue
            annotated = sorted((out / tag / "annotated").rglob("*.png"),
                               key=lambda p: (p.stem.split("_")[0], int(p.stem.split("_")[1])))
            if name.endswith("0484"):
                if preset == "highway":     # docs/snow.md: what the KITTI camera's preset sees
                    contact_sheet(annotated, pictures / "snow_bag_0484.jpg", columns=2,
                                  width=620)
            else:
                contact_sheet(annotated, pictures / "bag_frames.jpg")
                if preset == "highway":
                    # the README's four: two frames of each drive
                    four = [p for p in annotated if p.stem in README_BAG_FRAMES]
                    contact_sheet(four, pictures / "readme_bag_frames.jpg", columns=2,
                                  width=620)
    return rows


def tusimple_rows(out: Path) -> list[dict]:
    from lanetorch.io.labels import read_labels

    frames = read_labels(TUSIMPLE, "tusimple-masks")
    images = [f.image_path for f in frames]
    rows = []
    for skip, score in ((0, images[3:]), (3, images[:3])):
        ck = out / f"tusimple_fit_{skip}.json"
        run(["fit", "--data", str(TUSIMPLE), "--format", "tusimple-masks", "--skip",
             str(skip), "--frames", "3", *NEW_CAMERA, "--out", str(ck)])
        held = links(score, out / f"tusimple_held_{skip}")
        s = evaluate(detect(held, ["--checkpoint", str(ck)], out / f"tusimple_det_{skip}"),
                     TUSIMPLE, "tusimple-masks", out / f"tusimple_det_{skip}" / "eval")
        fitted = "0-2" if skip == 0 else "3-5"
        rows.append({"set": "TuSimple", "checkpoint": f"new-camera recipe, fitted on {fitted}",
                     "scope": f"frames {'3-5' if skip == 0 else '0-2'} (not fitted)",
                     "summary": s})
    scores = tusimple_split_scores(out / "tusimple_splits")
    rows.append({"set": "TuSimple", "checkpoint": "new-camera recipe, every 3 of the 6",
                 "scope": "the other 3 of each (20 fits)", "splits": scores})
    return rows


def tusimple_split_scores(out: Path) -> dict[str, dict]:
    """The new-camera recipe fitted on each of the 20 ways to take 3 of the 6 TuSimple
    frames, scored on the other 3: ``{"013": {"accuracy", "found"}, ...}`` (the frames
    fitted on; ego accuracy and frames with lanes of the 3 held out). Two fits on 3 frames
    each say little: one changed step of the detection search changes which lanes a
    held-out frame keeps; the 20 say how the recipe transfers. ~4 min."""
    import itertools

    scores = {}
    for fitted in itertools.combinations(range(6), 3):
        tag = "".join(map(str, fitted))
        data = out / tag / "data"       # the fit's 3 frames, in the TuSimple layout
        for sub in ("image", "gt_binary_image", "gt_instance_image"):
            links([TUSIMPLE / sub / f"{i:04d}.png" for i in fitted], data / sub)
        ck = out / tag / "fit.json"
        run(["fit", "--data", str(data), "--format", "tusimple-masks", *NEW_CAMERA,
             "--out", str(ck)])
        held = links([TUSIMPLE / "image" / f"{i:04d}.png" for i in range(6)
                      if i not in fitted], out / tag / "held")
        s = evaluate(detect(held, ["--checkpoint", str(ck)], out / tag / "det"), TUSIMPLE,
                     "tusimple-masks", out / tag / "det" / "eval")
        scores[tag] = {"accuracy": s["tusimple"]["ego"]["accuracy"] or 0.0,
                       "found": s["frames_with_lanes_predicted"]}
    return scores


def culane_rows(out: Path) -> list[dict]:
    from lanetorch.io.labels import read_labels

    frames = read_labels(CULANE, "culane")
    held = links([f.image_path for f in frames[30:]], out / "culane_30_59")
    for f in frames[30:]:   # the labels beside the images, for eval
        lab = f.image_path.with_name(f.image_path.stem + ".lines.txt")
        if not (held / lab.name).exists():
            (held / lab.name).symlink_to(lab.resolve())
    rows = []
    for preset in ("culane",):
        s = evaluate(detect(held, ["--preset", preset], out / f"culane_{preset}"), held,
                     "culane", out / f"culane_{preset}" / "eval")
        rows.append({"set": "CULane", "checkpoint": f"{preset} (fitted on frames 0-29)",
                     "scope": "frames 30-59 (not fitted)", "summary": s})
    return rows


def table(rows: list[dict]) -> str:
    lines = ["| real frames | checkpoint | scored on | lanes found | score |",
             "|---|---|---|---|---|"]
    for r in rows:
        if "kitti" in r:
            k = r["kitti"]
            im, bev = k["image"], k.get("bev")
            score = (f"ego-lane F **{im['f']:.3f}** (P {im['precision']:.3f}, R "
                     f"{im['recall']:.3f}, IoU {im['iou']:.3f})")
            if bev:
                score += f"; bird's-eye F {bev['f']:.3f}"
            found = f"{k['frames_with_lanes']} of {k['frames']}"
        elif "splits" in r:
            acc = [v["accuracy"] for v in r["splits"].values()]
            score = (f"ego accuracy mean **{np.mean(acc):.3f}** (min {min(acc):.3f}; "
                     f">= 0.90 in {sum(a >= 0.9 for a in acc)} of {len(acc)})")
            found = (f"{sum(v['found'] for v in r['splits'].values())} of "
                     f"{3 * len(acc)}")
        elif "summary" in r:
            s = r["summary"]
            te, ce = s["tusimple"]["ego"], s["culane"]["ego"]
            score = (f"ego accuracy **{te['accuracy'] or 0:.3f}** (FP {te['fp'] or 0:.3f}); "
                     f"CULane ego F1 **{ce['f1']:.3f}**")
            found = f"{s['frames_with_lanes_predicted']} of {s['frames']}"
            r = dict(r, scope=r["scope"])
        else:
            score, found = "no labels: see the picture", f"{r['found']} of {r['frames']}"
            r = dict(r, scope="all")
        lines.append(f"| {r['set']} | `{r['checkpoint']}` | {r['scope']} | {found} | "
                     f"{score} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", help="keep the detections, fits and evaluations here")
    p.add_argument("--json", help="also write the figures here")
    p.add_argument("--pictures", help="write the bag frames' contact sheets to this folder "
                   "(docs/images for the README's)")
    p.add_argument("--only", help="comma-separated sets to run, of kitti, bags, tusimple, "
                   "culane (default: all)")
    a = p.parse_args(argv)
    sets = {"kitti": "KITTI road", "bags": "bag frames", "tusimple": "TuSimple",
            "culane": "CULane"}
    only = None
    if a.only:
        only = {s.strip() for s in a.only.split(",") if s.strip()}
        unknown = only - set(sets)
        if unknown:
            p.error(f"--only: unknown set(s) {', '.join(sorted(unknown))}; "
                    f"choose of {', '.join(sets)}")
        only = {sets[s] for s in only}

    import torch
    torch.set_num_threads(2)
    tmp = tempfile.TemporaryDirectory(prefix="bench_eval_")
    out = Path(a.out) if a.out else Path(tmp.name)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for name, root, make in (("KITTI road", KITTI, kitti_rows),
                             ("bag frames", BAGS, None),
                             ("TuSimple", TUSIMPLE, tusimple_rows),
                             ("CULane", CULANE, culane_rows)):
        if only is not None and name not in only:
            continue
        if not root.exists():
            print(f"{name}: {root} absent, skipped")
            continue
        pictures = Path(a.pictures) if a.pictures else None
        rows += bag_rows(out, pictures) if make is None else \
            kitti_rows(out, pictures) if make is kitti_rows else make(out)
    print("\n" + table(rows))
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
