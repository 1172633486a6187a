"""Fit thresholds and bird's-eye geometry by gradient descent on labelled frames.

What is fitted (see docs/fitting.md): the edges of every enabled threshold band, and the
camera's pitch, yaw, roll and height over a flat road. Held fixed: the intrinsics
(focal length, principal point), the bird's-eye extent and resolution, which bands are
enabled, the Sobel kernel, the head's parameters.
"""

from __future__ import annotations

import copy
import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np
import torch

from lanetorch.checkpoint import Band, Checkpoint, from_camera
from lanetorch.geometry.camera import bev_range_m
from lanetorch.io.progress import Progress
from training.dataset import FitFrame
from training.features import feature_names, soft_binary
from training.losses import bev_mask_loss, bev_target, geometry_loss, mask_loss, project
from training.pose import CameraPose

POLISH_TRUST_RAD, POLISH_TRUST_M = 0.1, 0.5
BAND_RANGES = {"gradient": 255.0, "color": 255.0, "white_l": 255.0, "yellow_h": 180.0,
               "marking": 255.0, "edge": 255.0, "marking_s": 255.0}


@dataclass
class FitConfig:
    """Optimisation settings (all have defaults; the CLI exposes the common ones)."""
    steps: int = 300
    seed: int = 0
    batch_frames: int = 8          # frames per step for the image mask loss and geometry
    bev_frames: int = 2            # frames per step for the bird's-eye mask loss
    pixels_per_frame: int = 3000   # lane and as many background pixels sampled per frame
    lr_threshold: float = 1.0      # 0-255 units per step (Adam)
    lr_angle_rad: float = 2e-3
    lr_height_m: float = 0.01
    temperature: tuple[float, float] = (8.0, 0.5)    # annealed geometrically ...
    anneal_share: float = 0.6                        # ... over this share of the steps
    pyramid: tuple[int, ...] = (4, 2)                # bird's-eye loss levels, coarse to fine
    bev_share: float = 0.5                           # ... spread over this share of the steps
    blur_px: tuple[float, ...] = (3.0, 1.5)          # basin width per level (level pixels)
    w_mask: float = 1.0
    w_bev: float = 0.5
    w_geometry: float = 1.0
    polish_iterations: int = 60    # L-BFGS on the full-batch geometry loss at the end
    roll_prior_rad: float = 0.03   # real labels: roll this far from level costs 1 (0 = none)
    coarse_step: float = 4.0       # grid step of the coarse threshold search (0 = none)
    coarse_window: float = 0.15    # each move stays within this share of the band's range
    coarse_sweeps: int = 4
    fit_thresholds: bool = True
    fit_geometry: bool = True
    # which bands are on is fitted too (see Fitter.select_bands): the frames' features must
    # then hold every candidate's plane (candidate_thresholds)
    select_bands: bool = False
    candidate_bands: tuple[str, ...] = ("gradient", "color", "white_l", "yellow_h", "marking",
                                        "edge", "marking_s")
    band_gain: float = 0.01        # a band is switched on only if it lowers 1 - F1 this much
    select_window: float = 0.5     # a band switched on searches this share of its range
    # the bird's-eye range of the result: "init" (the starting checkpoint's) or "camera"
    # (geometry.camera.bev_range_m of the fitted camera: near edge at the bottom row, far
    # edge where a dash still resolves; `lanetorch fit`'s default)
    bev_range: str = "init"
    hood_rows_px: int = 0
    # last stage: bands switched and moved while the lanes the head finds on the fit
    # frames improve (training.detection); the bands it may switch on are those whose
    # planes the frames carry
    tune_detection: bool = False
    detection_tol_m: float = 0.3
    # where the detection stage judges a found lane against the labels: "image" (TuSimple's
    # 20 px per 1280 px of width at each labelled row, widened by the lane's slant: where
    # lanes are drawn and scored), "road" (within detection_tol_m on the road plane) or
    # "area" (the F-measure of the ego-lane area between the lanes in the image, as the
    # KITTI road benchmark scores: training.detection.ego_area_f)
    detection_score: str = "image"
    # the detection stage also scores each fit frame through the camera pitched this much
    # up and down (training.detection.DetectionScorer): real labels only, where the other
    # frames of the camera see the road at other pitches; synthetic frames share one pose
    detection_pitch_jitter_rad: float = 0.01


@dataclass
class FitResult:
    checkpoint: Checkpoint
    history: dict[str, list[float]] = field(default_factory=dict)
    seconds: float = 0.0
    before: dict = field(default_factory=dict)
    after: dict = field(default_factory=dict)
    selection: list[dict] = field(default_factory=list)   # Fitter.select_bands' steps
    detection: list = field(default_factory=list)   # Fitter.tune_detection's trace


def parameter_summary(ckpt: Checkpoint) -> dict:
    th = ckpt.thresholds
    bands = {n: [getattr(th, n).low, getattr(th, n).high]
             for n in BAND_RANGES if getattr(th, n).enabled}
    if th.border.enabled:   # beside the lane binary (lanetorch.threshold.border)
        bands["border"] = [th.border.low, th.border.high]
    return {"thresholds": bands, "camera": dict(ckpt.camera or {}),
            "src_points": np.round(ckpt.src_points, 2).tolist()}


def _band_names(ckpt: Checkpoint) -> list[str]:
    th = ckpt.thresholds
    return [n for n in BAND_RANGES if getattr(th, n).enabled]


def candidate_thresholds(th, candidates) -> object:
    """A copy of thresholds ``th`` with every candidate band enabled (at its own edges, or
    the default's when it was off): the features to compute when the fit selects bands."""
    out = copy.deepcopy(th)
    for name in candidates:
        band = getattr(out, name)
        setattr(out, name, Band(band.low, band.high, True))
    return out


class Fitter:
    """Holds the learnable parameters and the precomputed per-frame data."""

    def __init__(self, init: Checkpoint, frames: list[FitFrame], config: FitConfig):
        if init.thresholds.gradient_mode == "direction":
            raise ValueError("fitting supports gradient_mode 'magnitude' or 'x'")
        self.init, self.frames, self.cfg = init, frames, config
        self.th = copy.deepcopy(init.thresholds)
        # with band selection the frames carry every candidate's plane; the bands on are
        # the ones enabled in self.th, switched by select_bands
        on = set(_band_names(init))
        superset = candidate_thresholds(self.th, config.candidate_bands)
        n_planes = frames[0].features.shape[0] if frames else len(feature_names(self.th))
        if config.select_bands or n_planes == len(feature_names(superset)):
            self.th = superset
        self.names = feature_names(self.th)
        if n_planes != len(self.names):
            raise ValueError(f"the frames have {n_planes} feature planes, the thresholds "
                             f"need {len(self.names)} ({', '.join(self.names)}): build the "
                             "frames with candidate_thresholds when selecting bands")
        for name in BAND_RANGES:
            band = getattr(self.th, name)
            band.enabled = name in on
        self.bounds = {n: torch.nn.Parameter(torch.tensor(
            [float(getattr(self.th, n).low), float(getattr(self.th, n).high)]))
            for n in BAND_RANGES if n in on or
            (config.select_bands and n in config.candidate_bands)}
        self.selection: list[dict] = []
        self.detection_trace: list = []
        self.pose = CameraPose.from_checkpoint(init)
        self.rng = np.random.default_rng(config.seed)
        torch.manual_seed(config.seed)
        wb, hb = init.bev_size
        z_near = self.pose.z_near_m
        # projected label points are kept far beyond the bird's-eye extent: from a poor
        # starting pitch they land far away, and dropping them would leave no signal
        z_far = z_near + hb * init.metres_per_pixel[1]
        self.z_range = (0.25 * z_near, 8.0 * z_far)
        self.index = []
        for f in frames:
            lane = torch.nonzero((f.lane & f.care).flatten()).squeeze(1)
            bg = torch.nonzero((~f.lane & f.care).flatten()).squeeze(1)
            self.index.append((lane, bg))
        self.bev_targets = {}
        if config.w_bev > 0:
            for i, f in enumerate(frames):
                if f.bev_truth:
                    for level, blur in zip(config.pyramid, config.blur_px, strict=True):
                        self.bev_targets[i, level] = bev_target(
                            f.bev_truth, init.bev_size, init.metres_per_pixel, z_near, level,
                            blur)
        self._make_optimiser()

    def active_bands(self) -> list[str]:
        return [n for n in self.bounds if getattr(self.th, n).enabled]

    def _make_optimiser(self) -> None:
        config = self.cfg
        groups = []
        if config.fit_thresholds and self.active_bands():
            groups.append({"params": [self.bounds[n] for n in self.active_bands()],
                           "lr": config.lr_threshold})
        if config.fit_geometry:
            groups.append({"params": [self.pose.angles], "lr": config.lr_angle_rad})
            groups.append({"params": [self.pose.height_m], "lr": config.lr_height_m})
        self.opt = torch.optim.Adam(groups) if groups else None
        self.sched = (torch.optim.lr_scheduler.CosineAnnealingLR(
            self.opt, config.steps, eta_min=0.0) if groups else None)

    def temperature(self, step: int) -> float:
        t0, t1 = self.cfg.temperature
        frac = min(step / max(self.cfg.anneal_share * (self.cfg.steps - 1), 1), 1.0)
        return t0 * (t1 / t0) ** frac

    def _sample(self, i: int):
        """[(features (F, n), weight per sample) for lane, background], None if empty."""
        n = self.cfg.pixels_per_frame
        feats = self.frames[i].features.flatten(1)
        pick = []
        for idx in self.index[i]:
            if len(idx) == 0:
                pick.append(None)
                continue
            sel = idx[torch.from_numpy(self.rng.integers(0, len(idx), n))]
            pick.append((feats[:, sel], torch.full((n,), len(idx) / n)))
        return pick

    def losses(self, step: int) -> dict[str, torch.Tensor]:
        cfg, t = self.cfg, self.temperature(step)
        batch = self.rng.choice(len(self.frames), min(cfg.batch_frames, len(self.frames)),
                                replace=False)
        out = {}
        if cfg.w_mask > 0:
            samples = [[], []]
            for i in batch:
                for k, s in enumerate(self._sample(int(i))):
                    if s is not None:
                        samples[k].append(s)
            if samples[0] and samples[1]:
                (lane, w_lane), (bg, w_bg) = [
                    (torch.cat([f for f, _ in s], 1), torch.cat([w for _, w in s]))
                    for s in samples]
                p_lane = soft_binary(lane, self.names, self.th, self.bounds, t)
                p_bg = soft_binary(bg, self.names, self.th, self.bounds, t)
                out["mask"] = cfg.w_mask * mask_loss(p_lane, p_bg, w_lane, w_bg)
        image_to_bev = self.pose.image_to_bev()
        bev_steps = cfg.bev_share * cfg.steps
        if self.bev_targets and step < bev_steps:
            # the wide basin brings the geometry near; the labelled polylines then refine it
            stage = min(int(len(cfg.pyramid) * step / bev_steps), len(cfg.pyramid) - 1)
            level = cfg.pyramid[stage]
            with_truth = [int(i) for i in batch if (int(i), level) in self.bev_targets]
            sel = with_truth[:cfg.bev_frames]
            if sel:
                o = level // 2
                feats = torch.stack([self.frames[i].features[:, o::level, o::level]
                                     for i in sel])
                # geometry only: which pixels are lane is the image mask loss's business,
                # and the true lanes in the bird's-eye view would otherwise pull the
                # thresholds towards whatever lights marking pixels after warping
                fixed = {k: v.detach() for k, v in self.bounds.items()}
                binary = soft_binary(feats, self.names, self.th, fixed, t).unsqueeze(1)
                target = torch.stack([self.bev_targets[i, level] for i in sel])
                out["bev"] = cfg.w_bev * bev_mask_loss(binary, image_to_bev, target, level)
        if cfg.w_geometry > 0:
            geo, used = geometry_loss(self.pose.image_to_ground(),
                                      [self.frames[int(i)] for i in batch], self.z_range)
            if used:
                out["geometry"] = cfg.w_geometry * (geo + self.roll_prior())
        return out

    def _clamp(self) -> None:
        with torch.no_grad():
            for name, b in self.bounds.items():
                top = BAND_RANGES[name]
                b.clamp_(0.0, top)
                if b[0] > b[1] - 1.0:
                    mid = b.mean()
                    b[0], b[1] = mid - 0.5, mid + 0.5
            self.pose.height_m.clamp_(0.2, 10.0)

    def run(self, progress: bool = True) -> FitResult:
        # the per-step tensors are small: with more threads, synchronisation costs more than
        # it saves (18x slower measured with 2 threads on a busy 2-core machine)
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            return self._run(progress)
        finally:
            torch.set_num_threads(threads)

    def _pixel_samples(self):
        """Sampled (features, weights) of lane and background pixels over every frame,
        for the hard-mode searches; None when either class is empty."""
        samples = [[], []]
        for i in range(len(self.frames)):
            for k, s in enumerate(self._sample(i)):
                if s is not None:
                    samples[k].append(s)
        if not samples[0] or not samples[1]:
            return None
        return [(torch.cat([f for f, _ in s], 1).float(), torch.cat([w for _, w in s]))
                for s in samples]

    def _hard_loss(self, samples) -> float:
        """1 - F1 of the hard-mode binary of the bands on, on sampled pixels."""
        (lane, w_lane), (bg, w_bg) = samples
        if not self.active_bands():
            return 1.0
        p_lane = soft_binary(lane, self.names, self.th, self.bounds, 1.0, mode="hard")
        p_bg = soft_binary(bg, self.names, self.th, self.bounds, 1.0, mode="hard")
        return float(mask_loss(p_lane, p_bg, w_lane, w_bg))

    def _search_band(self, name: str, samples, window: float) -> float:
        """Both edges of one band on a grid within ``window`` of its range; returns the
        best loss (the band keeps the edges that gave it)."""
        b = self.bounds[name]
        top, reach = BAND_RANGES[name], window * BAND_RANGES[name]
        step = self.cfg.coarse_step
        grids = [np.arange(max(0.0, float(v) - reach), min(top, float(v) + reach) + 1e-9,
                           step) for v in b]
        grids[1] = np.union1d(grids[1], [top])   # "no upper edge" is always a choice
        best, best_pair = self._hard_loss(samples), (float(b[0]), float(b[1]))
        for low in grids[0]:
            for high in grids[1][grids[1] > low]:
                b[0], b[1] = float(low), float(high)
                current = self._hard_loss(samples)
                if current < best - 1e-9:
                    best, best_pair = current, (float(low), float(high))
        b[0], b[1] = best_pair
        return best

    @torch.no_grad()
    def select_bands(self) -> list[dict]:
        """Which bands are on, fitted greedily on the hard-mode pixel F1: in turn, the
        change (one band switched on, with its edges searched over ``select_window`` of
        its range, or one switched off) that lowers 1 - F1 most is made, while a band
        switched on gains at least ``band_gain`` and one switched off costs less than
        half of it (fewer bands, fewer ways to fire on what is not paint). Returns the
        steps taken: band, on/off, loss after."""
        cfg = self.cfg
        samples = self._pixel_samples()
        if samples is None:
            return []
        steps = []
        current = self._hard_loss(samples)
        for _ in range(2 * len(cfg.candidate_bands)):
            best = None
            for name in cfg.candidate_bands:
                band = getattr(self.th, name)
                saved = self.bounds[name].detach().clone()
                band.enabled = not band.enabled
                if band.enabled:
                    loss = self._search_band(name, samples, cfg.select_window)
                    ok = loss < current - cfg.band_gain
                else:
                    loss = self._hard_loss(samples) if self.active_bands() else 1.0
                    ok = loss < current + cfg.band_gain / 2
                if ok and (best is None or loss < best[0]):
                    best = (loss, name, self.bounds[name].detach().clone())
                band.enabled = not band.enabled
                self.bounds[name].data.copy_(saved)
            if best is None:
                break
            loss, name, edges = best
            band = getattr(self.th, name)
            band.enabled = not band.enabled
            self.bounds[name].data.copy_(edges)
            current = loss
            steps.append({"band": name, "on": band.enabled, "loss": round(loss, 5),
                          "edges": [round(float(v), 2) for v in edges]})
        return steps

    @torch.no_grad()
    def coarse_search(self) -> list[float]:
        """Coarse stage for the thresholds: each band edge in turn takes the grid value
        (``coarse_step`` apart, within ``coarse_window`` of its range from where it is)
        with the best hard-mode F1 on pixels sampled from every frame. Gradient descent
        then refines all edges jointly. Without it an edge that starts far off can stall
        in a stretch of values no pixel has, where the soft band's gradient vanishes once
        the temperature is low. The window keeps the search local: bands overlap (the
        white band can light a yellow line if its low edge drops far enough) and a global
        jump would trade one band's job for another's. Returns the loss after each
        sweep."""
        cfg = self.cfg
        if not cfg.fit_thresholds or cfg.coarse_step <= 0 or cfg.w_mask <= 0:
            return []
        samples = self._pixel_samples()
        if samples is None:
            return []
        trace = []
        for _ in range(cfg.coarse_sweeps):
            # both edges of a band together: moving one alone can only shrink a band that
            # is too wide on the other side
            for name in self.active_bands():
                self._search_band(name, samples, cfg.coarse_window)
            trace.append(self._hard_loss(samples))
        return trace

    def _run(self, progress: bool) -> FitResult:
        start = time.perf_counter()
        history: dict[str, list[float]] = {"total": [], "temperature": []}
        if self.cfg.select_bands and self.cfg.fit_thresholds:
            self.selection = self.select_bands()
            self._make_optimiser()
        history["coarse"] = self.coarse_search()
        with Progress(self.cfg.steps, "fit", unit="steps",
                      enabled=None if progress else False) as bar:
            for step in range(self.cfg.steps):
                terms = self.losses(step)
                if not terms:
                    raise ValueError("no loss term applies: the frames carry no usable labels")
                total = sum(terms.values())
                if self.opt is not None:
                    self.opt.zero_grad()
                    total.backward()
                    self.opt.step()
                    self.sched.step()
                    self._clamp()
                history["total"].append(float(total.detach()))
                history["temperature"].append(self.temperature(step))
                for k, v in terms.items():
                    history.setdefault(k, []).append(float(v.detach()))
                bar.update()
        if self.cfg.fit_geometry and self.cfg.polish_iterations > 0:
            history["polish"] = self.polish()
        ckpt = self.checkpoint()
        if self.cfg.tune_detection and self.cfg.fit_thresholds:
            ckpt = self.tune_detection(ckpt, history)
        return FitResult(ckpt, history, time.perf_counter() - start,
                         parameter_summary(self.init), parameter_summary(ckpt),
                         self.selection, self.detection_trace)

    def current_thresholds(self):
        """``self.th`` with the fitted edges of every band that has parameters."""
        th = copy.deepcopy(self.th)
        for n, b in self.bounds.items():
            band = getattr(th, n)
            lo, hi = (float(v) for v in b.detach())
            setattr(th, n, Band(lo, hi, band.enabled))
        return th

    def tune_detection(self, ckpt: Checkpoint, history: dict) -> Checkpoint:
        """The detection-in-the-loop stage (:mod:`training.detection`) on the fitted
        checkpoint's geometry; its trace goes into ``history['detection']`` and
        ``self.detection_trace``."""
        from training.detection import DetectionScorer, image_tolerance_px, tune_for_detection

        if self.cfg.detection_score not in ("image", "road", "area"):
            raise ValueError(f"detection_score {self.cfg.detection_score!r}: expected "
                             "'image', 'road' or 'area'")
        tol_px = image_tolerance_px(ckpt.image_size[0]) \
            if self.cfg.detection_score == "image" else None
        real = any(f.ego is not None and f.ego_bev is None for f in self.frames)
        jitter = self.cfg.detection_pitch_jitter_rad if real else 0.0
        scorer = DetectionScorer(ckpt, self.frames, self.names, self.cfg.detection_tol_m,
                                 tol_px, jitter, area=self.cfg.detection_score == "area")
        planes = set(self.names)
        candidates = tuple(n for n in BAND_RANGES if n in planes and
                           n in self.cfg.candidate_bands)
        tuned, head, trace = tune_for_detection(self.current_thresholds(), scorer, candidates)
        self.detection_trace = trace
        history["detection"] = [t[2] for t in trace]
        th = copy.deepcopy(ckpt.thresholds)
        for n in BAND_RANGES:
            b = getattr(tuned, n)
            setattr(th, n, Band(round(b.low, 3), round(b.high, 3), b.enabled))
        morphology, line_fit = ckpt.morphology, ckpt.line_fit
        for key in ("bev_min_length_m", "border_min_length_m"):
            if key in head:
                morphology = dataclasses.replace(morphology, **{key: head.pop(key)})
        if "border_edge_low" in head:
            low = float(head.pop("border_edge_low"))
            th.border = Band(low if low > 0 else th.border.low, 255.0, low > 0)
        line_fit = dataclasses.replace(line_fit, **head)
        return dataclasses.replace(ckpt, thresholds=th, morphology=morphology,
                                   line_fit=line_fit)

    def roll_prior(self) -> torch.Tensor:
        """A weak pull of the roll towards level, for real labels only. With two lanes and
        no true road curves roll is the least determined angle (it trades against yaw and
        the lane width); a mounted camera is level to a degree or two. Synthetic labels
        pin roll down exactly and get no prior."""
        if self.cfg.roll_prior_rad <= 0 or all(f.ego_bev is not None for f in self.frames
                                                if f.ego is not None):
            return torch.zeros((), dtype=torch.float64)
        return (self.pose.angles[2] / self.cfg.roll_prior_rad) ** 2

    def polish(self) -> list[float]:
        """Refine the pose with L-BFGS on the geometry loss over every frame at once: four
        parameters and a deterministic loss, so it converges far tighter than the
        stochastic steps before it. Returns the loss per iteration."""
        params = [self.pose.angles, self.pose.height_m]
        opt = torch.optim.LBFGS(params, lr=0.5, max_iter=self.cfg.polish_iterations,
                                line_search_fn="strong_wolfe")
        trace: list[float] = []

        def closure():
            opt.zero_grad()
            loss, used = geometry_loss(self.pose.image_to_ground(), self.frames, self.z_range)
            loss = loss + self.roll_prior()
            if used:
                loss.backward()
            trace.append(float(loss.detach()))
            return loss

        with torch.no_grad():
            before, used = geometry_loss(self.pose.image_to_ground(), self.frames, self.z_range)
            before = before + self.roll_prior()
        if not used:
            return trace
        saved = [p.detach().clone() for p in params]
        opt.step(closure)
        self._clamp()
        with torch.no_grad():
            after, used_after = geometry_loss(self.pose.image_to_ground(), self.frames,
                                              self.z_range)
            after = after + self.roll_prior()
            moved = (self.pose.angles - saved[0]).abs().max() > POLISH_TRUST_RAD or \
                (self.pose.height_m - saved[1]).abs() > POLISH_TRUST_M
            # a refinement, not a search: keep it only if it stayed near and did better
            if not torch.isfinite(after) or after > before or used_after < used or moved:
                for p, v in zip(params, saved, strict=True):
                    p.copy_(v)
                trace.append(float(before))
        return trace

    def checkpoint(self, name: str | None = None) -> Checkpoint:
        th = copy.deepcopy(self.init.thresholds)
        for n, b in self.bounds.items():
            on = getattr(self.th, n).enabled
            old = getattr(th, n)
            lo, hi = (round(float(v), 3) for v in b.detach()) if on else (old.low, old.high)
            setattr(th, n, Band(lo, hi, on))
        init = self.init
        fields = {f.name: getattr(init, f.name) for f in dataclasses.fields(init)
                  if f.name in ("roi", "morphology", "line_fit", "denoise", "calibration")}
        camera = self.pose.camera_dict()
        z_near = camera.pop("z_near_m")
        bev_size = init.bev_size
        if self.cfg.bev_range == "camera":
            z_near, z_far = bev_range_m(camera, init.image_size, self.cfg.hood_rows_px)
            my = init.metres_per_pixel[1]
            bev_size = (init.bev_size[0], max(8, int(round((z_far - z_near) / my))))
        if init.line_fit.infer_width_m > 0:
            width = self.label_lane_width_m()
            if width is not None:
                fields["line_fit"] = dataclasses.replace(init.line_fit,
                                                         infer_width_m=round(width, 3))
        return from_camera(name or init.name, init.image_size, bev_size,
                           init.metres_per_pixel, z_near, camera, thresholds=th,
                           notes=f"fitted from '{init.name}'", **fields)

    @torch.no_grad()
    def label_lane_width_m(self, near_m: tuple[float, float] = (6.0, 15.0)) -> float | None:
        """Median width (m) of the labelled ego lanes, from their polylines projected onto
        the road with the fitted pose, over the near stretch ``near_m`` where the pose
        matters least: the width the head puts a lane it cannot see at
        (``LineFitParams.infer_width_m``). None without ego labels."""
        G = self.pose.image_to_ground()
        widths = []
        for f in self.frames:
            if f.ego is None:
                continue
            xz = [project(G, pts, near_m) for pts in f.ego]
            if min(len(p) for p in xz) < 2:
                continue
            (left, right) = (p.numpy() for p in xz)
            zs = np.linspace(max(left[:, 1].min(), right[:, 1].min()),
                             min(left[:, 1].max(), right[:, 1].max()), 5)
            if zs[-1] <= zs[0]:
                continue
            xl = np.interp(zs, *left[np.argsort(left[:, 1])][:, ::-1].T)
            xr = np.interp(zs, *right[np.argsort(right[:, 1])][:, ::-1].T)
            widths.append(float(np.median(xr - xl)))
        return float(np.median(widths)) if widths else None


def fit(init: Checkpoint, frames: list[FitFrame], config: FitConfig | None = None,
        progress: bool = True) -> FitResult:
    """Fit ``init``'s thresholds and camera pose to ``frames``."""
    return Fitter(init, frames, config or FitConfig()).run(progress)
