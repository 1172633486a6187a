"""The one typed, serialisable home of every pipeline parameter (checkpoint JSON).

A checkpoint is plain JSON (never pickle)::

    {"format": "lanetorch-checkpoint/1", "name": "highway",
     "image_size": [W, H], "bev_size": [W, H],
     "src_points": [[x, y] x4], "dst_points": [[x, y] x4],
     "image_to_bev": [[...] x3], "metres_per_pixel": [mx, my],
     "thresholds": {...}, "roi": [[x, y], ...], "morphology": {...},
     "line_fit": {...}, "denoise": {...}, "camera": {...} | null}

Points are ordered bottom-left, bottom-right, top-right, top-left. ``image_to_bev``
must agree with ``cv2.getPerspectiveTransform(src_points, dst_points)``; loading checks
it. Threshold bands are on the 0-255 scale of the assignment; hue is OpenCV's 0-180.

Loading validates every field by type **and range** (the bounds a real camera can have,
declared next to each dataclass field with :func:`bounds`, so a new field gets its range
by one declaration), and names the field that is wrong. ``thresholds`` and ``line_fit``
are required; ``roi`` (none: the whole frame), ``morphology`` (off), ``denoise`` (none),
``camera`` (none), ``calibration`` (none) and ``notes`` may be left out and take those
defaults. A key left out *inside* a block takes the field's default below, so that a
checkpoint written before a field existed still loads.

Example:
    >>> ckpt = load_preset("gem")
    >>> ckpt.image_size
    (640, 480)
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lanetorch.errors import InputError
from lanetorch.presets import PRESET_DIRS, preset_names, preset_path  # noqa: F401 (re-exported)

FORMAT = "lanetorch-checkpoint/1"
# no checkpoint is near this; a bigger file is something else (a video renamed .json)
MAX_FILE_BYTES = 16 * 2**20
# sizes: a real camera's frames, and bird's-eye views whose masks fit in memory
MAX_IMAGE_SIDE_PX, MAX_IMAGE_AREA_PX = 8192, 40_000_000
MAX_BEV_SIDE_PX = 4096
MIN_SIDE_PX = 16
# the homography, with both pixel grids scaled to [-1, 1]: the shipped presets are near
# 10; a near-singular warp (points almost collinear) is far above this
MAX_HOMOGRAPHY_CONDITION = 1e6
NOT_A_CHECKPOINT = "not a lanetorch checkpoint"


class CheckpointError(InputError):
    """A checkpoint file or field is malformed; the message names the file and the field."""


def bounds(min: float | None = None, max: float | None = None, *,
           min_exclusive: bool = False, odd: bool = False, choices: tuple | None = None,
           range: tuple[float, float] | None = None, increasing: bool = False) -> dict:
    """Field metadata declaring the values a checkpoint field may take, checked on load.

    ``min`` / ``max`` bound a number (or each element of a tuple); ``min_exclusive``
    makes ``min`` itself invalid; ``odd`` asks for an odd integer; ``choices`` lists the
    allowed values; ``range`` bounds both edges of a :class:`Band`; ``increasing`` asks
    a tuple to be strictly increasing (``(low, high)`` with low < high).

    Example (a field of a block; loading then refuses ``"n_windows": 0`` by name)::

        n_windows: int = field(default=9, metadata=bounds(1, 100))
    """
    spec = {"min": min, "max": max, "min_exclusive": min_exclusive, "odd": odd,
            "choices": choices, "range": range, "increasing": increasing}
    return {"bounds": {k: v for k, v in spec.items() if v is not None and v is not False}}


def _band(low: float, high: float, enabled: bool = True, scale: tuple = (0.0, 255.0)):
    """A Band field with its default and the scale its edges live on."""
    return field(default_factory=lambda: Band(low, high, enabled), metadata=bounds(range=scale))


@dataclass
class Band:
    """A pass band ``[low, high]`` on the 0-255 scale (hue: 0-180). The scale is declared
    by the field that holds the band (``metadata=bounds(range=...)``)."""
    low: float = 0.0
    high: float = 255.0
    enabled: bool = True


@dataclass
class Thresholds:
    """Gradient, marking-width and colour threshold parameters.

    ``gradient_mode``: ``"magnitude"`` (Sobel x and y), ``"x"`` (Sobel x only) or
    ``"direction"`` (the magnitude band AND a direction band in radians).
    ``gradient_scale``: ``"frame_max"`` (the assignment's ``255 * g / max(g)`` per frame)
    or ``"relative"`` (the edge's step in percent of the local grey level plus
    ``dark_offset``: the same for a marking in sun and in shade, whatever else the frame
    holds). ``marking``: the band on the marking-width filter
    (:mod:`lanetorch.threshold.marking`, percent contrast of a stripe of
    ``marking_width_m`` against the road ``marking_side_m`` either side of it). ``edge``:
    the band on the road-edge filter (:mod:`lanetorch.threshold.edge`, the step between
    the road ``marking_side_m`` either side: kerbs, grass). ``marking_s``: where
    enabled, the marking band counts only where HLS S is in it (a veto on vegetation).
    ``border``: a band on the same road-edge filter that is not part of the lane binary:
    the road's borders without paint (:mod:`lanetorch.threshold.border`), which the head
    turns to only where the painted lines make no lane of a plausible width.
    """
    gradient: Band = _band(25.0, 100.0)
    gradient_mode: str = field(default="magnitude",
                               metadata=bounds(choices=("magnitude", "x", "direction")))
    gradient_scale: str = field(default="frame_max",
                                metadata=bounds(choices=("frame_max", "relative")))
    marking: Band = _band(30.0, 255.0, enabled=False)
    edge: Band = _band(30.0, 255.0, enabled=False)
    border: Band = _band(15.0, 255.0, enabled=False)
    # the marking band counts only where HLS S lies in this band: paint is white or grey
    # (low S) or yellow; grass, leaves and gravel verges are textured and saturated
    marking_s: Band = _band(0.0, 255.0, enabled=False)
    marking_width_m: tuple[float, float] = field(default=(0.08, 0.35),
                                                 metadata=bounds(0.0, 2.0, increasing=True))
    marking_side_m: float = field(default=0.25, metadata=bounds(0.0, 5.0, min_exclusive=True))
    # grey levels added to the local level of relative measures
    dark_offset: float = field(default=20.0, metadata=bounds(0.0, 255.0, min_exclusive=True))
    direction_rad: Band = _band(0.7, 1.3, enabled=False, scale=(0.0, math.pi / 2))
    sobel_kernel: int = field(default=3, metadata=bounds(choices=(1, 3, 5, 7)))
    color: Band = _band(100.0, 255.0)
    white_l: Band = _band(200.0, 255.0, enabled=False)
    yellow_h: Band = _band(15.0, 35.0, enabled=False, scale=(0.0, 180.0))
    yellow_s_min: float = field(default=80.0, metadata=bounds(0.0, 255.0))
    # which channel the ``color`` band applies to: "hls" (HLS S, the assignment's),
    # "hsv" (HSV S) or "lab" (LAB b* + 128, high for yellow)
    color_space: str = field(default="hls", metadata=bounds(choices=("hls", "hsv", "lab")))
    # soft-mode sigmoid temperature on the 0-255 scale
    temperature: float = field(default=4.0, metadata=bounds(0.0, 255.0, min_exclusive=True))


@dataclass
class Morphology:
    """Noise removal on the combined binary: opening then small-blob removal; in the
    bird's-eye view, pixels in runs along the road shorter than ``bev_min_length_m`` are
    dropped (a vertical opening: paint and kerbs run along the road, grass, gravel and
    the edges of shadows across it do not)."""
    open_kernel_px: int = field(default=0, metadata=bounds(0, 51))  # 0, 1: no opening
    min_blob_px: int = field(default=0, metadata=bounds(0, 10_000_000))
    bev_min_length_m: float = field(default=0.0, metadata=bounds(0.0, 100.0))  # 0: off
    # the same for the road-border pixels (Thresholds.border): a kerb or the edge of the
    # asphalt runs on for metres; the lateral edges of shadows, cars and texture do not
    border_min_length_m: float = field(default=2.0, metadata=bounds(0.0, 100.0))


@dataclass
class LineFitParams:
    """Sliding-window head parameters (assignment defaults, at a 1280 px wide bird's-eye)."""
    n_windows: int = field(default=9, metadata=bounds(1, 100))
    margin_px: float = field(default=100.0, metadata=bounds(1.0, 2000.0))
    minpix: int = field(default=50, metadata=bounds(0, 10_000_000))
    reference_bev_size: tuple[int, int] = field(default=(1280, 720),
                                                metadata=bounds(MIN_SIDE_PX, 8192))
    n_average: int = field(default=5, metadata=bounds(1, 1000))
    lookahead_margin_px: float = field(default=100.0, metadata=bounds(1.0, 2000.0))
    lane_width_m: tuple[float, float] = field(default=(2.4, 4.8),
                                              metadata=bounds(0.5, 20.0, increasing=True))
    max_width_spread_m: float = field(default=0.9, metadata=bounds(0.0, 20.0))
    # |1/R_left - 1/R_right|
    max_curvature_diff_per_m: float = field(default=0.004, metadata=bounds(0.0, 10.0))
    keep_last_frames: int = field(default=5, metadata=bounds(0, 100_000))
    # a parabola needs 3 pixels
    min_lane_pixels: int = field(default=200, metadata=bounds(3, 10_000_000))
    # lane bases: the histogram peak nearest the centre among those reaching this share of
    # the side's highest; 1.0 is the assignment's highest peak per half
    base_peak_share: float = field(default=1.0, metadata=bounds(0.0, 1.0, min_exclusive=True))
    # a sliding window without enough pixels moves as the other lane's window of its row
    # did (lanes are parallel) instead of staying put; False is the assignment's
    couple_windows: bool = False
    # a fresh search tries up to this many histogram peaks per side, nearest the centre
    # first, and keeps the first pair that passes the checks; 1 is the assignment's
    base_candidates: int = field(default=1, metadata=bounds(1, 20))
    # the parallel check allows the width to grow or shrink linearly with distance as far
    # as a pitch error this large would make it (the road's slope and the car's pitch move
    # a real camera's horizon by a degree or more); 0: the plain spread test
    max_pitch_error_rad: float = field(default=0.0, metadata=bounds(0.0, 0.5))
    # each lane is fitted again without the pixels further than this from its first fit
    # (at the reference width, like the margins); 0 is the assignment's single fit
    outlier_px: float = field(default=0.0, metadata=bounds(0.0, 2000.0))
    # lanes are parallel: the two are fitted together (one shape, an offset each, and with
    # max_pitch_error_rad a width changing linearly with distance), and of two windows of a
    # row that move apart the one that moved more is on something else; False: each alone
    joint_fit: bool = False
    # when no pair passes the checks but one lane is found strongly (many pixels over most
    # of the view), the other is put this far from it (a kerb or parked cars bound many
    # urban lanes without paint); the record says which side was inferred. 0: off
    infer_width_m: float = field(default=0.0, metadata=bounds(0.0, 10.0))
    # before a lane is put at the lane width, the binary is searched within this many
    # metres of that place for a worn line parallel to the lane found (the paint's few
    # pixels the windows passed over); where one is supported along a quarter of the view
    # the pair is fitted jointly to it instead (a road's lanes are not all the width the
    # fit's frames had). 0: off, the lane is put at the width
    infer_snap_m: float = field(default=0.0, metadata=bounds(0.0, 5.0))
    # a lane base this close to the camera's centre line is not a lane line (the arrows
    # painted in the middle of the lane the car is on); 0: off
    centre_clear_m: float = field(default=0.0, metadata=bounds(0.0, 3.0))
    # of the candidate pairs that pass the checks, a fresh search keeps the one whose width
    # is nearest the expected lane width (infer_width_m, else the middle of lane_width_m),
    # each step further out from the nearest pair costing this many metres of mismatch:
    # a kerb or a tram rail that makes a passable but too narrow or too wide lane loses to
    # the lane line beyond it. 0: the first pair that passes, nearest the centre
    pair_rank_cost_m: float = field(default=0.0, metadata=bounds(0.0, 10.0))
    # a bird's-eye pixel at distance Z weighs (z_near / Z) ** this in the lane fits (with
    # the camera's z_near_m): 2 weighs the road as the image rows see it (rows per metre of
    # road fall as 1 / Z**2), so the curves are right where the image shows most of the
    # lane and the car is, and a fit of the far pixels does not swing the near end (the
    # TuSimple and CULane cameras see the road from 3-8 m to 80 m: at 0.05 m per row the
    # near half of the image is a tenth of the view). 0: every pixel alike, the assignment's
    near_weight_power: float = field(default=0.0, metadata=bounds(0.0, 4.0))
    # with road-border pixels (Thresholds.border) a fresh search is made again with them
    # added to the paint, and its lanes are taken where they pass the checks and their
    # width is nearer the expected lane width (as pair_rank_cost_m) by this many metres, or
    # the paint gave none: a kerb without a line is the lane's border, not the wall or the
    # hedge beyond the pavement
    border_width_gain_m: float = field(default=0.3, metadata=bounds(0.0, 10.0))
    # where a fresh search (with the borders, if any) gives no lane or one off the expected
    # width by more than border_width_gain_m, it is made again in the view sheared upright
    # for the car's heading against the road, up to this much either way
    # (lanetorch.lanes.heading: a lane change, 20 degrees off the road), and its lanes
    # taken by the same rule; 0: off
    max_heading_rad: float = field(default=0.0, metadata=bounds(0.0, 1.2))


@dataclass
class Denoise:
    """Optional conditioning: ``kind`` is ``"none"``, ``"gaussian"`` or ``"median"``."""
    kind: str = field(default="none", metadata=bounds(choices=("none", "gaussian", "median")))
    kernel_size: int = field(default=5, metadata=bounds(1, 31, odd=True))
    sigma: float = field(default=1.0, metadata=bounds(0.0, 100.0, min_exclusive=True))


# The camera block (``from_camera``): pinhole intrinsics in px, pose in rad, height and the
# near edge of the bird's-eye view in m. Required keys must all be there when the block is;
# cx and cy are further bounded by the image size (from -W to 2W, -H to 2H).
CAMERA_FIELDS: dict[str, dict] = {
    "fx": bounds(1.0, 100_000.0), "fy": bounds(1.0, 100_000.0),
    "cx": bounds(-3 * MAX_IMAGE_SIDE_PX, 3 * MAX_IMAGE_SIDE_PX),
    "cy": bounds(-3 * MAX_IMAGE_SIDE_PX, 3 * MAX_IMAGE_SIDE_PX),
    "pitch": bounds(-1.5, 1.5), "yaw": bounds(-1.5, 1.5), "roll": bounds(-1.5, 1.5),
    "height_m": bounds(0.05, 100.0), "z_near_m": bounds(0.0, 1000.0),
}
CAMERA_REQUIRED = ("fx", "fy", "cx", "cy", "pitch", "yaw", "roll", "height_m", "z_near_m")


@dataclass
class Checkpoint:
    """Everything the pipeline needs for one camera."""
    name: str
    image_size: tuple[int, int]
    bev_size: tuple[int, int]
    src_points: np.ndarray
    dst_points: np.ndarray
    image_to_bev: np.ndarray
    metres_per_pixel: tuple[float, float]
    thresholds: Thresholds = field(default_factory=Thresholds)
    roi: np.ndarray | None = None
    morphology: Morphology = field(default_factory=Morphology)
    line_fit: LineFitParams = field(default_factory=LineFitParams)
    denoise: Denoise = field(default_factory=Denoise)
    camera: dict[str, float] | None = None
    calibration: str | None = None
    notes: str = ""

    @property
    def bev_to_image(self) -> np.ndarray:
        inv = np.linalg.inv(self.image_to_bev)
        return inv / inv[2, 2]

    def to_json(self) -> dict[str, Any]:
        d: dict[str, Any] = {"format": FORMAT}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if dataclasses.is_dataclass(v):
                v = _dataclass_to_json(v)
            elif isinstance(v, np.ndarray):
                v = v.tolist()
            elif isinstance(v, tuple):
                v = list(v)
            d[f.name] = v
        return d

    def save(self, path: str | Path) -> None:
        """Write atomically (temporary name, then rename)."""
        from lanetorch.io.atomic import atomic_write_text
        atomic_write_text(path, json.dumps(self.to_json(), indent=2) + "\n")


def _dataclass_to_json(obj) -> dict[str, Any]:
    out = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            v = _dataclass_to_json(v)
        elif isinstance(v, tuple):
            v = list(v)
        out[f.name] = v
    return out


def _fail(source: str, field_name: str, problem: str) -> CheckpointError:
    return CheckpointError(f"{source}: field '{field_name}': {problem}")


def _finite_array(source, name, value, shape) -> np.ndarray:
    if not isinstance(value, list) or any(isinstance(v, (str, dict)) for v in _flat(value)):
        raise _fail(source, name, f"expected numbers of shape {shape}, got {_short(value)}")
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as exc:
        raise _fail(source, name, f"expected numbers of shape {shape}, got {_short(value)}"
                    ) from exc
    if arr.shape != shape:
        raise _fail(source, name, f"expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise _fail(source, name, "contains NaN or infinity")
    return arr


def _flat(value, depth: int = 0):
    """The leaves of nested lists (bool counts as a non-number)."""
    if isinstance(value, list) and depth < 4:
        for v in value:
            yield from _flat(v, depth + 1)
    else:
        yield value if not isinstance(value, bool) else "bool"


def _short(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + "..."


def _size(source, name, value, max_side: int, max_area: int) -> tuple[int, int]:
    arr = _finite_array(source, name, value, (2,))
    if np.any(arr != np.round(arr)):
        raise _fail(source, name, f"expected two integers [W, H], got {value!r}")
    if np.any(arr < MIN_SIDE_PX) or np.any(arr > max_side):
        raise _fail(source, name, f"expected sides from {MIN_SIDE_PX} to {max_side} px, "
                    f"got {value!r}")
    if arr[0] * arr[1] > max_area:
        raise _fail(source, name, f"{int(arr[0])}x{int(arr[1])} is more than {max_area:,} "
                    "pixels")
    return int(arr[0]), int(arr[1])


def _check_number(source: str, name: str, value: float, spec: dict) -> None:
    low, high = spec.get("min"), spec.get("max")
    too_low = low is not None and (value <= low if spec.get("min_exclusive") else value < low)
    if too_low or (high is not None and value > high):
        above = "above" if spec.get("min_exclusive") else "at least"
        lo = "" if low is None else f"{above} {low:g}"
        hi = "" if high is None else f"at most {high:g}"
        raise _fail(source, name, f"expected {' and '.join(x for x in (lo, hi) if x)}, "
                    f"got {value:g}")
    if spec.get("odd") and int(value) % 2 != 1:
        raise _fail(source, name, f"expected an odd number, got {value:g}")


def check_bounds(source: str, name: str, value: Any, spec: dict) -> None:
    """Check one value against the :func:`bounds` of its field; raise naming the field."""
    if not spec:
        return
    if "choices" in spec and value not in spec["choices"]:
        raise _fail(source, name, "expected one of "
                    f"{', '.join(str(c) for c in spec['choices'])}, got {value!r}")
    if isinstance(value, Band):
        lo, hi = spec.get("range", (-math.inf, math.inf))
        for edge in ("low", "high"):
            v = getattr(value, edge)
            if not lo <= v <= hi:
                raise _fail(source, f"{name}.{edge}", f"expected {lo:g} to {hi:.4g} (the "
                            f"band's scale), got {v:g}")
        if value.low > value.high:
            raise _fail(source, name, f"low {value.low} is above high {value.high}")
        return
    if isinstance(value, tuple):
        for i, v in enumerate(value):
            _check_number(source, f"{name}[{i}]", v, spec)
        if spec.get("increasing") and any(
                b <= a for a, b in zip(value[:-1], value[1:], strict=True)):
            raise _fail(source, name, f"expected increasing values (low < high), got "
                        f"{list(value)}")
        return
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        _check_number(source, name, value, spec)


def field_bounds(f: dataclasses.Field) -> dict:
    """The :func:`bounds` declared on a dataclass field ({} if none)."""
    return dict(f.metadata.get("bounds", {}))


def _build_dataclass(cls, source, name, value, spec: dict | None = None):
    """Build ``cls`` from a JSON object, checking each key's type and declared bounds;
    keys left out take the field's default."""
    if not isinstance(value, dict):
        raise _fail(source, name, f"expected an object, got {type(value).__name__}")
    known = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(value) - set(known)
    if unknown:
        raise _fail(source, name, f"unknown keys {sorted(unknown)}")
    default = cls()
    kwargs = {}
    for key, raw in value.items():
        ref = getattr(default, key)
        full = f"{name}.{key}"
        if dataclasses.is_dataclass(ref):
            kwargs[key] = _build_dataclass(type(ref), source, full, raw,
                                           field_bounds(known[key]))
        elif isinstance(ref, bool):
            if not isinstance(raw, bool):
                raise _fail(source, full, f"expected true/false, got {_short(raw)}")
            kwargs[key] = raw
        elif isinstance(ref, (int, float)):
            if isinstance(raw, bool) or not isinstance(raw, (int, float)):
                raise _fail(source, full, f"expected a number, got {_short(raw)}")
            if not math.isfinite(raw):
                raise _fail(source, full, "is NaN or infinite")
            if isinstance(ref, int) and not isinstance(ref, bool):
                if raw != int(raw):
                    raise _fail(source, full, f"expected an integer, got {raw!r}")
                raw = int(raw)
            kwargs[key] = raw if isinstance(ref, int) else float(raw)
        elif isinstance(ref, tuple):
            arr = _finite_array(source, full, raw, (len(ref),))
            if isinstance(ref[0], int) and np.any(arr != np.round(arr)):
                raise _fail(source, full, f"expected integers, got {raw!r}")
            kwargs[key] = tuple(type(r)(a) for r, a in zip(ref, arr, strict=True))
        elif isinstance(ref, str):
            if not isinstance(raw, str):
                raise _fail(source, full, f"expected a string, got {_short(raw)}")
            kwargs[key] = raw
        else:  # pragma: no cover - no other field kinds exist
            kwargs[key] = raw
    obj = cls(**kwargs)
    for f in dataclasses.fields(obj):  # defaults are checked too: they are values in use
        if not dataclasses.is_dataclass(getattr(obj, f.name)):
            check_bounds(source, f"{name}.{f.name}", getattr(obj, f.name), field_bounds(f))
    if spec:
        check_bounds(source, name, obj, spec)
    return obj


def _block(cls, source, name, data: dict, required: bool):
    if name not in data or data[name] is None:
        if required:
            raise _fail(source, name, f"is missing (every checkpoint needs its {name} block)")
        return cls()
    return _build_dataclass(cls, source, name, data[name])


def _check_homography(source: str, H: np.ndarray, src: np.ndarray, dst: np.ndarray,
                      image_size: tuple[int, int], bev_size: tuple[int, int]) -> np.ndarray:
    """``image_to_bev`` normalised to H[2, 2] = 1, after checking that it is invertible and
    well-conditioned, maps ``src_points`` onto ``dst_points``, and that the whole bird's-eye
    view lies on the road side of the horizon (in front of the camera)."""
    scale = np.abs(H).max()
    if scale == 0 or abs(np.linalg.det(H / scale)) < 1e-12:
        raise _fail(source, "image_to_bev", "is singular")
    if abs(H[2, 2]) < 1e-9 * scale:
        raise _fail(source, "image_to_bev", "has H[2][2] = 0 (expected it normalised to 1)")
    H = H / H[2, 2]
    (w, h), (wb, hb) = image_size, bev_size
    to_unit_img = np.array([[2 / w, 0, -1], [0, 2 / h, -1], [0, 0, 1]])
    to_unit_bev = np.array([[2 / wb, 0, -1], [0, 2 / hb, -1], [0, 0, 1]])
    cond = np.linalg.cond(to_unit_bev @ H @ np.linalg.inv(to_unit_img))
    if not np.isfinite(cond) or cond > MAX_HOMOGRAPHY_CONDITION:
        raise _fail(source, "image_to_bev", f"is ill-conditioned (condition number {cond:.3g} "
                    f"on the unit square, at most {MAX_HOMOGRAPHY_CONDITION:g}): are the "
                    "src_points nearly collinear?")
    w_src = (np.c_[src, np.ones(len(src))] @ H.T)[:, 2]
    corners = np.array([[0, 0, 1], [wb, 0, 1], [wb, hb, 1], [0, hb, 1]], dtype=np.float64)
    w_bev = (corners @ np.linalg.inv(H).T)[:, 2]
    signs = np.sign(np.r_[w_src, w_bev])
    if np.any(np.abs(np.r_[w_src, w_bev]) < 1e-12) or np.any(signs != signs[0]):
        raise _fail(source, "image_to_bev", "maps part of the bird's-eye view beyond the "
                    "horizon (behind the camera): src_points must be on the road")
    mapped = _project(H, src)
    err = np.abs(mapped - dst).max()
    if err > 0.5:
        raise _fail(source, "image_to_bev",
                    f"does not map src_points onto dst_points (off by {err:.2f} px)")
    return H


def _points_inside(source, name, pts: np.ndarray, size: tuple[int, int]) -> None:
    """Points may lie outside the frame (a fitted quad often does), but within one frame
    size of it."""
    w, h = size
    if np.any(pts[:, 0] < -w) or np.any(pts[:, 0] > 2 * w) or np.any(pts[:, 1] < -h) or \
            np.any(pts[:, 1] > 2 * h):
        raise _fail(source, name, f"points lie more than a frame ({w}x{h}) outside it")


def _camera(source: str, camera: Any, image_size: tuple[int, int]) -> dict | None:
    if camera is None:
        return None
    if not isinstance(camera, dict):
        raise _fail(source, "camera", f"expected an object or null, got {_short(camera)}")
    unknown = set(camera) - set(CAMERA_FIELDS)
    if unknown:
        raise _fail(source, "camera", f"unknown keys {sorted(unknown)}")
    missing = [k for k in CAMERA_REQUIRED if k not in camera]
    if missing:
        raise _fail(source, "camera", f"missing keys {missing} (a camera block needs "
                    f"{', '.join(CAMERA_REQUIRED)})")
    out = {}
    for key, value in camera.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                not math.isfinite(value):
            raise _fail(source, f"camera.{key}", f"expected a finite number, got {_short(value)}")
        check_bounds(source, f"camera.{key}", float(value), CAMERA_FIELDS[key]["bounds"])
        out[key] = float(value)
    w, h = image_size
    for key, size in (("cx", w), ("cy", h)):
        if not -size <= out[key] <= 2 * size:
            raise _fail(source, f"camera.{key}", f"expected {-size} to {2 * size} for a "
                        f"{w}x{h} frame, got {out[key]:g}")
    return out


def from_json(data: Any, source: str = "<checkpoint>") -> Checkpoint:
    """Validate a decoded checkpoint; raise :class:`CheckpointError` naming the bad field."""
    if not isinstance(data, dict):
        raise CheckpointError(f"{source}: {NOT_A_CHECKPOINT} (expected a JSON object at the "
                              "top level)")
    if data.get("format") != FORMAT:
        raise _fail(source, "format", f"expected {FORMAT!r}, got {_short(data.get('format'))} "
                    f"({NOT_A_CHECKPOINT})")
    required = ["name", "image_size", "bev_size", "src_points", "dst_points", "image_to_bev",
                "metres_per_pixel"]
    for key in required:
        if key not in data:
            raise _fail(source, key, "is missing")
    known = {f.name for f in dataclasses.fields(Checkpoint)} | {"format"}
    unknown = set(data) - known
    if unknown:
        raise CheckpointError(f"{source}: unknown fields {sorted(unknown)}")
    if not isinstance(data["name"], str):
        raise _fail(source, "name", "expected a string")
    image_size = _size(source, "image_size", data["image_size"], MAX_IMAGE_SIDE_PX,
                       MAX_IMAGE_AREA_PX)
    bev_size = _size(source, "bev_size", data["bev_size"], MAX_BEV_SIDE_PX,
                     MAX_BEV_SIDE_PX ** 2)
    src = _finite_array(source, "src_points", data["src_points"], (4, 2))
    dst = _finite_array(source, "dst_points", data["dst_points"], (4, 2))
    _points_inside(source, "src_points", src, image_size)
    _points_inside(source, "dst_points", dst, bev_size)
    H = _finite_array(source, "image_to_bev", data["image_to_bev"], (3, 3))
    mpp = _finite_array(source, "metres_per_pixel", data["metres_per_pixel"], (2,))
    if np.any(mpp < 1e-4) or np.any(mpp > 1.0):
        raise _fail(source, "metres_per_pixel", f"expected 0.0001 to 1 m per pixel, got "
                    f"{data['metres_per_pixel']!r}")
    H = _check_homography(source, H, src, dst, image_size, bev_size)
    roi = data.get("roi")
    if roi is not None:
        if not isinstance(roi, list) or not 3 <= len(roi) <= 1000 or not all(
                isinstance(p, list) and len(p) == 2 for p in roi):
            raise _fail(source, "roi", "expected a polygon [[x, y], ...] of 3 to 1000 points")
        roi = _finite_array(source, "roi", roi, (len(roi), 2))
        _points_inside(source, "roi", roi, image_size)
    thresholds = _block(Thresholds, source, "thresholds", data, required=True)
    line_fit = _block(LineFitParams, source, "line_fit", data, required=True)
    morphology = _block(Morphology, source, "morphology", data, required=False)
    denoise = _block(Denoise, source, "denoise", data, required=False)
    camera = _camera(source, data.get("camera"), image_size)
    calibration = data.get("calibration")
    if calibration is not None and not isinstance(calibration, str):
        raise _fail(source, "calibration", "expected a path string or null")
    notes = data.get("notes", "")
    if not isinstance(notes, str):
        raise _fail(source, "notes", "expected a string")
    return Checkpoint(
        name=data["name"], image_size=image_size, bev_size=bev_size, src_points=src,
        dst_points=dst, image_to_bev=H, metres_per_pixel=(float(mpp[0]), float(mpp[1])),
        thresholds=thresholds, roi=roi, morphology=morphology, line_fit=line_fit,
        denoise=denoise, camera=camera, calibration=calibration, notes=notes,
    )


def _project(H: np.ndarray, pts: np.ndarray) -> np.ndarray:
    p = np.c_[pts, np.ones(len(pts))] @ H.T
    return p[:, :2] / p[:, 2:3]


def load(path: str | Path) -> Checkpoint:
    """Read and validate a checkpoint file."""
    path = Path(path)
    try:
        if path.is_dir():
            raise CheckpointError(f"{path}: is a folder, not a checkpoint file")
        if path.exists() and not path.is_file():  # a device or a pipe: never ends
            raise CheckpointError(f"{path}: {NOT_A_CHECKPOINT} (not a regular file)")
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise CheckpointError(f"{path}: {NOT_A_CHECKPOINT} ({size:,} bytes; checkpoints "
                                  "are small JSON files)")
        raw = path.read_bytes()
    except OSError as exc:
        raise CheckpointError(f"{path}: cannot read checkpoint: {exc.strerror}") from exc
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise CheckpointError(f"{path}: {NOT_A_CHECKPOINT} (not UTF-8 JSON text: "
                              f"{exc.reason} at byte {exc.start})") from exc
    try:
        data = json.loads(text)
    except RecursionError as exc:
        raise CheckpointError(f"{path}: {NOT_A_CHECKPOINT} (JSON nested too deeply)") from exc
    except ValueError as exc:  # JSONDecodeError, and numbers too long to convert
        raise CheckpointError(f"{path}: not valid JSON, so {NOT_A_CHECKPOINT} ({exc})"
                              ) from exc
    return from_json(data, source=str(path))


def load_preset(name: str) -> Checkpoint:
    """Load a shipped checkpoint by name (``highway``, ``gem``, ...; :func:`preset_names`)."""
    path = preset_path(name)
    if path is None:
        raise CheckpointError(f"unknown preset {name!r}; available: {', '.join(preset_names())}")
    return load(path)


def from_camera(name: str, image_size: tuple[int, int], bev_size: tuple[int, int],
                metres_per_pixel: tuple[float, float], z_near_m: float,
                camera: dict[str, float], **kwargs) -> Checkpoint:
    """Build a checkpoint whose geometry follows a pinhole camera over a flat road.

    ``camera`` holds ``fx, fy, cx, cy`` (px), ``pitch, yaw, roll`` (rad) and ``height_m``.
    """
    from lanetorch.geometry import camera as cam
    H = cam.image_to_bev_from_pose(
        camera["fx"], camera["fy"], camera["cx"], camera["cy"], camera["pitch"],
        camera["yaw"], camera["roll"], camera["height_m"], bev_size, metres_per_pixel,
        z_near_m).numpy()
    dst = cam.default_dst_points(bev_size)
    src = cam.src_points_from_homography(H, dst)
    cam_record = dict(camera, z_near_m=float(z_near_m))
    return Checkpoint(name=name, image_size=tuple(image_size), bev_size=tuple(bev_size),
                      src_points=src, dst_points=dst, image_to_bev=H,
                      metres_per_pixel=tuple(metres_per_pixel), camera=cam_record, **kwargs)
