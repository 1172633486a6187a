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
MATERIAL_TEXTURE = (0.0, 0.05, 0.42, 0.09, 0.05, 0.04, 0.03)
Z_NEAR_M = 0.5
SUBPIXEL_BITS = 4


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
        self.verts: list[np.ndarray] = []
        self.polys: list[tuple[float, int, int, int, tuple, int, bool]] = []
        self.n = 0

    def _add(self, key: float, verts: np.ndarray, rgb, material: int, convex: bool = True):
        self.polys.append((key, len(self.polys), self.n, len(verts), tuple(rgb), material,
                           convex))
        self.verts.append(verts)
        self.n += len(verts)

    def box(self, key: float, s0: float, s1: float, d0: float, d1: float, y0: float,
            y1: float, rgb, material: int = SOLID, top_rgb=None) -> None:
        """An axis-aligned box; only the faces the camera sees are added."""
        rgb = np.asarray(rgb, dtype=np.float64)
        faces = []
        if s0 > 0:                      # the face towards the camera
            faces.append(((s0, d0, y0), (s0, d1, y0), (s0, d1, y1), (s0, d0, y1), (-1, 0, 0)))
        if s1 < 0:
            faces.append(((s1, d0, y0), (s1, d1, y0), (s1, d1, y1), (s1, d0, y1), (1, 0, 0)))
        if self.cam_d < d0:
            faces.append(((s0, d0, y0), (s1, d0, y0), (s1, d0, y1), (s0, d0, y1), (0, -1, 0)))
        if self.cam_d > d1:
            faces.append(((s0, d1, y0), (s1, d1, y0), (s1, d1, y1), (s0, d1, y1), (0, 1, 0)))
        if self.cam_h > y1:
            faces.append(((s0, d0, y1), (s1, d0, y1), (s1, d1, y1), (s0, d1, y1), (0, 0, 1)))
        elif self.cam_h < y0:
            faces.append(((s0, d0, y0), (s1, d0, y0), (s1, d1, y0), (s0, d1, y0), (0, 0, -1)))
        for *corners, normal in faces:
            col = (top_rgb if normal == (0, 0, 1) and top_rgb is not None else rgb)
            self._add(key, np.array(corners, dtype=np.float64),
                      np.asarray(col) * self.light.factor(normal), material)

    def panel_d(self, key: float, s0: float, s1: float, d: float, y0: float, y1: float,
                rgb, material: int = SOLID, normal_d: float = 0.0) -> None:
        """An upright rectangle at constant ``d`` (a facade's window, a car's side window)."""
        n = (0.0, normal_d or (-1.0 if self.cam_d < d else 1.0), 0.0)
        self._add(key, np.array([(s0, d, y0), (s1, d, y0), (s1, d, y1), (s0, d, y1)]),
                  np.asarray(rgb, dtype=np.float64) * self.light.factor(n), material)

    def panel_s(self, key: float, s: float, d0: float, d1: float, y0: float, y1: float,
                rgb, material: int = SOLID, lit: bool = True) -> None:
        """An upright rectangle at constant ``s`` facing the camera (a sign, a rear window)."""
        f = self.light.factor((-1.0, 0.0, 0.0)) if lit else 1.0
        self._add(key, np.array([(s, d0, y0), (s, d1, y0), (s, d1, y1), (s, d0, y1)]),
                  np.asarray(rgb, dtype=np.float64) * f, material)

    def outline(self, key: float, verts: np.ndarray, rgb, material: int) -> None:
        """Any simple polygon (n, 3) in road coordinates, unlit (a tree crown)."""
        self._add(key, np.asarray(verts, dtype=np.float64), rgb, material, convex=False)

    # ------------------------------------------------------------------ drawing
    def draw(self, out: np.ndarray, obj: np.ndarray, pose: RoadPose, K: np.ndarray,
             R: np.ndarray, haze=None) -> None:
        """Fill every primitive into ``out`` (H, W, 3) float32 and its material into
        ``obj`` (H, W) uint8. ``haze(z_m) -> (k, rgb)`` fades far primitives."""
        if not self.polys:
            return
        V = np.concatenate(self.verts)
        x, z = road_to_ground(V[:, 0], V[:, 1], pose)
        P = np.stack([x, self.cam_h - V[:, 2], z], axis=1) @ R.T      # camera frame
        H, W = obj.shape
        scale = float(1 << SUBPIXEL_BITS)
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = (P @ K.T)[:, :2] / P[:, 2:3]
        order = sorted(self.polys, key=lambda p: (-p[0], p[1]))
        for _key, _, start, count, rgb, material, convex in order:
            zc = P[start:start + count, 2]
            if zc.max() < Z_NEAR_M:
                continue
            if zc.min() < Z_NEAR_M:
                if not convex:
                    continue
                pts = _clip_near(P[start:start + count], K)
                if pts is None:
                    continue
            else:
                pts = uv[start:start + count]
            if pts[:, 0].max() < 0 or pts[:, 0].min() > W or pts[:, 1].max() < 0 \
                    or pts[:, 1].min() > H:
                continue
            colour = rgb
            if haze is not None:
                k, fog = haze(float(np.mean(z[start:start + count])))
                if k > 0:
                    colour = tuple(c + k * (f - c) for c, f in zip(rgb, fog, strict=True))
            ipts = np.rint(pts * scale).astype(np.int32)
            if convex:
                cv2.fillConvexPoly(out, ipts, colour, cv2.LINE_8, SUBPIXEL_BITS)
                cv2.fillConvexPoly(obj, ipts, material, cv2.LINE_8, SUBPIXEL_BITS)
            else:
                cv2.fillPoly(out, [ipts], colour, cv2.LINE_8, SUBPIXEL_BITS)
                cv2.fillPoly(obj, [ipts], material, cv2.LINE_8, SUBPIXEL_BITS)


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
