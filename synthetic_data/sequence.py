"""Sequences: a vehicle driving along one random road; every frame with its labels.

Example:
    >>> from synthetic_data import render_sequence
    >>> frame = next(iter(render_sequence("gem", n_frames=1, seed=0)))
    >>> frame.rgb.shape, frame.mask.shape
    ((480, 640, 3), (480, 640))
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from synthetic_data.conditions import DEFAULT_EFFECTS, Effects, parse_conditions
from synthetic_data.labels import build_label
from synthetic_data.renderer import FrameSpec, Renderer, Vehicle
from synthetic_data.road import Drive, RoadLayout, make_layout
from synthetic_data.scenarios import Scenario, get_scenario
from synthetic_data.world import draw_layout, draw_world

VEHICLE_COLOURS = ((200.0, 200.0, 205.0), (30.0, 32.0, 36.0), (150.0, 20.0, 24.0),
                   (40.0, 70.0, 140.0), (235.0, 235.0, 232.0), (90.0, 95.0, 100.0))
PARAM_KEYS = ("lane_width_m", "left_lanes", "right_lanes", "radius_m", "speed_mps",
              "offset_m", "heading_rad", "weave_m", "road_kind", "right_border", "tram")
VARIED_ONLY = ("road_kind", "right_border", "tram")
URBAN_SPEED_MPS = (8.0, 16.0)       # the varied world's urban roads (motorways: the scenario's)


@dataclass
class Frame:
    rgb: np.ndarray        # (H, W, 3) uint8 RGB
    mask: np.ndarray       # (H, W) uint8: 0 background, k = lane id k
    label: dict            # one labels.jsonl record
    _areas: dict | None = field(default=None, repr=False)

    def _area(self, name: str) -> np.ndarray | None:
        if not self._areas or name not in self._areas:
            return None
        if not isinstance(self._areas[name], np.ndarray):
            self._areas[name] = np.asarray(self._areas[name])
        return self._areas[name]

    @property
    def ego_area(self) -> np.ndarray | None:
        """(H, W) bool, varied world: the ego lane's road surface in view, between its
        left and right borders (a kerb's base line), not occluded (built on first use;
        ``None`` in the plain world)."""
        return self._area("ego")

    @property
    def road_area(self) -> np.ndarray | None:
        """(H, W) bool, varied world: the road surface in view between the asphalt's
        edges (kerb bases or the shoulders' edges), not occluded."""
        return self._area("road")


@dataclass
class Jitter:
    """Smooth pitch/roll jitter: a fixed sum of sinusoids (road bumps, 0.4-3 Hz)."""
    freqs_hz: np.ndarray
    phases: np.ndarray
    weights: np.ndarray

    @staticmethod
    def random(rng: np.random.Generator, corr_time_s: float) -> Jitter:
        base = 1.0 / max(corr_time_s, 1e-3) / (2 * np.pi)
        freqs = base * np.exp(rng.uniform(np.log(0.6), np.log(8.0), (2, 4)))
        w = rng.uniform(0.5, 1.0, (2, 4))
        w /= np.sqrt((w ** 2).sum(axis=1, keepdims=True) / 2)   # unit std per channel
        return Jitter(freqs, rng.uniform(0, 2 * np.pi, (2, 4)), w)

    def at(self, t_s: float) -> tuple[float, float]:
        vals = (self.weights * np.sin(2 * np.pi * self.freqs_hz * t_s + self.phases)).sum(1)
        return float(vals[0]), float(vals[1])


class Scene:
    """One random road, drive, traffic and bridges; renders frame ``i`` on demand.

    ``world`` (``"plain"`` or ``"varied"``) replaces the scenario's own world when given.
    """

    def __init__(self, scenario: str | Scenario, seed: int, conditions=None,
                 params: dict | None = None, effects: Effects = DEFAULT_EFFECTS,
                 world: str | None = None):
        self.scn = get_scenario(scenario, world)
        self.seed = int(seed)
        self.conditions = parse_conditions(conditions)
        self.params = dict(params or {})
        unknown = set(self.params) - set(PARAM_KEYS)
        if unknown:
            raise ValueError(f"unknown scene params {sorted(unknown)}; known: "
                             f"{', '.join(PARAM_KEYS)}")
        if set(VARIED_ONLY) & set(self.params) and self.scn.world != "varied":
            raise ValueError(f"scene params {', '.join(VARIED_ONLY)} need the varied world")
        self.effects = effects
        self._sequence_params: dict | None = None
        rng = np.random.default_rng([self.seed, 7])
        road = self.scn.road
        self.world = None
        if self.scn.world == "varied":
            # the world has its own random stream: conditions never change it
            wrng = np.random.default_rng([self.seed, 23])
            self.layout: RoadLayout = draw_layout(self.scn, wrng, self.params)
            if self.layout.kind != "motorway":
                road = dataclasses.replace(road, speed_mps=URBAN_SPEED_MPS)
            self.drive = Drive.random(road, rng, self.params)
            self.world = draw_world(self.scn, self.layout, wrng, self.drive.speed_mps,
                                    self.seed)
        else:
            self.layout = make_layout(
                road, rng, self.params.get("lane_width_m"), self.params.get("left_lanes"),
                self.params.get("right_lanes"))
            self.drive = Drive.random(road, rng, self.params)
        self.jitter = Jitter.random(rng, self.scn.camera.jitter_time_s)
        self.vehicles = self._vehicles(rng)
        self.bridges = self._bridges(rng)
        self.glare_x_frac = float(rng.uniform(0.3, 0.8))
        self.drops = self._drops(rng)
        if self.world is not None:
            from synthetic_data.varied import VariedRenderer
            self.renderer = VariedRenderer(self.scn, self.world, self.drive.speed_mps, effects)
            self.scn = self.renderer.scn       # with this sequence's camera height
        else:
            self.renderer = Renderer(self.scn, effects)

    def _vehicles(self, rng: np.random.Generator) -> list[Vehicle]:
        k = self.conditions.get("vehicles", 0.0)
        if not k:
            return []
        fx = self.effects
        n = max(1, int(round(fx.max_vehicles * min(k, 1.0))))
        lay = self.layout
        edges = np.concatenate([[0.0], np.cumsum(lay.lane_widths_m)])
        centres = (edges[:-1] + edges[1:]) / 2 - (edges[lay.ego_lane]
                                                   + lay.lane_widths_m[lay.ego_lane] / 2)
        out, s = [], 0.0
        for _ in range(n):
            s += float(rng.uniform(*fx.vehicle_gap_m))
            truck = rng.random() < 0.2
            lane = int(rng.integers(0, len(centres)))
            out.append(Vehicle(
                s_m=s, d_m=float(centres[lane] + rng.uniform(-0.3, 0.3)),
                width_m=2.5 if truck else float(rng.uniform(1.7, 1.95)),
                height_m=3.3 if truck else float(rng.uniform(1.4, 1.7)),
                colour=VEHICLE_COLOURS[int(rng.integers(0, len(VEHICLE_COLOURS)))],
                speed_mps=self.drive.speed_mps + float(rng.uniform(-1.5, 1.5))))
        return out

    def _drops(self, rng: np.random.Generator) -> np.ndarray:
        """Windscreen drops (x, y, radius as fractions of the width; fall speed /s)."""
        k = self.conditions.get("rain", 0.0)
        n = int(round(self.effects.rain_drops * min(k, 2.0)))
        return np.c_[rng.random(n), rng.random(n), rng.uniform(0.004, 0.014, n),
                     rng.uniform(0.0, 0.05, n)]

    def _drops_at(self, t_s: float) -> list[tuple[float, float, float]]:
        w, h = self.scn.camera.image_size
        return [(float(x * w), float(((y + v * t_s) % 1.0) * h), float(r * w))
                for x, y, r, v in self.drops]

    def _bridges(self, rng: np.random.Generator) -> list[tuple[float, float]]:
        if not self.conditions.get("shadow"):
            return []
        fx = self.effects
        out, s = [], float(rng.uniform(25.0, 90.0))
        limit = self.drive.speed_mps * 3600.0
        while s < limit and len(out) < 400:
            out.append((s, float(rng.uniform(*fx.bridge_length_m))))
            s += float(rng.uniform(*fx.bridge_spacing_m))
        return out

    def sequence_params(self) -> dict:
        """Every parameter drawn for the sequence, as plain JSON values (built once: the
        frames' labels share it)."""
        if self._sequence_params is None:
            out = {"layout": self.layout.to_json(), "drive": self.drive.to_json(),
                   "overrides": self.params}
            if self.world is not None:
                out["world"] = self.world.to_json()
            self._sequence_params = json.loads(json.dumps(out))
        return self._sequence_params

    def spec(self, i: int) -> FrameSpec:
        c = self.scn.camera
        t = i / c.rate_hz
        jp, jr = self.jitter.at(t)
        vehicles = [Vehicle(v.s_m + v.speed_mps * t, v.d_m, v.width_m, v.height_m, v.colour,
                            v.speed_mps) for v in self.vehicles]
        pitch, roll = c.pitch_rad, c.roll_rad
        if self.world is not None:          # the sequence's own mounting of the camera
            pitch += self.world.pitch_offset_rad
            roll += self.world.roll_offset_rad
        return FrameSpec(pose=self.drive.pose_at(t), layout=self.layout,
                         pitch=pitch + c.pitch_jitter_rad * jp, yaw=c.yaw_rad,
                         roll=roll + c.roll_jitter_rad * jr,
                         conditions=self.conditions,
                         rng=np.random.default_rng([self.seed, i, 11]), vehicles=vehicles,
                         bridges=self.bridges, glare_x_frac=self.glare_x_frac,
                         drops=self._drops_at(t), time_s=t)

    def frame(self, i: int, params: dict | None = None) -> Frame:
        spec = self.spec(i)
        r = self.renderer.render(spec)
        label = build_label(self.scn, spec, r, i, self.seed, self.effects,
                            params if params is not None else self.sequence_params())
        return Frame(r.rgb, r.mask, label, dict(r.areas) if r.areas else None)


def render_sequence(scenario: str | Scenario = "highway", n_frames: int = 100, seed: int = 0,
                    conditions: dict | str | None = None, params: dict | None = None,
                    start: int = 0, world: str | None = None) -> Iterator[Frame]:
    """Yield ``n_frames`` consecutive frames of one drive (``scenario``'s rate).

    ``conditions``: ``{"snow": 1.0, "shadow": 0.5}`` or ``"snow,shadow:0.5"``.
    ``params`` fixes scene parameters instead of drawing them: ``lane_width_m``,
    ``left_lanes``, ``right_lanes``, ``radius_m`` (signed, + bends right, 0 straight),
    ``speed_mps``, ``offset_m``, ``heading_rad``, ``weave_m``, and in the varied world
    ``road_kind`` (``motorway``, ``urban``, ``arterial``), ``right_border`` (``kerb``,
    ``kerb_line``, ``line``: the ego direction's outer border) and ``tram`` (``none``,
    ``left``, ``right``).
    ``world``: ``"plain"`` or ``"varied"`` instead of the scenario's own (``highway``:
    varied, ``gem``: plain).
    """
    if n_frames < 0 or math.isnan(n_frames):
        raise ValueError(f"n_frames must be >= 0, got {n_frames}")
    scene = Scene(scenario, seed, conditions, params, world=world)
    seq = scene.sequence_params()
    for i in range(start, start + int(n_frames)):
        yield scene.frame(i, seq)
