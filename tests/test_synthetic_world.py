"""The varied world of the highway scenario: kerbs are labelled lane borders on their
rendered step, tram rails and seams are not lanes, layouts and camera responses vary over
seeds within their ranges, the camera pose of each sequence is in its labels, frames are
deterministic, and the plain world (``world="plain"``) and the gem scenario look exactly
as they did before the varied world existed."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from lanetorch.checkpoint import from_camera
from synthetic_data import SCENARIOS, render_sequence, write_dataset
from synthetic_data.sequence import Scene
from synthetic_data.world import draw_layout, draw_world

REFERENCE = Path(__file__).parent / "data" / "synthetic_plain_reference.npz"
WC = SCENARIOS["highway"].varied


def _lane(label, role):
    return next(ln for ln in label["lanes"] if ln["role"] == role)


def test_highway_is_varied_by_default_and_plain_on_request():
    assert SCENARIOS["highway"].world == "varied" and SCENARIOS["gem"].world == "plain"
    assert Scene("highway", 0).world is not None
    assert Scene("highway", 0, world="plain").world is None
    with pytest.raises(ValueError, match="world"):
        Scene("highway", 0, world="fancy")
    with pytest.raises(ValueError, match="varied world"):
        Scene("highway", 0, params={"road_kind": "urban"}, world="plain")


def test_plain_world_and_gem_render_as_before():
    """Frames of the plain world and of gem against a reference made with the generator
    as it was before the varied world (commit 2371f4c): pixels (downsampled 6x), mask
    pixel counts per id, labels (which gained only ``kind``)."""
    ref = np.load(REFERENCE)
    cases = json.loads(ref["cases_json"].tobytes())
    labels = json.loads(ref["labels_json"].tobytes())
    for key, (scenario, seed, cond, idx) in cases.items():
        world = "plain" if scenario == "highway" else None
        fr = list(render_sequence(scenario, n_frames=idx + 1, seed=seed, conditions=cond,
                                  world=world))[-1]
        h, w = fr.rgb.shape[:2]
        small = cv2.resize(fr.rgb, (w // 6, h // 6), interpolation=cv2.INTER_AREA)
        diff = np.abs(small.astype(int) - ref[key + "_rgb"].astype(int))
        assert diff.mean() < 0.25 and diff.max() <= 3, (key, diff.mean(), diff.max())
        counts = np.bincount(fr.mask.ravel(), minlength=16)
        np.testing.assert_allclose(counts[1:], ref[key + "_mask_counts"][1:], rtol=0.002,
                                   atol=3, err_msg=key)
        want = labels[key]
        for lane in want["lanes"]:
            lane["kind"] = "paint"
        got = fr.label
        assert set(got) == set(want), key
        for a, b in zip(got["lanes"], want["lanes"], strict=True):
            assert {k: v for k, v in a.items() if k not in ("points_px", "bev_coeffs_m")} \
                == {k: v for k, v in b.items() if k not in ("points_px", "bev_coeffs_m")}
            assert len(a["points_px"]) == len(b["points_px"]), (key, a["id"])
            if a["points_px"]:
                np.testing.assert_allclose(a["points_px"], b["points_px"], atol=0.02)
            np.testing.assert_allclose(a["bev_coeffs_m"], b["bev_coeffs_m"], rtol=1e-6,
                                       atol=1e-9)
        np.testing.assert_allclose(got["image_to_bev"], want["image_to_bev"], rtol=1e-9)
        assert got["camera"] == want["camera"]


@pytest.fixture(scope="module")
def kerb_frames():
    """Urban drives whose ego lane ends at a kerb on the right, straight and curved."""
    out = []
    for seed, radius in ((3, 0.0), (4, 150.0), (5, -150.0)):
        out += list(render_sequence("highway", n_frames=2, seed=seed, params={
            "road_kind": "urban", "right_border": "kerb", "radius_m": radius,
            "tram": "none"}))
    return out


def test_kerb_border_is_a_labelled_lane_on_the_rendered_step(kerb_frames):
    checked = 0
    for fr in kerb_frames:
        right = _lane(fr.label, "ego_right")
        assert right["kind"] == "kerb" and right["color"] is None and not right["dashed"]
        assert 0.10 <= right["height_m"] <= 0.15
        assert {ln["kind"] for ln in fr.label["lanes"]} <= {"paint", "kerb"}
        pts = np.asarray(right["points_px"]).reshape(-1, 2)
        assert len(pts) >= 12
        # the kerb's face and base line are its mask pixels
        assert (fr.mask == right["id"]).sum() > 300
        ix, iy = np.rint(pts[:, 0]).astype(int), np.rint(pts[:, 1]).astype(int)
        assert (fr.mask[iy, ix] == right["id"]).mean() >= 0.97
        # each point is where the road ends: road just left of it, the step just right
        road = fr.road_area
        left_ok = road[iy, np.clip(ix - 3, 0, None)]
        right_ok = ~road[iy, np.clip(ix + 3, None, road.shape[1] - 1)]
        assert left_ok.mean() >= 0.9 and right_ok.mean() >= 0.9
        # and the step is there in the picture: beyond the base line the colour changes
        grey = cv2.cvtColor(fr.rgb, cv2.COLOR_RGB2GRAY).astype(float)
        near = pts[:, 1] > 250
        if near.sum() >= 3:
            inside = grey[iy[near], ix[near] - 6]
            beyond = grey[iy[near], ix[near] + 6]
            assert np.abs(beyond - inside).mean() > 4.0
        # the ego lane's area ends at the kerb's base line, as KITTI's ego-lane labels do
        ego = fr.ego_area
        assert ego.sum() > 5000
        cols = np.nonzero(ego[int(iy.max())])[0]
        assert abs(cols.max() - ix[np.argmax(iy)]) <= 2
        checked += len(pts)
    assert checked > 100


def test_kerb_labels_follow_its_base_line_in_metres(kerb_frames):
    for fr in kerb_frames:
        label = fr.label
        right = _lane(label, "ego_right")
        left = _lane(label, "ego_left")
        assert right["offset_m"] - left["offset_m"] == pytest.approx(label["lane_width_m"])
        H = np.asarray(label["image_to_bev"])
        pts = np.asarray(right["points_px"])
        p = np.c_[pts, np.ones(len(pts))] @ H.T
        uv = p[:, :2] / p[:, 2:3]
        mx, my = label["metres_per_pixel"]
        x = (uv[:, 0] - label["bev_size"][0] / 2) * mx
        z = label["z_near_m"] + (label["bev_size"][1] - uv[:, 1]) * my
        keep = (z >= label["z_near_m"]) & (z <= 37.0)
        np.testing.assert_allclose(x[keep], np.polyval(right["bev_coeffs_m"], z[keep]),
                                   atol=0.05)


def test_tram_rails_and_seams_are_background():
    fr = next(iter(render_sequence("highway", n_frames=1, seed=6, params={
        "road_kind": "urban", "tram": "right", "right_border": "line", "radius_m": 0.0,
        "heading_rad": 0.0})))
    lay = fr.label["params"]["layout"]
    assert len(lay["rails_m"]) == 4 and len(lay["tracks_m"]) == 2
    gauge = np.diff(sorted(lay["rails_m"]))[[0, 2]]
    np.testing.assert_allclose(gauge, WC.rail_gauge_m + 0.07)     # head centre to centre
    ids = {ln["id"] for ln in fr.label["lanes"]}
    assert set(np.unique(fr.mask)) <= ids | {0}
    # pixels on the rails near the camera carry no lane id
    lab = fr.label
    Hinv = np.linalg.inv(np.asarray(lab["image_to_bev"]))
    mx, my = lab["metres_per_pixel"]
    for rail in lay["rails_m"]:
        x = rail - lab["ego_offset_m"]
        bev = np.array([x / mx + lab["bev_size"][0] / 2, lab["bev_size"][1] - (12.0 - 7.0) / my,
                        1.0])
        q = Hinv @ bev
        u, v = int(round(q[0] / q[2])), int(round(q[1] / q[2]))
        if 0 <= u < 1242 and 0 <= v < 375:
            assert fr.mask[v, u] == 0


def test_layouts_mix_motorways_and_urban_roads_with_the_configured_widths():
    kinds, borders, trams = [], set(), 0
    for seed in range(60):
        lay = draw_layout(SCENARIOS["highway"], np.random.default_rng([seed, 23]), {})
        kinds.append(lay.kind)
        ego = lay.lane_width_m
        lo, hi = WC.motorway_lane_width_m if lay.kind == "motorway" else WC.urban_lane_width_m
        assert lo <= ego <= hi
        roles = [b.role for b in lay.boundaries]
        assert roles.count("ego_left") == 1 and roles.count("ego_right") == 1
        right = next(b for b in lay.boundaries if b.role == "ego_right")
        borders.add(type(right).__name__)
        trams += bool(lay.tracks_m)
        for m in lay.markings:
            assert 0.10 <= m.width_m <= 0.30
            if m.dashed:
                assert (m.dash_m, m.gap_m) in ((6.0, 12.0), (3.0, 9.0)) or (
                    m.dash_m == 3.0 and 3.0 <= m.gap_m <= 6.0)
    for kind in ("motorway", "urban", "arterial"):
        assert kinds.count(kind) >= 4, kinds
    assert borders == {"Kerb", "Marking"}       # ego lanes end at kerbs and at lines
    assert 5 <= trams <= 40


def test_camera_pose_and_response_vary_within_their_ranges():
    scn = SCENARIOS["highway"]
    pitch, roll, height, gains, wb, codecs, blur = [], [], [], [], [], [], []
    for seed in range(40):
        rng = np.random.default_rng([seed, 23])
        lay = draw_layout(scn, rng, {})
        w = draw_world(scn, lay, rng, 20.0, seed)
        pitch.append(w.pitch_offset_rad)
        roll.append(w.roll_offset_rad)
        height.append(w.height_m - scn.camera.height_m)
        p = w.photometric
        gains.append(p.gain)
        wb.append(p.white_balance)
        codecs.append(p.codec)
        blur.append(p.blur_sigma_px)
        assert WC.exposure_gain[0] <= p.gain <= WC.exposure_gain[1]
        assert WC.gamma[0] <= p.gamma <= WC.gamma[1]
        assert all(0.84 <= g <= 1.16 for g in p.white_balance)
        if p.codec != "none":
            q = WC.jpeg_quality if p.codec == "jpeg" else WC.video_quality
            assert q[0] <= p.quality <= q[1]
    assert max(np.abs(pitch)) <= WC.pitch_offset_rad and np.std(pitch) > 0.004
    assert max(np.abs(roll)) <= WC.roll_offset_rad and np.std(roll) > 0.002
    assert max(np.abs(height)) <= WC.height_offset_m and np.std(height) > 0.02
    assert np.ptp(gains) > 0.5 and np.ptp(np.asarray(wb)[:, 0]) > 0.15
    assert {"none", "jpeg", "video"} <= set(codecs)
    assert np.ptp(blur) > 0.4


def test_frames_differ_in_brightness_colour_and_sharpness_across_seeds():
    medians, sat, sharp = [], [], []
    for seed in range(10):
        fr = next(iter(render_sequence("highway", n_frames=1, seed=200 + seed)))
        road = fr.road_area
        grey = cv2.cvtColor(fr.rgb, cv2.COLOR_RGB2GRAY)
        hls = cv2.cvtColor(fr.rgb, cv2.COLOR_RGB2HLS)
        medians.append(np.median(grey[road]))
        sat.append(np.median(hls[..., 2][road]))
        sharp.append(np.abs(cv2.Laplacian(grey, cv2.CV_32F))[road].mean())
    assert np.ptp(medians) > 40        # exposure and asphalt from dark to light grey
    assert np.ptp(sat) > 8             # white balance and tints
    assert max(sharp) > 1.8 * min(sharp)   # blur, compression and texture


def test_labels_record_the_sequence_camera_exactly():
    frames = list(render_sequence("highway", n_frames=2, seed=11))
    world = frames[0].label["params"]["world"]
    for fr in frames:
        cam = fr.label["camera"]
        assert cam["height_m"] == pytest.approx(world["height_m"])
        assert cam["height_m"] != SCENARIOS["highway"].camera.height_m
        # the homography in the label is the one its camera block gives
        b = SCENARIOS["highway"].bev
        ck = from_camera("x", (1242, 375), b.bev_size, b.metres_per_pixel, b.z_near_m, cam)
        np.testing.assert_allclose(fr.label["image_to_bev"], ck.image_to_bev, rtol=1e-9)
    # pitch = nominal + the sequence's offset + the per-frame jitter (a few mrad)
    offsets = [fr.label["camera"]["pitch"] - world["pitch_offset_rad"] for fr in frames]
    assert max(abs(o) for o in offsets) < 0.012


def test_varied_frames_are_deterministic_across_processes(tmp_path):
    one = write_dataset(tmp_path / "one", "highway", 8, seed=21, progress=False)
    two = write_dataset(tmp_path / "two", "highway", 8, seed=21, progress=False, workers=2)
    assert (one / "labels.jsonl").read_text() == (two / "labels.jsonl").read_text()
    for name in ("frames/000000.png", "frames/000007.png", "masks/000007.png"):
        assert (one / name).read_bytes() == (two / name).read_bytes()
    meta = json.loads((one / "dataset.json").read_text())
    assert meta["generator"]["world"] == "varied" and meta["generator_version"] == 2


def test_synth_command_renders_the_world_asked_for(tmp_path, capsys):
    from lanetorch.cli import main

    assert main(["synth", "--frames", "1", "--seed", "3", "--world", "plain", "--no-progress",
                 "--out", str(tmp_path / "plain")]) == 0
    assert main(["synth", "--frames", "1", "--seed", "3", "--no-progress",
                 "--out", str(tmp_path / "varied")]) == 0
    plain = cv2.imread(str(tmp_path / "plain" / "frames" / "000000.png"))
    varied = cv2.imread(str(tmp_path / "varied" / "frames" / "000000.png"))
    expected = next(iter(render_sequence("highway", n_frames=1, seed=3, world="plain")))
    assert np.array_equal(plain[..., ::-1], expected.rgb)      # the plain world's frame
    assert not np.array_equal(plain, varied)                   # not the default world's
    assert main(["synth", "--scenario", "gem", "--world", "varied", "--frames", "1",
                 "--out", str(tmp_path / "gem")]) == 2
    assert "only the plain world" in capsys.readouterr().err
