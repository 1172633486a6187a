"""ROS bags in and out: ``sensor_msgs/Image`` / ``CompressedImage`` frames through ``rosbags``.

Reading streams one message at a time (memory stays flat however long the bag); ROS1 ``.bag``
files are read with ``rosbags``' ROS1 reader, ROS2 bag folders (sqlite3 or mcap) with its
AnyReader.
Writing goes to a temporary name that is renamed onto the target when the bag is complete.
Every problem with a bag raises :class:`lanetorch.errors.InputError` naming the file.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import sys
import tempfile
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from struct import error as struct_error

import cv2
import numpy as np
from rosbags.typesys import Stores, get_typestore

from lanetorch.errors import InputError
from lanetorch.io.atomic import AtomicGroup, atomic_path, process_tag

IMAGE_TYPE = "sensor_msgs/msg/Image"
COMPRESSED_TYPE = "sensor_msgs/msg/CompressedImage"
IMAGE_TYPES = (IMAGE_TYPE, COMPRESSED_TYPE)
DEFAULT_TOPIC = "camera/image_raw"

# encoding -> (channels, numpy dtype, OpenCV conversion to BGR or None).
# ROS names Bayer patterns by the top-left 2x2 block, OpenCV by the block starting at (1, 1):
# the pairing below is cv_bridge's.
ENCODINGS: dict[str, tuple[int, str, int | None]] = {
    "bgr8": (3, "u1", None),
    "rgb8": (3, "u1", cv2.COLOR_RGB2BGR),
    "bgra8": (4, "u1", cv2.COLOR_BGRA2BGR),
    "rgba8": (4, "u1", cv2.COLOR_RGBA2BGR),
    "mono8": (1, "u1", cv2.COLOR_GRAY2BGR),
    "8UC1": (1, "u1", cv2.COLOR_GRAY2BGR),
    "8UC3": (3, "u1", None),
    "mono16": (1, "u2", cv2.COLOR_GRAY2BGR),
    "16UC1": (1, "u2", cv2.COLOR_GRAY2BGR),
    "bayer_rggb8": (1, "u1", cv2.COLOR_BayerBG2BGR),
    "bayer_bggr8": (1, "u1", cv2.COLOR_BayerRG2BGR),
    "bayer_gbrg8": (1, "u1", cv2.COLOR_BayerGR2BGR),
    "bayer_grbg8": (1, "u1", cv2.COLOR_BayerGB2BGR),
}

# Channel of each position of the 2x2 Bayer block (row-major), as BGR indices.
_BAYER_LAYOUT = {"rggb": (2, 1, 1, 0), "bggr": (0, 1, 1, 2), "gbrg": (1, 0, 2, 1),
                 "grbg": (1, 2, 0, 1)}

_TYPESTORES: dict[str, object] = {}


# The ROS1 definitions of the image messages, as Noetic ships them (the same text gives the
# same md5 sums: 060021388200f6f0f447d0fcd9c64743 for Image); a store of just these takes
# milliseconds to build, Noetic's whole store (~165 message classes) up to 0.2 s.
_ROS1_HEADER_DEF = "MSG: std_msgs/Header\nuint32 seq\ntime stamp\nstring frame_id\n"
_ROS1_SEPARATOR = "=" * 80 + "\n"
_ROS1_DEFS = {
    IMAGE_TYPE: "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\n"
                "uint8 is_bigendian\nuint32 step\nuint8[] data\n",
    COMPRESSED_TYPE: "std_msgs/Header header\nstring format\nuint8[] data\n",
}


def _typestore(fmt: str):
    """ROS1: a store of the image messages (and Header, Time); ROS2: Humble's. Cached."""
    if fmt not in _TYPESTORES:
        if fmt == "ros1":
            from rosbags.typesys import get_types_from_msg

            types: dict = {}
            for name, text in _ROS1_DEFS.items():
                types.update(get_types_from_msg(text + _ROS1_SEPARATOR + _ROS1_HEADER_DEF,
                                                name))
            store = get_typestore(Stores.EMPTY)
            store.register(types)
            _TYPESTORES[fmt] = store
        else:
            _TYPESTORES[fmt] = get_typestore(Stores.ROS2_HUMBLE)
    return _TYPESTORES[fmt]


@dataclass(frozen=True)
class BagFrame:
    """One image of a bag: ``bgr`` is (H, W, 3) uint8; ``stamp_ns`` is the header stamp."""

    index: int
    stamp_ns: int
    frame_id: str
    bgr: np.ndarray
    bag_time_ns: int = 0


def _norm_topic(topic: str) -> str:
    return topic.strip("/")


def _is_ros1(path: Path) -> bool:
    return path.suffix.lower() == ".bag"


def _bag_path(path: str | Path) -> Path:
    """The path AnyReader wants: a ROS2 bag is its folder, even if given its .db3/.mcap file.
    Anything that is not a bag is refused here, by name."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such bag file or folder")
    if path.is_dir():
        if not (path / "metadata.yaml").exists():
            raise InputError(f"{path}: not a ROS2 bag folder (no metadata.yaml)")
        return path
    if path.suffix.lower() in (".db3", ".mcap"):
        if (path.parent / "metadata.yaml").exists():
            return path.parent
        raise InputError(f"{path}: a ROS2 bag file without the metadata.yaml beside it")
    if not _is_ros1(path):
        raise InputError(f"{path}: not a ROS bag (expected a ROS1 .bag file or a ROS2 bag "
                         "folder)")
    if not path.is_file():
        raise InputError(f"{path}: not a regular file")
    return path


def _bag_typestore(connections):
    """A typestore with the image types as a ROS1 bag defines them (the standard ones if
    it does not)."""
    from rosbags.interfaces import MessageDefinitionFormat
    from rosbags.typesys import get_types_from_msg

    types: dict = {}
    for conn in connections:
        if conn.msgtype in IMAGE_TYPES and conn.msgdef.format == MessageDefinitionFormat.MSG \
                and conn.msgdef.data:
            types.update(get_types_from_msg(conn.msgdef.data, conn.msgtype))
    if not types:
        return _typestore("ros1")
    store = get_typestore(Stores.EMPTY)
    store.register(types)
    return store


def _default_typestore(path: Path):
    return _typestore("ros1" if _is_ros1(path) else "ros2")


class _Ros1Reader:
    """rosbags' ROS1 reader with AnyReader's ``deserialize``: a ROS1 bag is read without
    importing the ROS2 reader stack (~0.1 s, mostly its YAML parser), and its image types
    come from the bag's own definitions, as AnyReader does."""

    def __init__(self, path: Path):
        from rosbags.rosbag1 import Reader

        self._reader = Reader(path)
        self._typestore = None

    def open(self) -> None:
        self._reader.open()

    def close(self) -> None:
        self._reader.close()

    def deserialize(self, rawdata, msgtype: str):
        if self._typestore is None:
            self._typestore = _bag_typestore(self._reader.connections)
        return self._typestore.deserialize_ros1(rawdata, msgtype)

    def __getattr__(self, name: str):  # connections, messages, topics, counts, times
        return getattr(self._reader, name)


def _reader_problem(exc: BaseException) -> str:
    """What the bag library said, in words where it said nothing (a bare assertion)."""
    text = " ".join(str(exc).split())
    if isinstance(exc, (AssertionError, IndexError, KeyError, struct_error)) or not text:
        detail = f": {text}" if text else ""
        return (f"damaged data where a record was expected ({type(exc).__name__}{detail} in "
                "the bag reader)")
    return f"{type(exc).__name__}: {text[:300]}"


@contextlib.contextmanager
def _open_reader(path: Path) -> Iterator:
    """A bag reader (AnyReader's interface) that turns every library error into an
    InputError naming the file."""
    if _is_ros1(path):
        reader = _Ros1Reader(path)
    else:
        from rosbags.highlevel import AnyReader

        reader = AnyReader([path], default_typestore=_default_typestore(path))
    try:
        reader.open()
    except Exception as exc:
        raise InputError(f"{path}: cannot read bag, it looks truncated or corrupt "
                         f"({_reader_problem(exc)})") from exc
    try:
        yield reader
    finally:
        with contextlib.suppress(Exception):
            reader.close()


def _image_topics(reader) -> list[str]:
    return sorted({c.topic for c in reader.connections if c.msgtype in IMAGE_TYPES})


def _topic_connections(reader, path: Path, topic: str):
    want = _norm_topic(topic)
    conns = [c for c in reader.connections if _norm_topic(c.topic) == want]
    if not conns:
        have = _image_topics(reader)
        listing = ", ".join(have) if have else "none"
        raise InputError(f"{path}: no topic {topic!r}; image topics in this bag: {listing} "
                         "(choose one with --topic)")
    bad = [c for c in conns if c.msgtype not in IMAGE_TYPES]
    if bad:
        raise InputError(f"{path}: topic {topic!r} carries {bad[0].msgtype}, "
                         f"not {IMAGE_TYPE} or {COMPRESSED_TYPE}")
    return conns


def _stamp_ns(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def image_to_bgr(msg, where: str, writable: bool = True) -> np.ndarray:
    """Decode a deserialized ``sensor_msgs/Image`` into (H, W, 3) uint8 BGR.

    ``where`` names the bag and message in error messages. ``writable=False`` may return
    a read-only view of the message's bytes instead of a copy (bgr8 needs no conversion).
    """
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    data = msg.data
    if height == 0 or width == 0 or len(data) == 0:
        raise InputError(f"{where}: empty image message ({width}x{height}, "
                         f"{len(data)} data bytes)")
    enc = msg.encoding
    if enc not in ENCODINGS:
        raise InputError(f"{where}: unknown image encoding {enc!r}; supported: "
                         f"{', '.join(ENCODINGS)}")
    channels, kind, conversion = ENCODINGS[enc]
    itemsize = 2 if kind == "u2" else 1
    row_bytes = width * channels * itemsize
    if step < row_bytes:
        raise InputError(f"{where}: step {step} is smaller than width*bytes per pixel "
                         f"{row_bytes} ({enc}, width {width})")
    if len(data) != height * step:
        raise InputError(f"{where}: data length {len(data)} does not match height*step "
                         f"{height}*{step} = {height * step}")
    buf = np.frombuffer(data, dtype=np.uint8).reshape(height, step)[:, :row_bytes]
    if itemsize == 2:
        dtype = np.dtype(">u2" if msg.is_bigendian else "<u2")
        img16 = np.ascontiguousarray(buf).view(dtype).reshape(height, width)
        img = (img16 >> 8).astype(np.uint8)  # keep the 8 most significant bits
    else:
        img = np.ascontiguousarray(buf).reshape(height, width, channels) if channels > 1 \
            else np.ascontiguousarray(buf).reshape(height, width)
    if conversion is None:
        return img if img.flags.writeable or not writable else img.copy()
    return cv2.cvtColor(img, conversion)


def compressed_to_bgr(msg, where: str) -> np.ndarray:
    """Decode a ``sensor_msgs/CompressedImage`` (jpeg or png) into (H, W, 3) uint8 BGR."""
    data = np.asarray(msg.data, dtype=np.uint8)
    if data.size == 0:
        raise InputError(f"{where}: empty compressed image message (format {msg.format!r})")
    img = cv2.imdecode(data, cv2.IMREAD_COLOR)
    if img is None:
        raise InputError(f"{where}: cannot decode compressed image (format {msg.format!r}, "
                         f"{data.size} bytes); jpeg and png are supported")
    return img


class BagImages:
    """The images of one topic of a bag, streamed in bag order.

    ``len()`` is the message count from the bag's index (no decoding). Iterating yields
    :class:`BagFrame`; with ``same_size`` a frame whose size differs from the first raises;
    with ``writable=False`` frames may be read-only views of the messages (no copy).

    Example:
        >>> for f in BagImages("drive.bag"):  # doctest: +SKIP
        ...     print(f.index, f.stamp_ns, f.bgr.shape)
    """

    def __init__(self, path: str | Path, topic: str = DEFAULT_TOPIC, same_size: bool = True,
                 writable: bool = True):
        self.path = _bag_path(path)
        self.topic = topic
        self.same_size = same_size
        self.writable = writable  # False: frames may be read-only views (no copy)
        with _open_reader(self.path) as reader:
            conns = _topic_connections(reader, self.path, topic)
            self._count = sum(c.msgcount for c in conns)

    def __len__(self) -> int:
        return self._count

    def __iter__(self) -> Iterator[BagFrame]:
        path = self.path
        with _open_reader(path) as reader:
            conns = _topic_connections(reader, path, self.topic)
            first_size: tuple[int, int] | None = None
            index = 0
            messages = reader.messages(connections=conns)
            while True:
                where = f"{path}: topic {self.topic!r} message {index}"
                try:
                    item = next(messages, None)
                    if item is None:
                        return
                    conn, bag_time_ns, raw = item
                    msg = reader.deserialize(raw, conn.msgtype)
                except Exception as exc:
                    raise InputError(f"{where}: cannot read, the bag looks truncated or corrupt "
                                     f"({_reader_problem(exc)})") from exc
                if conn.msgtype == COMPRESSED_TYPE:
                    bgr = compressed_to_bgr(msg, where)
                else:
                    bgr = image_to_bgr(msg, where, self.writable)
                size = (bgr.shape[1], bgr.shape[0])
                if first_size is None:
                    first_size = size
                elif self.same_size and size != first_size:
                    raise InputError(f"{where}: frame size changed mid-bag from "
                                     f"{first_size[0]}x{first_size[1]} to {size[0]}x{size[1]}")
                yield BagFrame(index, _stamp_ns(msg.header), str(msg.header.frame_id), bgr,
                               int(bag_time_ns))
                index += 1


def iter_bag_images(path: str | Path, topic: str = DEFAULT_TOPIC,
                    same_size: bool = True) -> Iterator[BagFrame]:
    """Stream the images of ``topic`` (leading slash optional) as :class:`BagFrame`."""
    return iter(BagImages(path, topic, same_size))


def bag_info(path: str | Path) -> dict:
    """Summary of a bag: topics, message types, counts, duration, image size and encoding.

    Image size and encoding come from each image topic's first message (``error`` instead
    when that message cannot be decoded).
    """
    path = _bag_path(path)
    with _open_reader(path) as reader:
        topics = []
        for name, info in sorted(reader.topics.items()):
            entry = {"topic": name, "type": info.msgtype, "count": info.msgcount}
            if info.msgtype in IMAGE_TYPES and info.msgcount:
                try:
                    entry.update(_first_image_info(reader, path, info.connections, name))
                except InputError as exc:  # still show the rest of the bag
                    entry["error"] = str(exc)
            topics.append(entry)
        count = reader.message_count
        start, end = (reader.start_time, reader.end_time) if count else (0, 0)
    storage = "ros1" if _is_ros1(path) else (
        "ros2-mcap" if any(path.glob("*.mcap")) else "ros2-sqlite3")
    return {"path": str(path), "format": storage, "messages": count,
            "start_ns": start, "end_ns": end, "duration_s": (end - start) / 1e9,
            "topics": topics}


def _first_image_info(reader, path: Path, conns, topic: str) -> dict:
    where = f"{path}: topic {topic!r} message 0"
    try:
        conn, _, raw = next(reader.messages(connections=conns))
        msg = reader.deserialize(raw, conn.msgtype)
    except Exception as exc:
        raise InputError(f"{where}: cannot read, the bag looks truncated or corrupt "
                         f"({_reader_problem(exc)})") from exc
    if conn.msgtype == COMPRESSED_TYPE:
        bgr = compressed_to_bgr(msg, where)
        return {"width": bgr.shape[1], "height": bgr.shape[0], "encoding": msg.format}
    return {"width": int(msg.width), "height": int(msg.height), "encoding": msg.encoding}


# --------------------------------------------------------------------------------- writing

def bgr_to_encoding(bgr: np.ndarray, encoding: str) -> np.ndarray:
    """(H, W, 3) uint8 BGR -> the pixel array of ``encoding`` ((H, W, C) or (H, W))."""
    if encoding in ("bgr8", "8UC3"):
        return bgr
    if encoding == "rgb8":
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    if encoding == "bgra8":
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2BGRA)
    if encoding == "rgba8":
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGBA)
    if encoding in ("mono8", "8UC1"):
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    if encoding in ("mono16", "16UC1"):
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY).astype(np.uint16) * 257
    if encoding.startswith("bayer_") and encoding[6:10] in _BAYER_LAYOUT:
        layout = _BAYER_LAYOUT[encoding[6:10]]
        out = np.empty(bgr.shape[:2], np.uint8)
        for k, ch in enumerate(layout):
            dy, dx = divmod(k, 2)
            out[dy::2, dx::2] = bgr[dy::2, dx::2, ch]
        return out
    raise ValueError(f"cannot write image encoding {encoding!r}; supported: "
                     f"{', '.join(ENCODINGS)}")


class ImageBagWriter:
    """Write image messages to a ROS1 ``.bag`` or a ROS2 bag folder, atomically.

    ``fmt``: "ros1" (the path must end in .bag) or "ros2" (``storage`` "sqlite3" or "mcap");
    ``None`` picks ros1 for a .bag path. Messages go to disk as they are written; the bag
    appears under its name only when the ``with`` block ends without an error.

    Example:
        >>> with ImageBagWriter("out.bag") as w:  # doctest: +SKIP
        ...     w.write("lane_detection/annotate", bgr, stamp_ns, "camera")
    """

    def __init__(self, path: str | Path, fmt: str | None = None, storage: str = "sqlite3",
                 group: AtomicGroup | None = None):
        self.path = Path(path)
        self.group = group  # ROS1: the rename is the group's (all outputs or none)
        self.fmt = fmt or ("ros1" if _is_ros1(self.path) else "ros2")
        if self.fmt not in ("ros1", "ros2"):
            raise ValueError(f"bag format must be 'ros1' or 'ros2', not {self.fmt!r}")
        if self.fmt == "ros1" and not _is_ros1(self.path):
            raise ValueError(f"{self.path}: a ROS1 bag's name must end in .bag")
        if self.fmt == "ros2" and _is_ros1(self.path):
            raise ValueError(f"{self.path}: a ROS2 bag is a folder; do not name it .bag")
        if storage not in ("sqlite3", "mcap"):
            raise ValueError(f"ROS2 storage must be 'sqlite3' or 'mcap', not {storage!r}")
        self.storage = storage
        self.typestore = _typestore(self.fmt)
        self._conns: dict[tuple[str, str], object] = {}
        self._stack: contextlib.ExitStack | None = None
        self._writer = None
        self._seq = 0

    def __enter__(self) -> ImageBagWriter:
        self._stack = contextlib.ExitStack()
        try:
            tmp = self._stack.enter_context(self._temp_target())
            if self.fmt == "ros1":
                from rosbags.rosbag1 import Writer as Writer1

                self._writer = Writer1(tmp)
            else:
                from rosbags.rosbag2 import StoragePlugin
                from rosbags.rosbag2 import Writer as Writer2

                plugin = StoragePlugin.MCAP if self.storage == "mcap" else StoragePlugin.SQLITE3
                self._writer = Writer2(tmp, version=9, storage_plugin=plugin)
            self._writer.open()
        except BaseException:
            self._stack.close()
            raise
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        assert self._stack is not None and self._writer is not None
        stack = self._stack
        try:
            if exc_type is None:
                self._writer.close()
            else:
                with contextlib.suppress(Exception):
                    self._writer.abort()
        except BaseException as close_exc:
            stack.__exit__(type(close_exc), close_exc, close_exc.__traceback__)
            raise
        stack.__exit__(exc_type, exc, tb)

    @contextlib.contextmanager
    def _temp_target(self) -> Iterator[Path]:
        if self.fmt == "ros1":
            if self.group is not None:
                tmp = self.group.path(self.path)
                tmp.unlink()  # rosbags' writer refuses to overwrite the placeholder
                yield tmp
                return
            with atomic_path(self.path) as tmp:
                tmp.unlink()  # rosbags' writer refuses to overwrite the placeholder
                yield tmp
            return
        # A ROS2 bag is a folder whose files are named after it: build it as TMP/<name>, then
        # move it into place.
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp_dir = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.{process_tag()}.",
                                        suffix=".tmp", dir=self.path.parent))
        try:
            inner = tmp_dir / self.path.name
            yield inner
            if self.path.exists():
                old = tmp_dir / "old"
                os.replace(self.path, old)
            os.replace(inner, self.path)
        finally:
            shutil.rmtree(tmp_dir, ignore_errors=True)

    def _connection(self, topic: str, msgtype: str):
        key = (topic, msgtype)
        if key not in self._conns:
            self._conns[key] = self._writer.add_connection(topic, msgtype,
                                                           typestore=self.typestore)
        return self._conns[key]

    def _header(self, stamp_ns: int, frame_id: str):
        types = self.typestore.types
        stamp = types["builtin_interfaces/msg/Time"](sec=int(stamp_ns // 1_000_000_000),
                                                     nanosec=int(stamp_ns % 1_000_000_000))
        if self.fmt == "ros1":
            self._seq += 1
            return types["std_msgs/msg/Header"](seq=self._seq, stamp=stamp, frame_id=frame_id)
        return types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id)

    def _put(self, topic: str, msg, msgtype: str, stamp_ns: int) -> None:
        data = (self.typestore.serialize_ros1(msg, msgtype) if self.fmt == "ros1"
                else self.typestore.serialize_cdr(msg, msgtype))
        self._writer.write(self._connection(topic, msgtype), int(stamp_ns), data)

    def write(self, topic: str, bgr: np.ndarray, stamp_ns: int, frame_id: str = "camera",
              encoding: str = "bgr8", row_padding_bytes: int = 0,
              header_stamp_ns: int | None = None) -> None:
        """Write one (H, W, 3) uint8 BGR frame as ``sensor_msgs/Image`` in ``encoding``.

        ``stamp_ns`` is the bag's record time and, unless ``header_stamp_ns`` is given, the
        header stamp. ``row_padding_bytes`` pads each row (``step`` > width * bytes per pixel).
        """
        if bgr.ndim != 3 or bgr.shape[2] != 3 or bgr.dtype != np.uint8:
            raise ValueError(f"expected an (H, W, 3) uint8 BGR frame, got {bgr.shape} "
                             f"{bgr.dtype}")
        pixels = np.ascontiguousarray(bgr_to_encoding(bgr, encoding))
        height, width = pixels.shape[:2]
        is_big = int(pixels.dtype.itemsize > 1 and sys.byteorder == "big")
        rows = pixels.view(np.uint8).reshape(height, -1)
        if row_padding_bytes:
            rows = np.concatenate([rows, np.zeros((height, row_padding_bytes), np.uint8)],
                                  axis=1)
        types = self.typestore.types
        header = self._header(stamp_ns if header_stamp_ns is None else header_stamp_ns,
                              frame_id)
        msg = types[IMAGE_TYPE](header=header, height=height,
                                width=width, encoding=encoding, is_bigendian=is_big,
                                step=rows.shape[1], data=rows.reshape(-1))
        self._put(topic, msg, IMAGE_TYPE, stamp_ns)

    def write_compressed(self, topic: str, bgr: np.ndarray, stamp_ns: int,
                         frame_id: str = "camera", fmt: str = "jpeg") -> None:
        """Write one BGR frame as ``sensor_msgs/CompressedImage`` (``fmt`` jpeg or png)."""
        ext = {"jpeg": ".jpg", "jpg": ".jpg", "png": ".png"}.get(fmt)
        if ext is None:
            raise ValueError(f"compressed format must be jpeg or png, not {fmt!r}")
        ok, buf = cv2.imencode(ext, bgr)
        if not ok:
            raise ValueError(f"cannot encode a {bgr.shape} frame as {fmt}")
        msg = self.typestore.types[COMPRESSED_TYPE](
            header=self._header(stamp_ns, frame_id), format=f"bgr8; {fmt} compressed bgr8",
            data=buf.reshape(-1))
        self._put(topic, msg, COMPRESSED_TYPE, stamp_ns)

    def write_raw(self, topic: str, msg, msgtype: str, stamp_ns: int) -> None:
        """Write an already-built message of ``msgtype`` (for tests of odd messages)."""
        self._put(topic, msg, msgtype, stamp_ns)


def write_image_bag(path: str | Path, frames_bgr: Iterable[np.ndarray],
                    topic: str = DEFAULT_TOPIC, rate_hz: float = 10.0, frame_id: str = "camera",
                    fmt: str | None = None, encoding: str = "bgr8",
                    start_ns: int = 1_700_000_000_000_000_000, storage: str = "sqlite3",
                    row_padding_bytes: int = 0, compressed: str | None = None) -> Path:
    """Write (H, W, 3) uint8 BGR frames as one image topic at ``rate_hz``; returns ``path``.

    ``fmt`` "ros1" (.bag file) or "ros2" (folder; ``storage`` sqlite3 or mcap), ``None``
    picks by the suffix. ``compressed`` "jpeg"/"png" writes ``sensor_msgs/CompressedImage``
    instead. Frame ``i`` is stamped ``start_ns + i / rate_hz`` seconds.
    """
    period_ns = round(1e9 / rate_hz)
    with ImageBagWriter(path, fmt, storage) as bag:
        for i, bgr in enumerate(frames_bgr):
            stamp = start_ns + i * period_ns
            if compressed:
                bag.write_compressed(topic, bgr, stamp, frame_id, compressed)
            else:
                bag.write(topic, bgr, stamp, frame_id, encoding, row_padding_bytes)
    return Path(path)
