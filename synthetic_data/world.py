"""The varied world of one sequence, drawn from its seed: road layout, surface colours and
textures, paint and its wear, the sun, scenery, traffic, the camera's pose around the
nominal one and its response (exposure, white balance, vignetting, glare, blur, noise,
JPEG or video compression).

Everything here is drawn once per sequence from its own random stream, so conditions
(``shadow``, ``snow``, ...) never change the world of a seed. Ranges are in
:class:`~synthetic_data.scenarios.WorldConfig`; see docs/synthetic.md for why each
varies.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from synthetic_data.layouts import make_varied_layout
from synthetic_data.primitives import Lighting
from synthetic_data.road import RoadLayout
from synthetic_data.scenarios import Scenario
from synthetic_data.scenery import Scenery, make_scenery
from synthetic_data.traffic import Mover, make_traffic

RGB = tuple[float, float, float]
PERIOD_M = 204.8            # scenery and ground features repeat after this (the tile)


@dataclass(frozen=True)
class SurfaceLook:
    """Albedo (0-255 RGB, lit by the sun), grain amplitude, and the weights of the
    sequence's ground features (patches, seams, cracks, manholes) and of the detail
    pattern (paving joints, sleepers) on one surface."""
    rgb: RGB
    grain: float
    features: float = 0.0
    detail: float = 0.0


@dataclass(frozen=True)
class Look:
    surfaces: dict[str, SurfaceLook]
    white: RGB
    yellow: RGB
    paint_fade: float            # paint alpha lost everywhere
    paint_patchy: float          # and where the wear texture is high
    grain_scale: float           # texture coordinates are divided by this
    feature_amp: float           # contrast of patches / seams / cracks
    seams_bright: bool           # sealant seams shine instead of being dark
    sky_top: RGB
    sky_horizon: RGB
    treeline_rgb: RGB
    haze_rgb: RGB
    haze: float
    haze_distance_m: float
    face_factor: tuple[float, float]   # kerb faces facing right (+d) and left (-d)


@dataclass(frozen=True)
class Sun:
    azimuth_rad: float           # towards the sun, from the road direction, + right
    elevation_rad: float
    strength: float              # direct share of the light (0 overcast .. ~0.7)
    shadow_darkness: float       # light lost in full shadow

    @property
    def lighting(self) -> Lighting:
        return Lighting.from_angles(self.azimuth_rad, self.elevation_rad, self.strength)

    @property
    def shadow_offset_per_m(self) -> tuple[float, float]:
        """Where the shadow of a point 1 m up falls, in (s, d) metres from its foot."""
        k = 1.0 / math.tan(self.elevation_rad)
        return -k * math.cos(self.azimuth_rad), -k * math.sin(self.azimuth_rad)


@dataclass(frozen=True)
class Photometric:
    """The camera's response of one sequence."""
    gain: float
    gamma: float
    white_balance: RGB
    vignetting: float
    glare: tuple[float, float, float] | None   # (x, y) of the glare source in px, strength
    blur_sigma_px: float
    noise_sigma: float
    fine_texture: float          # per-pixel speckle of the ground (relative)
    codec: str                   # "none" | "jpeg" | "video"
    quality: int
    video_scale: float


@dataclass(frozen=True)
class World:
    layout: RoadLayout
    look: Look
    sun: Sun
    photometric: Photometric
    pitch_offset_rad: float
    roll_offset_rad: float
    height_m: float
    scenery: Scenery
    movers: tuple[Mover, ...]
    texture_seed: int

    def to_json(self) -> dict:
        """A summary for the labels' ``params`` (the objects are counted, not listed)."""
        look = {k: v for k, v in dataclasses.asdict(self.look).items() if k != "surfaces"}
        look["surfaces"] = {k: [round(c, 1) for c in v.rgb] for k, v in
                            self.look.surfaces.items()}
        return {"kind": self.layout.kind, "look": _rounded(look),
                "sun": _rounded(dataclasses.asdict(self.sun)),
                "photometric": _rounded(dataclasses.asdict(self.photometric)),
                "pitch_offset_rad": self.pitch_offset_rad,
                "roll_offset_rad": self.roll_offset_rad, "height_m": self.height_m,
                "scenery": self.scenery.counts(),
                "traffic": {"moving": len(self.movers),
                            "parked": self.scenery.counts().get("parked", 0)},
                "texture_seed": self.texture_seed}


def _rounded(obj):
    if isinstance(obj, float):
        return round(obj, 5)
    if isinstance(obj, dict):
        return {k: _rounded(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_rounded(v) for v in obj]
    return obj


def _tint(rgb, t: float) -> RGB:
    """Warm (t > 0) or cool (t < 0) shift of a grey."""
    r, g, b = rgb
    return (r * (1 + t), g * (1 + 0.2 * t), b * (1 - t))


def _mul(rgb, k: float) -> RGB:
    return tuple(float(c * k) for c in rgb)


def _look(scn: Scenario, layout: RoadLayout, rng: np.random.Generator, sun: Sun) -> Look:
    wc = scn.varied
    lo, hi = wc.asphalt_grey
    g = float(lo + (hi - lo) * rng.beta(2.0, 1.8))      # the whole range, mid greys most
    tint = float(rng.uniform(-wc.asphalt_tint, wc.asphalt_tint))
    asphalt = _tint((g, g, g * 1.02), tint)
    grain = float(rng.uniform(0.04, 0.16))
    feat = float(rng.uniform(0.3, 1.0))
    stone = float(rng.uniform(130, 215))
    stone_rgb = _tint((stone, stone, stone), float(rng.uniform(-0.03, 0.05)))
    pav = float(rng.uniform(110, 195))
    paving = _tint((pav, pav, pav), float(rng.uniform(-0.03, 0.06)))
    # grass: olive green in sun and shade, or dry
    gk = float(rng.uniform(0.6, 1.15))
    grass = (_mul((78.0, 98.0, 52.0), gk) if rng.random() < 0.65 else
             _mul((128.0, 122.0, 84.0), gk))
    gravel = _tint(_mul((120, 112, 100), float(rng.uniform(0.75, 1.25))), 0.0)
    seam_bright = rng.random() < 0.3
    surfaces = {
        "asphalt": SurfaceLook(asphalt, grain, 1.0),
        "asphalt2": SurfaceLook(_mul(asphalt, float(rng.uniform(0.75, 1.25))), grain, 1.0),
        "asphalt_centre": SurfaceLook(_mul(asphalt, float(rng.uniform(0.88, 1.03))), grain,
                                      1.0),
        "shoulder": SurfaceLook(_mul(asphalt, float(rng.uniform(0.9, 1.15))), grain * 1.2,
                                1.0),
        "parking": SurfaceLook(_mul(paving, float(rng.uniform(0.7, 0.95))), 0.08, 0.3, 0.6),
        "gutter_dark": SurfaceLook(_mul(asphalt, float(rng.uniform(0.55, 0.85))), grain, 0.5),
        "gutter_cobble": SurfaceLook(_mul(stone_rgb, float(rng.uniform(0.7, 0.95))), 0.1, 0.0,
                                     1.0),
        "kerb_top": SurfaceLook(stone_rgb, 0.05, 0.0, 0.3),
        "kerb_face": SurfaceLook(stone_rgb, 0.05),
        "paving": SurfaceLook(paving, 0.07, 0.0, 1.0),
        "sidewalk_asphalt": SurfaceLook(_mul(asphalt, float(rng.uniform(0.9, 1.25))), grain,
                                        0.6),
        "cycle": SurfaceLook(_mul((150, 72, 62), float(rng.uniform(0.75, 1.15))), 0.07, 0.3),
        "grass": SurfaceLook(grass, float(rng.uniform(0.22, 0.4))),
        "dry_grass": SurfaceLook(_mul((140, 128, 84), float(rng.uniform(0.8, 1.1))), 0.3),
        "gravel": SurfaceLook(gravel, 0.35, 0.0, 1.0),
        "track_concrete": SurfaceLook(_mul(stone_rgb, 0.8), 0.08, 0.3),
        "rail_head": SurfaceLook(_mul((205, 205, 210), float(rng.uniform(0.8, 1.15))), 0.05),
        "rail_dark": SurfaceLook(_mul((40, 36, 34), float(rng.uniform(0.8, 1.4))), 0.1),
        "seam": SurfaceLook(_mul(asphalt, float(rng.uniform(1.35, 1.8))) if seam_bright
                            else _mul(asphalt, float(rng.uniform(0.35, 0.65))), 0.03),
    }
    w = float(rng.uniform(*wc.paint_white))
    yellowing = float(rng.uniform(0.0, 0.08)) if rng.random() < 0.4 else 0.0
    white = (w, w * (1 - 0.3 * yellowing), w * (1 - yellowing))
    yk = float(rng.uniform(0.85, 1.05))
    yellow = (226.0 * yk, 184.0 * yk, 48.0 * yk)
    wear = float(rng.uniform(*wc.paint_wear)) ** 1.5     # more fresh than faded
    # sky from deep blue through pale to overexposed white
    clear = rng.random()
    top = np.array([60.0, 110.0, 200.0]) + clear * np.array([150.0, 120.0, 45.0])
    top = np.minimum(top, 250.0)
    hor = np.minimum(top + np.array([60.0, 50.0, 25.0]) * rng.uniform(0.5, 1.2), 255.0)
    haze_rgb = tuple(float(v) for v in 0.55 * hor + 0.45 * np.array([140.0, 150.0, 135.0]))
    tree = tuple(float(v) for v in np.array([50.0, 68.0, 44.0]) * rng.uniform(0.7, 1.3))
    light = sun.lighting
    return Look(surfaces=surfaces, white=white, yellow=yellow,
                paint_fade=0.45 * wear, paint_patchy=float(rng.uniform(0.2, 0.7)) * wear,
                grain_scale=float(np.exp(rng.uniform(np.log(0.6), np.log(1.8)))),
                feature_amp=feat, seams_bright=seam_bright,
                sky_top=tuple(float(v) for v in top), sky_horizon=tuple(float(v) for v in hor),
                treeline_rgb=tree, haze_rgb=haze_rgb, haze=float(rng.uniform(0.15, 0.5)),
                haze_distance_m=float(rng.uniform(250.0, 900.0)),
                face_factor=(light.factor((0.0, 1.0, 0.0)), light.factor((0.0, -1.0, 0.0))))


def _sun(rng: np.random.Generator) -> Sun:
    sunny = rng.random() < 0.75
    return Sun(azimuth_rad=float(rng.uniform(-math.pi, math.pi)),
               elevation_rad=float(np.radians(rng.uniform(18.0, 62.0))),
               strength=float(rng.uniform(0.55, 0.75) if sunny else rng.uniform(0.1, 0.3)),
               shadow_darkness=float(rng.uniform(0.45, 0.8) if sunny else
                                     rng.uniform(0.05, 0.2)))


def _photometric(scn: Scenario, rng: np.random.Generator, asphalt_grey: float,
                 sun: Sun, pitch: float) -> Photometric:
    wc, c = scn.varied, scn.camera
    lo, hi = wc.exposure_gain
    # mostly a little over 1 (auto-exposure aims at a mid grey), the tails to the range
    gain = float(np.exp(np.clip(rng.normal(np.log(1.1), 0.3), np.log(lo), np.log(hi))))
    # auto-exposure never lets the road itself go black or white
    gain = float(np.clip(gain, 40.0 / asphalt_grey, 175.0 / asphalt_grey))
    # white balance: a colour temperature (red against blue) and a little green tint
    t = float(rng.uniform(*wc.white_balance)) - 1.0
    tint = float(rng.uniform(-wc.white_balance_tint, wc.white_balance_tint))
    wb = (1.0 + t, 1.0 + tint, 1.0 - t)
    glare = None
    ahead = math.cos(sun.azimuth_rad) > 0.3
    if rng.random() < wc.glare_probability * (2.0 if ahead and sun.strength > 0.4 else 0.5):
        # the sun (or its flare) at the top of the frame, in the direction it stands
        x = c.cx + c.fx * math.tan(float(np.clip(sun.azimuth_rad, -1.0, 1.0)))
        y = c.cy - c.fy * math.tan(sun.elevation_rad * 0.5 + pitch)
        glare = (float(x), float(y), float(rng.uniform(40.0, 140.0)))
    r = rng.random()
    codec = "jpeg" if r < wc.jpeg_probability else \
        "video" if r < wc.jpeg_probability + wc.video_probability else "none"
    quality = int(rng.integers(*wc.jpeg_quality)) if codec == "jpeg" else \
        int(rng.integers(*wc.video_quality)) if codec == "video" else 100
    return Photometric(gain=gain, gamma=float(rng.uniform(*wc.gamma)), white_balance=wb,
                       vignetting=float(rng.uniform(*wc.vignetting)), glare=glare,
                       blur_sigma_px=float(rng.uniform(*wc.blur_sigma_px)),
                       noise_sigma=float(rng.uniform(*wc.noise_sigma)),
                       fine_texture=float(rng.uniform(*wc.fine_texture)), codec=codec,
                       quality=quality, video_scale=float(rng.uniform(*wc.video_scale)))


def draw_layout(scn: Scenario, rng: np.random.Generator, params: dict) -> RoadLayout:
    return make_varied_layout(scn.varied, scn.road, rng, params)


def draw_world(scn: Scenario, layout: RoadLayout, rng: np.random.Generator,
               ego_speed_mps: float, seed: int) -> World:
    """Everything but the layout and the drive (drawn before, from the same stream)."""
    wc, c = scn.varied, scn.camera
    sun = _sun(rng)
    look = _look(scn, layout, rng, sun)
    pitch = float(rng.uniform(-wc.pitch_offset_rad, wc.pitch_offset_rad))
    roll = float(rng.uniform(-wc.roll_offset_rad, wc.roll_offset_rad))
    height = c.height_m + float(rng.uniform(-wc.height_offset_m, wc.height_offset_m))
    asphalt_grey = float(np.mean(look.surfaces["asphalt"].rgb))
    photo = _photometric(scn, rng, asphalt_grey, sun, c.pitch_rad + pitch)
    movers, parked = make_traffic(layout, rng, ego_speed_mps, PERIOD_M)
    scenery = make_scenery(layout, rng, PERIOD_M, parked, look)
    return World(layout=layout, look=look, sun=sun, photometric=photo,
                 pitch_offset_rad=pitch, roll_offset_rad=roll, height_m=height,
                 scenery=scenery, movers=tuple(movers),
                 texture_seed=int(np.random.SeedSequence([seed, 31]).generate_state(1)[0]))


def urban_speed(layout: RoadLayout) -> tuple[float, float]:
    """Drive speeds (m/s) by road kind: motorways keep the scenario's."""
    return (8.0, 16.0) if layout.kind in ("urban", "arterial") else (0.0, 0.0)
