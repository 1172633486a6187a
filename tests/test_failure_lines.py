"""`unable to detect lanes` as a user of `lanetorch detect` sees it: one line per stretch of
frames without lanes, naming the frames and the reason, on a line of its own (never glued
onto the progress bar), and a summary of the reasons at the end."""

from __future__ import annotations

import io

import cv2
import numpy as np
from conftest import shared_path

from lanetorch.cli import main
from lanetorch.io.progress import Progress
from lanetorch.output.failures import FailureLog, reason_kind


def test_detect_prints_one_line_per_stretch_with_frames_and_reason(tmp_path, capsys):
    good = cv2.imread(str(shared_path("mp1", "frames", "test.png")))
    blank = np.zeros_like(good)
    folder = tmp_path / "frames"
    folder.mkdir()
    for name, img in [("a", good), ("b", blank), ("c", blank), ("d", good), ("e", blank)]:
        cv2.imwrite(str(folder / f"{name}.png"), img)
    assert main(["detect", str(folder), "--preset", "gem", "--out", str(tmp_path / "out")]) == 0
    captured = capsys.readouterr()
    lines = [ln for ln in captured.err.splitlines() if "unable to detect lanes" in ln]
    assert lines == [
        "unable to detect lanes in frames 1-2 (b.png .. c.png, 2 frames): missing lane (2)",
        "unable to detect lanes in frame 4 (e.png): missing lane",
    ]
    assert "lanes not detected in 3 of 5 frames (2 stretches): lane not found 3" in \
        captured.out


def test_message_is_not_glued_onto_the_progress_bar():
    out = io.StringIO()
    with Progress(4, "detect images", enabled=True, stream=out) as bar:
        bar.update(2)
        bar.write("unable to detect lanes in frame 1 (b.png): missing lane")
        bar.update(2)
    text = out.getvalue()
    before, after = text.split("unable to detect lanes", 1)
    # the bar line is wiped (carriage return, blanks, carriage return) before the message
    assert before.endswith("\r") and before.rstrip("\r ").endswith("frames/s")
    assert after.startswith(" in frame 1 (b.png): missing lane\n\rdetect images [")
    assert text.endswith("\n")


def test_reasons_are_grouped_by_kind_without_their_numbers():
    assert reason_kind("lane width 0.52-1.40 m outside 2.4-4.8 m") == \
        reason_kind("lane width 5.57-6.54 m outside 2.4-4.8 m")
    assert reason_kind("lanes not parallel (width varies by 1.14 m)") == "lanes not parallel"
    log = FailureLog()
    for i, reason in enumerate(["lanes not parallel (width varies by 1.1 m)",
                                "lane width 5.6-6.5 m outside 2.4-4.8 m",
                                "lanes not parallel (width varies by 1.5 m)"]):
        log.add(i, f"{i}.jpg", False, reason)
    line = log.close()
    assert line == ("unable to detect lanes in frames 0-2 (0.jpg .. 2.jpg, 3 frames): lanes not "
                    "parallel (width varies by 1.1 m) (2), lane width 5.6-6.5 m outside "
                    "2.4-4.8 m (1)")
    assert log.summary(10) == ("lanes not detected in 3 of 10 frames (1 stretch): lanes not "
                               "parallel 2, lane width outside the checkpoint's range 1")
    assert FailureLog().summary(5) is None


def test_video_frames_are_named_by_video_and_number(tmp_path, capsys):
    from lanetorch.io.video import VideoWriter

    video = tmp_path / "drive.mp4"
    with VideoWriter(video, fps=10) as vw:
        for _ in range(4):
            vw.write(np.zeros((480, 640, 3), np.uint8))
    assert main(["detect", str(video), "--preset", "gem", "--out", str(tmp_path / "o")]) == 0
    err = capsys.readouterr().err
    assert ("unable to detect lanes in frames 0-3 (drive.mp4 frame 0 .. drive.mp4 frame 3, "
            "4 frames): missing lane (4)") in err
