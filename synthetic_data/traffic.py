"""Traffic of the varied world: cars, vans, trucks, buses and trams.

A vehicle is a few boxes in road coordinates (a dark underbody with the wheels, the body,
a glass cabin with a roof of the body's colour, lights, a number plate), built once
(:class:`~synthetic_data.primitives.ShapeBuilder`) and placed each frame. Colours include
white and silver, which are as bright as paint, and black. Moving vehicles drive in the
ego direction's lanes ahead or come the other way in the oncoming lanes; parked ones stand
in parking bands or half on the kerb (they are scenery, see :mod:`synthetic_data.scenery`);
a tram runs on a track.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from synthetic_data.primitives import (
    DARK,
    GLASS,
    NEVER,
    SOLID,
    Lighting,
    ShapeBuilder,
    Shapes,
)
from synthetic_data.road import RoadLayout

# white, silver, black, greys, dark blue, red, ... (0-255, before lighting)
CAR_RGB = ((236, 236, 234), (196, 198, 202), (170, 172, 176), (28, 30, 34), (52, 54, 58),
           (92, 96, 100), (34, 50, 96), (150, 22, 24), (120, 124, 130), (226, 226, 220),
           (70, 90, 60), (200, 180, 150))
TRAM_RGB = ((230, 230, 226), (200, 40, 36), (236, 200, 40))
WINDOW_LOOP_M = 320.0       # moving traffic repeats after this much relative distance


@dataclass(frozen=True)
class Car:
    """One vehicle's shape: ``kind`` is car, van, truck, bus or tram; ``facing`` +1 drives
    in the ego direction (its rear is seen), -1 comes the other way (its front is seen)."""
    kind: str
    length_m: float
    width_m: float
    height_m: float
    rgb: tuple
    facing: int = 1

    def to_json(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Mover:
    """A vehicle driving at ``speed_mps`` (world, along the road; negative: oncoming) that
    starts ``s0_m`` ahead of the ego vehicle in the lane at ``d_m``."""
    car: Car
    s0_m: float
    d_m: float
    speed_mps: float


def random_car(rng: np.random.Generator, facing: int = 1, motorway: bool = False) -> Car:
    r = rng.random()
    rgb = CAR_RGB[int(rng.integers(0, len(CAR_RGB)))]
    if motorway and r < 0.22 or (not motorway and r < 0.04):
        return Car("truck", float(rng.uniform(8, 14)), 2.5, float(rng.uniform(3.2, 3.8)),
                   rgb if rng.random() < 0.3 else (228, 228, 224), facing)
    if not motorway and r < 0.07:
        return Car("bus", 12.0, 2.55, 3.0, ((236, 200, 40), (230, 230, 226),
                                            (180, 40, 36))[int(rng.integers(0, 3))], facing)
    if r < 0.3:
        return Car("van", float(rng.uniform(4.8, 5.6)), float(rng.uniform(1.9, 2.05)),
                   float(rng.uniform(1.9, 2.4)), rgb, facing)
    return Car("car", float(rng.uniform(3.9, 4.9)), float(rng.uniform(1.7, 1.9)),
               float(rng.uniform(1.4, 1.6)), rgb, facing)


def build_car(b: ShapeBuilder, s: float, d: float, car: Car) -> None:
    """Add a vehicle whose near end is at ``s``, centred at ``d`` (its faces; which ones
    show is decided per frame)."""
    L, W, H = car.length_m, car.width_m, car.height_m
    b.object(s + 0.3 * L, d)
    d0, d1 = d - W / 2, d + W / 2
    # contact shadow on the road, then the dark underbody with the wheels
    b.ground_quad(s + 0.05, s + L - 0.05, d0 + 0.02, d1 - 0.02, (30, 30, 32), DARK)
    rgb = tuple(float(c) for c in car.rgb)
    glass = tuple(0.25 * c + g for c, g in zip(rgb, (30.0, 36.0, 44.0), strict=True))
    if car.kind == "tram":
        b.box(s, s + L, d0 + 0.1, d1 - 0.1, 0.0, 0.45, (30, 30, 30), DARK, top=False)
        b.box(s, s + L, d0, d1, 0.45, H, rgb, SOLID, top_rgb=tuple(0.7 * c for c in rgb))
        for side, facing in ((d0, -1), (d1, 1)):
            for a in np.arange(s + 1.0, s + L - 1.0, 2.2):
                b.panel_d(a, a + 1.7, side, 1.15, 2.35, glass, GLASS, facing)
        b.panel_s(s, d0 + 0.25, d1 - 0.25, 1.1, 2.5, glass, GLASS)
        return
    under = 0.9 if car.kind == "truck" else 0.32
    b.box(s + 0.1, s + L - 0.1, d0 + 0.08, d1 - 0.08, 0.0, under, (22, 22, 24), DARK,
          top=False)
    body_top = H if car.kind in ("truck", "bus", "van") else under + 0.4 * H
    b.box(s, s + L, d0, d1, under, body_top, rgb, SOLID)
    if car.kind == "car":
        c0, c1 = (s + 0.22 * L, s + 0.8 * L) if car.facing > 0 else (s + 0.3 * L, s + 0.85 * L)
        b.box(c0, c1, d0 + 0.1, d1 - 0.1, body_top, H, glass, GLASS,
              top_rgb=tuple(0.95 * c for c in rgb))
    elif car.kind == "bus":
        b.panel_s(s, d0 + 0.15, d1 - 0.15, 1.3, 2.6, glass, GLASS)
    elif car.kind == "van":
        b.panel_s(s, d0 + 0.2, d1 - 0.2, H - 0.75, H - 0.2, glass, GLASS)
    # near only (a pixel or two each further away): wheels, windows, lamps, the plate
    b.detail(s, -NEVER, 40.0)
    for side, facing in ((d0, -1), (d1, 1)):
        for a in (s + 0.5, s + L - 1.3):
            b.panel_d(a, a + 0.75, side, 0.0, 0.66, (18, 18, 20), DARK, facing)
        if car.kind == "bus":
            b.panel_d(s + 0.5, s + L - 0.5, side, 1.3, 2.5, glass, GLASS, facing)
    if car.facing > 0:
        lamp = (170.0, 24.0, 26.0)
        y0, y1 = (0.62, 0.82) if car.kind == "car" else (0.55, 0.75) \
            if car.kind == "truck" else (0.9, 1.15)
    else:
        lamp, y0, y1 = (236.0, 234.0, 222.0), 0.55, 0.7
    b.panel_s(s, d0 + 0.05, d0 + 0.3, y0, y1, lamp, SOLID)
    b.panel_s(s, d1 - 0.3, d1 - 0.05, y0, y1, lamp, SOLID)
    b.panel_s(s, d - 0.26, d + 0.26, 0.4, 0.52, (232, 232, 228), SOLID)
    b.detail()


def car_shapes(car: Car, lighting: Lighting) -> Shapes:
    """A vehicle's faces at ``s = 0``, ``d = 0`` (placed per frame)."""
    b = ShapeBuilder(lighting)
    build_car(b, 0.0, 0.0, car)
    return b.freeze()


def _lane_centres(layout: RoadLayout) -> tuple[np.ndarray, np.ndarray]:
    widths = np.array(layout.lane_widths_m)
    edges = np.concatenate([[0.0], np.cumsum(widths)])
    centres = (edges[:-1] + edges[1:]) / 2 - (edges[layout.ego_lane]
                                               + widths[layout.ego_lane] / 2)
    oncoming = np.arange(len(widths)) < layout.oncoming_lanes
    return centres, oncoming


def make_traffic(layout: RoadLayout, rng: np.random.Generator, ego_speed_mps: float,
                 period_m: float) -> tuple[list[Mover], list[tuple[float, float, Car]]]:
    """Moving vehicles and parked ones ``(s, d, car)`` (periodic in ``period_m``)."""
    motorway = layout.kind == "motorway"
    centres, oncoming = _lane_centres(layout)
    movers: list[Mover] = []
    same = np.nonzero(~oncoming)[0]
    n_ahead = int(rng.choice([0, 1, 2, 3, 4], p=[0.25, 0.3, 0.25, 0.12, 0.08]))
    for _ in range(n_ahead):
        lane = int(rng.choice(same))
        ego = lane == layout.ego_lane
        s0 = float(rng.uniform(14.0 if ego else 6.0, 110.0))
        # a car in the ego lane pulls away (it never drives into the camera)
        dv = float(rng.uniform(0.5, 3.0) if ego else rng.uniform(-2.5, 2.5))
        movers.append(Mover(random_car(rng, 1, motorway), s0,
                            float(centres[lane] + rng.uniform(-0.25, 0.25)),
                            ego_speed_mps + dv))
    if layout.oncoming_lanes:
        n = int(rng.integers(0, 7))
        for _ in range(n):
            lane = int(rng.integers(0, layout.oncoming_lanes))
            movers.append(Mover(random_car(rng, -1), float(rng.uniform(0.0, WINDOW_LOOP_M)),
                                float(centres[lane] + rng.uniform(-0.25, 0.25)),
                                -float(rng.uniform(7.0, 15.0))))
    if layout.tracks_m and rng.random() < 0.3:
        tc = float(layout.tracks_m[int(rng.integers(0, len(layout.tracks_m)))])
        facing = 1 if rng.random() < 0.5 else -1
        car = Car("tram", float(rng.uniform(28, 40)), 2.65, 3.4,
                  TRAM_RGB[int(rng.integers(0, len(TRAM_RGB)))], facing)
        movers.append(Mover(car, float(rng.uniform(10, WINDOW_LOOP_M)), tc,
                            facing * float(rng.uniform(6.0, 12.0))))
    parked: list[tuple[float, float, Car]] = []
    bands = list(layout.parking_m)
    if not motorway:
        # cars parked half on the kerb on some kerbed sides without a parking band; beside
        # the ego lane's own kerb they stand on the sidewalk (they hide the kerb in places,
        # not the lane's border everywhere)
        for k in layout.kerbs:
            near_band = any(min(abs(a - k.offset_m), abs(b - k.offset_m)) < 0.5
                            for a, b in bands)
            if not near_band and rng.random() < 0.25:
                c = k.offset_m + (k.side * 1.15 if k.role != "other" else 0.0)
                bands.append((c - 0.9, c + 0.9))
    for a, b in bands:
        d = 0.5 * (a + b)
        s = float(rng.uniform(0, 15))
        fill = float(rng.uniform(0.3, 0.95))
        while s < period_m - 6:
            car = random_car(rng, 1 if rng.random() < 0.7 else -1)
            if car.kind in ("truck", "bus"):
                continue
            if rng.random() < fill:
                parked.append((s, float(d + rng.uniform(-0.15, 0.15)), car))
            s += car.length_m + float(rng.uniform(0.6, 2.5))
    return movers, parked


def movers_at(movers: list[Mover], t_s: float,
              ego_speed_mps: float) -> list[tuple[float, float, Car]]:
    """``(s ahead of the camera, d, car)`` of the moving vehicles at time ``t_s``: they loop
    over ``WINDOW_LOOP_M`` of relative distance, so traffic never runs out."""
    out = []
    for m in movers:
        rel = m.s0_m + (m.speed_mps - ego_speed_mps) * t_s
        rel = (rel + 20.0) % WINDOW_LOOP_M - 20.0
        out.append((rel, m.d_m, m.car))
    return out
