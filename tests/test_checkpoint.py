"""Checkpoints round-trip, and every malformed field is rejected by name."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lanetorch.checkpoint import CheckpointError, from_json, load, load_preset, preset_names
from lanetorch.geometry import camera as cam


def test_presets_load_and_round_trip(tmp_path):
    assert {"highway", "gem"} <= set(preset_names())
    for name in ("highway", "gem"):
        ckpt = load_preset(name)
        path = tmp_path / f"{name}.json"
        ckpt.save(path)
        again = load(path)
        np.testing.assert_allclose(again.image_to_bev, ckpt.image_to_bev)
        assert again.thresholds == ckpt.thresholds and again.line_fit == ckpt.line_fit


@pytest.mark.parametrize("field,value,message", [
    ("format", "other/2", "format"),
    ("image_size", [640], "image_size"),
    ("bev_size", [0, 10], "bev_size"),
    ("src_points", [[0, 0]] * 3, "src_points"),
    ("src_points", [[float("nan"), 0]] * 4, "src_points"),
    ("image_to_bev", [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "does not map"),
    ("metres_per_pixel", [0.05, -1], "metres_per_pixel"),
    ("thresholds", {"gradient": {"low": 120, "high": 100}}, "thresholds.gradient"),
    ("thresholds", {"gradient_mode": "laplace"}, "thresholds.gradient_mode"),
    ("thresholds", {"color": {"low": "a"}}, "thresholds.color.low"),
    ("thresholds", {"bogus": 1}, "unknown keys"),
    ("line_fit", {"n_windows": 9.5}, "line_fit.n_windows"),
    ("denoise", {"kind": "bilateral"}, "denoise.kind"),
    ("roi", [[0, 0]], "roi"),
])
def test_malformed_field_is_named(field, value, message):
    data = load_preset("gem").to_json()
    data[field] = value
    with pytest.raises(CheckpointError, match=message):
        from_json(data, "bad.json")


def test_missing_field_and_bad_json_name_the_file(tmp_path):
    data = load_preset("gem").to_json()
    del data["bev_size"]
    with pytest.raises(CheckpointError, match="bev_size.*missing"):
        from_json(data, "x.json")
    bad = tmp_path / "broken.json"
    bad.write_text('{"format": ')
    with pytest.raises(CheckpointError, match="broken.json: not valid JSON"):
        load(bad)
    nan = tmp_path / "nan.json"
    text = json.dumps(load_preset("gem").to_json()).replace('"sigma": 1.0', '"sigma": NaN')
    nan.write_text(text)
    with pytest.raises(CheckpointError, match="denoise.sigma"):
        load(nan)


def test_camera_homography_is_metric():
    """Ground points map to the bird's-eye pixels the convention promises."""
    H = cam.image_to_bev_from_pose(721.5, 721.5, 609.6, 172.9, 0.02, 0.01, 0.005, 1.65,
                                   (400, 680), (0.035, 0.05), 6.0)
    import torch
    K = cam.intrinsics(*[torch.tensor(v, dtype=torch.float64)
                         for v in (721.5, 721.5, 609.6, 172.9)])
    R = cam.rotation_level_to_camera(*[torch.tensor(v, dtype=torch.float64)
                                       for v in (0.02, 0.01, 0.005)])
    ground = torch.tensor([[1.8, 20.0], [-1.7, 10.0], [0.0, 6.0]], dtype=torch.float64)
    p_cam = (R @ torch.stack([ground[:, 0], torch.full((3,), 1.65, dtype=torch.float64),
                              ground[:, 1]])).T
    pix = (K @ p_cam.T).T
    pix = pix[:, :2] / pix[:, 2:]
    bev = cam.apply_homography(H, pix)
    expected = torch.stack([ground[:, 0] / 0.035 + 200, 680 - (ground[:, 1] - 6.0) / 0.05], 1)
    assert torch.allclose(bev, expected, atol=1e-6)
    # a level camera puts the horizon at cy
    assert cam.horizon_row(721.5, 172.9, 0.0) == pytest.approx(172.9)


def test_every_checkpoint_field_declares_its_range():
    """A new field gets its range by one declaration (``metadata=bounds(...)``): this test
    names any numeric, string or band field that has none."""
    import dataclasses

    from lanetorch.checkpoint import (
        Band,
        Denoise,
        LineFitParams,
        Morphology,
        Thresholds,
        field_bounds,
    )

    missing = []
    for cls in (Thresholds, Morphology, LineFitParams, Denoise):
        for f in dataclasses.fields(cls):
            value = getattr(cls(), f.name)
            spec = field_bounds(f)
            if isinstance(value, bool):
                continue
            if isinstance(value, Band):
                ok = "range" in spec
            elif isinstance(value, str):
                ok = "choices" in spec
            else:
                ok = "min" in spec or "choices" in spec
            if not ok:
                missing.append(f"{cls.__name__}.{f.name}")
    assert missing == []


@pytest.mark.parametrize("block,key,value", [
    ("line_fit", "n_windows", 0), ("line_fit", "base_peak_share", 0.0),
    ("thresholds", "temperature", 0.0), ("denoise", "kernel_size", 6),
    ("morphology", "open_kernel_px", -1), ("line_fit", "lane_width_m", [3.0, 3.0]),
])
def test_bounds_are_checked_generically(block, key, value):
    data = load_preset("gem").to_json()
    data[block][key] = value
    with pytest.raises(CheckpointError, match=f"{block}.{key}"):
        from_json(data, "bad.json")


def test_a_key_left_out_of_a_block_takes_its_default_but_a_block_is_required():
    data = load_preset("gem").to_json()
    del data["line_fit"]["couple_windows"]  # written before the field existed
    assert from_json(data, "old.json").line_fit.couple_windows is False
    del data["morphology"]
    assert from_json(data, "old.json").morphology.open_kernel_px == 0
    del data["thresholds"]
    with pytest.raises(CheckpointError, match="thresholds.*missing"):
        from_json(data, "old.json")
