"""Camera calibration from chessboard photos and undistortion with a precomputed remap.

Calibration (OpenCV): ``findChessboardCorners`` + ``cornerSubPix`` on every photo, then
``calibrateCamera``. Photos whose size differs from the majority are *skipped* with a
warning (their corners would be in another pixel grid; resizing would silently bias the
focal length and centre). The result is a JSON file::

    {"format": "lanetorch-calibration/1", "image_size": [W, H], "rms_px": 0.83,
     "camera_matrix": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]],
     "dist_coeffs": [k1, k2, p1, p2, k3], "pattern": [9, 6],
     "images_used": [...], "images_without_board": [...], "images_skipped_size": [...]}

:class:`Undistorter` computes ``cv2.initUndistortRectifyMap`` once, then every frame is
one ``cv2.remap`` (BGR) or one ``grid_sample`` (tensor).

Example:
    >>> und = Undistorter.from_file("calib.json")          # doctest: +SKIP
    >>> clean_bgr = und.apply(frame_bgr)                    # doctest: +SKIP
"""

from __future__ import annotations

import json
import warnings
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from lanetorch.errors import InputError
from lanetorch.io.atomic import atomic_write_text
from lanetorch.io.image_files import imread
from lanetorch.io.progress import Progress

FORMAT = "lanetorch-calibration/1"
MAX_FILE_BYTES = 16 * 2**20
_SUBPIX_WINDOW_PX = (11, 11)
_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3)


class SizeMismatchWarning(UserWarning):
    """A calibration photo is not the size of the others and was skipped."""


@dataclass
class Calibration:
    """Intrinsics of one camera: ``camera_matrix`` (3, 3) px, ``dist_coeffs`` (5,)
    (k1, k2, p1, p2, k3), for images of ``image_size`` (W, H); ``rms_px`` is the RMS
    reprojection error of the chessboard corners."""
    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray
    image_size: tuple[int, int]
    rms_px: float
    pattern: tuple[int, int] = (9, 6)
    images_used: list[str] = field(default_factory=list)
    images_without_board: list[str] = field(default_factory=list)
    images_skipped_size: list[str] = field(default_factory=list)

    def to_json(self) -> dict:
        return {"format": FORMAT, "image_size": list(self.image_size), "rms_px": self.rms_px,
                "camera_matrix": self.camera_matrix.tolist(),
                "dist_coeffs": self.dist_coeffs.ravel().tolist(),
                "pattern": list(self.pattern), "images_used": self.images_used,
                "images_without_board": self.images_without_board,
                "images_skipped_size": self.images_skipped_size}

    def save(self, path: str | Path) -> None:
        atomic_write_text(path, json.dumps(self.to_json(), indent=2) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> Calibration:
        """Read and validate a calibration file: :class:`InputError` naming the file and
        the field for anything a real camera cannot have."""
        path = Path(path)
        try:
            if path.is_dir():
                raise InputError(f"{path}: is a folder, not a calibration file")
            if path.exists() and not path.is_file():
                raise InputError(f"{path}: not a calibration file (not a regular file)")
            if path.stat().st_size > MAX_FILE_BYTES:
                raise InputError(f"{path}: not a calibration file (too large)")
            text = path.read_bytes().decode("utf-8-sig")
            data = json.loads(text)
        except OSError as exc:
            raise InputError(f"{path}: cannot read calibration: {exc.strerror}") from exc
        except UnicodeDecodeError as exc:
            raise InputError(f"{path}: not a calibration file (not UTF-8 JSON text)") from exc
        except RecursionError as exc:
            raise InputError(f"{path}: not a calibration file (JSON nested too deeply)"
                             ) from exc
        except ValueError as exc:
            raise InputError(f"{path}: not valid JSON: {exc}") from exc
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise InputError(f"{path}: not a calibration file (expected format {FORMAT!r})")
        return cls(*_validated(path, data))


def _validated(path: Path, data: dict) -> tuple:
    """The constructor arguments of a calibration file's fields, each checked by range."""
    def bad(name: str, problem: str) -> InputError:
        return InputError(f"{path}: field '{name}': {problem}")

    def numbers(name: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
        value = data.get(name)
        if value is None:
            raise bad(name, "is missing")
        try:
            if not isinstance(value, list):
                raise TypeError
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError, OverflowError) as exc:
            raise bad(name, "expected a list of numbers") from exc
        if shape is not None and arr.shape != shape:
            raise bad(name, f"expected shape {shape}, got {arr.shape}")
        if not np.isfinite(arr).all():
            raise bad(name, "contains NaN or infinity")
        return arr

    size = numbers("image_size", (2,))
    if np.any(size != np.round(size)) or np.any(size < 16) or np.any(size > 8192):
        raise bad("image_size", f"expected [W, H], integers from 16 to 8192, got "
                  f"{data['image_size']}")
    w, h = int(size[0]), int(size[1])
    K = numbers("camera_matrix", (3, 3))
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    if not (1.0 <= fx <= 100_000.0 and 1.0 <= fy <= 100_000.0):
        raise bad("camera_matrix", f"focal lengths fx={fx:g}, fy={fy:g} px: expected 1 to "
                  "100000")
    if not (-w <= cx <= 2 * w and -h <= cy <= 2 * h):
        raise bad("camera_matrix", f"principal point ({cx:g}, {cy:g}) px is far outside the "
                  f"{w}x{h} frame")
    if K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1 or \
            abs(K[0, 1]) > fx:
        raise bad("camera_matrix", "expected [[fx, s, cx], [0, fy, cy], [0, 0, 1]]")
    D = numbers("dist_coeffs").ravel()
    if D.size not in (4, 5, 8, 12, 14):
        raise bad("dist_coeffs", f"expected 4, 5, 8, 12 or 14 numbers, got {D.size}")
    if np.abs(D).max(initial=0.0) > 1000.0:
        raise bad("dist_coeffs", "a coefficient is above 1000 in size: not a real lens")
    rms = data.get("rms_px")
    if isinstance(rms, bool) or not isinstance(rms, (int, float)) or not \
            0.0 <= rms < 1e6:
        raise bad("rms_px", f"expected a non-negative number, got {rms!r}")
    pattern = data.get("pattern", [9, 6])
    if not (isinstance(pattern, list) and len(pattern) == 2 and
            all(isinstance(v, int) and not isinstance(v, bool) and 2 <= v <= 1000
                for v in pattern)):
        raise bad("pattern", f"expected [columns, rows] of inner corners, got {pattern!r}")
    lists = []
    for name in ("images_used", "images_without_board", "images_skipped_size"):
        value = data.get(name, [])
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise bad(name, "expected a list of file names")
        lists.append(list(value))
    return (K, D, (w, h), float(rms), tuple(pattern), *lists)


def find_corners(gray: np.ndarray, pattern: tuple[int, int]) -> np.ndarray | None:
    """Sub-pixel inner corners ``(cols * rows, 1, 2)`` px of a chessboard, or ``None``."""
    if min(gray.shape[:2]) < 2 * (max(pattern) + 1):
        return None  # too small to hold the board (and OpenCV's thresholds would fail)
    found, corners = cv2.findChessboardCorners(
        gray, pattern, cv2.CALIB_CB_ADAPTIVE_THRESH + cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not found:
        return None
    return cv2.cornerSubPix(gray, corners, _SUBPIX_WINDOW_PX, (-1, -1), _SUBPIX_CRITERIA)


def board_points(pattern: tuple[int, int], square_size: float = 1.0) -> np.ndarray:
    """Board-frame corner coordinates ``(cols * rows, 3)`` in squares (z = 0)."""
    cols, rows = pattern
    obj = np.zeros((cols * rows, 3), np.float32)
    obj[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square_size
    return obj


def calibrate(paths: list[str | Path], pattern: tuple[int, int] = (9, 6),
              progress: bool | None = False) -> Calibration:
    """Calibrate from chessboard photos with ``pattern`` = (columns, rows) inner corners.

    Photos of a size other than the most common one are skipped with a
    :class:`SizeMismatchWarning`; photos where the board is not found are listed in
    ``images_without_board``. Raises :class:`InputError` if a file is unreadable or
    fewer than 3 boards are found.
    """
    paths = [Path(p) for p in paths]
    if not paths:
        raise InputError("calibrate: no images given")
    images = {}
    for p in paths:
        img = imread(p, cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise InputError(f"{p}: not a readable image")
        images[p] = img
    sizes = Counter((im.shape[1], im.shape[0]) for im in images.values())
    size = sizes.most_common(1)[0][0]
    skipped = []
    for p, im in images.items():
        if (im.shape[1], im.shape[0]) != size:
            skipped.append(str(p))
            warnings.warn(f"{p}: image is {im.shape[1]}x{im.shape[0]}, the others are "
                          f"{size[0]}x{size[1]}; skipped (not resized) for calibration",
                          SizeMismatchWarning, stacklevel=2)
    obj = board_points(pattern)
    obj_pts, img_pts, used, missing = [], [], [], []
    todo = [p for p in paths if str(p) not in skipped]
    with Progress(len(todo), "chessboards", unit="images", enabled=progress) as bar:
        for p in todo:
            corners = find_corners(images[p], pattern)
            if corners is None:
                missing.append(str(p))
            else:
                obj_pts.append(obj)
                img_pts.append(corners)
                used.append(str(p))
            bar.update()
    if len(used) < 3:
        raise InputError(f"calibrate: the {pattern[0]}x{pattern[1]} board was found in only "
                         f"{len(used)} image(s) ({', '.join(used) or 'none'}); need at least 3")
    rms, K, D, _, _ = cv2.calibrateCamera(obj_pts, img_pts, size, None, None)
    return Calibration(K, D.ravel(), size, float(rms), tuple(pattern), used, missing, skipped)


class Undistorter:
    """Undistort frames of one camera with a remap computed once.

    The output keeps the input's camera matrix (no crop, no zoom), so pixel geometry of
    downstream stages (``src_points``) is in the undistorted image of the same size.
    """

    def __init__(self, calibration: Calibration, source: str = "<calibration>") -> None:
        self.calibration = calibration
        self.source = source
        w, h = calibration.image_size
        K, D = calibration.camera_matrix, calibration.dist_coeffs
        # fixed-point maps for cv2.remap (fast), float maps for the tensor path
        self._map1, self._map2 = cv2.initUndistortRectifyMap(K, D, None, K, (w, h),
                                                             cv2.CV_16SC2)
        fx, fy = cv2.initUndistortRectifyMap(K, D, None, K, (w, h), cv2.CV_32FC1)
        grid = np.stack([fx / (w - 1) * 2 - 1, fy / (h - 1) * 2 - 1], axis=-1)
        self._grid = torch.from_numpy(grid.astype(np.float32))[None]  # (1, H, W, 2)

    @classmethod
    def from_file(cls, path: str | Path) -> Undistorter:
        """Load a ``lanetorch calibrate`` JSON file; :class:`InputError` if malformed."""
        return cls(Calibration.load(path), source=str(path))

    @property
    def image_size(self) -> tuple[int, int]:
        return self.calibration.image_size

    def _check(self, w: int, h: int, what: str) -> None:
        if (w, h) != self.image_size:
            raise InputError(f"{what}: frame is {w}x{h} but the calibration {self.source} "
                             f"is for {self.image_size[0]}x{self.image_size[1]} images")

    def apply(self, bgr: np.ndarray, source: str = "frame") -> np.ndarray:
        """``(H, W, 3)`` uint8 BGR -> undistorted ``(H, W, 3)`` uint8 BGR (bilinear)."""
        self._check(bgr.shape[1], bgr.shape[0], source)
        return cv2.remap(bgr, self._map1, self._map2, cv2.INTER_LINEAR)

    def apply_tensor(self, batch: torch.Tensor, source: str = "batch") -> torch.Tensor:
        """``(B, C, H, W)`` float -> undistorted ``(B, C, H, W)`` (bilinear, zeros outside);
        differentiable w.r.t. the pixels."""
        self._check(batch.shape[-1], batch.shape[-2], source)
        grid = self._grid.to(device=batch.device, dtype=batch.dtype)
        return F.grid_sample(batch, grid.expand(batch.shape[0], -1, -1, -1), mode="bilinear",
                             padding_mode="zeros", align_corners=True)
