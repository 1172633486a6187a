"""Road geometry: lane markings, the drive along the road and curvilinear coordinates.

Each frame sees the road as a circular arc (the curvature at the vehicle; straight when
``curvature_inv_m`` is 0) in the camera's level road frame (``X`` right, ``Z`` forward,
metres, origin under the camera). Road coordinates are ``s`` (arc length along the ego
lane's centre-line from the point beside the camera) and ``d`` (signed distance from that
centre-line, right positive). Markings are the curves ``d = offset_m``, so they are exactly
parallel (concentric) and the rendered image and the labels share one formula.

Sign conventions: ``curvature_inv_m`` > 0 bends right; ``heading_rad`` > 0 means the vehicle
points to the right of the road direction; ``offset_m`` > 0 means the vehicle is right of the
ego lane's centre.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import torch

from synthetic_data.scenarios import RoadConfig


@dataclass(frozen=True)
class Marking:
    """One painted line: the mask value ``id`` and its lateral place on the road."""
    id: int
    offset_m: float            # d of the line's centre (right of the ego lane centre)
    width_m: float
    color: str                 # "white" | "yellow"
    dashed: bool
    role: str                  # "ego_left" | "ego_right" | "other"
    dash_m: float = 0.0
    gap_m: float = 0.0
    phase_m: float = 0.0       # world arc length where a dash starts

    def to_json(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Kerb:
    """A raised edge of the road (varied world). The road surface ends at the base line
    ``d = offset_m`` (where KITTI's ego-lane labels end); beyond it, on ``side`` (+1 right,
    -1 left), the ground is ``height_m`` higher: a vertical face, then a top stone
    ``top_width_m`` wide, then whatever the layout's raised strips say."""
    id: int
    offset_m: float
    side: int
    role: str                  # "ego_left" | "ego_right" | "other"
    height_m: float
    top_width_m: float

    def to_json(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Strip:
    """A band of one surface along the road, ``d0 <= d < d1`` (metres), on the road plane
    or, beyond a kerb, on the raised plane. Later strips paint over earlier ones."""
    d0: float
    d1: float
    surface: str
    raised: bool = False

    def to_json(self) -> list:
        return [round(self.d0, 4), round(self.d1, 4), self.surface, self.raised]


@dataclass(frozen=True)
class RoadLayout:
    """The markings (left to right) and the asphalt's lateral extent (d, metres).

    The varied world adds kerbs, the surface strips of the whole cross-section (lanes,
    gutters, sidewalks, verges, tram beds), rail and track centres, and the bands where
    cars park; the plain world leaves them empty.
    """
    markings: tuple[Marking, ...]
    lane_widths_m: tuple[float, ...]   # left to right
    ego_lane: int
    asphalt_left_m: float
    asphalt_right_m: float
    kind: str = ""                     # varied world: "motorway" | "urban" | "arterial"
    kerbs: tuple[Kerb, ...] = ()
    strips: tuple[Strip, ...] = ()
    rails_m: tuple[float, ...] = ()    # rail head centres
    tracks_m: tuple[float, ...] = ()   # track centres (tram vehicles, sleepers)
    parking_m: tuple[tuple[float, float], ...] = ()   # (d0, d1) bands of parked cars
    outer_m: tuple[float, float] = (0.0, 0.0)  # where the ground strips end: scenery beyond
    oncoming_lanes: int = 0            # the leftmost lanes that carry the other direction

    @property
    def lane_width_m(self) -> float:
        return self.lane_widths_m[self.ego_lane]

    @property
    def boundaries(self) -> tuple:
        """Every labelled boundary, markings and kerbs, ordered by id."""
        return tuple(sorted(self.markings + self.kerbs, key=lambda b: b.id))

    def to_json(self) -> dict:
        out = {"markings": [m.to_json() for m in self.markings],
               "lane_widths_m": list(self.lane_widths_m), "ego_lane": self.ego_lane,
               "asphalt_left_m": self.asphalt_left_m, "asphalt_right_m": self.asphalt_right_m}
        if self.kind:         # the varied world's extras (the plain world's record is as it was)
            out.update(kind=self.kind, kerbs=[k.to_json() for k in self.kerbs],
                       strips=[st.to_json() for st in self.strips], rails_m=list(self.rails_m),
                       tracks_m=list(self.tracks_m),
                       parking_m=[list(p) for p in self.parking_m], outer_m=list(self.outer_m),
                       oncoming_lanes=self.oncoming_lanes)
        return out


@dataclass(frozen=True)
class RoadPose:
    """Where the vehicle is on the road in one frame."""
    s_m: float                 # distance driven along the ego lane centre-line
    curvature_inv_m: float     # signed 1/R of the ego lane centre-line
    offset_m: float
    heading_rad: float

    @property
    def tangent(self) -> tuple[float, float]:
        """Road direction at the vehicle in (X, Z)."""
        return -math.sin(self.heading_rad), math.cos(self.heading_rad)

    @property
    def normal(self) -> tuple[float, float]:
        """Right-pointing road normal at the vehicle in (X, Z)."""
        return math.cos(self.heading_rad), math.sin(self.heading_rad)

    @property
    def origin(self) -> tuple[float, float]:
        """The ego lane centre-line point beside the camera, (X, Z)."""
        nx, nz = self.normal
        return -self.offset_m * nx, -self.offset_m * nz


def make_layout(cfg: RoadConfig, rng: np.random.Generator,
                lane_width_m: float | None = None, left_lanes: int | None = None,
                right_lanes: int | None = None) -> RoadLayout:
    """Draw the lanes and markings of one sequence."""
    if cfg.layout == "track":
        widths = tuple(cfg.track_lane_widths_m)
        ego = cfg.track_ego_lane
        kinds = cfg.track_markings
    elif cfg.layout == "multilane":
        w = float(lane_width_m if lane_width_m is not None else rng.uniform(*cfg.lane_width_m))
        n_left = int(left_lanes if left_lanes is not None
                     else rng.integers(0, cfg.max_left_lanes + 1))
        n_right = int(right_lanes if right_lanes is not None
                      else rng.integers(0, cfg.max_right_lanes + 1))
        widths = (w,) * (n_left + 1 + n_right)
        ego = n_left
        left_colour = "yellow" if rng.random() < cfg.yellow_left_edge_probability else "white"
        kinds = tuple([(left_colour, False)] + [("white", True)] * (len(widths) - 1)
                      + [("white", False)])
    else:
        raise ValueError(f"unknown road layout {cfg.layout!r}")
    edges = np.concatenate([[0.0], np.cumsum(widths)])
    edges -= edges[ego] + widths[ego] / 2.0      # d = 0 on the ego lane's centre
    phase = float(rng.uniform(0, cfg.dash_m + cfg.gap_m))
    markings = []
    for k, ((colour, dashed), d) in enumerate(zip(kinds, edges, strict=True)):
        outer = k in (0, len(edges) - 1)
        role = "ego_left" if k == ego else "ego_right" if k == ego + 1 else "other"
        markings.append(Marking(
            id=k + 1, offset_m=float(d), width_m=cfg.edge_width_m if outer else cfg.line_width_m,
            color=colour, dashed=bool(dashed), role=role,
            dash_m=cfg.dash_m if dashed else 0.0, gap_m=cfg.gap_m if dashed else 0.0,
            phase_m=phase if dashed else 0.0))
    shoulder_l, shoulder_r = (float(rng.uniform(*cfg.shoulder_m)) for _ in range(2))
    return RoadLayout(tuple(markings), widths, ego, float(edges[0] - shoulder_l),
                      float(edges[-1] + shoulder_r))


@dataclass(frozen=True)
class Drive:
    """A vehicle driving along the road at constant speed, weaving a little in its lane.

    The curvature along the road is a smooth random function of distance, bounded by the
    scenario's minimum radius (or a constant when ``fixed_curvature_inv_m`` is set).
    """
    speed_mps: float
    curve_amplitudes: tuple[float, ...]
    curve_wavelengths_m: tuple[float, ...]
    curve_phases: tuple[float, ...]
    max_curvature_inv_m: float
    offset_m: float
    weave_m: float
    weave_period_s: float
    weave_phase: float
    fixed_curvature_inv_m: float | None = None
    fixed_heading_rad: float | None = None

    @staticmethod
    def random(cfg: RoadConfig, rng: np.random.Generator, params: dict) -> Drive:
        straight = rng.random() < cfg.straight_probability
        n = 3
        amps = tuple(float(a) for a in rng.uniform(0.3, 1.0, n))
        lo, hi = cfg.curve_wavelength_m
        waves = tuple(float(v) for v in np.exp(rng.uniform(np.log(lo), np.log(hi), n)))
        phases = tuple(float(p) for p in rng.uniform(0, 2 * np.pi, n))
        kmax = 0.0 if straight else float(rng.uniform(0.4, 1.0)) / cfg.min_radius_m
        speed = float(rng.uniform(*cfg.speed_mps))
        offset = float(rng.uniform(*cfg.offset_m))
        weave_period = float(rng.uniform(*cfg.weave_period_s))
        weave_phase = float(rng.uniform(0, 2 * np.pi))
        fixed_k = None
        if "radius_m" in params:
            r = params["radius_m"]
            fixed_k = 0.0 if (r is None or r == 0 or not math.isfinite(r)) else 1.0 / float(r)
        return Drive(speed_mps=float(params.get("speed_mps", speed)), curve_amplitudes=amps,
                     curve_wavelengths_m=waves, curve_phases=phases, max_curvature_inv_m=kmax,
                     offset_m=float(params.get("offset_m", offset)),
                     weave_m=float(params.get("weave_m", cfg.weave_m)),
                     weave_period_s=weave_period, weave_phase=weave_phase,
                     fixed_curvature_inv_m=fixed_k,
                     fixed_heading_rad=params.get("heading_rad"))

    def curvature_at(self, s_m: float) -> float:
        if self.fixed_curvature_inv_m is not None:
            return self.fixed_curvature_inv_m
        total = sum(a * math.sin(2 * math.pi * s_m / w + p) for a, w, p in
                    zip(self.curve_amplitudes, self.curve_wavelengths_m, self.curve_phases,
                        strict=True))
        g = total / sum(self.curve_amplitudes)
        # flatten the middle so straights last, keep the sign and the bound
        return self.max_curvature_inv_m * math.copysign(min(1.0, abs(g) * 1.6) ** 1.5, g)

    def pose_at(self, t_s: float) -> RoadPose:
        s = self.speed_mps * t_s
        w = 2 * math.pi / self.weave_period_s
        offset = self.offset_m + self.weave_m * math.sin(w * t_s + self.weave_phase)
        lateral_speed = self.weave_m * w * math.cos(w * t_s + self.weave_phase)
        heading = (self.fixed_heading_rad if self.fixed_heading_rad is not None
                   else math.atan2(lateral_speed, max(self.speed_mps, 1e-6)))
        return RoadPose(s_m=s, curvature_inv_m=self.curvature_at(s), offset_m=offset,
                        heading_rad=float(heading))

    def to_json(self) -> dict:
        return asdict(self)


def road_affine(pose: RoadPose) -> np.ndarray:
    """(2, 3) map of ground ``(X, Z, 1)`` to ``(qt, qn)``: metres along and right of the
    road's tangent at the vehicle, from the centre-line point beside the camera."""
    tx, tz = pose.tangent
    nx, nz = pose.normal
    ox, oz = pose.origin
    return np.array([[tx, tz, -(ox * tx + oz * tz)], [nx, nz, -(ox * nx + oz * nz)]])


def local_to_road(qt: torch.Tensor, qn: torch.Tensor,
                  k: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Road coordinates ``(s, d)`` from tangent-frame ``(qt, qn)`` for curvature ``k``.

    Uses a cancellation-free form of ``d = R - sign(R) |p - C|`` that is exact for every
    curvature including 0. ``qt`` and ``qn`` may be consumed.
    """
    if k == 0.0:
        return qt, qn
    r2 = torch.mul(qn, qn).addcmul_(qt, qt)
    den = torch.mul(r2, k * k).add_(qn, alpha=-2.0 * k).add_(1.0).sqrt_().add_(1.0)
    d = r2.mul_(-k).add_(qn, alpha=2.0).div_(den)
    s = torch.atan2(qt.mul_(k), qn.mul_(-k).add_(1.0)).mul_(1.0 / k)
    return s, d


def ground_to_road(x: torch.Tensor, z: torch.Tensor,
                   pose: RoadPose) -> tuple[torch.Tensor, torch.Tensor]:
    """Road coordinates ``(s, d)`` of ground points ``(X, Z)`` (any shape, metres)."""
    A = road_affine(pose)
    qt = torch.mul(x, float(A[0, 0])).add_(z, alpha=float(A[0, 1])).add_(float(A[0, 2]))
    qn = torch.mul(x, float(A[1, 0])).add_(z, alpha=float(A[1, 1])).add_(float(A[1, 2]))
    return local_to_road(qt, qn, pose.curvature_inv_m)


def road_to_ground(s_m: np.ndarray, d_m: np.ndarray, pose: RoadPose) -> tuple[np.ndarray,
                                                                              np.ndarray]:
    """Ground points ``(X, Z)`` (float64 metres) of road coordinates ``(s, d)``."""
    s = np.asarray(s_m, dtype=np.float64)
    d = np.asarray(d_m, dtype=np.float64)
    tx, tz = pose.tangent
    nx, nz = pose.normal
    ox, oz = pose.origin
    k = pose.curvature_inv_m
    if k == 0.0:
        a, b = s, np.zeros_like(s)
        c, sn = np.ones_like(s), np.zeros_like(s)
    else:
        phi = k * s
        a, b = np.sin(phi) / k, (1.0 - np.cos(phi)) / k   # along t, along n
        c, sn = np.cos(phi), np.sin(phi)
    # centre-line point, then the local right normal n cos(phi) - t sin(phi)
    x = ox + a * tx + b * nx + d * (c * nx - sn * tx)
    z = oz + a * tz + b * nz + d * (c * nz - sn * tz)
    return x, z


def road_normal(s_m: np.ndarray, pose: RoadPose) -> tuple[np.ndarray, np.ndarray]:
    """The road's right-pointing unit normal (X, Z) at arc lengths ``s_m``."""
    s = np.asarray(s_m, dtype=np.float64)
    tx, tz = pose.tangent
    nx, nz = pose.normal
    phi = pose.curvature_inv_m * s
    c, sn = np.cos(phi), np.sin(phi)
    return c * nx - sn * tx, c * nz - sn * tz
