"""Static scenery of the varied world beside the road: buildings, hedges, walls, trees,
lamp posts, sign posts, tram masts and wires, fences, guardrails, parked cars, and the
far backdrop on the horizon.

Objects stand at road coordinates ``(s, d)`` that repeat every ``period_m`` along the road
(the period of the sequence's ground texture, so the shadows drawn into that texture
fall where the objects stand). Their faces are built once per sequence
(:class:`~synthetic_data.primitives.ShapeBuilder`); :meth:`Scenery.shadows` gives the
shadow polygons on the ground for the sun of the sequence.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from synthetic_data.primitives import (
    DARK,
    FACADE,
    FOLIAGE,
    GLASS,
    METAL,
    NEVER,
    SOLID,
    Lighting,
    Placed,
    ShapeBuilder,
    Shapes,
)
from synthetic_data.road import RoadLayout

FACADES = ((236, 232, 222), (222, 210, 186), (200, 196, 190), (170, 166, 160),
           (176, 96, 72), (214, 196, 150), (240, 240, 238), (150, 140, 128))
# tree masses are dark in real frames (30-70 grey in the sun, darker in their own shade)
FOLIAGE_RGB = ((38, 54, 28), (30, 44, 24), (52, 68, 34), (46, 56, 30), (64, 76, 40))
METAL_RGB = ((120, 122, 124), (88, 92, 96), (150, 150, 146), (60, 74, 66))
SIGN_RGB = ((200, 30, 30), (30, 70, 170), (240, 200, 40), (236, 236, 236), (30, 120, 60))
VIEW_BEHIND_M = 8.0           # objects this far behind the camera may still be in view
VIEW_AHEAD_M = 170.0


@dataclass
class Obj:
    """One scenery object: ``kind`` and its parameters; ``s0``/``s1`` its extent."""
    kind: str
    s0: float
    s1: float
    d0: float
    d1: float
    height: float
    rgb: tuple
    extra: dict = field(default_factory=dict)


def _segments(s0: float, s1: float, step: float):
    n = max(1, int(math.ceil((s1 - s0) / step)))
    edges = np.linspace(s0, s1, n + 1)
    return zip(edges[:-1], edges[1:], strict=True)


class Scenery:
    """The sequence's static objects and backdrop. :meth:`shapes` builds their faces once
    (for a sun); :meth:`placed` gives the repeats of the period in view at ``s``."""

    def __init__(self, objects: list[Obj], wires: list[tuple], period_m: float,
                 backdrop: Backdrop):
        self.objects, self.wires, self.period_m, self.backdrop = objects, wires, period_m, \
            backdrop
        self._shapes: Shapes | None = None

    def counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for o in self.objects:
            out[o.kind] = out.get(o.kind, 0) + 1
        return dict(sorted(out.items()))

    def shapes(self, lighting: Lighting) -> Shapes:
        if self._shapes is None:
            b = ShapeBuilder(lighting)
            for o in self.objects:
                BUILD[o.kind](b, o)
            self._shapes = b.freeze()
        return self._shapes

    def placed(self, s_m: float, lighting: Lighting) -> list[Placed]:
        """The period's repeats that may be in view from ``s_m`` (world arc length)."""
        P = self.period_m
        base = math.floor((s_m - VIEW_BEHIND_M) / P) * P
        sh = self.shapes(lighting)
        return [Placed(sh, base - s_m), Placed(sh, base + P - s_m)]

    def wire_lines(self, s_m: float) -> list[np.ndarray]:
        """Overhead wires in view, each a polyline (n, 3) of (s, d, y) relative to the camera."""
        pts, keep = self.wire_points(s_m)
        return [p[k] for p, k in zip(pts, keep, strict=True)]

    def wire_points(self, s_m: float) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`wire_lines` as arrays: every wire in view at 7 points, (n, 7, 3) (s, d, y)
        relative to the camera, and (n, 7) bool, the points in the polyline (those more
        than 1 m ahead; at least two)."""
        if not self.wires:
            return np.zeros((0, 7, 3)), np.zeros((0, 7), dtype=bool)
        P = self.period_m
        base = math.floor((s_m - VIEW_BEHIND_M) / P) * P
        w = self._wire_array()
        a = np.concatenate([w[:, 0] + base - s_m, w[:, 0] + (base + P) - s_m])
        b = np.concatenate([w[:, 1] + base - s_m, w[:, 1] + (base + P) - s_m])
        rows = np.concatenate([w, w])
        t = np.linspace(0.0, 1.0, 7)
        s = a[:, None] + t * (b - a)[:, None]
        keep = s > 1.0
        ok = ~((b < 1.0) | (a > VIEW_AHEAD_M)) & (keep.sum(axis=1) >= 2)
        s, keep, rows = s[ok], keep[ok], rows[ok]
        y = rows[:, 3:4] - rows[:, 4:5] * 4 * t * (1 - t)
        return np.stack([s, np.broadcast_to(rows[:, 2:3], s.shape), y], axis=2), keep

    def _wire_array(self) -> np.ndarray:
        if getattr(self, "_wires_np", None) is None:
            self._wires_np = np.asarray(self.wires, dtype=np.float64).reshape(-1, 5)
        return self._wires_np

    def shadows(self, offset_per_m: tuple[float, float]) -> list[tuple[np.ndarray, str]]:
        """Shadow polygons on the ground, ((n, 2) arrays of (s, d), kind) for a sun that
        moves a point ``y`` metres up by ``y * offset_per_m`` in (s, d)."""
        ox, oy = offset_per_m
        out = []
        for o in self.objects:
            fn = SHADOW.get(o.kind)
            if fn is not None:
                out.extend(fn(o, ox, oy))
        return out


# ---------------------------------------------------------------- faces (once per sequence)
NEAR_DETAIL_M = 40.0           # long objects: fine segments nearer than this, coarse beyond


def _long_boxes(b: ShapeBuilder, s0: float, s1: float, fine: float, fn) -> None:
    """``fn(a, c, first, last)`` for segments of a long object along the road: ``fine``
    metres near the camera, 3 x ``fine`` beyond NEAR_DETAIL_M (a chord of the bend, whose
    error shrinks with distance in the image)."""
    for a, c in _segments(s0, s1, 3.0 * fine):
        b.detail(a, NEAR_DETAIL_M, NEVER)
        fn(a, c, a == s0, c == s1)
        b.detail(a, -NEVER, NEAR_DETAIL_M)
        for e, f in _segments(a, c, fine):
            fn(e, f, e == s0, f == s1)
    b.detail()


def _building(b: ShapeBuilder, o: Obj) -> None:
    side = o.extra["side"]
    front = o.d0 if side > 0 else o.d1
    b.object(0.5 * (o.s0 + o.s1), front, 2.0)
    roof = tuple(0.6 * c for c in o.rgb)

    def seg(a, c, first, last):
        b.box(a, c, o.d0, o.d1, 0.0, o.height, o.rgb, FACADE, top_rgb=roof,
              ends=(first, last))
    _long_boxes(b, o.s0, o.s1, 10.0, seg)
    # windows: a dark band per floor, facade piers between the windows, near only
    floor_h, pitch, win = o.extra["floor_m"], o.extra["pitch_m"], o.extra["window_m"]
    glass = o.extra["glass"]
    n_floors = int(o.height / floor_h)
    a0, a1 = o.s0 + 0.8, o.s1 - 0.8
    if a1 - a0 < pitch:
        return
    for a, c in _segments(a0, a1, 10.0):
        b.detail(a, -NEVER, 60.0)
        for f in range(n_floors):
            y0 = f * floor_h + 0.9 + (0.4 if f == 0 else 0.0)
            y1 = min(f * floor_h + floor_h - 0.6, o.height - 0.4)
            if y1 > y0:
                b.panel_d(a, c, front, y0, y1, glass, GLASS, -side)
    top = n_floors * floor_h - 0.4
    for p in np.arange(a0 + win, a1, pitch):
        b.detail(p, -NEVER, 45.0)
        b.panel_d(p, min(p + pitch - win, a1), front, 0.9, top, o.rgb, FACADE, -side)
    b.detail()


def _hedge(b: ShapeBuilder, o: Obj) -> None:
    mat = FOLIAGE if o.extra.get("foliage", True) else FACADE
    b.object(0.5 * (o.s0 + o.s1), 0.5 * (o.d0 + o.d1))

    def seg(a, c, first, last):
        b.box(a, c, o.d0, o.d1, 0.0, o.height, o.rgb, mat, ends=(first, last))
    _long_boxes(b, o.s0, o.s1, 8.0, seg)


def _tree(b: ShapeBuilder, o: Obj) -> None:
    s, d, e = o.s0, 0.5 * (o.d0 + o.d1), o.extra
    b.object(s, d)
    tw = e["trunk_w"]
    b.box(s - tw / 2, s + tw / 2, d - tw / 2, d + tw / 2, 0.0, e["crown_y"], (70, 58, 46),
          DARK, top=False)
    ang = np.linspace(0, 2 * np.pi, len(e["radii"]), endpoint=False)
    r = e["crown_r"] * np.asarray(e["radii"])
    b.outline(np.stack([np.full_like(ang, s), d + r * np.cos(ang),
                        e["crown_y"] + 0.85 * r * np.sin(ang)], axis=1), o.rgb, FOLIAGE)


def _pole(b: ShapeBuilder, o: Obj) -> None:
    s, d, e = o.s0, 0.5 * (o.d0 + o.d1), o.extra
    w = o.d1 - o.d0
    b.object(s, d)
    b.box(s - w / 2, s + w / 2, o.d0, o.d1, 0.0, o.height, o.rgb, METAL, top=False)
    arm = e.get("arm", 0.0)
    if arm:
        b.detail(s, -NEVER, 70.0)
        a0, a1 = sorted((d, d + arm))
        b.box(s - 0.05, s + 0.05, a0, a1, o.height - 0.15, o.height, o.rgb, METAL)
        tip = d + arm
        b.box(s - 0.25, s + 0.25, tip - 0.15, tip + 0.15, o.height - 0.3, o.height - 0.1,
              (200, 200, 196), METAL)
        b.detail()
    plate = e.get("plate")
    if plate is not None:
        pw, ph, rgb, shape = plate
        yc = o.height - ph / 2
        col = tuple(0.95 * c for c in rgb)
        if shape == "round":
            ang = np.linspace(0, 2 * np.pi, 14, endpoint=False)
            b.outline(np.stack([np.full_like(ang, s - 0.05), d + pw / 2 * np.cos(ang),
                                yc + ph / 2 * np.sin(ang)], axis=1), col, SOLID)
        elif shape == "triangle":
            b.outline(np.array([(s - 0.05, d - pw / 2, yc + ph / 2),
                                (s - 0.05, d + pw / 2, yc + ph / 2),
                                (s - 0.05, d, yc - ph / 2)]), col, SOLID)
        else:
            b.panel_s(s - 0.05, d - pw / 2, d + pw / 2, yc - ph / 2, yc + ph / 2, rgb, SOLID)
    if e.get("lights"):
        b.box(s - 0.2, s + 0.05, d - 0.18, d + 0.18, o.height - 0.05, o.height + 0.9,
              (30, 32, 34), DARK)
        b.panel_s(s - 0.21, d - 0.1, d + 0.1, o.height + 0.55, o.height + 0.75,
                  e["lights"], SOLID, lit=False)


def _fence(b: ShapeBuilder, o: Obj) -> None:
    d, e = 0.5 * (o.d0 + o.d1), o.extra
    pitch, h = e["pitch"], o.height
    b.object(0.5 * (o.s0 + o.s1), d)

    def seg(a, c, first, last):
        for y in e["rails"]:
            b.box(a, c, d - 0.03, d + 0.03, y - 0.04, y, o.rgb, METAL, top=False,
                  ends=(first, last))
    _long_boxes(b, o.s0, o.s1, 10.0, seg)
    for p in np.arange(math.ceil(o.s0 / pitch) * pitch, o.s1, pitch):
        b.detail(p, -NEVER, 25.0)        # posts further away are a pixel or two
        b.box(p - 0.04, p + 0.04, d - 0.04, d + 0.04, 0.0, h, o.rgb, METAL, top=False)
    b.detail()


def _guardrail(b: ShapeBuilder, o: Obj) -> None:
    d = 0.5 * (o.d0 + o.d1)
    b.object(0.5 * (o.s0 + o.s1), d)

    def seg(a, c, first, last):
        b.box(a, c, d - 0.05, d + 0.05, 0.45, 0.75, o.rgb, METAL, top=False,
              ends=(first, last))
    _long_boxes(b, o.s0, o.s1, 4.0, seg)
    for p in np.arange(o.s0, o.s1, 4.0):
        b.detail(p, -NEVER, 20.0)
        b.box(p - 0.06, p + 0.06, d - 0.06, d + 0.06, 0.0, 0.5, (90, 90, 90), METAL, top=False)
    b.detail()


def _parked(b: ShapeBuilder, o: Obj) -> None:
    from synthetic_data.traffic import build_car
    build_car(b, o.s0, 0.5 * (o.d0 + o.d1), o.extra["car"])


BUILD = {"building": _building, "hedge": _hedge, "wall": _hedge, "tree": _tree,
         "pole": _pole, "fence": _fence, "guardrail": _guardrail, "parked": _parked}


# ---------------------------------------------------------------- shadows (per sequence)
def _prism(o: Obj, ox: float, oy: float, y0: float, y1: float):
    base = np.array([(o.s0, o.d0), (o.s1, o.d0), (o.s1, o.d1), (o.s0, o.d1)])
    pts = np.concatenate([base + (ox * y0, oy * y0), base + (ox * y1, oy * y1)])
    return _hull(pts)


def _hull(pts: np.ndarray) -> np.ndarray:
    import cv2
    return cv2.convexHull(pts.astype(np.float32)).reshape(-1, 2).astype(np.float64)


def _shadow_box(o: Obj, ox, oy):
    return [(_prism(o, ox, oy, 0.0, o.height), "solid")]


def _shadow_tree(o: Obj, ox, oy):
    e = o.extra
    s, d = o.s0, 0.5 * (o.d0 + o.d1)
    ang = np.linspace(0, 2 * np.pi, len(e["radii"]), endpoint=False)
    r = e["crown_r"] * np.asarray(e["radii"])
    cy = e["crown_y"]
    # the crown as a squashed ball: its outline moved along the sun's offset
    crown = np.stack([s + ox * cy + r * np.cos(ang) * (1 + 0.3 * abs(ox)),
                      d + oy * cy + r * np.sin(ang) * (1 + 0.3 * abs(oy))], axis=1)
    tw = e["trunk_w"]
    trunk = _hull(np.array([(s - tw / 2, d), (s + tw / 2, d),
                            (s + ox * cy - tw / 2, d + oy * cy),
                            (s + ox * cy + tw / 2, d + oy * cy)]))
    return [(crown, "tree"), (trunk, "solid")]


def _shadow_pole(o: Obj, ox, oy):
    s, d = o.s0, 0.5 * (o.d0 + o.d1)
    w = max(o.d1 - o.d0, 0.08)
    h = o.height
    out = [(_hull(np.array([(s - w / 2, d - w / 2), (s + w / 2, d + w / 2),
                            (s + ox * h - w / 2, d + oy * h - w / 2),
                            (s + ox * h + w / 2, d + oy * h + w / 2)])), "solid")]
    arm = o.extra.get("arm", 0.0)
    if arm:
        out.append((_hull(np.array([(s + ox * h - 0.05, d + oy * h),
                                    (s + ox * h + 0.05, d + oy * h),
                                    (s + ox * h - 0.05, d + arm + oy * h),
                                    (s + ox * h + 0.05, d + arm + oy * h)])), "solid"))
    plate = o.extra.get("plate")
    if plate is not None:
        pw, ph = plate[0], plate[1]
        y0, y1 = h - ph, h
        out.append((_hull(np.array([(s + ox * y0, d - pw / 2 + oy * y0),
                                    (s + ox * y0, d + pw / 2 + oy * y0),
                                    (s + ox * y1, d - pw / 2 + oy * y1),
                                    (s + ox * y1, d + pw / 2 + oy * y1)])), "solid"))
    return out


def _shadow_guardrail(o: Obj, ox, oy):
    return [(_prism(o, ox, oy, 0.45, 0.75), "solid")]


def _shadow_parked(o: Obj, ox, oy):
    car = o.extra["car"]
    body = Obj("x", o.s0, o.s0 + car.length_m, 0.5 * (o.d0 + o.d1) - car.width_m / 2,
               0.5 * (o.d0 + o.d1) + car.width_m / 2, car.height_m, ())
    return [(_prism(body, ox, oy, 0.3, car.height_m), "solid")]


SHADOW = {"building": _shadow_box, "hedge": _shadow_box, "wall": _shadow_box,
          "tree": _shadow_tree, "pole": _shadow_pole, "guardrail": _shadow_guardrail,
          "parked": _shadow_parked}


# ---------------------------------------------------------------- backdrop
@dataclass
class Backdrop:
    """The far horizon: heights (degrees of elevation) and colours by azimuth bin."""
    height_deg: np.ndarray      # (N,)
    colour: np.ndarray          # (N, 3) 0-255
    turns: float                # azimuth bins per radian / (2 pi)

    @staticmethod
    def random(rng: np.random.Generator, urban: bool, tree_rgb, haze_rgb) -> Backdrop:
        n = 4096
        az = np.arange(n)
        tl = np.zeros(n)
        for k, amp in ((3, 0.5), (11, 0.35), (37, 0.25), (131, 0.15), (401, 0.08),
                       (1301, 0.05)):
            tl += amp * np.sin(2 * np.pi * k * az / n + rng.uniform(0, 2 * np.pi))
        base = float(rng.uniform(0.4, 1.6))
        h = np.clip(base + float(rng.uniform(0.4, 1.1)) * tl, 0.1, 4.0)
        tree = np.asarray(tree_rgb, dtype=np.float64) * 0.7 + np.asarray(haze_rgb) * 0.3
        colour = np.tile(tree, (n, 1))
        # distant buildings: flat-topped blocks standing out of the treeline
        n_blocks = int(rng.integers(4, 24 if urban else 8))
        for _ in range(n_blocks):
            a = int(rng.integers(0, n))
            w = int(rng.integers(10, 90))
            top = float(rng.uniform(0.6, 3.5 if urban else 1.5))
            idx = (a + np.arange(w)) % n
            h[idx] = np.maximum(h[idx], top)
            c = np.asarray(FACADES[int(rng.integers(0, len(FACADES)))], dtype=np.float64)
            colour[idx] = 0.55 * c + 0.45 * np.asarray(haze_rgb)
        return Backdrop(h, colour, n / (2 * np.pi))


# ---------------------------------------------------------------- placement
def make_scenery(layout: RoadLayout, rng: np.random.Generator, period_m: float,
                 parked_cars: list, look) -> Scenery:
    """Place the objects of one sequence along ``period_m`` of road."""
    kind = layout.kind
    urban = kind != "motorway"
    objs: list[Obj] = []
    wires: list[tuple] = []
    P = period_m
    kerb_l = min((k.offset_m for k in layout.kerbs if k.side < 0), default=None)
    kerb_r = max((k.offset_m for k in layout.kerbs if k.side > 0), default=None)
    edge_l = kerb_l if kerb_l is not None else layout.asphalt_left_m
    edge_r = kerb_r if kerb_r is not None else layout.asphalt_right_m
    outer = layout.outer_m
    for sgn, edge, out_d in ((-1, edge_l, outer[0]), (1, edge_r, outer[1])):
        # buildings (urban), set back beyond the sidewalk or verge
        if urban and rng.random() < 0.5 or (not urban and rng.random() < 0.15):
            s = float(rng.uniform(0, 30))
            setback = float(rng.uniform(0.0, 12.0 if urban else 25.0))
            while s < P - 10:
                length = float(rng.uniform(12, 45))
                height = float(rng.uniform(6, 22))
                depth = float(rng.uniform(8, 16))
                front = out_d + sgn * (setback + rng.uniform(0, 2))
                d0, d1 = sorted((front, front + sgn * depth))
                facade = FACADES[int(rng.integers(0, len(FACADES)))]
                glass = tuple(float(v) for v in rng.uniform(25, 75) * np.array([0.9, 1.0, 1.1]))
                objs.append(Obj("building", s, min(s + length, P), d0, d1, height,
                                facade, dict(side=sgn, floor_m=float(rng.uniform(2.8, 3.4)),
                                             pitch_m=float(rng.uniform(2.4, 3.6)),
                                             window_m=float(rng.uniform(1.0, 1.6)),
                                             glass=glass)))
                s += length + float(rng.uniform(2, 30))
        # hedges and walls along the outer edge of the sidewalk / verge
        if rng.random() < (0.5 if urban else 0.2):
            rgb = FOLIAGE_RGB[int(rng.integers(0, len(FOLIAGE_RGB)))]
            wall = rng.random() < 0.3
            if wall:
                rgb = ((168, 86, 70), (150, 140, 126), (120, 112, 104))[int(rng.integers(0, 3))]
            s = float(rng.uniform(0, 20))
            while s < P - 5:
                length = float(rng.uniform(8, 60))
                th = float(rng.uniform(0.5, 1.5))
                d0, d1 = sorted((out_d + sgn * 0.2, out_d + sgn * (0.2 + th)))
                objs.append(Obj("wall" if wall else "hedge", s, min(s + length, P), d0, d1,
                                float(rng.uniform(0.8, 2.4)), rgb, dict(foliage=not wall)))
                s += length + float(rng.uniform(3, 40))
        # trees
        if rng.random() < (0.75 if urban else 0.6):
            avenue = rng.random() < 0.5
            s = float(rng.uniform(0, 10))
            rgb0 = np.asarray(FOLIAGE_RGB[int(rng.integers(0, len(FOLIAGE_RGB)))], float)
            while s < P:
                d = (edge + sgn * rng.uniform(0.8, 2.5)) if avenue else \
                    (out_d + sgn * rng.uniform(-1.0, 8.0))
                r = float(rng.uniform(2.5, 6.0))
                # an irregular but smooth crown outline (low-frequency wobble)
                ang = np.linspace(0, 2 * np.pi, 18, endpoint=False)
                radii = 1.0 + sum(float(rng.uniform(0.0, 0.12)) * np.cos(
                    k * ang + rng.uniform(0, 2 * np.pi)) for k in (2, 3, 5))
                objs.append(Obj("tree", s, s + 0.01, d - 0.2, d + 0.2, 0.0,
                                tuple(rgb0 * rng.uniform(0.8, 1.2)),
                                dict(crown_r=r, crown_y=float(rng.uniform(r + 1.0, r + 3.5)),
                                     trunk_w=float(rng.uniform(0.2, 0.4)),
                                     radii=tuple(float(v) for v in radii))))
                s += float(rng.uniform(7, 16) if avenue else rng.uniform(5, 45))
        # lamp posts with arms over the road
        if rng.random() < (0.8 if urban else 0.3):
            pitch = float(rng.uniform(25, 40))
            s = float(rng.uniform(0, pitch))
            h = float(rng.uniform(6.5, 10.0))
            rgb = METAL_RGB[int(rng.integers(0, len(METAL_RGB)))]
            arm = -sgn * float(rng.uniform(0.8, 2.5))
            while s < P:
                d = edge + sgn * float(rng.uniform(0.4, 1.0))
                objs.append(Obj("pole", s, s + 0.01, d - 0.08, d + 0.08, h, rgb,
                                dict(arm=arm)))
                s += pitch
        # signs and traffic lights
        n_signs = int(rng.integers(0, 6 if urban else 3))
        for _ in range(n_signs):
            s = float(rng.uniform(0, P))
            d = edge + sgn * float(rng.uniform(0.4, 1.5))
            shape = ("round", "triangle", "rect")[int(rng.integers(0, 3))]
            size = float(rng.uniform(0.6, 1.0 if shape != "rect" else 1.6))
            rgb = SIGN_RGB[int(rng.integers(0, len(SIGN_RGB)))]
            objs.append(Obj("pole", s, s + 0.01, d - 0.04, d + 0.04,
                            float(rng.uniform(2.2, 3.2)), (150, 150, 150),
                            dict(plate=(size, size * (0.6 if shape == "rect" else 1.0), rgb,
                                        shape))))
        if urban and rng.random() < 0.3:
            s = float(rng.uniform(0, P))
            d = edge + sgn * 0.6
            objs.append(Obj("pole", s, s + 0.01, d - 0.07, d + 0.07, 3.0, (40, 42, 44),
                            dict(lights=((220, 40, 30), (60, 200, 80))[int(rng.integers(0, 2))])))
        # fences and guardrails
        if not urban and rng.random() < 0.7:
            d = (layout.asphalt_left_m - 0.6) if sgn < 0 else (layout.asphalt_right_m + 0.6)
            objs.append(Obj("guardrail", 0.0, P, d - 0.05, d + 0.05, 0.75, (170, 172, 170)))
        elif rng.random() < 0.25:
            d = out_d + sgn * 0.1
            s = float(rng.uniform(0, 30))
            length = float(rng.uniform(30, P - s))
            objs.append(Obj("fence", s, s + length, d - 0.03, d + 0.03,
                            float(rng.uniform(1.0, 2.0)),
                            METAL_RGB[int(rng.integers(0, len(METAL_RGB)))],
                            dict(pitch=float(rng.uniform(2.0, 3.0)),
                                 rails=(0.5, float(rng.uniform(0.9, 2.0))))))
    # tram masts and the overhead wires over the tracks
    if layout.tracks_m:
        tracks = np.array(layout.tracks_m)
        side = 1 if tracks.mean() > 0 else -1
        d_mast = (tracks.max() + 2.0) if side > 0 else (tracks.min() - 2.0)
        pitch = float(rng.uniform(28, 40))
        s = float(rng.uniform(0, pitch))
        while s < P:
            objs.append(Obj("pole", s, s + 0.01, d_mast - 0.12, d_mast + 0.12, 7.5,
                            (96, 100, 96), dict(arm=float(tracks.mean() - d_mast) * 1.2)))
            s += pitch
        for tc in tracks:
            wires.append((0.0, P, float(tc), 5.8, 0.0))
            for k in range(int(P // pitch)):
                wires.append((k * pitch, (k + 1) * pitch, float(tc), 6.6, 0.5))
    for s, d, car in parked_cars:
        objs.append(Obj("parked", s, s + car.length_m, d - car.width_m / 2, d + car.width_m / 2,
                        car.height_m, car.rgb, dict(car=car)))
    haze = look.haze_rgb
    backdrop = Backdrop.random(rng, urban, look.treeline_rgb, haze)
    return Scenery(objs, wires, P, backdrop)
