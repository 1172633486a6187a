"""`lanetorch fit` as a user runs it: checkpoint, report and loss curve come out, and the
checkpoint loads and detects."""

from __future__ import annotations

import json

import cv2
import pytest
from conftest import shared_path

from lanetorch.checkpoint import load
from lanetorch.cli import main


def _outputs(out):
    ckpt = load(out)
    report = json.loads(out.with_suffix(".report.json").read_text())
    curve = cv2.imread(str(out.with_suffix(".loss.png")))
    assert curve is not None and curve.shape[0] > 100
    return ckpt, report


def test_fit_render_writes_checkpoint_report_and_curve(tmp_path):
    out = tmp_path / "gem_fit.json"
    assert main(["fit", "--render", "gem", "--frames", "6", "--steps", "30", "--init",
                 "gem-handset", "--out", str(out)]) == 0
    ckpt, report = _outputs(out)
    assert ckpt.name == "gem_fit" and ckpt.image_size == (640, 480)
    assert len(report["loss"]["total"]) == 30 and report["seconds"] > 0
    assert set(report["before"]) == {"thresholds", "camera", "src_points"}
    assert report["after"]["camera"] == {k: v for k, v in ckpt.camera.items()}


def test_fit_on_real_culane_labels_adapts_the_start(tmp_path):
    data = shared_path("culane", "06030819_0755")
    out = tmp_path / "cu.json"
    assert main(["fit", "--data", str(data), "--format", "culane", "--frames", "6",
                 "--steps", "80", "--init", "highway-handset", "--out", str(out)]) == 0
    ckpt, report = _outputs(out)
    # the highway start (1242x375) was moved to CULane's 1640x590 frames
    assert ckpt.image_size == (1640, 590)
    assert len(report["frames"]) == 6
    # CULane's horizon sits far below the image centre: the camera looks up
    assert ckpt.camera["pitch"] < -0.05


@pytest.mark.parametrize("args,message", [
    (["--data", "/nonexistent", "--format", "culane"], "nonexistent"),
    (["--data", ".", "--format", "synthetic"], "labels.jsonl"),
])
def test_fit_bad_data_is_named(tmp_path, capsys, args, message):
    assert main(["fit", *args, "--init", "gem-handset", "--out", str(tmp_path / "x.json")]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "x.json").exists()


def test_fit_holds_a_given_focal_length(tmp_path, capsys):
    # TuSimple's six frames from the KITTI-camera start: the width-scaled 743 px is not
    # this camera's; a focal length the user knows is held, the pose fitted around it
    data = shared_path("tusimple_lanenet")
    outs = {}
    for fx in (None, 1400.0):
        out = tmp_path / f"tu_{fx}.json"
        assert main(["fit", "--data", str(data), "--format", "tusimple-masks", "--frames", "3",
                     "--steps", "60", "--init", "highway", "--geometry-only", "--out", str(out),
                     *(["--fx", str(fx)] if fx else [])]) == 0
        outs[fx] = load(out)
    assert outs[None].camera["fx"] == pytest.approx(721.5 * 1280 / 1242)
    given = outs[1400.0].camera
    assert given["fx"] == pytest.approx(1400.0) and given["fy"] == pytest.approx(1400.0)
    assert "focal length 1400 px (given)" in capsys.readouterr().out
    # the same road seen by a longer lens: the pose's horizon row is where the labels put
    # it, whatever the focal length (within a few rows)
    def horizon(c):
        import math
        return c["cy"] - c["fy"] * math.tan(c["pitch"])
    assert abs(horizon(given) - horizon(outs[None].camera)) < 6.0


def test_fit_bad_focal_length_is_one_line(tmp_path, capsys):
    out = tmp_path / "x.json"
    assert main(["fit", "--render", "gem", "--fx", "900", "--init", "gem-handset",
                 "--out", str(out)]) == 2
    assert "--fx is for --data" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:   # argparse: usage and one error line
        main(["fit", "--render", "gem", "--fx", "0", "--out", str(out)])
    assert exc.value.code == 2
    assert "--fx: expected a focal length in pixels" in capsys.readouterr().err
    assert not out.exists()
