"""Solid objects over the ground (varied world): boxes, upright panels and outlines in
road coordinates, drawn far to near with OpenCV.

A vertex is ``(s, d, y)``: metres along the road, right of the ego lane centre-line, and
above the road. A :class:`ShapeBuilder` collects an object's faces once per sequence (a
building, a parked car) or once per vehicle (moving traffic, placed at ``s = 0``); the
frozen :class:`Shapes` are then drawn each frame by :func:`draw`, which picks the faces
the camera sees, maps the vertices onto the road's arc
(:func:`~synthetic_data.road.road_to_ground`, so a building follows the bend it stands
on), clips them 0.5 m in front of the camera and fills them in painter's order. All of it
is array work; only the fills loop in Python.

Every filled pixel below the horizon gets its material code in an object buffer (the
renderer marks those pixels occluded, so labels behind them drop out); foliage gets it
everywhere (it is textured).

Faces are lit by the sequence's sun: a face's colour is its albedo times
``(ambient + sun * max(0, n . L)) / (ambient + sun * sin(elevation))``, relative to the
lit ground (so the exposure of the ground and of the objects agree).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from synthetic_data.road import RoadPose, road_to_ground

# material codes of the object buffer (0: nothing drawn)
SOLID, FOLIAGE, FACADE, GLASS, METAL, DARK = 1, 2, 3, 4, 5, 6
# relative texture amplitude of each material (index = code): foliage only (the image-space
# texture costs a pass over the pixels it covers)
MATERIAL_TEXTURE = (0.0, 0.0, 0.42, 0.0, 0.0, 0.0, 0.0)
TEXTURED = (FOLIAGE,)
Z_NEAR_M = 0.5
SUBPIXEL_BITS = 4
MIN_AREA_PX = 0.3            # faces smaller than this (bounding box) are not drawn
# face orientations: towards -s, +s, -d, +d, +y, -y, and "always drawn"
BACK, FRONT, LEFT, RIGHT, TOP, BOTTOM, ANY = range(7)
NORMALS = ((-1.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 1.0, 0.0),
           (0.0, 0.0, 1.0), (0.0, 0.0, -1.0), None)
OUTLINE_VERTS = 18
NEVER = 1e9
# per face kind: the axis of its plane (0 s, 1 d, 2 y, 3 none) and the side it faces
_FACE_AXIS = np.array([0, 0, 1, 1, 2, 2, 3])
_FACE_SIGN = np.array([1.0, -1.0, 1.0, -1.0, -1.0, 1.0, 1.0])


@dataclass(frozen=True)
class Lighting:
    """Sun and sky light of a sequence; ``towards_sun`` in (s, d, y) (unit vector)."""
    towards_sun: tuple[float, float, float]
    sun: float            # direct share of the ground's light
    ambient: float

    @staticmethod
    def from_angles(azimuth_rad: float, elevation_rad: float, sun: float) -> Lighting:
        ce = math.cos(elevation_rad)
        return Lighting((ce * math.cos(azimuth_rad), ce * math.sin(azimuth_rad),
                         math.sin(elevation_rad)), sun, 1.0 - sun)

    def factor(self, normal: tuple[float, float, float] | None) -> float:
        """Brightness of a surface with this normal relative to the lit road."""
        if normal is None:
            return 1.0
        ls, ld, ly = self.towards_sun
        ndotl = max(0.0, normal[0] * ls + normal[1] * ld + normal[2] * ly)
        return (self.ambient + self.sun * ndotl) / (self.ambient + self.sun * max(ly, 0.05))


class ShapeBuilder:
    """Collects faces. Each face carries its orientation and plane (to decide per frame
    whether the camera sees it), its object's reference point and painter's bias, and a
    level-of-detail window: drawn while ``lo <= ref + offset < hi`` (metres ahead)."""

    def __init__(self, lighting: Lighting):
        self.light = lighting
        self.face_light = tuple(lighting.factor(n) for n in NORMALS)
        self.quads: list[tuple] = []
        self.info: list[tuple] = []      # face, plane, r, g, b, material, ks, kd, bias,
        #                                  lod_ref, lod_lo, lod_hi, s_min, s_max
        self.outlines: list[np.ndarray] = []
        self.outline_info: list[tuple] = []
        self.key = (0.0, 0.0, 0.0)
        self.lod = (0.0, -NEVER, NEVER)

    def object(self, ks: float, kd: float, bias: float = 0.0) -> None:
        """Start an object: its faces are ordered by the distance to ``(ks, kd)``."""
        self.key = (ks, kd, bias)
        self.lod = (0.0, -NEVER, NEVER)

    def detail(self, ref: float = 0.0, lo: float = -NEVER, hi: float = NEVER) -> None:
        """Level of detail for the faces added next (``ref`` in the object's s)."""
        self.lod = (ref, lo, hi)

    def _face(self, verts: tuple, face: int, plane: float, rgb, material: int) -> None:
        f = self.face_light[face]
        s_vals = verts[0::3]
        self.quads.append(verts)
        self.info.append((face, plane, rgb[0] * f, rgb[1] * f, rgb[2] * f, material)
                         + self.key + self.lod + (min(s_vals), max(s_vals)))

    def box(self, s0: float, s1: float, d0: float, d1: float, y0: float, y1: float, rgb,
            material: int, top_rgb=None, top: bool = True,
            ends: tuple[bool, bool] = (True, True)) -> None:
        """An axis-aligned box: its side faces, its ends (``ends``: back, front; off for the
        inner ends of a long object's segments), its top (and bottom, seen from below)."""
        if ends[0]:
            self._face((s0, d0, y0, s0, d1, y0, s0, d1, y1, s0, d0, y1), BACK, s0, rgb,
                       material)
        if ends[1]:
            self._face((s1, d0, y0, s1, d1, y0, s1, d1, y1, s1, d0, y1), FRONT, s1, rgb,
                       material)
        self._face((s0, d0, y0, s1, d0, y0, s1, d0, y1, s0, d0, y1), LEFT, d0, rgb, material)
        self._face((s0, d1, y0, s1, d1, y0, s1, d1, y1, s0, d1, y1), RIGHT, d1, rgb, material)
        if top:
            self._face((s0, d0, y1, s1, d0, y1, s1, d1, y1, s0, d1, y1), TOP, y1,
                       rgb if top_rgb is None else top_rgb, material)
            self._face((s0, d0, y0, s1, d0, y0, s1, d1, y0, s0, d1, y0), BOTTOM, y0, rgb,
                       material)

    def panel_d(self, s0: float, s1: float, d: float, y0: float, y1: float, rgb,
                material: int, facing: int) -> None:
        """An upright rectangle at constant ``d`` seen from the ``facing`` side (-1: from
        smaller d): a facade's window, a car's wheel."""
        self._face((s0, d, y0, s1, d, y0, s1, d, y1, s0, d, y1), LEFT if facing < 0 else RIGHT,
                   d, rgb, material)

    def panel_s(self, s: float, d0: float, d1: float, y0: float, y1: float, rgb,
                material: int, lit: bool = True) -> None:
        """An upright rectangle at constant ``s`` seen from behind (a sign, a rear lamp)."""
        f = 1.0 if lit else 1.0 / self.face_light[BACK]
        self._face((s, d0, y0, s, d1, y0, s, d1, y1, s, d0, y1), BACK, s,
                   tuple(c * f for c in rgb), material)

    def ground_quad(self, s0: float, s1: float, d0: float, d1: float, rgb,
                    material: int) -> None:
        """A flat rectangle on the road (a contact shadow), unlit, always drawn."""
        self._face((s0, d0, 0.0, s1, d0, 0.0, s1, d1, 0.0, s0, d1, 0.0), ANY, 0.0, rgb,
                   material)

    def outline(self, verts: np.ndarray, rgb, material: int) -> None:
        """A simple polygon (n <= 18, 3) at constant s seen from behind, unlit."""
        v = np.asarray(verts, dtype=np.float64)
        if len(v) < OUTLINE_VERTS:
            v = np.concatenate([v, np.repeat(v[-1:], OUTLINE_VERTS - len(v), 0)])
        self.outlines.append(v)
        self.outline_info.append((float(v[0, 0]), rgb[0], rgb[1], rgb[2], material) + self.key
                                 + self.lod + (len(self.quads),))

    def freeze(self) -> Shapes:
        return Shapes(self)


class Shapes:
    """Frozen faces of many objects as arrays (see :class:`ShapeBuilder`)."""

    def __init__(self, b: ShapeBuilder):
        n = len(b.quads)
        self.verts = np.asarray(b.quads, dtype=np.float64).reshape(n, 4, 3)
        info = np.asarray(b.info, dtype=np.float64).reshape(n, 14)
        self.face = info[:, 0].astype(np.int64)
        self.plane, self.rgb, self.material = info[:, 1], info[:, 2:5], info[:, 5].astype(int)
        self.ks, self.kd, self.bias = info[:, 6], info[:, 7], info[:, 8]
        self.lod_ref, self.lod_lo, self.lod_hi = info[:, 9], info[:, 10], info[:, 11]
        self.s_min, self.s_max = info[:, 12], info[:, 13]
        self.order = np.arange(n, dtype=np.float64)
        # the facing test as one comparison: the plane's coordinate (s, d or y; moved
        # by the placement) against the camera's, on the side the face looks to
        self._axis = _FACE_AXIS[self.face]
        self._sign = _FACE_SIGN[self.face]
        m = len(b.outlines)
        self.o_verts = (np.stack(b.outlines) if m else
                        np.zeros((0, OUTLINE_VERTS, 3)))
        oi = np.asarray(b.outline_info, dtype=np.float64).reshape(m, 12)
        self.o_s, self.o_rgb, self.o_material = oi[:, 0], oi[:, 1:4], oi[:, 4].astype(int)
        self.o_ks, self.o_kd, self.o_bias = oi[:, 5], oi[:, 6], oi[:, 7]
        self.o_lod_ref, self.o_lod_lo, self.o_lod_hi = oi[:, 8], oi[:, 9], oi[:, 10]
        self.o_order = oi[:, 11] - 0.5          # just before the next quad of its object

    def visible(self, offset: float, cam_d: float, cam_h: float, d_shift: float = 0.0,
                near_m: float = -8.0, far_m: float = 170.0) -> np.ndarray:
        """Indices of the faces the camera can see with the shapes moved ``offset`` along
        the road (and ``d_shift`` across it)."""
        # BACK: p + offset > 0, FRONT: < 0; LEFT: p + d_shift > cam_d, RIGHT: <;
        # BOTTOM: p > cam_h, TOP: <; ANY: always (a - b > 0 exactly when a > b)
        axis = self._axis
        rel = self.plane + np.array([offset, d_shift, 0.0, 0.0])[axis]
        rel -= np.array([0.0, cam_d, cam_h, -np.inf])[axis]
        rel *= self._sign
        ok = rel > 0.0
        ok &= self.s_max + offset > near_m
        ok &= self.s_min + offset < far_m
        ref = self.lod_ref + offset
        ok &= ref >= self.lod_lo
        ok &= ref < self.lod_hi
        return np.flatnonzero(ok)

    def visible_outlines(self, offset: float, near_m: float = 1.0,
                         far_m: float = 170.0) -> np.ndarray:
        s = self.o_s + offset
        ref = self.o_lod_ref + offset
        return np.nonzero((s > near_m) & (s < far_m) & (ref >= self.o_lod_lo)
                          & (ref < self.o_lod_hi))[0]


@dataclass
class Placed:
    """Shapes moved ``offset`` along and ``d_shift`` across the road for this frame."""
    shapes: Shapes
    offset: float
    d_shift: float = 0.0


def draw(placed: list[Placed], out: np.ndarray, obj: np.ndarray, pose: RoadPose,
         cam_h: float, K: np.ndarray, R: np.ndarray, haze=None,
         horizon_row: float = 0.0) -> tuple[tuple[int, int, int, int],
                                                list[tuple[int, int, int, int]]]:
    """Fill the visible faces into ``out`` (H, W, 3) float32 and their materials into
    ``obj`` (H, W) uint8 (below ``horizon_row`` or textured). ``haze = (k, distance_m,
    rgb)`` fades far faces. Returns the box ``(row0, row1, col0, col1)`` of the textured
    ones (empty when row1 <= row0) and disjoint boxes within it that hold all their
    pixels."""
    H, W = obj.shape
    cam_d = pose.offset_m
    verts, rgb, mat, key, order = [], [], [], [], []
    outlines = []
    for k, pl in enumerate(placed):
        sh = pl.shapes
        i = sh.visible(pl.offset, cam_d, cam_h, pl.d_shift)
        if len(i):
            v = sh.verts[i]
            v += (pl.offset, pl.d_shift, 0.0)       # (fancy indexing made a copy)
            verts.append(v)
            rgb.append(sh.rgb[i])
            mat.append(sh.material[i])
            key.append(np.hypot(np.maximum(sh.ks[i] + pl.offset, 0.0),
                                sh.kd[i] + pl.d_shift - cam_d) + sh.bias[i])
            order.append(sh.order[i] + 1e6 * k)
        if len(sh.o_s):
            j = sh.visible_outlines(pl.offset)
            if len(j):
                v = sh.o_verts[j]
                v += (pl.offset, pl.d_shift, 0.0)
                outlines.append((v, sh.o_rgb[j], sh.o_material[j],
                                 np.hypot(sh.o_ks[j] + pl.offset,
                                          sh.o_kd[j] + pl.d_shift - cam_d)
                                 + sh.o_bias[j], sh.o_order[j] + 1e6 * k))
    if not verts and not outlines:
        return (0, 0, 0, 0), []
    scale = float(1 << SUBPIXEL_BITS)
    # the candidate polygons in three groups, in this order (ties of the painter's key and
    # order keep it): quads wholly in front of the near plane, quads clipped at it, outlines;
    # per group the points (int, subpixel), colour, material, painter's key and order,
    # convex or not, lowest row (float)
    groups = []
    if verts:
        V = np.concatenate(verts)
        P = _to_camera(V.reshape(-1, 3), pose, cam_h, R).reshape(-1, 4, 3)
        C = np.concatenate(rgb)
        M = np.concatenate(mat)
        KEY = np.concatenate(key)
        ORD = np.concatenate(order)
        zc = P[..., 2]
        front = _over_vertices(np.minimum, zc) >= Z_NEAR_M
        partial = ~front & (_over_vertices(np.maximum, zc) >= Z_NEAR_M)
        uv = _project(P, K)
        lo, hi = _over_vertices(np.minimum, uv), _over_vertices(np.maximum, uv)
        inside = (hi[:, 0] >= 0) & (lo[:, 0] <= W) & (hi[:, 1] >= 0) & (lo[:, 1] <= H)
        ext = hi - lo
        keep = np.flatnonzero(front & inside & (ext[:, 0] * ext[:, 1] >= MIN_AREA_PX))
        if haze is not None:
            hk, dist, fog = haze
            kk = (hk * (1.0 - np.exp(-np.maximum(zc.mean(axis=1), 0.0) / dist)))[:, None]
            C = C + kk * (np.asarray(fog) - C)
        if len(keep):
            groups.append((np.rint(uv[keep] * scale).astype(np.int32), C[keep], M[keep],
                           KEY[keep], ORD[keep], True, hi[keep, 1]))
        clipped = []
        for i in np.flatnonzero(partial).tolist():
            pts = _clip_near(P[i], K)
            if pts is not None:
                clipped.append((np.rint(np.clip(pts, -1e6, 1e6) * scale).astype(np.int32), i,
                                float(pts[:, 1].max())))
        if clipped:
            sel = [i for _, i, _ in clipped]
            groups.append(([p for p, _, _ in clipped], C[sel], M[sel], KEY[sel], ORD[sel],
                           True, np.array([b for _, _, b in clipped])))
    if outlines:
        # all placements' outlines at once (the same per-point arithmetic)
        v, c, m, kk_, oo = (np.concatenate(x) for x in zip(*outlines, strict=True))
        n, nv = v.shape[:2]
        P = _to_camera(v.reshape(-1, 3), pose, cam_h, R).reshape(n, nv, 3)
        zc = P[..., 2]
        ok = zc.min(axis=1) >= Z_NEAR_M
        uv = ((P.reshape(-1, 3) @ K.T).reshape(P.shape)[..., :2]
              / np.maximum(P[..., 2:3], 1e-6))
        lo, hi = uv.min(axis=1), uv.max(axis=1)
        ok &= (hi[:, 0] >= 0) & (lo[:, 0] <= W) & (hi[:, 1] >= 0) & (lo[:, 1] <= H)
        if haze is not None:
            hk, dist, fog = haze
            f = (hk * (1.0 - np.exp(-np.maximum(zc.mean(axis=1), 0.0) / dist)))[:, None]
            c = c + f * (np.asarray(fog) - c)
        sel = np.flatnonzero(ok)
        if len(sel):
            groups.append((np.rint(uv[sel] * scale).astype(np.int32), c[sel], m[sel],
                           kk_[sel], oo[sel], False, hi[sel, 1]))
    if not groups:
        return (0, 0, 0, 0), []
    polys = [p for g in groups for p in g[0]]
    colours, materials, keys, orders = (np.concatenate([g[j] for g in groups])
                                        for j in range(1, 5))
    convex = np.concatenate([np.full(len(g[1]), g[5]) for g in groups])
    textured = materials == TEXTURED[0]
    for t in TEXTURED[1:]:
        textured |= materials == t
    # the material goes into the object buffer below the horizon, and wherever textured
    to_obj = textured | (np.concatenate([g[6] for g in groups]) >= horizon_row - 1.0)
    fill, fillp, line8 = cv2.fillConvexPoly, cv2.fillPoly, cv2.LINE_8
    order = np.lexsort((orders, -keys))
    for i, col, mat, cvx, to in zip(order.tolist(), colours[order].tolist(),
                                    materials[order].tolist(), convex[order].tolist(),
                                    to_obj[order].tolist(), strict=True):
        pts = polys[i]
        if cvx:
            fill(out, pts, col, line8, SUBPIXEL_BITS)
            if to:
                fill(obj, pts, mat, line8, SUBPIXEL_BITS)
        else:
            fillp(out, [pts], col, line8, SUBPIXEL_BITS)
            if to:
                fillp(obj, [pts], mat, line8, SUBPIXEL_BITS)
    if not textured.any():
        return (0, 0, 0, 0), []
    # per textured polygon its pixel box (vertices' pixels, one more on each side: a fill
    # rounds its subpixel vertices to the nearest pixel), group by group
    los, his = [], []
    start = 0
    for g in groups:
        t = textured[start:start + len(g[1])]
        start += len(g[1])
        if not t.any():
            continue
        if isinstance(g[0], np.ndarray):
            pts = g[0][t]
            if pts.shape[1] == 4:
                los.append(_over_vertices(np.minimum, pts))
                his.append(_over_vertices(np.maximum, pts))
            else:
                los.append(pts.min(axis=1))
                his.append(pts.max(axis=1))
        else:
            pts = [p for p, tt in zip(g[0], t.tolist(), strict=True) if tt]
            los.append(np.array([p.min(axis=0) for p in pts]).reshape(-1, 2))
            his.append(np.array([p.max(axis=0) for p in pts]).reshape(-1, 2))
    lo = np.concatenate(los) >> SUBPIXEL_BITS
    hi = np.concatenate(his) >> SUBPIXEL_BITS
    box = (max(int(lo[:, 1].min()), 0), min(int(hi[:, 1].max()) + 1, H),
           max(int(lo[:, 0].min()), 0), min(int(hi[:, 0].max()) + 1, W))
    return box, _column_groups(lo - 1, hi + 2, box)


def _over_vertices(fn, a: np.ndarray) -> np.ndarray:
    """``fn.reduce(a, axis=1)`` of ``a`` (n, vertices, ...) as elementwise calls, vertex by
    vertex: numpy's reduction over a short axis costs several times more (the same values
    for min and max)."""
    r = fn(a[:, 0], a[:, 1])
    for j in range(2, a.shape[1]):
        fn(r, a[:, j], out=r)
    return r


def _project(P: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pixels (n, 4, 2) of camera-frame points (n, 4, 3), non-finite ones clipped far off
    the image. One (4n, 3) matrix product: numpy's stacked product calls BLAS once per
    face (the same values, row by row)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = (P.reshape(-1, 3) @ K.T).reshape(P.shape)[..., :2] / P[..., 2:3]
    return np.nan_to_num(uv, nan=-1e6, posinf=1e6, neginf=-1e6).clip(-1e6, 1e6)


def _column_groups(lo: np.ndarray, hi: np.ndarray,
                   box: tuple[int, int, int, int]) -> list[tuple[int, int, int, int]]:
    """Disjoint boxes ``(row0, row1, col0, col1)`` inside ``box`` that cover the boxes
    ``[lo, hi)`` ((n, 2) x, y): those whose columns overlap are merged (trees on both
    sides of the road: two boxes, not one across the road)."""
    a, b, c0, c1 = box
    if b <= a or c1 <= c0:
        return []
    order = np.argsort(lo[:, 0], kind="stable")
    groups = []
    for x0, x1, y0, y1 in zip(lo[order, 0].tolist(), hi[order, 0].tolist(),
                              lo[order, 1].tolist(), hi[order, 1].tolist(), strict=True):
        if groups and x0 <= groups[-1][3]:
            g = groups[-1]
            groups[-1] = [min(g[0], y0), max(g[1], y1), g[2], max(g[3], x1)]
        else:
            groups.append([y0, y1, x0, x1])
    out = []
    for y0, y1, x0, x1 in groups:
        g = (max(y0, a), min(y1, b), max(x0, c0), min(x1, c1))
        if g[1] > g[0] and g[3] > g[2]:
            out.append(g)
    return out


def _to_camera(V: np.ndarray, pose: RoadPose, cam_h: float, R: np.ndarray) -> np.ndarray:
    x, z = road_to_ground(V[:, 0], V[:, 1], pose)
    return np.stack([x, cam_h - V[:, 2], z], axis=1) @ R.T


def _clip_near(P: np.ndarray, K: np.ndarray) -> np.ndarray | None:
    """Sutherland-Hodgman clip of a convex polygon (n, 3, camera frame) to z >= Z_NEAR_M,
    projected to pixels."""
    out = []
    n = len(P)
    for i in range(n):
        a, b = P[i], P[(i + 1) % n]
        ina, inb = a[2] >= Z_NEAR_M, b[2] >= Z_NEAR_M
        if ina:
            out.append(a)
        if ina != inb:
            t = (Z_NEAR_M - a[2]) / (b[2] - a[2])
            out.append(a + t * (b - a))
    if len(out) < 3:
        return None
    Q = np.array(out)
    q = Q @ K.T
    return q[:, :2] / q[:, 2:3]
