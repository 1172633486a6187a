"""Solid objects over the ground (varied world): boxes, upright panels and outlines in
road coordinates, drawn far to near with OpenCV.

A vertex is ``(s, d, y)``: metres ahead of the camera along the road, right of the ego lane
centre-line, and above the road. Each frame maps the vertices onto the road's arc
(:func:`~synthetic_data.road.road_to_ground`), so a building or a parked car follows the
bend it stands on, clips the polygons at 0.5 m in front of the camera and fills them in
painter's order. Every filled pixel gets the primitive's material code in an object buffer:
the renderer marks those pixels occluded (labels behind them drop out) and gives each
material its own texture.

Faces are lit by the frame's sun: a face's colour is its albedo times
``(ambient + sun * max(0, n . L)) / (ambient + sun * sin(elevation))``, relative to the
lit ground (so the exposure of the ground and of the objects agree).

Quads are projected, culled and hazed as arrays; only the fills loop in Python.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from synthetic_data.road import RoadPose, road_to_ground

# material codes of the object buffer (0: nothing drawn)
SOLID, FOLIAGE, FACADE, GLASS, METAL, DARK = 1, 2, 3, 4, 5, 6
# relative texture amplitude of each material (index = code)
MATERIAL_TEXTURE = (0.0, 0.05, 0.42, 0.09, 0.05, 0.05, 0.03)
Z_NEAR_M = 0.5
SUBPIXEL_BITS = 4
MIN_AREA_PX = 0.3            # quads smaller than this (bounding box) are not drawn
# the six box normals: -s, +s, -d, +d, +y, -y
NORMALS = ((-1.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 1.0, 0.0),
           (0.0, 0.0, 1.0), (0.0, 0.0, -1.0))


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

    def factor(self, normal: tuple[float, float, float]) -> float:
        """Brightness of a surface with this normal relative to the lit road."""
        ls, ld, ly = self.towards_sun
        ndotl = max(0.0, normal[0] * ls + normal[1] * ld + normal[2] * ly)
        return (self.ambient + self.sun * ndotl) / (self.ambient + self.sun * max(ly, 0.05))


class Batch:
    """The primitives of one frame: add them in any order, then :meth:`draw` them.

    ``key`` orders objects (larger is drawn first: use the distance); primitives of one
    object keep the order they were added in.
    """

    def __init__(self, camera_d_m: float, camera_h_m: float, lighting: Lighting):
        self.cam_d, self.cam_h, self.light = camera_d_m, camera_h_m, lighting
        self.face_light = tuple(lighting.factor(n) for n in NORMALS)
        self.quads: list[tuple] = []        # 12 vertex floats
        self.quad_info: list[tuple] = []    # key, r, g, b, material
        self.outlines: list[tuple] = []     # key, order, verts (n, 3), rgb, material

    def box(self, key: float, s0: float, s1: float, d0: float, d1: float, y0: float,
            y1: float, rgb, material: int = SOLID, top_rgb=None, top: bool = True) -> None:
        """An axis-aligned box; only the faces the camera sees are added."""
        r, g, b = rgb
        fl = self.face_light
        q, qi = self.quads, self.quad_info
        if s0 > 0:                      # the face towards the camera
            q.append((s0, d0, y0, s0, d1, y0, s0, d1, y1, s0, d0, y1))
            qi.append((key, r * fl[0], g * fl[0], b * fl[0], material))
        elif s1 < 0:
            q.append((s1, d0, y0, s1, d1, y0, s1, d1, y1, s1, d0, y1))
            qi.append((key, r * fl[1], g * fl[1], b * fl[1], material))
        if self.cam_d < d0:
            q.append((s0, d0, y0, s1, d0, y0, s1, d0, y1, s0, d0, y1))
            qi.append((key, r * fl[2], g * fl[2], b * fl[2], material))
        elif self.cam_d > d1:
            q.append((s0, d1, y0, s1, d1, y0, s1, d1, y1, s0, d1, y1))
            qi.append((key, r * fl[3], g * fl[3], b * fl[3], material))
        if top and self.cam_h > y1:
            if top_rgb is not None:
                r, g, b = top_rgb
            q.append((s0, d0, y1, s1, d0, y1, s1, d1, y1, s0, d1, y1))
            qi.append((key, r * fl[4], g * fl[4], b * fl[4], material))
        elif top and self.cam_h < y0:
            q.append((s0, d0, y0, s1, d0, y0, s1, d1, y0, s0, d1, y0))
            qi.append((key, r * fl[5], g * fl[5], b * fl[5], material))

    def panel_d(self, key: float, s0: float, s1: float, d: float, y0: float, y1: float,
                rgb, material: int = SOLID) -> None:
        """An upright rectangle at constant ``d`` (a facade's window, a car's wheel)."""
        f = self.face_light[2 if self.cam_d < d else 3]
        self.quads.append((s0, d, y0, s1, d, y0, s1, d, y1, s0, d, y1))
        self.quad_info.append((key, rgb[0] * f, rgb[1] * f, rgb[2] * f, material))

    def panel_s(self, key: float, s: float, d0: float, d1: float, y0: float, y1: float,
                rgb, material: int = SOLID, lit: bool = True) -> None:
        """An upright rectangle at constant ``s`` facing the camera (a sign, a rear lamp)."""
        f = self.face_light[0] if lit else 1.0
        self.quads.append((s, d0, y0, s, d1, y0, s, d1, y1, s, d0, y1))
        self.quad_info.append((key, rgb[0] * f, rgb[1] * f, rgb[2] * f, material))

    def ground_quad(self, key: float, s0: float, s1: float, d0: float, d1: float, rgb,
                    material: int) -> None:
        """A flat rectangle on the road (a contact shadow), unlit."""
        self.quads.append((s0, d0, 0.0, s1, d0, 0.0, s1, d1, 0.0, s0, d1, 0.0))
        self.quad_info.append((key, float(rgb[0]), float(rgb[1]), float(rgb[2]), material))

    def outline(self, key: float, verts: np.ndarray, rgb, material: int) -> None:
        """Any simple polygon (n, 3) in road coordinates, unlit (a tree crown)."""
        # drawn after the quads added before it and before those added after it
        order = len(self.quads) - 0.5 + 1e-3 * len(self.outlines)
        self.outlines.append((key, order, np.asarray(verts, dtype=np.float64), tuple(rgb),
                              material))

    # ------------------------------------------------------------------ drawing
    def draw(self, out: np.ndarray, obj: np.ndarray, pose: RoadPose, K: np.ndarray,
             R: np.ndarray, haze=None) -> tuple[int, int]:
        """Fill every primitive into ``out`` (H, W, 3) float32 and its material into
        ``obj`` (H, W) uint8. ``haze = (k, distance_m, rgb)`` fades far primitives.
        Returns the range of image rows ``[first, last)`` anything was drawn in."""
        H, W = obj.shape
        scale = float(1 << SUBPIXEL_BITS)
        keys: list[float] = []
        orders: list[float] = []
        polys: list = []
        colours: list = []
        materials: list[int] = []
        convex: list[bool] = []
        row_lo, row_hi = H, 0
        if self.quads:
            V = np.asarray(self.quads, dtype=np.float64).reshape(-1, 3)
            info = np.asarray(self.quad_info, dtype=np.float64)
            P = self._to_camera(V, pose, R).reshape(-1, 4, 3)
            zc = P[..., 2]
            front = zc.min(axis=1) >= Z_NEAR_M
            partial = ~front & (zc.max(axis=1) >= Z_NEAR_M)
            with np.errstate(divide="ignore", invalid="ignore"):
                uv = (P @ K.T)[..., :2] / P[..., 2:3]
            uv = np.nan_to_num(uv, nan=-1e6, posinf=1e6, neginf=-1e6).clip(-1e6, 1e6)
            lo, hi = uv.min(axis=1), uv.max(axis=1)
            size = (hi - lo).prod(axis=1)
            inside = (hi[:, 0] >= 0) & (lo[:, 0] <= W) & (hi[:, 1] >= 0) & (lo[:, 1] <= H)
            keep = np.nonzero(front & inside & (size >= MIN_AREA_PX))[0]
            rgb = info[:, 1:4]
            if haze is not None:
                k, dist, fog = haze
                zm = np.maximum(zc.mean(axis=1), 0.0)
                kk = (k * (1.0 - np.exp(-zm / dist)))[:, None]
                rgb = rgb + kk * (np.asarray(fog) - rgb)
            if len(keep):
                ipts = np.rint(uv[keep] * scale).astype(np.int32)
                polys.extend(ipts)
                keys.extend(info[keep, 0].tolist())
                orders.extend(keep.tolist())
                colours.extend(rgb[keep].tolist())
                materials.extend(info[keep, 4].astype(int).tolist())
                convex.extend([True] * len(keep))
                row_lo = min(row_lo, int(max(lo[keep, 1].min(), 0)))
                row_hi = max(row_hi, int(min(hi[keep, 1].max() + 1, H)))
            for i in np.nonzero(partial)[0]:
                pts = _clip_near(P[i], K)
                if pts is None:
                    continue
                polys.append(np.rint(np.clip(pts, -1e6, 1e6) * scale).astype(np.int32))
                keys.append(float(info[i, 0]))
                orders.append(int(i))
                colours.append(rgb[i].tolist())
                materials.append(int(info[i, 4]))
                convex.append(True)
                row_lo = min(row_lo, int(max(pts[:, 1].min(), 0)))
                row_hi = max(row_hi, int(min(pts[:, 1].max() + 1, H)))
        for key, order, verts, rgb_o, material in self.outlines:
            P = self._to_camera(verts, pose, R)
            if P[:, 2].min() < Z_NEAR_M:
                continue
            uv = (P @ K.T)[:, :2] / P[:, 2:3]
            if uv[:, 0].max() < 0 or uv[:, 0].min() > W or uv[:, 1].max() < 0 \
                    or uv[:, 1].min() > H:
                continue
            if haze is not None:
                k, dist, fog = haze
                kk = k * (1.0 - math.exp(-max(float(P[:, 2].mean()), 0.0) / dist))
                rgb_o = tuple(c + kk * (f - c) for c, f in zip(rgb_o, fog, strict=True))
            polys.append(np.rint(uv * scale).astype(np.int32))
            keys.append(key)
            orders.append(order)
            colours.append(rgb_o)
            materials.append(material)
            convex.append(False)
            row_lo = min(row_lo, int(max(uv[:, 1].min(), 0)))
            row_hi = max(row_hi, int(min(uv[:, 1].max() + 1, H)))
        if not polys:
            return 0, 0
        fill, fillp, line8 = cv2.fillConvexPoly, cv2.fillPoly, cv2.LINE_8
        for i in np.lexsort((np.asarray(orders), -np.asarray(keys))).tolist():
            pts, material = polys[i], materials[i]
            if convex[i]:
                fill(out, pts, colours[i], line8, SUBPIXEL_BITS)
                fill(obj, pts, material, line8, SUBPIXEL_BITS)
            else:
                fillp(out, [pts], colours[i], line8, SUBPIXEL_BITS)
                fillp(obj, [pts], material, line8, SUBPIXEL_BITS)
        return row_lo, row_hi

    def _to_camera(self, V: np.ndarray, pose: RoadPose, R: np.ndarray) -> np.ndarray:
        x, z = road_to_ground(V[:, 0], V[:, 1], pose)
        return np.stack([x, self.cam_h - V[:, 2], z], axis=1) @ R.T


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
