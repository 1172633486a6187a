"""Road borders without paint (lanetorch.threshold.border): carried beside the lane
binary, taken by the head only where the paint makes no lane of a plausible width."""

from __future__ import annotations

import copy

import cv2
import numpy as np
import pytest
from conftest import shared_path

from lanetorch.backends.opencv import OpenCVBackend
from lanetorch.checkpoint import Band, load_preset
from lanetorch.lanes.tracker import LaneTracker
from lanetorch.output.annotate import BORDER_GREY, birdseye_picture
from lanetorch.pipeline import LaneDetector, TorchBackend
from lanetorch.threshold.border import BORDER, PAINT, LazyBorders, pack, split
from training.handset import real_road_head

BEV = (400, 482)
MPP = (0.03, 0.05)
HEIGHT_M = 1.65


def _lines(*lines_m: float) -> np.ndarray:
    """(Hb, Wb) 0/1: solid 12 cm stripes along the road at these lateral positions (m)."""
    img = np.zeros(BEV[::-1], np.uint8)
    for x_m in lines_m:
        x = int(round(BEV[0] / 2 + x_m / MPP[0]))
        cv2.line(img, (x, 0), (x, BEV[1] - 1), 1, 4)
    return img


def _x_bottom_m(coeffs: np.ndarray) -> float:
    return (np.polyval(coeffs, BEV[1]) - BEV[0] / 2) * MPP[0]


def _track(binary: np.ndarray):
    params = real_road_head(infer_width_m=3.3, lane_width_m=(2.2, 5.5))
    return LaneTracker(params, BEV, MPP, HEIGHT_M).update(binary)


def test_pack_and_split_keep_the_paint_apart():
    paint, border = _lines(-1.65), _lines(1.65)
    packed = pack(paint, border)
    assert set(np.unique(packed)) == {0, PAINT, BORDER}
    alone, both = split(packed)
    assert np.array_equal(alone, paint)
    assert np.array_equal(both, paint | border)
    assert split(paint)[1] is None           # nothing beside the paint: one search


def test_a_kerb_without_paint_bounds_the_lane_not_the_wall_beyond():
    # the lane line at -1.65 m, no line on the right; the foot of a wall beyond the
    # pavement at +3.3 m reads as a line (a 4.95 m lane, within the checks), the kerb at
    # +1.65 m only as a step (a border pixel)
    paint, kerb = _lines(-1.65, 3.3), _lines(1.65)
    wide = _track(paint)
    assert wide.status == "fitted" and abs(_x_bottom_m(wide.right) - 3.3) < 0.1
    res = _track(pack(paint, kerb))
    assert res.status == "fitted"
    assert abs(_x_bottom_m(res.left) + 1.65) < 0.1
    assert abs(_x_bottom_m(res.right) - 1.65) < 0.1


def test_borders_do_not_move_a_lane_of_a_plausible_width():
    # painted lines 3.3 m apart and a step 0.5 m inside the right one (a gutter's edge):
    # the paint's lane stands
    paint, step = _lines(-1.65, 1.65), _lines(1.15)
    res = _track(pack(paint, step))
    assert res.status == "fitted"
    assert abs(_x_bottom_m(res.right) - 1.65) < 0.1


def test_borders_give_lanes_where_the_paint_gives_none():
    # a worn line seen only near the car (too little to put the other lane at the lane
    # width from) and a kerb on the right: no lanes from the paint, the lane with borders
    paint = _lines(-1.65)
    paint[: int(0.6 * BEV[1])] = 0
    kerb = _lines(1.65)
    assert not _track(paint).detected
    res = _track(pack(paint, kerb))
    assert res.status == "fitted" and res.inferred is None
    assert abs(_x_bottom_m(res.left) + 1.65) < 0.1
    assert abs(_x_bottom_m(res.right) - 1.65) < 0.1


def test_a_lane_put_at_the_width_is_not_moved_onto_a_border():
    # one line and a step at the lane width beside it: the lane put at the width stands
    # (on KITTI a kerb step there is as often a gutter or a shadow as the border)
    paint, kerb = _lines(-1.65), _lines(1.65)
    assert _track(pack(paint, kerb)).inferred == "right"


def _lazy(paint: np.ndarray, border: np.ndarray) -> tuple[LazyBorders, list]:
    calls: list = []
    return LazyBorders(paint, lambda: calls.append(1) or border), calls


def test_borders_on_demand_are_computed_only_where_the_head_turns_to_them():
    params = real_road_head(infer_width_m=3.3, lane_width_m=(2.2, 5.5))
    # paint of a plausible width: the borders are never computed, the lanes are the paint's
    paint, step = _lines(-1.65, 1.65), _lines(1.15)
    lazy, calls = _lazy(paint, step)
    res = LaneTracker(params, BEV, MPP, HEIGHT_M).update(paint, lazy)
    assert res.status == "fitted" and calls == [] and not lazy.computed
    assert np.array_equal(lazy.packed(), paint)
    # the wall beyond the pavement: computed once, and the lanes are those of the packed
    # image with all borders
    paint, kerb = _lines(-1.65, 3.3), _lines(1.65)
    tracker = LaneTracker(params, BEV, MPP, HEIGHT_M)
    lazy, calls = _lazy(paint, kerb)
    res = tracker.update(paint, lazy)
    eager = _track(pack(paint, kerb))
    assert calls == [1] and np.array_equal(lazy.packed(), pack(paint, kerb))
    assert np.allclose(res.right, eager.right) and np.allclose(res.left, eager.left)
    # the next frame's look-ahead rests on the border it came from: asked for again
    lazy, calls = _lazy(paint, kerb)
    nxt = tracker.update(paint, lazy)
    assert calls == [1] and nxt.fit.method == "lookahead"
    assert abs(_x_bottom_m(nxt.right) - 1.65) < 0.1


@pytest.mark.parametrize("backend,step", [("opencv", 3), ("torch", 8)])
def test_the_detector_computes_borders_on_demand_with_the_same_lanes(backend, step):
    """``LaneDetector`` (what ``lanetorch detect`` runs) computes the road borders only for
    the frames that need them; on real KITTI frames its lanes are those of the bird's-eye
    images carrying all the borders."""
    ckpt = load_preset("kitti")
    assert ckpt.thresholds.border.enabled
    folder = shared_path("kitti_road", "training", "image_2")
    frames = [cv2.imread(str(folder / f"um_{i:06d}.png")) for i in range(0, 48, step)]
    frames = [f for f in frames if f.shape[:2] == (375, 1242)]
    det = LaneDetector(ckpt, backend=backend, quiet=True)
    calls = []
    compute = det.backend.border_bev
    det.backend.border_bev = lambda f: calls.append(1) or compute(f)
    lazy = det.process(frames)
    tracker = LaneTracker(ckpt.line_fit, ckpt.bev_size, ckpt.metres_per_pixel,
                          ckpt.camera["height_m"], ckpt.camera["z_near_m"])
    packed = det.backend.binary_bev(frames)
    eager = [tracker.update(b) for b in packed]
    assert 0 < len(calls) < len(frames)
    for r, e, b in zip(lazy, eager, packed, strict=True):
        assert r.track.status == e.status and r.track.fit.method == e.fit.method
        if e.detected:
            assert np.allclose(r.track.left, e.left) and np.allclose(r.track.right, e.right)
        # the bird's-eye picture carries the borders where they were looked at
        assert np.array_equal(r.binary_bev & PAINT, b & PAINT)
        assert not (r.binary_bev & BORDER).any() or np.array_equal(r.binary_bev, b)
    assert sum(bool((r.binary_bev & BORDER).any()) for r in lazy) == len(calls)


def test_the_birdseye_picture_shows_border_pixels_grey():
    # a kerb the lane rests on and a verge's edge far left that no window takes
    paint, border = _lines(-1.65), _lines(1.65, -5.0)
    res = _track(pack(paint, border))
    pic = birdseye_picture(pack(paint, border), res)
    x_verge = int(round(BEV[0] / 2 - 5.0 / MPP[0]))
    assert np.all(pic[BEV[1] // 3, x_verge] == BORDER_GREY)
    plain = birdseye_picture(paint, _track(paint))
    assert np.all(plain[BEV[1] // 3, x_verge] == 0)


def _border_variant(preset: str, low: float = 15.0):
    ckpt = copy.deepcopy(load_preset(preset))
    ckpt.thresholds.border = Band(low, 255.0, True)
    return ckpt


@pytest.mark.parametrize("preset", ["highway", "kitti"])
def test_backends_give_the_same_border_pixels(preset):
    ckpt = _border_variant(preset)
    w, h = ckpt.image_size
    img = cv2.imread(str(shared_path("kitti_road", "training", "image_2", "um_000011.png")))
    frames = [cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)]
    a = TorchBackend(ckpt).binary_bev(frames)
    b = OpenCVBackend(ckpt).binary_bev(frames)
    assert set(np.unique(b)) <= {0, 1, 2, 3}
    assert (b & BORDER).mean() > 0.005            # the kerbs and verges are there
    assert ((a & BORDER) == (b & BORDER)).mean() >= 0.999
    assert ((a & PAINT) == (b & PAINT)).mean() >= 0.999
    # the lane binary is the checkpoint's without borders
    off = copy.deepcopy(ckpt)
    off.thresholds.border.enabled = False
    plain = OpenCVBackend(off).binary_bev(frames)
    assert set(np.unique(plain)) <= {0, 1}
    assert np.array_equal(b & PAINT, plain)


# KITTI road frames whose ego lane ends at a kerb or the asphalt's edge without a line on
# one side (the hedge, the pavement or the verge beyond reads as the line)
UNPAINTED = ("um_000008", "um_000011", "um_000041", "um_000042")


def _area_f(tmp_path, ckpt, name: str) -> tuple[float, list[float]]:
    import csv
    import json

    from lanetorch.cli import main

    root = shared_path("kitti_road")
    images = tmp_path / "images"
    images.mkdir(exist_ok=True)
    for stem in UNPAINTED:
        link = images / f"{stem}.png"
        if not link.exists():
            link.symlink_to(root / "training" / "image_2" / f"{stem}.png")
    path = tmp_path / f"{name}.json"
    ckpt.save(path)
    out = tmp_path / name
    assert main(["detect", "--checkpoint", str(path), "--out", str(out), str(images)]) == 0
    assert main(["eval", "--pred", str(out / "lanes.jsonl"), "--labels", str(root),
                 "--format", "kitti-road", "--only-predicted", "--out",
                 str(out / "eval")]) == 0
    s = json.loads((out / "eval" / "eval_summary.json").read_text())
    with open(out / "eval" / "eval_frames.csv") as f:
        frames = [float(r["area_f_image"] or 0.0) for r in csv.DictReader(f)]
    return s["kitti_road"]["image"]["f"], frames


def test_kitti_lanes_bounded_by_a_kerb_without_paint(tmp_path):
    """The shipped ``kitti`` preset with and without its road borders on four KITTI
    frames without a line on one side: with them the ego-lane area ends at the kerb
    (F 0.80 today, every frame >= 0.62; 0.65 without. When ``kitti`` was fitted from an
    older ``highway``, whose search did not weigh a pair's width against its rank out
    from the centre, ``line_fit.pair_rank_cost_m``: 0.81 and 0.54, one frame with no
    lanes)."""
    ckpt = load_preset("kitti")
    assert ckpt.thresholds.border.enabled
    plain = copy.deepcopy(ckpt)
    plain.thresholds.border.enabled = False
    f_border, frames = _area_f(tmp_path, ckpt, "border")
    f_plain, _ = _area_f(tmp_path, plain, "plain")
    assert f_border >= 0.75 and f_border >= f_plain + 0.1, (f_border, f_plain, frames)
    assert min(frames) >= 0.6, frames
