"""The four outputs of one bag, written by a second process.

:class:`BagOutputs` takes, frame by frame, the annotated picture, the bird's-eye picture,
the ``lanes.jsonl`` line and the stamps, and writes into its folder ``annotated.mp4``,
``birdseye.mp4``, ``lanes.jsonl`` and ``annotated.bag`` (ROS1, topics
``lane_detection/annotate`` and ``lane_detection/birdseye``, bgr8, the input's header stamp
and frame_id).

Why a process: encoding two videos and serialising two images per frame cost about as
much CPU as detecting the lanes. On a thread of the detecting process they compete with
it for the GIL; in a second process they run beside it on the other core. The writer is
a fresh interpreter (``python -m lanetorch.io.bag_outputs``, not ``multiprocessing``,
which would re-run the caller's script) that imports only OpenCV, NumPy and rosbags.
Pictures travel through a ring of slots in an anonymous shared mapping (one copy, no
pickling, nothing left in ``/dev/shm`` whatever happens); a slot is reused only once the
writer has finished with it, so memory stays flat however long the bag. Where no process
can be started, the same writing runs on a thread.

Each file is written under a temporary name and renamed when the ``with`` block ends
without an error; after an error (in the caller or in the writer) none of the four is
left behind, not even half-written.

Example:
    >>> with BagOutputs("out", fps=10.0, annotated_shape=(375, 1242, 3),
    ...                 birdseye_shape=(600, 400, 3)) as outputs:  # doctest: +SKIP
    ...     outputs.write(annotated_bgr, birdseye_bgr, json_line, log_ns, "camera", stamp_ns)
"""

from __future__ import annotations

import contextlib
import mmap
import os
import socket
import subprocess
import sys
import tempfile
from multiprocessing.connection import Connection
from pathlib import Path

import numpy as np

from lanetorch.io.atomic import atomic_path

ANNOTATE_TOPIC = "lane_detection/annotate"
BIRDSEYE_TOPIC = "lane_detection/birdseye"
OUTPUT_FILES = ("annotated.mp4", "birdseye.mp4", "lanes.jsonl", "annotated.bag")
# the ring is sized so the writer's start-up (a fresh interpreter, ~0.3 s) is absorbed
RING_BYTES = 64 * 2**20
MIN_SLOTS, MAX_SLOTS = 4, 32
# how long to wait for the writer before checking that it is still alive
POLL_S = 1.0


class OutputError(RuntimeError):
    """The outputs could not be written (disk full, the writer process died, ...)."""


class _Files:
    """The four output files of one bag, opened in a ``with`` block, written in order."""

    def __init__(self, out_dir: Path, fps: float):
        self.out_dir, self.fps = Path(out_dir), float(fps)

    def __enter__(self) -> _Files:
        from lanetorch.io.rosbag import ImageBagWriter
        from lanetorch.io.video import VideoWriter

        out = self.out_dir
        self._stack = contextlib.ExitStack()
        try:
            self._annotated = self._stack.enter_context(
                VideoWriter(out / "annotated.mp4", self.fps))
            self._birdseye = self._stack.enter_context(VideoWriter(out / "birdseye.mp4",
                                                                   self.fps))
            jsonl = self._stack.enter_context(atomic_path(out / "lanes.jsonl"))
            self._lines = self._stack.enter_context(open(jsonl, "w"))
            self._bag = self._stack.enter_context(ImageBagWriter(out / "annotated.bag",
                                                                 fmt="ros1"))
        except BaseException:
            self._stack.close()
            raise
        return self

    def write(self, annotated_bgr: np.ndarray, birdseye_bgr: np.ndarray, line: str,
              log_ns: int, frame_id: str, stamp_ns: int) -> None:
        self._annotated.write(annotated_bgr)
        self._birdseye.write(birdseye_bgr)
        self._lines.write(line + "\n")
        self._bag.write(ANNOTATE_TOPIC, annotated_bgr, log_ns, frame_id,
                        header_stamp_ns=stamp_ns)
        self._bag.write(BIRDSEYE_TOPIC, birdseye_bgr, log_ns, frame_id,
                        header_stamp_ns=stamp_ns)

    def __exit__(self, exc_type, exc, tb):
        return self._stack.__exit__(exc_type, exc, tb)


class _Aborted(Exception):
    pass


def _slot_views(buf, shapes, n_slots: int) -> list[tuple[np.ndarray, np.ndarray]]:
    a_shape, b_shape = shapes
    a_bytes, b_bytes = int(np.prod(a_shape)), int(np.prod(b_shape))
    slot = a_bytes + b_bytes
    return [(np.ndarray(a_shape, np.uint8, buf, i * slot),
             np.ndarray(b_shape, np.uint8, buf, i * slot + a_bytes)) for i in range(n_slots)]


def _shared_buffer(size: int) -> tuple[int, mmap.mmap]:
    """A file descriptor and a shared mapping of ``size`` bytes that no path names."""
    if hasattr(os, "memfd_create"):
        fd = os.memfd_create("lanetorch-writer")
    else:
        fd, name = tempfile.mkstemp(prefix="lanetorch-writer-")
        os.unlink(name)  # the open descriptors keep it alive, and nothing is left behind
    try:
        os.ftruncate(fd, size)
        return fd, mmap.mmap(fd, size)
    except BaseException:
        os.close(fd)
        raise


def _writer_main(conn: Connection, mem_fd: int) -> None:
    """The writer process: write each announced slot, hand it back, close or abort."""
    import cv2

    cv2.setNumThreads(1)  # the other core is the detector's
    out_dir, fps, shapes, n_slots = conn.recv()
    slot_bytes = sum(int(np.prod(s)) for s in shapes)
    buf = mmap.mmap(mem_fd, n_slots * slot_bytes)
    try:
        views = _slot_views(buf, shapes, n_slots)
        with _Files(Path(out_dir), fps) as files:
            conn.send(("ready",))
            while True:
                msg = conn.recv()
                if msg[0] == "frame":
                    slot = msg[1]
                    files.write(views[slot][0], views[slot][1], *msg[2:])
                    conn.send(("free", slot))
                elif msg[0] == "close":
                    break
                else:
                    raise _Aborted
        conn.send(("closed",))
    except (_Aborted, EOFError, ConnectionError):
        pass  # aborted, or the detecting process is gone: the temporary files are removed
    except BaseException as exc:
        with contextlib.suppress(Exception):
            conn.send(("error", f"{type(exc).__name__}: {exc}"))


class BagOutputs:
    """Write the outputs of one bag from another process (see the module docstring).

    Args:
        out_dir: the bag's output folder.
        fps: frame rate of the two videos.
        annotated_shape, birdseye_shape: (H, W, 3) of the pictures (fixed for a bag).
        process: write from a second process (default); False writes from a thread.
    """

    def __init__(self, out_dir: str | Path, fps: float, annotated_shape: tuple[int, ...],
                 birdseye_shape: tuple[int, ...], process: bool = True):
        self.out_dir, self.fps = Path(out_dir), float(fps)
        self.shapes = (tuple(annotated_shape), tuple(birdseye_shape))
        self.use_process = process
        self.count = 0
        self._proc = self._conn = self._buf = self._thread = None

    # ---------------------------------------------------------------- set-up / teardown

    def __enter__(self) -> BagOutputs:
        self.out_dir.mkdir(parents=True, exist_ok=True)
        if self.use_process:
            try:
                self._start_process()
                return self
            except OSError:  # no process can be started here: write from a thread
                self._cleanup_process()
        from lanetorch.io.background import BackgroundWriter

        self._files = _Files(self.out_dir, self.fps).__enter__()
        try:
            self._thread = BackgroundWriter().__enter__()
        except BaseException:
            self._files.__exit__(*sys.exc_info())
            raise
        return self

    def _start_process(self) -> None:
        slot_bytes = sum(int(np.prod(s)) for s in self.shapes)
        n_slots = int(np.clip(RING_BYTES // max(slot_bytes, 1), MIN_SLOTS, MAX_SLOTS))
        mem_fd, self._buf = _shared_buffer(n_slots * slot_bytes)
        ours, theirs = socket.socketpair()
        try:
            self._views = _slot_views(self._buf, self.shapes, n_slots)
            self._free = list(range(n_slots))
            # the writer must import this lanetorch, wherever it was imported from
            root = str(Path(__file__).resolve().parents[2])
            env = dict(os.environ)
            env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
            # glibc: keep freed image-sized buffers for reuse instead of mapping fresh
            # (page-faulting) memory for each serialised message
            env.setdefault("MALLOC_MMAP_THRESHOLD_", str(64 * 2**20))
            env.setdefault("MALLOC_TRIM_THRESHOLD_", str(256 * 2**20))
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "lanetorch.io.bag_outputs", str(theirs.fileno()),
                 str(mem_fd)], pass_fds=(theirs.fileno(), mem_fd), env=env,
                stdin=subprocess.DEVNULL)
            self._conn = Connection(ours.detach())
            self._conn.send((str(self.out_dir), self.fps, self.shapes, n_slots))
        finally:
            theirs.close()
            os.close(mem_fd)
            ours.close()


    def __exit__(self, exc_type, exc, tb):
        if self._thread is not None:
            try:
                self._thread.__exit__(exc_type, exc, tb)
            except BaseException:
                self._files.__exit__(*sys.exc_info())
                raise
            return self._files.__exit__(exc_type, exc, tb)
        try:
            if exc_type is None:
                self._conn.send(("close",))
                while self._receive(block=True) != "closed":
                    pass
            else:
                with contextlib.suppress(OSError, ValueError):
                    self._conn.send(("abort",))
        finally:
            self._cleanup_process(wait=True)
        return False

    def _cleanup_process(self, wait: bool = False) -> None:
        if self._proc is not None:
            try:
                self._proc.wait(timeout=30 if wait else 0)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
            self._proc = None
        if self._conn is not None:
            self._conn.close()
            self._conn = None
        if self._buf is not None:
            self._views = None
            with contextlib.suppress(BufferError):
                self._buf.close()
            self._buf = None

    # ------------------------------------------------------------------------ writing

    def _receive(self, block: bool) -> str | None:
        """Handle one message from the writer (None if ``block`` is False and none)."""
        try:
            while block and not self._conn.poll(POLL_S):
                if self._proc.poll() is not None:
                    raise EOFError
            if not block and not self._conn.poll(0):
                return None
            msg = self._conn.recv()
        except (EOFError, ConnectionError) as exc:
            raise OutputError(f"{self.out_dir}: the writer process died (exit code "
                              f"{self._proc.poll()})") from exc
        if msg[0] == "error":
            raise OutputError(f"{self.out_dir}: cannot write the outputs: {msg[1]}")
        if msg[0] == "free":
            self._free.append(msg[1])
        return msg[0]

    def write(self, annotated_bgr: np.ndarray, birdseye_bgr: np.ndarray, line: str,
              log_ns: int, frame_id: str, stamp_ns: int) -> None:
        """Queue one frame: its two pictures (BGR uint8), its ``lanes.jsonl`` line (no
        newline), the bag's record time and the header's frame_id and stamp (ns)."""
        for picture, shape in zip((annotated_bgr, birdseye_bgr), self.shapes, strict=True):
            if picture.shape != shape or picture.dtype != np.uint8:
                raise ValueError(f"{self.out_dir}: picture {picture.shape} {picture.dtype} "
                                 f"does not match the outputs' {shape} uint8")
        self.count += 1
        if self._thread is not None:
            self._thread.submit(self._files.write, annotated_bgr, birdseye_bgr, line, log_ns,
                                frame_id, stamp_ns)
            return
        while self._receive(block=False) is not None:
            pass
        while not self._free:
            self._receive(block=True)
        slot = self._free.pop()
        np.copyto(self._views[slot][0], annotated_bgr)
        np.copyto(self._views[slot][1], birdseye_bgr)
        try:
            self._conn.send(("frame", slot, line, int(log_ns), frame_id, int(stamp_ns)))
        except ConnectionError as exc:
            raise OutputError(f"{self.out_dir}: the writer process died") from exc


if __name__ == "__main__":  # the writer process: python -m lanetorch.io.bag_outputs FD FD
    _writer_main(Connection(int(sys.argv[1])), int(sys.argv[2]))
    sys.stderr.flush()
    os._exit(0)  # all files are closed: skip the interpreter's slow teardown
