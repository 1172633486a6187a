"""The hand-set starting checkpoints (``*-handset.json``): the assignment's defaults and
camera poses read off the frames in ``../shared/data/mp1/frames``. Fitting starts here.

Run ``python -m training.handset`` to rewrite ``checkpoints/*-handset.json``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from lanetorch.checkpoint import (
    Band,
    Checkpoint,
    LineFitParams,
    Morphology,
    Thresholds,
    from_camera,
)
from lanetorch.geometry.camera import bev_range_m
from synthetic_data.scenarios import SCENARIOS

CHECKPOINTS = Path(__file__).resolve().parent.parent / "checkpoints"


def real_road_thresholds() -> Thresholds:
    """The start for real roads: bands that do not depend on the frame's strongest edge or
    on the light. The marking-width filter (a stripe 8-35 cm wide, at least 30 % brighter
    than the road beside it) and the relative lateral gradient (a step of at least 40 % of
    the local level) are on; the road-edge filter and the colour bands start off, with
    their edges where a fit that switches them on begins its search."""
    return Thresholds(gradient=Band(40.0, 255.0), gradient_mode="x", gradient_scale="relative",
                      marking=Band(30.0, 255.0), edge=Band(40.0, 255.0, enabled=False),
                      color=Band(100.0, 255.0, enabled=False),
                      white_l=Band(200.0, 255.0, enabled=False),
                      yellow_h=Band(15.0, 35.0, enabled=False))


def real_road_head(**changes) -> LineFitParams:
    """The head for real roads (the assignment's windows and checks, with these changes):
    lane bases at the nearest significant peak, of up to 3 per side; lanes fitted as
    parallel curves whose width may change as a 1.5 degree pitch error makes it; pixels
    further than 0.3 m from a first fit dropped; urban lanes from 2.2 m (to a kerb up to
    5.5 m) wide; a lane bounded by a kerb or parked cars without paint put 3.3 m from the
    one that is found (a fit sets this to its labels' median lane width), unless a worn
    line parallel to it lies within 0.75 m of that place (a fifth of a lane: lanes of one
    road class differ by about that much, 3.0-3.75 m on motorways, 2.75-3.5 m in towns, and
    the neighbour lane's line is a whole lane away); no lane base within 0.4 m of the
    camera's centre line (arrows painted in the lane); where the car points across the
    road by more than the sliding windows can follow (a lane change, up to about 29
    degrees), the search is made again in the view sheared upright for that heading."""
    params = dict(base_peak_share=0.1, couple_windows=True, base_candidates=3,
                  max_pitch_error_rad=float(np.radians(1.5)), joint_fit=True,
                  outlier_px=32.0, lane_width_m=(2.2, 5.5), infer_width_m=3.3,
                  infer_snap_m=0.75, centre_clear_m=0.4, max_heading_rad=0.5)
    params.update(changes)
    return LineFitParams(**params)


def highway() -> Checkpoint:
    """KITTI-style car camera, 1242x375: KITTI's published intrinsics, camera 1.65 m up,
    level. The bird's-eye view is 12 m wide at 3 cm and 5 cm per pixel, from where the
    bottom row meets the road to where a 3 m dash still spans 4 rows
    (:func:`lanetorch.geometry.camera.bev_range_m`); in it, pixels in runs shorter than
    0.5 m along the road are dropped."""
    camera = {"fx": 721.5, "fy": 721.5, "cx": 609.6, "cy": 172.9, "pitch": 0.0, "yaw": 0.0,
              "roll": 0.0, "height_m": 1.65}
    w, h = 1242, 375
    roi = np.array([[0, h - 1], [w - 1, h - 1], [w - 1, 185], [0, 185]], float)
    mpp = SCENARIOS["highway"].bev.metres_per_pixel
    z_near, z_far = bev_range_m(camera, (w, h))
    # +-6 m of road holds the neighbour lanes: a solid line one lane out must not win the
    # histogram over a dashed ego line
    bev_size = (400, int(round((z_far - z_near) / mpp[1])))
    return from_camera("highway-handset", (w, h), bev_size, mpp, z_near, camera,
                       line_fit=real_road_head(), thresholds=real_road_thresholds(),
                       roi=roi, morphology=Morphology(bev_min_length_m=0.5),
                       notes="hand-set: KITTI's camera, the real-road bands and head")


def gem() -> Checkpoint:
    """GEM simulator camera, 640x480, horizontal field of view 90 deg (fx = 320 px); the
    horizon of test.png is at row 240, so the camera is level; height 1.56 m from the
    slopes of the lines in test.png and the 11 m road of the Gazebo track.
    Grass is as saturated as the yellow line (HLS S 182 vs 252),
    so the S band is off and white (L) and yellow (hue 22-34; grass is 40) masks are
    used instead. The gradient band is off too: the grass edge runs a few pixels from the
    yellow line and its texture is full of edges."""
    f = 320.0 / math.tan(1.5708 / 2)
    camera = {"fx": f, "fy": f, "cx": 320.0, "cy": 240.0, "pitch": 0.0, "yaw": 0.0,
              "roll": 0.0, "height_m": 1.56}
    w, h = 640, 480
    roi = np.array([[0, h - 1], [w - 1, h - 1], [w - 1, 246], [0, 246]], float)
    th = Thresholds(gradient=Band(25.0, 100.0, enabled=False),
                    color=Band(100.0, 255.0, enabled=False),
                    white_l=Band(170.0, 255.0, enabled=True),
                    yellow_h=Band(22.0, 34.0, enabled=True), yellow_s_min=100.0)
    lf = LineFitParams(lane_width_m=(2.5, 5.5), base_peak_share=0.1, couple_windows=True)
    bev = SCENARIOS["gem"].bev
    return from_camera("gem-handset", (w, h), bev.bev_size, bev.metres_per_pixel,
                       bev.z_near_m, camera,
                       thresholds=th, roi=roi, line_fit=lf,
                       notes="hand-set from test.png of the simulator")


def culane() -> Checkpoint:
    """The highway start moved to CULane's 1640x590 camera (see training.adapt), with the
    assignment's highest-peak lane bases (in city traffic the peak nearest the centre is
    often a car or an arrow painted on the road) and a bird's-eye view +-4.5 m wide: the
    ego lane with a margin, but not the cars in the next lanes."""
    from training.adapt import adapt_to_image_size

    moved = adapt_to_image_size(highway(), (1640, 590))
    camera = dict(moved.camera)
    z_near = camera.pop("z_near_m")
    return from_camera("culane-handset", moved.image_size, (300, moved.bev_size[1]),
                       moved.metres_per_pixel, z_near, camera, thresholds=moved.thresholds,
                       roi=moved.roi, morphology=moved.morphology,
                       line_fit=real_road_head(base_peak_share=1.0),
                       notes="the highway hand-set start adapted to 1640x590 (CULane)")


STARTS = ("highway-handset", "gem-handset", "culane-handset")


def start_for(image_size: tuple[int, int] | None = None,
              scenario: str | None = None) -> tuple[str, str]:
    """The hand-set preset a fit starts from when none is named, and why (one phrase).

    Synthetic frames: their scenario's start. Otherwise the start made for frames of
    ``image_size`` (W, H); for any other size ``culane-handset``, a real car camera's pose
    with a +-4.5 m bird's-eye view, which the fit first moves to that size
    (``training.adapt``; docs/fitting.md fits TuSimple's 1280x720 frames from it).

    Example:
        >>> start_for(scenario="gem")
        ('gem-handset', 'the gem scenario of the synthetic frames')
        >>> start_for((1640, 590))[0], start_for((1280, 720))[0]
        ('culane-handset', 'culane-handset')
    """
    from lanetorch.checkpoint import load_preset

    if scenario is not None:
        return f"{scenario}-handset", f"the {scenario} scenario of the synthetic frames"
    w, h = image_size
    for name in STARTS:
        if tuple(load_preset(name).image_size) == (w, h):
            return name, f"the hand-set start made for {w}x{h} frames"
    return "culane-handset", (f"no hand-set start is made for {w}x{h} frames; a real car "
                              "camera's, moved to that size")


def main() -> None:
    for ckpt in (highway(), gem(), culane()):
        ckpt.save(CHECKPOINTS / f"{ckpt.name}.json")
        print("wrote", CHECKPOINTS / f"{ckpt.name}.json")
        if not (CHECKPOINTS / f"{ckpt.name.removesuffix('-handset')}.json").exists():
            ckpt.name = ckpt.name.removesuffix("-handset")
            ckpt.save(CHECKPOINTS / f"{ckpt.name}.json")


if __name__ == "__main__":
    main()
