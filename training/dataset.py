"""Labelled frames for fitting: features, lane masks, ego polylines and, for synthetic
frames, the ground truth on the road plane.

Formats: ``synthetic`` (``labels.jsonl`` of ``lanetorch synth``, with exact per-pixel lane
masks and metric lane curves), ``culane`` (``.lines.txt`` polylines), ``tusimple-masks``
(``gt_instance_image``) and ``kitti-road`` (the ego-lane area's borders). For polyline
labels the lane mask is the polyline drawn with a width that grows towards the bottom of
the image, as markings do.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from lanetorch.checkpoint import Checkpoint
from lanetorch.errors import InputError
from lanetorch.io.frames import bgr_to_tensor, read_image
from lanetorch.io.image_files import imread
from lanetorch.io.labels import read_labels
from lanetorch.threshold.marking import checkpoint_windows
from lanetorch.threshold.roi import roi_mask
from training.features import compute_features

FORMATS = ("synthetic", "culane", "tusimple-masks", "kitti-road")
# polyline labels: marking width in px at the bottom row, per 1000 px of image width
MARKING_WIDTH_BOTTOM_PER_1000PX = 14.0
# pixels this close to a marking are neither lane nor background for the mask loss: the
# Sobel response of a marking's edge straddles its boundary
IGNORE_BAND_PX = 2


@dataclass
class FitFrame:
    """One frame ready for fitting (the image itself is not kept)."""
    source: str
    features: torch.Tensor          # (5, H, W) uint8, see training.features
    lane: torch.Tensor              # (H, W) bool: marking pixels
    care: torch.Tensor              # (H, W) bool: pixels that count in the mask loss
    ego: tuple[np.ndarray, np.ndarray] | None  # image polylines (N, 2) of ego left/right
    lane_width_m: float | None
    bev_truth: list[list[float]] | None  # X = a Z^2 + b Z + c (m) of every marking
    ego_bev: tuple[list[float], list[float]] | None  # the same for the ego left/right
    camera_truth: dict | None
    heading_rad: float | None


def _care_mask(lane: np.ndarray, roi: np.ndarray) -> np.ndarray:
    k = 2 * IGNORE_BAND_PX + 1
    near = cv2.dilate(lane.astype(np.uint8), np.ones((k, k), np.uint8)).astype(bool)
    return roi & (lane | ~near)


def _draw_polylines(lanes: list[np.ndarray], size: tuple[int, int]) -> np.ndarray:
    w, h = size
    mask = np.zeros((h, w), np.uint8)
    bottom_w = MARKING_WIDTH_BOTTOM_PER_1000PX * w / 1000.0
    for pts in lanes:
        if len(pts) < 2:
            continue
        top = pts[:, 1].min()
        for (x0, y0), (x1, y1) in zip(pts[:-1], pts[1:], strict=True):
            frac = max(0.0, ((y0 + y1) / 2 - top) / max(h - top, 1.0))
            t = max(1, int(round(1 + bottom_w * frac)))
            cv2.line(mask, (int(round(x0)), int(round(y0))), (int(round(x1)), int(round(y1))),
                     1, t, cv2.LINE_AA)
    return mask.astype(bool)


def _synthetic_entry(lab: dict) -> dict:
    """Fields of one synthetic label line that fitting uses."""
    lanes = lab["lanes"]
    roles = {ln["role"]: i for i, ln in enumerate(lanes)}
    return dict(ego=_ego([np.asarray(ln["points_px"], float) for ln in lanes],
                         roles.get("ego_left"), roles.get("ego_right")),
                width=lab.get("lane_width_m"), bev=[ln["bev_coeffs_m"] for ln in lanes],
                ego_bev=_ego([ln["bev_coeffs_m"] for ln in lanes], roles.get("ego_left"),
                             roles.get("ego_right")),
                camera=lab.get("camera"), heading=lab.get("heading_rad"))


def bev_footprint(ckpt: Checkpoint) -> np.ndarray:
    """(H, W) bool: the image pixels the bird's-eye view samples. Only these reach the lane
    head, so only these count when fitting thresholds (a car's bonnet below the view, say,
    must not pull the white band down)."""
    w, h = ckpt.image_size
    wb, hb = ckpt.bev_size
    ones = np.ones((hb, wb), np.uint8)
    return cv2.warpPerspective(ones, ckpt.bev_to_image, (w, h), flags=cv2.INTER_NEAREST) > 0


def make_fit_frame(bgr: np.ndarray, lane: np.ndarray, entry: dict, ckpt: Checkpoint,
                   source: str) -> FitFrame:
    """A :class:`FitFrame` from a BGR frame of ``ckpt.image_size``, its (H, W) bool lane
    mask and the label fields of :func:`_synthetic_entry`."""
    roi = roi_mask(ckpt.image_size, ckpt.roi)[0, 0].bool().numpy() & bev_footprint(ckpt)
    rgb = bgr_to_tensor(bgr)
    if ckpt.denoise.kind != "none":
        # the thresholds act on what the pipeline's conditioning stage hands them
        from lanetorch.conditioning.denoise import denoise
        rgb = denoise(rgb, ckpt.denoise)
    feats = compute_features(rgb, ckpt.thresholds, checkpoint_windows(ckpt))[0]
    return FitFrame(source, feats, torch.from_numpy(lane), torch.from_numpy(_care_mask(lane, roi)),
                    entry["ego"], entry["width"], entry["bev"], entry["ego_bev"],
                    entry["camera"], entry["heading"])


def render_frames(scenario, n_frames: int, seed: int, ckpt: Checkpoint,
                  conditions: dict | None = None, params: dict | None = None) -> list[FitFrame]:
    """Fit frames straight from the generator, without writing files (tests, benchmarks).
    ``scenario`` is a name or a ``synthetic_data`` scenario; ``params`` fix scene values."""
    from synthetic_data import render_sequence

    out = []
    for fr in render_sequence(scenario, n_frames=n_frames, seed=seed, conditions=conditions,
                              params=params):
        out.append(make_fit_frame(np.ascontiguousarray(fr.rgb[..., ::-1]), fr.mask > 0,
                                  _synthetic_entry(fr.label), ckpt,
                                  f"{scenario}:{seed}:{fr.label['frame']}"))
    return out


def _read_synthetic(root: Path) -> list[dict]:
    path = root / "labels.jsonl"
    if not path.is_file():
        raise InputError(f"{root}: no labels.jsonl (is this a `lanetorch synth` folder?)")
    from lanetorch.io.labels import read_text

    out = []
    for i, line in enumerate(read_text(path, "labels.jsonl").splitlines(), 1):
        if not line.strip():
            continue
        try:
            lab = json.loads(line)
        except (ValueError, RecursionError) as exc:
            raise InputError(f"{path}: line {i}: not valid JSON") from exc
        if not isinstance(lab, dict) or not isinstance(lab.get("image"), str) or \
                not isinstance(lab.get("mask"), str) or not isinstance(lab.get("lanes"), list):
            raise InputError(f"{path}: line {i}: expected an object with image, mask and "
                             "lanes (a `lanetorch synth` label)")
        out.append(lab)
    return out


def _ego(lanes_px: list[np.ndarray], left: int | None, right: int | None):
    if left is None or right is None:
        return None
    return np.asarray(lanes_px[left], float), np.asarray(lanes_px[right], float)


def load_frames(data: str | Path, fmt: str, ckpt: Checkpoint, frames: int | None = None,
                skip: int = 0, lane_width_m: float | None = None,
                progress: bool = True) -> list[FitFrame]:
    """Read up to ``frames`` labelled frames (after skipping ``skip``) for ``ckpt``'s camera.

    ``lane_width_m`` is the lane width assumed for labels that carry none (real data).
    """
    from lanetorch.io.progress import Progress

    root = Path(data)
    if fmt not in FORMATS:
        raise InputError(f"{root}: unknown label format {fmt!r}; expected {', '.join(FORMATS)}")
    entries = []
    if fmt == "synthetic":
        for i, lab in enumerate(_read_synthetic(root), 1):
            try:
                entries.append(dict(image=root / lab["image"], mask=root / lab["mask"],
                                    **_synthetic_entry(lab)))
            except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
                raise InputError(f"{root / 'labels.jsonl'}: label {i}: malformed lanes "
                                 f"({type(exc).__name__}: {exc})") from exc
    else:
        for lf in read_labels(root, fmt):
            entries.append(dict(image=lf.image_path, mask=None, polylines=lf.lanes,
                                ego=_ego(lf.lanes, lf.ego_left, lf.ego_right),
                                width=lane_width_m, bev=None, ego_bev=None, camera=None,
                                heading=None))
    entries = entries[skip:skip + frames if frames else None]
    if not entries:
        raise InputError(f"{root}: no labelled frames to fit on")
    w, h = ckpt.image_size
    out = []
    with Progress(len(entries), "load frames", enabled=None if progress else False) as bar:
        for e in entries:
            bgr = read_image(e["image"])
            sx, sy = w / bgr.shape[1], h / bgr.shape[0]
            if (sx, sy) != (1.0, 1.0):
                bgr = cv2.resize(bgr, (w, h), interpolation=cv2.INTER_AREA)
            if e["mask"] is not None:
                ids = imread(e["mask"], cv2.IMREAD_UNCHANGED)
                if ids is None:
                    raise InputError(f"{e['mask']}: cannot read lane mask")
                lane = cv2.resize(ids, (w, h), interpolation=cv2.INTER_NEAREST) > 0
            else:
                scaled = [p * [sx, sy] for p in e["polylines"]]
                lane = _draw_polylines(scaled, (w, h))
            if e["ego"] is not None:
                e["ego"] = tuple(p * [sx, sy] for p in e["ego"])
            out.append(make_fit_frame(bgr, lane, e, ckpt, str(e["image"])))
            bar.update()
    return out
