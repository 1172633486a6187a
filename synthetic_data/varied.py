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
from synthetic_data.primitives import MATERIAL_TEXTURE, Batch
from synthetic_data.renderer import (
    W_MIN,
    FrameSpec,
    Rendered,
    Renderer,
    camera_matrix,
    ground_to_image,
    rotation,
)
from synthetic_data.road import local_to_road, road_affine, road_to_ground
from synthetic_data.scenarios import Scenario
from synthetic_data.textures import GroundTexture, fractal_noise, make_world_texture
from synthetic_data.traffic import Car, emit_car, movers_at
from synthetic_data.world import World


def lateral_only(qt: torch.Tensor, qn: torch.Tensor, k: float) -> torch.Tensor:
    """``d`` of :func:`~synthetic_data.road.local_to_road` without ``s`` (consumes qn)."""
    if k == 0.0:
        return qn
    r2 = torch.mul(qn, qn).addcmul_(qt, qt)
    den = torch.mul(r2, k * k).add_(qn, alpha=-2.0 * k).add_(1.0).sqrt_().add_(1.0)
    return r2.mul_(-k).add_(qn, alpha=2.0).div_(den)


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
        self.cs = CrossSection(world.layout, look.surfaces)
        rng = np.random.default_rng(world.texture_seed)
        shadows = world.scenery.shadows(world.sun.shadow_offset_per_m)
        self.wtex = make_world_texture(world.layout, look, shadows, rng, self.TEXTURE_SEED)
        c = self.scn.camera
        self.response = CameraResponse(world.photometric, c.image_size, c.cx, c.cy)
        self.c_white = torch.tensor(look.white)
        self.c_yellow = torch.tensor(look.yellow)
        self.K = camera_matrix(self.scn)
        self.object_noise = _object_noise(self.H + self.pad, self.W + self.pad)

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
        out = torch.empty((H, W, 3), dtype=torch.float32)
        out[:r0] = sky_rows[:r0, None, :]
        mask = torch.zeros((H, W), dtype=torch.uint8)
        alpha_full = ego = None
        if r0 < H:
            alpha_full, ego = self._ground(spec, Hgi, Hig, r0, r1, sky_rows, out, mask)
        self._backdrop(spec, Hig, out)
        obj = np.zeros((H, W), dtype=np.uint8)
        self._objects(spec, R, out, obj)
        occluded = torch.from_numpy(obj > 0)
        if c.hood_rows_px:
            occluded[H - c.hood_rows_px:] = True
        if spec.bridges:
            self._draw_bridges(spec, R, out, occluded)
        mask.masked_fill_(occluded, 0)
        self._post_conditions(spec, out, horizon_row)
        sigma = math.sqrt(self.world.photometric.noise_sigma ** 2
                          + (spec.conditions.get("gaussian_noise", 0.0)
                             * self.fx.gaussian_sigma) ** 2)
        oy, ox = (int(v) for v in spec.rng.integers(0, self.pad, 2))
        img = self.response.apply(out, self._noise(sigma)[oy:oy + H, ox:ox + W])
        if spec.conditions.get("salt_pepper"):
            rng = spec.rng
            n = int(self.fx.salt_pepper_fraction * min(spec.conditions["salt_pepper"], 2.0)
                    * H * W)
            idx = rng.integers(0, H * W, n)
            img.reshape(-1, 3)[idx] = ((rng.random(n) < 0.5) * 255).astype(np.uint8)[:, None]
        occ = occluded.numpy()
        if ego is not None:
            ego &= ~occ
        return Rendered(img, mask.numpy(), occ, None if alpha_full is None else
                        alpha_full.numpy(), Hgi, ego)

    def _ground(self, spec: FrameSpec, Hgi: np.ndarray, Hig: np.ndarray, r0: int, r1: int,
                sky_rows: torch.Tensor, out: torch.Tensor, mask: torch.Tensor):
        scn, fxs, cond, world = self.scn, self.fx, spec.conditions, self.world
        c, look = scn.camera, world.look
        pose, layout = spec.pose, spec.layout
        v = self.v[r0:]
        Hf = Hig.astype(np.float64)
        w = (v * float(Hf[2, 1]) + float(Hf[2, 2]))[:, None] + (self.u * float(Hf[2, 0]))[None]
        w_raw_band = w[: max(r1 - r0, 0)].clone() if r1 > r0 else None
        inv_w = w.clamp_(min=W_MIN).reciprocal_()
        Q = road_affine(pose) @ Hf
        qt = ((v * float(Q[0, 1]) + float(Q[0, 2]))[:, None]
              + (self.u * float(Q[0, 0]))[None]).mul_(inv_w)
        qn = ((v * float(Q[1, 1]) + float(Q[1, 2]))[:, None]
              + (self.u * float(Q[1, 0]))[None]).mul_(inv_w)
        del inv_w
        k = pose.curvature_inv_m
        # the raised plane beyond each kerb: the ray meets it (1 - e) of the way to the road
        raised_d = {}
        for kerb in layout.kerbs:
            e = kerb.height_m / c.height_m
            if e not in raised_d:
                qt1 = torch.mul(qt, 1.0 - e)
                qn1 = torch.mul(qn, 1.0 - e).add_(e * pose.offset_m)
                raised_d[e] = lateral_only(qt1, qn1, k)
        s, d = local_to_road(qt, qn, k)
        col = np.array([c.cx, 0.0])
        rows = np.arange(r0, self.H, dtype=np.float64)
        pts = np.stack([np.full_like(rows, col[0]), rows, np.ones_like(rows)])
        g = Hf @ pts
        wz = np.maximum(g[2], W_MIN)
        z_row = g[1] / wz
        fw_s_row = np.abs(np.gradient(z_row)) + z_row / c.fx * abs(math.sin(pose.heading_rad))
        fw_s_row = np.maximum(fw_s_row, 1e-3)
        fw = torch.empty_like(d)
        fw[:, :-1] = d[:, 1:] - d[:, :-1]
        fw[:, -1] = fw[:, -2]
        fw.abs_()
        dv = torch.empty_like(d)
        dv[:-1] = d[1:] - d[:-1]
        dv[-1] = dv[-2]
        fw.add_(dv.abs_())
        del dv
        fw.clamp_(min=1e-4)
        ifw = torch.reciprocal(fw)
        # -- cross-section lookup: road plane, raised plane beyond kerbs, kerb faces
        lv = self.cs.level(fw)
        idx = self.cs.index(d, fw, lv)
        face = None
        raised_any = None
        kerb_masks = []
        for kerb in layout.kerbs:
            d1 = raised_d[kerb.height_m / c.height_m]
            kb = kerb.offset_m
            if kerb.side > 0:
                raised = d1 >= kb
                c0 = torch.sub(d, kb).mul_(ifw).add_(0.5).clamp_(0.0, 1.0)
                c1 = torch.sub(d1, kb).mul_(ifw).add_(0.5).clamp_(0.0, 1.0)
                kmask = (d >= torch.sub(kb, fw)) & ~raised
            else:
                raised = d1 <= kb
                c0 = torch.sub(kb, d).mul_(ifw).add_(0.5).clamp_(0.0, 1.0)
                c1 = torch.sub(kb, d1).mul_(ifw).add_(0.5).clamp_(0.0, 1.0)
                kmask = (d <= torch.add(fw, kb)) & ~raised
            kerb_masks.append((kerb, kmask))
            ridx = self.cs.index(d1, fw, lv, raised=True)
            idx = torch.where(raised, ridx, idx)
            # brightness of the face relative to the lit road (the sun's side)
            ff = look.face_factor[0] if kerb.side < 0 else look.face_factor[1]
            fc = c0.sub_(c1).clamp_(0.0, 1.0).mul_(ff - 1.0)
            face = fc if face is None else face.add_(fc)
            raised_any = raised if raised_any is None else raised_any.logical_or_(raised)
        albedo = [self.cs.lookup(idx, ch) for ch in ("r", "g", "b")]
        grain_w = self.cs.lookup(idx, "grain")
        feat_w = self.cs.lookup(idx, "features")
        detail_w = self.cs.lookup(idx, "detail")
        del idx, lv
        # -- markings (the plain renderer's analytic coverage)
        D = d * ifw
        s_world = s.add_(pose.s_m)
        paint: dict[str, torch.Tensor] = {}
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
        del D, a_cache, dash_cache
        # -- textures: grain / wear / snow / ruts (scaled per sequence) and the world tile
        z_mip = z_row
        level_rows = torch.from_numpy(self.tex.level_for_footprint(
            self._footprint_rows(z_mip, fw_s_row) / look.grain_scale))[:, None]
        period = self.tex.period_s_m * look.grain_scale
        s_tex = torch.sub(s_world, math.floor(pose.s_m / period) * period).mul_(
            1.0 / look.grain_scale)
        d_tex = torch.mul(d, 1.0 / look.grain_scale)
        packed = self.tex.sample(s_tex, d_tex, level_rows)
        fade = self._grain_fade(z_row, fw_s_row)[:, None] / 0.16
        grain = torch.bitwise_and(packed, 255).to(torch.float32)
        grain.mul_(torch.from_numpy(fade / 255.0)).sub_(torch.from_numpy(fade * 0.5))
        wlev = torch.from_numpy(self.wtex.level_for_footprint(
            self._footprint_rows(z_row, fw_s_row)))[:, None]
        wp = self.wtex.sample(s_world, d, wlev)
        # -- paint wear (the world's and the worn condition's) and snow cover
        worn = cond.get("worn", 0.0)
        snow = cond.get("snow", 0.0)
        fade_p = look.paint_fade + fxs.worn_fade * worn
        patchy = look.paint_patchy + fxs.worn_patchy * worn
        alpha = None
        if fade_p > 0 or patchy > 0:
            wear = GroundTexture.channel(packed, 1)
            alpha = wear.mul_(-patchy).add_(1.0 - fade_p).clamp_(0.0, 1.0)
        if snow:
            cover = GroundTexture.channel(packed, 2)
            paint_keep = cover.mul(-fxs.snow_paint_cover * min(snow, 1.0) * 1.6).add_(
                1.0 + 0.3 * fxs.snow_paint_cover * min(snow, 1.0)).clamp_(0.0, 1.0)
            alpha = paint_keep if alpha is None else alpha.mul_(paint_keep)
        if alpha is not None:
            for cv in paint.values():
                cv.mul_(alpha)
            mask[r0:].masked_fill_(alpha < fxs.paint_visible_alpha, 0)
        # kerbs after the paint's wear: a kerb does not fade
        for kerb, kmask in kerb_masks:
            mask[r0:].masked_fill_(kmask, kerb.id)
        # -- shading
        shade = grain.mul_(grain_w).add_(1.0)
        feat = torch.bitwise_and(wp, 255).to(torch.float32).sub_(128.0).mul_(1.0 / 128.0)
        shade.addcmul_(shade, feat.mul_(feat_w))
        det = torch.bitwise_right_shift(wp, 16).bitwise_and_(255).to(torch.float32)
        det.sub_(128.0).mul_(1.0 / 128.0)
        shade.addcmul_(shade, det.mul_(detail_w))
        shadow = torch.bitwise_right_shift(wp, 8).bitwise_and_(255).to(torch.float32)
        shade.mul_(shadow.mul_(-world.sun.shadow_darkness / 255.0).add_(1.0))
        del feat, det, shadow, grain_w, feat_w, detail_w
        if face is not None:
            shade.mul_(face.add_(1.0))
        road = None
        if cond.get("shadow") or cond.get("rain") or snow:
            mid = 0.5 * (layout.asphalt_left_m + layout.asphalt_right_m)
            half = 0.5 * (layout.asphalt_right_m - layout.asphalt_left_m)
            road = torch.sub(d, mid).abs_().mul_(-1.0).add_(half).mul_(ifw).add_(0.5)
            road.clamp_(0.0, 1.0)
            if raised_any is not None:
                road.masked_fill_(raised_any, 0.0)
        if cond.get("shadow"):
            self._shadows(spec, s_world, d, ifw_s, shade, layout)
        if cond.get("rain"):
            shade.sub_(road * (fxs.rain_wet_darkening * min(cond["rain"], 1.0)))
        hz = self._haze_rows(spec, z_row)
        # -- colour, planar: (albedo + paint) * shade (* (1 - haze) + haze colour)
        colours = {"white": self.c_white, "yellow": self.c_yellow}
        planes = []
        for ch in range(3):
            a = albedo[ch]
            for name, cv in paint.items():
                # a + cov * (paint - a)
                a.addcmul_(cv, torch.sub(float(colours[name][ch]), a))
            planes.append(a)
        rgb = out[r0:]
        if snow:
            for ch in range(3):
                planes[ch].mul_(shade)
                rgb[..., ch] = planes[ch]
            soft = self.tex.sample(s_tex, d_tex, (level_rows + 2).clamp_(
                max=self.tex.n_levels - 1))
            self._snow(spec, soft, d, road, layout, shade, rgb)
            if hz is not None:
                far = self._fog_colour(spec)
                rgb.mul_(torch.sub(1.0, hz)[:, None, None]).add_(hz[:, None, None] * far)
        else:
            if hz is not None:
                shade.mul_(torch.sub(1.0, hz)[:, None])
                far = self._fog_colour(spec)
            for ch in range(3):
                p = planes[ch].mul_(shade)
                if hz is not None:
                    p.add_(hz[:, None] * float(far[ch]))
                rgb[..., ch] = p
        # -- anti-aliased horizon
        if w_raw_band is not None:
            grad = abs(float(Hf[2, 0])) + abs(float(Hf[2, 1]))
            gcov = w_raw_band.mul_(1.0 / grad).add_(0.5).clamp_(0.0, 1.0)
            band = rgb[: gcov.shape[0]]
            sky_b = sky_rows[r0:r0 + gcov.shape[0]][:, None, :]
            band.sub_(sky_b).mul_(gcov[..., None]).add_(sky_b)
            mask[r0:r0 + gcov.shape[0]].masked_fill_(gcov < 0.5, 0)
        # -- the ego lane's area: between its borders, on the road plane
        ego = None
        left = [b for b in layout.boundaries if b.role == "ego_left"]
        right = [b for b in layout.boundaries if b.role == "ego_right"]
        if left and right:
            inside = (d > left[0].offset_m) & (d < right[0].offset_m)
            if raised_any is not None:
                inside &= ~raised_any
            ego = np.zeros((self.H, self.W), dtype=bool)
            ego[r0:] = inside.numpy()
            if w_raw_band is not None:
                ego[r0:r0 + gcov.shape[0]] &= (gcov >= 0.5).numpy()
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
        batch = Batch(pose.offset_m, self.scn.camera.height_m, world.sun.lighting)
        world.scenery.emit(batch, pose.s_m)
        for rel, d, car in movers_at(list(world.movers), spec.time_s, self.ego_speed_mps):
            if abs(d - pose.offset_m) < 1.6 and -car.length_m - 3.0 < rel < 4.0:
                continue           # never inside the ego vehicle
            if -car.length_m - 10.0 < rel < 160.0:
                emit_car(batch, rel, d, car)
        for veh in spec.vehicles:        # the vehicles condition
            rel = veh.s_m - pose.s_m
            if 3.0 < rel < 120.0:
                kind = "truck" if veh.height_m > 3.0 else "car"
                emit_car(batch, rel, veh.d_m, Car(kind, 12.0 if kind == "truck" else 4.5,
                                                  veh.width_m, veh.height_m, veh.colour))
        img = out.numpy()
        batch.draw(img, obj, pose, self.K, R, haze=self._haze_fn(spec))
        for line in world.scenery.wire_lines(pose.s_m):
            x, z = road_to_ground(line[:, 0], line[:, 1], pose)
            P = np.stack([x, self.scn.camera.height_m - line[:, 2], z], axis=1) @ R.T
            if P[:, 2].min() < 1.0:
                continue
            q = P @ self.K.T
            uv = np.rint(q[:, :2] / q[:, 2:3] * 16).astype(np.int32)
            cv2.polylines(img, [uv], False, (42.0, 42.0, 44.0), 1, cv2.LINE_8, 4)
        rows = np.nonzero(obj.any(axis=1))[0]
        if len(rows):
            a, b = int(rows[0]), int(rows[-1]) + 1
            amp = torch.from_numpy(_MATERIAL_AMP[obj[a:b]])
            oy, ox = (int(v) for v in spec.rng.integers(0, self.pad, 2))
            tex = self.object_noise[oy + a:oy + b, ox:ox + self.W]
            out[a:b].mul_(amp.mul_(tex).add_(1.0)[..., None])

    def _haze_fn(self, spec: FrameSpec):
        k, dist = self._haze_params(spec)
        fog = tuple(float(v) for v in self._fog_colour(spec))
        if k <= 0:
            return None

        def haze(z_m: float):
            return k * (1.0 - math.exp(-max(z_m, 0.0) / dist)), fog
        return haze


_MATERIAL_AMP = np.asarray(MATERIAL_TEXTURE, dtype=np.float32)


def _object_noise(h: int, w: int) -> torch.Tensor:
    """Image-space texture for objects (foliage, facades), unit-ish std, fixed per release."""
    rng = np.random.default_rng(Renderer.TEXTURE_SEED + 5)
    hh, ww = 1 << int(math.ceil(math.log2(h))), 1 << int(math.ceil(math.log2(w)))
    n = fractal_noise(rng, (hh, ww), 1.0, (1.0, 3.0, 9.0), (1.0, 0.8, 0.5))
    return torch.from_numpy(np.clip(n[:h, :w], -2.5, 2.5).astype(np.float32))
