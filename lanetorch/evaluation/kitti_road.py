"""KITTI road ego-lane scores: the area between the predicted left and right lanes against
the ego-lane mask, as pixel precision / recall / F-measure and IoU, in the image and in a
metric bird's-eye view.

The KITTI road benchmark (Fritsch, Kuehnl, Geiger, ITSC 2013) scores the ego lane
(``um_lane``) as a pixel classification, counts summed over all frames, black pixels of
the ground truth not counted, in a bird's-eye view of 0.05 m cells over ``x`` in
[-10, 10] m and ``z`` in [6, 46] m. The benchmark's view comes from each frame's own
calibration files, which the shared frames lack: here the view is that of the KITTI car
camera as published (f = 721.5377 px, principal point (609.5593, 172.854), 1.65 m over a
flat road, level), scaled to the frame's size. It is the same for every method scored,
so figures compare fairly; they are close to, not equal to, the official ones.

Example:
    >>> import numpy as np
    >>> rec = {"left": {"points": [[400, 374], [560, 200]]},
    ...        "right": {"points": [[800, 374], [650, 200]]}}
    >>> area = predicted_area(rec, (1242, 375))
    >>> bool(area[300, 620]), bool(area[300, 100])
    (True, False)
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from lanetorch.geometry import camera as cam

# the published KITTI car camera (cam 2, rectified) over a flat road
KITTI_CAMERA = {"fx": 721.5377, "fy": 721.5377, "cx": 609.5593, "cy": 172.854,
                "pitch": 0.0, "yaw": 0.0, "roll": 0.0, "height_m": 1.65}
KITTI_IMAGE_SIZE = (1242, 375)
# the benchmark's bird's-eye grid
BEV_X_RANGE_M = (-10.0, 10.0)
BEV_Z_RANGE_M = (6.0, 46.0)
BEV_CELL_M = 0.05


@dataclass
class AreaCounts:
    """Pixel (or cell) counts of one or more frames."""
    tp: int = 0
    fp: int = 0
    fn: int = 0

    def __add__(self, other: AreaCounts) -> AreaCounts:
        return AreaCounts(self.tp + other.tp, self.fp + other.fp, self.fn + other.fn)

    @property
    def precision(self) -> float:
        return self.tp / (self.tp + self.fp) if self.tp + self.fp else 0.0

    @property
    def recall(self) -> float:
        return self.tp / (self.tp + self.fn) if self.tp + self.fn else 0.0

    @property
    def f_measure(self) -> float:
        p, r = self.precision, self.recall
        return 2 * p * r / (p + r) if p + r else 0.0

    @property
    def iou(self) -> float:
        d = self.tp + self.fp + self.fn
        return self.tp / d if d else 0.0

    def summary(self) -> dict:
        return {"tp": self.tp, "fp": self.fp, "fn": self.fn,
                "precision": round(self.precision, 4), "recall": round(self.recall, 4),
                "f": round(self.f_measure, 4), "iou": round(self.iou, 4)}


def predicted_area(record: dict | None, image_size: tuple[int, int]) -> np.ndarray:
    """(H, W) bool: the image area between a record's left and right lane points, over
    the rows both lanes cover. Empty when either lane is missing."""
    w, h = image_size
    out = np.zeros((h, w), np.uint8)
    lanes = []
    for side in ("left", "right"):
        lane = (record or {}).get(side)
        if not lane:
            return out.astype(bool)
        pts = np.asarray(lane["points"], dtype=np.float64).reshape(-1, 2)
        if len(pts) < 2:
            return out.astype(bool)
        lanes.append(pts[np.argsort(pts[:, 1])])
    top = max(lanes[0][0, 1], lanes[1][0, 1])
    bottom = min(lanes[0][-1, 1], lanes[1][-1, 1])
    if bottom <= top:
        return out.astype(bool)
    rows = np.linspace(top, bottom, max(2, int(bottom - top) + 1))
    xl = np.interp(rows, lanes[0][:, 1], lanes[0][:, 0])
    xr = np.interp(rows, lanes[1][:, 1], lanes[1][:, 0])
    poly = np.vstack([np.c_[xl, rows], np.c_[xr, rows][::-1]])
    # the points are pixel centres: cover the bottom row's pixels fully
    poly[:, 1] = np.where(poly[:, 1] >= h - 1.5, h - 0.5, poly[:, 1])
    cv2.fillPoly(out, [np.round(poly * 4).astype(np.int32)], 1, cv2.LINE_8, shift=2)
    return out.astype(bool)


def area_counts(pred: np.ndarray, ego: np.ndarray, valid: np.ndarray) -> AreaCounts:
    """Counts of a predicted area against the ego mask, over ``valid`` pixels only."""
    p, g = pred & valid, ego & valid
    tp = int(np.count_nonzero(p & g))
    return AreaCounts(tp, int(np.count_nonzero(p)) - tp, int(np.count_nonzero(g)) - tp)


def bev_homography(image_size: tuple[int, int]) -> tuple[np.ndarray, tuple[int, int]]:
    """(image -> bird's-eye homography (3, 3), bird's-eye (W, H)) of the benchmark's grid for
    the KITTI camera, its intrinsics scaled to ``image_size``."""
    sx = image_size[0] / KITTI_IMAGE_SIZE[0]
    sy = image_size[1] / KITTI_IMAGE_SIZE[1]
    c = dict(KITTI_CAMERA, fx=KITTI_CAMERA["fx"] * sx, cx=KITTI_CAMERA["cx"] * sx,
             fy=KITTI_CAMERA["fy"] * sy, cy=KITTI_CAMERA["cy"] * sy)
    x0, x1 = BEV_X_RANGE_M
    z0, z1 = BEV_Z_RANGE_M
    size = (int(round((x1 - x0) / BEV_CELL_M)), int(round((z1 - z0) / BEV_CELL_M)))
    # the grid's centre column is x = (x0 + x1) / 2 = 0, as in lanetorch's own views
    H = cam.image_to_bev_from_pose(c["fx"], c["fy"], c["cx"], c["cy"], c["pitch"], c["yaw"],
                                   c["roll"], c["height_m"], size, (BEV_CELL_M, BEV_CELL_M),
                                   z0).numpy()
    return H, size


def to_bev(mask: np.ndarray, H: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """A bool image mask resampled (nearest) onto the bird's-eye grid."""
    return cv2.warpPerspective(mask.astype(np.uint8), H, size, flags=cv2.INTER_NEAREST,
                               borderMode=cv2.BORDER_CONSTANT, borderValue=0) > 0


@dataclass
class KittiFrameScore:
    image: AreaCounts
    bev: AreaCounts
    detected: bool

    def row(self) -> dict:
        return {"area_f_image": round(self.image.f_measure, 4),
                "area_iou_image": round(self.image.iou, 4),
                "area_f_bev": round(self.bev.f_measure, 4),
                "area_iou_bev": round(self.bev.iou, 4), "lanes_predicted": self.detected}


def score_frame(record: dict | None, ego: np.ndarray, valid: np.ndarray) -> KittiFrameScore:
    """Image and bird's-eye counts of one frame."""
    h, w = ego.shape
    pred = predicted_area(record, (w, h))
    H, size = bev_homography((w, h))
    bev = area_counts(to_bev(pred, H, size), to_bev(ego, H, size), to_bev(valid, H, size))
    return KittiFrameScore(area_counts(pred, ego, valid), bev, bool(pred.any()))


def summarise(scores: list[KittiFrameScore]) -> dict:
    """Counts summed over frames (as the benchmark does), then the measures."""
    image, bev = AreaCounts(), AreaCounts()
    for s in scores:
        image, bev = image + s.image, bev + s.bev
    return {"frames": len(scores), "frames_with_lanes": sum(s.detected for s in scores),
            "image": image.summary(), "bev": bev.summary(),
            "bev_grid": {"x_m": list(BEV_X_RANGE_M), "z_m": list(BEV_Z_RANGE_M),
                         "cell_m": BEV_CELL_M, "camera": "KITTI published, level, 1.65 m"}}
