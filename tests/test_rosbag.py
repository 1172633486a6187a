"""ROS bag reading/writing with real frames: formats, encodings, bad bags, `lanetorch info`."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import shared_path

from lanetorch.cli import main
from lanetorch.errors import InputError
from lanetorch.io.rosbag import (
    ENCODINGS,
    IMAGE_TYPE,
    BagImages,
    ImageBagWriter,
    bag_info,
    iter_bag_images,
    write_image_bag,
)

FORMATS = [("ros1", "sqlite3", "drive.bag"), ("ros2", "sqlite3", "drive_db3"),
           ("ros2", "mcap", "drive_mcap")]


def culane_frames(n: int = 4, size=(328, 118)) -> list[np.ndarray]:
    """Real CULane frames (one drive), shrunk to keep the tests fast."""
    folder = shared_path("culane", "06030819_0755")
    files = sorted(folder.glob("*.jpg"))[:n]
    return [cv2.resize(cv2.imread(str(f)), size, interpolation=cv2.INTER_AREA) for f in files]


def udacity_frame(size=(320, 180)) -> np.ndarray:
    img = cv2.imread(str(shared_path("udacity", "advanced_test_images", "test1.jpg")))
    return cv2.resize(img, size, interpolation=cv2.INTER_AREA)


def leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if ".tmp" in p.name)


@pytest.mark.parametrize("fmt,storage,name", FORMATS)
def test_round_trip_keeps_pixels_stamps_and_frame_id(tmp_path, fmt, storage, name):
    frames = culane_frames()
    path = write_image_bag(tmp_path / name, frames, fmt=fmt, storage=storage, rate_hz=20.0,
                           frame_id="front_cam", start_ns=1_650_000_000_123_456_789)
    images = BagImages(path)
    assert len(images) == len(frames)
    got = list(images)
    assert [f.index for f in got] == list(range(len(frames)))
    assert [f.stamp_ns for f in got] == [1_650_000_000_123_456_789 + i * 50_000_000
                                         for i in range(len(frames))]
    assert {f.frame_id for f in got} == {"front_cam"}
    for f, want in zip(got, frames, strict=True):
        assert f.bgr.dtype == np.uint8 and f.bgr.shape == want.shape
        np.testing.assert_array_equal(f.bgr, want)
    assert leftovers(tmp_path) == []


@pytest.mark.parametrize("written,asked", [("camera/image_raw", "/camera/image_raw"),
                                           ("/camera/image_raw", "camera/image_raw")])
def test_topic_with_or_without_leading_slash(tmp_path, written, asked):
    frames = culane_frames(2)
    write_image_bag(tmp_path / "a.bag", frames, topic=written)
    assert len(list(iter_bag_images(tmp_path / "a.bag", asked))) == 2


def ros_mosaic(bgr: np.ndarray, pattern: str) -> np.ndarray:
    """Bayer mosaic by the ROS definition: the pattern names the top-left 2x2 block."""
    channel = {"r": 2, "g": 1, "b": 0}
    out = np.empty(bgr.shape[:2], np.uint8)
    for k, letter in enumerate(pattern):
        dy, dx = divmod(k, 2)
        out[dy::2, dx::2] = bgr[dy::2, dx::2, channel[letter]]
    return out


def expected_decoding(bgr: np.ndarray, encoding: str) -> np.ndarray:
    gray = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    if encoding in ("mono8", "8UC1", "mono16", "16UC1"):
        return cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)
    return bgr


@pytest.mark.parametrize("encoding", sorted(ENCODINGS))
@pytest.mark.parametrize("padding", [0, 13])
def test_every_encoding_round_trips_with_padded_step(tmp_path, encoding, padding):
    frame = udacity_frame()
    path = write_image_bag(tmp_path / "enc.bag", [frame], encoding=encoding,
                           row_padding_bytes=padding)
    info = bag_info(path)["topics"][0]
    assert info["encoding"] == encoding
    got = next(iter_bag_images(path)).bgr
    assert got.shape == frame.shape and got.dtype == np.uint8
    if encoding.startswith("bayer"):
        # demosaicing loses detail but must recover the colours (a wrong pattern is off by >20)
        assert np.abs(got.astype(int) - frame).mean() < 6
    else:
        np.testing.assert_array_equal(got, expected_decoding(frame, encoding))


@pytest.mark.parametrize("pattern", ["rggb", "bggr", "gbrg", "grbg"])
def test_bayer_pattern_follows_ros_definition(tmp_path, pattern):
    """A mosaic built here by the ROS definition decodes to the right colours."""
    frame = udacity_frame()
    raw = ros_mosaic(frame, pattern)
    with ImageBagWriter(tmp_path / "b.bag") as bag:
        msg = bag.typestore.types[IMAGE_TYPE](
            header=bag._header(5, "cam"), height=raw.shape[0], width=raw.shape[1],
            encoding=f"bayer_{pattern}8", is_bigendian=0, step=raw.shape[1],
            data=raw.reshape(-1))
        bag.write_raw("camera/image_raw", msg, IMAGE_TYPE, 5)
    got = next(iter_bag_images(tmp_path / "b.bag")).bgr
    assert np.abs(got.astype(int) - frame).mean() < 6


def test_mono16_big_endian(tmp_path):
    frame = udacity_frame()
    gray16 = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY).astype(">u2") * 257
    with ImageBagWriter(tmp_path / "m.bag") as bag:
        msg = bag.typestore.types[IMAGE_TYPE](
            header=bag._header(5, "cam"), height=gray16.shape[0], width=gray16.shape[1],
            encoding="mono16", is_bigendian=1, step=gray16.shape[1] * 2,
            data=gray16.view(np.uint8).reshape(-1))
        bag.write_raw("camera/image_raw", msg, IMAGE_TYPE, 5)
    got = next(iter_bag_images(tmp_path / "m.bag")).bgr
    np.testing.assert_array_equal(got, expected_decoding(frame, "mono16"))


@pytest.mark.parametrize("fmt,storage,name", FORMATS)
@pytest.mark.parametrize("codec", ["png", "jpeg"])
def test_compressed_images(tmp_path, fmt, storage, name, codec):
    frames = culane_frames(2)
    path = write_image_bag(tmp_path / name, frames, fmt=fmt, storage=storage, compressed=codec)
    got = list(iter_bag_images(path))
    assert len(got) == 2
    for f, want in zip(got, frames, strict=True):
        err = np.abs(f.bgr.astype(int) - want).mean()
        assert err == 0 if codec == "png" else err < 4
    info = bag_info(path)["topics"][0]
    assert info["type"] == "sensor_msgs/msg/CompressedImage"
    assert (info["width"], info["height"]) == (328, 118) and codec in info["encoding"]


def test_missing_topic_lists_image_topics(tmp_path):
    frames = culane_frames(1)
    with ImageBagWriter(tmp_path / "two.bag") as bag:
        bag.write("/front/image", frames[0], 1, "front")
        bag.write_compressed("/rear/image/compressed", frames[0], 1, "rear")
    with pytest.raises(InputError) as err:
        iter_bag_images(tmp_path / "two.bag")
    text = str(err.value)
    assert "two.bag" in text and "camera/image_raw" in text
    assert "/front/image" in text and "/rear/image/compressed" in text


def write_odd_message(path: Path, **fields) -> Path:
    """A bag whose single image message has the given (possibly broken) fields."""
    with ImageBagWriter(path) as bag:
        base = dict(height=4, width=5, encoding="bgr8", is_bigendian=0, step=15,
                    data=np.zeros(60, np.uint8))
        base.update(fields)
        msg = bag.typestore.types[IMAGE_TYPE](header=bag._header(7, "cam"), **base)
        bag.write_raw("camera/image_raw", msg, IMAGE_TYPE, 7)
    return path


@pytest.mark.parametrize("fields,words", [
    (dict(encoding="yuv422_fancy"), ["unknown image encoding", "yuv422_fancy"]),
    (dict(step=16), ["data length 60", "height*step"]),
    (dict(data=np.zeros(59, np.uint8)), ["data length 59", "height*step"]),
    (dict(step=10, data=np.zeros(40, np.uint8)), ["step 10", "smaller"]),
    (dict(height=0, width=0, step=0, data=np.zeros(0, np.uint8)), ["empty image message"]),
])
def test_bad_messages_are_named(tmp_path, fields, words):
    path = write_odd_message(tmp_path / "odd.bag", **fields)
    with pytest.raises(InputError) as err:
        list(iter_bag_images(path))
    text = str(err.value)
    assert "odd.bag" in text and "message 0" in text
    for w in words:
        assert w in text


def test_size_change_mid_bag(tmp_path):
    frames = culane_frames(3)
    frames[2] = cv2.resize(frames[2], (200, 100))
    path = write_image_bag(tmp_path / "sizes.bag", frames)
    got = iter_bag_images(path)
    assert next(got).index == 0 and next(got).index == 1
    with pytest.raises(InputError, match=r"message 2.*changed mid-bag.*328x118 to 200x100"):
        next(got)


def corrupt_variants(tmp_path: Path) -> dict[str, Path]:
    good1 = write_image_bag(tmp_path / "good.bag", culane_frames(3))
    data = good1.read_bytes()
    out = {}
    (tmp_path / "truncated.bag").write_bytes(data[: len(data) // 2])
    out["truncated ros1"] = tmp_path / "truncated.bag"
    (tmp_path / "magic.bag").write_bytes(b"#NOTABAG V9\n" + data[12:])
    out["bad magic"] = tmp_path / "magic.bag"
    (tmp_path / "empty.bag").write_bytes(b"")
    out["empty file"] = tmp_path / "empty.bag"
    rng = np.random.default_rng(0)
    (tmp_path / "noise.bag").write_bytes(rng.integers(0, 256, 5000, dtype=np.uint8).tobytes())
    out["random bytes"] = tmp_path / "noise.bag"
    good2 = write_image_bag(tmp_path / "good2", culane_frames(3), fmt="ros2")
    trunc2 = tmp_path / "trunc2"
    shutil.copytree(good2, trunc2)
    db = next(trunc2.glob("*.db3"))
    raw = db.read_bytes()
    db.write_bytes(raw[: len(raw) // 3])
    out["truncated ros2 sqlite3"] = trunc2
    good3 = write_image_bag(tmp_path / "good3", culane_frames(3), fmt="ros2", storage="mcap")
    mcap = next(good3.glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    out["truncated ros2 mcap"] = good3
    (tmp_path / "nometa").mkdir()
    out["folder without metadata"] = tmp_path / "nometa"
    out["missing path"] = tmp_path / "nope.bag"
    return out


def test_corrupt_and_truncated_bags_raise_input_error_naming_the_file(tmp_path):
    for what, path in corrupt_variants(tmp_path).items():
        with pytest.raises(InputError) as err:
            list(iter_bag_images(path))
        assert path.name in str(err.value), what
        with pytest.raises(InputError):
            bag_info(path)


def test_corruption_mid_bag_is_reported_at_that_message(tmp_path):
    data = bytearray(write_image_bag(tmp_path / "g.bag", culane_frames(3)).read_bytes())
    # ROS1 message records carry the header field "op=\x02"; damage the second one's header
    second = data.index(b"op=\x02", data.index(b"op=\x02") + 1)
    data[second + 20: second + 60] = b"\xff" * 40
    (tmp_path / "bad.bag").write_bytes(bytes(data))
    frames = iter_bag_images(tmp_path / "bad.bag")
    assert next(frames).index == 0
    with pytest.raises(InputError, match=r"bad\.bag.*message 1.*corrupt"):
        next(frames)


def test_failed_write_leaves_nothing_behind(tmp_path):
    frames = culane_frames(2)

    def broken():
        yield frames[0]
        raise RuntimeError("camera unplugged")

    for fmt, name in [("ros1", "x.bag"), ("ros2", "x")]:
        with pytest.raises(RuntimeError):
            write_image_bag(tmp_path / name, broken(), fmt=fmt)
        assert list(tmp_path.iterdir()) == []


def test_bag_info_and_cli(tmp_path, capsys):
    frames = culane_frames(4)
    with ImageBagWriter(tmp_path / "multi", fmt="ros2", storage="mcap") as bag:
        for i, f in enumerate(frames):
            bag.write("/camera/image_raw", f, 1_000_000_000 + i * 100_000_000, "cam")
            if i % 2 == 0:
                bag.write("/mono", f, 1_000_000_000 + i * 100_000_000, "cam",
                          encoding="mono8")
    info = bag_info(tmp_path / "multi")
    assert info["format"] == "ros2-mcap" and info["messages"] == 6
    assert abs(info["duration_s"] - 0.3) < 1e-3
    by_topic = {t["topic"]: t for t in info["topics"]}
    assert by_topic["/camera/image_raw"] == {
        "topic": "/camera/image_raw", "type": "sensor_msgs/msg/Image", "count": 4,
        "width": 328, "height": 118, "encoding": "bgr8"}
    assert by_topic["/mono"]["count"] == 2 and by_topic["/mono"]["encoding"] == "mono8"

    with ImageBagWriter(tmp_path / "jpeg_junk.bag") as bag:
        msg = bag.typestore.types["sensor_msgs/msg/CompressedImage"](
            header=bag._header(1, "cam"), format="jpeg", data=np.arange(50, dtype=np.uint8))
        bag.write_raw("/cam/compressed", msg, "sensor_msgs/msg/CompressedImage", 1)
        bag.write("/cam/raw", frames[0], 1, "cam")
    junk = {t["topic"]: t for t in bag_info(tmp_path / "jpeg_junk.bag")["topics"]}
    assert "cannot decode compressed image" in junk["/cam/compressed"]["error"]
    assert junk["/cam/raw"]["width"] == 328

    write_image_bag(tmp_path / "b.bag", frames[:2])
    (tmp_path / "broken.bag").write_bytes(b"garbage")
    rc = main(["info", str(tmp_path / "multi"), str(tmp_path / "b.bag"),
               str(tmp_path / "broken.bag")])
    out, err = capsys.readouterr()
    assert rc == 1
    assert "/camera/image_raw" in out and "328x118 bgr8" in out and "b.bag" in out
    assert "broken.bag" in err
    assert main(["info", "--json", str(tmp_path / "b.bag")]) == 0
    assert json.loads(capsys.readouterr().out)["topics"][0]["count"] == 2


ROSBAG_PY = Path("/usr/bin/python3")


def debian_rosbag() -> None:
    probe = subprocess.run([str(ROSBAG_PY), "-c", "import rosbag"], capture_output=True) \
        if ROSBAG_PY.exists() else None
    if probe is None or probe.returncode != 0:
        pytest.skip("Debian's rosbag is not installed (apt-get install -y ros-core "
                    "python3-rosbag)")


def test_debian_rosbag_reads_our_ros1_bag(tmp_path):
    debian_rosbag()
    frames = culane_frames(3)
    path = write_image_bag(tmp_path / "deb.bag", frames, topic="/camera/image_raw",
                           frame_id="cam0", start_ns=1_700_000_000_250_000_000)
    if shutil.which("rosbag"):
        res = subprocess.run(["rosbag", "info", str(path)], capture_output=True, text=True)
        assert res.returncode == 0, res.stderr
        assert "sensor_msgs/Image" in res.stdout and "3 msgs" in res.stdout
    script = (
        "import sys, rosbag\n"
        "b = rosbag.Bag(sys.argv[1])\n"
        "for topic, m, t in b.read_messages():\n"
        "    print(topic, m.header.stamp.to_nsec(), m.header.frame_id, m.encoding, m.width,"
        " m.height, m.step, len(m.data))\n")
    res = subprocess.run([str(ROSBAG_PY), "-c", script, str(path)], capture_output=True,
                         text=True)
    assert res.returncode == 0, res.stderr
    rows = [line.split() for line in res.stdout.splitlines()]
    assert len(rows) == 3
    for i, row in enumerate(rows):
        assert row == ["/camera/image_raw", str(1_700_000_000_250_000_000 + i * 100_000_000),
                       "cam0", "bgr8", "328", "118", str(328 * 3), str(328 * 3 * 118)]


def test_ros1_image_definitions_match_noetic():
    # the small ROS1 store must give the md5 sums and definitions that ROS tools check
    from rosbags.typesys import Stores, get_typestore

    from lanetorch.io.rosbag import COMPRESSED_TYPE, IMAGE_TYPE, _typestore

    ours, noetic = _typestore("ros1"), get_typestore(Stores.ROS1_NOETIC)
    for name in (IMAGE_TYPE, COMPRESSED_TYPE, "std_msgs/msg/Header"):
        assert ours.generate_msgdef(name) == noetic.generate_msgdef(name)
    assert ours.generate_msgdef(IMAGE_TYPE)[1] == "060021388200f6f0f447d0fcd9c64743"
