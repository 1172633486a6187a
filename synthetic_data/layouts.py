"""Road cross-sections of the varied world: motorways, urban two-lane roads, arterials.

Each layout is a :class:`~synthetic_data.road.RoadLayout` in road coordinates (``d = 0`` on
the ego lane's centre-line, right positive) with its painted lines, its kerbs, the surface
strips of the whole cross-section (lanes, gutters, kerb tops, sidewalks, cycle paths,
verges, parking bands, tram beds with their rails) and where the scenery may start.

* ``motorway``: the plain world's multi-lane road (0-2 lanes either side of the ego lane),
  6 m dashes / 12 m gaps, solid edge lines, asphalt shoulders, grass or gravel verges.
* ``urban``: one lane each way (ego lane on the right), a dashed (3 m / 3-6 m) or solid
  white centre line; each outer border is a kerb, a kerb with a solid edge line 0.2-0.6 m
  inside it (or a parking band between them), or an edge line with asphalt and grass
  beyond. Beyond a kerb: top stone, sidewalk, cycle path, grass; tram beds with two
  tracks (rails 1.435 m apart) beside the road on some.
* ``arterial``: the same with two lanes in the ego direction (ego on either).

Ids run left to right over markings and kerbs together; a kerb at the ego lane's edge is
its ``ego_left`` / ``ego_right`` border, as in KITTI's ego-lane labels.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from synthetic_data.road import Kerb, Marking, RoadLayout, Strip
from synthetic_data.scenarios import RoadConfig, WorldConfig

RAIL_HEAD_M = 0.07          # width of a rail's running surface
BORDERS = ("kerb", "kerb_line", "line")
TRAM_SIDES = ("none", "left", "right")
BED_MARGIN_M = 1.6          # ballast beyond the outer rail of a tram bed


def _choice(rng: np.random.Generator, table: tuple[tuple[str, float], ...]) -> str:
    names = [n for n, _ in table]
    p = np.array([w for _, w in table], dtype=np.float64)
    return names[int(rng.choice(len(names), p=p / p.sum()))]


@dataclass
class _Line:
    x: float                 # centre, metres from the left edge of the leftmost lane
    width: float
    dashed: bool
    color: str = "white"
    dash: float = 0.0
    gap: float = 0.0


@dataclass
class _Kerb:
    x: float
    side: int
    height: float
    top: float


@dataclass
class _Cross:
    """A cross-section under construction, in x from the leftmost lane's left edge."""
    lines: list[_Line] = field(default_factory=list)
    kerbs: list[_Kerb] = field(default_factory=list)
    strips: list[tuple[float, float, str, bool]] = field(default_factory=list)
    rails: list[float] = field(default_factory=list)
    tracks: list[float] = field(default_factory=list)
    parking: list[tuple[float, float]] = field(default_factory=list)
    outer: list[float] = field(default_factory=lambda: [0.0, 0.0])
    asphalt: list[float] = field(default_factory=lambda: [0.0, 0.0])
    kerb_height: float = 0.12          # one step height per road (one raised plane)

    def strip(self, a: float, b: float, surface: str, raised: bool = False) -> None:
        lo, hi = min(a, b), max(a, b)
        if hi > lo:
            self.strips.append((lo, hi, surface, raised))


def _tram_bed(cx: _Cross, rng: np.random.Generator, wc: WorldConfig, start: float, sgn: int,
              raised: bool) -> float:
    """Two tracks outward from ``start``; returns the bed's far edge."""
    surface = _choice(rng, (("gravel", 0.55), ("grass", 0.25), ("track_concrete", 0.2)))
    spacing = float(rng.uniform(3.1, 3.6))
    width = spacing + 2 * BED_MARGIN_M
    far = start + sgn * width
    cx.strip(start, far, surface, raised)
    half = wc.rail_gauge_m / 2 + RAIL_HEAD_M / 2
    for k in (0, 1):
        tc = start + sgn * (BED_MARGIN_M + k * spacing)
        cx.tracks.append(tc)
        for r in (tc - half, tc + half):
            cx.rails.append(r)
            # the rail's shadowed web and the groove / flangeway beside its head
            cx.strip(r - RAIL_HEAD_M / 2 - 0.05, r + RAIL_HEAD_M / 2 + 0.05, "rail_dark", raised)
            cx.strip(r - RAIL_HEAD_M / 2, r + RAIL_HEAD_M / 2, "rail_head", raised)
    return far


def _roadside(cx: _Cross, rng: np.random.Generator, wc: WorldConfig, kind: str, edge: float,
              sgn: int, tram: bool, parking: bool, border: str | None = None) -> str:
    """Everything beyond the outer lane edge ``edge`` on side ``sgn``; returns the border
    kind (``"kerb"``, ``"kerb_line"`` or ``"line"``; ``border`` fixes it)."""
    drawn = ("kerb_line" if rng.random() < 0.1 else "line") if kind == "motorway" \
        else _choice(rng, wc.right_border)
    if border is None:
        border = "kerb_line" if parking and drawn == "kerb" else drawn
    elif border not in BORDERS:
        raise ValueError(f"unknown right_border {border!r}; choose {', '.join(BORDERS)}")
    parking = parking and border == "kerb_line"
    x = edge
    if border in ("line", "kerb_line"):
        cx.lines.append(_Line(edge, float(rng.uniform(*wc.edge_width_m)), False))
    if border == "line":
        shoulder = float(rng.uniform(0.5, 3.0) if kind == "motorway" else rng.uniform(0.2, 1.5))
        x = edge + sgn * shoulder
        cx.strip(edge, x, "shoulder")
        cx.asphalt[0 if sgn < 0 else 1] = x
        if tram:          # tracks at road level beside the road, or beyond a verge
            if rng.random() < 0.5:
                w = float(rng.uniform(1.0, 4.0))
                cx.strip(x, x + sgn * w, "grass")
                x += sgn * w
            x = _tram_bed(cx, rng, wc, x, sgn, False)
        verge = _choice(rng, (("grass", 0.6), ("gravel", 0.2), ("dry_grass", 0.2)))
        far = x + sgn * float(rng.uniform(2.0, 12.0))
        cx.strip(x, far, verge)
        cx.outer[0 if sgn < 0 else 1] = far
        return border
    # a kerb: right at the lane edge, or an edge line, a parking band or asphalt inside it
    if border == "kerb_line":
        inset = float(rng.uniform(2.0, 2.5) if parking else rng.uniform(*wc.edge_line_inset_m))
        kb = edge + sgn * inset
        cx.strip(edge, kb, "parking" if parking and rng.random() < 0.4 else "shoulder")
        if parking:
            cx.parking.append(tuple(sorted((edge + sgn * 0.25, kb - sgn * 0.1))))
    else:
        kb = edge
    cx.asphalt[0 if sgn < 0 else 1] = kb
    gutter = _choice(rng, (("none", 0.35), ("gutter_dark", 0.4), ("gutter_cobble", 0.25)))
    if gutter != "none":
        g = float(rng.uniform(0.25, 0.35) if gutter == "gutter_cobble" else rng.uniform(0.1, 0.3))
        cx.strip(kb - sgn * g, kb, gutter)
    top = float(rng.uniform(*wc.kerb_top_m))
    cx.kerbs.append(_Kerb(kb, sgn, cx.kerb_height, top))
    x = kb + sgn * top
    cx.strip(kb, x, "kerb_top", True)
    plan = _choice(rng, (("sidewalk", 0.45), ("cycle", 0.2), ("verge", 0.25), ("grass", 0.1)))
    if plan == "cycle":
        w = float(rng.uniform(1.5, 2.2))
        cx.strip(x, x + sgn * w, "cycle" if rng.random() < 0.5 else "sidewalk_asphalt", True)
        x += sgn * w
    if plan == "verge":
        w = float(rng.uniform(0.8, 4.0))
        cx.strip(x, x + sgn * w, "grass", True)
        x += sgn * w
    if tram:
        w = float(rng.uniform(0.5, 2.0))
        cx.strip(x, x + sgn * w, "grass", True)
        x = _tram_bed(cx, rng, wc, x + sgn * w, sgn, True)
    if plan == "grass":
        w = float(rng.uniform(3.0, 10.0))
        cx.strip(x, x + sgn * w, "grass", True)
    else:
        w = float(rng.uniform(1.5, 4.0))
        cx.strip(x, x + sgn * w, "paving", True)
    x += sgn * w
    far = x + sgn * float(rng.uniform(0.0, 6.0))
    cx.strip(x, far, "grass" if rng.random() < 0.6 else "paving", True)
    cx.outer[0 if sgn < 0 else 1] = far
    return border


def make_varied_layout(wc: WorldConfig, rc: RoadConfig, rng: np.random.Generator,
                       params: dict) -> RoadLayout:
    """Draw the cross-section of one varied-world sequence (``params`` may fix
    ``road_kind``, ``lane_width_m``, ``left_lanes``, ``right_lanes``, ``right_border``
    (``kerb``, ``kerb_line``, ``line``) and ``tram`` (``none``, ``left``, ``right``))."""
    kind = params.get("road_kind") or _choice(rng, wc.road_kinds)
    if kind not in ("motorway", "urban", "arterial"):
        raise ValueError(f"unknown road_kind {kind!r}; choose motorway, urban or arterial")
    lw = wc.motorway_lane_width_m if kind == "motorway" else wc.urban_lane_width_m
    width = float(params["lane_width_m"]) if params.get("lane_width_m") is not None \
        else float(rng.uniform(*lw))
    if kind == "motorway":
        n_left = int(rng.integers(0, rc.max_left_lanes + 1))
        n_right = int(rng.integers(0, rc.max_right_lanes + 1))
        n_opp = 0
    elif kind == "urban":
        n_left, n_right, n_opp = 1, 0, 1
    else:
        n_opp = int(rng.integers(1, 3))
        ego_right = rng.random() < 0.6
        n_left, n_right = (n_opp + 1, 0) if ego_right else (n_opp, 1)
    if params.get("left_lanes") is not None:
        n_left = int(params["left_lanes"])
        n_opp = min(n_opp, n_left)
    if params.get("right_lanes") is not None:
        n_right = int(params["right_lanes"])
    n = n_left + 1 + n_right
    ego = n_left
    # lanes: the ego lane's width as drawn, the others within +-0.25 m of it
    widths = [width if i == ego else float(np.clip(width + rng.uniform(-0.25, 0.25),
                                                   lw[0], lw[1] + 0.25)) for i in range(n)]
    edges = np.concatenate([[0.0], np.cumsum(widths)])
    cx = _Cross(kerb_height=float(rng.uniform(*wc.kerb_height_m)))
    tram_side = 0
    if kind != "motorway" and rng.random() < wc.tram_probability:
        tram_side = -1 if rng.random() < 0.65 else 1
    if params.get("tram") is not None:
        if params["tram"] not in TRAM_SIDES:
            raise ValueError(f"unknown tram {params['tram']!r}; choose {', '.join(TRAM_SIDES)}")
        tram_side = TRAM_SIDES.index(params["tram"])
        tram_side = -1 if tram_side == 1 else 1 if tram_side == 2 else 0
    parking_side = 0
    if kind != "motorway" and rng.random() < wc.parking_probability:
        parking_side = 1 if rng.random() < 0.7 else -1
    # lane surfaces: some lanes repaved in another tone, a darker oil band at the centre
    for i in range(n):
        cx.strip(edges[i], edges[i + 1], "asphalt2" if rng.random() < 0.2 else "asphalt")
        c = (edges[i] + edges[i + 1]) / 2
        cx.strip(c - 0.5, c + 0.5, "asphalt_centre")
    # separators between lanes
    if kind == "motorway":
        dash, gap = (wc.motorway_dash_m, wc.motorway_gap_m) if rng.random() < 0.7 \
            else (rc.dash_m, rc.gap_m)
    else:
        dash, gap = wc.urban_dash_m, float(rng.uniform(*wc.urban_gap_m))
    sep_w = float(rng.uniform(*wc.line_width_m))
    for i in range(1, n):
        if i == n_opp and kind != "motorway":        # centre line between the directions
            solid = rng.random() < 0.3
            cx.lines.append(_Line(edges[i], max(sep_w, 0.12), not solid, dash=dash, gap=gap))
        else:
            cx.lines.append(_Line(edges[i], sep_w, True, dash=dash, gap=gap))
    # longitudinal seams (joints between paving passes): near some lane edges
    seams = []
    for i in range(n + 1):
        if rng.random() < 0.3:
            seams.append(edges[i] + rng.uniform(-0.45, 0.45))
    _roadside(cx, rng, wc, kind, 0.0, -1, tram_side < 0, parking_side < 0)
    _roadside(cx, rng, wc, kind, edges[-1], 1, tram_side > 0, parking_side > 0,
              params.get("right_border"))
    for x in seams:
        if edges[0] - 0.3 < x < edges[-1] + 0.3:
            w = float(rng.uniform(0.03, 0.08))
            cx.strip(x - w / 2, x + w / 2, "seam")
    if kind == "motorway" and rng.random() < wc.yellow_motorway_probability:
        for ln in cx.lines:
            if ln.x == 0.0 and not ln.dashed:
                ln.color = "yellow"
    # to road coordinates and ids left to right
    shift = edges[ego] + widths[ego] / 2
    items = [("line", ln.x - shift, ln) for ln in cx.lines] + \
            [("kerb", k.x - shift, k) for k in cx.kerbs]
    items.sort(key=lambda t: t[1])
    ego_l, ego_r = edges[ego] - shift, edges[ego + 1] - shift
    markings, kerbs = [], []
    phases: dict[tuple[float, float], float] = {}    # one phase per dash pattern
    for i, (what, d, obj) in enumerate(items, start=1):
        # a boundary at the ego lane's edge bounds it; a kerb behind an edge line does not
        role = "ego_left" if abs(d - ego_l) < 1e-9 else "ego_right" if abs(d - ego_r) < 1e-9 \
            else "other"
        if what == "line":
            markings.append(Marking(
                id=i, offset_m=float(d), width_m=obj.width, color=obj.color,
                dashed=obj.dashed, role=role, dash_m=obj.dash if obj.dashed else 0.0,
                gap_m=obj.gap if obj.dashed else 0.0,
                phase_m=phases.setdefault((obj.dash, obj.gap), float(rng.uniform(
                    0, obj.dash + obj.gap))) if obj.dashed else 0.0))
        else:
            kerbs.append(Kerb(id=i, offset_m=float(d), side=obj.side, role=role,
                              height_m=obj.height, top_width_m=obj.top))
    strips = tuple(Strip(float(a - shift), float(b - shift), srf, raised)
                   for a, b, srf, raised in cx.strips)
    return RoadLayout(
        markings=tuple(markings), lane_widths_m=tuple(widths), ego_lane=ego,
        asphalt_left_m=float(cx.asphalt[0] - shift), asphalt_right_m=float(cx.asphalt[1] - shift),
        kind=kind, kerbs=tuple(kerbs), strips=strips,
        rails_m=tuple(float(r - shift) for r in cx.rails),
        tracks_m=tuple(float(t - shift) for t in cx.tracks),
        parking_m=tuple((float(a - shift), float(b - shift)) for a, b in cx.parking),
        outer_m=(float(cx.outer[0] - shift), float(cx.outer[1] - shift)), oncoming_lanes=n_opp)
