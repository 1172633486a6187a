"""``lanetorch eval``: score a ``lanes.jsonl`` against labelled frames.

Writes ``eval_frames.csv`` (one row per labelled frame), ``eval_summary.json`` (TuSimple
accuracy / FP / FN and CULane precision / recall / F1, for the ego lanes and for all lanes)
and ``eval_worst.png`` (the worst frames with labels and predictions drawn).
"""

from __future__ import annotations

import csv
import io
import json
import sys
from pathlib import Path

from lanetorch.cli import types
from lanetorch.errors import InputError
from lanetorch.io.atomic import atomic_path, atomic_write_text, prepare_output_folder
from lanetorch.io.progress import Progress

# lanetorch.io.labels.FORMATS (tested equal); the readers load OpenCV, so they are
# imported in run(): `lanetorch eval --help` must not load it
FORMATS = ("culane", "tusimple-masks", "tusimple-json", "kitti-road", "synthetic")

HELP = ("score lane predictions (lanes.jsonl) against CULane / TuSimple / KITTI road / "
        "synthetic labels")


def add_arguments(p) -> None:
    p.add_argument("--pred", required=True, help="lanes.jsonl written by `lanetorch detect`")
    p.add_argument("--labels", required=True,
                   help="labels: a CULane folder, a TuSimple mask folder (image/, "
                        "gt_instance_image/), a TuSimple label .json, a KITTI road folder "
                        "(training/image_2, training/gt_image_2) or a synthetic folder")
    p.add_argument("--format", required=True, choices=FORMATS, help="label format")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="output folder (default: an 'eval' folder beside --pred)")
    p.add_argument("--worst", type=types.WORST_FRAMES, default=6, metavar="N",
                   help="frames in the worst-frames picture (0: no picture)")
    p.add_argument("--only-predicted", action="store_true",
                   help="score only the labelled frames that have a prediction record "
                        "(when detect ran on a subset)")
    p.add_argument("--tile-width", type=types.TILE_WIDTH_PX, default=640, metavar="PX",
                   help="width in pixels of each frame in the worst-frames picture")
    p.add_argument("--pred-size", default=None, metavar="WxH",
                   help="only when detect ran on resized copies of the labelled images: "
                        "the size of those copies; the points are scaled from it to each "
                        "labelled image. Not for detect --resize, whose points are already "
                        "in the input images' pixels")


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError as exc:
        raise InputError(f"--pred-size: expected WxH such as 1242x375, got {text!r}") from exc
    if not (1 <= w <= 16384 and 1 <= h <= 16384):
        raise InputError(f"--pred-size: expected sizes from 1 to 16384, got {text!r}")
    return w, h


def _table(summary: dict) -> str:
    ts, cu = summary["tusimple"], summary["culane"]
    lines = ["              TuSimple acc    FP     FN  |  CULane P     R     F1"]
    for k in ("ego", "all"):
        t, c = ts[k], cu[k]
        acc = "  n/a" if t["accuracy"] is None else f"{t['accuracy']:.3f}"
        fp = "  n/a" if t["fp"] is None else f"{t['fp']:.3f}"
        fn = "  n/a" if t["fn"] is None else f"{t['fn']:.3f}"
        lines.append(f"  {k:4s} lanes      {acc}  {fp}  {fn}  |  {c['precision']:.3f}  "
                     f"{c['recall']:.3f}  {c['f1']:.3f}")
    k = summary.get("kitti_road")
    if k:
        lines.append(f"  KITTI road ego-lane area ({k['frames_with_lanes']} of {k['frames']} "
                     "frames with lanes)")
        lines.append("                  precision  recall  F      IoU")
        for view in ("image", "bev"):
            v = k[view]
            lines.append(f"    {view:5s}           {v['precision']:.3f}      {v['recall']:.3f}"
                         f"   {v['f']:.3f}  {v['iou']:.3f}")
    e = summary["ego_x_error_px"]
    if e["mean"] is not None:
        lines.append(f"  ego lane x error: mean {e['mean']:.1f} px, median {e['median']:.1f} px "
                     f"({e['frames']} frames)")
    return "\n".join(lines)


def run(args) -> int:
    from lanetorch.evaluation.evaluate import (
        evaluate,
        pair_records,
        read_predictions,
        scale_records,
    )
    from lanetorch.evaluation.worst_frames import worst_frames_image
    from lanetorch.io.image_files import imwrite
    from lanetorch.io.labels import read_labels

    try:
        frames = read_labels(args.labels, args.format)
        records = read_predictions(args.pred)
        if args.only_predicted:
            paired = pair_records(records, frames, args.pred)
            frames = [f for f, r in zip(frames, paired, strict=True) if r is not None]
        if args.pred_size:
            records = scale_records(records, _size(args.pred_size), frames)
        out = Path(args.out) if args.out else Path(args.pred).parent / "eval"
        prepare_output_folder(out)
        with Progress(len(frames), "eval") as bar:
            result = evaluate(records, frames, args.pred, progress=bar)
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    summary = dict(result.summary, pred=str(args.pred), labels=str(args.labels),
                   format=args.format, pred_size=args.pred_size)
    rows = [s.row() for s in result.frames]
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]) if rows else ["frame"])
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(out / "eval_frames.csv", buf.getvalue())
    atomic_write_text(out / "eval_summary.json", json.dumps(summary, indent=2) + "\n")
    picture = worst_frames_image(result.frames, frames, pair_records(records, frames, args.pred),
                                 args.worst, max(160, args.tile_width)) \
        if args.worst > 0 else None
    if picture is not None:
        with atomic_path(out / "eval_worst.png") as tmp:
            if not imwrite(tmp, picture, ".png"):
                print(f"error: {out / 'eval_worst.png'}: cannot write", file=sys.stderr)
                return 1
    print(_table(summary))
    print(f"{summary['frames']} labelled frames, {summary['frames_with_prediction']} with a "
          f"prediction record; wrote {out}/eval_summary.json, eval_frames.csv"
          + (", eval_worst.png" if picture is not None else ""))
    return 0
