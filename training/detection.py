"""Thresholds chosen by the lanes they make the head find (detection in the loop).

The pixel losses of :mod:`training.losses` judge a threshold by how many lane and
background pixels it gets right. What a user cares about is whether the head then finds
the lanes: a band that lights a few hundred pixels of concrete texture between the lanes
costs little pixel F1 and can pull every sliding window off the lines. So the last stage
of a fit scores settings by detection itself: for each fit frame, the hard-mode binary of
its precomputed features, the region of interest and the opening, the warp, the
bird's-eye length filter and a fresh lane tracker, exactly as inference runs them; the
score is the share of the labelled ego-lane points, within the bird's-eye range, that a
found lane passes within a tolerance of (0 for a frame without lanes). A coordinate search
then switches bands on and off and moves their edges while the score improves.

The tolerance is in metres on the road (``tol_m``), or, with ``tol_px``, in image pixels
at each labelled row, widened by ``1 / cos`` of the labelled lane's slant as TuSimple's
accuracy does (:mod:`lanetorch.evaluation.tusimple`): the lanes are then judged where
they are drawn and scored, in the image. The two differ in where they are strict: 0.3 m
is about 90 px at 2.5 m from a TuSimple camera and 9 px at 25 m, so the metric tolerance
forgives the near rows, which are half the image, and a fit by it can leave every lane
20-30 px off at the bottom of the frame.

With ``pitch_jitter_rad`` each fit frame is also scored seen through the camera pitched
that much up and down: other frames of the same camera see the road a little differently
(the road's slope, the car pitching: on TuSimple's six frames the vanishing row moves by
30 px, 2 degrees), and settings chosen on a few frames through one exact pose would
otherwise learn that pose's accidents.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass
from types import SimpleNamespace

import cv2
import numpy as np

from lanetorch.checkpoint import Band, Checkpoint, from_camera
from lanetorch.evaluation.tusimple import lane_angle_rad, sample_lane, scaled_threshold_px
from lanetorch.geometry.camera import image_points_to_bev
from lanetorch.lanes.extrapolate import support_rows
from lanetorch.lanes.tracker import LaneTracker
from lanetorch.output.records import lane_image_points
from lanetorch.threshold.border import border_length_px, pack
from lanetorch.threshold.morphology import bev_length_filter, bev_length_px, remove_small_blobs
from lanetorch.threshold.roi import roi_mask_u8

TOL_M = 0.3
# half a prediction's row step: a label row this close to a predicted lane's end is covered
# (as lanetorch.evaluation.evaluate.PRED_REACH_PX)
_REACH_PX = 5.0


def image_tolerance_px(image_width_px: float) -> float:
    """TuSimple's 20 px at 1280 px, scaled to ``image_width_px``: the ``tol_px`` that
    scores a fit frame as the benchmarks score a frame."""
    return scaled_threshold_px(image_width_px)


@dataclass
class _Frame:
    planes: dict[str, np.ndarray]          # uint8 (H, W) per feature plane
    ego_bev: list[np.ndarray] | None       # (N, 2) bird's-eye (u, v) of each ego lane
    # image (x, y) of each ego lane's labelled points inside the bird's-eye range, and the
    # slant-widened tolerance of each (image scoring)
    ego_img: list[np.ndarray] | None = None
    tol_img: list[float] | None = None
    # the geometry this frame is seen through: image_to_bev (3, 3) and what
    # lane_image_points needs (image_size, bev_size, bev_to_image)
    H: np.ndarray | None = None
    view: object = None
    cache_key: tuple | None = None         # the thresholds the cached bird's-eye is of
    cache: np.ndarray | None = None
    border_key: tuple | None = None        # the same for the road-border pixels
    border: np.ndarray | None = None


def _thresholds_key(th) -> tuple:
    return tuple((n, b.low, b.high, b.enabled) for n, b in
                 ((n, getattr(th, n)) for n in ("gradient", "color", "white_l", "yellow_h",
                                                "marking", "edge", "marking_s"))) \
        + (th.yellow_s_min,)


class DetectionScorer:
    """Scores threshold settings on fit frames by the lanes the head finds.

    Args:
        ckpt: the geometry, region of interest, morphology and head to score with.
        frames: :class:`training.dataset.FitFrame` with features named by ``names``.
        names: the feature planes' names (:func:`training.features.feature_names`).
    """

    def __init__(self, ckpt: Checkpoint, frames, names: list[str], tol_m: float = TOL_M,
                 tol_px: float | None = None, pitch_jitter_rad: float = 0.0,
                 area: bool = False):
        self.ckpt, self.tol_m, self.tol_px, self.area = ckpt, tol_m, tol_px, area
        # the opening and blob removal act on the whole frame, so the region is too
        self.roi = roi_mask_u8(ckpt.image_size, ckpt.roi)
        self.H = np.asarray(ckpt.image_to_bev, np.float64)
        self.len_px = bev_length_px(ckpt)
        views = [(self.H, ckpt)]
        if pitch_jitter_rad > 0 and ckpt.camera:
            cam = dict(ckpt.camera)
            z_near = cam.pop("z_near_m")
            for d in (-pitch_jitter_rad, pitch_jitter_rad):
                v = from_camera(ckpt.name, ckpt.image_size, ckpt.bev_size,
                                ckpt.metres_per_pixel, z_near, dict(cam, pitch=cam["pitch"] + d))
                views.append((np.asarray(v.image_to_bev, np.float64), v))
        self.frames: list[_Frame] = []
        for f in frames:
            planes = {n: f.features[i].numpy() for i, n in enumerate(names)}
            for H, v in views:
                self.frames.append(self._frame(f, planes, H, v))
        self.scored = [f for f in self.frames if f.ego_bev is not None]
        # road-border pixels (lanetorch.threshold.border) need the edge filter's plane
        self.has_edge_plane = "edge" in names
        # the settings set_head starts from
        self.initial = {"bev_min_length_m": ckpt.morphology.bev_min_length_m,
                        "border_min_length_m": ckpt.morphology.border_min_length_m,
                        "border_edge_low": ckpt.thresholds.border.low
                        if ckpt.thresholds.border.enabled else 0.0,
                        **dataclasses.asdict(ckpt.line_fit)}

    def _frame(self, f, planes, H, view) -> _Frame:
        """One fit frame seen through the homography ``H`` of checkpoint ``view``."""
        wb, hb = self.ckpt.bev_size
        tol_px = self.tol_px
        ego, ego_img, tol_img = None, None, None
        if f.ego is not None:
            ego, ego_img, tol_img = [], [], []
            for pts in f.ego:
                pts = np.asarray(pts, np.float64).reshape(-1, 2)
                uv = image_points_to_bev(H, pts)
                keep = np.isfinite(uv).all(1) & (uv[:, 1] >= 0) & (uv[:, 1] <= hb - 1) \
                    & (uv[:, 0] >= 0) & (uv[:, 0] <= wb - 1)
                ego.append(uv[keep])
                ego_img.append(pts[keep])
                angle = lane_angle_rad(pts[:, 0], pts[:, 1]) if len(pts) > 1 else 0.0
                tol_img.append((tol_px or 0.0) / np.cos(angle))
            if min(len(e) for e in ego) < 2:
                ego, ego_img, tol_img = None, None, None
        shape = SimpleNamespace(image_size=view.image_size, bev_size=view.bev_size,
                                bev_to_image=view.bev_to_image)
        return _Frame(planes, ego, ego_img, tol_img, H, shape)

    def binary(self, frame: _Frame, th) -> np.ndarray:
        """The hard-mode combined binary (H, W) uint8 0/1 of one frame's planes."""
        out = np.zeros(self.roi.shape, np.uint8)

        def level_band(plane, b):
            lo, hi = int(np.ceil(b.low)), int(np.floor(b.high))
            if lo > hi or lo > 255 or hi < 0:
                return np.zeros_like(out)
            return cv2.inRange(plane, max(lo, 0), min(hi, 255)) >> 7

        for name in ("gradient", "marking", "edge", "white_l"):
            b = getattr(th, name)
            if b.enabled:
                m = level_band(frame.planes[name], b)
                if name == "marking" and th.marking_s.enabled and "marking_s" in frame.planes:
                    m &= level_band(frame.planes["marking_s"], th.marking_s)
                out |= m
        if th.color.enabled:
            out |= level_band(frame.planes["color"], th.color)
        if th.yellow_h.enabled:
            hue = level_band(frame.planes["yellow_h"], th.yellow_h)
            sat = level_band(frame.planes["yellow_s"], Band(th.yellow_s_min, 255.0))
            out |= hue & sat
        out &= self.roi
        m = self.ckpt.morphology
        if m.open_kernel_px > 1:
            k = m.open_kernel_px
            r0 = (k - 1) // 2
            kernel = np.ones((k, k), np.uint8)
            out = cv2.dilate(cv2.erode(out, kernel, anchor=(r0, r0)), kernel,
                             anchor=(k - 1 - r0, k - 1 - r0))
        if m.min_blob_px > 0:
            out = remove_small_blobs(out, m.min_blob_px)
        return out

    def set_head(self, **changes) -> None:
        """Score with other head settings: ``bev_min_length_m`` or ``border_min_length_m``
        (morphology), ``border_edge_low`` (the ``border`` band's low edge; 0: off) or any
        ``LineFitParams`` field."""
        m, lf, th = self.ckpt.morphology, self.ckpt.line_fit, self.ckpt.thresholds
        for key in ("bev_min_length_m", "border_min_length_m"):
            if key in changes:
                m = dataclasses.replace(m, **{key: changes.pop(key)})
        if "border_edge_low" in changes:
            low = float(changes.pop("border_edge_low"))
            th = dataclasses.replace(th, border=Band(low if low > 0 else th.border.low,
                                                     255.0, low > 0))
        lf = dataclasses.replace(lf, **changes)
        self.ckpt = dataclasses.replace(self.ckpt, morphology=m, line_fit=lf, thresholds=th)
        self.len_px = bev_length_px(self.ckpt)

    def bev(self, frame: _Frame, th) -> np.ndarray:
        key = _thresholds_key(th)
        if frame.cache_key != key:
            # the warped binary depends on the thresholds only: head settings reuse it
            wb, hb = self.ckpt.bev_size
            warped = cv2.warpPerspective(self.binary(frame, th) * np.uint8(255), frame.H,
                                         (wb, hb), flags=cv2.INTER_LINEAR,
                                         borderMode=cv2.BORDER_CONSTANT)
            frame.cache_key, frame.cache = key, (warped >= 128).astype(np.uint8)
        bev = frame.cache
        bev = bev_length_filter(bev, self.len_px) if self.len_px > 1 else bev
        b = self.ckpt.thresholds.border
        if not (b.enabled and self.has_edge_plane):
            return bev
        return pack(bev, self.border_bev(frame))

    def border_bev(self, frame: _Frame) -> np.ndarray:
        """The road-border pixels (lanetorch.threshold.border) of a frame in the
        bird's-eye view, 0/1, after their length filter."""
        b, k = self.ckpt.thresholds.border, border_length_px(self.ckpt)
        key = (b.low, b.high, k)
        if frame.border_key != key:
            lo, hi = int(np.ceil(b.low)), int(np.floor(b.high))
            m = (cv2.inRange(frame.planes["edge"], max(lo, 0), min(hi, 255)) >> 7) & self.roi
            wb, hb = self.ckpt.bev_size
            warped = cv2.warpPerspective(m * np.uint8(255), frame.H, (wb, hb),
                                         flags=cv2.INTER_LINEAR,
                                         borderMode=cv2.BORDER_CONSTANT)
            border = (warped >= 128).astype(np.uint8)
            frame.border_key = key
            frame.border = bev_length_filter(border, k) if k > 1 else border
        return frame.border

    def frame_score(self, frame: _Frame, th) -> float:
        ck = self.ckpt
        tracker = LaneTracker(ck.line_fit, ck.bev_size, ck.metres_per_pixel,
                              (ck.camera or {}).get("height_m"),
                              (ck.camera or {}).get("z_near_m"))
        res = tracker.update(self.bev(frame, th))
        if not res.detected:
            return 0.0
        shares = []
        # the lanes as lanes.jsonl reports them: the tangent beyond the rows seen
        sup = support_rows(res, ck.bev_size[1])
        if self.area:
            pred = [np.asarray(lane_image_points(c, frame.view, support_rows_px=r),
                               np.float64).reshape(-1, 2)
                    for c, r in zip((res.left, res.right), sup, strict=True)]
            return ego_area_f(pred, frame.ego_img)
        if self.tol_px:
            for coeffs, lab, tol, r in zip((res.left, res.right), frame.ego_img,
                                           frame.tol_img, sup, strict=True):
                pred = np.asarray(lane_image_points(coeffs, frame.view, support_rows_px=r),
                                  np.float64).reshape(-1, 2)
                xs = sample_lane(pred, lab[:, 1], reach_px=_REACH_PX)
                shares.append(float(np.mean((xs >= 0) & (np.abs(xs - lab[:, 0]) < tol))))
            return float(np.mean(shares))
        mx = ck.metres_per_pixel[0]
        for coeffs, lab in zip((res.left, res.right), frame.ego_bev, strict=True):
            err = np.abs(np.polyval(coeffs, lab[:, 1]) - lab[:, 0]) * mx
            shares.append(float(np.mean(err <= self.tol_m)))
        return float(np.mean(shares))

    def scores(self, th) -> np.ndarray:
        """:meth:`frame_score` of every frame with ego labels, in order."""
        return np.array([self.frame_score(f, th) for f in self.scored], np.float64)

    def score(self, th) -> float:
        """Mean over the frames with ego labels of :meth:`frame_score`."""
        return float(np.mean(self.scores(th))) if self.scored else 0.0


def _along_rows(points: np.ndarray, rows: np.ndarray,
                reach_px: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """x of a polyline (N, 2) at ``rows`` by linear interpolation, and where it is defined
    (inside its row span widened by ``reach_px``). Not ``tusimple.sample_lane``: its ``-2``
    for "absent" is a real x for a lane that leaves the image on the left, whose area
    counts."""
    if len(points) == 0:
        return np.zeros(len(rows)), np.zeros(len(rows), bool)
    order = np.argsort(points[:, 1], kind="stable")
    py, px = points[order, 1], points[order, 0]
    inside = (rows >= py[0] - reach_px) & (rows <= py[-1] + reach_px)
    return np.interp(rows, py, px), inside


def ego_area_f(pred: list[np.ndarray], labels: list[np.ndarray]) -> float:
    """F-measure (Dice) of the ego-lane area in the image, row by row: the span between the
    predicted left and right lanes (image (x, y) polylines) against the span between the
    labelled left and right borders, over the rows both labelled borders cover. The
    KITTI road benchmark's pixel F of one frame, from polylines.

    Example:
        >>> import numpy as np
        >>> lab = [np.array([[100.0, 200], [100, 300]]), np.array([[300.0, 200], [300, 300]])]
        >>> pred = [np.array([[150.0, 200], [150, 300]]), np.array([[300.0, 200], [300, 300]])]
        >>> round(ego_area_f(pred, lab), 3)   # 150 of 200 px per row found, nothing false
        0.857
    """
    lo = max(float(lab[:, 1].min()) for lab in labels)
    hi = min(float(lab[:, 1].max()) for lab in labels)
    if hi < lo:
        return 0.0
    rows = np.arange(np.ceil(lo), np.floor(hi) + 1.0)
    (gl, _), (gr, _) = (_along_rows(lab, rows) for lab in labels)
    (pl, okl), (pr, okr) = (_along_rows(p, rows, _REACH_PX) for p in pred)
    have = okl & okr
    label_area = np.clip(gr - gl, 0, None).sum()
    pred_area = np.where(have, np.clip(pr - pl, 0, None), 0.0).sum()
    inter = np.where(have, np.clip(np.minimum(gr, pr) - np.maximum(gl, pl), 0, None), 0.0)
    total = label_area + pred_area
    return float(2.0 * inter.sum() / total) if total > 0 else 0.0


class _Judge:
    """Whether a change of settings is better: the mean score gains at least ``min_gain``
    and none of ``folds`` contiguous blocks of the frames (other drives, other streets)
    scores worse, so a change that helps some frames by hurting others is not taken."""

    def __init__(self, n: int, folds: int, min_gain: float):
        self.blocks = [np.arange(n)[k * n // folds:(k + 1) * n // folds]
                       for k in range(max(1, min(folds, n)))]
        self.min_gain = min_gain

    def better(self, new: np.ndarray, old: np.ndarray) -> bool:
        if len(new) == 0 or new.mean() <= old.mean() + self.min_gain:
            return False
        return all(new[b].mean() >= old[b].mean() - 1e-9 for b in self.blocks if len(b))


# head settings the detection stage may choose among: pixels in runs shorter than this
# along the road are dropped (0 keeps raised pavement markers, 1 m keeps only long paint),
# and how significant a histogram peak must be to start a lane: at most a fifth of the
# side's highest, since a dashed line paints a quarter to a third of the road it runs
# along (3 m dashes, 9 m gaps in the US; 3 m / 6 m, 6 m / 12 m in Europe) and a share
# above that passes over a dashed ego line for the solid line one lane beyond it
# (0.5 was an option until 2026-12-24: three-frame TuSimple fits took it and lost the
# lanes of the frames they did not see, a lane of 6-7 m)
HEAD_OPTIONS = {"bev_min_length_m": (0.0, 0.25, 0.5, 1.0),
                "base_peak_share": (0.05, 0.1, 0.2),
                "pair_rank_cost_m": (0.0, 0.25, 0.5, 1.0),
                "near_weight_power": (0.0, 1.0, 2.0)}
# with the edge filter's plane: whether the road's borders without paint are looked for
# where the paint gives no lane of a plausible width (lanetorch.threshold.border), at
# which step (0: off), and how far along the road they must run
BORDER_OPTIONS = {"border_edge_low": (0.0, 15.0, 25.0),
                  "border_min_length_m": (1.0, 2.0, 4.0)}


def tune_for_detection(th, scorer: DetectionScorer, candidates: tuple[str, ...],
                       sweeps: int = 3, min_gain: float = 0.005,
                       steps: tuple[float, ...] = (4.0, 8.0, 16.0, 32.0, 64.0),
                       head_options: dict | None = None,
                       folds: int = 2) -> tuple[object, dict, list]:
    """Coordinate search on the detection score: each candidate band in turn is switched
    on or off, or has its low or high edge moved by one of ``steps`` (0-255 levels; hue
    by half), and each head setting of ``head_options`` (default :data:`HEAD_OPTIONS`)
    (and, where the frames carry the edge filter's plane, :data:`BORDER_OPTIONS`)
    tries its values, keeping the best change that gains at least ``min_gain``; up to
    ``sweeps`` rounds, and only where none of ``folds`` contiguous blocks of the frames
    gets worse (:class:`_Judge`: a search on a few dozen frames otherwise learns their
    accidents). Returns the thresholds, the head settings chosen and the trace
    [(band or setting, change, score)]."""
    th = copy.deepcopy(th)
    if head_options is None:
        head_options = {**HEAD_OPTIONS, **(BORDER_OPTIONS if scorer.has_edge_plane else {})}
    head: dict = {}
    best_scores = scorer.scores(th)
    judge = _Judge(len(best_scores), folds, min_gain)
    best = float(best_scores.mean()) if len(best_scores) else 0.0
    trace: list = [("start", "", round(best, 4))]
    for _ in range(sweeps):
        improved = False
        for key, values in head_options.items():
            current = head.get(key)
            choice = None
            for value in values:
                scorer.set_head(**{key: value})
                new = scorer.scores(th)
                if judge.better(new, best_scores) and (choice is None or
                                                       new.mean() > choice[0].mean()):
                    choice = (new, value)
            if choice is not None:
                best_scores, value = choice
                best = float(best_scores.mean())
                head[key] = value
                trace.append((key, f"{value}", round(best, 4)))
                improved = True
            if key in head:
                scorer.set_head(**{key: head[key]})
            elif current is None:
                scorer.set_head(**{key: _initial(scorer, key)})
        for name in candidates:
            top = 180.0 if name == "yellow_h" else 255.0
            scale = 0.5 if name == "yellow_h" else 1.0
            band = getattr(th, name)
            options = [Band(band.low, band.high, not band.enabled)]
            if band.enabled:
                for d in steps:
                    d *= scale
                    for lo, hi in ((band.low - d, band.high), (band.low + d, band.high),
                                   (band.low, band.high - d), (band.low, band.high + d)):
                        lo, hi = max(0.0, lo), min(top, hi)
                        if hi - lo >= 1.0:
                            options.append(Band(lo, hi, True))
            choice = None
            for opt in options:
                setattr(th, name, opt)
                if not any(getattr(th, n).enabled for n in candidates):
                    continue
                new = scorer.scores(th)
                if judge.better(new, best_scores) and (choice is None or
                                                       new.mean() > choice[0].mean()):
                    choice = (new, opt)
            setattr(th, name, band)
            if choice is not None:
                best_scores, opt = choice
                best = float(best_scores.mean())
                setattr(th, name, opt)
                change = ("on" if opt.enabled and not band.enabled else
                          "off" if not opt.enabled else f"{opt.low:.0f}-{opt.high:.0f}")
                trace.append((name, change, round(best, 4)))
                improved = True
        if not improved:
            break
    return th, head, trace


def _initial(scorer: DetectionScorer, key: str):
    return scorer.initial[key]
