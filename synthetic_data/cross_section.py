"""The varied world's ground across the road as lookup tables: colour and texture weights
by lateral position ``d``, on the road plane and on the raised plane beyond kerbs.

Everything on the ground that does not change along the road (lanes of different tone,
oil bands, gutters, kerb tops, sidewalks, cycle paths, verges, tram beds with their rails,
sealed longitudinal seams) is a strip of the layout. The table samples the strips every
centimetre and is box-filtered at mip levels of 1, 2, 4, ... cm, so one gather per pixel,
at the level of the pixel's lateral footprint, gives the anti-aliased colour: thin rails
far away blend into the ballast instead of flickering.

    >>> import torch
    >>> from synthetic_data.road import RoadLayout, Strip
    >>> lay = RoadLayout((), (3.5,), 0, -1.75, 1.75, kind="urban",
    ...                  strips=(Strip(-1.75, 1.75, "asphalt"),))
    >>> from synthetic_data.world import SurfaceLook
    >>> cs = CrossSection(lay, {"asphalt": SurfaceLook((100.0, 100.0, 100.0), 0.1),
    ...                         "kerb_face": SurfaceLook((180.0, 180.0, 180.0), 0.05)})
    >>> idx = cs.index(torch.tensor([[0.0]]), torch.tensor([[0.01]]))
    >>> float(cs.tables[0][idx.long()])
    100.0
"""

from __future__ import annotations

import numpy as np
import torch

from synthetic_data.road import RoadLayout

RES_M = 0.01
N_LEVELS = 9                 # 1 cm .. 2.56 m
CHANNELS = ("r", "g", "b", "grain", "features", "detail")
DEFAULT_SURFACE = "grass"


class CrossSection:
    """Tables (flattened ``plane, level, d``) per channel of :data:`CHANNELS`.

    ``surfaces`` maps surface names to :class:`~synthetic_data.world.SurfaceLook`.
    """

    def __init__(self, layout: RoadLayout, surfaces: dict, half_range_m: float = 48.0):
        n = int(round(2 * half_range_m / RES_M))
        self.d_min, self.n = -half_range_m, n
        d = self.d_min + (np.arange(n) + 0.5) * RES_M
        planes = []
        for raised in (False, True):
            tab = np.zeros((len(CHANNELS), n))
            strips = [st for st in layout.strips if st.raised == raised]
            default = surfaces.get(DEFAULT_SURFACE)
            if default is not None:
                tab[:] = _values(default)[:, None]
            if strips:
                lo = min(st.d0 for st in strips)
                hi = max(st.d1 for st in strips)
                first = min(strips, key=lambda st: st.d0)
                last = max(strips, key=lambda st: st.d1)
                tab[:, d < lo] = _values(surfaces[first.surface])[:, None]
                tab[:, d >= hi] = _values(surfaces[last.surface])[:, None]
                for st in strips:
                    sel = (d >= st.d0) & (d < st.d1)
                    tab[:, sel] = _values(surfaces[st.surface])[:, None]
            if not raised:
                # the road plane seen beyond a kerb's base line is the kerb's face
                face = _values(surfaces["kerb_face"])[:, None] if layout.kerbs else None
                for k in layout.kerbs:
                    sel = (d >= k.offset_m) if k.side > 0 else (d < k.offset_m)
                    tab[:, sel] = face
            planes.append(_mips(tab, N_LEVELS))
        # (C, plane, level, n) -> one flat table per channel
        stacked = np.stack(planes, axis=1)
        self.tables = [torch.from_numpy(stacked[c].reshape(-1).astype(np.float32))
                       for c in range(len(CHANNELS))]
        self.raised_offset = N_LEVELS * n

    def level(self, fw: torch.Tensor) -> torch.Tensor:
        """Mip level (int32) of a lateral footprint ``fw`` (metres, any shape) times ``n``."""
        lv = torch.log2(fw * (1.0 / RES_M)).add_(0.5).clamp_(0.0, N_LEVELS - 1).to(torch.int32)
        return lv.mul_(self.n)

    def index(self, d: torch.Tensor, fw: torch.Tensor, level: torch.Tensor | None = None,
              raised: bool = False) -> torch.Tensor:
        """Flat table index (int32) of lateral positions ``d`` with footprints ``fw``."""
        lv = self.level(fw) if level is None else level
        i = torch.sub(d, self.d_min).mul_(1.0 / RES_M).clamp_(0.0, self.n - 1).to(torch.int32)
        i.add_(lv)
        if raised:
            i.add_(self.raised_offset)
        return i

    def lookup(self, idx: torch.Tensor, channel: str) -> torch.Tensor:
        """Channel ``channel`` (float32, the shape of ``idx``)."""
        tab = self.tables[CHANNELS.index(channel)]
        return torch.index_select(tab, 0, idx.reshape(-1)).view(idx.shape)


def _values(look) -> np.ndarray:
    r, g, b = look.rgb
    return np.array([r, g, b, look.grain, look.features, look.detail], dtype=np.float64)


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
