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

from lanetorch.presets import PRESET_DIRS, preset_names, preset_path  # noqa: F401 (re-exported)

FORMAT = "lanetorch-checkpoint/1"


class CheckpointError(ValueError):
    """A checkpoint file or field is malformed; the message names the file and the field."""


@dataclass
class Band:
    """A pass band ``[low, high]`` on the 0-255 scale (hue: 0-180)."""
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
    the road ``marking_side_m`` either side: kerbs, grass).
    """
    gradient: Band = field(default_factory=lambda: Band(25.0, 100.0))
    gradient_mode: str = "magnitude"
    gradient_scale: str = "frame_max"
    marking: Band = field(default_factory=lambda: Band(30.0, 255.0, enabled=False))
    edge: Band = field(default_factory=lambda: Band(30.0, 255.0, enabled=False))
    marking_width_m: tuple[float, float] = (0.08, 0.35)
    marking_side_m: float = 0.25
    dark_offset: float = 20.0  # grey levels added to the local level of relative measures
    direction_rad: Band = field(default_factory=lambda: Band(0.7, 1.3, enabled=False))
    sobel_kernel: int = 3
    color: Band = field(default_factory=lambda: Band(100.0, 255.0))
    white_l: Band = field(default_factory=lambda: Band(200.0, 255.0, enabled=False))
    yellow_h: Band = field(default_factory=lambda: Band(15.0, 35.0, enabled=False))
    yellow_s_min: float = 80.0
    # which channel the ``color`` band applies to: "hls" (HLS S, the assignment's),
    # "hsv" (HSV S) or "lab" (LAB b* + 128, high for yellow)
    color_space: str = "hls"
    temperature: float = 4.0  # soft-mode sigmoid temperature on the 0-255 scale


@dataclass
class Morphology:
    """Noise removal on the combined binary: opening then small-blob removal; in the
    bird's-eye view, pixels in runs along the road shorter than ``bev_min_length_m`` are
    dropped (a vertical opening: paint and kerbs run along the road, grass, gravel and
    the edges of shadows across it do not)."""
    open_kernel_px: int = 0
    min_blob_px: int = 0
    bev_min_length_m: float = 0.0


@dataclass
class LineFitParams:
    """Sliding-window head parameters (assignment defaults, at a 1280 px wide bird's-eye)."""
    n_windows: int = 9
    margin_px: float = 100.0
    minpix: int = 50
    reference_bev_size: tuple[int, int] = (1280, 720)
    n_average: int = 5
    lookahead_margin_px: float = 100.0
    lane_width_m: tuple[float, float] = (2.4, 4.8)
    max_width_spread_m: float = 0.9
    max_curvature_diff_per_m: float = 0.004  # |1/R_left - 1/R_right|
    keep_last_frames: int = 5
    min_lane_pixels: int = 200
    # lane bases: the histogram peak nearest the centre among those reaching this share of
    # the side's highest; 1.0 is the assignment's highest peak per half
    base_peak_share: float = 1.0
    # a sliding window without enough pixels moves as the other lane's window of its row
    # did (lanes are parallel) instead of staying put; False is the assignment's
    couple_windows: bool = False
    # a fresh search tries up to this many histogram peaks per side, nearest the centre
    # first, and keeps the first pair that passes the checks; 1 is the assignment's
    base_candidates: int = 1
    # the parallel check allows the width to grow or shrink linearly with distance as far
    # as a pitch error this large would make it (the road's slope and the car's pitch move
    # a real camera's horizon by a degree or more); 0: the plain spread test
    max_pitch_error_rad: float = 0.0
    # each lane is fitted again without the pixels further than this from its first fit
    # (at the reference width, like the margins); 0 is the assignment's single fit
    outlier_px: float = 0.0
    # lanes are parallel: the two are fitted together (one shape, an offset each, and with
    # max_pitch_error_rad a width changing linearly with distance), and of two windows of a
    # row that move apart the one that moved more is on something else; False: each alone
    joint_fit: bool = False
    # when no pair passes the checks but one lane is found strongly (many pixels over most
    # of the view), the other is put this far from it (a kerb or parked cars bound many
    # urban lanes without paint); the record says which side was inferred. 0: off
    infer_width_m: float = 0.0


@dataclass
class Denoise:
    """Optional conditioning: ``kind`` is ``"none"``, ``"gaussian"`` or ``"median"``."""
    kind: str = "none"
    kernel_size: int = 5
    sigma: float = 1.0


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
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise _fail(source, name, f"expected numbers of shape {shape}, got {value!r}") from exc
    if arr.shape != shape:
        raise _fail(source, name, f"expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise _fail(source, name, "contains NaN or infinity")
    return arr


def _size(source, name, value) -> tuple[int, int]:
    arr = _finite_array(source, name, value, (2,))
    if np.any(arr < 1) or np.any(arr != np.round(arr)):
        raise _fail(source, name, f"expected two positive integers [W, H], got {value!r}")
    return int(arr[0]), int(arr[1])


def _build_dataclass(cls, source, name, value):
    if value is None:
        return cls()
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
            kwargs[key] = _build_dataclass(type(ref), source, full, raw)
        elif isinstance(ref, bool):
            if not isinstance(raw, bool):
                raise _fail(source, full, f"expected true/false, got {raw!r}")
            kwargs[key] = raw
        elif isinstance(ref, (int, float)):
            if isinstance(raw, bool) or not isinstance(raw, (int, float)):
                raise _fail(source, full, f"expected a number, got {raw!r}")
            if not math.isfinite(raw):
                raise _fail(source, full, "is NaN or infinite")
            if isinstance(ref, int) and not isinstance(ref, bool):
                if raw != int(raw):
                    raise _fail(source, full, f"expected an integer, got {raw!r}")
                raw = int(raw)
            kwargs[key] = raw if isinstance(ref, int) else float(raw)
        elif isinstance(ref, tuple):
            arr = _finite_array(source, full, raw, (len(ref),))
            kwargs[key] = tuple(type(r)(a) for r, a in zip(ref, arr, strict=True))
        elif isinstance(ref, str):
            if not isinstance(raw, str):
                raise _fail(source, full, f"expected a string, got {raw!r}")
            kwargs[key] = raw
        else:  # pragma: no cover - no other field kinds exist
            kwargs[key] = raw
    obj = cls(**kwargs)
    if isinstance(obj, Band) and obj.low > obj.high:
        raise _fail(source, name, f"low {obj.low} is above high {obj.high}")
    return obj


def from_json(data: Any, source: str = "<checkpoint>") -> Checkpoint:
    """Validate a decoded checkpoint; raise :class:`CheckpointError` naming the bad field."""
    if not isinstance(data, dict):
        raise CheckpointError(f"{source}: expected a JSON object at the top level")
    if data.get("format") != FORMAT:
        raise _fail(source, "format", f"expected {FORMAT!r}, got {data.get('format')!r}")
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
    image_size = _size(source, "image_size", data["image_size"])
    bev_size = _size(source, "bev_size", data["bev_size"])
    src = _finite_array(source, "src_points", data["src_points"], (4, 2))
    dst = _finite_array(source, "dst_points", data["dst_points"], (4, 2))
    H = _finite_array(source, "image_to_bev", data["image_to_bev"], (3, 3))
    mpp = _finite_array(source, "metres_per_pixel", data["metres_per_pixel"], (2,))
    if np.any(mpp <= 0):
        raise _fail(source, "metres_per_pixel", "must be positive")
    if abs(np.linalg.det(H)) < 1e-12:
        raise _fail(source, "image_to_bev", "is singular")
    H = H / H[2, 2]
    mapped = _project(H, src)
    err = np.abs(mapped - dst).max()
    if err > 0.5:
        raise _fail(source, "image_to_bev",
                    f"does not map src_points onto dst_points (off by {err:.2f} px)")
    roi = data.get("roi")
    if roi is not None:
        roi_arr = np.asarray(roi, dtype=np.float64) if isinstance(roi, list) else None
        if roi_arr is None or roi_arr.ndim != 2 or roi_arr.shape[1] != 2 or len(roi_arr) < 3:
            raise _fail(source, "roi", "expected a polygon [[x, y], ...] of at least 3 points")
        roi = _finite_array(source, "roi", roi, roi_arr.shape)
    thresholds = _build_dataclass(Thresholds, source, "thresholds", data.get("thresholds"))
    if thresholds.gradient_mode not in ("magnitude", "x", "direction"):
        raise _fail(source, "thresholds.gradient_mode",
                    f"expected magnitude, x or direction, got {thresholds.gradient_mode!r}")
    if thresholds.gradient_scale not in ("frame_max", "relative"):
        raise _fail(source, "thresholds.gradient_scale",
                    f"expected frame_max or relative, got {thresholds.gradient_scale!r}")
    lo_m, hi_m = thresholds.marking_width_m
    if not 0.0 <= lo_m < hi_m <= 2.0:
        raise _fail(source, "thresholds.marking_width_m",
                    f"expected 0 <= narrowest < widest <= 2 m, got {[lo_m, hi_m]}")
    if not 0.0 < thresholds.marking_side_m <= 5.0:
        raise _fail(source, "thresholds.marking_side_m", "expected (0, 5] m")
    if not 0.0 < thresholds.dark_offset <= 255.0:
        raise _fail(source, "thresholds.dark_offset", "expected (0, 255] grey levels")
    if thresholds.color_space not in ("hls", "hsv", "lab"):
        raise _fail(source, "thresholds.color_space",
                    f"expected hls, hsv or lab, got {thresholds.color_space!r}")
    if thresholds.sobel_kernel not in (1, 3, 5, 7):
        raise _fail(source, "thresholds.sobel_kernel", "expected 1, 3, 5 or 7")
    if thresholds.temperature <= 0:
        raise _fail(source, "thresholds.temperature", "must be positive")
    denoise = _build_dataclass(Denoise, source, "denoise", data.get("denoise"))
    if denoise.kind not in ("none", "gaussian", "median"):
        raise _fail(source, "denoise.kind", f"expected none, gaussian or median, got "
                    f"{denoise.kind!r}")
    camera = data.get("camera")
    if camera is not None and (not isinstance(camera, dict) or not all(
            isinstance(v, (int, float)) and math.isfinite(v) for v in camera.values())):
        raise _fail(source, "camera", "expected an object of finite numbers")
    calibration = data.get("calibration")
    if calibration is not None and not isinstance(calibration, str):
        raise _fail(source, "calibration", "expected a path string or null")
    return Checkpoint(
        name=data["name"], image_size=image_size, bev_size=bev_size, src_points=src,
        dst_points=dst, image_to_bev=H, metres_per_pixel=(float(mpp[0]), float(mpp[1])),
        thresholds=thresholds, roi=roi,
        morphology=_build_dataclass(Morphology, source, "morphology", data.get("morphology")),
        line_fit=_build_dataclass(LineFitParams, source, "line_fit", data.get("line_fit")),
        denoise=denoise, camera=camera, calibration=calibration,
        notes=str(data.get("notes", "")),
    )


def _project(H: np.ndarray, pts: np.ndarray) -> np.ndarray:
    p = np.c_[pts, np.ones(len(pts))] @ H.T
    return p[:, :2] / p[:, 2:3]


def load(path: str | Path) -> Checkpoint:
    """Read and validate a checkpoint file."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise CheckpointError(f"{path}: cannot read checkpoint: {exc.strerror}") from exc
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CheckpointError(f"{path}: not valid JSON: {exc}") from exc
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
