"""The varied world's ground across the road as lookup tables: colour, paint and texture
weights by lateral position ``d``, on the road plane and on the raised plane beyond kerbs.

Everything on the ground that does not change along the road is a function of ``d``
alone: the lanes of different tone, oil bands, gutters, kerb faces and tops, sidewalks,
cycle paths, verges, tram beds with their rails, sealed longitudinal seams, and the
painted lines' lateral extent. The tables sample it every centimetre and are box-filtered
at mip levels of 1, 2, 4, ... cm, so one gather per pixel at the level of the pixel's
lateral footprint gives the anti-aliased value: thin rails far away blend into the
ballast, a line's edge covers a pixel partly. Dashes come from one pattern along ``s``
(every dashed line of a varied layout shares it).

An id table (1 cm, unfiltered) gives the mask value: a marking's id where its paint is,
a kerb's id from 5 cm before its base line onwards on the road plane (its face and base;
on the raised plane beyond it the id is 0).

    >>> import torch
    >>> from synthetic_data.road import RoadLayout, Strip
    >>> from synthetic_data.world import SurfaceLook
    >>> lay = RoadLayout((), (3.5,), 0, -1.75, 1.75, kind="urban",
    ...                  strips=(Strip(-1.75, 1.75, "asphalt"),))
    >>> cs = CrossSection(lay, {"asphalt": SurfaceLook((100.0, 100.0, 100.0), 0.1),
    ...                         "kerb_face": SurfaceLook((180.0, 180.0, 180.0), 0.05)})
    >>> i = cs.base_index(torch.tensor([[0.0]]))
    >>> float(cs.lookup(i + cs.level(torch.tensor([[0.01]])), "r"))
    100.0
"""

from __future__ import annotations

import numpy as np
import torch

from synthetic_data.road import RoadLayout

RES_M = 0.01
N_LEVELS = 9                 # 1 cm .. 2.56 m
CHANNELS = ("r", "g", "b", "grain", "surface", "solid", "yellow", "dash")
DEFAULT_SURFACE = "grass"
KERB_EDGE_M = 0.05           # a kerb's mask starts this far before its base line


class CrossSection:
    """Tables (flattened ``plane, level, d``) per channel of :data:`CHANNELS`.

    ``surfaces`` maps surface names to :class:`~synthetic_data.world.SurfaceLook`;
    ``face_factor`` is the brightness of kerb faces facing right (+d) and left (-d)
    relative to the lit road.
    """

    def __init__(self, layout: RoadLayout, surfaces: dict, half_range_m: float = 48.0,
                 face_factor: tuple[float, float] = (1.0, 1.0)):
        n = int(round(2 * half_range_m / RES_M))
        self.d_min, self.n = -half_range_m, n
        d = self.d_min + (np.arange(n) + 0.5) * RES_M
        lo_edge = d - 0.5 * RES_M
        planes = []
        for raised in (False, True):
            tab = np.zeros((len(CHANNELS), n))
            strips = [st for st in layout.strips if st.raised == raised]
            default = surfaces.get(DEFAULT_SURFACE)
            if default is not None:
                tab[:5] = _values(default)[:, None]
            if strips:
                lo = min(st.d0 for st in strips)
                hi = max(st.d1 for st in strips)
                first = min(strips, key=lambda st: st.d0)
                last = max(strips, key=lambda st: st.d1)
                tab[:5, d < lo] = _values(surfaces[first.surface])[:, None]
                tab[:5, d >= hi] = _values(surfaces[last.surface])[:, None]
                for st in strips:
                    sel = (d >= st.d0) & (d < st.d1)
                    tab[:5, sel] = _values(surfaces[st.surface])[:, None]
            if not raised:
                # the road plane seen beyond a kerb's base line is the kerb's face, lit by
                # the sun from its side
                for k in layout.kerbs:
                    face = _values(surfaces["kerb_face"])
                    face[:3] *= face_factor[1] if k.side > 0 else face_factor[0]
                    sel = (d >= k.offset_m) if k.side > 0 else (d < k.offset_m)
                    tab[:5, sel] = face[:, None]
                for m in layout.markings:
                    # exact share of each 1 cm bin that the paint covers
                    cover = np.clip(np.minimum(lo_edge + RES_M, m.offset_m + m.width_m / 2)
                                    - np.maximum(lo_edge, m.offset_m - m.width_m / 2),
                                    0.0, RES_M) / RES_M
                    ch = CHANNELS.index("dash" if m.dashed else
                                        "yellow" if m.color == "yellow" else "solid")
                    tab[ch] = np.maximum(tab[ch], cover)
            planes.append(_mips(tab, N_LEVELS))
        # (C, plane, level, n) -> one flat table per channel
        stacked = np.stack(planes, axis=1)
        self.tables = [torch.from_numpy(stacked[c].reshape(-1).astype(np.float32))
                       for c in range(len(CHANNELS))]
        self.raised_offset = N_LEVELS * n
        self.has_yellow = any(m.color == "yellow" and not m.dashed for m in layout.markings)
        dashed = [m for m in layout.markings if m.dashed]
        self.dash_pattern = (dashed[0] if dashed else None)
        if len({(m.dash_m, m.gap_m, m.phase_m) for m in dashed}) > 1:
            raise ValueError("a varied layout's dashed lines share one dash pattern")
        ids = np.zeros(n, dtype=np.uint8)
        for m in layout.markings:
            ids[np.abs(d - m.offset_m) <= m.width_m / 2] = m.id
        for k in layout.kerbs:
            beyond = (d >= k.offset_m - KERB_EDGE_M) if k.side > 0 else \
                (d <= k.offset_m + KERB_EDGE_M)
            ids[beyond] = k.id
        self.ids = torch.from_numpy(ids)
        lut = np.zeros(256, dtype=np.uint8)
        for m in layout.markings:
            lut[m.id] = 2 if m.dashed else 1       # 1: paint, 2: dashed paint
        self.paint_lut = lut

    def to_index(self, d):
        """Fractional table index ``(d - d_min) / RES_M`` of lateral positions (metres)."""
        return (d - self.d_min) * (1.0 / RES_M)

    def clamp_index(self, di: torch.Tensor) -> torch.Tensor:
        """Level-0 index (int32) of fractional indices ``di`` (clamped in place)."""
        return di.clamp_(0.0, self.n - 1).to(torch.int32)

    def base_index(self, d: torch.Tensor) -> torch.Tensor:
        """Level-0 index (int32) of lateral positions ``d`` (metres, any shape)."""
        return torch.sub(d, self.d_min).mul_(1.0 / RES_M).clamp_(0.0, self.n - 1).to(
            torch.int32)

    def level(self, fw: torch.Tensor) -> torch.Tensor:
        """Offset (int32) of the mip level of a lateral footprint ``fw`` (metres)."""
        lv = torch.log2(fw * (1.0 / RES_M)).add_(0.5).clamp_(0.0, N_LEVELS - 1).to(torch.int32)
        return lv.mul_(self.n)

    def level_np(self, fw: np.ndarray) -> np.ndarray:
        """:meth:`level` of a numpy footprint array (int32 offsets, the shape of ``fw``)."""
        lv = np.log2(fw * (1.0 / RES_M)) + 0.5
        return np.clip(lv, 0.0, N_LEVELS - 1).astype(np.int32) * np.int32(self.n)

    def lookup(self, idx: torch.Tensor, channel: str) -> torch.Tensor:
        """Channel ``channel`` (float32, the shape of ``idx``)."""
        tab = self.tables[CHANNELS.index(channel)]
        return torch.index_select(tab, 0, idx.reshape(-1)).view(idx.shape)

    def lookup_ids(self, base: torch.Tensor) -> torch.Tensor:
        """Mask values (uint8) at level-0 indices ``base`` on the road plane."""
        return torch.index_select(self.ids, 0, base.reshape(-1)).view(base.shape)


def texture_weights(layout: RoadLayout, surfaces: dict, d: np.ndarray) -> tuple[np.ndarray,
                                                                                   np.ndarray]:
    """Grain amplitude and surface-texture weight at lateral positions ``d`` (metres):
    the road plane's surfaces, and beyond a kerb the raised plane's (the ground texture
    bakes them in, so the renderer does not look them up per pixel)."""
    out = np.zeros((2, len(d)))
    default = surfaces.get(DEFAULT_SURFACE)
    if default is not None:
        out[:] = _values(default)[3:, None]
    beyond = np.zeros(len(d), dtype=bool)
    for k in layout.kerbs:
        beyond |= (d >= k.offset_m) if k.side > 0 else (d < k.offset_m)
    for raised in (False, True):
        strips = [st for st in layout.strips if st.raised == raised]
        where = beyond if raised else ~beyond
        if strips:
            first = min(strips, key=lambda st: st.d0)
            last = max(strips, key=lambda st: st.d1)
            lo, hi = first.d0, last.d1
            out[:, where & (d < lo)] = _values(surfaces[first.surface])[3:, None]
            out[:, where & (d >= hi)] = _values(surfaces[last.surface])[3:, None]
            for st in strips:
                out[:, where & (d >= st.d0) & (d < st.d1)] = _values(
                    surfaces[st.surface])[3:, None]
    return out[0], out[1]


def _values(look) -> np.ndarray:
    """A surface's table row; ``surface``: the weight of the texture's surface channel
    (ground features on asphalt, paving or sleepers elsewhere, whichever it has)."""
    r, g, b = look.rgb
    return np.array([r, g, b, look.grain, max(look.features, look.detail)], dtype=np.float64)


def _mips(tab: np.ndarray, n_levels: int) -> np.ndarray:
    """(C, n) -> (C, levels, n): level k box-filtered over 2**k samples (edges clamped)."""
    c, n = tab.shape
    out = np.empty((c, n_levels, n))
    pad = 2 ** (n_levels - 1)
    padded = np.concatenate([np.repeat(tab[:, :1], pad, 1), tab,
                             np.repeat(tab[:, -1:], pad, 1)], axis=1)
    cs = np.concatenate([np.zeros((c, 1)), np.cumsum(padded, axis=1)], axis=1)
    idx = np.arange(n) + pad
    for k in range(n_levels):
        w = 2 ** k
        lo = idx - w // 2
        out[:, k] = (cs[:, lo + w] - cs[:, lo]) / w
    return out

