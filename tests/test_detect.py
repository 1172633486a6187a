"""`lanetorch detect` end to end, as a user runs it."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from conftest import shared_path

from lanetorch.cli import main


def test_detect_gem_test_png_finds_both_lanes(tmp_path):
    png = shared_path("mp1", "frames", "test.png")
    assert main(["detect", str(png), "--preset", "gem", "--out", str(tmp_path)]) == 0
    rec = json.loads((tmp_path / "lanes.jsonl").read_text().splitlines()[0])
    assert rec["detected"] and rec["left"] and rec["right"]
    assert rec["source"] == str(png) and rec["stamp_ns"] is None
    left = np.array(rec["left"]["points"])
    right = np.array(rec["right"]["points"])
    # points: one per 10 image rows from the bottom row up
    assert left[0, 1] == 479 and np.all(np.diff(left[:, 1]) == -10)
    img = cv2.imread(str(png))
    hls = cv2.cvtColor(img, cv2.COLOR_BGR2HLS)
    # the left lane runs along the yellow line, the right along the white dashes
    for x, y in left[(left[:, 1] > 300) & (left[:, 1] < 440)]:
        row = hls[int(y), max(int(x) - 6, 0):int(x) + 7]
        assert ((row[:, 0] > 20) & (row[:, 0] < 40) & (row[:, 2] > 100)).any(), (x, y)
    y = 380
    xr = np.interp(y, right[::-1, 1], right[::-1, 0])
    assert abs(xr - 505) < 15  # the white dash crosses row 380 near x = 505
    # the annotated picture: the lane area is filled green between the two lines
    ann = cv2.imread(str(tmp_path / "annotated" / "test.png"))
    xl = np.interp(y, left[::-1, 1], left[::-1, 0])
    mid = ann[y, int((xl + xr) / 2)].astype(int)
    orig = img[y, int((xl + xr) / 2)].astype(int)
    assert mid[1] - orig[1] > 20 and mid[1] > mid[0] and mid[1] > mid[2]
    outside = ann[y, int(xl) - 30]
    assert np.array_equal(outside, img[y, int(xl) - 30])
    assert (tmp_path / "birdseye" / "test.png").is_file()


def test_detect_video_writes_videos_and_records(tmp_path):
    png = shared_path("mp1", "frames", "test.png")
    img = cv2.imread(str(png))
    video = tmp_path / "in.mp4"
    vw = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 10, (640, 480))
    for shift in range(12):
        vw.write(np.roll(img, shift, axis=1))
    vw.release()
    out = tmp_path / "out"
    assert main(["detect", str(video), "--preset", "gem", "--out", str(out)]) == 0
    lines = (out / "lanes.jsonl").read_text().splitlines()
    assert len(lines) == 12
    recs = [json.loads(x) for x in lines]
    assert sum(r["detected"] for r in recs) >= 11
    for name in ("annotated.mp4", "birdseye.mp4"):
        cap = cv2.VideoCapture(str(out / name))
        assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 12
    assert not list(out.glob(".*tmp*")), "temporary files left behind"


def test_one_row_off_is_padded_with_a_notice(tmp_path, capsys):
    # the snowfall bag's frames are 1242x374 (an encoder's rounding of KITTI's 375 rows)
    png = shared_path("mp1", "frames", "test_snow.png")
    assert main(["detect", str(png), "--preset", "highway", "--out", str(tmp_path)]) == 0
    err = capsys.readouterr().err
    assert "notice" in err and "1242x374" in err and "1242x375" in err
    annotated = cv2.imread(str(next((tmp_path / "annotated").glob("*.png"))))
    assert annotated.shape[:2] == (374, 1242)   # the input's own size


def test_another_size_is_a_clear_error_pointing_to_fit(tmp_path, capsys):
    # KITTI's other calibration days: 1226x370 is another camera set-up
    frame = cv2.resize(cv2.imread(str(shared_path("mp1", "frames", "test_snow.png"))),
                       (1226, 370))
    png = tmp_path / "other.png"
    cv2.imwrite(str(png), frame)
    # the input fails alone (exit 1, as a failed bag does), named with the two sizes
    assert main(["detect", str(png), "--preset", "highway", "--out",
                 str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err
    assert "other.png" in err and "1226x370" in err and "1242x375" in err
    assert "lanetorch fit" in err and "--resize" in err
    assert not (tmp_path / "o" / "lanes.jsonl").exists()
    assert main(["detect", str(png), "--preset", "highway", "--resize",
                 "--out", str(tmp_path / "o")]) == 0


@pytest.mark.parametrize("content", [b"", b"\x89PNG\r\n\x1a\n garbage"])
def test_corrupt_image_is_named(tmp_path, capsys, content):
    bad = tmp_path / "broken.png"
    bad.write_bytes(content)
    assert main(["detect", str(bad), "--preset", "gem", "--out", str(tmp_path / "o")]) == 1
    assert "broken.png" in capsys.readouterr().err
    assert not (tmp_path / "o" / "lanes.jsonl").exists()


def test_bad_checkpoint_is_named(tmp_path, capsys):
    ck = tmp_path / "c.json"
    ck.write_text("[]")
    png = shared_path("mp1", "frames", "test.png")
    assert main(["detect", str(png), "--checkpoint", str(ck), "--out", str(tmp_path)]) == 2
    assert "c.json" in capsys.readouterr().err


def test_sequence_with_frames_without_lanes_reports_them(tmp_path, capsys):
    # a regression: the sequence path's list of unreadable frames shadowed the failure log
    png = shared_path("mp1", "frames", "test.png")
    folder = tmp_path / "drive"
    folder.mkdir()
    good = cv2.imread(str(png))
    # after the last good fit is held for 5 frames, the lanes are lost
    for i, img in enumerate([good] + [np.zeros_like(good)] * 7):
        cv2.imwrite(str(folder / f"{i:03d}.png"), img)
    assert main(["detect", str(folder), "--sequence", "--preset", "gem", "--out",
                 str(tmp_path / "o")]) == 0
    err = capsys.readouterr().err
    assert "unable to detect lanes" in err
    records = (tmp_path / "o" / "lanes.jsonl").read_text().splitlines()
    assert len(records) == 8
