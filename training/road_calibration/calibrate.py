"""Calibrate a camera on the road from its own unlabelled frames: pose, focal length,
bird's-eye view and thresholds. See docs/calibrate-road.md.

Stages (each with the evidence it uses):

1. **Segments** (:mod:`.evidence`): in every frame, the straight lines meeting in one
   vanishing point from both sides; their median gives a first horizon, heading and
   height, with the focal length given or a prior.
2. **Lanes** (:mod:`.detections`, :mod:`.lane_lines`): the real-road head on a
   bird's-eye view built for that camera (:mod:`.start`); in each frame with a confident
   detection and no sharp bend, the crossing and slopes of the ego lanes' tangents; their
   consensus is the camera (twice: the second view is built from the first's camera).
3. **Focal length** (:mod:`.focal`), unless given: the period of the broken lines
   against ``dash_period_m``; the camera is refocused with the horizon kept, and stage 2
   is run once more.
4. **Uncertainty**: stage 2's consensus on :data:`SUBSETS` blocks of the frames
   (consecutive stretches of a drive), and the spread of what they give.
5. **Thresholds** (:mod:`.thresholds`): fitted on the confident detections, kept if
   they find confident lanes in more frames than the start's (not fitted when the start
   finds them in every frame).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np

from lanetorch.checkpoint import Checkpoint, Thresholds
from lanetorch.io.progress import Progress
from training.road_calibration import focal as focal_mod
from training.road_calibration.detections import (
    Detection,
    detect,
    label_polylines,
    summary,
)
from training.road_calibration.evidence import (
    FrameEvidence,
    Horizon,
    camera_from_horizon,
    consensus,
    frame_evidence,
    horizon_from,
    vanishing_point_of,
)
from training.road_calibration.hood import hood_rows_px
from training.road_calibration.lane_lines import LinePair, as_points, line_pair
from training.road_calibration.start import far_row_px, road_checkpoint

# focal length prior when none is given and no broken lines tell it: a 67 degree
# horizontal field of view (between the KITTI car camera's 81 and a 50-60 degree
# automotive front camera's)
DEFAULT_FX_PER_WIDTH = 0.75
SUBSETS = 5
# a measured focal length further than this factor from the prior is not believed
MAX_FOCAL_FACTOR = 3.0
# evidence below these is reported as weak
MIN_CARRYING_FRAMES = 8
MIN_CARRYING_SHARE = 0.2
MAX_HORIZON_SPREAD_PX = 0.02      # share of the height, between subsets
MAX_HEIGHT_SPREAD = 0.05          # share, between subsets
DARK_GREY = 30.0                  # median grey of the lower half below this: night


class RoadCalibrationError(ValueError):
    """The frames do not carry enough evidence to calibrate; the message says why."""


@dataclass
class RoadCalibrationConfig:
    """Settings of :func:`calibrate_road` (the CLI exposes them)."""
    lane_width_m: float = 3.6
    dash_period_m: float | None = focal_mod.DEFAULT_DASH_PERIOD_M
    fx: float | None = None          # focal length (px); None: measured or the prior
    fy: float | None = None
    cx: float | None = None          # principal point (px); None: the image centre
    cy: float | None = None
    hood_rows_px: int | None = None  # None: found (:mod:`.hood`)
    sequence: bool = True            # the frames are one drive in order
    fit_thresholds: bool = True
    threshold_frames: int = 16
    steps: int = 100
    seed: int = 0
    name: str = "calibrated"
    # labels instead of the head's own lanes: a folder and its format (training.dataset)
    labels: str | None = None
    labels_format: str = "culane"


@dataclass
class Estimate:
    """One camera estimate and where it came from."""
    camera: dict[str, float]
    horizon: Horizon
    pairs: list[LinePair]
    dets: list[Detection]
    ckpt: Checkpoint


@dataclass
class RoadCalibration:
    """The result: the checkpoint, the report (JSON-ready) and what the pictures need."""
    checkpoint: Checkpoint
    report: dict
    evidence: list[FrameEvidence] = field(repr=False)
    final: Estimate = field(repr=False)
    warnings: list[str] = field(default_factory=list)


def camera_summary(camera: dict[str, float]) -> dict[str, float]:
    """The camera in the report's units: angles in degrees, the horizon row and the
    vanishing point (px)."""
    u, v = vanishing_point_of(camera)
    return {"fx_px": round(camera["fx"], 2), "fy_px": round(camera["fy"], 2),
            "cx_px": round(camera["cx"], 2), "cy_px": round(camera["cy"], 2),
            "pitch_deg": round(math.degrees(camera["pitch"]), 3),
            "yaw_deg": round(math.degrees(camera["yaw"]), 3),
            "roll_deg": round(math.degrees(camera["roll"]), 3),
            "height_m": round(camera["height_m"], 4),
            "horizon_row_px": round(v, 2), "vanishing_point_px": [round(u, 2), round(v, 2)]}


def _pairs(dets: list[Detection], ckpt: Checkpoint) -> list[LinePair]:
    out = []
    for d in dets:
        if not d.gentle:
            continue
        lines = label_polylines(d, ckpt)
        if lines is not None:
            p = line_pair(d.index, *lines)
            if p is not None:
                out.append(p)
    return out


def _blocks(indices: list[int], k: int) -> list[set[int]]:
    """``indices`` cut into ``k`` consecutive blocks of about equal size."""
    order = sorted(indices)
    cuts = np.linspace(0, len(order), k + 1).round().astype(int)
    return [set(order[cuts[i]:cuts[i + 1]]) for i in range(k) if cuts[i + 1] > cuts[i]]


class RoadCalibrator:
    """Runs the stages of the module docstring on BGR frames of one camera."""

    def __init__(self, frames: list[np.ndarray], config: RoadCalibrationConfig,
                 sources: list[str] | None = None, progress: bool = True,
                 label_lanes: dict[int, tuple[np.ndarray, np.ndarray]] | None = None):
        if not frames:
            raise RoadCalibrationError("no frames to calibrate on")
        h, w = frames[0].shape[:2]
        for i, f in enumerate(frames):
            if f.shape[:2] != (h, w):
                raise RoadCalibrationError(
                    f"{(sources or [f'frame {i}'] * len(frames))[i]}: frame is "
                    f"{f.shape[1]}x{f.shape[0]}, the first was {w}x{h}: one camera at a time")
        self.frames, self.cfg = frames, config
        self.sources = sources or [f"frame {i}" for i in range(len(frames))]
        self.size = (w, h)
        self.progress = progress
        c = config
        self.fx_given = c.fx is not None
        fx = c.fx if c.fx is not None else DEFAULT_FX_PER_WIDTH * w
        self.intrinsics = {"fx": float(fx), "fy": float(c.fy if c.fy is not None else fx),
                           "cx": float(c.cx if c.cx is not None else w / 2.0),
                           "cy": float(c.cy if c.cy is not None else h / 2.0)}
        self.trace: list[dict] = []
        self.warnings: list[str] = []
        # frame index -> the labelled ego lanes' image polylines (labels mode)
        self.label_lanes = label_lanes

    # -- stages --------------------------------------------------------------------
    def segment_evidence(self) -> list[FrameEvidence]:
        rng = np.random.default_rng(self.cfg.seed)
        out = []
        with Progress(len(self.frames), "lines", enabled=None if self.progress else False) \
                as bar:
            for i, f in enumerate(self.frames):
                out.append(frame_evidence(f, i, rng, keep_segments=True))
                bar.update()
        return out

    def camera_from(self, hz: Horizon, intrinsics: dict) -> dict[str, float]:
        return camera_from_horizon(hz, intrinsics["fx"], intrinsics["fy"], intrinsics["cx"],
                                   intrinsics["cy"], self.cfg.lane_width_m)

    def lanes_round(self, camera: dict, label: str) -> Estimate | None:
        """Stage 2 once: detect with ``camera``'s start, the consensus of the pairs."""
        ckpt = road_checkpoint(camera, self.size, self.cfg.name, self.hood)
        dets = detect(ckpt, self.frames, self.cfg.sequence)
        pairs = _pairs(dets, ckpt) if self.label_lanes is None else self._label_pairs(ckpt)
        hz = consensus(as_points(pairs), self.size)
        self.trace.append({"stage": label, "camera": camera_summary(camera),
                           "detections": summary(dets), "line_pairs": len(pairs),
                           "pairs_agreeing": len(hz.frames) if hz else 0})
        if hz is None:
            return None
        intr = {k: camera[k] for k in ("fx", "fy", "cx", "cy")}
        new = self.camera_from(hz, intr)
        return Estimate(new, hz, pairs, dets, ckpt)

    def _label_pairs(self, ckpt: Checkpoint) -> list[LinePair]:
        """Line pairs of the labelled ego lanes over the rows of ``ckpt``'s bird's-eye view
        (the same stretch of road the head's lanes are fitted over)."""
        cam = ckpt.camera
        z_far = cam["z_near_m"] + ckpt.bev_size[1] * ckpt.metres_per_pixel[1]
        rows = (far_row_px(cam, z_far), self.size[1] - 1 - self.hood)
        out = []
        for i, (left, right) in sorted(self.label_lanes.items()):
            p = line_pair(i, left, right, rows)
            if p is not None:
                out.append(p)
        return out

    def measure_focal(self, est: Estimate) -> tuple[dict, dict]:
        """Stage 3 on ``est``: the refocused camera and the report entry."""
        cfg = self.cfg
        # the lanes are where the estimate's detections put them in the image; distances
        # along the road are the estimated camera's
        horizons = {p.index: p.v for p in est.pairs if p.index in set(est.horizon.frames)}
        z, profiles = focal_mod.lane_profiles(est.camera, self.size, self.frames, est.dets,
                                              est.ckpt, self.hood, horizons)
        dp = focal_mod.dash_period(z, profiles)
        entry = {"assumed_period_m": cfg.dash_period_m, "lanes": dp.lanes,
                 "frames": dp.frames, "peak": round(dp.peak, 3),
                 "measured_period_m": None if dp.period_m is None else round(dp.period_m, 3),
                 "fx_before_px": round(est.camera["fx"], 2)}
        self.dash = (z, profiles, dp)
        if dp.period_m is None:
            why = "no straight stretch" if not any(d.straight for d in est.dets) else \
                "no broken lines" if dp.lanes == 0 else "no consistent broken-line period"
            entry["source"] = f"prior ({why})"
            return est.camera, entry
        fx = est.camera["fx"] * cfg.dash_period_m / dp.period_m
        w = self.size[0]
        if not (w * DEFAULT_FX_PER_WIDTH / MAX_FOCAL_FACTOR <= fx
                <= w * DEFAULT_FX_PER_WIDTH * MAX_FOCAL_FACTOR):
            entry["source"] = f"prior (the period gave {fx:.0f} px, not believed)"
            return est.camera, entry
        entry["source"] = "broken-line period"
        entry["fx_px"] = round(fx, 2)
        return focal_mod.refocus(est.camera, fx), entry

    def uncertainty(self, est: Estimate) -> dict:
        """Stage 4: the spread (standard deviation) of each value over frame blocks."""
        frames = sorted(set(est.horizon.frames))
        values: dict[str, list[float]] = {}
        blocks = _blocks(frames, SUBSETS)
        for block in blocks:
            hz = consensus(as_points([p for p in est.pairs if p.index in block]), self.size)
            if hz is None:
                continue
            intr = {k: est.camera[k] for k in ("fx", "fy", "cx", "cy")}
            cam = self.camera_from(hz, intr)
            for k, v in camera_summary(cam).items():
                if isinstance(v, float):
                    values.setdefault(k, []).append(v)
        # the intrinsics are the same in every block, and so is a roll assumed level
        held = ("fx", "fy", "cx", "cy") + (("roll",) if est.horizon.tilt is None else ())
        out = {k: round(float(np.std(v)), 4) for k, v in values.items()
               if len(v) >= 2 and not k.startswith(held)}
        if not self.fx_given and getattr(self, "dash", None) is not None:
            z, profiles, dp = self.dash
            fxs = []
            for block in _blocks(sorted({i for i, _ in profiles}), SUBSETS):
                sub = focal_mod.dash_period(z, profiles, block)
                if sub.period_m and dp.period_m:
                    fxs.append(est.camera["fx"] * dp.period_m / sub.period_m)
            if len(fxs) >= 2:
                out["fx_px"] = round(float(np.std(fxs)), 2)
        out["subsets"] = len(blocks)
        return out

    def fit_labelled_thresholds(self, start: Checkpoint, fc, features: Checkpoint
                                ) -> tuple[Checkpoint, dict]:
        """Stage 5 with labels: the fit of ``lanetorch fit`` on the labelled frames with the
        geometry held; the fitted bands are kept if the head finds the labelled lanes
        better with them (:class:`training.detection.DetectionScorer`)."""
        from training.dataset import load_frames
        from training.detection import DetectionScorer
        from training.features import feature_names
        from training.fit import fit

        cfg = self.cfg
        tf = load_frames(cfg.labels, cfg.labels_format, features, cfg.threshold_frames,
                         lane_width_m=cfg.lane_width_m, progress=self.progress)
        result = fit(start, tf, fc, progress=self.progress)
        scorer = DetectionScorer(start, tf, feature_names(features.thresholds))
        before, after = scorer.score(start.thresholds), scorer.score(result.checkpoint.thresholds)
        entry = {"start": _bands(start.thresholds), "fitted": _bands(result.checkpoint.thresholds),
                 "training_frames": len(tf), "seconds": round(result.seconds, 2),
                 "label_points_found_start": round(before, 4),
                 "label_points_found_fitted": round(after, 4)}
        if after > before:
            entry["kept"] = "fitted"
            return result.checkpoint, entry
        entry["kept"] = "start (the head finds the labelled lanes no better with the fitted bands)"
        return start, entry

    def fit_thresholds(self, est: Estimate) -> tuple[Checkpoint, dict]:
        """Stage 5; returns the checkpoint to ship and the report entry."""
        from training.fit import FitConfig, candidate_thresholds, fit
        from training.road_calibration.thresholds import training_frames

        cfg = self.cfg
        start = road_checkpoint(est.camera, self.size, cfg.name, self.hood)
        if self.label_lanes is not None:
            fc = FitConfig(steps=cfg.steps, seed=cfg.seed, fit_geometry=False,
                           tune_detection=True, bev_range="init", polish_iterations=0)
            features = dataclasses.replace(start, thresholds=candidate_thresholds(
                start.thresholds, fc.candidate_bands))
            return self.fit_labelled_thresholds(start, fc, features)
        dets = detect(start, self.frames, cfg.sequence)
        start_conf = sum(d.confident for d in dets)
        entry = {"start": _bands(start.thresholds), "confident_frames_start": start_conf}
        if start_conf == len(dets):
            entry["kept"] = ("start (confident lanes in every frame already: the fit could "
                             "not find more)")
            return start, entry
        fc = FitConfig(steps=cfg.steps, seed=cfg.seed, fit_geometry=False, select_bands=False,
                       tune_detection=True, bev_range="init", polish_iterations=0)
        features = dataclasses.replace(start, thresholds=candidate_thresholds(
            start.thresholds, fc.candidate_bands))
        tf = training_frames(self.frames, dets, start, features, cfg.lane_width_m,
                             cfg.threshold_frames, self.sources)
        if len(tf) < 3:
            entry["kept"] = "start (fewer than 3 confident detections to train on)"
            return start, entry
        result = fit(start, tf, fc, progress=self.progress)
        fitted = result.checkpoint
        fitted_dets = detect(fitted, self.frames, cfg.sequence)
        fitted_conf = sum(d.confident for d in fitted_dets)
        entry.update(fitted=_bands(fitted.thresholds), confident_frames_fitted=fitted_conf,
                     training_frames=len(tf), seconds=round(result.seconds, 2))
        if fitted_conf > start_conf:
            entry["kept"] = "fitted"
            return fitted, entry
        entry["kept"] = ("start (the fitted bands found confident lanes in no more frames: "
                         "the simpler start is kept)")
        return start, entry

    # -- all of it -----------------------------------------------------------------
    def run(self) -> RoadCalibration:
        t0 = time.perf_counter()
        cfg = self.cfg
        n = len(self.frames)
        evidence = self.segment_evidence()
        self.hood = cfg.hood_rows_px if cfg.hood_rows_px is not None else \
            hood_rows_px(evidence, self.size)
        hz0 = horizon_from(evidence, self.size)
        strong = sum(e.strong for e in evidence)
        if hz0 is None:
            raise RoadCalibrationError(
                f"straight lane lines meeting in one point were found in {strong} of {n} "
                "frames (3 needed): night, no markings, or a curvy drive?")
        camera = self.camera_from(hz0, self.intrinsics)
        self.trace.append({"stage": "segments", "camera": camera_summary(camera),
                           "strong_frames": strong, "agreeing": len(hz0.frames)})
        est = None
        for r in range(2):
            nxt = self.lanes_round(camera, f"lanes {r + 1}")
            if nxt is None:
                break
            est, camera = nxt, nxt.camera
        if est is None and self.label_lanes is not None:
            raise RoadCalibrationError(
                f"{cfg.labels}: fewer than 3 labelled frames with both ego lanes whose "
                "tangents meet above them")
        if est is None:
            raise RoadCalibrationError(
                f"the lane head found a confident ego lane without a sharp bend in fewer than 3 "
                f"of {n} frames with the camera the line segments gave: no markings on both "
                "sides, or a curvy drive?")
        focal_entry = {"source": "given", "fx_px": self.intrinsics["fx"]}
        if not self.fx_given and cfg.dash_period_m:
            camera, focal_entry = self.measure_focal(est)
            if camera is not est.camera:
                nxt = self.lanes_round(camera, "lanes after focal length")
                if nxt is not None:
                    est = nxt
                else:
                    # the camera of the measured focal length was not kept: say so, not
                    # "from the broken-line period" beside the prior's value
                    focal_entry = dict(focal_entry, source=(
                        f"prior (the period gave {focal_entry['fx_px']:.0f} px, but with it "
                        "too few frames had confident lanes to carry the pose)"))
        elif not self.fx_given:
            focal_entry = {"source": "prior (no dash period given)"}
        if focal_entry["source"].startswith("prior"):
            focal_entry["fx_px"] = round(est.camera["fx"], 2)
            why = focal_entry["source"].removeprefix("prior (").removesuffix(")")
            self.warnings.append(
                f"focal length not measured ({why}): {est.camera['fx']:.0f} px is a "
                f"{DEFAULT_FX_PER_WIDTH:g} x width prior; distances along the road and "
                "curvatures scale with it (give --fx or --calibration)")
        spread = self.uncertainty(est)
        ckpt, th_entry = (self.fit_thresholds(est) if cfg.fit_thresholds else
                          (road_checkpoint(est.camera, self.size, cfg.name, self.hood),
                           {"kept": "start (not fitted)"}))
        carried = len(est.horizon.frames)
        gentle = sum(d.gentle for d in est.dets)
        if self.label_lanes is None:
            rejected = {"no confident detection": n - sum(d.confident for d in est.dets),
                        "a sharp bend": sum(d.confident and not d.gentle for d in est.dets),
                        "no tangents meeting above the lanes": gentle - len(est.pairs),
                        "vanishing point off the others": len(est.pairs) - carried}
        else:
            rejected = {"labels unusable (too few points, no crossing above them)":
                        len(self.label_lanes) - len(est.pairs),
                        "vanishing point off the others": len(est.pairs) - carried}
        self._warn(evidence, est, spread, carried)
        report = {
            "frames": {"read": n, "lines_meeting_in_one_point": strong,
                       "confident_detections": sum(d.confident for d in est.dets),
                       "gentle_confident": gentle,
                       "carried_the_pose": carried,
                       "carried_the_focal_length": focal_entry.get("frames"),
                       "rejected": rejected},
            "camera": camera_summary(est.camera),
            "uncertainty": spread,
            "focal_length": focal_entry,
            "lane_width_m": cfg.lane_width_m,
            "hood_rows_px": self.hood,
            "horizon_spread_px": round(est.horizon.spread_v_px, 2),
            "roll": ("from the horizon's tilt over the frames" if est.horizon.tilt is not None
                     else "level assumed (the vanishing point did not move enough across "
                          "the frame to tell it)"),
            "thresholds": th_entry,
            "stages": self.trace,
            "warnings": self.warnings,
            "seconds": round(time.perf_counter() - t0, 2),
        }
        return RoadCalibration(ckpt, report, evidence, est, self.warnings)

    def _warn(self, evidence, est: Estimate, spread: dict, carried: int) -> None:
        n = len(self.frames)
        w, h = self.size
        if n < MIN_CARRYING_FRAMES:
            self.warnings.append(f"only {n} frames: the values rest on few frames, and their "
                                 "spread says little")
        elif carried < max(MIN_CARRYING_FRAMES, MIN_CARRYING_SHARE * n):
            self.warnings.append(
                f"weak evidence: only {carried} of {n} frames carried the fit (an ego lane "
                "with both lines found): traffic, sharp bends or missing markings?")
        dark = float(np.median([e.brightness for e in evidence]))
        if dark < DARK_GREY:
            self.warnings.append(f"dark frames (median grey {dark:.0f} of 255): night? the "
                                 "lines are hard to see and the fit may be off")
        bends = sum(d.confident and not d.gentle for d in est.dets)
        if bends > sum(d.gentle for d in est.dets):
            self.warnings.append(f"a curvy drive: {bends} confident frames were sharp bends, "
                                 "which do not count for the pose")
        if spread.get("horizon_row_px", 0.0) > MAX_HORIZON_SPREAD_PX * h:
            self.warnings.append(f"the horizon varies by {spread['horizon_row_px']:.1f} px "
                                 "between stretches of the drive (hills, or a loose mount?)")
        hm = est.camera["height_m"]
        if spread.get("height_m", 0.0) > MAX_HEIGHT_SPREAD * hm:
            self.warnings.append(f"the height varies by {spread['height_m']:.2f} m between "
                                 "stretches: the lane width changes along the drive?")


def _bands(th: Thresholds) -> dict:
    return {n: [round(getattr(th, n).low, 2), round(getattr(th, n).high, 2)]
            for n in ("gradient", "marking", "edge", "color", "white_l", "yellow_h", "border")
            if getattr(th, n).enabled}


def calibrate_road(frames: list[np.ndarray], config: RoadCalibrationConfig | None = None,
                   sources: list[str] | None = None, progress: bool = True,
                   label_lanes: dict[int, tuple[np.ndarray, np.ndarray]] | None = None
                   ) -> RoadCalibration:
    """Calibrate the camera of BGR ``frames`` (H, W, 3) uint8 (see the module docstring);
    with ``label_lanes`` (frame index -> the labelled ego lanes' image polylines, and
    ``config.labels`` their folder for the thresholds) from labels instead of the head.

    Example:
        >>> from synthetic_data import render_sequence               # doctest: +SKIP
        >>> frames = [f.rgb[..., ::-1].copy()                        # doctest: +SKIP
        ...           for f in render_sequence("highway", 40)]
        >>> result = calibrate_road(frames)                          # doctest: +SKIP
        >>> result.report["camera"]["height_m"]                      # doctest: +SKIP
        1.65
    """
    return RoadCalibrator(frames, config or RoadCalibrationConfig(), sources, progress,
                          label_lanes).run()
