"""Bad input never costs a traceback, a hang or the user's data (issue 15).

One parametrised matrix per command family. Each case asserts the exit code, the one-line
message naming the input, the files left behind (and those that must not be), and that
the good inputs beside the bad one were processed. docs/reliability.md has the same
cases as a table: input, what the user sees, what is kept.
"""

from __future__ import annotations

import json
import os
import pickle
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import REPO, SHARED_DATA

from lanetorch.checkpoint import load_preset
from lanetorch.cli import main
from lanetorch.io.rosbag import write_image_bag

START_NS = 1_690_000_000_000_000_000


@pytest.fixture(scope="module")
def frame() -> np.ndarray:
    """The GEM simulator frame (640x480) the issue reproduces with; a rendered GEM frame
    where the real data is absent."""
    png = SHARED_DATA / "mp1" / "frames" / "test.png"
    if png.is_file():
        return cv2.imread(str(png))
    from synthetic_data import render_sequence
    return np.ascontiguousarray(next(iter(render_sequence("gem", 1, seed=0))).rgb[..., ::-1])


def run(args: list[str], capsys) -> tuple[int, str, str]:
    """The CLI in-process: (exit code, stdout, stderr); argparse's exit becomes a code."""
    try:
        rc = main([str(a) for a in args])
    except SystemExit as exc:
        rc = exc.code if isinstance(exc.code, int) else 2
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def temporaries(root: Path) -> list[str]:
    return [str(p) for p in root.rglob("*") if ".tmp" in p.name]


def records(path: Path) -> list[dict]:
    return [json.loads(x) for x in path.read_text().splitlines()]


def video_frames(path: Path) -> int:
    cap = cv2.VideoCapture(str(path))
    n = 0
    while cap.read()[0]:
        n += 1
    cap.release()
    return n


def write_video(path: Path, frames: list[np.ndarray], fourcc: str = "mp4v") -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    h, w = frames[0].shape[:2]
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), 10, (w, h))
    for f in frames:
        vw.write(f)
    vw.release()
    return path


def drift(frame: np.ndarray, n: int) -> list[np.ndarray]:
    return [np.roll(frame, 3 * i, axis=1) for i in range(n)]


def cli_env() -> dict:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    env.pop("LANETORCH_DEBUG", None)
    return env


# ------------------------------------------------------------------ detect: the matrix

@dataclass
class Case:
    """``args`` after ``detect``; what the user must see and what must be left."""
    args: list
    rc: int
    says: list[str] = field(default_factory=list)      # in stderr + stdout
    present: list[str] = field(default_factory=list)   # relative to out
    absent: list[str] = field(default_factory=list)
    check: object = None                               # callable(out) for the rest


def _png(path: Path, img) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), img)
    return path


def case_corrupt_image_among_good(t: Path, f) -> Case:
    d = t / "frames"
    _png(d / "a.png", f)
    (d / "b.png").write_bytes(b"\x89PNG\r\n\x1a\n not an image")
    _png(d / "c.png", f)
    return Case([d], 1, ["b.png", "not a readable image"],
                ["annotated/a.png", "annotated/c.png", "birdseye/c.png", "lanes.jsonl"],
                ["annotated/b.png"],
                lambda out: [r["source"] for r in records(out / "lanes.jsonl")]
                == [str(d / "a.png"), str(d / "c.png")])


def case_empty_and_truncated_images(t: Path, f) -> Case:
    d = t / "frames"
    _png(d / "a.png", f)
    (d / "empty.png").write_bytes(b"")
    jpg = cv2.imencode(".jpg", f)[1].tobytes()
    (d / "cut.jpg").write_bytes(jpg[: len(jpg) // 2])
    return Case([d], 1, ["empty.png: empty file", "cut.jpg: truncated JPEG"],
                ["annotated/a.png"], ["annotated/cut.png", "annotated/empty.png"],
                lambda out: len(records(out / "lanes.jsonl")) == 1)


def case_corrupt_video_among_good(t: Path, f) -> Case:
    d = t / "drives"
    _png(d / "still.png", f)
    (d / "broken.mp4").write_bytes(os.urandom(5000))
    write_video(d / "good.mp4", drift(f, 6))
    return Case([d], 1, ["broken.mp4", "cannot open video"],
                ["annotated/still.png", "good/annotated.mp4", "good/lanes.jsonl", "good/.done"],
                ["broken"],
                lambda out: video_frames(out / "good" / "annotated.mp4") == 6)


def case_wrong_size_image_beside_good(t: Path, f) -> Case:
    small = _png(t / "small.png", cv2.resize(f, (320, 240)))
    good = _png(t / "good.png", f)
    return Case([small, good], 1, ["small.png", "320x240", "640x480", "--resize"],
                ["annotated/good.png"], ["annotated/small.png"])


def case_same_name_in_two_folders(t: Path, f) -> Case:
    a = _png(t / "front" / "0001.png", f)
    b = _png(t / "rear" / "0001.png", np.roll(f, 40, axis=1))
    return Case([t / "front", t / "rear"], 0, [],
                ["annotated/front/0001.png", "annotated/rear/0001.png",
                 "birdseye/rear/0001.png"], ["annotated/0001.png"],
                lambda out: [r["source"] for r in records(out / "lanes.jsonl")]
                == [str(a), str(b)])


def case_same_stem_two_formats(t: Path, f) -> Case:
    _png(t / "frame.png", f)
    cv2.imwrite(str(t / "frame.jpg"), f)
    return Case([t / "frame.png", t / "frame.jpg"], 0, ["frame.jpg", "frame_jpg"],
                ["annotated/frame.png", "annotated/frame_jpg.png"], [],
                lambda out: len(records(out / "lanes.jsonl")) == 2)


def case_same_video_name_in_two_folders(t: Path, f) -> Case:
    a = write_video(t / "a" / "drive.mp4", drift(f, 4))
    b = write_video(t / "b" / "drive.mp4", drift(f, 7))
    return Case([a, b], 0, [], ["a/drive/annotated.mp4", "b/drive/annotated.mp4"], [],
                lambda out: (video_frames(out / "a/drive/annotated.mp4"),
                             video_frames(out / "b/drive/birdseye.mp4")) == (4, 7))


def case_bag_and_video_of_one_name(t: Path, f) -> Case:
    bag = write_image_bag(t / "drive.bag", drift(f, 3), start_ns=START_NS)
    video = write_video(t / "drive.mp4", drift(f, 5))
    return Case([bag, video], 0, ["drive.mp4", "drive_mp4"],
                ["drive/annotated.bag", "drive/.done", "drive_mp4/annotated.mp4"], [],
                lambda out: (video_frames(out / "drive/annotated.mp4"),
                             video_frames(out / "drive_mp4/annotated.mp4")) == (3, 5))


def case_video_inside_a_folder(t: Path, f) -> Case:
    d = t / "mixed"
    _png(d / "a.png", f)
    write_video(d / "clip.mp4", drift(f, 3))
    return Case([d], 0, [], ["annotated/a.png", "clip/annotated.mp4", "clip/lanes.jsonl"])


def case_uppercase_bag_suffix(t: Path, f) -> Case:
    bag = write_image_bag(t / "drive.bag", drift(f, 2), start_ns=START_NS)
    upper = bag.rename(t / "DRIVE.BAG")
    return Case([upper], 0, [], ["annotated.bag", "lanes.jsonl", ".done"])


def case_ros2_folder_without_metadata(t: Path, f) -> Case:
    bag = write_image_bag(t / "ros2", drift(f, 2), fmt="ros2", start_ns=START_NS)
    (bag / "metadata.yaml").unlink()
    good = _png(t / "good.png", f)
    return Case([bag, good], 1, ["ros2", "no metadata.yaml"], ["annotated/good.png"])


def case_missing_and_unknown_inputs(t: Path, f) -> Case:
    (t / "notes.txt").write_text("hello")
    good = _png(t / "good.png", f)
    return Case([t / "nope.png", t / "notes.txt", good, t / "empty_dir"], 1,
                ["nope.png: no such file", "notes.txt: unknown input type"],
                ["annotated/good.png"])


def case_bag_header_stamps_an_hour_apart(t: Path, f) -> Case:
    bag = write_image_bag(t / "slow.bag", drift(f, 3), rate_hz=1 / 3600, start_ns=START_NS)
    return Case([bag], 0, [], ["annotated.mp4", "birdseye.mp4", "annotated.bag"],
                check=lambda out: video_frames(out / "annotated.mp4") == 3)


def case_bag_with_garbage_in_the_middle(t: Path, f) -> Case:
    bag = write_image_bag(t / "mid.bag", drift(f, 20), start_ns=START_NS)
    data = bytearray(bag.read_bytes())
    half = len(data) // 2  # lands on a record: the bag reader meets a bare assertion
    data[half: half + 5000] = np.random.default_rng(0).integers(0, 256, 5000, np.uint8
                                                                ).tobytes()
    bag.write_bytes(bytes(data))
    good = _png(t / "good.png", f)
    return Case([bag, good], 1, ["mid.bag", "corrupt", "damaged data"], ["annotated/good.png"],
                ["mid"])


def case_truncated_video(t: Path, f) -> Case:
    full = write_video(t / "full.avi", drift(f, 30), "MJPG").read_bytes()
    (t / "cut.avi").write_bytes(full[: len(full) // 2])
    return Case([t / "cut.avi"], 1, ["cut.avi", "ends after", "of the 30 frames"],
                ["annotated.mp4", "lanes.jsonl"], [".done"])


def case_out_empty_folder_kept_when_bag_fails(t: Path, f) -> Case:
    (t / "out").mkdir()
    (t / "bad.bag").write_bytes(b"#ROSBAG V2.0\n" + os.urandom(3000))
    return Case([t / "bad.bag"], 1, ["bad.bag"], [], [],
                lambda out: out.is_dir() and list(out.iterdir()) == [])


DETECT_CASES = {f.__name__[5:]: f for f in [
    case_corrupt_image_among_good, case_empty_and_truncated_images,
    case_corrupt_video_among_good, case_wrong_size_image_beside_good,
    case_same_name_in_two_folders, case_same_stem_two_formats,
    case_same_video_name_in_two_folders, case_bag_and_video_of_one_name,
    case_video_inside_a_folder, case_uppercase_bag_suffix, case_ros2_folder_without_metadata,
    case_missing_and_unknown_inputs, case_bag_header_stamps_an_hour_apart,
    case_bag_with_garbage_in_the_middle, case_truncated_video,
    case_out_empty_folder_kept_when_bag_fails]}


@pytest.mark.parametrize("name", list(DETECT_CASES))
def test_detect_bad_input_matrix(name, tmp_path, capsys, frame):
    case = DETECT_CASES[name](tmp_path, frame)
    out = tmp_path / "out"
    rc, stdout, stderr = run(["detect", *case.args, "--preset", "gem", "--out", out], capsys)
    said = stdout + stderr
    assert "Traceback" not in said
    assert rc == case.rc, said
    for words in case.says:
        assert words in said, (words, said)
    for rel in case.present:
        assert (out / rel).exists(), (rel, said)
    for rel in case.absent:
        assert not (out / rel).exists(), rel
    if case.check is not None:
        assert case.check(out), said
    assert temporaries(tmp_path) == []
    # every input, good or bad, is named at most on one line of its own: no library noise
    assert "AssertionError: )" not in said
    # and a second run redoes nothing that was finished, with the same verdict
    rc2, out2, err2 = run(["detect", *case.args, "--preset", "gem", "--out", out], capsys)
    assert rc2 == case.rc and "Traceback" not in out2 + err2


# --------------------------------------------------------------- detect: the arguments

@pytest.mark.parametrize("option,value", [
    ("--fps", "-5"), ("--fps", "nan"), ("--fps", "1e-9"), ("--fps", "inf"),
    ("--batch-size", "0"), ("--batch-size", "-3"), ("--batch-size", "1000000"),
    ("--workers", "0"), ("--fps", "fast")])
def test_detect_refuses_nonsense_numbers_up_front(option, value, tmp_path, capsys, frame):
    png = _png(tmp_path / "a.png", frame)
    rc, _, err = run(["detect", png, "--preset", "gem", "--out", tmp_path / "o",
                      option, value], capsys)
    assert rc == 2 and f"argument {option}" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("where", ["file", "under_file", "proc", "summary_dir"])
def test_detect_refuses_an_unusable_out_before_any_work(where, tmp_path, capsys, frame):
    png = _png(tmp_path / "a.png", frame)
    args = ["detect", png, "--preset", "gem"]
    if where == "file":
        args += ["--out", png]
        says = "exists and is not a folder"
    elif where == "under_file":
        args += ["--out", png / "sub"]
        says = "cannot create the folder"
    elif where == "proc":  # not writable, whoever runs the test (root included)
        args += ["--out", "/proc/lanetorch-test-out"]
        says = "cannot create the folder"
    else:
        (tmp_path / "summary").mkdir()
        args += ["--out", tmp_path / "o", "--summary-json", tmp_path / "summary"]
        says = "is a folder"
    rc, _, err = run(args, capsys)
    assert rc == 2 and says in err and "Traceback" not in err, err
    assert png.read_bytes()  # the input is untouched
    assert not (tmp_path / "o" / "lanes.jsonl").exists()


def test_unreadable_input_folder_fails_alone(tmp_path, capsys, frame, monkeypatch):
    locked = tmp_path / "locked"
    _png(locked / "a.png", frame)
    good = _png(tmp_path / "good" / "b.png", frame)
    if os.geteuid() != 0:
        locked.chmod(0)
    else:  # root reads every folder: make this one refuse as a chmod 000 would
        real = Path.iterdir

        def iterdir(self):
            if self == locked:
                raise PermissionError(13, "Permission denied", str(self))
            return real(self)
        monkeypatch.setattr(Path, "iterdir", iterdir)
    try:
        rc, out, err = run(["detect", locked, good.parent, "--preset", "gem", "--out",
                            tmp_path / "o"], capsys)
    finally:
        locked.chmod(0o755)
    assert rc == 1 and "locked: cannot list the folder: Permission denied" in err
    assert (tmp_path / "o" / "annotated" / "b.png").exists()


def test_full_disk_while_writing_a_video_leaves_no_unplayable_file(tmp_path, frame):
    """A file size limit stands in for a full disk: OpenCV's writer fails silently, the
    written video does not read back, and nothing is renamed into place."""
    video = write_video(tmp_path / "in.mp4", drift(frame, 200))
    good = _png(tmp_path / "still.png", frame)
    assert good.stat().st_size < 10**6  # the picture fits under the limit, the videos do not
    script = ("import resource, signal, sys; signal.signal(signal.SIGXFSZ, signal.SIG_IGN); "
              "resource.setrlimit(resource.RLIMIT_FSIZE, (10**6, 10**6)); "
              "from lanetorch.cli import main; sys.exit(main(sys.argv[1:]))")
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-c", script, "detect", str(video), str(good),
                        "--preset", "gem", "--out", str(out)], capture_output=True,
                       text=True, env=cli_env(), timeout=300)
    said = p.stdout + p.stderr
    assert p.returncode == 1 and "Traceback" not in said
    assert "in.mp4" in said and "disk full" in said
    assert not (out / "in").exists() or not list((out / "in").iterdir())
    assert (out / "annotated" / "still.png").exists()  # the image beside it is done
    assert temporaries(out) == []


# ------------------------------------------------------------------------- checkpoints

def _ckpt_with(tmp_path: Path, change) -> Path:
    data = load_preset("gem").to_json()
    change(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    return path


def _set(path: str, value):
    def change(data):
        keys = path.split(".")
        target = data
        for k in keys[:-1]:
            target = target[k]
        target[keys[-1]] = value
    return change


def _delete(key):
    return lambda data: data.pop(key)


def _singular_h22(data):
    data["image_to_bev"][2][2] = 0.0


def _beyond_horizon(data):
    data["src_points"][2][1] = data["src_points"][3][1] = 100.0  # above the horizon row


CHECKPOINT_CASES = {
    "roi_strings": (_set("roi", [["a", "b"], ["c", "d"], ["e", "f"]]), "roi"),
    "roi_ragged": (_set("roi", [[0, 0], [1], [2, 2, 2]]), "roi"),
    "threshold_1e308": (_set("thresholds.white_l.high", 1e308), "thresholds.white_l.high"),
    "hue_above_180": (_set("thresholds.yellow_h.high", 200.0), "thresholds.yellow_h.high"),
    "n_windows_0": (_set("line_fit.n_windows", 0), "line_fit.n_windows"),
    "n_windows_1e12": (_set("line_fit.n_windows", 10**12), "line_fit.n_windows"),
    "n_average_0": (_set("line_fit.n_average", 0), "line_fit.n_average"),
    "reference_bev_size_0": (_set("line_fit.reference_bev_size", [0, 0]),
                             "line_fit.reference_bev_size"),
    "median_kernel_even": (_set("denoise", {"kind": "median", "kernel_size": 4}),
                           "denoise.kernel_size"),
    "median_kernel_negative": (_set("denoise", {"kind": "median", "kernel_size": -3}),
                               "denoise.kernel_size"),
    "median_kernel_100001": (_set("denoise", {"kind": "median", "kernel_size": 100001}),
                             "denoise.kernel_size"),
    "bev_size_60000": (_set("bev_size", [60000, 60000]), "bev_size"),
    "h22_zero": (_singular_h22, "image_to_bev"),
    "view_beyond_horizon": (_beyond_horizon, "image_to_bev"),
    "thresholds_missing": (_delete("thresholds"), "thresholds"),
    "line_fit_missing": (_delete("line_fit"), "line_fit"),
    "margin_negative": (_set("line_fit.margin_px", -5.0), "line_fit.margin_px"),
    "sigma_negative": (_set("denoise", {"kind": "gaussian", "sigma": -1.0}), "denoise.sigma"),
    "lane_width_reversed": (_set("line_fit.lane_width_m", [4.0, 2.0]), "line_fit.lane_width_m"),
    "camera_partial": (_set("camera", {"fx": 300.0, "fy": 300.0}), "camera"),
    "camera_height_negative": (_set("camera.height_m", -1.0), "camera.height_m"),
    "metres_per_pixel_huge": (_set("metres_per_pixel", [50.0, 50.0]), "metres_per_pixel"),
}


@pytest.mark.parametrize("name", list(CHECKPOINT_CASES))
def test_checkpoint_out_of_range_is_refused_by_field(name, tmp_path, capsys, frame):
    change, field_name = CHECKPOINT_CASES[name]
    ckpt = _ckpt_with(tmp_path, change)
    png = _png(tmp_path / "a.png", frame)
    rc, _, err = run(["detect", png, "--checkpoint", ckpt, "--out", tmp_path / "o"], capsys)
    assert rc == 2 and "Traceback" not in err
    assert "bad.json" in err and field_name in err, err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o" / "lanes.jsonl").exists()


@pytest.mark.parametrize("content", [
    pickle.dumps({"format": "lanetorch-checkpoint/1"}),
    json.dumps({"format": "lanetorch-checkpoint/1"}).encode("utf-16"),
    b"\x00\x01\x02\xff" * 100,
    b"[" * 100_000 + b"]" * 100_000,
    b'{"format": "lanetorch-checkpoint/1", "name": ' + b"9" * 5000 + b"}",
    b"[]",
], ids=["pickle", "utf16", "binary", "deep_nesting", "huge_number", "a_list"])
def test_any_bytes_that_are_not_a_checkpoint_are_refused(content, tmp_path, capsys, frame):
    ckpt = tmp_path / "model.json"
    ckpt.write_bytes(content)
    png = _png(tmp_path / "a.png", frame)
    rc, _, err = run(["detect", png, "--checkpoint", ckpt, "--out", tmp_path / "o"], capsys)
    assert rc == 2 and "Traceback" not in err
    assert "model.json" in err and "not a lanetorch checkpoint" in err, err


@pytest.mark.parametrize("change,words", [
    (lambda d: d.update(camera_matrix=[[0, 0, 0], [0, 0, 0], [0, 0, 1]]), "focal"),
    (lambda d: d.update(dist_coeffs=[1e9, 0, 0, 0, 0]), "dist_coeffs"),
    (lambda d: d.update(image_size=[0, 0]), "image_size"),
    (lambda d: d.update(camera_matrix="K"), "camera_matrix"),
    (lambda d: d.pop("rms_px"), "rms_px"),
], ids=["zero_focal", "huge_distortion", "zero_size", "matrix_string", "no_rms"])
def test_calibration_files_are_validated_by_range(change, words, tmp_path, capsys, frame):
    calib = {"format": "lanetorch-calibration/1", "image_size": [640, 480], "rms_px": 0.4,
             "camera_matrix": [[320.0, 0, 320.0], [0, 320.0, 240.0], [0, 0, 1]],
             "dist_coeffs": [0.0, 0.0, 0.0, 0.0, 0.0]}
    change(calib)
    path = tmp_path / "calib.json"
    path.write_text(json.dumps(calib))
    png = _png(tmp_path / "a.png", frame)
    rc, _, err = run(["detect", png, "--preset", "gem", "--calibration", path,
                      "--out", tmp_path / "o"], capsys)
    assert rc == 2 and "calib.json" in err and words in err and "Traceback" not in err, err


# ------------------------------------------------------------------------ info, eval

def test_info_on_what_is_not_a_bag(tmp_path, capsys, frame):
    png = _png(tmp_path / "a.png", frame)
    video = write_video(tmp_path / "v.mp4", drift(frame, 2))
    bag = write_image_bag(tmp_path / "DRIVE.BAG", drift(frame, 2), start_ns=START_NS)
    rc, out, err = run(["info", png, video, bag], capsys)
    assert rc == 1 and "Traceback" not in err
    assert "a.png: not a ROS bag" in err and "v.mp4: not a ROS bag" in err
    assert "DRIVE.BAG" in out and "camera/image_raw" in out  # the bag is still shown


def test_info_into_a_closed_pipe_exits_quietly(tmp_path, frame):
    bags = [write_image_bag(tmp_path / f"b{i}.bag", drift(frame, 2), start_ns=START_NS)
            for i in range(3)]
    p = subprocess.Popen([sys.executable, "-m", "lanetorch", "info", *map(str, bags)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=cli_env())
    p.stdout.readline()
    p.stdout.close()  # as `| head -1` does
    err = p.stderr.read().decode()
    p.wait(timeout=60)
    assert "Traceback" not in err and "BrokenPipe" not in err and "Exception" not in err
    assert p.returncode in (0, 141)


def _labels(root: Path, names: list[str]) -> None:
    root.mkdir(parents=True, exist_ok=True)
    ys = np.arange(299, 100, -10.0)
    lines = []
    for name in names:
        cv2.imwrite(str(root / f"{name}.png"), np.full((300, 400, 3), 60, np.uint8))
        lanes = [{"role": "ego_left", "points_px": [[120.0, y] for y in ys]},
                 {"role": "ego_right", "points_px": [[280.0, y] for y in ys]}]
        lines.append(json.dumps({"image": f"{name}.png", "lanes": lanes}))
    (root / "labels.jsonl").write_text("\n".join(lines) + "\n")


def test_eval_pairs_by_name_and_refuses_labels_of_other_frames(tmp_path, capsys):
    _labels(tmp_path / "labels", ["f0", "f1", "f2"])
    ys = np.arange(299, 100, -10.0)
    recs = [{"frame": i, "source": f"/drive/g{i}.png", "detected": True,
             "left": {"points": [[120.0, y] for y in ys]},
             "right": {"points": [[280.0, y] for y in ys]}} for i in range(3)]
    pred = tmp_path / "lanes.jsonl"
    pred.write_text("".join(json.dumps(r) + "\n" for r in recs))
    rc, out, err = run(["eval", "--pred", pred, "--labels", tmp_path / "labels",
                        "--format", "synthetic", "--out", tmp_path / "ev"], capsys)
    assert rc == 2 and "cannot be paired" in err and "g0.png" in err and "Traceback" not in err
    assert not (tmp_path / "ev" / "eval_summary.json").exists()


def test_eval_on_a_video_instead_of_lanes_jsonl(tmp_path, capsys, frame):
    _labels(tmp_path / "labels", ["f0"])
    video = write_video(tmp_path / "annotated.mp4", drift(frame, 3))
    rc, _, err = run(["eval", "--pred", video, "--labels", tmp_path / "labels",
                      "--format", "synthetic"], capsys)
    assert rc == 2 and "annotated.mp4: not a lanes.jsonl" in err and "Traceback" not in err


# ------------------------------------------------------------------------------- fit

@pytest.mark.parametrize("where", ["folder", "proc", "under_file"])
def test_fit_refuses_an_unwritable_out_before_fitting(where, tmp_path, capsys):
    if where == "folder":
        (tmp_path / "ck").mkdir()
        out, says = tmp_path / "ck", "is a folder"
    elif where == "proc":
        out, says = Path("/proc/lanetorch-test/fit.json"), "cannot create the folder"
    else:
        (tmp_path / "f").write_text("x")
        out, says = tmp_path / "f" / "fit.json", "is not a folder"
    t0 = time.perf_counter()
    rc, _, err = run(["fit", "--render", "gem", "--frames", "4", "--steps", "300", "--init",
                      "gem-handset", "--out", out], capsys)
    assert rc == 2 and says in err and "Traceback" not in err, err
    assert time.perf_counter() - t0 < 20  # refused up front, not after the fit


@pytest.mark.parametrize("option,value", [("--steps", "-5"), ("--steps", "0"),
                                          ("--lane-width-m", "0"), ("--lane-width-m", "nan"),
                                          ("--skip", "-1"), ("--frames", "0")])
def test_fit_refuses_nonsense_numbers(option, value, tmp_path, capsys):
    rc, _, err = run(["fit", "--render", "gem", "--init", "gem-handset", "--out",
                      tmp_path / "x.json", option, value], capsys)
    assert rc == 2 and f"argument {option}" in err


def test_fit_on_empty_labels_says_so(tmp_path, capsys, frame):
    data = tmp_path / "data"
    _png(data / "frames" / "000000.png", frame)
    _png(data / "masks" / "000000.png", np.zeros(frame.shape[:2], np.uint8))  # no lane
    (data / "labels.jsonl").write_text(json.dumps(
        {"image": "frames/000000.png", "mask": "masks/000000.png", "lanes": []}) + "\n")
    rc, _, err = run(["fit", "--data", data, "--format", "synthetic", "--init", "gem-handset",
                      "--out", tmp_path / "x.json", "--steps", "5"], capsys)
    assert rc == 2 and "no frame carries a usable label" in err and "Traceback" not in err
    assert not (tmp_path / "x.json").exists()


def test_fit_init_with_a_partial_camera_is_named(tmp_path, capsys):
    ckpt = _ckpt_with(tmp_path, _set("camera", {"fx": 320.0}))
    rc, _, err = run(["fit", "--render", "gem", "--frames", "2", "--init", ckpt,
                      "--out", tmp_path / "x.json"], capsys)
    assert rc == 2 and "bad.json" in err and "camera" in err and "missing keys" in err


# ------------------------------------------------------------- errors and tracebacks

def test_unexpected_errors_are_one_line_and_debug_shows_the_traceback(tmp_path):
    png = tmp_path / "a.png"
    png.write_bytes(b"")
    bad = tmp_path / "c.json"
    bad.write_text("{")
    args = [sys.executable, "-m", "lanetorch", "detect", str(png), "--checkpoint", str(bad),
            "--out", str(tmp_path / "o")]
    quiet = subprocess.run(args, capture_output=True, text=True, env=cli_env(), timeout=120)
    assert quiet.returncode == 2 and "Traceback" not in quiet.stderr
    assert quiet.stderr.strip().splitlines() == [quiet.stderr.strip()]
    loud = subprocess.run([*args, "--debug"], capture_output=True, text=True, env=cli_env(),
                          timeout=120)
    assert loud.returncode == 2 and "Traceback" in loud.stderr
    env = dict(cli_env(), LANETORCH_DEBUG="1")
    assert "Traceback" in subprocess.run(args, capture_output=True, text=True, env=env,
                                         timeout=120).stderr


def test_os_errors_become_one_line_with_the_path(tmp_path, capsys, monkeypatch, frame):
    """Whatever OSError escapes a command (here: a full disk while writing lanes.jsonl of
    the images) is one line naming the path, exit 1."""
    import lanetorch.frames_batch as fb

    png = _png(tmp_path / "a.png", frame)

    def full(path, text):
        raise OSError(28, "No space left on device", str(path))
    monkeypatch.setattr(fb, "atomic_write_text", full)
    rc, _, err = run(["detect", png, "--preset", "gem", "--out", tmp_path / "o"], capsys)
    assert rc == 1 and "Traceback" not in err
    assert "lanes.jsonl: No space left on device (the disk is full)" in err


# --------------------------------------------------------------- killed runs, workers

def _children(pid: int) -> list[tuple[int, str]]:
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                stat = Path(f"/proc/{d}/stat").read_text()
                cmd = Path(f"/proc/{d}/cmdline").read_bytes().decode(errors="replace")
            except OSError:
                continue
            if int(stat[stat.rindex(")") + 2:].split()[1]) == pid:
                out.append((int(d), cmd))
    return out


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc (Linux)")
def test_a_killed_worker_fails_its_own_bag_only(tmp_path, frame):
    folder = tmp_path / "drives"
    for k in range(3):
        write_image_bag(folder / f"b{k}.bag", drift(frame, 40), start_ns=START_NS)
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-m", "lanetorch", "detect", str(folder),
                          "--preset", "gem", "--out", str(out), "--workers", "2"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env=cli_env())
    victim, t0 = None, time.time()
    while victim is None and time.time() - t0 < 120 and p.poll() is None:
        time.sleep(0.2)
        for pid, cmd in _children(p.pid):
            if "spawn_main" in cmd and _children(pid):  # a worker writing a bag
                victim = pid
                break
    assert victim is not None, "no worker was seen at work"
    os.kill(victim, signal.SIGKILL)
    stdout, stderr = p.communicate(timeout=300)
    said = stdout + stderr
    assert p.returncode == 1 and "Traceback" not in said
    rows = {line.split()[0]: line.split()[1] for line in stdout.splitlines()
            if line.startswith("b") and ".bag" in line}
    assert sorted(rows.values()) == ["failed", "ok", "ok"], said
    assert "the worker process died (killed by signal 9" in said
    failed = next(name for name, status in rows.items() if status == "failed")
    left = out / Path(failed).stem
    assert not left.exists(), list(left.iterdir())
    assert temporaries(out) == []


def test_killed_run_resumes_and_its_temporaries_are_cleaned(tmp_path, frame):
    frames = tmp_path / "frames"
    for i in range(10):
        _png(frames / f"{i:04d}.png", np.roll(frame, 5 * i, axis=1))
    out = tmp_path / "out"
    args = [sys.executable, "-m", "lanetorch", "detect", str(frames), "--preset", "gem",
            "--out", str(out)]
    p = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                         env=cli_env())
    journal = out / ".images.jsonl"
    t0 = time.time()
    while time.time() - t0 < 120 and p.poll() is None:
        if journal.exists() and len(journal.read_text().splitlines()) >= 4:
            break
        time.sleep(0.05)
    p.send_signal(signal.SIGKILL)
    p.wait()
    # and a writer killed in the middle of a file, as kill -9 leaves it
    left = subprocess.run(
        [sys.executable, "-c", "import os, sys; from lanetorch.io.atomic import atomic_path\n"
         "with atomic_path(sys.argv[1]) as tmp:\n    tmp.write_text('half')\n"
         "    os.kill(os.getpid(), 9)", str(out / "annotated" / "0009.png")], env=cli_env())
    assert left.returncode == -9 and temporaries(out)
    done_before = {json.loads(x)["name"] for x in journal.read_text().splitlines()[1:]}
    mtimes = {n: (out / "annotated" / f"{n}.png").stat().st_mtime_ns for n in done_before}
    rerun = subprocess.run(args, capture_output=True, text=True, env=cli_env(), timeout=300)
    assert rerun.returncode == 0 and "Traceback" not in rerun.stderr
    assert len(records(out / "lanes.jsonl")) == 10
    assert [r["frame"] for r in records(out / "lanes.jsonl")] == list(range(10))
    assert temporaries(out) == []
    # the images finished before the kill were not done again
    assert all((out / "annotated" / f"{n}.png").stat().st_mtime_ns == m
               for n, m in mtimes.items())


def test_resume_images_after_an_input_changes(tmp_path, capsys, frame):
    d = tmp_path / "frames"
    _png(d / "a.png", frame)
    b = _png(d / "b.png", np.roll(frame, 30, axis=1))
    out = tmp_path / "out"
    assert run(["detect", d, "--preset", "gem", "--out", out], capsys)[0] == 0
    m_a = (out / "annotated" / "a.png").stat().st_mtime_ns
    m_b = (out / "annotated" / "b.png").stat().st_mtime_ns
    _png(b, np.roll(frame, 60, axis=1))
    os.utime(b, ns=(m_b + 10**9, m_b + 10**9))
    rc, stdout, _ = run(["detect", d, "--preset", "gem", "--out", out], capsys)
    assert rc == 0
    assert (out / "annotated" / "a.png").stat().st_mtime_ns == m_a  # unchanged: skipped
    assert (out / "annotated" / "b.png").stat().st_mtime_ns != m_b  # changed: redone
    assert len(records(out / "lanes.jsonl")) == 2
    # another checkpoint is another run: everything is redone
    rc, _, _ = run(["detect", d, "--preset", "gem-handset", "--out", out], capsys)
    assert rc == 0 and (out / "annotated" / "a.png").stat().st_mtime_ns != m_a


def test_user_folders_are_never_deleted(tmp_path, capsys):
    out = tmp_path / "mine"
    (out / "keep").mkdir(parents=True)
    (out / "keep" / "notes.txt").write_text("my notes")
    bad, worse = tmp_path / "bad.bag", tmp_path / "worse.bag"
    bad.write_bytes(b"not a bag at all")
    worse.write_bytes(b"#ROSBAG V2.0\n" + bytes(5000))
    for inputs in ([bad], [bad, worse, "--workers", "2"]):
        rc, _, err = run(["detect", *inputs, "--preset", "gem", "--out", out], capsys)
        assert rc == 1 and "Traceback" not in err
        assert (out / "keep" / "notes.txt").read_text() == "my notes"


def test_ros_argument_parsing(capsys):
    rc, _, err = run(["ros", "--log-every-s", "-1"], capsys)
    assert rc == 2 and "--log-every-s" in err
    rc, _, err = run(["ros", "stray"], capsys)
    assert rc == 2 and "stray" in err and "Traceback" not in err


def test_no_hang_on_a_fifo_named_like_an_image(tmp_path, capsys, frame):
    fifo = tmp_path / "cam.png"
    os.mkfifo(fifo)
    good = _png(tmp_path / "good.png", frame)
    rc, _, err = run(["detect", fifo, good, "--preset", "gem", "--out", tmp_path / "o"],
                     capsys)
    assert rc == 1 and "cam.png: not a regular file" in err
    assert (tmp_path / "o" / "annotated" / "good.png").exists()



def test_damaged_jpeg_that_decodes_is_named_in_a_warning(tmp_path, frame):
    """libjpeg prints its complaint to the terminal without a file name; the CLI catches
    it and names the file (a subprocess: the complaint goes to file descriptor 2)."""
    data = bytearray(cv2.imencode(".jpg", frame)[1].tobytes())
    for k in range(len(data) // 2, len(data) // 2 + 400, 7):
        if data[k] != 0xFF and data[k - 1] != 0xFF:
            data[k] = 0xFF
    jpg = tmp_path / "damaged.jpg"
    jpg.write_bytes(bytes(data))
    p = subprocess.run([sys.executable, "-m", "lanetorch", "detect", str(jpg), "--preset",
                        "gem", "--out", str(tmp_path / "o")], capture_output=True, text=True,
                       env=cli_env(), timeout=120)
    assert p.returncode == 0 and "Traceback" not in p.stderr
    warning = [line for line in p.stderr.splitlines() if "Corrupt JPEG" in line]
    assert warning and warning[0].startswith(f"warning: {jpg}: the decoder reports")
    assert (tmp_path / "o" / "annotated" / "damaged.png").exists()


def test_sigterm_unwinds_and_the_next_run_goes_on(tmp_path, frame):
    frames = tmp_path / "frames"
    for i in range(40):
        _png(frames / f"{i:04d}.png", np.roll(frame, 5 * i, axis=1))
    out = tmp_path / "out"
    args = [sys.executable, "-m", "lanetorch", "detect", str(frames), "--preset", "gem",
            "--out", str(out)]
    p = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env=cli_env())
    journal = out / ".images.jsonl"
    t0 = time.time()
    while time.time() - t0 < 120 and p.poll() is None:
        if journal.exists() and len(journal.read_text().splitlines()) >= 4:
            break
        time.sleep(0.05)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 143 and "terminated (SIGTERM)" in err and "Traceback" not in err
    assert temporaries(out) == [] and not (out / "lanes.jsonl").exists()
    rerun = subprocess.run(args, capture_output=True, text=True, env=cli_env(), timeout=300)
    assert rerun.returncode == 0 and len(records(out / "lanes.jsonl")) == 40


def test_a_ray_address_nothing_answers_at_is_refused_in_seconds(tmp_path, capsys, frame):
    bag = write_image_bag(tmp_path / "a.bag", drift(frame, 2), start_ns=START_NS)
    t0 = time.perf_counter()
    rc, _, err = run(["detect", bag, "--preset", "gem", "--out", tmp_path / "o", "--ray",
                      "127.0.0.1:1"], capsys)
    assert rc == 2 and "--ray 127.0.0.1:1: no Ray cluster answers there" in err
    assert time.perf_counter() - t0 < 30


def test_fit_result_is_rescued_when_the_save_fails(tmp_path, capsys, monkeypatch):
    from lanetorch.checkpoint import Checkpoint, load

    out = tmp_path / "fit.json"
    real = Checkpoint.save

    def save(self, path):
        if Path(path) == out:
            raise OSError(28, "No space left on device", str(path))
        return real(self, path)
    monkeypatch.setattr(Checkpoint, "save", save)
    rc, _, err = run(["fit", "--render", "gem", "--frames", "2", "--steps", "2", "--init",
                      "gem-handset", "--out", out], capsys)
    assert rc == 1 and "No space left on device" in err and "Traceback" not in err
    rescued = Path(err.split("saved at ")[1].split(" instead")[0])
    try:
        assert load(rescued).image_size == (640, 480)  # the fit is there, and loads
    finally:
        rescued.unlink()


def test_writing_never_replaces_a_device_or_an_input(tmp_path, capsys, frame):
    from lanetorch.errors import OutputError
    from lanetorch.io.atomic import atomic_write_text

    with pytest.raises(OutputError, match="not a regular file"):
        atomic_write_text("/dev/null", "x")
    assert Path("/dev/null").is_char_device()
    rc, _, err = run(["fit", "--render", "gem", "--frames", "2", "--steps", "2", "--init",
                      "gem-handset", "--out", "/dev/null"], capsys)
    assert rc == 2 and "not a regular file" in err and Path("/dev/null").is_char_device()
    (tmp_path / "o" / "annotated").mkdir(parents=True)
    own = _png(tmp_path / "o" / "annotated" / "x.png", frame)
    before = own.read_bytes()
    rc, _, err = run(["detect", own.parent, "--preset", "gem", "--out", tmp_path / "o"], capsys)
    assert rc == 1 and "would overwrite the input" in err and own.read_bytes() == before
