"""The synthetic scene generator: labels agree with the pixels and the geometry, frames are
deterministic, every condition renders, and the gem scenario looks like the simulator."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from conftest import shared_path

from lanetorch.cli import main as cli_main
from synthetic_data import CONDITIONS, SCENARIOS, read_dataset, render_sequence, write_dataset
from synthetic_data.conditions import parse_conditions

LABEL_KEYS = {"frame", "stamp_ns", "image", "mask", "scenario", "seed", "image_size", "camera",
              "bev_size", "metres_per_pixel", "z_near_m", "image_to_bev", "src_points",
              "dst_points", "lanes", "lane_width_m", "ego_offset_m", "heading_rad",
              "curvature_radius_m", "conditions", "params"}

# (scenario, seed, params): straight, left and right curves at the sharpest radius, random
CASES = [("highway", 0, {"radius_m": 0.0}), ("highway", 1, {"radius_m": -100.0}),
         ("highway", 7, {"radius_m": 100.0, "left_lanes": 0, "right_lanes": 0}),
         ("highway", 2, None), ("gem", 0, None), ("gem", 1, {"radius_m": 100.0})]


def _frames(scenario, seed, params, n=3, conditions=None):
    return list(render_sequence(scenario, n_frames=n, seed=seed, conditions=conditions,
                                params=params))


def _to_metres(label, pts_px):
    """Image pixels -> road metres through the label's own image_to_bev."""
    H = np.asarray(label["image_to_bev"])
    p = np.c_[pts_px, np.ones(len(pts_px))] @ H.T
    uv = p[:, :2] / p[:, 2:3]
    w, h = label["bev_size"]
    mx, my = label["metres_per_pixel"]
    return (uv[:, 0] - w / 2) * mx, label["z_near_m"] + (h - uv[:, 1]) * my


def _distance_to_fitted_curve(fit_pts, pts):
    """Distance of ``pts`` (N, 2) to the best straight line or circle through ``fit_pts``."""
    x, z = fit_pts[:, 0], fit_pts[:, 1]
    line = np.polyfit(z, x, 1)
    line_res = np.abs(np.polyval(line, z) - x).max()
    A = np.c_[x, z, np.ones_like(x)]
    (D, E, F), *_ = np.linalg.lstsq(A, -(x ** 2 + z ** 2), rcond=None)
    centre = np.array([-D / 2, -E / 2])
    radius = np.sqrt(max(centre @ centre - F, 0.0))
    circle_res = np.abs(np.hypot(x - centre[0], z - centre[1]) - radius).max()
    if line_res <= circle_res or radius > 1e5:
        slope, icpt = line
        return np.abs(pts[:, 0] - slope * pts[:, 1] - icpt) / np.hypot(1.0, slope)
    return np.abs(np.hypot(pts[:, 0] - centre[0], pts[:, 1] - centre[1]) - radius)


def _ego(label, role):
    return next(lane for lane in label["lanes"] if lane["role"] == role)


@pytest.fixture(scope="module")
def frames_by_case():
    return {case[:2]: _frames(*case) for case in CASES}


@pytest.mark.parametrize("case", CASES, ids=[f"{c[0]}-{c[1]}" for c in CASES])
def test_polylines_lie_on_the_rendered_markings(frames_by_case, case):
    for frame in frames_by_case[case[:2]]:
        assert LABEL_KEYS <= set(frame.label)
        lanes = frame.label["lanes"]
        total = 0
        for lane in lanes:
            pts = np.asarray(lane["points_px"]).reshape(-1, 2)
            if not len(pts):
                continue
            ix, iy = np.rint(pts[:, 0]).astype(int), np.rint(pts[:, 1]).astype(int)
            lit = frame.mask[iy, ix] == lane["id"]
            assert lit.mean() >= 0.97, (lane["role"], pts[~lit][:5])
            total += len(pts)
        # the ego lane's lines are labelled (solid lines get many points)
        for role in ("ego_left", "ego_right"):
            lane = _ego(frame.label, role)
            assert len(lane["points_px"]) >= (2 if lane["dashed"] else 12), role
        assert total >= 20
        # and the mask has no lane pixels that no label describes
        assert set(np.unique(frame.mask)) <= {0} | {lane["id"] for lane in lanes}


@pytest.mark.parametrize("case", CASES, ids=[f"{c[0]}-{c[1]}" for c in CASES])
def test_ego_lanes_project_to_parallel_lines_of_the_labelled_width(frames_by_case, case):
    checked = 0
    for frame in frames_by_case[case[:2]]:
        label = frame.label
        xl, zl = _to_metres(label, np.asarray(_ego(label, "ego_left")["points_px"]))
        xr, zr = _to_metres(label, np.asarray(_ego(label, "ego_right")["points_px"]))
        if len(zl) < 4 or np.ptp(zl) < 4.0:
            continue         # a dashed line with too few visible points to fit a curve to
        # perpendicular distance of every right point to the line (or circle) through
        # the left points: concentric markings keep the labelled width everywhere
        near = (zr > zl.min() - 3) & (zr < zl.max() + 3)
        dist = _distance_to_fitted_curve(np.c_[xl, zl], np.c_[xr, zr][near])
        np.testing.assert_allclose(dist, label["lane_width_m"], atol=0.05)
        checked += len(dist)
    assert checked >= 2


@pytest.mark.parametrize("case", CASES, ids=[f"{c[0]}-{c[1]}" for c in CASES])
def test_bev_coefficients_agree_with_the_projected_points(frames_by_case, case):
    for frame in frames_by_case[case[:2]]:
        label = frame.label
        z_far = label["z_near_m"] + label["bev_size"][1] * label["metres_per_pixel"][1]
        checked = 0
        for lane in label["lanes"]:
            if len(lane["points_px"]) < 2:
                continue
            x, z = _to_metres(label, np.asarray(lane["points_px"]))
            keep = (z >= label["z_near_m"]) & (z <= z_far)
            pred = np.polyval(lane["bev_coeffs_m"], z[keep])
            np.testing.assert_allclose(x[keep], pred, atol=0.05)
            checked += keep.sum()
        assert checked >= 10
        # the ego lines straddle the camera at the labelled offset
        c_left = _ego(label, "ego_left")["bev_coeffs_m"][2]
        c_right = _ego(label, "ego_right")["bev_coeffs_m"][2]
        assert c_left < 0 < c_right


def test_labelled_geometry_follows_the_pose():
    straight = _frames("highway", 4, {"radius_m": 0.0, "heading_rad": 0.0, "offset_m": 0.3,
                                      "weave_m": 0.0}, n=1)[0].label
    assert straight["curvature_radius_m"] >= 1e4
    assert straight["ego_offset_m"] == pytest.approx(0.3)
    left = _ego(straight, "ego_left")["bev_coeffs_m"]
    right = _ego(straight, "ego_right")["bev_coeffs_m"]
    # vehicle 0.3 m right of centre: the lane centre is at X = -0.3, straight ahead
    assert (left[2] + right[2]) / 2 == pytest.approx(-0.3, abs=0.01)
    assert abs(left[0]) < 1e-5 and abs(left[1]) < 1e-4
    curved = _frames("highway", 4, {"radius_m": 150.0, "heading_rad": 0.0, "offset_m": 0.0,
                                    "weave_m": 0.0}, n=1)[0].label
    assert curved["curvature_radius_m"] == pytest.approx(150.0)
    a = _ego(curved, "ego_left")["bev_coeffs_m"][0]
    assert a == pytest.approx(1 / 300.0, rel=0.1)     # X ~ Z^2 / (2R), bending right


def test_same_seed_gives_the_same_bytes_and_other_seeds_differ():
    a = _frames("highway", 5, None, n=2, conditions={"shadow": 0.5, "snow": 1.0})
    b = _frames("highway", 5, None, n=2, conditions={"shadow": 0.5, "snow": 1.0})
    c = _frames("highway", 6, None, n=1, conditions={"shadow": 0.5, "snow": 1.0})
    for fa, fb in zip(a, b, strict=True):
        assert fa.rgb.tobytes() == fb.rgb.tobytes()
        assert fa.mask.tobytes() == fb.mask.tobytes()
        assert json.dumps(fa.label) == json.dumps(fb.label)
    assert a[0].rgb.tobytes() != c[0].rgb.tobytes()
    # consecutive frames move along the road at the drive's speed and the camera's rate
    ds = a[1].label["s_m"] - a[0].label["s_m"]
    speed = a[0].label["params"]["drive"]["speed_mps"]
    assert ds == pytest.approx(speed / SCENARIOS["highway"].rate_hz)
    assert a[1].label["stamp_ns"] - a[0].label["stamp_ns"] == 100_000_000


@pytest.mark.parametrize("scenario", ["highway", "gem"])
def test_every_condition_renders_and_changes_the_image(scenario):
    clean = _frames(scenario, 3, None, n=1)[0]
    for name in CONDITIONS:
        frame = _frames(scenario, 3, None, n=1, conditions={name: 1.0})[0]
        assert frame.rgb.shape == clean.rgb.shape and frame.rgb.dtype == np.uint8
        changed = (np.abs(frame.rgb.astype(int) - clean.rgb.astype(int)).max(-1) > 12).mean()
        assert changed > 0.004, name
        assert frame.label["conditions"] == {name: 1.0}
        # a condition changes the look, never the road of the seed
        assert frame.label["params"] == clean.label["params"]
        assert frame.label["camera"] == clean.label["camera"]
        if name == "vehicles":
            # lanes behind a vehicle are neither in the mask nor in the labels
            assert (frame.mask > 0).sum() < (clean.mask > 0).sum()


@pytest.mark.parametrize("conditions", ["worn", "snow", "vehicles", "shadow,rain"])
def test_labels_follow_the_visible_paint_under_conditions(conditions):
    pts, lit = 0, 0
    for frame in _frames("highway", 8, {"radius_m": 250.0}, n=2, conditions=conditions):
        for lane in frame.label["lanes"]:
            p = np.asarray(lane["points_px"]).reshape(-1, 2)
            if len(p):
                ix, iy = np.rint(p[:, 0]).astype(int), np.rint(p[:, 1]).astype(int)
                lit += (frame.mask[iy, ix] == lane["id"]).sum()
                pts += len(p)
    assert pts >= 20 and lit / pts >= 0.97


def test_worn_paint_drops_out_of_mask_and_labels():
    clean = _frames("highway", 8, None, n=1)[0]
    worn = _frames("highway", 8, None, n=1, conditions="worn:1.0")[0]
    n_pts = [sum(len(lane["points_px"]) for lane in f.label["lanes"]) for f in (clean, worn)]
    assert (worn.mask > 0).sum() < 0.9 * (clean.mask > 0).sum()
    assert n_pts[1] < n_pts[0]


def test_condition_strength_scales_the_effect():
    clean = _frames("highway", 3, None, n=1)[0].rgb.astype(float)
    weak = _frames("highway", 3, None, n=1, conditions="dim:0.3")[0].rgb.astype(float)
    strong = _frames("highway", 3, None, n=1, conditions="dim:1.0")[0].rgb.astype(float)
    assert clean.mean() > weak.mean() > strong.mean()


def test_bad_conditions_are_named():
    with pytest.raises(ValueError, match="fog"):
        parse_conditions("snow,fog")
    with pytest.raises(ValueError, match="strength"):
        parse_conditions("snow:lots")
    assert parse_conditions("noise:0.5,shadow") == {"gaussian_noise": 0.5, "shadow": 1.0}


def _region_means(rgb):
    return {"sky": rgb[20:200, :].reshape(-1, 3).mean(0),
            "asphalt": rgb[440:465, 290:350].reshape(-1, 3).mean(0),
            "grass": rgb[255:300, 0:90].reshape(-1, 3).mean(0)}


def test_gem_frame_looks_like_the_simulator_palette():
    frame = _frames("gem", 0, None, n=1)[0]
    m = _region_means(frame.rgb.astype(float))
    np.testing.assert_allclose(m["sky"], [0, 229.5, 255], atol=3)
    np.testing.assert_allclose(m["asphalt"], np.full(3, 51 * 0.74), atol=4)
    assert m["grass"][1] > m["grass"][0] > m["grass"][2]
    # the simulator's sensor noise, sigma 0.007 on [0, 1]
    sky_g = frame.rgb[20:200, :, 1].astype(float)
    assert sky_g.std() == pytest.approx(0.007 * 255, abs=0.6)
    # yellow solid left, white dashed right, as the simulator's ego lane
    assert _ego(frame.label, "ego_left")["color"] == "yellow"
    right = _ego(frame.label, "ego_right")
    assert right["color"] == "white" and right["dashed"]


def test_gem_frame_matches_test_png_statistics():
    sim = cv2.imread(str(shared_path("mp1", "frames", "test.png")))[:, :, ::-1].astype(float)
    frame = _frames("gem", 0, None, n=1)[0]
    ours, theirs = _region_means(frame.rgb.astype(float)), _region_means(sim)
    for region in ("sky", "asphalt", "grass"):
        np.testing.assert_allclose(ours[region], theirs[region], atol=12, err_msg=region)
    # grass texture: contrasty next to the car, smooth far away, like the simulator's
    for r0, r1, c1 in ((250, 270, 100), (340, 370, 30)):
        sd_ours = frame.rgb[r0:r1, :c1, 1].astype(float).std()
        sd_sim = sim[r0:r1, :c1, 1].std()
        assert 0.5 * sd_sim < sd_ours < 2.0 * sd_sim, (r0, sd_ours, sd_sim)
    # the horizon sits on the same row (pitch ~ 0): sky above, ground below
    for img in (frame.rgb.astype(float), sim):
        assert img[236, :, 2].mean() > 200 and img[246, :, 2].mean() < 80


def test_write_and_read_dataset(tmp_path):
    out = write_dataset(tmp_path / "ds", "gem", 3, seed=2, conditions="shadow:0.5",
                        video=True, bag=True, progress=False)
    labels = read_dataset(out)
    assert [rec["frame"] for rec in labels] == [0, 1, 2]
    meta = json.loads((out / "dataset.json").read_text())
    assert meta["scenario"] == "gem" and meta["seed"] == 2 and meta["count"] == 3
    again = list(render_sequence("gem", n_frames=3, seed=2, conditions="shadow:0.5"))
    for rec, frame in zip(labels, again, strict=True):
        rgb = cv2.imread(rec["image_path"], cv2.IMREAD_COLOR)[:, :, ::-1]
        mask = cv2.imread(rec["mask_path"], cv2.IMREAD_UNCHANGED)
        assert np.array_equal(rgb, frame.rgb) and np.array_equal(mask, frame.mask)
        assert {k: v for k, v in rec.items() if not k.endswith("_path")} == frame.label
    cap = cv2.VideoCapture(str(out / "video.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 3
    cap.release()
    from lanetorch.io.rosbag import iter_bag_images
    bag = list(iter_bag_images(out / "camera.bag", "camera/image_raw"))
    stamps = [item.stamp_ns for item in bag]
    assert np.array_equal(bag[0].bgr, cv2.imread(labels[0]["image_path"], cv2.IMREAD_COLOR))
    assert len(stamps) == 3
    assert stamps[1] - stamps[0] == round(1e9 / 30)


def test_parallel_workers_write_the_same_bytes(tmp_path):
    one = write_dataset(tmp_path / "one", "gem", 8, seed=9, progress=False)
    two = write_dataset(tmp_path / "two", "gem", 8, seed=9, progress=False, workers=2)
    assert (one / "labels.jsonl").read_text() == (two / "labels.jsonl").read_text()
    for name in ("frames/000000.png", "frames/000007.png", "masks/000007.png"):
        assert (one / name).read_bytes() == (two / name).read_bytes()


def test_read_dataset_names_the_problem(tmp_path):
    from lanetorch.errors import InputError
    with pytest.raises(InputError, match="labels.jsonl"):
        read_dataset(tmp_path)
    (tmp_path / "labels.jsonl").write_text("{not json\n")
    with pytest.raises(InputError, match="line 1"):
        read_dataset(tmp_path)


def test_cli_synth(tmp_path, capsys):
    assert cli_main(["synth", "--scenario", "highway", "--frames", "2", "--seed", "1",
                     "--out", str(tmp_path / "h"), "--conditions", "snow,shadow:0.7",
                     "--no-progress"]) == 0
    labels = read_dataset(tmp_path / "h")
    assert len(labels) == 2 and labels[0]["conditions"] == {"shadow": 0.7, "snow": 1.0}
    assert cli_main(["synth", "--frames", "1", "--out", str(tmp_path / "x"),
                     "--conditions", "fog"]) == 2
    assert "fog" in capsys.readouterr().err
    (tmp_path / "file").write_text("not a folder")
    # an unusable --out is refused before rendering, as every command does (exit 2)
    assert cli_main(["synth", "--frames", "1", "--out", str(tmp_path / "file")]) == 2
    assert "file" in capsys.readouterr().err
