"""Lane label readers: CULane ``.lines.txt``, TuSimple masks and JSON, KITTI road ego-lane
masks, synthetic ``labels.jsonl``.

Every reader returns lanes as polylines in image pixels, one ``(N, 2)`` float array of
``x, y`` per lane, ordered bottom-up (decreasing ``y``). The ego lanes are the lane
markings immediately left and right of the image centre column at the bottom row.

Example:
    >>> frames = read_labels("../shared/data/culane/06030819_0755", "culane")  # doctest: +SKIP
    >>> frames[0].lanes[0][:2]                                                  # doctest: +SKIP
    array([[362.966, 590.   ], [380.01 , 580.   ]])
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from lanetorch.errors import InputError
from lanetorch.io.image_files import imread

FORMATS = ("culane", "tusimple-masks", "tusimple-json", "kitti-road", "synthetic")
# TuSimple samples rows every 10 px (h_samples); masks are sampled the same way
MASK_ROW_STEP_PX = 10
# Points used to extrapolate a lane to the bottom row when choosing the ego lanes
EGO_FIT_POINTS = 5
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp")


@dataclass
class LabelledFrame:
    """One labelled image: ``lanes`` are (N, 2) bottom-up polylines in pixels;
    ``ego_left`` / ``ego_right`` index into ``lanes`` (``None`` when absent).
    ``image_size`` is ``(W, H)`` when the reader knows it without decoding the image.
    ``area_mask`` is the KITTI road ego-lane mask (RGB PNG) the lanes were traced from."""
    image_path: Path
    lanes: list[np.ndarray]
    ego_left: int | None
    ego_right: int | None
    image_size: tuple[int, int] | None = None
    area_mask: Path | None = None


def read_text(path: Path, what: str) -> str:
    """A label file's text; :class:`InputError` naming it if unreadable or not UTF-8."""
    try:
        if path.is_dir():
            raise InputError(f"{path}: is a folder, expected a {what}")
        if path.exists() and not path.is_file():
            raise InputError(f"{path}: not a regular file, expected a {what}")
        return path.read_bytes().decode("utf-8-sig")
    except OSError as exc:
        raise InputError(f"{path}: cannot read {what}: {exc.strerror}") from exc
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not a {what} (not UTF-8 text: {exc.reason} at byte "
                         f"{exc.start})") from exc


def _bottom_up(points: np.ndarray) -> np.ndarray:
    order = np.argsort(-points[:, 1], kind="stable")
    return points[order]


def read_culane_lines(path: str | Path) -> list[np.ndarray]:
    """Read a CULane ``.lines.txt``: one lane per line of ``x y`` pairs -> list of (N, 2)."""
    path = Path(path)
    text = read_text(path, "CULane label")
    lanes = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        fields = line.split()
        if not fields:
            continue
        try:
            values = np.array([float(v) for v in fields], dtype=np.float64)
        except ValueError as exc:
            raise InputError(f"{path}: line {lineno}: not a list of numbers") from exc
        if len(values) % 2 or not np.all(np.isfinite(values)):
            raise InputError(f"{path}: line {lineno}: expected finite x y pairs, "
                             f"got {len(values)} numbers")
        pts = values.reshape(-1, 2)
        if len(pts) >= 2:  # a single point is not a lane
            lanes.append(_bottom_up(pts))
    return lanes


def _read_grey(path: Path, what: str) -> np.ndarray:
    if not path.is_file():
        raise InputError(f"{path}: {what} is missing")
    img = imread(path, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InputError(f"{path}: cannot decode {what}")
    if img.ndim == 3:
        img = img[..., 0]  # grey masks are sometimes saved with 3 equal channels
    return img


def read_tusimple_masks(instance_png: str | Path,
                        binary_png: str | Path | None = None) -> list[np.ndarray]:
    """One polyline per grey value of a TuSimple instance mask.

    Each lane's x is the mean column of its pixels on rows ``y = k * 10`` (as TuSimple's
    ``h_samples``); when ``binary_png`` is given only pixels set there count. Lanes are
    ordered by their x at the lowest sampled row, left to right.
    """
    instance_png = Path(instance_png)
    inst = _read_grey(instance_png, "instance mask")
    if binary_png is not None:
        binary = _read_grey(Path(binary_png), "binary mask")
        if binary.shape != inst.shape:
            raise InputError(f"{binary_png}: size {binary.shape[::-1]} differs from instance "
                             f"mask {instance_png} {inst.shape[::-1]}")
        inst = np.where(binary > 0, inst, 0)
    h = inst.shape[0]
    rows = np.arange((h - 1) // MASK_ROW_STEP_PX * MASK_ROW_STEP_PX, -1, -MASK_ROW_STEP_PX)
    sampled = inst[rows]
    cols = np.arange(inst.shape[1], dtype=np.float64)
    lanes = []
    for value in np.unique(sampled):
        if value == 0:
            continue
        hit = sampled == value
        count = hit.sum(axis=1)
        keep = count > 0
        if keep.sum() < 2:
            continue
        x = (hit * cols).sum(axis=1)[keep] / count[keep]
        lanes.append(np.stack([x, rows[keep].astype(np.float64)], axis=1))
    lanes.sort(key=lambda p: p[0, 0])
    return lanes


def ego_indices(lanes: list[np.ndarray], image_width: float,
                image_height: float | None = None) -> tuple[int | None, int | None]:
    """Indices of the lanes immediately left and right of the centre column at the bottom.

    Each lane is extrapolated linearly (from its lowest few points) to the bottom row
    ``image_height`` (default: the lowest labelled row of any lane).
    """
    if not lanes:
        return None, None
    y_bottom = image_height if image_height is not None else max(p[:, 1].max() for p in lanes)
    centre = image_width / 2.0
    bottom_x = []
    for pts in lanes:
        low = pts[np.argsort(-pts[:, 1])][:EGO_FIT_POINTS]
        if len(low) >= 2 and np.ptp(low[:, 1]) > 0:
            slope, intercept = np.polyfit(low[:, 1], low[:, 0], 1)
            bottom_x.append(slope * y_bottom + intercept)
        else:
            bottom_x.append(low[0, 0])
    bottom_x = np.asarray(bottom_x)
    left = [i for i in range(len(lanes)) if bottom_x[i] < centre]
    right = [i for i in range(len(lanes)) if bottom_x[i] >= centre]
    ego_left = max(left, key=lambda i: bottom_x[i]) if left else None
    ego_right = min(right, key=lambda i: bottom_x[i]) if right else None
    return ego_left, ego_right


def _image_size(path: Path) -> tuple[int, int] | None:
    """(W, H) of an image, or None when it cannot be read (labels stay usable)."""
    img = imread(path, cv2.IMREAD_UNCHANGED) if path.is_file() else None
    return None if img is None else (img.shape[1], img.shape[0])


def _frame(image_path: Path, lanes: list[np.ndarray],
           image_size: tuple[int, int] | None) -> LabelledFrame:
    if image_size is None:
        image_size = _image_size(image_path)
    if image_size is None:
        raise InputError(f"{image_path}: image is missing or unreadable (needed for its size)")
    left, right = ego_indices(lanes, image_size[0], image_size[1])
    return LabelledFrame(image_path, lanes, left, right, image_size)


def _read_culane(root: Path) -> list[LabelledFrame]:
    files = sorted(root.rglob("*.lines.txt")) if root.is_dir() else [root]
    if not files:
        raise InputError(f"{root}: no CULane .lines.txt files found")
    frames = []
    size = None  # CULane frames of one set share a size; decode one image, not all
    for f in files:
        stem = f.name[: -len(".lines.txt")]
        image = next((f.with_name(stem + s) for s in IMAGE_SUFFIXES
                      if f.with_name(stem + s).is_file()), f.with_name(stem + ".jpg"))
        if size is None:
            size = _image_size(image)
        frames.append(_frame(image, read_culane_lines(f), size))
    return frames


def _read_tusimple_masks(root: Path) -> list[LabelledFrame]:
    inst_dir, bin_dir, img_dir = (root / "gt_instance_image", root / "gt_binary_image",
                                  root / "image")
    if not inst_dir.is_dir():
        raise InputError(f"{root}: expected a folder with image/, gt_instance_image/ "
                         "(and optionally gt_binary_image/)")
    files = sorted(p for p in inst_dir.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise InputError(f"{inst_dir}: no instance masks found")
    frames = []
    for inst in files:
        binary = bin_dir / inst.name
        lanes = read_tusimple_masks(inst, binary if binary.is_file() else None)
        image = next((img_dir / (inst.stem + s) for s in IMAGE_SUFFIXES
                      if (img_dir / (inst.stem + s)).is_file()), img_dir / inst.name)
        h, w = _read_grey(inst, "instance mask").shape[:2]
        frames.append(_frame(image, lanes, (w, h)))
    return frames


def _json_lines(path: Path) -> list[tuple[int, dict]]:
    if not path.exists():
        raise InputError(f"{path}: no such file")
    text = read_text(path, "JSON lines label file")
    out = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            obj = json.loads(line)
        except RecursionError as exc:
            raise InputError(f"{path}: line {lineno}: JSON nested too deeply") from exc
        except ValueError as exc:
            raise InputError(f"{path}: line {lineno}: not valid JSON: "
                             f"{getattr(exc, 'msg', exc)}") from exc
        if not isinstance(obj, dict):
            raise InputError(f"{path}: line {lineno}: expected a JSON object")
        out.append((lineno, obj))
    return out


def _read_tusimple_json(root: Path) -> list[LabelledFrame]:
    files = sorted(root.glob("*.json")) if root.is_dir() else [root]
    if not files:
        raise InputError(f"{root}: no TuSimple .json label files found")
    frames = []
    size = None
    for f in files:
        for lineno, obj in _json_lines(f):
            try:
                h_samples = np.asarray(obj["h_samples"], dtype=np.float64)
                raw_file = str(obj["raw_file"])
                lanes_x = [np.asarray(x, dtype=np.float64) for x in obj["lanes"]]
            except (KeyError, TypeError, ValueError, OverflowError) as exc:
                raise InputError(f"{f}: line {lineno}: expected lanes, h_samples and "
                                 f"raw_file ({exc})") from exc
            lanes = []
            for x in lanes_x:
                if x.shape != h_samples.shape:
                    raise InputError(f"{f}: line {lineno}: a lane has {len(x)} x values for "
                                     f"{len(h_samples)} h_samples")
                valid = x >= 0  # TuSimple marks rows without the lane by -2
                if valid.sum() >= 2:
                    lanes.append(_bottom_up(np.stack([x[valid], h_samples[valid]], axis=1)))
            image = f.parent / raw_file
            if size is None:
                size = _image_size(image) or (1280, 720)  # TuSimple's fixed size
            frames.append(_frame(image, lanes, size))
    return frames


def _read_synthetic(root: Path) -> list[LabelledFrame]:
    path = root / "labels.jsonl" if root.is_dir() else root
    frames = []
    for lineno, obj in _json_lines(path):
        try:
            image = path.parent / str(obj["image"])
            entries = obj["lanes"]
            lanes, roles = [], []
            for lane in entries:
                pts = np.asarray(lane["points_px"], dtype=np.float64).reshape(-1, 2)
                if not np.isfinite(pts).all():
                    raise ValueError("points_px contain NaN or infinity")
                if len(pts) >= 2:
                    lanes.append(_bottom_up(pts))
                    roles.append(lane.get("role", "other"))
            size = obj.get("image_size")
            size = tuple(int(v) for v in size) if size else _image_size(image)
            if size is not None and (len(size) != 2 or min(size) < 1):
                raise ValueError(f"image_size {obj.get('image_size')!r} is not [W, H]")
        except (KeyError, TypeError, ValueError, AttributeError, IndexError,
                OverflowError) as exc:
            raise InputError(f"{path}: line {lineno}: expected image and lanes with "
                             f"points_px ({exc})") from exc
        left = roles.index("ego_left") if "ego_left" in roles else None
        right = roles.index("ego_right") if "ego_right" in roles else None
        frames.append(LabelledFrame(image, lanes, left, right, size))
    if not frames:
        raise InputError(f"{path}: no labelled frames")
    return frames


# KITTI road ground truth colours (RGB): the ego lane (or road) and "not"; black pixels are
# not evaluated
KITTI_EGO_RGB = (255, 0, 255)
KITTI_NOT_RGB = (255, 0, 0)
# a traced border needs this many rows to be a lane (the far tip of the area is a few px)
KITTI_MIN_BORDER_ROWS = 3
# the annotation's lower edge cuts the area's lowest rows at a slant over up to this many rows
KITTI_CUT_ROWS = 30


def kitti_area_masks(mask_png: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(ego, valid) (H, W) bool masks of a KITTI road ``gt_image_2`` PNG: magenta is the ego
    lane, black is not evaluated."""
    path = Path(mask_png)
    if not path.is_file():
        raise InputError(f"{path}: KITTI road mask is missing")
    bgr = imread(path, cv2.IMREAD_COLOR)
    if bgr is None:
        raise InputError(f"{path}: cannot decode KITTI road mask")
    r, g, b = bgr[..., 2], bgr[..., 1], bgr[..., 0]
    ego = (r > 127) & (b > 127) & (g < 128)
    valid = (r > 127) | (g > 127) | (b > 127)
    return ego, valid


def _widest_run(cols: np.ndarray) -> tuple[int, int]:
    """First and last column of the widest run of sorted columns (a gap of more than 2 px
    starts a new run)."""
    cuts = np.flatnonzero(np.diff(cols) > 2)
    starts = np.r_[cols[0], cols[cuts + 1]]
    ends = np.r_[cols[cuts], cols[-1]]
    k = int(np.argmax(ends - starts))
    return int(starts[k]), int(ends[k])


def kitti_ego_borders(ego: np.ndarray, row_step_px: int = MASK_ROW_STEP_PX
                      ) -> list[np.ndarray]:
    """The ego-lane area's left and right borders as bottom-up polylines (N, 2).

    On every ``row_step_px``-th row (from the area's lowest full row up, and on its top
    row) the border is the first and last ego pixel of the row's widest run, so a car or a
    sign inside the area does not split it. The area's lowest rows are often cut by the
    annotation's lower edge, at a slant: a row narrower than 98 % of the widest
    row within :data:`KITTI_CUT_ROWS` above it is such a cut, not the lane's width, and
    the borders start above the cut. Rows where the area touches the image's side are
    left out: there the border is the frame's edge, not the lane's. Returns [] or
    [left, right].
    """
    h, w = ego.shape
    left, right = [], []
    rows_with = np.flatnonzero(ego.sum(axis=1) >= 2)
    if len(rows_with) == 0:
        return []
    runs = {int(y): _widest_run(np.flatnonzero(ego[y])) for y in rows_with}
    width = np.full(h, -1)
    for y, (x0, x1) in runs.items():
        width[y] = x1 - x0
    # the lowest row that is not cut: as wide as the area a little above it
    bottom, top = int(rows_with[-1]), int(rows_with[0])
    while bottom > top:
        above = width[max(top, bottom - KITTI_CUT_ROWS):bottom]
        if width[bottom] >= 0.98 * above.max(initial=0):
            break
        bottom -= 1
    # every row_step_px-th row from there up, and the top row
    rows = list(range(bottom, top - 1, -row_step_px))
    if rows[-1] != top:
        rows.append(top)
    for y in rows:
        if y not in runs:
            continue
        x0, x1 = runs[y]
        if x0 > 0:
            left.append((x0 - 0.5, float(y)))
        if x1 < w - 1:
            right.append((x1 + 0.5, float(y)))
    borders = [np.asarray(b, dtype=np.float64).reshape(-1, 2) for b in (left, right)]
    if min(len(b) for b in borders) < KITTI_MIN_BORDER_ROWS:
        return []
    return borders


def _read_kitti_road(root: Path) -> list[LabelledFrame]:
    """KITTI road devkit layout: ``[training/]image_2/um_NNNNNN.png`` with
    ``[training/]gt_image_2/um_lane_NNNNNN.png``."""
    base = root / "training" if (root / "training" / "gt_image_2").is_dir() else root
    gt_dir, img_dir = base / "gt_image_2", base / "image_2"
    if not gt_dir.is_dir():
        raise InputError(f"{root}: expected the KITTI road layout training/image_2/ and "
                         "training/gt_image_2/ (um_lane_NNNNNN.png ego-lane masks)")
    files = sorted(gt_dir.glob("*_lane_*.png"))
    if not files:
        raise InputError(f"{gt_dir}: no ego-lane masks (*_lane_NNNNNN.png) found")
    frames = []
    for gt in files:
        category, _, number = gt.stem.partition("_lane_")
        image = img_dir / f"{category}_{number}.png"
        ego, _ = kitti_area_masks(gt)
        borders = kitti_ego_borders(ego)
        h, w = ego.shape
        frames.append(LabelledFrame(image, borders, 0 if borders else None,
                                    1 if borders else None, (w, h), area_mask=gt))
    return frames


def read_labels(path: str | Path, fmt: str) -> list[LabelledFrame]:
    """Read every labelled frame under ``path`` in format ``fmt`` (see :data:`FORMATS`)."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: label path does not exist")
    readers = {"culane": _read_culane, "tusimple-masks": _read_tusimple_masks,
               "tusimple-json": _read_tusimple_json, "kitti-road": _read_kitti_road,
               "synthetic": _read_synthetic}
    if fmt not in readers:
        raise InputError(f"{path}: unknown label format {fmt!r}; expected one of "
                         f"{', '.join(FORMATS)}")
    return readers[fmt](path)
