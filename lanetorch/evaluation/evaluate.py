"""Pair a ``lanes.jsonl`` with labelled frames and score every frame and the whole set.

Each frame is scored twice: on **all lanes** (every labelled lane against the detector's
left and right lanes) and on the **ego lanes** (the labelled lanes either side of the
vehicle against the detector's left and right). The detector reports two lanes, so
all-lane recall is at most 2 / n_labels per frame; the ego figures are the like-for-like
ones.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lanetorch.errors import InputError
from lanetorch.evaluation import culane, kitti_road, tusimple
from lanetorch.io.labels import LabelledFrame, kitti_area_masks

# Predicted points come every 10 image rows; a label row within half a step of the
# prediction's end is taken as covered (CULane's bottom label row is y = H, one past the
# last image row).
PRED_REACH_PX = 5.0
# predicted points further than this from the image origin are not pixel positions
MAX_POINT_PX = 1e6


@dataclass
class FrameScore:
    """Scores of one frame (see :func:`score_frame`)."""
    index: int
    image: str
    source: str | None
    n_label: int
    n_pred: int
    ts_all: tusimple.TuSimpleScore
    ts_ego: tusimple.TuSimpleScore | None
    cu_all: culane.CULaneCounts
    cu_ego: culane.CULaneCounts
    ego_x_error_px: float | None  # mean |x_pred - x_label| over ego rows both cover
    kitti: kitti_road.KittiFrameScore | None = None  # ego-lane area (KITTI road labels)

    def row(self) -> dict:
        def r(v):
            return None if v is None else round(float(v), 4)
        extra = self.kitti.row() if self.kitti is not None else {}
        return {**self._row(r), **extra}

    def _row(self, r) -> dict:
        return {
            "frame": self.index, "image": self.image, "pred_source": self.source,
            "n_label": self.n_label, "n_pred": self.n_pred,
            "tusimple_acc_all": r(self.ts_all.accuracy), "tusimple_fp_all": r(self.ts_all.fp),
            "tusimple_fn_all": r(self.ts_all.fn),
            "tusimple_acc_ego": r(self.ts_ego.accuracy) if self.ts_ego else None,
            "tusimple_fp_ego": r(self.ts_ego.fp) if self.ts_ego else None,
            "tusimple_fn_ego": r(self.ts_ego.fn) if self.ts_ego else None,
            "culane_tp_all": self.cu_all.tp, "culane_fp_all": self.cu_all.fp,
            "culane_fn_all": self.cu_all.fn,
            "culane_tp_ego": self.cu_ego.tp, "culane_fp_ego": self.cu_ego.fp,
            "culane_fn_ego": self.cu_ego.fn,
            "ego_x_error_px": r(self.ego_x_error_px),
        }


@dataclass
class Evaluation:
    frames: list[FrameScore]
    summary: dict = field(default_factory=dict)


def read_predictions(path: str | Path) -> list[dict]:
    """Records of a ``lanes.jsonl`` (one JSON object per frame)."""
    path = Path(path)
    try:
        if path.is_dir():
            raise InputError(f"{path}: is a folder; give the lanes.jsonl inside it")
        if path.exists() and not path.is_file():
            raise InputError(f"{path}: not a regular file")
        text = path.read_bytes().decode("utf-8-sig")
    except OSError as exc:
        raise InputError(f"{path}: cannot read predictions: {exc.strerror}") from exc
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not a lanes.jsonl (not UTF-8 text: {exc.reason} at byte "
                         f"{exc.start}); give the lanes.jsonl that `lanetorch detect` wrote"
                         ) from exc
    records = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except RecursionError as exc:
            raise InputError(f"{path}: line {lineno}: JSON nested too deeply") from exc
        except ValueError as exc:
            raise InputError(f"{path}: line {lineno}: not valid JSON: "
                             f"{getattr(exc, 'msg', exc)}") from exc
        if not isinstance(rec, dict):
            raise InputError(f"{path}: line {lineno}: expected a JSON object")
        if rec.get("source") is not None and not isinstance(rec["source"], str):
            raise InputError(f"{path}: line {lineno}: 'source' must be a path string")
        frame = rec.get("frame")
        if frame is not None and (isinstance(frame, bool) or not isinstance(frame, int)):
            raise InputError(f"{path}: line {lineno}: 'frame' must be an integer")
        for side in ("left", "right"):
            lane = rec.get(side)
            if lane is None:
                continue
            try:
                pts = np.asarray(lane["points"], dtype=np.float64).reshape(-1, 2)
            except (KeyError, TypeError, ValueError, IndexError, OverflowError) as exc:
                raise InputError(f"{path}: line {lineno}: '{side}' needs 'points' "
                                 "[[x, y], ...]") from exc
            if not np.all(np.isfinite(pts)):
                raise InputError(f"{path}: line {lineno}: '{side}' points contain NaN")
            if pts.size and np.abs(pts).max() > MAX_POINT_PX:
                raise InputError(f"{path}: line {lineno}: '{side}' points lie more than "
                                 f"{MAX_POINT_PX:g} px from the image: not pixel positions")
        records.append(rec)
    if not records:
        raise InputError(f"{path}: no prediction records")
    return records


def scale_records(records: list[dict], pred_size: tuple[int, int],
                  frames: list[LabelledFrame]) -> list[dict]:
    """Copies of ``records`` with points taken from a ``pred_size`` (W, H) pixel grid to each
    paired labelled frame's size (``eval --pred-size``). For predictions made on resized
    copies of the labelled images: ``pred_size`` is the copies' size. Not for
    ``detect --resize``, which writes points in the pixels of the images it read (the
    labelled ones), so they need no scaling. Records are paired first
    (see :func:`pair_records`)."""
    paired = pair_records(records, frames)
    out = []
    for rec, fr in zip(paired, frames, strict=True):
        if rec is None:
            continue
        if fr.image_size is None:
            raise InputError(f"{fr.image_path}: image size unknown, cannot rescale predictions")
        sx, sy = fr.image_size[0] / pred_size[0], fr.image_size[1] / pred_size[1]
        new = dict(rec)
        for side in ("left", "right"):
            if rec.get(side) is not None:
                pts = np.asarray(rec[side]["points"], dtype=np.float64).reshape(-1, 2)
                new[side] = dict(rec[side], points=(pts * [sx, sy]).tolist())
        out.append(new)
    return out


def prediction_lanes(record: dict | None) -> dict[str, np.ndarray]:
    """``{"left": (N, 2), "right": (N, 2)}`` of a record; absent lanes are left out."""
    out = {}
    for side in ("left", "right"):
        lane = (record or {}).get(side)
        if lane is not None:
            pts = np.asarray(lane["points"], dtype=np.float64).reshape(-1, 2)
            if len(pts) >= 2:
                out[side] = pts
    return out


def _common_suffix(a: tuple[str, ...], b: tuple[str, ...]) -> int:
    n = 0
    while n < min(len(a), len(b)) and a[-1 - n] == b[-1 - n]:
        n += 1
    return n


def _stream_source(source: str) -> bool:
    """A record from a video or a bag: its frame is named by its number, not a file."""
    from lanetorch.io.inputs import VIDEO_EXTENSIONS

    head = source.split(" message ")[0]
    return Path(head).suffix.lower() in VIDEO_EXTENSIONS | {".bag"} or " message " in source


def pair_records(records: list[dict], frames: list[LabelledFrame],
                 pred_path: str | Path = "<predictions>") -> list[dict | None]:
    """The record of each labelled frame (``None`` when it has none), by frame name.

    A record from an image names it in ``source``: it pairs with the labelled frame whose
    image shares the longest tail of folder/file names with it (at least the file name;
    extensions may differ, as when frames were re-encoded). A record from a video or a bag
    names its frame by number (``frame``): it pairs with the labelled image of that number
    (``000042.png``; one video or bag per ``lanes.jsonl``). Records are never paired by
    their order: when no record names any labelled frame, :class:`InputError`.
    """
    def key(p: str | Path) -> tuple[str, ...]:
        parts = Path(p).parts
        return (*parts[:-1], Path(parts[-1]).stem) if parts else ()

    if not frames:
        raise InputError(f"{pred_path}: there are no labelled frames to pair predictions with")
    by_name: dict[str, list[int]] = {}
    by_number: dict[int, int] = {}
    streams = set()
    rec_keys = []
    for i, rec in enumerate(records):
        source = rec.get("source") if isinstance(rec.get("source"), str) else ""
        if source and _stream_source(source):
            streams.add(source.split(" message ")[0])
            if isinstance(rec.get("frame"), int):
                by_number.setdefault(rec["frame"], i)
            rec_keys.append(())
            continue
        k = key(source) if source else ()
        rec_keys.append(k)
        if k:
            by_name.setdefault(k[-1], []).append(i)
    if len(streams) > 1:
        by_number = {}  # several videos' frame numbers say nothing about which frame
    paired: list[dict | None] = []
    hits = 0
    for fr in frames:
        fk = key(fr.image_path)
        cands = by_name.get(fk[-1], []) if fk else []
        if cands:
            best = max(cands, key=lambda i: _common_suffix(rec_keys[i], fk))
            paired.append(records[best])
            hits += 1
        elif fk and fk[-1].isdigit() and int(fk[-1]) in by_number:
            paired.append(records[by_number[int(fk[-1])]])
            hits += 1
        else:
            paired.append(None)
    if hits == 0:
        example = next((r.get("source") for r in records if r.get("source")), None)
        said = f"records name e.g. {example!r}" if example else "records name no source"
        extra = " (frame numbers of several videos or bags cannot be told apart)" \
            if len(streams) > 1 else ""
        raise InputError(f"{pred_path}: no prediction record names any labelled frame "
                         f"({said}; labelled frames are e.g. {str(frames[0].image_path)!r})"
                         f"{extra}, so predictions cannot be paired with labels")
    return paired


def _frame_rows(frame: LabelledFrame, lanes: list[np.ndarray]) -> np.ndarray:
    ys = np.unique(np.concatenate([np.round(p[:, 1]) for p in lanes])) if lanes else np.zeros(0)
    return ys[::-1]


def score_frame(index: int, frame: LabelledFrame, record: dict | None) -> FrameScore:
    """Score one labelled frame against its prediction record (``None``: nothing found)."""
    if frame.image_size is None:
        raise InputError(f"{frame.image_path}: image size unknown")
    w, _ = frame.image_size
    preds = prediction_lanes(record)
    pred_list = list(preds.values())
    ys = _frame_rows(frame, frame.lanes)
    thresh = tusimple.scaled_threshold_px(w)

    def xs_pred(pts):
        return tusimple.sample_lane(pts, ys, reach_px=PRED_REACH_PX)

    label_xs = [tusimple.sample_lane(g, ys) for g in frame.lanes]
    ts_all = tusimple.score_frame([xs_pred(p) for p in pred_list], label_xs, ys, thresh)
    ego_idx = [i for i in (frame.ego_left, frame.ego_right) if i is not None]
    ego_labels = [frame.lanes[i] for i in ego_idx]
    ts_ego = (tusimple.score_frame([xs_pred(p) for p in pred_list],
                                   [label_xs[i] for i in ego_idx], ys, thresh)
              if ego_idx else None)
    cu_all = culane.count_frame(pred_list, frame.lanes, frame.image_size)
    cu_ego = culane.count_frame(pred_list, ego_labels, frame.image_size)

    errors = []
    for side, idx in (("left", frame.ego_left), ("right", frame.ego_right)):
        if idx is None or side not in preds:
            continue
        p, g = xs_pred(preds[side]), label_xs[idx]
        both = (p >= 0) & (g >= 0)
        errors.extend(np.abs(p[both] - g[both]))
    kitti = None
    if frame.area_mask is not None:
        ego, valid = kitti_area_masks(frame.area_mask)
        kitti = kitti_road.score_frame(record, ego, valid)
    return FrameScore(
        index=index, image=str(frame.image_path),
        source=(record or {}).get("source"), n_label=len(frame.lanes), n_pred=len(pred_list),
        ts_all=ts_all, ts_ego=ts_ego, cu_all=cu_all, cu_ego=cu_ego,
        ego_x_error_px=float(np.mean(errors)) if errors else None, kitti=kitti)


def _mean(values) -> float | None:
    v = [x for x in values if x is not None]
    return round(float(np.mean(v)), 4) if v else None


def summarise(scores: list[FrameScore]) -> dict:
    """Set-level figures: TuSimple rates averaged over frames with labelled lanes (the
    official script averages over its test frames, which always have lanes), CULane
    counts summed over all frames then turned into precision / recall / F1."""
    def ts(select):
        chosen = [s for s in (select(f) for f in scores) if s is not None and s.n_label]
        return {"accuracy": _mean(s.accuracy for s in chosen),
                "fp": _mean(s.fp for s in chosen), "fn": _mean(s.fn for s in chosen),
                "frames": len(chosen)}

    def cu(select):
        total = culane.CULaneCounts()
        for f in scores:
            total = total + select(f)
        return {"tp": total.tp, "fp": total.fp, "fn": total.fn,
                "precision": round(total.precision, 4), "recall": round(total.recall, 4),
                "f1": round(total.f1, 4)}

    errs = [f.ego_x_error_px for f in scores if f.ego_x_error_px is not None]
    kitti = [f.kitti for f in scores if f.kitti is not None]
    extra = {"kitti_road": kitti_road.summarise(kitti)} if kitti else {}
    return {**extra,
        "frames": len(scores),
        "frames_with_prediction": sum(1 for f in scores if f.source is not None or f.n_pred),
        "frames_with_lanes_predicted": sum(1 for f in scores if f.n_pred),
        "tusimple": {"all": ts(lambda f: f.ts_all), "ego": ts(lambda f: f.ts_ego)},
        "culane": {"all": cu(lambda f: f.cu_all), "ego": cu(lambda f: f.cu_ego)},
        "ego_x_error_px": {"mean": _mean(errs),
                           "median": round(float(np.median(errs)), 4) if errs else None,
                           "frames": len(errs)},
    }


def evaluate(records: list[dict], frames: list[LabelledFrame],
             pred_path: str | Path = "<predictions>", progress=None) -> Evaluation:
    """Score every labelled frame; ``progress`` (optional) gets ``update()`` per frame."""
    paired = pair_records(records, frames, pred_path)
    scores = []
    for i, (fr, rec) in enumerate(zip(frames, paired, strict=True)):
        scores.append(score_frame(i, fr, rec))
        if progress is not None:
            progress.update()
    summary = summarise(scores)
    if frames and frames[0].image_size:
        w = frames[0].image_size[0]
        summary["settings"] = {
            "tusimple_pixel_thresh_px": round(tusimple.scaled_threshold_px(w), 3),
            "tusimple_match_accuracy": tusimple.MATCH_ACCURACY,
            "culane_lane_width_px": culane.lane_width_px(w),
            "culane_iou_threshold": culane.IOU_THRESHOLD,
            "matching": "hungarian (max summed IoU)"}
    return Evaluation(scores, summary)


def badness(score: FrameScore) -> tuple[int, float, int]:
    """Sort key (larger is worse) for the worst-frames picture: frames with a prediction
    first (a wrong lane drawn shows more than none), then low ego accuracy, then more
    CULane errors."""
    acc = score.ts_ego.accuracy if score.ts_ego is not None else math.inf
    return int(score.n_pred > 0), -acc, score.cu_ego.fp + score.cu_ego.fn
