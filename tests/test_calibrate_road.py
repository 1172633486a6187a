"""`lanetorch calibrate-road`: a new camera calibrated from its own unlabelled frames.

Synthetic drives with a known camera (pitch, height, focal length recovered); the Udacity
dash-cam video (the ego lane in hand-labelled frames, the offset against a fit with
labels); the shared KITTI road frames (horizon, height, ego-lane F against a fit with
labels); and the pieces: vanishing point, camera from it, refocusing, dash period,
bonnet, tangents, bad input.
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil

import cv2
import numpy as np
import pytest
from conftest import REPO, shared_path

from lanetorch.checkpoint import load
from lanetorch.cli import main
from lanetorch.geometry.camera import ground_to_image_np
from lanetorch.geometry.vanishing import ego_slopes, line_segments, vanishing_point
from training.road_calibration import focal
from training.road_calibration.calibrate import (
    RoadCalibrationConfig,
    RoadCalibrationError,
    calibrate_road,
)
from training.road_calibration.evidence import (
    Horizon,
    camera_from_horizon,
    consensus,
    vanishing_point_of,
)
from training.road_calibration.hood import hood_rows_px
from training.road_calibration.lane_lines import line_pair


def _project(camera, pts_m):
    G = ground_to_image_np(camera)
    p = np.c_[pts_m, np.ones(len(pts_m))] @ G.T
    return p[:, :2] / p[:, 2:3]


# -- the pieces --------------------------------------------------------------------------

def test_segments_of_two_painted_lines_meet_at_their_vanishing_point():
    cam = {"fx": 700.0, "fy": 700.0, "cx": 400.0, "cy": 250.0, "pitch": 0.04, "yaw": 0.02,
           "roll": 0.0, "height_m": 1.4}
    img = np.full((500, 800, 3), 70, np.uint8)
    for x in (-1.7, 1.9):                 # two lines 3.6 m apart, 0.15 m wide, 4-60 m ahead
        z = np.array([4.0, 60.0])
        quad = np.r_[_project(cam, np.c_[np.full(2, x - 0.075), z]),
                     _project(cam, np.c_[np.full(2, x + 0.075), z])[::-1]]
        cv2.fillPoly(img, [np.round(quad).astype(np.int32)], (230, 230, 230), cv2.LINE_AA)
    seg = line_segments(img)
    vp = vanishing_point(seg, (800, 500), np.random.default_rng(0))
    u0, v0 = vanishing_point_of(cam)
    assert vp is not None and vp.both_sides
    assert abs(vp.u - u0) < 2.0 and abs(vp.v - v0) < 2.0
    kl, kr = ego_slopes(seg, vp)
    # k = X cos(pitch) / (h cos(yaw)): the lines' lateral positions over the height
    scale = math.cos(cam["pitch"]) / (cam["height_m"] * math.cos(cam["yaw"]))
    assert kl == pytest.approx(-1.7 * scale, abs=0.03)
    assert kr == pytest.approx(1.9 * scale, abs=0.03)


@pytest.mark.parametrize("roll", [0.0, 0.015])
def test_camera_from_its_vanishing_point_and_lane_slopes_is_the_camera(roll):
    cam = {"fx": 900.0, "fy": 900.0, "cx": 640.0, "cy": 360.0, "pitch": 0.05,
           "yaw": -0.03, "roll": roll, "height_m": 1.3}
    u, v = vanishing_point_of(cam)
    z = np.array([8.0, 20.0])
    lines = [_project(cam, np.c_[np.full(2, x), z]) for x in (-1.8, 1.8)]
    slopes = [(p[1, 0] - p[0, 0]) / (p[1, 1] - p[0, 1]) for p in lines]
    hz = Horizon(u, v, 0.0, 0.0, slopes[1] - slopes[0], -math.tan(roll) if roll else None,
                 [0])
    got = camera_from_horizon(hz, 900.0, 900.0, 640.0, 360.0, 3.6)
    for key, tol in (("pitch", 1e-6), ("yaw", 1e-6), ("roll", 1e-6)):
        assert got[key] == pytest.approx(cam[key], abs=tol), key
    assert got["height_m"] == pytest.approx(1.3, rel=0.01)


def test_refocusing_keeps_the_horizon_and_the_lanes_in_the_image():
    cam = {"fx": 700.0, "fy": 700.0, "cx": 480.0, "cy": 270.0, "pitch": 0.03, "yaw": 0.01,
           "roll": 0.0, "height_m": 1.2}
    new = focal.refocus(cam, 1000.0)
    assert vanishing_point_of(new) == pytest.approx(vanishing_point_of(cam), abs=1e-6)
    # a lane line 1.8 m to the side stays where it was in the image, the road ahead
    # stretches: distances along it scale with the focal length
    row = 500.0
    for c in (cam, new):
        G = np.linalg.inv(ground_to_image_np(c))
        x0, z0, w0 = G @ [480.0, row, 1.0]
        c["_z"] = z0 / w0
    assert new["_z"] / cam["_z"] == pytest.approx(1000.0 / 700.0, rel=0.03)
    lines = [_project(c, np.c_[[1.8, 1.8], [10.0 * c["fx"] / 700.0, 20.0]]) for c in (cam, new)]
    slopes = [(p[1, 0] - p[0, 0]) / (p[1, 1] - p[0, 1]) for p in lines]
    assert slopes[1] == pytest.approx(slopes[0], rel=0.002)


def test_dash_period_of_broken_lines_and_none_for_solid_ones():
    z = np.arange(5.0, 40.0, focal.STEP_M)
    rng = np.random.default_rng(0)

    def line(period, dash, phase):
        paint = ((z + phase) % period) < dash
        return np.where(paint, 90.0, 3.0) + rng.normal(0, 4, len(z))

    broken = [(i, line(12.0, 3.0, rng.uniform(0, 12))) for i in range(6)]
    found = focal.dash_period(z, broken)
    assert found.period_m == pytest.approx(12.0, abs=0.1) and found.peak > 0.5
    solid = [(i, np.full(len(z), 90.0) + rng.normal(0, 4, len(z))) for i in range(6)]
    assert focal.dash_period(z, solid).period_m is None
    # one long stretch of paint and then none: broken, but no period (every peak of the
    # autocorrelation below zero; this once failed instead of saying so)
    once = [(i, np.where(z < 5.0 + 10.0 + i, 90.0, 3.0) + rng.normal(0, 4, len(z)))
            for i in range(3)]
    assert focal.dash_period(z, once).period_m is None


def test_bonnet_rows_from_where_the_lane_lines_end():
    from types import SimpleNamespace as Ev

    seg = np.array([[100.0, 250.0, 180.0, 150.0], [300.0, 250.0, 220.0, 150.0]])
    ev = [Ev(segments=seg, inliers=np.array([True, True]))] * 5
    assert hood_rows_px(ev, (400, 300)) == 49
    to_bottom = np.array([[60.0, 299.0, 180.0, 150.0], [340.0, 299.0, 220.0, 150.0]])
    ev = [Ev(segments=to_bottom, inliers=np.array([True, True]))] * 5
    assert hood_rows_px(ev, (400, 300)) == 0


@pytest.mark.parametrize("radius_m", [150.0, 300.0, -300.0])
def test_tangents_of_a_bend_meet_on_the_horizon(radius_m):
    # the left line dashed (paint 3 m in 12), the right one solid; the car 0.4 m off the
    # lane centre, heading 0.01 rad off the road
    cam = {"fx": 900.0, "fy": 900.0, "cx": 621.0, "cy": 187.5, "pitch": 0.026, "yaw": 0.0,
           "roll": 0.0, "height_m": 1.35}
    z = np.linspace(7.0, 35.0, 57)
    dashes = (z - 7.0) % 12.0 < 3.0
    lanes = [_project(cam, np.c_[x - 0.4 + 0.01 * zz + zz ** 2 / (2 * radius_m), zz])
             for x, zz in ((-1.8, z[dashes]), (1.8, z))]
    pair = line_pair(0, *lanes)
    _, v0 = vanishing_point_of(cam)
    assert abs(pair.v - v0) < 0.5
    assert pair.width_over_height == pytest.approx(3.6 / 1.35, rel=0.02)


def test_consensus_drops_frames_that_disagree():
    pts = [(i, 600.0 + i % 3, 170.0 + (i % 5) * 0.5, 2.1) for i in range(20)]
    pts += [(20, 900.0, 120.0, 2.1), (21, 601.0, 171.0, 3.4)]
    hz = consensus(pts, (1242, 375))
    assert 20 not in hz.frames and 21 in hz.frames    # a line beyond the ego lane: width only
    assert hz.v == pytest.approx(171.0, abs=1.0)
    assert hz.width_over_height == pytest.approx(2.1)


def test_frames_without_lines_fail_with_one_line_and_write_nothing(tmp_path, capsys):
    folder = tmp_path / "night"
    folder.mkdir()
    rng = np.random.default_rng(0)
    for i in range(4):
        cv2.imwrite(str(folder / f"{i}.png"), rng.integers(0, 30, (120, 160, 3), np.uint8))
    out = tmp_path / "cal.json"
    assert main(["calibrate-road", str(folder), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "frames" in err[0]
    assert not any(tmp_path.glob("cal*"))
    with pytest.raises(RoadCalibrationError):
        calibrate_road([np.zeros((120, 160, 3), np.uint8)] * 3, progress=False)


def _numbered(n, size=(64, 48)):
    """Frames whose grey level is their index times 5."""
    return [np.full((size[1], size[0], 3), 5 * i, np.uint8) for i in range(n)]


def test_frames_are_spread_over_videos_bags_and_folders(tmp_path, monkeypatch):
    from lanetorch.io.rosbag import write_image_bag
    from training.road_calibration import inputs

    video = tmp_path / "drive.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 48))
    for f in _numbered(40):
        writer.write(f)
    writer.release()
    got = inputs.sample_frames([video], 5)
    levels = [int(round(f.mean() / 5)) for f in got.frames]
    assert levels == [0, 10, 20, 29, 39] and got.sequence
    assert got.sources[1] == f"{video} frame 10"
    monkeypatch.setattr(inputs, "SEEK_STRIDE", 1)        # a long video: seeking
    assert [int(round(f.mean() / 5)) for f in inputs.sample_frames([video], 5).frames] == \
        levels
    bag = write_image_bag(tmp_path / "drive.bag", _numbered(20))
    got = inputs.sample_frames([bag], 4)
    assert [int(round(f.mean() / 5)) for f in got.frames] == [0, 6, 13, 19] and got.sequence
    folder = tmp_path / "photos"
    folder.mkdir()
    for i, f in enumerate(_numbered(6)):
        cv2.imwrite(str(folder / f"{i:02d}.png"), f)
    got = inputs.sample_frames([folder], 3)
    assert [int(round(f.mean() / 5)) for f in got.frames] == [0, 2, 5] and not got.sequence


def test_cli_default_dash_period_is_the_calibrations():
    from lanetorch.cli import calibrate_road as cli

    assert cli.DEFAULT_DASH_PERIOD_M == focal.DEFAULT_DASH_PERIOD_M


# -- synthetic drives with a known camera ------------------------------------------------

def _drive(scenario, camera_changes, n, seed, params):
    """Frames of a drive in the plain world: its camera is the one given, not moved per
    sequence as the varied world's is (docs/calibrate-road.md has the varied world)."""
    from synthetic_data import render_sequence
    from synthetic_data.scenarios import SCENARIOS

    scn = SCENARIOS[scenario]
    cam = dataclasses.replace(scn.camera, **camera_changes)
    frames = [np.ascontiguousarray(f.rgb[..., ::-1])
              for f in render_sequence(scn.replace(camera=cam), n, seed=seed, params=params,
                                       world="plain")]
    return frames, cam


# a highway camera that is not the preset's: longer lens, pitched down 1.5 deg, lower, its
# principal point at the centre, on a gentle 800 m bend; and the GEM camera (90 deg field
# of view) pitched down 4 deg, higher, on a straight stretch. The generator's dashes are
# 3 m + 9 m and 6 m + 6 m: a 12 m period, as a road authority sets one
DRIVES = {
    "highway": (dict(fx=1100.0, fy=1100.0, cx=621.0, cy=187.5, pitch_rad=math.radians(1.5),
                     height_m=1.35), dict(radius_m=800.0, lane_width_m=3.6), 3.6),
    "gem": (dict(pitch_rad=math.radians(4.0), height_m=1.9), dict(radius_m=0.0), 4.4),
}


@pytest.fixture(scope="module", params=list(DRIVES))
def synthetic(request):
    changes, params, width = DRIVES[request.param]
    frames, cam = _drive(request.param, changes, 40, 3, params)
    cfg = RoadCalibrationConfig(lane_width_m=width, dash_period_m=12.0, fit_thresholds=False)
    return calibrate_road(frames, cfg, progress=False), cam


def test_synthetic_pitch_within_0_3_degrees(synthetic):
    result, cam = synthetic
    # the pitch is the principal point's: the found camera's is the image centre, as the
    # drive's is
    assert (result.checkpoint.camera["cx"], result.checkpoint.camera["cy"]) == (cam.cx, cam.cy)
    assert abs(result.report["camera"]["pitch_deg"] - math.degrees(cam.pitch_rad)) <= 0.3


def test_synthetic_height_within_5_percent(synthetic):
    result, cam = synthetic
    assert result.report["camera"]["height_m"] == pytest.approx(cam.height_m, rel=0.05)


def test_synthetic_focal_length_within_5_percent_when_not_given(synthetic):
    result, cam = synthetic
    assert result.report["focal_length"]["source"] == "broken-line period"
    assert result.report["camera"]["fx_px"] == pytest.approx(cam.fx, rel=0.05)
    # and the prior it started from was not: the period moved it
    assert result.report["focal_length"]["fx_before_px"] != pytest.approx(cam.fx, rel=0.05)


def test_synthetic_report_carries_its_frames_and_spread(synthetic):
    result, _ = synthetic
    rep = result.report
    assert rep["frames"]["carried_the_pose"] >= 0.8 * rep["frames"]["read"]
    assert rep["uncertainty"]["subsets"] == 5
    assert 0 < rep["uncertainty"]["horizon_row_px"] < 5
    assert not [w for w in result.warnings if "weak" in w or "dark" in w]


def test_a_given_focal_length_is_kept():
    frames, cam = _drive("gem", DRIVES["gem"][0], 12, 5, DRIVES["gem"][1])
    cfg = RoadCalibrationConfig(lane_width_m=4.4, fx=cam.fx, fit_thresholds=False)
    result = calibrate_road(frames, cfg, progress=False)
    assert result.report["focal_length"]["source"] == "given"
    assert result.checkpoint.camera["fx"] == cam.fx


def test_self_training_moves_a_too_strict_band_onto_the_paint():
    # the GEM camera, known; the marking band set far too strict (contrast 80 %, the
    # paint's is 20-60 %): the lanes the head still finds teach the band where paint is
    from lanetorch.checkpoint import Band
    from training.fit import FitConfig, candidate_thresholds, fit
    from training.road_calibration.detections import detect
    from training.road_calibration.start import road_checkpoint
    from training.road_calibration.thresholds import training_frames

    frames, cam = _drive("gem", {}, 12, 3, {"radius_m": 0.0})
    camera = {"fx": cam.fx, "fy": cam.fy, "cx": cam.cx, "cy": cam.cy, "pitch": 0.0,
              "yaw": 0.0, "roll": 0.0, "height_m": cam.height_m}
    start = road_checkpoint(camera, cam.image_size, "gem", hood_rows_px=cam.hood_rows_px)
    strict = dataclasses.replace(start, thresholds=dataclasses.replace(
        start.thresholds, marking=Band(80.0, 255.0), gradient=Band(40.0, 255.0, False)))
    dets = detect(strict, frames, sequence=True)
    assert sum(d.confident for d in dets) >= 6
    fc = FitConfig(steps=40, fit_geometry=False, tune_detection=False, bev_range="init")
    features = dataclasses.replace(strict, thresholds=candidate_thresholds(
        strict.thresholds, fc.candidate_bands))
    tf = training_frames(frames, dets, strict, features, 4.4, 6, [str(i) for i in range(12)])
    # the pseudo-labels are paint: brighter than the road around them
    grey = cv2.cvtColor(frames[dets[0].index], cv2.COLOR_BGR2GRAY)
    lane = tf[0].lane.numpy()
    assert lane.sum() > 200 and grey[lane].mean() > grey[tf[0].care.numpy() & ~lane].mean() + 60
    fitted = fit(strict, tf, fc, progress=False).checkpoint
    assert fitted.thresholds.marking.low < 50.0
    assert sum(d.confident for d in detect(fitted, frames, sequence=True)) >= \
        sum(d.confident for d in dets)


# -- the Udacity dash-cam video (960x540) ------------------------------------------------

# hand-written labels of the two ego lines in every 10th frame (how they were made:
# docs/examples/solidWhiteRight-labels/README.md)
SWR_LABELS = REPO / "docs" / "examples" / "solidWhiteRight-labels"


def _swr_labels() -> dict[int, list[np.ndarray]]:
    from lanetorch.io.labels import read_culane_lines

    return {int(p.name.split(".")[0]): read_culane_lines(p)
            for p in sorted(SWR_LABELS.glob("*.lines.txt"))}


def _video_frames(path):
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f)
    cap.release()
    return frames


def _records(ckpt_path, frames, sequence=True):
    """lanes.jsonl-style records of the frames with a checkpoint (as `detect` makes them)."""
    from lanetorch.pipeline import LaneDetector

    det = LaneDetector(load(ckpt_path), quiet=True)
    out = []
    for f in frames:
        if not sequence:
            det.reset()
        out.append(det.process([f])[0].record)
    return out


def _lower_third_iou(rec, labels, h=540):
    """IoU of the lane area between the record's lanes and the labelled one, on the rows
    of the frame's lower third (0 when a lane is missing or does not reach them)."""
    if not rec["detected"]:
        return 0.0
    assert len(labels) == 2
    rows = np.arange(int(np.ceil(2 * h / 3)), h)
    pl, pr = (np.asarray(rec[s]["points"], float) for s in ("left", "right"))
    covered = (rows >= max(pl[:, 1].min(), pr[:, 1].min())) & \
        (rows <= min(pl[:, 1].max(), pr[:, 1].max()))
    xl = np.interp(rows, pl[::-1, 1], pl[::-1, 0])
    xr = np.interp(rows, pr[::-1, 1], pr[::-1, 0])
    gl, gr = (np.interp(rows, lab[::-1, 1], lab[::-1, 0]) for lab in labels)
    inter = np.clip(np.minimum(xr, gr) - np.maximum(xl, gl), 0, None) * covered
    union = (gr - gl) + np.where(covered, xr - xl, 0.0) - inter
    return float(inter.sum() / union.sum())


@pytest.fixture(scope="module")
def udacity(tmp_path_factory):
    video = shared_path("udacity", "p1_videos", "solidWhiteRight.mp4")
    tmp = tmp_path_factory.mktemp("udacity")
    out = tmp / "swr.json"
    assert main(["calibrate-road", str(video), "--out", str(out)]) == 0
    frames = _video_frames(video)
    # the labels beside their frames, for the fit with labels
    labels = tmp / "labels"
    labels.mkdir()
    for i in _swr_labels():
        cv2.imwrite(str(labels / f"{i:05d}.png"), frames[i])
        shutil.copy(SWR_LABELS / f"{i:05d}.lines.txt", labels)
    labelled = tmp / "swr_labels.json"
    assert main(["calibrate-road", "--labels", str(labels), "--format", "culane",
                 "--geometry-only", "--out", str(labelled)]) == 0
    return out, labelled, frames


def test_udacity_outputs_a_person_can_check(udacity):
    out, _, _ = udacity
    report = json.loads(out.with_suffix(".report.json").read_text())
    assert report["frames"]["carried_the_pose"] >= 50
    for key in ("horizon_row_px", "pitch_deg", "height_m"):
        assert key in report["uncertainty"]
    for pic in ("horizon", "birdseye"):
        img = cv2.imread(str(out.with_suffix(f".{pic}.png")))
        assert img is not None and img.shape[0] > 200


def test_udacity_ego_lane_in_90_percent_of_labelled_frames(udacity):
    out, _, frames = udacity
    records = _records(out, frames)
    labels = _swr_labels()
    assert len(labels) == 23
    ious = [_lower_third_iou(records[i], lines) for i, lines in labels.items()]
    assert np.mean(np.array(ious) >= 0.8) >= 0.9, np.round(ious, 2)
    assert sum(r["detected"] for r in records) >= 0.9 * len(records)


def test_udacity_offset_within_0_3_m_of_the_fit_with_labels(udacity):
    out, labelled, frames = udacity
    own, lab = _records(out, frames), _records(labelled, frames)
    both = [(a["offset_m"], b["offset_m"]) for a, b in zip(own, lab, strict=True)
            if a["offset_m"] is not None and b["offset_m"] is not None]
    assert len(both) >= 0.9 * len(frames)
    assert max(abs(a - b) for a, b in both) <= 0.3


# -- the shared KITTI road frames (1242x375, 48 separate frames) -------------------------

KITTI_HEIGHT_M = 1.65   # the published mounting height of the KITTI car's cameras


def _kitti_f(ckpt_path, labels):
    from lanetorch.evaluation import kitti_road
    from lanetorch.io.frames import read_image
    from lanetorch.io.labels import kitti_area_masks

    frames = [read_image(f.image_path) for f in labels]
    scores = []
    for f, rec in zip(labels, _records(ckpt_path, frames, sequence=False), strict=True):
        ego, valid = kitti_area_masks(f.area_mask)
        scores.append(kitti_road.score_frame(rec, ego, valid))
    s = kitti_road.summarise(scores)
    return s["image"]["f"], s["bev"]["f"]


@pytest.fixture(scope="module")
def kitti(tmp_path_factory):
    from lanetorch.io.labels import read_labels

    root = shared_path("kitti_road")
    tmp = tmp_path_factory.mktemp("kitti")
    own, labelled = tmp / "kitti.json", tmp / "kitti_labels.json"
    assert main(["calibrate-road", str(root / "training" / "image_2"), "--out", str(own)]) == 0
    # the fit with labels: the camera from the labelled ego lanes, the same start bands
    # (docs/calibrate-road.md also has the labels' fitted bands and `lanetorch fit`)
    assert main(["calibrate-road", "--labels", str(root), "--format", "kitti-road",
                 "--geometry-only", "--out", str(labelled)]) == 0
    reports = [json.loads(p.with_suffix(".report.json").read_text()) for p in (own, labelled)]
    return own, labelled, reports, read_labels(root, "kitti-road")


def test_kitti_horizon_within_5_px_of_the_fit_with_labels(kitti):
    _, _, (own, lab), _ = kitti
    assert abs(own["camera"]["horizon_row_px"] - lab["camera"]["horizon_row_px"]) <= 5.0


def test_kitti_height_within_10_percent_of_the_published_mounting(kitti):
    _, _, (own, _), _ = kitti
    assert own["camera"]["height_m"] == pytest.approx(KITTI_HEIGHT_M, rel=0.10)


def test_kitti_ego_lane_f_within_0_05_of_the_fit_with_labels(kitti):
    own, labelled, _, labels = kitti
    f_own, f_lab = _kitti_f(own, labels), _kitti_f(labelled, labels)
    for a, b in zip(f_own, f_lab, strict=True):     # image and bird's-eye F
        assert a >= b - 0.05, (f_own, f_lab)


def test_the_focal_length_reported_is_the_one_the_checkpoint_carries(tmp_path, capsys):
    # six TuSimple frames of separate clips: the broken lines of one frame give a period,
    # but with its focal length too few frames carry the pose and the prior is kept; the
    # printed line and the report said "from the broken-line period" beside the prior
    images = shared_path("tusimple_lanenet", "image")
    out = tmp_path / "tusimple.json"
    assert main(["calibrate-road", str(images), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    report = json.loads(out.with_suffix(".report.json").read_text())
    fx = json.loads(out.read_text())["camera"]["fx"]
    focal = report["focal_length"]
    assert abs(focal["fx_px"] - fx) < 0.01
    line = next(s for s in printed.splitlines() if s.strip().startswith("focal length"))
    assert f"{fx:.0f} px" in line
    if focal["source"] == "broken-line period":
        assert "from the broken-line period" in line
    else:
        assert "from the broken-line period" not in line
