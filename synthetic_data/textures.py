"""Procedural, periodic ground textures with mip levels (no image files are read).

A :class:`GroundTexture` is a tile over road coordinates (``s`` along the road, ``d``
across it) that repeats in both directions. Up to four 8-bit channels are packed into one
int32 per texel so a single gather per pixel fetches all of them. Level ``l`` of the mip
stack is the tile low-passed to ``2**l`` texels, so far-away ground (many texels per pixel)
does not sparkle.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np
import torch


def fractal_noise(rng: np.random.Generator, shape: tuple[int, int], texel_m: float,
                  scales_m: tuple[float, ...], weights: tuple[float, ...],
                  anisotropy: float = 1.0) -> np.ndarray:
    """Periodic noise (shape) with unit std: a sum of band-limited octaves.

    ``scales_m`` are feature sizes in metres; ``anisotropy`` > 1 stretches features along
    the first axis (along the road).
    """
    white = rng.standard_normal(shape)
    spec = np.fft.rfft2(white)
    fs = np.fft.fftfreq(shape[0], d=texel_m)[:, None]
    fd = np.fft.rfftfreq(shape[1], d=texel_m)[None, :]
    radius = np.sqrt((fs * anisotropy) ** 2 + fd ** 2)
    gain = np.zeros_like(radius)
    for scale, weight in zip(scales_m, weights, strict=True):
        gain += weight * np.exp(-0.5 * (radius * scale) ** 2) * (radius * scale + 1e-9) ** 0.5
    out = np.fft.irfft2(spec * gain, s=shape)
    out -= out.mean()
    return out / (out.std() + 1e-12)


def blur_periodic(tile: np.ndarray, sigma_texels: float) -> np.ndarray:
    """Gaussian low-pass of a periodic 2-D tile (FFT, so the edges wrap)."""
    if sigma_texels <= 0:
        return tile
    fs = np.fft.fftfreq(tile.shape[0])[:, None]
    fd = np.fft.rfftfreq(tile.shape[1])[None, :]
    gain = np.exp(-2.0 * (np.pi * sigma_texels) ** 2 * (fs ** 2 + fd ** 2))
    return np.fft.irfft2(np.fft.rfft2(tile) * gain, s=tile.shape)


class GroundTexture:
    """Packed channels on a periodic tile, sampled by nearest texel with a per-row mip level.

    ``channels``: up to 4 arrays (Ns, Nd) in [0, 1]; ``Ns`` and ``Nd`` powers of two.
    ``keep_contrast[c]``: rescale channel ``c``'s blurred levels to level 0's contrast, so
    the caller fades the texture smoothly with distance instead of in visible steps.
    """

    def __init__(self, channels: list[np.ndarray], texel_m: float, n_levels: int = 6,
                 keep_contrast: tuple[bool, ...] = ()):
        ns, nd = channels[0].shape
        if ns & (ns - 1) or nd & (nd - 1) or len(channels) > 4:
            raise ValueError("tile sides must be powers of two and at most 4 channels")
        self.texel_m, self.ns, self.nd, self.n_levels = texel_m, ns, nd, n_levels
        self.n_channels = len(channels)
        packed = np.zeros((n_levels, ns, nd), dtype=np.int64)
        for c, ch in enumerate(channels):
            keep = c < len(keep_contrast) and keep_contrast[c]
            for level in range(n_levels):
                # level 0 is softened a little: nearest-texel lookups look blocky up close
                sigma = 0.8 if level == 0 else 0.5 * 2.0 ** level
                lv = blur_periodic(ch, sigma)
                if keep:
                    lv = ch.mean() + (lv - lv.mean()) * (ch.std() / (lv.std() + 1e-12))
                q = np.clip(np.rint(lv * 255.0), 0, 255).astype(np.int64)
                packed[level] |= q << (8 * c)
        # int32 storage (the top channel's high bit wraps into the sign, unpacking masks it)
        self.flat = torch.from_numpy(packed.reshape(-1).astype(np.uint32).view(np.int32))
        self.period_s_m = ns * texel_m
        self.period_d_m = nd * texel_m

    def level_for_footprint(self, footprint_m: np.ndarray) -> np.ndarray:
        """Mip level (int) for a pixel footprint in metres."""
        ratio = np.maximum(np.asarray(footprint_m, dtype=np.float64) / self.texel_m, 1.0)
        return np.clip(np.rint(np.log2(ratio)), 0, self.n_levels - 1).astype(np.int64)

    def sample(self, s_m: torch.Tensor, d_m: torch.Tensor,
               level_rows: torch.Tensor) -> torch.Tensor:
        """Packed int32 texels (h, w) at road coordinates (h, w) metres.

        ``level_rows`` (h, 1) int64: the mip level of each image row.
        """
        inv = 1.0 / self.texel_m
        # a large positive offset makes truncation equal floor for negative coordinates;
        # int32 indices with index_select are ~3x faster than int64 with torch.take
        i_s = torch.add(s_m, 2.0 ** 10 * self.period_s_m).mul_(inv).to(torch.int32)
        i_s.bitwise_and_(self.ns - 1).mul_(self.nd)
        i_d = torch.add(d_m, 2.0 ** 10 * self.period_d_m).mul_(inv).to(torch.int32)
        i_d.bitwise_and_(self.nd - 1)
        i_s.add_(i_d).add_(level_rows.to(torch.int32) * (self.ns * self.nd))
        return self._gather(i_s)

    def _gather(self, idx: torch.Tensor) -> torch.Tensor:
        return torch.index_select(self.flat, 0, idx.reshape(-1)).view(idx.shape)

    def sample_bilinear(self, s_m: torch.Tensor, d_m: torch.Tensor, c: int = 0,
                        level: int = 0) -> torch.Tensor:
        """Channel ``c`` (float32 in [0, 1]) bilinearly interpolated: for coarse tiles seen
        up close, where nearest texels would show as blocks."""
        inv = 1.0 / self.texel_m
        fs = torch.add(s_m, 2.0 ** 10 * self.period_s_m).mul_(inv).sub_(0.5)
        fd = torch.add(d_m, 2.0 ** 10 * self.period_d_m).mul_(inv).sub_(0.5)
        i_s, i_d = fs.floor(), fd.floor()
        ws, wd = fs.sub_(i_s), fd.sub_(i_d)
        i_s = i_s.to(torch.int32)
        i_d = i_d.to(torch.int32)
        s0 = torch.bitwise_and(i_s, self.ns - 1).mul_(self.nd).add_(level * self.ns * self.nd)
        s1 = torch.add(i_s, 1).bitwise_and_(self.ns - 1).mul_(self.nd).add_(
            level * self.ns * self.nd)
        d0 = torch.bitwise_and(i_d, self.nd - 1)
        d1 = i_d.add_(1).bitwise_and_(self.nd - 1)

        def tap(a, b):
            return self.channel(self._gather(a + b), c)

        top = torch.lerp(tap(s0, d0), tap(s0, d1), wd)
        bottom = torch.lerp(tap(s1, d0), tap(s1, d1), wd)
        return top.lerp_(bottom, ws)

    @staticmethod
    def channel(packed: torch.Tensor, c: int) -> torch.Tensor:
        """Channel ``c`` of packed texels as float32 in [0, 1]."""
        v = torch.bitwise_right_shift(packed, 8 * c) if c else packed
        return torch.bitwise_and(v, 255).to(torch.float32).mul_(1.0 / 255.0)

    def sample_points(self, s_m: np.ndarray, d_m: np.ndarray, c: int,
                      level: int = 0) -> np.ndarray:
        """Channel ``c`` at points (numpy, metres) as float64 in [0, 1]."""
        i_s = np.floor(np.asarray(s_m) / self.texel_m).astype(np.int64) & (self.ns - 1)
        i_d = np.floor(np.asarray(d_m) / self.texel_m).astype(np.int64) & (self.nd - 1)
        idx = level * self.ns * self.nd + i_s * self.nd + i_d
        packed = self.flat.numpy()[idx].astype(np.int64)
        return ((packed >> (8 * c)) & 255) / 255.0


def smoothstep(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    t = np.clip((x - lo) / (hi - lo), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def make_road_texture(rng: np.random.Generator) -> GroundTexture:
    """Fine ground tile (4 cm texels, 41 m x 20 m): grain, wear, snow and rut noise."""
    shape, texel = (1024, 512), 0.04
    grain = fractal_noise(rng, shape, texel, (0.05, 0.2, 1.0, 3.0), (1.0, 0.8, 0.6, 0.5))
    wear = fractal_noise(rng, shape, texel, (0.08, 0.3, 1.2), (0.2, 1.0, 0.8), anisotropy=0.5)
    snow = fractal_noise(rng, shape, texel, (0.06, 0.4, 2.0), (0.15, 0.8, 1.0))
    ruts = fractal_noise(rng, shape, texel, (0.1, 0.5), (0.6, 1.0), anisotropy=0.3)
    channels = [np.clip(0.5 + 0.16 * grain, 0, 1), smoothstep(wear, -0.2, 0.9),
                np.clip(0.5 + 0.2 * snow, 0, 1), np.clip(0.5 + 0.2 * ruts, 0, 1)]
    return GroundTexture(channels, texel, n_levels=6, keep_contrast=(True,))


def make_shadow_texture(rng: np.random.Generator, road_half_width_m: float) -> GroundTexture:
    """Coarse tile (0.25 m texels, 256 m x 64 m) of dappled tree shadows beside and over
    the road; the value is the shadow's darkness in [0, 1]."""
    shape, texel = (1024, 256), 0.25
    ns, nd = shape
    period_s, period_d = ns * texel, nd * texel
    # texel i covers d = i * texel modulo the period (how GroundTexture.sample indexes)
    s = (np.arange(ns) + 0.5)[:, None] * texel
    d = (np.arange(nd) + 0.5)[None, :] * texel
    cover = np.zeros(shape)
    n_trees = 70
    for _ in range(n_trees):
        side = rng.choice([-1.0, 1.0])
        # most trees stand just beyond the road, some crowns reach over the lanes
        d0 = side * (road_half_width_m + rng.uniform(-4.0, 6.0))
        s0 = rng.uniform(0, ns * texel)
        r = rng.uniform(1.8, 4.5)
        ds = (s - s0 + period_s / 2) % period_s - period_s / 2
        dd = (d - d0 + period_d / 2) % period_d - period_d / 2
        dist = np.sqrt((ds / 1.3) ** 2 + dd ** 2)
        cover = np.maximum(cover, smoothstep(-dist, -r, -0.6 * r))
    leaves = fractal_noise(rng, shape, texel, (0.3, 1.0), (1.0, 0.7))
    dapple = smoothstep(leaves, -1.2, 0.6)
    return GroundTexture([np.clip(cover * dapple, 0, 1)], texel, n_levels=4)


class MipTexture:
    """Up to four 8-bit channels packed per texel on a periodic tile, with a true mip
    pyramid (level ``l`` is the tile box-averaged to ``2**l`` texels, half the size per
    level), sampled by nearest texel at a per-row level. Cheaper to build than
    :class:`GroundTexture` (no FFT per level), so it can be made per sequence.
    """

    def __init__(self, channels: list[np.ndarray], texel_m: float, n_levels: int = 4,
                 d_origin_m: float = 0.0, keep_contrast: tuple[bool, ...] = ()):
        ns, nd = channels[0].shape
        self.d_origin_m = d_origin_m          # the tile's column 0 is at d = -d_origin_m
        if ns & (ns - 1) or nd & (nd - 1) or len(channels) > 4:
            raise ValueError("tile sides must be powers of two and at most 4 channels")
        self.texel_m, self.ns, self.nd, self.n_levels = texel_m, ns, nd, n_levels
        levels = [[c.astype(np.float32) for c in channels]]
        for _ in range(1, n_levels):
            prev = levels[-1]
            levels.append([0.25 * (c[0::2, 0::2] + c[1::2, 0::2] + c[0::2, 1::2]
                                   + c[1::2, 1::2]) for c in prev])
        for c, keep in enumerate(keep_contrast):
            if keep:        # coarser levels as contrasty as level 0 (the caller fades)
                base = levels[0][c]
                for lv in levels[1:]:
                    ch = lv[c]
                    lv[c] = base.mean() + (ch - ch.mean()) * (base.std() / (ch.std() + 1e-6))
        flat, offsets = [], [0]
        for lv in levels:
            packed = np.zeros(lv[0].shape, dtype=np.uint32)
            for c, ch in enumerate(lv):
                packed |= np.clip(np.rint(ch), 0, 255).astype(np.uint32) << np.uint32(8 * c)
            flat.append(packed.reshape(-1))
            offsets.append(offsets[-1] + packed.size)
        self.flat = torch.from_numpy(np.concatenate(flat).view(np.int32))
        self.offsets = torch.tensor(offsets[:-1], dtype=torch.int32)
        self.period_s_m = ns * texel_m
        self.period_d_m = nd * texel_m
        # each level as an (ns >> l, nd >> l) 4-channel 8-bit image (views of ``flat``)
        flat_u8 = self.flat.numpy().view(np.uint8)
        self.level_images = [flat_u8[4 * offsets[k]:4 * offsets[k + 1]].reshape(
            ns >> k, nd >> k, 4) for k in range(n_levels)]

    def level_for_footprint(self, footprint_m: np.ndarray) -> np.ndarray:
        ratio = np.maximum(np.asarray(footprint_m, dtype=np.float64) / self.texel_m, 1.0)
        return np.clip(np.rint(np.log2(ratio)), 0, self.n_levels - 1).astype(np.int64)

    def sample(self, s_m: torch.Tensor, d_m: torch.Tensor,
               level_rows: torch.Tensor) -> torch.Tensor:
        """Packed int32 texels (h, w) at road coordinates (h, w); ``level_rows`` (h, 1)."""
        inv = 1.0 / self.texel_m
        lv = level_rows.to(torch.int32)
        i_s = torch.add(s_m, 2.0 ** 10 * self.period_s_m).mul_(inv).to(torch.int32)
        i_s.bitwise_and_(self.ns - 1).bitwise_right_shift_(lv)
        i_s.mul_(torch.bitwise_right_shift(torch.tensor(self.nd, dtype=torch.int32), lv))
        i_d = torch.add(d_m, 2.0 ** 10 * self.period_d_m + self.d_origin_m).mul_(inv).to(
            torch.int32)
        i_d.bitwise_and_(self.nd - 1).bitwise_right_shift_(lv)
        i_s.add_(i_d).add_(self.offsets[lv.reshape(-1)].view(lv.shape))
        return torch.index_select(self.flat, 0, i_s.reshape(-1)).view(i_s.shape)

    def sample_maps(self, s_m: np.ndarray, d_m: np.ndarray, levels: np.ndarray) -> np.ndarray:
        """The four channels (h, w, 4) uint8 of the texels at road coordinates given as
        texel maps: ``s_m``, ``d_m`` (h, w) float32 are ``s / texel`` and
        ``(d + d_origin_m) / texel`` at level 0, each row already divided by ``2 **
        level`` and less 0.5 (OpenCV's nearest lookup rounds: this makes it floor);
        ``levels`` (h,) int, the mip level of each row. One OpenCV remap per run of rows
        at one level, wrapping around the tile."""
        h, w = s_m.shape
        out = np.empty((h, w, 4), np.uint8)
        starts = np.flatnonzero(np.diff(levels, prepend=-1))
        for a, b in zip(starts, np.append(starts[1:], h), strict=True):
            cv2.remap(self.level_images[int(levels[a])], d_m[a:b], s_m[a:b],
                      cv2.INTER_NEAREST, dst=out[a:b], borderMode=cv2.BORDER_WRAP)
        return out


WORLD_TEXEL_M = 0.05
WORLD_TILE = (4096, 1024)          # 204.8 m along the road, 51.2 m across


@functools.lru_cache(maxsize=1)
def _release_tiles(seed: int) -> dict[str, np.ndarray]:
    """Tiles fixed per release (the sequence shifts them): paving, leaf dapple, low-frequency
    tone, ballast; uint8-ready float arrays of WORLD_TILE."""
    rng = np.random.default_rng(seed)
    ns, nd = WORLD_TILE
    t = WORLD_TEXEL_M
    # paving: stones 0.3 x 0.2-0.3 m in running bond, each its own tone, dark joints
    s = np.arange(ns)[:, None] * t
    d = np.arange(nd)[None, :] * t
    row = np.floor(s / 0.3).astype(np.int64)
    col = np.floor(d / 0.25 + 0.5 * (row % 2)).astype(np.int64)
    tone = np.random.default_rng(seed + 1).normal(0.0, 6.0, (int(row.max()) + 2,
                                                             int(col.max()) + 2))
    paving = 128.0 + tone[row, col]
    joint = ((s % 0.3) < t) | (((d / 0.25 + 0.5 * (row % 2)) % 1.0) * 0.25 < t)
    paving = np.where(joint, 100.0, paving)
    dapple = fractal_noise(rng, (ns // 4, nd // 4), 4 * t, (0.35, 1.2), (1.0, 0.7))
    dapple = np.kron(smoothstep(dapple, -1.0, 0.8), np.ones((4, 4)))
    tone_lf = fractal_noise(rng, (ns // 16, nd // 16), 16 * t, (3.0, 10.0), (1.0, 1.0))
    tone_lf = np.kron(tone_lf, np.ones((16, 16)))
    ballast = np.clip(rng.normal(0.0, 1.0, (ns, nd)), -2.5, 2.5)
    # the plain road texture's grain and paint wear, on this tile
    grain = fractal_noise(rng, (ns, nd), t, (0.05, 0.2, 1.0, 3.0), (1.0, 0.8, 0.6, 0.5))
    wear = fractal_noise(rng, (ns, nd), t, (0.08, 0.3, 1.2), (0.2, 1.0, 0.8), anisotropy=0.5)
    return {"paving": paving.astype(np.float32), "dapple": dapple.astype(np.float32),
            "tone": tone_lf.astype(np.float32), "ballast": ballast.astype(np.float32),
            "grain": grain.astype(np.float32),
            "wear": (255.0 * smoothstep(wear, -0.2, 0.9)).astype(np.float32)}


def _to_texels(pts_sd: np.ndarray) -> np.ndarray:
    """(s, d) metres -> (x = d column, y = s row) texel coordinates for OpenCV, 4 bits of
    sub-texel precision."""
    ns, nd = WORLD_TILE
    col = (pts_sd[:, 1] + 0.5 * nd * WORLD_TEXEL_M) / WORLD_TEXEL_M
    row = pts_sd[:, 0] / WORLD_TEXEL_M
    return np.rint(np.stack([col, row], axis=1) * 16).astype(np.int32)


def _fill_wrapped(img: np.ndarray, poly_sd: np.ndarray, value: float) -> None:
    period = WORLD_TILE[0] * WORLD_TEXEL_M
    for shift in (-period, 0.0, period):
        p = poly_sd + (shift, 0.0)
        if p[:, 0].max() < 0 or p[:, 0].min() > period:
            continue
        cv2.fillPoly(img, [_to_texels(p)], value, cv2.LINE_8, 4)


GRAIN_SCALE = 88.0             # grain channel: 128 + 88 w n for unit-std noise n, weight w


def make_world_texture(layout, look, shadow_polys, rng: np.random.Generator,
                       release_seed: int) -> MipTexture:
    """The sequence's ground texture on a 204.8 m x 51.2 m tile (5 cm texels), d = 0 at
    the tile's middle column, four channels in one gather:

    * 0, grain (128 + 88 w n): the road texture at the sequence's scale, times each
      surface's grain amplitude ``w`` (by lateral position);
    * 1, wear (0-255): where paint wears away first;
    * 2, surface (128 = none): on asphalt, repair patches with straight edges, transverse
      and sealed seams, cracks, manholes and drain grates, a low-frequency tone; on paving
      and ballast, the stones and joints, and the sleepers of tram tracks; times each
      surface's weight;
    * 3, shadow (0-255): of the scenery's trees (dappled), buildings, poles, signs,
      fences and parked cars, for the sequence's sun.
    """
    ns, nd = WORLD_TILE
    t = WORLD_TEXEL_M
    tiles = _release_tiles(release_seed)
    shift_s = int(rng.integers(0, ns))
    shift_d = int(rng.integers(0, nd))

    def shifted(name: str) -> np.ndarray:
        return np.roll(tiles[name], (shift_s, shift_d), (0, 1))

    # grain at the sequence's scale: a crop of the tile stretched over it (or the tile
    # repeated and shrunk); the seam every 204.8 m is hidden in the fine grain
    scale = look.grain_scale
    g = shifted("grain")
    if abs(scale - 1.0) > 0.02:
        reps = int(np.ceil(1.0 / scale))
        big = np.tile(g, (reps, reps)) if reps > 1 else g
        cs, cd = int(round(ns / scale)), int(round(nd / scale))
        g = cv2.resize(np.ascontiguousarray(big[:cs, :cd]), (nd, ns),
                       interpolation=cv2.INTER_LINEAR if scale > 1 else cv2.INTER_AREA)
        g /= g.std() + 1e-6
    from synthetic_data.cross_section import texture_weights
    col_d = (np.arange(nd) + 0.5) * t - 0.5 * nd * t
    grain_w, surface_w = texture_weights(layout, look.surfaces, col_d)
    grain = 128.0 + GRAIN_SCALE * np.clip(g, -3.1, 3.1) * grain_w[None, :].astype(np.float32)
    wear = shifted("wear")
    feat = 128.0 + shifted("tone") * float(rng.uniform(2.0, 8.0))
    feat = feat.astype(np.float32)
    amp = look.feature_amp
    road_l, road_r = layout.asphalt_left_m, layout.asphalt_right_m
    dark = 128.0 - 45.0 * amp
    seam_v = 128.0 + 50.0 * amp if look.seams_bright else dark
    # repair patches: aligned with the road, often a lane wide
    widths = np.array(layout.lane_widths_m)
    edges = np.concatenate([[0.0], np.cumsum(widths)]) - (
        np.sum(widths[:layout.ego_lane]) + widths[layout.ego_lane] / 2)
    n_patch = int(rng.integers(0, 14) * amp)
    for _ in range(n_patch):
        s0 = float(rng.uniform(0, ns * t))
        length = float(rng.uniform(0.8, 16.0))
        if rng.random() < 0.5:
            lane = int(rng.integers(0, len(widths)))
            d0 = edges[lane] + rng.uniform(-0.3, 0.5)
            d1 = edges[lane + 1] + rng.uniform(-0.5, 0.3)
        else:
            d0 = float(rng.uniform(road_l, road_r - 0.5))
            d1 = d0 + float(rng.uniform(0.5, 3.0))
        v = 128.0 + float(rng.choice([-1, 1])) * float(rng.uniform(8, 32)) * amp
        poly = np.array([(s0, d0), (s0 + length, d0), (s0 + length, d1), (s0, d1)])
        _fill_wrapped(feat, poly, v)
        if rng.random() < 0.5:
            cv2.polylines(feat, [_to_texels(poly)], True, seam_v, 1, cv2.LINE_8, 4)
    # transverse seams and longitudinal / meandering cracks
    for _ in range(int(rng.integers(0, 25) * amp)):
        s0 = float(rng.uniform(0, ns * t))
        tilt = float(rng.uniform(-0.3, 0.3))
        poly = np.array([(s0, road_l), (s0 + tilt * (road_r - road_l), road_r)])
        cv2.polylines(feat, [_to_texels(poly)], False, seam_v,
                      int(rng.integers(1, 3)), cv2.LINE_8, 4)
    for _ in range(int(rng.integers(0, 60) * amp)):
        s0 = float(rng.uniform(0, ns * t))
        d0 = float(rng.uniform(road_l, road_r))
        n = int(rng.integers(5, 40))
        along = rng.random() < 0.7
        step_s = rng.normal(0.5 if along else 0.1, 0.25, n)
        step_d = rng.normal(0.0, 0.12 if along else 0.35, n)
        pts = np.stack([s0 + np.cumsum(step_s), d0 + np.cumsum(step_d)], axis=1)
        cv2.polylines(feat, [_to_texels(pts)], False, dark, 1, cv2.LINE_8, 4)
    for _ in range(int(rng.integers(0, 6))):
        c = (float(rng.uniform(0, ns * t)), float(rng.uniform(road_l + 0.5, road_r - 0.5)))
        centre = tuple(int(v) for v in _to_texels(np.array([c]))[0])
        r = int(round(0.32 / t * 16))
        cv2.circle(feat, centre, r, 128.0 + float(rng.uniform(-30, 20)), -1, cv2.LINE_8, 4)
        cv2.circle(feat, centre, r, 60.0, 2, cv2.LINE_8, 4)
    for k in layout.kerbs:             # drain grates in the gutter
        for _ in range(int(rng.integers(0, 6))):
            s0 = float(rng.uniform(0, ns * t))
            d0 = k.offset_m - k.side * 0.55
            poly = np.array([(s0, d0), (s0 + 0.5, d0), (s0 + 0.5, d0 + 0.35 * k.side),
                             (s0, d0 + 0.35 * k.side)])
            _fill_wrapped(feat, poly, 55.0)
    # detail beside the asphalt: paving stones, sleepers across the tracks of ballast beds
    detail_cols = np.ones(nd, dtype=bool)
    for st in layout.strips:
        if look.surfaces[st.surface].features > look.surfaces[st.surface].detail:
            detail_cols[(col_d >= st.d0) & (col_d < st.d1)] = False
    surface = np.where(detail_cols[None, :], shifted("paving"), feat)
    ballast = tiles["ballast"]
    for tc in layout.tracks_m:
        on = [st for st in layout.strips if st.d0 <= tc < st.d1 and st.surface == "gravel"]
        if not on:
            continue
        c0 = int(np.clip((tc - 1.3) / t + nd / 2, 0, nd))
        c1 = int(np.clip((tc + 1.3) / t + nd / 2, 0, nd))
        sleeper = (np.arange(ns) % (0.6 / t)) < (0.25 / t)
        surface[:, c0:c1] = np.where(sleeper[:, None], 168.0, 128.0 + 22.0 * ballast[:, c0:c1])
    surface = 128.0 + (surface - 128.0) * surface_w[None, :].astype(np.float32)
    # shadows of the scenery
    tree = np.zeros(WORLD_TILE, np.float32)
    solid = np.zeros(WORLD_TILE, np.float32)
    for poly, kind in shadow_polys:
        _fill_wrapped(tree if kind == "tree" else solid, poly, 255.0)
    if tree.any():
        tree *= shifted("dapple")
    shadow = np.maximum(tree, solid)
    if shadow.any():
        pad = 4
        shadow = cv2.GaussianBlur(cv2.copyMakeBorder(shadow, pad, pad, 0, 0, cv2.BORDER_WRAP),
                                  (0, 0), 1.2)[pad:-pad]
    channels = [grain, wear, surface, shadow]
    return MipTexture([np.clip(c, 0, 255) for c in channels], WORLD_TEXEL_M, n_levels=4,
                      d_origin_m=0.5 * nd * t, keep_contrast=(True,))
