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


def lateral_only(qt: np.ndarray, qn: np.ndarray, k: float) -> np.ndarray:
    """``d`` of :func:`~synthetic_data.road.local_to_road` without ``s`` (float64 numpy;
    may return qn). The coarse grid is small: numpy's per-call cost is a fraction of
    torch's."""
    if k == 0.0:
        return qn
    r2 = qn * qn
    r2 += qt * qt
    den = r2 * (k * k)
    den += qn * (-2.0 * k)
    den += 1.0
    np.sqrt(den, out=den)
    den += 1.0
    r2 *= -k
    r2 += qn * 2.0
    r2 /= den
    return r2


GEOMETRY_STEP = 16    # columns between exact road coordinates (interpolated between)


def _interpolate_columns(x: np.ndarray, width: int, every: int) -> np.ndarray:
    """(h, n) values at columns 0, GEOMETRY_STEP, ... -> (h, ceil(width / every)) float32
    values at columns 0, every, 2 every, ... (linear; OpenCV's affine warp by an exact
    1 / 8 or 1 / 4 step, a fraction of the cost of torch's 1-D upsampling)."""
    src = x.astype(np.float32)
    m = np.array([[every / GEOMETRY_STEP, 0.0, 0.0], [0.0, 1.0, 0.0]])
    return cv2.warpAffine(src, m, ((width + every - 1) // every, src.shape[0]),
                          flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_REPLICATE)


def lateral_pair(qt: np.ndarray, qn: np.ndarray, k: float, e: float | None,
                 offset_m: float) -> tuple[np.ndarray, np.ndarray | None]:
    """``d`` of the ground point and, when ``e`` is given, of the point ``(1 - e)`` of the
    way to it from the camera's foot (``offset_m`` right of the centre-line), sharing the
    work: ``qt1 = (1 - e) qt``, ``qn1 = (1 - e) qn + e offset``, so
    ``|q1|^2 = (1 - e)^2 |q|^2 + 2 e (1 - e) offset qn + (e offset)^2`` (float64 numpy)."""
    if e is None:
        return lateral_only(qt, qn, k), None
    f, eo = 1.0 - e, e * offset_m
    if k == 0.0:
        return qn, qn * f + eo
    r2 = qn * qn
    r2 += qt * qt
    r2b = r2 * (f * f)
    r2b += qn * (2.0 * f * eo)
    r2b += eo * eo
    # d1 = (2 qn1 - k |q1|^2) / (1 + sqrt(1 - 2 k qn1 + k^2 |q1|^2))
    den1 = r2b * (k * k)
    den1 += qn * (-2.0 * k * f)
    den1 += 1.0 - 2.0 * k * eo
    np.sqrt(den1, out=den1)
    den1 += 1.0
    r2b *= -k
    r2b += qn * (2.0 * f)
    r2b += 2.0 * eo
    r2b /= den1
    den = r2 * (k * k)
    den += qn * (-2.0 * k)
    den += 1.0
    np.sqrt(den, out=den)
    den += 1.0
    r2 *= -k
    r2 += qn * 2.0
    r2 /= den
    return r2, r2b


def arc_only(qt: np.ndarray, qn: np.ndarray, k: float) -> np.ndarray:
    """``s`` of :func:`~synthetic_data.road.local_to_road` without ``d`` (float64 numpy)."""
    if k == 0.0:
        return qt
    return np.arctan2(qt * k, 1.0 - k * qn) * (1.0 / k)


def _rotation(pitch: float, yaw: float, roll: float) -> np.ndarray:
    """:func:`lanetorch.geometry.camera.rotation_level_to_camera` in numpy (3, 3) float64:
    the same products (the labels' homographies are tested against lanetorch's)."""
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    cr, sr = math.cos(roll), math.sin(roll)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cp, -sp], [0.0, sp, cp]])
    ry = np.array([[cy, 0.0, -sy], [0.0, 1.0, 0.0], [sy, 0.0, cy]])
    rz = np.array([[cr, sr, 0.0], [-sr, cr, 0.0], [0.0, 0.0, 1.0]])
    return rz @ rx @ ry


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
        self.c_white_f = tuple(float(x) for x in self.c_white)
        self._white_end = [torch.tensor(x) for x in self.c_white_f]   # lerp's end (0-d)
        self.c_yellow_f = tuple(float(x) for x in self.c_yellow)
        cs = self.cs
        # the id table over both planes' level-0 indices (the raised plane holds no lane)
        self._ids_both = torch.zeros(cs.raised_offset + cs.n, dtype=torch.uint8)
        self._ids_both[:cs.n] = cs.ids
        self._kill_lut = _kill_lut(cs.paint_lut)
        self._road_plane_range = _road_plane_range(cs, world.layout)
        self._shadow_lut = (1.0 - np.arange(256, dtype=np.float32)
                            * np.float32(world.sun.shadow_darkness / 255.0))
        self.K = camera_matrix(self.scn)
        # road (X, Z, 1) -> level-frame point (X, height, Z), as lanetorch's ground_to_image
        self._ground_basis = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, self.scn.camera.height_m],
                                       [0.0, 1.0, 0.0]])
        self.object_noise = _object_noise(self.H + self.pad, self.W + self.pad) / 510.0
        self.fine_noise = _fine_noise(self.H + self.pad, self.W + self.pad)
        light = self._light = world.sun.lighting
        world.scenery.shapes(light)
        self._mover_shapes = [car_shapes(m.car, light) for m in world.movers]
        self._condition_cars: dict = {}
        self._out = torch.empty((self.H, self.W, 3), dtype=torch.float32)
        self._planes = torch.empty((3, self.H, self.W), dtype=torch.float32)
        self.coarse_u = np.arange(0, self.W + GEOMETRY_STEP, GEOMETRY_STEP,
                                  dtype=np.float64)[None]
        self._obj = np.zeros((self.H, self.W), dtype=np.uint8)
        # per-sequence constants of the frame's small steps (the same values each frame)
        self._fog = {False: torch.tensor(look.haze_rgb), True: torch.tensor(self.fx.snow_sky)}
        self._fog_f = {k: tuple(float(x) for x in v) for k, v in self._fog.items()}
        bd = world.scenery.backdrop
        self._backdrop_tan = np.tan(np.radians(bd.height_deg))
        self._backdrop_rgb = bd.colour.astype(np.float32)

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
        """The fog's colour (3,) (made once: not to be changed in place)."""
        return self._fog[bool(spec.conditions.get("snow"))]

    def _fog_floats(self, spec: FrameSpec) -> tuple[float, float, float]:
        return self._fog_f[bool(spec.conditions.get("snow"))]

    # ------------------------------------------------------------------ render
    def _render(self, spec: FrameSpec) -> Rendered:
        scn = self.scn
        c = scn.camera
        W, H = self.W, self.H
        R = _rotation(spec.pitch, spec.yaw, spec.roll)
        Hgi = self.K @ R @ self._ground_basis
        Hig = np.linalg.inv(Hgi)
        r0, r1 = self._rows_geometry(Hig)
        horizon_row = c.cy - c.fy * math.tan(spec.pitch)
        sky_rows = self._sky_rows(horizon_row, spec)
        out = self._out          # the float image is kept between frames (no page faults)
        if r0 > 0:               # (OpenCV's resize repeats a column at half torch's cost)
            cv2.resize(sky_rows[:r0].numpy()[:, None, :], (W, r0), dst=out[:r0].numpy(),
                       interpolation=cv2.INTER_NEAREST)
        mask = torch.zeros((H, W), dtype=torch.uint8)
        paint_alpha = areas = None
        if r0 < H:
            paint_alpha, areas = self._ground(spec, Hgi, Hig, r0, r1, sky_rows, out, mask)
        self._backdrop(spec, Hig, out)
        obj = self._obj
        obj.fill(0)
        self._objects(spec, R, out, obj)
        occluded = torch.from_numpy(obj > 0)
        if c.hood_rows_px:
            occluded[H - c.hood_rows_px:] = True
        if spec.bridges:
            self._draw_bridges(spec, R, out, occluded)
        mask_np = mask.numpy()
        cv2.bitwise_and(mask_np, cv2.compare(occluded.numpy().view(np.uint8), 0, cv2.CMP_EQ),
                        dst=mask_np)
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
        if areas is not None:
            for area in areas.values():
                area.occluded = occ
        return Rendered(img, mask.numpy(), occ, paint_alpha, Hgi, areas)

    def _ground(self, spec: FrameSpec, Hgi: np.ndarray, Hig: np.ndarray, r0: int, r1: int,
                sky_rows: torch.Tensor, out: torch.Tensor, mask: torch.Tensor):
        scn, fxs, cond, world = self.scn, self.fx, spec.conditions, self.world
        c, look = scn.camera, world.look
        pose, layout = spec.pose, spec.layout
        W = self.W
        Hf = Hig.astype(np.float64)
        w_raw_band = None
        if r1 > r0:      # the horizon's band (anti-aliased below), every pixel
            # (a few rows: numpy, float32 as torch's ops on them, at a fraction of the
            # per-call cost)
            vb = self.v.numpy()[r0:r1]
            w_raw_band = (vb * np.float32(Hf[2, 1]) + np.float32(Hf[2, 2]))[:, None] \
                + (self.u.numpy() * np.float32(Hf[2, 0]))[None]
        # the road coordinates of every GEOMETRY_STEP-th column, interpolated: along a row
        # they are smooth (every 16th column: d under 2.5 mm off within 60 m, 2 cm at 150 m
        # where a pixel is 20 cm wide), and the interpolation costs a fraction of the
        # exact formulas
        cols = self.coarse_u
        vd = np.arange(r0, self.H, dtype=np.float64)[:, None]
        w = vd * Hf[2, 1] + Hf[2, 2] + cols * Hf[2, 0]
        inv_w = np.reciprocal(np.maximum(w, W_MIN, out=w), out=w)
        Q = road_affine(pose) @ Hf
        qt = vd * Q[0, 1] + Q[0, 2] + cols * Q[0, 0]
        qt *= inv_w
        qn = vd * Q[1, 1] + Q[1, 2] + cols * Q[1, 0]
        qn *= inv_w
        del inv_w, w
        k = pose.curvature_inv_m
        # across the road: d on the road plane and, beyond the kerbs (one step height per
        # road), d1 on the raised plane, which the ray meets (1 - e) of the way to the road
        e = layout.kerbs[0].height_m / c.height_m if layout.kerbs else None
        d_c, d1_c = lateral_pair(qt, qn, k, e, pose.offset_m)
        s_c = arc_only(qt, qn, k)
        cs = self.cs
        # every pixel: d as the cross-section tables' fractional index, (d - d_min) / res,
        # clamped to the tables (on the coarse columns: an interpolation stays inside);
        # beyond a kerb, where the ray meets the raised plane, d on that plane (the areas
        # below leave those pixels out, whatever their d)
        top = float(cs.n - 1)
        di_np = _interpolate_columns(np.clip(cs.to_index(d_c), 0.0, top), W, 1)
        raised = None          # (h, W) uint8, 255 where the ray meets the raised plane
        if d1_c is not None:
            # (the raised plane's index with its tables' offset: one level-0 index below)
            d1i = _interpolate_columns(np.clip(cs.to_index(d1_c), 0.0, top)
                                       + cs.raised_offset, W, 1)
            raised = cv2.bitwise_not(cv2.inRange(d1i, *self._road_plane_range))
            cv2.copyTo(d1i, raised, di_np)
            del d1i
        di = torch.from_numpy(di_np)
        rows = np.arange(r0, self.H, dtype=np.float64)
        g = Hf @ np.stack([np.full_like(rows, c.cx), rows, np.ones_like(rows)])
        z_row = g[1] / np.maximum(g[2], W_MIN)
        fw_s_row = np.abs(np.gradient(z_row)) + z_row / c.fx * abs(math.sin(pose.heading_rad))
        fw_s_row = np.maximum(fw_s_row, 1e-3)
        # lateral footprint |grad d|_1 of a pixel, one per run of GEOMETRY_STEP columns
        # (d is interpolated linearly along a run: its column step is the run's)
        fw_runs = _lateral_footprint_runs(d_c)
        # -- the cross-section: colour, paint and mask values by d (and by d on the raised
        #    plane where the ray meets it beyond a kerb); one level-0 index per pixel, the
        #    raised plane's where the ray meets it (its id table holds 0: not a lane)
        base = di.to(torch.int32)
        base_np = base.numpy()
        ids = torch.index_select(self._ids_both, 0, base.view(-1)).view(base.shape)
        # the mip level of the lateral footprint, constant along a run of columns
        cv2.add(base_np, _repeat_columns(cs.level_np(fw_runs), GEOMETRY_STEP, W), dst=base_np)
        idx = base
        albedo = [cs.lookup(idx, ch) for ch in ("r", "g", "b")]
        # along the road (dashes, textures, shading) every other column is enough
        snow, shaded, rain = (cond.get(k, 0.0) for k in ("snow", "shadow", "rain"))
        s_world = half_d = fw = None
        if cs.dash_pattern is not None or snow or shaded:
            s_world = torch.from_numpy(_interpolate_columns(s_c, W, 2)).add_(pose.s_m)
        if snow or shaded or rain:
            half_d = torch.from_numpy(_interpolate_columns(d_c, W, 2))
            fw = torch.from_numpy(_repeat_columns(fw_runs,
                                                  GEOMETRY_STEP // 2, half_d.shape[1]))
        ifw_s = torch.from_numpy((1.0 / fw_s_row).astype(np.float32))[:, None]
        white = cs.lookup(idx, "solid")
        dash_half = dash = None
        if cs.dash_pattern is not None:
            dash_half = torch.from_numpy(_dash_coverage_np(s_world.numpy(), cs.dash_pattern,
                                                           ifw_s.numpy(), fw_s_row))
            dash = cs.lookup(idx, "dash")
        yellow = cs.lookup(idx, "yellow") if cs.has_yellow else None
        del idx
        # -- textures, every other column (the texels are wider than two pixels up close,
        #    and far away the mip level is one up): grain, wear, surface, shadow
        #    (texel maps interpolated from the exact columns like s and d, one OpenCV
        #    remap per run of rows at one mip level; the channels through tables)
        fp = self._footprint_rows(z_row, fw_s_row)
        wtex = self.wtex
        wlev = wtex.level_for_footprint(2.0 * fp)
        per_texel = ((1.0 / wtex.texel_m) / 2.0 ** wlev)[:, None]
        texels = wtex.sample_maps(
            _interpolate_columns((s_c + pose.s_m % wtex.period_s_m) * per_texel - 0.5, W, 2),
            _interpolate_columns((d_c + wtex.d_origin_m) * per_texel - 0.5, W, 2), wlev)
        grain, wear, surf, shadow = cv2.split(texels)
        del texels
        half_s = s_world
        # (each surface's grain amplitude and texture weight are baked into the texture)
        # shade = (1 + (grain - 128) fade) (surface / 128) (1 - shadow darkness / 255)
        fade = self._grain_fade(z_row, fw_s_row)[:, None] / GRAIN_SCALE
        hz = self._haze_rows(spec, z_row)
        # (1 - haze) per row scales the shade (not under snow, which fogs the colour, nor
        # under rain, which darkens the shade first): folded into the grain's row terms
        haze_in_shade = hz is not None and not snow and not rain
        keep = (1.0 - hz.numpy())[:, None] if haze_in_shade else np.float32(1.0)
        # (numpy and OpenCV: on these half-width planes torch's per-call cost is a share)
        shade_np = grain.astype(np.float32)
        shade_np *= fade * keep
        shade_np += keep - 128.0 * fade * keep
        cv2.multiply(shade_np, cv2.LUT(surf, _SURFACE_LUT), dst=shade_np)
        cv2.multiply(shade_np, cv2.LUT(shadow, self._shadow_lut), dst=shade_np)
        shade = torch.from_numpy(shade_np)
        del grain, surf, shadow
        # -- paint wear (the world's and the worn condition's) and snow cover
        worn = cond.get("worn", 0.0)
        # (worn:k asks for at least the condition's wear: the world may have more)
        fade_p = max(look.paint_fade, fxs.worn_fade * worn)
        patchy = max(look.paint_patchy, fxs.worn_patchy * worn)
        alpha = None
        if fade_p > 0 or patchy > 0:
            alpha = torch.from_numpy(cv2.LUT(wear, np.clip(
                np.arange(256, dtype=np.float32) * np.float32(-patchy / 255.0)
                + np.float32(1.0 - fade_p), 0.0, 1.0)))
        del wear
        soft = None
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
            del packed, cover
        road = None
        if shaded or rain:
            road = self._road_cover(layout, half_d, fw, raised, step=2)
            if shaded:
                self._shadows(spec, s_world, half_d, ifw_s, shade, layout)
            if rain:
                shade.sub_(road * (fxs.rain_wet_darkening * min(cond["rain"], 1.0)))
        if hz is not None and not snow and not haze_in_shade:
            # (1 - haze) per row, on the half columns before they are doubled
            shade.mul_(torch.sub(1.0, hz)[:, None])
        shade = _double_columns(shade, W)
        # the ground's speckle finer than its texels (asphalt aggregate, grass blades):
        # image-space noise, fixed per release, at a random offset per frame
        oy, ox = (int(v) for v in spec.rng.integers(0, self.pad, 2))
        shade.addcmul_(shade, self.fine_noise[oy + r0:oy + self.H, ox:ox + W],
                       value=world.photometric.fine_texture)
        # -- the mask: ids from the table; dashed paint only on the dashes, worn or snowed
        #    paint not at all; kerbs (and everything else) unaffected (the conditions every
        #    other column, like the dashes and the wear they test): the id and the two
        #    conditions as bits of one byte, through a table
        ground_mask = mask[r0:].numpy()
        if alpha is None and dash_half is None:
            ground_mask[:] = ids.numpy()
        else:
            code = np.zeros(dash_half.shape if alpha is None else alpha.shape, np.uint8)
            if alpha is not None:
                np.bitwise_and(cv2.compare(alpha.numpy(), fxs.paint_visible_alpha,
                                           cv2.CMP_LT), _FADED, out=code)
            if dash_half is not None:
                gap = cv2.compare(dash_half.numpy(), 0.5, cv2.CMP_LT)
                np.bitwise_or(code, np.bitwise_and(gap, _IN_GAP, out=gap), out=code)
            cv2.LUT(cv2.bitwise_or(ids.numpy(), _double_columns_np(code, W)), self._kill_lut,
                    dst=ground_mask)
        # -- paint cover (white and yellow never overlap), times the paint left
        if alpha is not None:
            alpha_full = _double_columns(alpha, W)
            white.mul_(alpha_full)
            if dash is not None:
                white.addcmul_(dash, _double_columns(dash_half.mul_(alpha), W))
            if yellow is not None:
                yellow.mul_(alpha_full)
            del alpha_full
        elif dash is not None:
            white.addcmul_(dash, _double_columns(dash_half, W))
        del dash
        if snow:
            road = self._road_cover(layout, _double_columns(half_d, W),
                                    _double_columns(fw, W), raised)
        # -- colour, planar: (albedo (1 - paint) + paint colour) * shade (* (1 - haze) +
        #    haze colour); with yellow paint as albedo * K + white colour * W' + yellow
        #    colour * Y' (W' = white * shade, Y' = yellow * shade, K = shade - W' - Y')
        rgb = out[r0:]
        planes = self._planes[:, :rgb.shape[0]]
        cw, cy = self.c_white_f, self.c_yellow_f
        if snow:
            keep = torch.sub(1.0, white)
            if yellow is not None:
                keep.sub_(yellow)
            for ch in range(3):
                a = albedo[ch].mul_(keep).add_(white, alpha=cw[ch])
                if yellow is not None:
                    a.add_(yellow, alpha=cy[ch])
                torch.mul(a, shade, out=planes[ch])
            _merge_planes(planes, rgb)
            soft = _double_columns(soft, W)
            self._snow(spec, soft, _double_columns(half_d, W), road, layout, shade, rgb)
            if hz is not None:
                far = self._fog_colour(spec)
                rgb.mul_(torch.sub(1.0, hz)[:, None, None]).add_(hz[:, None, None] * far)
        elif yellow is None:
            # one paint colour: (albedo + white (paint colour - albedo)) * shade + haze
            far = self._fog_floats(spec) if hz is not None else None
            hz_np = None if hz is None else hz.numpy()    # (h,): numpy's per-call cost
            for ch in range(3):
                p = torch.lerp(albedo[ch], self._white_end[ch], white, out=planes[ch])
                if far is not None:
                    hzf = torch.from_numpy(hz_np * np.float32(far[ch]))[:, None]
                    torch.addcmul(hzf, p, shade, out=p)
                else:
                    p.mul_(shade)
            _merge_planes(planes, rgb)
        else:
            wt = white.mul_(shade)
            kk = torch.sub(shade, wt)
            yt = yellow.mul_(shade)
            kk.sub_(yt)
            far = self._fog_floats(spec) if hz is not None else None
            hz_np = None if hz is None else hz.numpy()    # (h,): numpy's per-call cost
            for ch in range(3):
                p = planes[ch]
                if far is not None:
                    hzf = torch.from_numpy(hz_np * np.float32(far[ch]))[:, None]
                    torch.addcmul(hzf, albedo[ch], kk, out=p)
                else:
                    torch.mul(albedo[ch], kk, out=p)
                p.add_(wt, alpha=cw[ch])
                p.add_(yt, alpha=cy[ch])
            _merge_planes(planes, rgb)
        del albedo, white, yellow
        # -- anti-aliased horizon
        gcov = None
        if w_raw_band is not None:
            grad = abs(float(Hf[2, 0])) + abs(float(Hf[2, 1]))
            gcov = w_raw_band
            gcov *= np.float32(1.0 / grad)
            gcov += np.float32(0.5)
            np.clip(gcov, 0.0, 1.0, out=gcov)
            nb = gcov.shape[0]
            band = rgb.numpy()[:nb]
            sky_b = sky_rows.numpy()[r0:r0 + nb][:, None, :]
            band -= sky_b
            band *= gcov[..., None]
            band += sky_b
            mask.numpy()[r0:r0 + nb][gcov < 0.5] = 0
        # -- the ego lane's and the road's areas (on the road plane), made on demand
        left = [b for b in layout.boundaries if b.role == "ego_left"]
        right = [b for b in layout.boundaries if b.role == "ego_right"]
        ti = cs.to_index
        areas = {"road": _LateralArea(di, raised, gcov, r0, (self.H, self.W),
                                      ti(layout.asphalt_left_m), ti(layout.asphalt_right_m))}
        if left and right:
            areas["ego"] = _LateralArea(di, raised, gcov, r0, (self.H, self.W),
                                        ti(left[0].offset_m), ti(right[0].offset_m))
        return (None if alpha is None else _HalfColumns(alpha, r0, (self.H, self.W))), areas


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
        top = hor - c.fy * self._backdrop_tan[idx]
        r_a = int(np.clip(np.floor(top.min()), 0, self.H))
        r_b = int(np.clip(np.ceil(hor.max()) + 1, 0, self.H))
        if r_b <= r_a:
            return
        rows = np.arange(r_a, r_b, dtype=np.float32)[:, None]
        cov = np.clip(rows - (top.astype(np.float32) - np.float32(0.5)), 0.0, 1.0)
        cov *= np.clip((hor.astype(np.float32) + np.float32(0.5)) - rows, 0.0, 1.0)
        colour = torch.from_numpy(self._backdrop_rgb[idx])[None]
        if spec.conditions.get("snow"):
            colour = colour.lerp(self._fog_colour(spec), 0.55 * min(spec.conditions["snow"], 1))
        # band += cov (colour - band), in OpenCV (no broadcasting: a third of the cost)
        band = out[r_a:r_b].numpy()
        diff = cv2.subtract(cv2.repeat(colour.numpy(), r_b - r_a, 1), band)
        cv2.multiply(diff, cv2.cvtColor(cov, cv2.COLOR_GRAY2RGB), dst=diff)
        cv2.add(band, diff, dst=band)

    def _objects(self, spec: FrameSpec, R: np.ndarray, out: torch.Tensor,
                 obj: np.ndarray) -> None:
        """Scenery, traffic and the ``vehicles`` condition's cars; wires; object texture."""
        world, pose = self.world, spec.pose
        light = self._light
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
        (a, b, c0, c1), parts = draw(placed, img, obj, pose, self.scn.camera.height_m,
                                     self.K, R, haze=self._haze_fn(spec),
                                     horizon_row=horizon - 40.0)
        wires, keep = world.scenery.wire_points(pose.s_m)
        if len(wires):
            # all wires at once; a wire with a point nearer than 1 m is left out
            x, z = road_to_ground(wires[..., 0], wires[..., 1], pose)
            # (one (7 n, 3) product each: numpy's stacked product calls BLAS once per wire;
            # the same values)
            P = np.stack([x, self.scn.camera.height_m - wires[..., 2], z], axis=-1)
            P = (P.reshape(-1, 3) @ R.T).reshape(P.shape)
            near = np.where(keep, P[..., 2], np.inf).min(axis=1) < 1.0
            q = (P.reshape(-1, 3) @ self.K.T).reshape(P.shape)
            with np.errstate(divide="ignore", invalid="ignore"):    # (points left out)
                uv = np.rint(q[..., :2] / q[..., 2:3] * 16).astype(np.int32)
            lines = [u[k] for u, k, n in zip(uv, keep, near, strict=True) if not n]
            if lines:
                cv2.polylines(img, lines, False, (42.0, 42.0, 44.0), 1, cv2.LINE_8, 4)
        if b > a and c1 > c0:
            # foliage texture: out *= 1 + amp * noise where the foliage is (elsewhere the
            # factor is exactly 1: only the boxes that hold foliage are multiplied)
            oy, ox = (int(v) for v in spec.rng.integers(0, self.pad, 2))
            noise = self.object_noise.numpy()
            for a, b, c0, c1 in parts:
                amp = cv2.LUT(obj[a:b, c0:c1], _MATERIAL_LUT_F)
                cv2.multiply(amp, noise[oy + a:oy + b, ox + c0:ox + c1], dst=amp)
                amp += np.float32(1.0)
                box = img[a:b, c0:c1]      # (OpenCV: a third of torch's broadcast multiply)
                cv2.multiply(box, cv2.cvtColor(amp, cv2.COLOR_GRAY2RGB), dst=box)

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
            road.masked_fill_(torch.from_numpy(raised[:, ::step] > 0), 0.0)
        return road

    def _haze_fn(self, spec: FrameSpec):
        k, dist = self._haze_params(spec)
        if k <= 0:
            return None
        return k, dist, self._fog_floats(spec)


# material code -> texture amplitude in 1/510 steps (cv2.LUT works on uint8)
_MATERIAL_LUT = np.zeros(256, dtype=np.uint8)
_MATERIAL_LUT[:len(MATERIAL_TEXTURE)] = np.rint(np.asarray(MATERIAL_TEXTURE) * 510.0)
_MATERIAL_LUT_F = _MATERIAL_LUT.astype(np.float32)     # the same steps, straight to float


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
        inside = ((self.d > self.left_m) & (self.d < self.right_m)).numpy()
        if self.raised is not None:
            inside &= self.raised == 0
        out = np.zeros(self.shape, dtype=bool)
        out[self.r0:] = inside
        if self.gcov is not None:
            out[self.r0:self.r0 + self.gcov.shape[0]] &= self.gcov >= 0.5
        if self.occluded is not None:
            out &= ~self.occluded
        return out if dtype is None else out.astype(dtype)


def _double_columns(x: torch.Tensor, width: int) -> torch.Tensor:
    """(h, width / 2) sampled every other column -> (h, width), each value twice
    (OpenCV's nearest-neighbour resize: the fastest way on one core)."""
    return torch.from_numpy(_double_columns_np(x.contiguous().numpy(), width))


def _double_columns_np(x: np.ndarray, width: int) -> np.ndarray:
    if width == 2 * x.shape[1] and x.flags.c_contiguous:
        # (h, w) -> (h, w, 2), each value twice, is the (h, 2 w) image: OpenCV's merge
        # copies at a fraction of the resize's cost (uint8: a sixth)
        return cv2.merge([x, x]).reshape(x.shape[0], width)
    return cv2.resize(x, (width, x.shape[0]), interpolation=cv2.INTER_NEAREST)


def _merge_planes(planes: torch.Tensor, rgb: torch.Tensor) -> None:
    """(3, h, w) planes -> the (h, w, 3) contiguous image ``rgb``, in place (OpenCV's
    merge interleaves at about half the cost of a permuted copy)."""
    dst = rgb.numpy()
    got = cv2.merge([planes[0].numpy(), planes[1].numpy(), planes[2].numpy()], dst=dst)
    if got is not dst and got.ctypes.data != dst.ctypes.data:   # pragma: no cover
        rgb.copy_(torch.from_numpy(got))


# the world texture's surface channel (128: none) as a shading factor
_SURFACE_LUT = np.arange(256, dtype=np.float32) / np.float32(128.0)

# the mask's conditions as bits above a lane id (ids < 64): paint worn or snowed away, the
# gap between dashes
_FADED, _IN_GAP = 64, 128


def _kill_lut(paint_lut: np.ndarray) -> np.ndarray:
    """Table (256,) uint8: ``id | _FADED | _IN_GAP`` bits -> the mask value (the id, or 0
    where solid paint (kind 1) is faded or dashed paint (kind 2) faded or in a gap)."""
    v = np.arange(256)
    ident = v & 63
    kind = paint_lut[ident]
    faded, gap = (v & _FADED) > 0, (v & _IN_GAP) > 0
    kill = ((kind == 1) & faded) | ((kind == 2) & (faded | gap))
    return np.where(kill, 0, ident).astype(np.uint8)


def _road_plane_range(cs: CrossSection, layout) -> tuple[float, float]:
    """Bounds for ``cv2.inRange`` on the raised plane's float32 index (plus the raised
    tables' offset): a ray stays on the road plane strictly between the kerbs
    (``d1 > left kerb``, ``d1 < right kerb``)."""
    if max(int(cs.ids.max()), int(np.max(np.nonzero(cs.paint_lut)[0], initial=0))) >= 64:
        raise ValueError("the varied renderer packs lane ids below 64")
    big = float(np.finfo(np.float32).max)
    lo, hi = -big, big
    for kerb in layout.kerbs:
        kb = np.float32(cs.to_index(kerb.offset_m) + cs.raised_offset)
        if kerb.side > 0:
            hi = min(hi, float(np.nextafter(kb, np.float32(-np.inf))))
        else:
            lo = max(lo, float(np.nextafter(kb, np.float32(np.inf))))
    return lo, hi


class _HalfColumns:
    """The paint left after wear and snow, (H, W) float32 as the labels index it
    (``a[rows, cols]``), kept as it was computed: every other column below row ``r0``,
    1 above."""

    def __init__(self, half: torch.Tensor, r0: int, shape: tuple[int, int]):
        self.half, self.r0, self.shape = half.numpy(), r0, shape

    def __getitem__(self, key):
        iy, ix = (np.asarray(k) for k in key)
        ground = iy >= self.r0
        vals = self.half[np.where(ground, iy - self.r0, 0), ix // 2]
        return np.where(ground, vals, np.float32(1.0))

    def __array__(self, dtype=None, copy=None):
        out = np.ones(self.shape, dtype=np.float32)
        out[self.r0:] = _double_columns_np(self.half, self.shape[1])
        return out if dtype is None else out.astype(dtype)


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


def _lateral_footprint_runs(d_c: np.ndarray) -> np.ndarray:
    """Lateral footprint ``|grad d|_1`` (metres, (h, n - 1) float32) of the pixels of each
    run of GEOMETRY_STEP columns from ``d_c`` (h, n) at the runs' end columns: the run's
    column step plus the mean of its ends' row steps (the last row repeats the one
    above)."""
    d_c = d_c.astype(np.float32)      # (it only chooses mip levels)
    fw = np.abs(np.diff(d_c, axis=1))
    fw *= np.float32(1.0 / GEOMETRY_STEP)
    if d_c.shape[0] > 1:
        dv = np.empty_like(d_c)
        np.subtract(d_c[1:], d_c[:-1], out=dv[:-1])
        dv[-1] = dv[-2]
        np.abs(dv, out=dv)
        fw += np.float32(0.5) * (dv[:, :-1] + dv[:, 1:])
    return np.maximum(fw, np.float32(1e-4), out=fw)


def _repeat_columns(x: np.ndarray, times: int, width: int) -> np.ndarray:
    """(h, n) -> (h, width) view, each column ``times`` times (OpenCV's nearest resize by
    an exact factor; ``width`` <= n times)."""
    return cv2.resize(x, (x.shape[1] * times, x.shape[0]),
                      interpolation=cv2.INTER_NEAREST)[:, :width]


def _dash_coverage_np(s_world: np.ndarray, m, ifw_s: np.ndarray,
                      fw_s_row: np.ndarray) -> np.ndarray:
    """:meth:`Renderer._dash_coverage` in numpy (float32 (h, w) from ``s_world`` (h, w) and
    ``ifw_s`` (h, 1)): the same steps, at a fraction of torch's per-call cost."""
    period = m.dash_m + m.gap_m
    start = m.phase_m + m.dash_m / 2 - 0.5 * period
    psi = s_world - np.float32(start - 1000.0 * period)
    psi *= np.float32(1.0 / period)
    psi -= np.floor(psi)                      # (positive: frac)
    psi -= np.float32(0.5)
    np.abs(psi, out=psi)
    psi *= np.float32(-period)
    psi += np.float32(m.dash_m / 2)
    psi *= ifw_s
    psi += np.float32(0.5)
    cov = np.clip(psi, 0.0, 1.0, out=psi)
    far = np.clip(fw_s_row / period * 2.0 - 1.0, 0.0, 1.0)
    if far.max() > 0:
        k = far.astype(np.float32)[:, None]
        cov *= 1.0 - k
        cov += k * np.float32(m.dash_m / period)
    return cov
