"""Typed scenario defaults: camera, bird's-eye view, road layout and look for each scene.

Two scenarios ship:

* ``highway``: a KITTI-style car camera (1242x375, f = 721 px, 1.65 m above the road,
  10 Hz). Its default world is ``"varied"`` (:class:`WorldConfig`): every sequence draws
  a motorway or an urban road with kerbs, tram tracks, shadows, traffic, buildings and a
  camera response of its own, so that what is fitted on it holds on real roads. The
  ``"plain"`` world is the original clean multi-lane road with 3 m dashes and 9 m gaps.
* ``gem``: the Gazebo GEM simulator camera (640x480, horizontal FOV 1.5708 rad, 30 Hz,
  sensor noise sigma 0.007) on the simulator's track. The track constants were read off the
  simulator's road texture (1100 px across an 11 m road: 1 cm per texel; yellow edges 0.2 m
  wide at 1.095 m from each road edge, a 0.2 m white centre dash, 6 m dash / 6 m gap) and
  the camera pose off ``test.png`` (vanishing point at the image centre so pitch ~ 0; the
  marking slopes give a height of 1.56 m). The renderer draws them procedurally.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

RGB = tuple[float, float, float]


@dataclass(frozen=True)
class CameraConfig:
    """Pinhole camera over the road (see ``lanetorch.geometry.camera`` for the axes)."""
    image_size: tuple[int, int]          # (W, H) px
    fx: float
    fy: float
    cx: float
    cy: float
    height_m: float
    pitch_rad: float = 0.0               # positive looks down
    yaw_rad: float = 0.0
    roll_rad: float = 0.0
    rate_hz: float = 10.0
    pitch_jitter_rad: float = 0.003      # std of the smooth per-frame pitch jitter
    roll_jitter_rad: float = 0.002
    jitter_time_s: float = 0.4           # correlation time of the jitter
    noise_sigma: float = 0.0             # Gaussian sensor noise on the [0, 1] scale
    hood_rows_px: int = 0                # bottom rows hidden by the vehicle's bonnet


@dataclass(frozen=True)
class BevConfig:
    """Metric bird's-eye view written into every label (checkpoint convention)."""
    bev_size: tuple[int, int]            # (W, H) px
    metres_per_pixel: tuple[float, float]
    z_near_m: float

    @property
    def z_far_m(self) -> float:
        return self.z_near_m + self.bev_size[1] * self.metres_per_pixel[1]


@dataclass(frozen=True)
class RoadConfig:
    """Road layout and the drive along it.

    ``layout`` ``"multilane"`` draws 0-``max_left_lanes`` / 0-``max_right_lanes`` neighbour
    lanes with dashed white separators and solid edges; ``"track"`` draws the fixed
    ``track_lane_widths_m`` with ``track_markings`` (colour, dashed) from left to right.
    """
    layout: str = "multilane"
    lane_width_m: tuple[float, float] = (3.0, 3.8)
    min_radius_m: float = 100.0          # the sharpest curve
    straight_probability: float = 0.25   # sequences without any curve
    curve_wavelength_m: tuple[float, float] = (250.0, 900.0)
    max_left_lanes: int = 2
    max_right_lanes: int = 2
    yellow_left_edge_probability: float = 0.3
    line_width_m: float = 0.15
    edge_width_m: float = 0.2
    dash_m: float = 3.0
    gap_m: float = 9.0
    shoulder_m: tuple[float, float] = (0.8, 2.5)   # asphalt beyond the outer markings
    track_lane_widths_m: tuple[float, ...] = ()
    track_markings: tuple[tuple[str, bool], ...] = ()
    track_ego_lane: int = 0
    speed_mps: tuple[float, float] = (20.0, 30.0)
    offset_m: tuple[float, float] = (-0.4, 0.4)    # mean ego offset in a sequence
    weave_m: float = 0.25                # amplitude of the in-lane weaving
    weave_period_s: tuple[float, float] = (4.0, 9.0)
    label_row_step_px: int = 6           # polyline points every this many image rows
    label_z_max_m: float = 0.0           # 0: 1.5 x the far edge of the bird's-eye view


@dataclass(frozen=True)
class Palette:
    """Surface colours (0-255 RGB, before lighting) and texture amplitudes."""
    sky_top: RGB
    sky_horizon: RGB
    grass: RGB
    asphalt: RGB
    white: RGB
    yellow: RGB
    light: float = 1.0                   # lighting factor applied to every ground colour
    asphalt_grain: float = 0.08          # relative texture amplitude
    grass_grain: float = 0.25
    paint_grain: float = 0.03
    grain_fade_m: float = 0.05           # pixel footprint at which texture contrast halves
    treeline: RGB | None = None          # distant trees above the horizon, if any
    far_haze: float = 0.0                # blend towards ground_haze far away
    ground_haze: RGB | None = None       # colour of far ground (None: sky_horizon)
    haze_distance_m: float = 400.0
    hood: RGB = (255.0, 255.0, 255.0)


WORLDS = ("plain", "varied")


@dataclass(frozen=True)
class WorldConfig:
    """Ranges of the ``"varied"`` world, drawn per sequence from the seed (see
    ``synthetic_data/world.py`` and docs/synthetic.md). Probabilities are per sequence."""
    # road kinds and their shares: multi-lane motorway, urban one lane each way, urban
    # arterial (two lanes in the ego direction)
    road_kinds: tuple[tuple[str, float], ...] = (("motorway", 0.35), ("urban", 0.5),
                                                 ("arterial", 0.15))
    urban_lane_width_m: tuple[float, float] = (2.75, 3.75)
    motorway_lane_width_m: tuple[float, float] = (3.25, 3.75)
    urban_dash_m: float = 3.0
    urban_gap_m: tuple[float, float] = (3.0, 6.0)
    motorway_dash_m: float = 6.0
    motorway_gap_m: float = 12.0
    line_width_m: tuple[float, float] = (0.10, 0.30)
    edge_width_m: tuple[float, float] = (0.15, 0.30)
    # urban right border: kerb alone, kerb with an edge line inside it, painted edge line
    right_border: tuple[tuple[str, float], ...] = (("kerb", 0.4), ("kerb_line", 0.25),
                                                   ("line", 0.35))
    edge_line_inset_m: tuple[float, float] = (0.2, 0.6)
    kerb_height_m: tuple[float, float] = (0.10, 0.15)
    kerb_top_m: tuple[float, float] = (0.15, 0.30)
    parking_probability: float = 0.3
    tram_probability: float = 0.35
    rail_gauge_m: float = 1.435
    asphalt_grey: tuple[float, float] = (60.0, 170.0)
    asphalt_tint: float = 0.04           # +- relative warm/cool tint
    paint_white: tuple[float, float] = (180.0, 255.0)
    paint_wear: tuple[float, float] = (0.0, 0.85)   # fresh .. heavily faded
    yellow_motorway_probability: float = 0.2
    # camera pose around the nominal, per sequence (uniform +-)
    pitch_offset_rad: float = 0.01745    # 1 degree
    roll_offset_rad: float = 0.00873     # 0.5 degree
    height_offset_m: float = 0.08
    # camera response
    exposure_gain: tuple[float, float] = (0.5, 1.6)
    gamma: tuple[float, float] = (0.8, 1.25)
    white_balance: tuple[float, float] = (0.85, 1.15)  # R and B gains (a colour temperature)
    white_balance_tint: float = 0.04      # +- on G (the green-magenta axis)
    vignetting: tuple[float, float] = (0.0, 0.3)     # light lost in the corners
    glare_probability: float = 0.25
    blur_sigma_px: tuple[float, float] = (0.2, 1.0)    # optics / slight defocus (< 0.3: none)
    noise_sigma: tuple[float, float] = (0.002, 0.02)
    fine_texture: tuple[float, float] = (0.04, 0.12)   # per-pixel speckle of the ground
    jpeg_probability: float = 0.4
    jpeg_quality: tuple[int, int] = (40, 95)
    video_probability: float = 0.2        # video-codec blockiness: downscaled, coarse
    video_quality: tuple[int, int] = (20, 50)
    video_scale: tuple[float, float] = (0.5, 0.8)


@dataclass(frozen=True)
class Scenario:
    name: str
    camera: CameraConfig
    bev: BevConfig
    road: RoadConfig
    palette: Palette
    notes: str = ""
    world: str = "plain"                 # "plain" | "varied" (see WorldConfig)
    varied: WorldConfig = WorldConfig()

    @property
    def rate_hz(self) -> float:
        return self.camera.rate_hz

    @property
    def image_size(self) -> tuple[int, int]:
        return self.camera.image_size

    def replace(self, **changes) -> Scenario:
        return dataclasses.replace(self, **changes)

    def to_json(self) -> dict:
        return dataclasses.asdict(self)


HIGHWAY = Scenario(
    name="highway",
    camera=CameraConfig(image_size=(1242, 375), fx=721.5377, fy=721.5377, cx=609.5593,
                        cy=172.854, height_m=1.65, pitch_rad=0.0, rate_hz=10.0,
                        pitch_jitter_rad=0.003, roll_jitter_rad=0.002, noise_sigma=0.004),
    # the bottom image row sees the road 6.1 m ahead, so the view starts at 7 m
    bev=BevConfig(bev_size=(400, 600), metres_per_pixel=(0.03, 0.05), z_near_m=7.0),
    road=RoadConfig(),
    palette=Palette(sky_top=(112.0, 150.0, 205.0), sky_horizon=(200.0, 212.0, 222.0),
                    grass=(88.0, 104.0, 60.0), asphalt=(98.0, 98.0, 102.0),
                    white=(232.0, 232.0, 228.0), yellow=(226.0, 184.0, 48.0),
                    asphalt_grain=0.06, grass_grain=0.30, far_haze=0.4,
                    treeline=(58.0, 74.0, 52.0), ground_haze=(132.0, 148.0, 128.0),
                    haze_distance_m=500.0),
    world="varied",
)

GEM_FOCAL_PX = 320.0 / math.tan(1.5708 / 2.0)     # 319.9988 px

GEM = Scenario(
    name="gem",
    # Gazebo: f = (W / 2) / tan(hfov / 2) with hfov = 1.5708 rad
    camera=CameraConfig(image_size=(640, 480), fx=GEM_FOCAL_PX, fy=GEM_FOCAL_PX, cx=320.0,
                        cy=240.0,
                        height_m=1.56, pitch_rad=0.0, rate_hz=30.0, pitch_jitter_rad=0.001,
                        roll_jitter_rad=0.001, noise_sigma=0.007, hood_rows_px=6),
    bev=BevConfig(bev_size=(400, 500), metres_per_pixel=(0.03, 0.04), z_near_m=3.0),
    road=RoadConfig(layout="track", min_radius_m=100.0, straight_probability=0.4,
                    curve_wavelength_m=(150.0, 500.0), line_width_m=0.2, edge_width_m=0.2,
                    dash_m=6.0, gap_m=6.0, shoulder_m=(1.095, 1.095),
                    track_lane_widths_m=(4.4, 4.6),
                    track_markings=(("yellow", False), ("white", True), ("yellow", False)),
                    track_ego_lane=0, speed_mps=(4.0, 8.0), offset_m=(-0.3, 0.3),
                    weave_m=0.15),
    # texture colours (asphalt 51, paint 255, sky = Gazebo background 0 0.9 1) times the
    # simulator's lighting, 0.74, measured on test.png (asphalt renders at 38)
    palette=Palette(sky_top=(0.0, 229.5, 255.0), sky_horizon=(0.0, 229.5, 255.0),
                    grass=(90.0, 128.0, 17.0), asphalt=(51.0, 51.0, 51.0),
                    white=(255.0, 255.0, 255.0), yellow=(255.0, 255.0, 0.0), light=0.74,
                    asphalt_grain=0.0, grass_grain=0.24, paint_grain=0.0, grain_fade_m=0.035),
    notes="Gazebo GEM track: 1 cm per road-texture pixel, camera pose fitted to test.png",
)

SCENARIOS: dict[str, Scenario] = {"highway": HIGHWAY, "gem": GEM}


def get_scenario(scenario: str | Scenario, world: str | None = None) -> Scenario:
    """Look a scenario up by name (or pass a :class:`Scenario` through); ``world``
    (``"plain"`` or ``"varied"``) replaces the scenario's own world when given."""
    if not isinstance(scenario, Scenario):
        try:
            scenario = SCENARIOS[scenario]
        except KeyError:
            raise ValueError(f"unknown scenario {scenario!r}; choose from "
                             f"{', '.join(SCENARIOS)}") from None
    if world is not None and world != scenario.world:
        if world not in WORLDS:
            raise ValueError(f"unknown world {world!r}; choose from {', '.join(WORLDS)}")
        scenario = dataclasses.replace(scenario, world=world)
    return scenario

