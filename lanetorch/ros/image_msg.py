"""``sensor_msgs/Image`` and ``CompressedImage`` <-> numpy without cv_bridge, ROS 1 or ROS 2.

Decoding reuses the bag reader's decoders (:func:`lanetorch.io.rosbag.image_to_bgr`, which
checks the encoding and that ``len(data) == height * step``, and
:func:`lanetorch.io.rosbag.compressed_to_bgr`). A rospy message has the same fields as a bag
message with ``data`` as ``bytes``; an rclpy message has them with ``data`` as
``array.array('B')``; both are read through the buffer protocol without a copy. The headers
differ only in the stamp (ROS 1 ``secs`` / ``nsecs``, ROS 2 ``sec`` / ``nanosec``) and in
``seq``, which ROS 2 has not.
"""

from __future__ import annotations

import numpy as np

from lanetorch.io.rosbag import ENCODINGS, compressed_to_bgr, image_to_bgr


def is_compressed(msg) -> bool:
    """True for a ``sensor_msgs/CompressedImage`` (it has ``format``, not ``encoding``)."""
    return hasattr(msg, "format") and not hasattr(msg, "encoding")


class _CompressedView:
    """A CompressedImage whose ``data`` numpy reads (rospy's ``bytes`` too)."""

    def __init__(self, msg):
        self.format = msg.format
        self.data = np.frombuffer(msg.data, dtype=np.uint8)


def decode_bgr(msg, where: str) -> np.ndarray:
    """(H, W, 3) uint8 BGR of an Image or CompressedImage message; :class:`InputError` when
    it is malformed."""
    if is_compressed(msg):
        return compressed_to_bgr(_CompressedView(msg), where)
    return image_to_bgr(msg, where)


def problem_kind(msg) -> str:
    """What is wrong with a message ``decode_bgr`` rejected, coarse enough to log it once.

    Every unknown encoding is its own kind; all geometry problems (empty image, step smaller
    than a row, data length not height * step) are one kind, because their numbers change
    from message to message; an undecodable CompressedImage is one kind per ``format``.
    """
    if is_compressed(msg):
        return f"undecodable compressed image (format {msg.format!r})"
    enc = getattr(msg, "encoding", None)
    if enc not in ENCODINGS:
        return f"unknown encoding {enc!r}"
    return "image size, step and data length disagree"


def bgr8_image(image_cls, bgr: np.ndarray, header):
    """A ``sensor_msgs/Image`` (of class ``image_cls``) carrying ``bgr`` as bgr8 with ``header``.

    ``bgr``: (H, W, 3) uint8. The row step is exactly ``3 * W`` (no padding). ``data`` is
    given as ``bytes``, which both rospy and rclpy take as they are (rclpy copies bytes into
    its array in ~5 ms for 1242x375; a numpy array would take it ~0.1 s).
    """
    if bgr.ndim != 3 or bgr.shape[2] != 3 or bgr.dtype != np.uint8:
        raise ValueError(f"expected an (H, W, 3) uint8 BGR image, got {bgr.shape} {bgr.dtype}")
    height, width = bgr.shape[:2]
    return image_cls(header=header, height=height, width=width, encoding="bgr8",
                     is_bigendian=0, step=3 * width,
                     data=np.ascontiguousarray(bgr).tobytes())


def stamp_ns(header) -> int:
    """A header's stamp in nanoseconds: rospy's Time (``secs`` / ``nsecs``) or ROS 2's
    ``builtin_interfaces/Time`` (``sec`` / ``nanosec``)."""
    stamp = header.stamp
    if hasattr(stamp, "sec"):
        return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
    return int(stamp.secs) * 1_000_000_000 + int(stamp.nsecs)


def describe(msg, source: str) -> str:
    """``where`` of a message in log lines: its ``header.seq`` (ROS 1) or its stamp (ROS 2)."""
    header = getattr(msg, "header", None)
    seq = getattr(header, "seq", None)
    if seq is not None:
        return f"{source}: message seq {seq}"
    try:
        return f"{source}: message stamped {stamp_ns(header)} ns"
    except (AttributeError, TypeError, ValueError):
        return f"{source}: message"

