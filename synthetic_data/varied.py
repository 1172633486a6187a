"""Renderer of the varied world (``world="varied"``, the highway scenario's default).

Same ray casting as :mod:`synthetic_data.renderer` (every pixel's ray meets the road
plane; markings anti-aliased analytically), with per sequence:

* the ground's colour from the layout's cross-section (:mod:`synthetic_data.cross_section`),
  one gather per pixel at the mip level of its lateral footprint;
* kerbs: beyond a kerb the ray meets a raised plane (the top stone, the sidewalk, ...);
  between the base line on the road and the top edge it meets the kerb's vertical face,
  lit or shaded by the sun. The face and the base line are the kerb's mask pixels;
* the ground texture scaled per sequence, and a per-sequence tile of ground features
  (patches, seams, cracks, manholes), scenery shadows and paving / sleeper detail;
* scenery and traffic as lit boxes (:mod:`synthetic_data.primitives`), occluding labels;
* the camera's response (:mod:`synthetic_data.photometric`).

Composition is planar (one channel at a time) on the ground rows: on one core a (h, w)
op costs a fraction of a broadcast (h, w, 3) op.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from synthetic_data.conditions import DEFAULT_EFFECTS, Effects
from synthetic_data.cross_section import CrossSection
from synthetic_data.photometric import CameraResponse
from synthetic_data.primitives import MATERIAL_TEXTURE, Placed, draw
from synthetic_data.renderer import (
    W_MIN,
    FrameSpec,
    Rendered,
    Renderer,
    camera_matrix,
    ground_to_image,
    rotation,
)
from synthetic_data.road import road_affine, road_to_ground
from synthetic_data.scenarios import Scenario
from synthetic_data.textures import (
    GRAIN_SCALE,
    GroundTexture,
    fractal_noise,
    make_world_texture,
)
from synthetic_data.traffic import Car, car_shapes, movers_at
from synthetic_data.world import World


def lateral_only(qt: torch.Tensor, qn: torch.Tensor, k: float) -> torch.Tensor:
    """``d`` of :func:`~synthetic_data.road.local_to_road` without ``s`` (may return qn)."""
    if k == 0.0:
        return qn
    r2 = torch.mul(qn, qn).addcmul_(qt, qt)
    den = torch.mul(r2, k * k).add_(qn, alpha=-2.0 * k).add_(1.0).sqrt_().add_(1.0)
    return r2.mul_(-k).add_(qn, alpha=2.0).div_(den)


GEOMETRY_STEP = 8     # columns between exact road coordinates (interpolated between)


def _interpolate_columns(x: torch.Tensor, width: int, every: int) -> torch.Tensor:
    """(h, n) values at columns 0, GEOMETRY_STEP, ... -> (h, ceil(width / every)) float32
    values at columns 0, every, 2 every, ... (linear)."""
    n = x.shape[1]
    span = (n - 1) * GEOMETRY_STEP
    out = F.interpolate(x.to(torch.float32)[None], size=span // every + 1, mode="linear",
                        align_corners=True)[0]
    return out[:, :(width + every - 1) // every].contiguous()


def lateral_pair(qt: torch.Tensor, qn: torch.Tensor, k: float, e: float | None,
                 offset_m: float) -> tuple[torch.Tensor, torch.Tensor | None]:
    """``d`` of the ground point and, when ``e`` is given, of the point ``(1 - e)`` of the
    way to it from the camera's foot (``offset_m`` right of the centre-line), sharing the
    work: ``qt1 = (1 - e) qt``, ``qn1 = (1 - e) qn + e offset``, so
    ``|q1|^2 = (1 - e)^2 |q|^2 + 2 e (1 - e) offset qn + (e offset)^2``."""
    if e is None:
        return lateral_only(qt, qn, k), None
    f, eo = 1.0 - e, e * offset_m
    if k == 0.0:
        return qn, torch.mul(qn, f).add_(eo)
    r2 = torch.mul(qn, qn).addcmul_(qt, qt)
    r2b = torch.mul(r2, f * f).add_(qn, alpha=2.0 * f * eo).add_(eo * eo)
    # d1 = (2 qn1 - k |q1|^2) / (1 + sqrt(1 - 2 k qn1 + k^2 |q1|^2))
    den1 = torch.mul(r2b, k * k).add_(qn, alpha=-2.0 * k * f).add_(1.0 - 2.0 * k * eo)
    den1.sqrt_().add_(1.0)
    d1 = r2b.mul_(-k).add_(qn, alpha=2.0 * f).add_(2.0 * eo).div_(den1)
    den = den1.copy_(r2).mul_(k * k).add_(qn, alpha=-2.0 * k).add_(1.0).sqrt_().add_(1.0)
    d = r2.mul_(-k).add_(qn, alpha=2.0).div_(den)
    return d, d1


def arc_only(qt: torch.Tensor, qn: torch.Tensor, k: float) -> torch.Tensor:
    """``s`` of :func:`~synthetic_data.road.local_to_road` without ``d`` (consumes both)."""
    if k == 0.0:
        return qt
    return torch.atan2(qt.mul_(k), qn.mul_(-k).add_(1.0)).mul_(1.0 / k)


def sequence_scenario(scn: Scenario, world: World) -> Scenario:
    """The scenario with this sequence's camera height (labels and homographies use it)."""
    return dataclasses.replace(scn, camera=dataclasses.replace(scn.camera,
                                                               height_m=world.height_m))


class VariedRenderer(Renderer):
    """Renders one varied-world sequence; its tables and textures are built here."""

    def __init__(self, scenario: Scenario, world: World, ego_speed_mps: float,
                 effects: Effects = DEFAULT_EFFECTS):
        super().__init__(sequence_scenario(scenario, world), effects)
        self.world = world
        self.ego_speed_mps = float(ego_speed_mps)
        look = world.look
        self.cs = CrossSection(world.layout, look.surfaces, face_factor=look.face_factor)
        rng = np.random.default_rng(world.texture_seed)
        shadows = world.scenery.shadows(world.sun.shadow_offset_per_m)
        self.wtex = make_world_texture(world.layout, look, shadows, rng, self.TEXTURE_SEED)
        c = self.scn.camera
        self.response = CameraResponse(world.photometric, c.image_size, c.cx, c.cy)
        self.c_white = torch.tensor(look.white)
        self.c_yellow = torch.tensor(look.yellow)
        self.K = camera_matrix(self.scn)
        self.object_noise = _object_noise(self.H + self.pad, self.W + self.pad) / 510.0
        self.fine_noise = _fine_noise(self.H + self.pad, self.W + self.pad)
        light = world.sun.lighting
        world.scenery.shapes(light)
        self._mover_shapes = [car_shapes(m.car, light) for m in world.movers]
        self._condition_cars: dict = {}
        self._out = torch.empty((self.H, self.W, 3), dtype=torch.float32)
        self._planes = torch.empty((3, self.H, self.W), dtype=torch.float32)
        self.coarse_u = torch.arange(0, self.W + GEOMETRY_STEP, GEOMETRY_STEP,
                                     dtype=torch.float64)
        self._obj = np.zeros((self.H, self.W), dtype=np.uint8)

    # ------------------------------------------------------------------ overrides
    def _sky_rows(self, horizon_row: float, spec: FrameSpec) -> torch.Tensor:
        look = self.world.look
        top, hor = np.array(look.sky_top), np.array(look.sky_horizon)
        snow = spec.conditions.get("snow", 0.0)
        if snow:
            k = min(snow, 1.0)
            top = top + k * (np.array(self.fx.snow_sky) * 0.95 - top)
            hor = hor + k * (np.array(self.fx.snow_sky) - hor)
        span = max(horizon_row, 1.0)
        t = np.clip((horizon_row - np.arange(self.H)) / span, 0.0, 1.0) ** 0.5
        rows = hor[None, :] + t[:, None] * (top - hor)[None, :]
        return torch.from_numpy(rows.astype(np.float32))

    def _haze_params(self, spec: FrameSpec) -> tuple[float, float]:
        look, fxs, cond = self.world.look, self.fx, spec.conditions
        haze_k, haze_d = look.haze, look.haze_distance_m
        snow = cond.get("snow", 0.0)
        if snow:
            haze_k = max(haze_k, 0.85 * min(snow, 1.0))
            haze_d = min(haze_d, fxs.snow_fog_m / max(snow, 1e-3))
        if cond.get("rain"):
            haze_k = max(haze_k, 0.5 * min(cond["rain"], 1.0))
        return haze_k, haze_d

    def _fog_colour(self, spec: FrameSpec) -> torch.Tensor:
        if spec.conditions.get("snow"):
            return torch.tensor(self.fx.snow_sky)
        return torch.tensor(self.world.look.haze_rgb)

    # ------------------------------------------------------------------ render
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
        out = self._out          # the float image is kept between frames (no page faults)
        out[:r0] = sky_rows[:r0, None, :]
        mask = torch.zeros((H, W), dtype=torch.uint8)
        alpha_full = ego = None
        if r0 < H:
            alpha_full, ego = self._ground(spec, Hgi, Hig, r0, r1, sky_rows, out, mask)
        self._backdrop(spec, Hig, out)
        obj = self._obj
        obj.fill(0)
        self._objects(spec, R, out, obj)
        occluded = torch.from_numpy(obj > 0)
        if c.hood_rows_px:
            occluded[H - c.hood_rows_px:] = True
        if spec.bridges:
            self._draw_bridges(spec, R, out, occluded)
        mask.masked_fill_(occluded, 0)
        self._post_conditions(spec, out, horizon_row)
        oy, ox = (int(v) for v in spec.rng.integers(0, self.pad, 2))
        img = self.response.apply(out, self._noise(self.world.photometric.noise_sigma)[
            oy:oy + H, ox:ox + W])
        extra = spec.conditions.get("gaussian_noise", 0.0) * self.fx.gaussian_sigma
        if extra:
            # the condition's noise on the delivered frame (after blur and compression)
            oy, ox = (int(v) for v in spec.rng.integers(0, self.pad, 2))
            noisy = torch.from_numpy(img).to(torch.float32).add_(
                self.noise_bank[oy:oy + H, ox:ox + W], alpha=255.0 * extra).add_(0.5)
            img = noisy.clamp_(0.0, 255.0).to(torch.uint8).numpy()
        if spec.conditions.get("salt_pepper"):
            rng = spec.rng
            n = int(self.fx.salt_pepper_fraction * min(spec.conditions["salt_pepper"], 2.0)
                    * H * W)
            idx = rng.integers(0, H * W, n)
            img.reshape(-1, 3)[idx] = ((rng.random(n) < 0.5) * 255).astype(np.uint8)[:, None]
        occ = occluded.numpy()
        if ego is not None:
            for area in ego.values():
                area.occluded = occ
        return Rendered(img, mask.numpy(), occ, None if alpha_full is None else
                        alpha_full.numpy(), Hgi, ego)

    def _ground(self, spec: FrameSpec, Hgi: np.ndarray, Hig: np.ndarray, r0: int, r1: int,
                sky_rows: torch.Tensor, out: torch.Tensor, mask: torch.Tensor):
        scn, fxs, cond, world = self.scn, self.fx, spec.conditions, self.world
        c, look = scn.camera, world.look
        pose, layout = spec.pose, spec.layout
        v = self.v[r0:]
        Hf = Hig.astype(np.float64)
        w_raw_band = None
        if r1 > r0:      # the horizon's band (anti-aliased below), every pixel
            vb = v[: r1 - r0]
            w_raw_band = (vb * float(Hf[2, 1]) + float(Hf[2, 2]))[:, None] \
                + (self.u * float(Hf[2, 0]))[None]
        # the road coordinates of every GEOMETRY_STEP-th column, interpolated: along a row
        # they are smooth (under 0.5 mm off within 60 m, 5 mm at 150 m where a pixel is
        # 20 cm wide), and the interpolation costs a fraction of the exact formulas
        cols = self.coarse_u
        vd = v.to(torch.float64)
        w = (vd * float(Hf[2, 1]) + float(Hf[2, 2]))[:, None] + (cols * float(Hf[2, 0]))[None]
        inv_w = w.clamp_(min=W_MIN).reciprocal_()
        Q = road_affine(pose) @ Hf
        qt = ((vd * float(Q[0, 1]) + float(Q[0, 2]))[:, None]
              + (cols * float(Q[0, 0]))[None]).mul_(inv_w)
        qn = ((vd * float(Q[1, 1]) + float(Q[1, 2]))[:, None]
              + (cols * float(Q[1, 0]))[None]).mul_(inv_w)
        del inv_w, w
        k = pose.curvature_inv_m
        # across the road: d on the road plane and, beyond the kerbs (one step height per
        # road), d1 on the raised plane, which the ray meets (1 - e) of the way to the road
        e = layout.kerbs[0].height_m / c.height_m if layout.kerbs else None
        d_c, d1_c = lateral_pair(qt, qn.clone(), k, e, pose.offset_m)
        s_c = arc_only(qt, qn, k)
        cs = self.cs
        # every pixel: d as the cross-section tables' fractional index, (d - d_min) / res
        di = _interpolate_columns(cs.to_index(d_c), self.W, 1)
        d1i = None if d1_c is None else _interpolate_columns(cs.to_index(d1_c), self.W, 1)
        # along the road (dashes, textures, shading) every other column is enough
        s_half = _interpolate_columns(s_c, self.W, 2)
        half_d = _interpolate_columns(d_c, self.W, 2)
        del qt, qn, d_c, d1_c, s_c
        rows = np.arange(r0, self.H, dtype=np.float64)
        g = Hf @ np.stack([np.full_like(rows, c.cx), rows, np.ones_like(rows)])
        z_row = g[1] / np.maximum(g[2], W_MIN)
        fw_s_row = np.abs(np.gradient(z_row)) + z_row / c.fx * abs(math.sin(pose.heading_rad))
        fw_s_row = np.maximum(fw_s_row, 1e-3)
        # lateral footprint |grad d|_1 of a pixel (finite differences, every other column)
        fw = torch.empty_like(s_half)
        torch.sub(half_d[:, 1:], half_d[:, :-1], out=fw[:, :-1])
        fw[:, -1] = fw[:, -2]
        fw.abs_().mul_(0.5)
        dv = torch.empty_like(s_half)
        torch.sub(half_d[1:], half_d[:-1], out=dv[:-1])
        dv[-1] = dv[-2]
        fw.add_(dv.abs_()).clamp_(min=1e-4)
        del dv
        # -- the cross-section: colour, paint and mask values by d (and by d on the raised
        #    plane where the ray meets it beyond a kerb)
        lv = _double_columns(cs.level(fw), self.W)
        base = cs.clamp_index(di)
        ids = cs.lookup_ids(base)
        idx = base.add_(lv)
        raised_any = None
        if d1i is not None:
            for kerb in layout.kerbs:
                kb = float(cs.to_index(kerb.offset_m))
                raised = (d1i >= kb) if kerb.side > 0 else (d1i <= kb)
                raised_any = raised if raised_any is None else raised_any.logical_or_(raised)
            ridx = cs.clamp_index(d1i).add_(lv).add_(cs.raised_offset)
            idx = torch.where(raised_any, ridx, idx)
            ids.masked_fill_(raised_any, 0)
            del ridx, d1i
        del lv
        albedo = [cs.lookup(idx, ch) for ch in ("r", "g", "b")]
        s_world = s_half.add_(pose.s_m)
        ifw_s = torch.from_numpy((1.0 / fw_s_row).astype(np.float32))[:, None]
        white = cs.lookup(idx, "solid")
        dash_half = None
        if cs.dash_pattern is not None:
            dash_half = self._dash_coverage(s_world, cs.dash_pattern, ifw_s, fw_s_row)
            white.addcmul_(cs.lookup(idx, "dash"), _double_columns(dash_half, self.W))
        paint = {"white": white}
        if cs.has_yellow:
            paint["yellow"] = cs.lookup(idx, "yellow")
        # -- textures, every other column (the texels are wider than two pixels up close,
        #    and far away the mip level is one up): grain, wear, surface, shadow
        fp = self._footprint_rows(z_row, fw_s_row)
        wlev = torch.from_numpy(self.wtex.level_for_footprint(2.0 * fp))[:, None]
        half_s = s_world
        wp = self.wtex.sample(half_s, half_d, wlev)
        # (each surface's grain amplitude and texture weight are baked into the texture)
        fade = self._grain_fade(z_row, fw_s_row)[:, None] / GRAIN_SCALE
        grain = torch.bitwise_and(wp, 255).to(torch.float32)
        shade = grain.sub_(128.0).mul_(torch.from_numpy(fade)).add_(1.0)
        surf = torch.bitwise_right_shift(wp, 16).bitwise_and_(255).to(torch.float32)
        shade.addcmul_(shade, surf.sub_(128.0), value=1.0 / 128.0)
        shadow = torch.bitwise_right_shift(wp, 24).bitwise_and_(255).to(torch.float32)
        shade.addcmul_(shade, shadow, value=-world.sun.shadow_darkness / 255.0)
        del surf, shadow
        # -- paint wear (the world's and the worn condition's) and snow cover
        worn = cond.get("worn", 0.0)
        snow = cond.get("snow", 0.0)
        # (worn:k asks for at least the condition's wear: the world may have more)
        fade_p = max(look.paint_fade, fxs.worn_fade * worn)
        patchy = max(look.paint_patchy, fxs.worn_patchy * worn)
        alpha = None
        if fade_p > 0 or patchy > 0:
            wear = torch.bitwise_right_shift(wp, 8).bitwise_and_(255).to(torch.float32)
            alpha = wear.mul_(-patchy / 255.0).add_(1.0 - fade_p).clamp_(0.0, 1.0)
        packed = soft = None
        if snow:
            # snow cover and ruts come from the plain ground texture
            level_rows = torch.from_numpy(self._mip_rows(z_row, fw_s_row))[:, None]
            s_tex = torch.sub(half_s, math.floor(pose.s_m / self.tex.period_s_m)
                              * self.tex.period_s_m)
            packed = self.tex.sample(s_tex, half_d, level_rows)
            cover = GroundTexture.channel(packed, 2)
            paint_keep = cover.mul(-fxs.snow_paint_cover * min(snow, 1.0) * 1.6).add_(
                1.0 + 0.3 * fxs.snow_paint_cover * min(snow, 1.0)).clamp_(0.0, 1.0)
            # whichever leaves less paint, the wear or the slush over it
            alpha = paint_keep if alpha is None else torch.minimum(alpha, paint_keep, out=alpha)
            soft = self.tex.sample(s_tex, half_d, (level_rows + 2).clamp_(
                max=self.tex.n_levels - 1))
        del wp
        road = None
        if cond.get("shadow") or cond.get("rain"):
            road = self._road_cover(layout, half_d, fw, raised_any, step=2)
            if cond.get("shadow"):
                self._shadows(spec, s_world, half_d, ifw_s, shade, layout)
            if cond.get("rain"):
                shade.sub_(road * (fxs.rain_wet_darkening * min(cond["rain"], 1.0)))
        shade = _double_columns(shade, self.W)
        # the ground's speckle finer than its texels (asphalt aggregate, grass blades):
        # image-space noise, fixed per release, at a random offset per frame
        oy, ox = (int(v) for v in spec.rng.integers(0, self.pad, 2))
        shade.addcmul_(shade, self.fine_noise[oy + r0:oy + self.H, ox:ox + self.W],
                       value=world.photometric.fine_texture)
        # -- the mask: ids from the table; dashed paint only on the dashes, worn or snowed
        #    paint not at all; kerbs (and everything else) unaffected
        #    (the conditions every other column, like the dashes and the wear they test)
        kind = torch.from_numpy(cv2.LUT(ids.numpy(), cs.paint_lut))
        gone = None            # solid paint gone, dashed paint gone (uint8, half)
        if alpha is not None:
            faded = (alpha < fxs.paint_visible_alpha).to(torch.uint8)
            gone = (faded, faded if dash_half is None else
                    faded.bitwise_or((dash_half < 0.5).to(torch.uint8)))
            alpha = _double_columns(alpha, self.W)
            for cv in paint.values():
                cv.mul_(alpha)
        elif dash_half is not None:
            gone = (None, (dash_half < 0.5).to(torch.uint8))
        if gone is not None:
            solid_gone, dashed_gone = (None if g is None else _double_columns(g, self.W).bool()
                                       for g in gone)
            kill = (kind == 2).logical_and_(dashed_gone)
            if solid_gone is not None:
                kill.logical_or_((kind == 1).logical_and_(solid_gone))
            ids.masked_fill_(kill, 0)
        mask[r0:] = ids
        if snow:
            road = self._road_cover(layout, _double_columns(half_d, self.W),
                                    _double_columns(fw, self.W), raised_any)
        hz = self._haze_rows(spec, z_row)
        # -- colour, planar: (albedo + paint) * shade (* (1 - haze) + haze colour)
        colours = {"white": self.c_white, "yellow": self.c_yellow}
        # a (1 - sum cov) + sum cov * paint colour (the lines never overlap)
        keep = torch.sub(1.0, paint["white"])
        if "yellow" in paint:
            keep.sub_(paint["yellow"])
        for ch in range(3):
            a = albedo[ch].mul_(keep)
            for name, cv in paint.items():
                a.add_(cv, alpha=float(colours[name][ch]))
        rgb = out[r0:]
        # planes composed contiguously, then one interleaving copy into the image
        planes = self._planes[:, :rgb.shape[0]]
        if snow:
            for ch in range(3):
                torch.mul(albedo[ch], shade, out=planes[ch])
            rgb.copy_(planes.permute(1, 2, 0))
            soft = _double_columns_int(soft, self.W)
            self._snow(spec, soft, _double_columns(half_d, self.W), road, layout, shade, rgb)
            if hz is not None:
                far = self._fog_colour(spec)
                rgb.mul_(torch.sub(1.0, hz)[:, None, None]).add_(hz[:, None, None] * far)
        else:
            if hz is not None:
                shade.mul_(torch.sub(1.0, hz)[:, None])
                far = self._fog_colour(spec)
            for ch in range(3):
                if hz is not None:
                    torch.addcmul((hz * float(far[ch]))[:, None], albedo[ch], shade,
                                  out=planes[ch])
                else:
                    torch.mul(albedo[ch], shade, out=planes[ch])
            rgb.copy_(planes.permute(1, 2, 0))
        # -- anti-aliased horizon
        gcov = None
        if w_raw_band is not None:
            grad = abs(float(Hf[2, 0])) + abs(float(Hf[2, 1]))
            gcov = w_raw_band.mul_(1.0 / grad).add_(0.5).clamp_(0.0, 1.0)
            band = rgb[: gcov.shape[0]]
            sky_b = sky_rows[r0:r0 + gcov.shape[0]][:, None, :]
            band.sub_(sky_b).mul_(gcov[..., None]).add_(sky_b)
            mask[r0:r0 + gcov.shape[0]].masked_fill_(gcov < 0.5, 0)
        # -- the ego lane's and the road's areas (on the road plane), made on demand
        left = [b for b in layout.boundaries if b.role == "ego_left"]
        right = [b for b in layout.boundaries if b.role == "ego_right"]
        ti = cs.to_index
        areas = {"road": _LateralArea(di, raised_any, gcov, r0, (self.H, self.W),
                                      ti(layout.asphalt_left_m), ti(layout.asphalt_right_m))}
        if left and right:
            areas["ego"] = _LateralArea(di, raised_any, gcov, r0, (self.H, self.W),
                                        ti(left[0].offset_m), ti(right[0].offset_m))
        ego = areas
        alpha_full = None
        if alpha is not None:
            alpha_full = torch.ones((self.H, self.W), dtype=torch.float32)
            alpha_full[r0:] = alpha
        return alpha_full, ego

    # ------------------------------------------------------------------ above the road
    def _backdrop(self, spec: FrameSpec, Hig: np.ndarray, out: torch.Tensor) -> None:
        """The far horizon: treeline and distant buildings, fixed in azimuth."""
        c = self.scn.camera
        bd = self.world.scenery.backdrop
        h20, h21, h22 = Hig[2]
        if h21 <= 0:
            return
        u = np.arange(self.W, dtype=np.float64)
        hor = -(h20 * u + h22) / h21
        az = self.azimuth - spec.pose.heading_rad + spec.pose.s_m / 3000.0
        n = len(bd.height_deg)
        idx = np.mod(np.rint(az * bd.turns * 8), n).astype(np.int64)
        top = hor - c.fy * np.tan(np.radians(bd.height_deg[idx]))
        r_a = int(np.clip(np.floor(top.min()), 0, self.H))
        r_b = int(np.clip(np.ceil(hor.max()) + 1, 0, self.H))
        if r_b <= r_a:
            return
        rows = torch.arange(r_a, r_b, dtype=torch.float32)[:, None]
        cov_top = (rows - torch.from_numpy(top.astype(np.float32))[None] + 0.5).clamp_(0, 1)
        below = (torch.from_numpy(hor.astype(np.float32))[None] - rows + 0.5).clamp_(0, 1)
        cov = cov_top.mul_(below)
        colour = torch.from_numpy(bd.colour[idx].astype(np.float32))[None]
        if spec.conditions.get("snow"):
            colour = colour.lerp(self._fog_colour(spec), 0.55 * min(spec.conditions["snow"], 1))
        band = out[r_a:r_b]
        band.add_(cov[..., None] * (colour - band))

    def _objects(self, spec: FrameSpec, R: np.ndarray, out: torch.Tensor,
                 obj: np.ndarray) -> None:
        """Scenery, traffic and the ``vehicles`` condition's cars; wires; object texture."""
        world, pose = self.world, spec.pose
        light = world.sun.lighting
        placed = world.scenery.placed(pose.s_m, light)
        for k, (rel, d, car) in enumerate(movers_at(list(world.movers), spec.time_s,
                                                    self.ego_speed_mps)):
            if abs(d - pose.offset_m) < 1.6 and -car.length_m - 3.0 < rel < 4.0:
                continue           # never inside the ego vehicle
            if -car.length_m - 10.0 < rel < 160.0:
                placed.append(Placed(self._mover_shapes[k], rel, d))
        for veh in spec.vehicles:        # the vehicles condition
            rel = veh.s_m - pose.s_m
            if 3.0 < rel < 120.0:
                kind = "truck" if veh.height_m > 3.0 else "car"
                car = Car(kind, 12.0 if kind == "truck" else 4.5, veh.width_m, veh.height_m,
                          veh.colour)
                shapes = self._condition_cars.get(car)
                if shapes is None:
                    shapes = self._condition_cars[car] = car_shapes(car, light)
                placed.append(Placed(shapes, rel, veh.d_m))
        img = out.numpy()
        horizon = self.scn.camera.cy - self.scn.camera.fy * math.tan(spec.pitch)
        a, b, c0, c1 = draw(placed, img, obj, pose, self.scn.camera.height_m, self.K, R,
                            haze=self._haze_fn(spec), horizon_row=horizon - 40.0)
        for line in world.scenery.wire_lines(pose.s_m):
            x, z = road_to_ground(line[:, 0], line[:, 1], pose)
            P = np.stack([x, self.scn.camera.height_m - line[:, 2], z], axis=1) @ R.T
            if P[:, 2].min() < 1.0:
                continue
            q = P @ self.K.T
            uv = np.rint(q[:, :2] / q[:, 2:3] * 16).astype(np.int32)
            cv2.polylines(img, [uv], False, (42.0, 42.0, 44.0), 1, cv2.LINE_8, 4)
        if b > a and c1 > c0:
            # foliage texture: out *= 1 + amp * noise over the box the foliage covers
            amp = torch.from_numpy(cv2.LUT(obj[a:b, c0:c1], _MATERIAL_LUT)).to(torch.float32)
            oy, ox = (int(v) for v in spec.rng.integers(0, self.pad, 2))
            amp.mul_(self.object_noise[oy + a:oy + b, ox + c0:ox + c1]).add_(1.0)
            out[a:b, c0:c1].mul_(amp[..., None])

    @staticmethod
    def _road_cover(layout, d: torch.Tensor, fw: torch.Tensor, raised, step: int = 1):
        """Coverage (h, w) of the road surface between the asphalt's edges (for the
        conditions that wet or cover it); ``step`` 2: ``d`` and ``fw`` are every other
        column."""
        mid = 0.5 * (layout.asphalt_left_m + layout.asphalt_right_m)
        half = 0.5 * (layout.asphalt_right_m - layout.asphalt_left_m)
        road = torch.sub(d, mid).abs_().mul_(-1.0).add_(half).div_(fw).add_(0.5)
        road.clamp_(0.0, 1.0)
        if raised is not None:
            road.masked_fill_(raised[:, ::step], 0.0)
        return road

    def _haze_fn(self, spec: FrameSpec):
        k, dist = self._haze_params(spec)
        if k <= 0:
            return None
        return k, dist, tuple(float(v) for v in self._fog_colour(spec))


# material code -> texture amplitude in 1/510 steps (cv2.LUT works on uint8)
_MATERIAL_LUT = np.zeros(256, dtype=np.uint8)
_MATERIAL_LUT[:len(MATERIAL_TEXTURE)] = np.rint(np.asarray(MATERIAL_TEXTURE) * 510.0)


class _LateralArea:
    """A band of the road plane (``left_m < d < right_m``: the ego lane between its
    borders, the road between the asphalt's edges; here all in the cross-section's index
    units), computed from the frame's lateral coordinates when asked for
    (``np.asarray(area)``): (H, W) bool, below the horizon, not raised, not occluded."""

    def __init__(self, d, raised, gcov, r0, shape, left_m, right_m):
        self.d, self.raised, self.gcov, self.r0, self.shape = d, raised, gcov, r0, shape
        self.left_m, self.right_m = left_m, right_m
        self.occluded = None

    def __array__(self, dtype=None, copy=None):
        inside = (self.d > self.left_m) & (self.d < self.right_m)
        if self.raised is not None:
            inside &= ~self.raised
        out = np.zeros(self.shape, dtype=bool)
        out[self.r0:] = inside.numpy()
        if self.gcov is not None:
            out[self.r0:self.r0 + self.gcov.shape[0]] &= (self.gcov >= 0.5).numpy()
        if self.occluded is not None:
            out &= ~self.occluded
        return out if dtype is None else out.astype(dtype)


def _double_columns(x: torch.Tensor, width: int) -> torch.Tensor:
    """(h, width / 2) sampled every other column -> (h, width), each value twice
    (OpenCV's nearest-neighbour resize: the fastest way on one core)."""
    h = x.shape[0]
    return torch.from_numpy(cv2.resize(x.contiguous().numpy(), (width, h),
                                       interpolation=cv2.INTER_NEAREST))


def _double_columns_int(x: torch.Tensor, width: int) -> torch.Tensor:
    return _double_columns(x, width)


def _fine_noise(h: int, w: int) -> torch.Tensor:
    """Pixel-scale speckle (unit std, slightly smoothed), fixed per release."""
    rng = np.random.default_rng(Renderer.TEXTURE_SEED + 7)
    n = cv2.GaussianBlur(rng.standard_normal((h, w)).astype(np.float32), (0, 0), 0.6)
    return torch.from_numpy(np.clip(n / (n.std() + 1e-6), -3.0, 3.0))


def _object_noise(h: int, w: int) -> torch.Tensor:
    """Image-space texture for objects (foliage, facades), unit-ish std, fixed per release."""
    rng = np.random.default_rng(Renderer.TEXTURE_SEED + 5)
    hh, ww = 1 << int(math.ceil(math.log2(h))), 1 << int(math.ceil(math.log2(w)))
    n = fractal_noise(rng, (hh, ww), 1.0, (1.0, 3.0, 9.0), (1.0, 0.8, 0.5))
    return torch.from_numpy(np.clip(n[:h, :w], -2.5, 2.5).astype(np.float32))
