"""The bag outputs written by a second process: the same files as from a thread, nothing
left behind after an error on either side, and no re-run of the caller's script."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import cv2
import numpy as np
import pytest

from lanetorch.io.bag_outputs import (
    ANNOTATE_TOPIC,
    BIRDSEYE_TOPIC,
    OUTPUT_FILES,
    BagOutputs,
    OutputError,
    WriterProcess,
)
from lanetorch.io.rosbag import BagImages

SHAPES = ((48, 80, 3), (40, 24, 3))


@pytest.fixture(autouse=True)
def no_hang():
    """A deadlock between the two processes fails the test instead of stopping CI."""
    def hung(signum, frame):
        raise TimeoutError("bag outputs test hung")

    old = signal.signal(signal.SIGALRM, hung)
    signal.alarm(120)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


def _pictures(i: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(i)
    return (rng.integers(0, 255, SHAPES[0], dtype=np.uint8),
            rng.integers(0, 255, SHAPES[1], dtype=np.uint8))


def _write(out: Path, n: int, process, through_buffers: bool = False) -> None:
    with BagOutputs(out, 10.0, *SHAPES, process=process) as outputs:
        for i in range(n):
            a, b = _pictures(i)
            if through_buffers:
                slot_a, slot_b = outputs.buffers()
                slot_a[:], slot_b[:] = a, b
                a, b = slot_a, slot_b
            outputs.write(a, b, json.dumps({"frame": i}), 1_000 + i, "cam", 2_000 + i)


def _frame_count(video: Path) -> int:
    cap = cv2.VideoCapture(str(video))
    n = 0
    while cap.read()[0]:
        n += 1
    return n


@pytest.mark.parametrize("process,through_buffers", [(True, False), (True, True),
                                                      (False, False), (False, True)])
def test_outputs_hold_every_frame_in_order(tmp_path, process, through_buffers):
    n = 40
    _write(tmp_path, n, process, through_buffers)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(OUTPUT_FILES)
    lines = (tmp_path / "lanes.jsonl").read_text().splitlines()
    assert [json.loads(x)["frame"] for x in lines] == list(range(n))
    for topic, k in ((ANNOTATE_TOPIC, 0), (BIRDSEYE_TOPIC, 1)):
        frames = list(BagImages(tmp_path / "annotated.bag", topic))
        assert [f.stamp_ns for f in frames] == [2_000 + i for i in range(n)]
        assert all(np.array_equal(f.bgr, _pictures(i)[k]) for i, f in enumerate(frames))
    assert _frame_count(tmp_path / "annotated.mp4") == n
    assert _frame_count(tmp_path / "birdseye.mp4") == n


def test_a_small_ring_is_reused_many_times(tmp_path, monkeypatch):
    import lanetorch.io.bag_outputs as bag_outputs

    monkeypatch.setattr(bag_outputs, "MAX_SLOTS", 4)
    _write(tmp_path, 30, True, through_buffers=True)
    frames = list(BagImages(tmp_path / "annotated.bag", ANNOTATE_TOPIC))
    assert all(np.array_equal(f.bgr, _pictures(i)[0]) for i, f in enumerate(frames))


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


@pytest.mark.parametrize("process", [True, False])
def test_an_error_in_the_caller_leaves_nothing(tmp_path, process):
    with pytest.raises(ValueError, match="bad frame"):
        with BagOutputs(tmp_path, 10.0, *SHAPES, process=process) as outputs:
            for i in range(5):
                outputs.write(*_pictures(i), "{}", i + 1, "cam", i + 1)
            raise ValueError("bad frame")
    assert _leftovers(tmp_path) == []


def test_a_killed_writer_is_reported_and_leaves_nothing(tmp_path):
    with pytest.raises(OutputError, match="writer process died"):
        with BagOutputs(tmp_path, 10.0, *SHAPES) as outputs:
            outputs.write(*_pictures(0), "{}", 1, "cam", 1)
            os.kill(outputs._proc.pid, signal.SIGKILL)
            outputs._proc.wait()
            for i in range(1, 100):  # a write or the close notices
                outputs.write(*_pictures(i), "{}", i + 1, "cam", i + 1)
    assert _leftovers(tmp_path) == []


def test_a_failure_in_the_writer_names_the_folder_and_the_problem(tmp_path):
    # fps 0: OpenCV cannot open the video writer, on the writer's video thread, while the
    # other thread has taken every slot (this once hung: the slots never came back)
    with pytest.raises(OutputError, match=rf"{tmp_path.name}.*cannot open a video writer"):
        with BagOutputs(tmp_path, 0.0, *SHAPES) as outputs:
            for i in range(100):
                outputs.write(*_pictures(i), "{}", i + 1, "cam", i + 1)
    assert _leftovers(tmp_path) == []


def test_a_picture_of_the_wrong_size_is_refused(tmp_path):
    with pytest.raises(ValueError, match="does not match"):
        with BagOutputs(tmp_path, 10.0, *SHAPES) as outputs:
            outputs.write(np.zeros((10, 10, 3), np.uint8), _pictures(0)[1], "{}", 1, "c", 1)
    assert _leftovers(tmp_path) == []


def test_an_unused_prestarted_writer_stops(tmp_path):
    with WriterProcess() as writer:
        proc = writer.proc
    assert proc.poll() is not None


def test_the_callers_script_is_not_run_again(tmp_path):
    # multiprocessing's spawn would re-import a script without a __main__ guard in the
    # child; the writer is a plain interpreter running lanetorch.io.bag_outputs
    script = tmp_path / "user_script.py"
    runs = tmp_path / "runs.txt"
    script.write_text(textwrap.dedent(f"""
        import numpy as np
        from lanetorch.io.bag_outputs import BagOutputs
        with open({str(runs)!r}, "a") as f:
            f.write("run\\n")
        with BagOutputs({str(tmp_path / "out")!r}, 10.0, (8, 8, 3), (8, 8, 3)) as o:
            for i in range(3):
                o.write(np.zeros((8, 8, 3), np.uint8), np.zeros((8, 8, 3), np.uint8),
                        "{{}}", i + 1, "cam", i + 1)
    """))
    subprocess.run([sys.executable, str(script)], check=True, timeout=120,
                   cwd=tmp_path)
    assert runs.read_text() == "run\n"
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == sorted(OUTPUT_FILES)


def test_where_no_process_can_start_a_thread_writes_the_same_files(tmp_path, monkeypatch):
    import lanetorch.io.bag_outputs as bag_outputs

    def refuse(*args, **kwargs):
        raise OSError("no fork here")

    monkeypatch.setattr(bag_outputs.subprocess, "Popen", refuse)
    with BagOutputs(tmp_path, 10.0, *SHAPES) as outputs:
        assert outputs._thread is not None
        for i in range(5):
            outputs.write(*_pictures(i), json.dumps({"frame": i}), i + 1, "cam", i + 1)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(OUTPUT_FILES)
    assert len((tmp_path / "lanes.jsonl").read_text().splitlines()) == 5


def test_a_frozen_app_writes_from_a_thread(tmp_path, monkeypatch):
    monkeypatch.setattr(sys, "frozen", True, raising=False)
    with pytest.raises(OSError, match="frozen"):
        WriterProcess()
    with BagOutputs(tmp_path, 10.0, *SHAPES) as outputs:
        assert outputs._thread is not None
        outputs.write(*_pictures(0), "{}", 1, "cam", 1)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(OUTPUT_FILES)
