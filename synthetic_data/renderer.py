"""Ray-cast renderer of a flat road: every pixel's ray meets the ground plane.

Per frame the image-to-ground homography (from the jittered pose, the same formula the
labels use) gives each pixel's ground point ``(X, Z)``; road coordinates ``(s, d)`` then
decide asphalt, grass and paint. Markings are anti-aliased analytically: a pixel's coverage
of a line of width ``w`` is a box filter over the pixel's footprint ``|grad d|_1`` (a
finite-difference ``fwidth``), and dash ends likewise along ``s``. Everything is float32
torch on the CPU, computed only on the rows below the horizon.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import cv2
import numpy as np
import torch

from lanetorch.geometry import camera as cam
from synthetic_data.conditions import DEFAULT_EFFECTS, Effects
from synthetic_data.road import (
    Marking,
    RoadLayout,
    RoadPose,
    local_to_road,
    road_affine,
    road_to_ground,
)
from synthetic_data.scenarios import Scenario
from synthetic_data.textures import GroundTexture, make_road_texture, make_shadow_texture

W_MIN = 1e-4          # rays closer to the horizon than ~10 km count as the horizon


@dataclass
class Vehicle:
    """A box-shaped vehicle ahead; ``s_m`` world arc length of its rear, ``d_m`` lateral."""
    s_m: float
    d_m: float
    width_m: float
    height_m: float
    colour: tuple[float, float, float]
    speed_mps: float


@dataclass
class FrameSpec:
    """Everything one frame needs besides the scenario."""
    pose: RoadPose
    layout: RoadLayout
    pitch: float
    yaw: float
    roll: float
    conditions: dict[str, float]
    rng: np.random.Generator
    vehicles: list[Vehicle] = field(default_factory=list)
    bridges: list[tuple[float, float]] = field(default_factory=list)   # (s_start, length)
    glare_x_frac: float = 0.6
    drops: list[tuple[float, float, float]] = field(default_factory=list)   # (x, y, r) px
    time_s: float = 0.0      # since the start of the sequence (the varied world's traffic)


@dataclass
class Rendered:
    rgb: np.ndarray        # (H, W, 3) uint8 RGB
    mask: np.ndarray       # (H, W) uint8 lane ids
    occluded: np.ndarray   # (H, W) bool: vehicles, pillars, bonnet
    paint_alpha: np.ndarray | None   # (H, W) float32 paint left after wear/snow, or None
    ground_to_image: np.ndarray      # (3, 3) float64
    areas: dict | None = None  # varied world: "ego", "road" -> np.asarray: (H, W) bool


def camera_matrix(scn: Scenario) -> np.ndarray:
    c = scn.camera
    return np.array([[c.fx, 0.0, c.cx], [0.0, c.fy, c.cy], [0.0, 0.0, 1.0]])


def rotation(pitch: float, yaw: float, roll: float) -> np.ndarray:
    t = torch.tensor
    return cam.rotation_level_to_camera(t(pitch, dtype=torch.float64),
                                        t(yaw, dtype=torch.float64),
                                        t(roll, dtype=torch.float64)).numpy()


def ground_to_image(scn: Scenario, pitch: float, yaw: float, roll: float,
                    R: np.ndarray | None = None) -> np.ndarray:
    """Homography (3, 3) road ``(X, Z, 1)`` metres -> image pixels (camera.py convention);
    ``R`` is ``rotation(pitch, yaw, roll)`` when the caller has it already."""
    K = torch.from_numpy(camera_matrix(scn))
    R = torch.from_numpy(rotation(pitch, yaw, roll) if R is None else R)
    h = torch.tensor(scn.camera.height_m, dtype=torch.float64)
    return cam.ground_to_image(K, R, h).numpy()


def project(scn: Scenario, R: np.ndarray, pts_xyz: np.ndarray) -> np.ndarray:
    """Level-frame points (N, 3) (X right, Y down from the camera, Z forward) -> (N, 2) px."""
    p = (camera_matrix(scn) @ R @ pts_xyz.T).T
    return p[:, :2] / p[:, 2:3]


@functools.lru_cache(maxsize=4)
def _road_texture(seed: int) -> GroundTexture:
    return make_road_texture(np.random.default_rng(seed))


@functools.lru_cache(maxsize=4)
def _shadow_texture(seed: int, half_width_m: float) -> GroundTexture:
    return make_shadow_texture(np.random.default_rng(seed), half_width_m)


class Renderer:
    """Renders frames of one scenario; per-camera buffers are built once."""

    TEXTURE_SEED = 20261213   # textures are fixed per release: the seed varies the scene
    threads = 1

    def __init__(self, scenario: Scenario, effects: Effects = DEFAULT_EFFECTS):
        self.scn, self.fx = scenario, effects
        w, h = scenario.camera.image_size
        self.W, self.H = w, h
        self.u = torch.arange(w, dtype=torch.float32)
        self.v = torch.arange(h, dtype=torch.float32)
        self.tex = _road_texture(self.TEXTURE_SEED)
        g = torch.Generator().manual_seed(self.TEXTURE_SEED)
        self.pad = 32
        self.noise_bank = torch.randn((h + self.pad, w + self.pad, 3), generator=g)
        self._noise_cache: dict[float, torch.Tensor] = {}
        pal = scenario.palette
        light = pal.light
        self.c_grass = torch.tensor(pal.grass) * light
        self.c_asphalt = torch.tensor(pal.asphalt) * light
        self.c_white = torch.tensor(pal.white) * light
        self.c_yellow = torch.tensor(pal.yellow) * light
        self.hood = torch.tensor(pal.hood)
        # treeline heights (degrees of elevation) by azimuth, for the highway horizon
        rng = np.random.default_rng(self.TEXTURE_SEED)
        az = np.arange(4096)
        tl = np.zeros(4096)
        for k, amp in ((3, 0.5), (11, 0.35), (37, 0.25), (131, 0.15), (401, 0.08)):
            tl += amp * np.sin(2 * np.pi * k * az / 4096 + rng.uniform(0, 2 * np.pi))
        self.treeline_deg = np.clip(1.1 + 0.9 * tl, 0.15, 3.0)
        c = scenario.camera
        self.azimuth = np.arctan((np.arange(w) - c.cx) / c.fx)       # of each column, rad

    # ------------------------------------------------------------------ helpers
    def _noise(self, sigma: float) -> torch.Tensor:
        """The noise bank scaled to ``sigma`` (0-255 units) plus the rounding offset."""
        cached = self._noise_cache.get(sigma)
        if cached is None:
            if len(self._noise_cache) > 2:
                self._noise_cache.clear()
            cached = self._noise_cache[sigma] = self.noise_bank * (255.0 * sigma) + 0.5
        return cached

    def _rows_geometry(self, Hig: np.ndarray) -> tuple[int, int]:
        """First row with any ground (crop start) and first row with ground everywhere."""
        h20, h21, h22 = Hig[2]
        grad = abs(h20) + abs(h21)
        wmin_u = min(h20 * 0.0, h20 * (self.W - 1))
        wmax_u = max(h20 * 0.0, h20 * (self.W - 1))
        if h21 <= 0:     # camera looks up so far that the ground rises in the image
            return 0, 0
        # rows where max over columns of w exceeds -grad/2 start to hold ground
        r0 = int(np.floor((-grad / 2 - wmax_u - h22) / h21)) - 1
        r1 = int(np.ceil((grad / 2 + W_MIN - wmin_u - h22) / h21)) + 1
        return int(np.clip(r0, 0, self.H)), int(np.clip(r1, 0, self.H))

    def _sky_rows(self, horizon_row: float, spec: FrameSpec) -> torch.Tensor:
        """Sky colour (H, 3) by image row (0-255)."""
        pal = self.scn.palette
        top, hor = np.array(pal.sky_top), np.array(pal.sky_horizon)
        snow = spec.conditions.get("snow", 0.0)
        if snow:
            k = min(snow, 1.0)
            top = top + k * (np.array(self.fx.snow_sky) * 0.95 - top)
            hor = hor + k * (np.array(self.fx.snow_sky) - hor)
        span = max(horizon_row, 1.0)
        t = np.clip((horizon_row - np.arange(self.H)) / span, 0.0, 1.0) ** 0.6
        rows = hor[None, :] + t[:, None] * (top - hor)[None, :]
        return torch.from_numpy(rows.astype(np.float32))

    # ------------------------------------------------------------------ render
    def render(self, spec: FrameSpec) -> Rendered:
        """Render one frame. Runs on ``self.threads`` intra-op threads (default 1), torch's
        and OpenCV's: on a busy machine their thread barriers cost more than the
        parallelism gains; render several sequences in parallel processes instead."""
        saved, saved_cv = torch.get_num_threads(), cv2.getNumThreads()
        torch.set_num_threads(self.threads)
        cv2.setNumThreads(self.threads)
        try:
            return self._render(spec)
        finally:
            torch.set_num_threads(saved)
            cv2.setNumThreads(saved_cv)

    def _render(self, spec: FrameSpec) -> Rendered:
        scn = self.scn
        c = scn.camera
        W, H = self.W, self.H
        R = rotation(spec.pitch, spec.yaw, spec.roll)
        Hgi = ground_to_image(scn, spec.pitch, spec.yaw, spec.roll, R)
        Hig = np.linalg.inv(Hgi)
        r0, r1 = self._rows_geometry(Hig)
        horizon_row = c.cy - c.fy * math.tan(spec.pitch)
        sky_rows = self._sky_rows(horizon_row, spec)
        out = torch.empty((H, W, 3), dtype=torch.float32)
        out[:r0] = sky_rows[:r0, None, :]
        mask = torch.zeros((H, W), dtype=torch.uint8)
        occluded = torch.zeros((H, W), dtype=torch.bool)
        alpha_full = None
        if r0 < H:
            alpha_full = self._render_ground(spec, Hgi, Hig, r0, r1, sky_rows, out, mask)
        if scn.palette.treeline is not None:     # after the ground: it covers the far edge
            self._draw_treeline(spec, Hig, horizon_row, out)
        if c.hood_rows_px:
            occluded[H - c.hood_rows_px:] = True
        if spec.bridges:
            self._draw_bridges(spec, R, out, occluded)
        if spec.vehicles:
            self._draw_vehicles(spec, R, out, occluded)
        mask.masked_fill_(occluded, 0)
        self._post(spec, out, horizon_row)
        img = out.clamp_(0.0, 255.0).to(torch.uint8)
        return Rendered(img.numpy(), mask.numpy(), occluded.numpy(),
                        None if alpha_full is None else alpha_full.numpy(), Hgi)

    def _render_ground(self, spec: FrameSpec, Hgi: np.ndarray, Hig: np.ndarray, r0: int,
                       r1: int,
                       sky_rows: torch.Tensor, out: torch.Tensor,
                       mask: torch.Tensor) -> torch.Tensor | None:
        scn, fxs, cond = self.scn, self.fx, spec.conditions
        pal, c = scn.palette, scn.camera
        W = self.W
        pose, layout = spec.pose, spec.layout
        v = self.v[r0:]
        Hf = Hig.astype(np.float64)
        # -- ray / ground intersection (broadcast row and column terms)
        w = (v * float(Hf[2, 1]) + float(Hf[2, 2]))[:, None] + (self.u * float(Hf[2, 0]))[None]
        w_raw_band = w[: max(r1 - r0, 0)].clone() if r1 > r0 else None
        inv_w = w.clamp_(min=W_MIN).reciprocal_()
        # tangent-frame coordinates are affine in (X, Z): fold them into the homography
        Q = road_affine(pose) @ Hf
        qt = ((v * float(Q[0, 1]) + float(Q[0, 2]))[:, None]
              + (self.u * float(Q[0, 0]))[None]).mul_(inv_w)
        qn = ((v * float(Q[1, 1]) + float(Q[1, 2]))[:, None]
              + (self.u * float(Q[1, 0]))[None]).mul_(inv_w)
        s, d = local_to_road(qt, qn, pose.curvature_inv_m)
        # -- per-row footprint along the road from the centre column (for dashes, mips)
        col = np.array([c.cx, 0.0])
        rows = np.arange(r0, self.H, dtype=np.float64)
        pts = np.stack([np.full_like(rows, col[0]), rows, np.ones_like(rows)])
        g = Hf @ pts
        wz = np.maximum(g[2], W_MIN)
        z_row = g[1] / wz
        fw_s_row = np.abs(np.gradient(z_row)) + z_row / c.fx * abs(math.sin(pose.heading_rad))
        fw_s_row = np.maximum(fw_s_row, 1e-3)
        # -- lateral footprint |grad d|_1 by finite differences
        fw = torch.empty_like(d)
        fw[:, :-1] = d[:, 1:] - d[:, :-1]
        fw[:, -1] = fw[:, -2]
        fw.abs_()
        dv = torch.empty_like(d)
        dv[:-1] = d[1:] - d[:-1]
        dv[-1] = dv[-2]
        fw.add_(dv.abs_())
        del dv
        ifw = fw.clamp_(min=1e-4).reciprocal_()
        D = d * ifw
        # -- road surface coverage
        mid = 0.5 * (layout.asphalt_left_m + layout.asphalt_right_m)
        half = 0.5 * (layout.asphalt_right_m - layout.asphalt_left_m)
        road = torch.sub(D, ifw, alpha=mid).abs_()
        road = torch.mul(ifw, half).add_(0.5).sub_(road).clamp_(0.0, 1.0)
        # -- markings
        s_world = s.add_(pose.s_m)     # s is reused as world arc length from here
        paint: dict[str, torch.Tensor] = {}     # "white"/"yellow" -> summed coverage
        a_cache: dict[float, torch.Tensor] = {}
        dash_cache: dict[tuple, torch.Tensor] = {}
        ifw_s = torch.from_numpy((1.0 / fw_s_row).astype(np.float32))[:, None]
        in_view = self._markings_in_view(layout, pose, Hgi)
        for m in layout.markings:
            if m.id not in in_view:
                continue
            A = a_cache.get(m.width_m)
            if A is None:
                A = a_cache[m.width_m] = torch.mul(ifw, m.width_m / 2).add_(0.5)
            cov = torch.sub(D, ifw, alpha=m.offset_m).abs_()
            cov = torch.sub(A, cov, out=cov).clamp_(0.0, 1.0)
            if m.dashed:
                key = (m.dash_m, m.gap_m, m.phase_m)
                dash = dash_cache.get(key)
                if dash is None:
                    dash = dash_cache[key] = self._dash_coverage(s_world, m, ifw_s, fw_s_row)
                cov.mul_(dash)
            mask[r0:].masked_fill_(cov >= 0.5, m.id)
            if m.color in paint:
                paint[m.color].add_(cov)
            else:
                paint[m.color] = cov
        del D
        # -- textures
        level_rows = torch.from_numpy(self._mip_rows(z_row, fw_s_row))[:, None]
        s_tex = s_world - math.floor(pose.s_m / self.tex.period_s_m) * self.tex.period_s_m
        packed = self.tex.sample(s_tex, d, level_rows)
        # channel 0 stores 0.5 + 0.16 n: unit-std grain n, faded by row, in one mul and sub
        fade = self._grain_fade(z_row, fw_s_row)[:, None] / 0.16
        grain = torch.bitwise_and(packed, 255).to(torch.float32)
        grain.mul_(torch.from_numpy(fade / 255.0)).sub_(torch.from_numpy(fade * 0.5))
        alpha = None
        worn = cond.get("worn", 0.0)
        snow = cond.get("snow", 0.0)
        if worn:
            wear = GroundTexture.channel(packed, 1)
            alpha = wear.mul_(-fxs.worn_patchy * worn).add_(1.0 - fxs.worn_fade * worn)
            alpha.clamp_(0.0, 1.0)
        if snow:
            cover = GroundTexture.channel(packed, 2)
            paint_keep = cover.mul(-fxs.snow_paint_cover * min(snow, 1.0) * 1.6).add_(
                1.0 + 0.3 * fxs.snow_paint_cover * min(snow, 1.0)).clamp_(0.0, 1.0)
            alpha = paint_keep if alpha is None else alpha.mul_(paint_keep)
        if alpha is not None:
            for cov in paint.values():
                cov.mul_(alpha)
            mask[r0:].masked_fill_(alpha < fxs.paint_visible_alpha, 0)
        # -- shading: texture grain, shadows, wetness
        amp = torch.mul(road, pal.asphalt_grain - pal.grass_grain).add_(pal.grass_grain)
        shade = grain.mul_(amp).add_(1.0)
        del amp
        if cond.get("shadow"):
            self._shadows(spec, s_world, d, ifw_s, shade, layout)
        if cond.get("rain"):
            shade.sub_(road * (fxs.rain_wet_darkening * min(cond["rain"], 1.0)))
        # -- distance haze towards the horizon colour: rgb * (1 - k) + k * sky, with the
        # (1 - k) folded into the shading when nothing is blended in after it
        hz = self._haze_rows(spec, z_row)
        if hz is not None and not snow:
            shade.mul_(torch.sub(1.0, hz)[:, None])
        # -- colour: grass -> asphalt -> paint
        rgb = out[r0:]
        torch.addcmul(self.c_grass, road[..., None], self.c_asphalt - self.c_grass, out=rgb)
        colours = {"white": self.c_white, "yellow": self.c_yellow}
        for name, cov in paint.items():
            rgb.addcmul_(cov[..., None], colours[name] - self.c_asphalt)
        far = None
        if hz is not None:
            far = sky_rows[r0:][:, None, :]
            if scn.palette.ground_haze is not None and not snow:
                far = torch.tensor(scn.palette.ground_haze)
            far = hz[:, None, None] * far
        if snow:
            rgb.mul_(shade[..., None])
            # slush patterns from two mip levels up: smooth, no texel blocks up close
            soft = self.tex.sample(s_tex, d, (level_rows + 2).clamp_(max=self.tex.n_levels - 1))
            self._snow(spec, soft, d, road, layout, shade, rgb)
            if far is not None:
                rgb.mul_(torch.sub(1.0, hz)[:, None, None]).add_(far)
        elif far is not None:
            torch.addcmul(far, rgb, shade[..., None], out=rgb)     # rgb * shade + haze
        else:
            rgb.mul_(shade[..., None])
        # -- anti-aliased horizon
        if w_raw_band is not None:
            grad = abs(float(Hf[2, 0])) + abs(float(Hf[2, 1]))
            gcov = w_raw_band.mul_(1.0 / grad).add_(0.5).clamp_(0.0, 1.0)
            band = rgb[: gcov.shape[0]]
            sky_b = sky_rows[r0:r0 + gcov.shape[0]][:, None, :]
            band.sub_(sky_b).mul_(gcov[..., None]).add_(sky_b)
            mask[r0:r0 + gcov.shape[0]].masked_fill_(gcov < 0.5, 0)
        if alpha is None:
            return None
        full = torch.ones((self.H, W), dtype=torch.float32)
        full[r0:] = alpha
        return full

    def _haze_params(self, spec: FrameSpec) -> tuple[float, float]:
        """(strength, distance_m) of the distance haze in this frame's conditions."""
        pal, fxs, cond = self.scn.palette, self.fx, spec.conditions
        haze_k, haze_d = pal.far_haze, pal.haze_distance_m
        snow = cond.get("snow", 0.0)
        if snow:
            haze_k = max(haze_k, 0.85 * min(snow, 1.0))
            haze_d = min(haze_d, fxs.snow_fog_m / max(snow, 1e-3))
        if cond.get("rain"):
            haze_k = max(haze_k, 0.5 * min(cond["rain"], 1.0))
        return haze_k, haze_d

    def _haze_at(self, spec: FrameSpec, z_m: float) -> float:
        k, dist = self._haze_params(spec)
        return k * (1.0 - math.exp(-max(z_m, 0.0) / dist)) if k > 0 else 0.0

    def _fog_colour(self, spec: FrameSpec) -> torch.Tensor:
        pal = self.scn.palette
        if spec.conditions.get("snow"):
            return torch.tensor(self.fx.snow_sky)
        return torch.tensor(pal.ground_haze if pal.ground_haze is not None
                            else pal.sky_horizon)

    def _haze_rows(self, spec: FrameSpec, z_row: np.ndarray) -> torch.Tensor | None:
        """Per-row blend weight (h,) towards the horizon colour, or None."""
        haze_k, haze_d = self._haze_params(spec)
        if haze_k <= 0:
            return None
        haze = haze_k * (1.0 - np.exp(-np.maximum(z_row, 0) / haze_d))
        return torch.from_numpy(haze.astype(np.float32))

    def _markings_in_view(self, layout: RoadLayout, pose: RoadPose,
                          Hgi: np.ndarray) -> set[int]:
        """Ids of the lines that come into the image between 1 m and 200 m ahead."""
        offsets = np.array([m.offset_m for m in layout.markings])
        s = np.broadcast_to(np.geomspace(1.0, 200.0, 24)[None], (len(offsets), 24))
        d = np.broadcast_to(offsets[:, None], s.shape)
        x, z = road_to_ground(s, d, pose)
        p = np.einsum("ij,jmk->imk", Hgi, np.stack([x, z, np.ones_like(x)]))
        with np.errstate(divide="ignore", invalid="ignore"):
            u, vv = p[0] / p[2], p[1] / p[2]
        seen = (p[2] > 1e-9) & (u > -20) & (u < self.W + 20) & (vv > -20) & (vv < self.H + 20)
        return {m.id for m, any_seen in zip(layout.markings, seen.any(axis=1), strict=True)
                if any_seen}

    def _dash_coverage(self, s_world: torch.Tensor, m: Marking, ifw_s: torch.Tensor,
                       fw_s_row: np.ndarray) -> torch.Tensor:
        """Coverage along the road of a dashed line (box filter over the row footprint)."""
        period = m.dash_m + m.gap_m
        # psi in [-0.5, 0.5): position within the period, 0 at the dash's centre
        start = m.phase_m + m.dash_m / 2 - 0.5 * period
        # (shifted by whole periods so that frac() sees positive numbers)
        psi = torch.sub(s_world, start - 1000.0 * period).mul_(1.0 / period).frac_()
        psi.sub_(0.5).abs_()
        cov = psi.mul_(-period).add_(m.dash_m / 2).mul_(ifw_s).add_(0.5).clamp_(0.0, 1.0)
        # rows whose footprint spans a period show the average paint (no moire)
        far = np.clip(fw_s_row / period * 2.0 - 1.0, 0.0, 1.0)
        if far.max() > 0:
            duty = m.dash_m / period
            k = torch.from_numpy(far.astype(np.float32))[:, None]
            cov.mul_(1.0 - k).add_(k * duty)
        return cov

    def _footprint_rows(self, z_row: np.ndarray, fw_s_row: np.ndarray) -> np.ndarray:
        """Geometric-mean ground footprint (metres) of a pixel in each row."""
        lat = np.maximum(z_row, 0.1) / self.scn.camera.fx
        return np.sqrt(lat * np.maximum(fw_s_row, lat))

    def _mip_rows(self, z_row: np.ndarray, fw_s_row: np.ndarray) -> np.ndarray:
        return self.tex.level_for_footprint(self._footprint_rows(z_row, fw_s_row))

    def _grain_fade(self, z_row: np.ndarray, fw_s_row: np.ndarray) -> np.ndarray:
        """Texture contrast by row: a pixel averaging many grains sees less contrast."""
        foot = self._footprint_rows(z_row, fw_s_row)
        return (1.0 / (1.0 + foot / self.scn.palette.grain_fade_m)).astype(np.float32)

    # ------------------------------------------------------------------ conditions
    def _shadows(self, spec: FrameSpec, s_world, d, ifw_s, shade, layout: RoadLayout) -> None:
        fxs = self.fx
        k = min(spec.conditions["shadow"], 1.0)
        half = 0.5 * (layout.asphalt_right_m - layout.asphalt_left_m)
        tex = _shadow_texture(Renderer.TEXTURE_SEED, round(half, 1))
        sh = tex.sample_bilinear(s_world, d, 0)
        shade.mul_(sh.mul_(-fxs.tree_shadow_darkness * k).add_(1.0))
        for s0, length in spec.bridges:
            rel = s0 - spec.pose.s_m
            if rel > 250.0 or rel + length < -5.0:
                continue
            centre, half_len = s0 + length / 2, length / 2
            band = torch.sub(s_world, centre).abs_().mul_(-1.0).add_(half_len).mul_(ifw_s)
            band.add_(0.5).clamp_(0.0, 1.0)
            shade.mul_(band.mul_(-fxs.bridge_shadow_darkness * k).add_(1.0))

    def _snow(self, spec: FrameSpec, packed, d, road, layout: RoadLayout, shade,
              rgb) -> None:
        fxs = self.fx
        k = min(spec.conditions["snow"], 1.0)
        cover = GroundTexture.channel(packed, 2)
        ruts_n = GroundTexture.channel(packed, 3)
        # slush on the road, snow banks off it (and creeping over the shoulders)
        inner_l = layout.markings[0].offset_m
        inner_r = layout.markings[-1].offset_m
        mid, half = 0.5 * (inner_l + inner_r), 0.5 * (inner_r - inner_l)
        bank = torch.sub(d, mid).abs_().sub_(half + 0.3).mul_(1.0 / 0.6).clamp_(0.0, 1.0)
        road_snow = cover.sub(0.5).mul_(0.5).add_(0.9).clamp_(0.0, 1.0)
        rut = torch.zeros_like(d)
        centres = np.concatenate([[0.0], np.cumsum(layout.lane_widths_m)])
        centres = centres[:-1] + np.array(layout.lane_widths_m) / 2
        centres -= centres[layout.ego_lane]
        ragged = ruts_n.sub_(0.5).mul_(0.6)      # metres of wobble on the rut edges
        for cl in centres[np.abs(centres) < 1.6 * layout.lane_width_m]:   # lanes in use
            for side in (-1.0, 1.0):
                t = torch.sub(d, cl + side * fxs.rut_offset_m).abs_().add_(ragged)
                rut = torch.maximum(rut, t.mul_(-1.0 / fxs.rut_half_width_m).add_(1.0)
                                    .clamp_(0.0, 1.0))
        on_road = road * (1.0 - bank)
        w_snow = (on_road * road_snow * (1.0 - rut)).mul_(k)
        w_bank = (1.0 - on_road).mul_(k)
        w_rut = (on_road * rut).mul_(k * 0.9)
        # snow has its own, gentler texture than grass or asphalt
        tone = cover.sub(0.5).mul_(0.15).add_(1.0).mul_(shade.clamp(0.6, 1.2).pow_(0.3))
        tone = tone[..., None]
        rgb.add_(w_snow[..., None] * (torch.tensor(fxs.snow_road) * tone - rgb))
        rgb.add_(w_bank[..., None] * (torch.tensor(fxs.snow_bank) * tone - rgb))
        rgb.add_(w_rut[..., None] * (torch.tensor(fxs.slush_rut) * tone - rgb))

    def _draw_treeline(self, spec: FrameSpec, Hig: np.ndarray, horizon_row: float,
                       out: torch.Tensor) -> None:
        """Distant trees: a silhouette above the horizon, fixed in azimuth."""
        c, pal = self.scn.camera, self.scn.palette
        h20, h21, h22 = Hig[2]
        if h21 <= 0:
            return
        u = np.arange(self.W, dtype=np.float64)
        hor = -(h20 * u + h22) / h21                     # horizon row of every column
        az = self.azimuth - spec.pose.heading_rad + spec.pose.s_m / 3000.0
        idx = np.mod(np.rint(az / (2 * np.pi) * 4096 * 8), 4096).astype(np.int64)
        top = hor - c.fy * np.tan(np.radians(self.treeline_deg[idx]))
        r_a = int(np.clip(np.floor(top.min()), 0, self.H))
        r_b = int(np.clip(np.ceil(hor.max()) + 1, 0, self.H))
        if r_b <= r_a:
            return
        rows = torch.arange(r_a, r_b, dtype=torch.float32)[:, None]
        cov_top = (rows - torch.from_numpy(top.astype(np.float32))[None] + 0.5).clamp_(0, 1)
        below = (torch.from_numpy(hor.astype(np.float32))[None] - rows + 0.5).clamp_(0, 1)
        cov = cov_top.mul_(below)
        colour = torch.tensor(pal.treeline) * 0.65 + torch.tensor(pal.sky_horizon) * 0.35
        if spec.conditions.get("snow"):       # snow-laden trees behind the fog
            colour = colour.lerp(self._fog_colour(spec), 0.55 * min(spec.conditions["snow"], 1))
        band = out[r_a:r_b]
        band.add_(cov[..., None] * (colour - band))

    def _draw_bridges(self, spec: FrameSpec, R: np.ndarray, out: torch.Tensor,
                      occluded: torch.Tensor) -> None:
        if not spec.conditions.get("shadow"):
            return
        fxs, scn = self.fx, self.scn
        h = scn.camera.height_m
        lay = spec.layout
        for s0, length in spec.bridges:
            rel = s0 - spec.pose.s_m
            back = rel + length
            if rel > 250.0 or back < 1.0:
                continue
            front = max(rel, 0.5)
            xf, zf = road_to_ground(np.array([front, back]), np.zeros(2), spec.pose)
            y_low, y_high = h - fxs.bridge_clearance_m, h - fxs.bridge_clearance_m - \
                fxs.bridge_deck_m
            pts = np.array([[xf[0], y_high, zf[0]], [xf[0], y_low, zf[0]],
                            [xf[1], y_low, zf[1]]])
            uv = project(scn, R, pts)
            top = 0 if rel <= 0.5 else int(np.clip(uv[0, 1], 0, self.H))
            face_bottom = int(np.clip(uv[1, 1], 0, self.H)) if rel > 0.5 else 0
            under_bottom = int(np.clip(uv[2, 1], 0, self.H))
            if face_bottom > top:
                out[top:face_bottom] = torch.tensor([128.0, 126.0, 122.0])
            if under_bottom > max(top, face_bottom):
                out[max(top, face_bottom):under_bottom] = torch.tensor([58.0, 57.0, 55.0])
            if rel > 0.5:
                for dp in (lay.asphalt_left_m - 0.9, lay.asphalt_right_m + 0.9):
                    x, z = road_to_ground(np.array([rel]), np.array([dp]), spec.pose)
                    corners = np.array([[x[0] - 0.4, h, z[0]], [x[0] + 0.4, y_low, z[0]]])
                    q = project(scn, R, corners)
                    x0, x1 = sorted(np.clip(q[:, 0], 0, self.W).astype(int))
                    yb, yt = sorted(np.clip(q[:, 1], 0, self.H).astype(int))
                    if x1 > x0 and yt > yb:
                        out[yb:yt, x0:x1] = torch.tensor([140.0, 138.0, 133.0])
                        occluded[yb:yt, x0:x1] = True

    def _draw_vehicles(self, spec: FrameSpec, R: np.ndarray, out: torch.Tensor,
                       occluded: torch.Tensor) -> None:
        scn = self.scn
        h = scn.camera.height_m
        visible = []
        for veh in spec.vehicles:
            rel = veh.s_m - spec.pose.s_m
            if 3.0 < rel < 120.0:
                visible.append((rel, veh))
        for rel, veh in sorted(visible, key=lambda t: -t[0]):     # far to near
            x, z = road_to_ground(np.array([rel]), np.array([veh.d_m]), spec.pose)
            pts = np.array([[x[0] - veh.width_m / 2, h, z[0]],
                            [x[0] + veh.width_m / 2, h - veh.height_m, z[0]]])
            q = project(scn, R, pts)
            x0, x1 = (int(np.clip(round(v), 0, self.W)) for v in sorted(q[:, 0]))
            y0, y1 = (int(np.clip(round(v), 0, self.H)) for v in sorted(q[:, 1]))
            if x1 - x0 < 1 or y1 - y0 < 1:
                continue
            body = torch.tensor(veh.colour)
            k_fog = self._haze_at(spec, float(z[0]))
            if k_fog > 0:      # far vehicles fade into the fog like the road around them
                body = body + k_fog * (self._fog_colour(spec) - body)
            hpx, wpx = y1 - y0, x1 - x0
            yt, yb = q[1, 1], q[0, 1]            # top and bottom rows (float)
            box = out[y0:y1, x0:x1]
            box[:] = body
            rows = torch.arange(y0, y1, dtype=torch.float32)
            frac = ((yb - rows) / max(yb - yt, 1e-6))[:, None, None]   # 0 bottom .. 1 top
            box.mul_(torch.where((frac > 0.58) & (frac < 0.86), 0.45, 1.0))   # rear window
            box.mul_(torch.where(frac < 0.18, 0.35, 1.0))                     # bumper, tyres
            lamp_w = max(1, int(0.16 * wpx))
            lamp = (frac[:, 0, 0] > 0.42) & (frac[:, 0, 0] < 0.55)
            if lamp.any():
                rr = torch.nonzero(lamp).flatten()
                red = torch.tensor([190.0, 30.0, 28.0])
                red = red + k_fog * (self._fog_colour(spec) - red)
                box[rr[0]:rr[-1] + 1, :lamp_w] = red
                box[rr[0]:rr[-1] + 1, wpx - lamp_w:] = red
            occluded[y0:y1, x0:x1] = True
            # contact shadow on the road just below the bumper
            sh = max(1, int(0.12 * hpx))
            out[y1:min(self.H, y1 + sh), x0:x1].mul_(0.55)
            occluded[y1:min(self.H, y1 + sh), x0:x1] = True

    def _post(self, spec: FrameSpec, out: torch.Tensor, horizon_row: float) -> None:
        """Whole-image effects: flakes, glare, exposure, blur, bonnet, sensor noise."""
        self._post_conditions(spec, out, horizon_row)
        self._post_sensor(spec, out)

    def _post_conditions(self, spec: FrameSpec, out: torch.Tensor, horizon_row: float) -> None:
        """The conditions' whole-image effects: flakes, rain glare, bright, dim, blur."""
        fxs, cond = self.fx, spec.conditions
        H, W = self.H, self.W
        rng = spec.rng
        if cond.get("snow"):
            n = int(fxs.snow_flakes * min(cond["snow"], 2.0))
            ys = rng.integers(0, H - 2, n)
            xs = rng.integers(0, W - 2, n)
            big = rng.random(n) < 0.25
            val = torch.from_numpy(rng.uniform(215, 250, n).astype(np.float32))[:, None]
            yt, xt = torch.from_numpy(ys), torch.from_numpy(xs)
            flat = out.view(-1, 3)
            offsets = [(0, 0), (1, 0)] + [(0, 1), (1, 1)]
            for i, (dy, dx) in enumerate(offsets):
                sel = slice(None) if i < 2 else torch.from_numpy(big)
                idx = ((yt + dy) * W + xt + dx)[sel]
                cur = flat[idx]
                flat[idx] = cur + 0.75 * (val[sel] - cur)
        if cond.get("rain"):
            k = min(cond["rain"], 1.0)
            xg = spec.glare_x_frac * W
            sig = 0.07 * W
            gx = torch.exp(-0.5 * ((self.u - xg) / sig) ** 2)
            gy = torch.exp(-0.5 * ((self.v - (horizon_row - 0.03 * H)) / (0.8 * sig)) ** 2)
            glow = gy[:, None] * gx[None, :]
            # the wet road's reflection: a vertical streak below the source
            below = torch.clamp((self.v - horizon_row) / (H - horizon_row + 1e-6), 0, 1)
            sx = torch.exp(-0.5 * ((self.u - xg) / (0.4 * sig)) ** 2)
            streak = (torch.where(below > 0, torch.exp(-below * 2.5), 0.0) * 0.7)[:, None] * \
                sx[None, :]
            glow.add_(streak).mul_(fxs.rain_glare * k)
            out.add_(glow[..., None] * torch.tensor([1.0, 0.97, 0.9]))
            self._raindrops(spec, out)
            out.lerp_(torch.full((3,), 150.0), fxs.rain_haze * k)
        if cond.get("bright"):
            k = cond["bright"]
            out.mul_(1.0 + fxs.bright_gain * k).add_(fxs.bright_lift * k)
        if cond.get("dim"):
            k = min(cond["dim"], 1.0)
            gain = torch.tensor(fxs.dim_tint) * (1.0 - fxs.dim_gain * k)
            out.clamp_(0.0, 255.0).mul_(1.0 / 255.0).pow_(1.0 + fxs.dim_gamma * k)
            out.mul_(gain * 255.0)
        if cond.get("motion_blur"):
            self._zoom_blur(out, cond["motion_blur"], horizon_row)

    def _post_sensor(self, spec: FrameSpec, out: torch.Tensor) -> None:
        """Bonnet, sensor noise (and the rounding offset), salt and pepper."""
        fxs, cond, c = self.fx, spec.conditions, self.scn.camera
        H, W = self.H, self.W
        rng = spec.rng
        if c.hood_rows_px:
            rows = c.hood_rows_px
            out[H - rows + 1:] = self.hood
            out[H - rows].lerp_(self.hood, 0.5)
        sigma = c.noise_sigma
        extra = cond.get("gaussian_noise", 0.0) * fxs.gaussian_sigma
        sigma = math.sqrt(sigma ** 2 + extra ** 2)
        # (+0.5: the uint8 cast truncates, so this rounds to nearest)
        if sigma > 0:
            oy, ox = (int(v) for v in rng.integers(0, self.pad, 2))
            out.add_(self._noise(sigma)[oy:oy + H, ox:ox + W])
        else:
            out.add_(0.5)
        if cond.get("salt_pepper"):
            n = int(fxs.salt_pepper_fraction * min(cond["salt_pepper"], 2.0) * H * W)
            idx = torch.from_numpy(rng.integers(0, H * W, n))
            salt = torch.from_numpy((rng.random(n) < 0.5).astype(np.float32) * 255.0 + 0.5)
            out.view(-1, 3)[idx] = salt[:, None].expand(-1, 3)

    def _raindrops(self, spec: FrameSpec, out: torch.Tensor) -> None:
        """Drops on the windscreen: soft discs showing a blurred, brighter view."""
        img = out.numpy()
        for x, y, r in spec.drops:
            x0, x1 = int(max(x - r - 1, 0)), int(min(x + r + 2, self.W))
            y0, y1 = int(max(y - r - 1, 0)), int(min(y + r + 2, self.H))
            if x1 - x0 < 3 or y1 - y0 < 3:
                continue
            patch = img[y0:y1, x0:x1]
            blurred = cv2.GaussianBlur(patch, (0, 0), max(r / 2.5, 0.8))
            yy, xx = np.mgrid[y0:y1, x0:x1]
            dist = np.sqrt((xx - x) ** 2 + (yy - y) ** 2)
            a = np.clip(r - dist, 0.0, 1.5)[..., None] / 1.5 * 0.85
            patch += a * (blurred * 1.06 + 8.0 - patch)

    def _zoom_blur(self, out: torch.Tensor, strength: float, horizon_row: float) -> None:
        """Forward-motion blur: the average of copies zoomed about the vanishing point."""
        fxs, c = self.fx, self.scn.camera
        img = out.numpy()
        acc = img.copy()
        taps = fxs.motion_blur_taps
        centre = (c.cx, horizon_row)
        for i in range(1, taps):
            scale = 1.0 + fxs.motion_blur_zoom * min(strength, 2.0) * i / (taps - 1)
            M = cv2.getRotationMatrix2D(centre, 0.0, scale)
            acc += cv2.warpAffine(img, M, (self.W, self.H), flags=cv2.INTER_LINEAR,
                                  borderMode=cv2.BORDER_REFLECT)
        out.copy_(torch.from_numpy(acc / taps))
