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
import pickle
import queue
import socket
import subprocess
import sys
import tempfile
import threading
import time
from multiprocessing.connection import Connection
from pathlib import Path

import numpy as np

from lanetorch import errors
from lanetorch.io.atomic import AtomicGroup

ANNOTATE_TOPIC = "lane_detection/annotate"
BIRDSEYE_TOPIC = "lane_detection/birdseye"
OUTPUT_FILES = ("annotated.mp4", "birdseye.mp4", "lanes.jsonl", "annotated.bag")
# the ring is sized so the writer's start-up (a fresh interpreter, ~0.3 s) is absorbed
RING_BYTES = 64 * 2**20
MIN_SLOTS, MAX_SLOTS = 4, 32
# how long to wait for the writer before checking that it is still alive
POLL_S = 1.0
# what starting a writer process raises where it cannot be done (no fork/exec, no fd
# passing: Windows has neither pass_fds nor socket.send_fds); the outputs then come
# from a thread
WRITER_UNAVAILABLE = (OSError, ValueError, AttributeError)


class OutputError(errors.OutputError):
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
            # the four files appear together, once each has closed (and the videos read
            # back), or not at all
            group = self._stack.enter_context(AtomicGroup(make_folders=False))
            self._stack.push(group.commit_on_success)
            self._annotated = self._stack.enter_context(
                VideoWriter(out / "annotated.mp4", self.fps, group=group))
            self._birdseye = self._stack.enter_context(
                VideoWriter(out / "birdseye.mp4", self.fps, group=group))
            self._lines = self._stack.enter_context(open(group.path(out / "lanes.jsonl"),
                                                         "w"))
            self._bag = self._stack.enter_context(ImageBagWriter(out / "annotated.bag",
                                                                 fmt="ros1", group=group))
        except BaseException:
            self._stack.close()
            raise
        return self

    def write(self, annotated_bgr: np.ndarray, birdseye_bgr: np.ndarray, line: str,
              log_ns: int, frame_id: str, stamp_ns: int) -> None:
        self.write_videos(annotated_bgr, birdseye_bgr)
        self.write_records(annotated_bgr, birdseye_bgr, line, log_ns, frame_id, stamp_ns)

    def write_videos(self, annotated_bgr: np.ndarray, birdseye_bgr: np.ndarray) -> None:
        self._annotated.write(annotated_bgr)
        self._birdseye.write(birdseye_bgr)

    def write_records(self, annotated_bgr: np.ndarray, birdseye_bgr: np.ndarray, line: str,
                      log_ns: int, frame_id: str, stamp_ns: int) -> None:
        """The ``lanes.jsonl`` line and the two bag messages."""
        self._lines.write(line + "\n")
        self._bag.write(ANNOTATE_TOPIC, annotated_bgr, log_ns, frame_id,
                        header_stamp_ns=stamp_ns)
        self._bag.write(BIRDSEYE_TOPIC, birdseye_bgr, log_ns, frame_id,
                        header_stamp_ns=stamp_ns)

    def __exit__(self, exc_type, exc, tb):
        return self._stack.__exit__(exc_type, exc, tb)


class _Aborted(Exception):
    pass


class _VideoThread:
    """Encodes the two videos of each slot on a thread of the writer process (OpenCV
    releases the GIL) while the bag messages are written: the writer can use both cores
    when the detector is done or waiting. ``done(slot)`` is called after each slot."""

    def __init__(self, files: _Files, done, failed):
        self._files, self._done, self._failed = files, done, failed
        self._queue: queue.Queue = queue.Queue()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._work, name="lanetorch-videos",
                                        daemon=True)

    def _work(self) -> None:
        while (item := self._queue.get()) is not None:
            if self._error is None:
                slot, annotated, birdseye = item
                try:
                    self._files.write_videos(annotated, birdseye)
                    self._done(slot)
                except BaseException as exc:  # raised again in the writer's loop
                    self._error = exc
                    # and reported now: the detecting process may be waiting for a slot
                    # that this thread will never hand back
                    self._failed(exc)

    def check(self) -> None:
        if self._error is not None:
            raise self._error

    def submit(self, slot: int, annotated: np.ndarray, birdseye: np.ndarray) -> None:
        self.check()
        self._queue.put((slot, annotated, birdseye))

    def __enter__(self) -> _VideoThread:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._queue.put(None)
        self._thread.join()
        if exc[0] is None:
            self.check()


class _SlotTracker:
    """A slot goes back to the detecting process once both its parts (videos; bag and
    ``lanes.jsonl``) are written; messages from the two threads are sent one at a time."""

    def __init__(self, conn: Connection):
        self.conn = conn
        self._lock = threading.Lock()
        self._left: dict[int, int] = {}

    def send(self, msg: tuple) -> None:
        with self._lock:
            self.conn.send(msg)

    def failed(self, exc: BaseException) -> None:
        from lanetorch.errors import describe_error

        with contextlib.suppress(Exception):
            self.send(("error", describe_error(exc)))

    def start(self, slot: int) -> None:
        with self._lock:
            self._left[slot] = 2

    def done(self, slot: int) -> None:
        with self._lock:
            self._left[slot] -= 1
            if self._left[slot] == 0:
                del self._left[slot]
                self.conn.send(("free", slot))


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


def _writer_env() -> dict[str, str]:
    env = dict(os.environ)
    # the writer must import this lanetorch, wherever it was imported from
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
    # glibc: keep freed image-sized buffers for reuse instead of mapping fresh
    # (page-faulting) memory for each serialised message
    env.setdefault("MALLOC_MMAP_THRESHOLD_", str(64 * 2**20))
    env.setdefault("MALLOC_TRIM_THRESHOLD_", str(256 * 2**20))
    return env


class WriterProcess:
    """A writer interpreter started ahead of its outputs: its start-up (a fresh Python
    importing NumPy, OpenCV and rosbags, ~0.3 s) then overlaps with opening the bag and
    building the detector. Hand it to :class:`BagOutputs`; if it is never handed over,
    leaving the ``with`` block stops it.

    Raises one of :data:`WRITER_UNAVAILABLE` where no process can be started.
    """

    def __init__(self):
        if getattr(sys, "frozen", False):
            # a bundled app's executable is the app itself, not a Python to run -m with
            raise OSError("a frozen interpreter cannot start the writer process")
        ours, theirs = socket.socketpair()
        try:
            self.proc: subprocess.Popen | None = subprocess.Popen(
                [sys.executable, "-m", "lanetorch.io.bag_outputs", str(theirs.fileno())],
                pass_fds=(theirs.fileno(),), env=_writer_env(), stdin=subprocess.DEVNULL)
        except BaseException:
            ours.close()
            raise
        finally:
            theirs.close()
        self.sock: socket.socket | None = ours

    def take(self) -> tuple[subprocess.Popen, socket.socket]:
        """The process and its socket, now owned by the caller."""
        if self.proc is None or self.sock is None:
            raise RuntimeError("this writer process was already handed over")
        taken = (self.proc, self.sock)
        self.proc = self.sock = None
        return taken

    def __enter__(self) -> WriterProcess:
        return self

    def __exit__(self, *exc) -> None:
        if self.sock is not None:
            self.sock.close()  # the writer reads EOF and exits
        if self.proc is not None:
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.proc = self.sock = None


def _writer_main(sock: socket.socket) -> None:
    """The writer process: receive the outputs' description and the ring, write each
    announced slot and hand it back; close or abort."""
    import cv2

    # imported now, while the detecting process opens its bag
    import lanetorch.io.rosbag  # noqa: F401
    import lanetorch.io.video  # noqa: F401

    cv2.setNumThreads(1)  # the other core is the detector's
    try:
        data, fds, _, _ = socket.recv_fds(sock, 1 << 16, 1)
    except OSError:
        return
    if not data or not fds:
        return  # never used: the detecting process closed the socket
    conn = Connection(sock.detach())
    out_dir, fps, shapes, n_slots = pickle.loads(data)
    slot_bytes = sum(int(np.prod(s)) for s in shapes)
    buf = mmap.mmap(fds[0], n_slots * slot_bytes)
    os.close(fds[0])
    slots = _SlotTracker(conn)
    try:
        views = _slot_views(buf, shapes, n_slots)
        with _Files(Path(out_dir), fps) as files, \
                _VideoThread(files, slots.done, slots.failed) as videos:
            slots.send(("ready",))
            while True:
                msg = conn.recv()
                if msg[0] == "frame":
                    slot = msg[1]
                    annotated, birdseye = views[slot]
                    slots.start(slot)
                    videos.submit(slot, annotated, birdseye)
                    files.write_records(annotated, birdseye, *msg[2:])
                    slots.done(slot)
                elif msg[0] == "close":
                    break
                else:
                    raise _Aborted
        slots.send(("closed",))
    except (_Aborted, EOFError, ConnectionError):
        pass  # aborted, or the detecting process is gone: the temporary files are removed
    except BaseException as exc:
        slots.failed(exc)


class BagOutputs:
    """Write the outputs of one bag from another process (see the module docstring).

    Args:
        out_dir: the bag's output folder.
        fps: frame rate of the two videos.
        annotated_shape, birdseye_shape: (H, W, 3) of the pictures (fixed for a bag).
        process: write from a second process: True (default) starts one, a
            :class:`WriterProcess` is used as it is; False writes from a thread.
    """

    def __init__(self, out_dir: str | Path, fps: float, annotated_shape: tuple[int, ...],
                 birdseye_shape: tuple[int, ...], process: bool | WriterProcess = True):
        self.out_dir, self.fps = Path(out_dir), float(fps)
        self.shapes = (tuple(annotated_shape), tuple(birdseye_shape))
        self.use_process = process
        self.count = 0
        self._proc = self._conn = self._buf = self._thread = None
        self._reserved: int | None = None

    # ---------------------------------------------------------------- set-up / teardown

    def __enter__(self) -> BagOutputs:
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self._started = time.time()
        if self.use_process:
            try:
                self._start_process()
                return self
            except WRITER_UNAVAILABLE:  # no writer process here: write from a thread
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
        writer = self.use_process if isinstance(self.use_process, WriterProcess) \
            else WriterProcess()
        self._proc, sock = writer.take()
        slot_bytes = sum(int(np.prod(s)) for s in self.shapes)
        n_slots = int(np.clip(RING_BYTES // max(slot_bytes, 1), MIN_SLOTS, MAX_SLOTS))
        try:
            mem_fd, self._buf = _shared_buffer(n_slots * slot_bytes)
            try:
                self._views = _slot_views(self._buf, self.shapes, n_slots)
                self._free = list(range(n_slots))
                config = pickle.dumps((str(self.out_dir), self.fps, self.shapes, n_slots))
                socket.send_fds(sock, [config], [mem_fd])
            finally:
                os.close(mem_fd)
            self._conn = Connection(sock.detach())
        finally:
            sock.close()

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
            if sys.exc_info()[0] is not None or exc_type is not None:
                self._remove_temporaries()
        return False

    def _remove_temporaries(self) -> None:
        """Temporary files a writer that died (killed, say) could not remove itself."""
        for name in OUTPUT_FILES:
            stem, suffix = os.path.splitext(name)
            for tmp in self.out_dir.glob(f".{stem}.*.tmp{suffix}"):
                with contextlib.suppress(OSError):
                    if tmp.stat().st_mtime >= self._started - 1:
                        tmp.unlink()

    def _cleanup_process(self, wait: bool = False) -> None:
        if self._conn is not None and not wait:
            self._conn.close()  # the writer reads EOF and drops its temporary files
            self._conn = None
        if self._proc is not None:
            try:
                self._proc.wait(timeout=30 if wait else 5)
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

    def buffers(self) -> tuple[np.ndarray, np.ndarray]:
        """Arrays to draw the next frame's two pictures into, then pass to :meth:`write`:
        with a writer process they are its next ring slot, and nothing is copied."""
        if self._thread is not None:
            return (np.empty(self.shapes[0], np.uint8), np.empty(self.shapes[1], np.uint8))
        if self._reserved is None:
            self._reserved = self._take_slot()
        return self._views[self._reserved]

    def _take_slot(self) -> int:
        while self._receive(block=False) is not None:
            pass
        while not self._free:
            self._receive(block=True)
        return self._free.pop()

    def write(self, annotated_bgr: np.ndarray, birdseye_bgr: np.ndarray, line: str,
              log_ns: int, frame_id: str, stamp_ns: int) -> None:
        """Queue one frame: its two pictures (BGR uint8; from :meth:`buffers` or any
        arrays), its ``lanes.jsonl`` line (no newline), the bag's record time and the
        header's frame_id and stamp (ns)."""
        for picture, shape in zip((annotated_bgr, birdseye_bgr), self.shapes, strict=True):
            if picture.shape != shape or picture.dtype != np.uint8:
                raise ValueError(f"{self.out_dir}: picture {picture.shape} {picture.dtype} "
                                 f"does not match the outputs' {shape} uint8")
        self.count += 1
        if self._thread is not None:
            self._thread.submit(self._files.write, annotated_bgr, birdseye_bgr, line, log_ns,
                                frame_id, stamp_ns)
            return
        slot, self._reserved = self._reserved, None
        if slot is None:
            slot = self._take_slot()
        views = self._views[slot]
        for view, picture in zip(views, (annotated_bgr, birdseye_bgr), strict=True):
            if picture is not view:
                np.copyto(view, picture)
        try:
            self._conn.send(("frame", slot, line, int(log_ns), frame_id, int(stamp_ns)))
        except ConnectionError as exc:
            raise OutputError(f"{self.out_dir}: the writer process died") from exc


if __name__ == "__main__":  # the writer process: python -m lanetorch.io.bag_outputs FD
    _writer_main(socket.socket(fileno=int(sys.argv[1])))
    sys.stderr.flush()
    os._exit(0)  # all files are closed: skip the interpreter's slow teardown
