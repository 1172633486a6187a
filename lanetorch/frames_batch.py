"""Lane detection over images, image folders and videos, each input on its own.

The rule is the bags' (``lanetorch.batch``): every input succeeds or fails alone, with a
line naming it and the reason; the run goes on with the others and writes everything it
did; finished work is not redone.

* **Images** (not ``--sequence``): each gets ``annotated/<name>.png`` and
  ``birdseye/<name>.png`` (``<name>``: its path relative to the inputs' common root,
  :mod:`lanetorch.io.output_names`) and one record in ``lanes.jsonl``. A journal,
  ``.images.jsonl``, takes each image's record as soon as its pictures are written; the
  next run with the same checkpoint and options skips every image whose file is
  unchanged and whose pictures are there, and ``lanes.jsonl`` is written from it at the
  end. A run that is killed loses at most the image it was on.
* **A sequence** (``--sequence``): the images are one drive; a frame that cannot be read
  is left out (and reported), the others are tracked across; ``annotated.mp4`` and
  ``birdseye.mp4`` besides the pictures; ``.done`` as for a bag.
* **A video**: ``annotated.mp4``, ``birdseye.mp4``, ``lanes.jsonl`` and ``.done`` in its
  folder, like a bag; a video that fails leaves nothing, one that ends before its
  container says keeps what was read and is reported ``partial``.

Results are :class:`lanetorch.batch.BagResult` rows, for one summary table with the bags.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import sys
import time
import warnings
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2

from lanetorch.batch import DONE_MARKER, BagResult, file_signature, same_input
from lanetorch.checkpoint import Checkpoint
from lanetorch.errors import InputError, OutputError, describe_error
from lanetorch.io.atomic import (
    AtomicGroup,
    atomic_path,
    atomic_write_text,
    remove_stale_temporaries,
)
from lanetorch.io.frames import Frame, InputWarning, VideoFrames, read_image
from lanetorch.io.progress import Progress
from lanetorch.io.video import VideoWriter
from lanetorch.output.records import full_record

JOURNAL = ".images.jsonl"
JOURNAL_FORMAT = "lanetorch-images-journal/1"
VIDEO_OUTPUTS = ("annotated.mp4", "birdseye.mp4", "lanes.jsonl")
# images whose pictures cannot be written, one after the other, before the rest are
# given up (a full disk would otherwise fail every remaining image with the same line)
MAX_OUTPUT_FAILURES_IN_A_ROW = 3


@dataclass
class FrameOptions:
    """How to process images and videos (``fps`` None: the video's own rate; 10 for a
    sequence of images)."""

    ckpt: Checkpoint
    backend: str = "opencv"
    resize: bool = False
    calibration: str | None = None
    fps: float | None = None
    batch_size: int = 4
    force: bool = False


def options_key(opts: FrameOptions) -> dict:
    """What decides an input's outputs besides the input: a changed key means redo."""
    ckpt = json.dumps(opts.ckpt.to_json(), sort_keys=True, default=str)
    calib = None
    if opts.calibration:
        with contextlib.suppress(OSError):
            calib = {"path": str(opts.calibration), **file_signature(Path(opts.calibration))}
    return {"checkpoint": hashlib.sha1(ckpt.encode()).hexdigest(), "backend": opts.backend,
            "resize": opts.resize, "calibration": calib, "fps": opts.fps}


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _write_png(path: Path, bgr) -> None:
    # encoded here and written by Python: a write error (a full disk) is an OSError with
    # its reason, and any file name works (OpenCV's own writer crashes on some)
    ok, buf = cv2.imencode(".png", bgr)
    if not ok:
        raise OutputError(errno.EIO, "cannot encode the picture as PNG", str(path))
    with atomic_path(path) as tmp:
        tmp.write_bytes(buf.tobytes())


def _prepare_folder(folder: Path, cleaned: set[Path]) -> None:
    if folder not in cleaned:
        cleaned.add(folder)
        folder.mkdir(parents=True, exist_ok=True)
        for p in remove_stale_temporaries(folder):
            _say(f"note: removed {p}, left by a run that was killed")


def _failed_result(source: str, out: str, message: str, start: float) -> BagResult:
    return BagResult(source, out, "failed", seconds=time.perf_counter() - start,
                     error=message)


def _read_marker(out_dir: Path) -> dict | None:
    try:
        done = json.loads((out_dir / DONE_MARKER).read_text())
    except (OSError, ValueError):
        return None
    return done if isinstance(done, dict) else None


def _drop_marker(out_dir: Path) -> None:
    # the folder's outputs are about to be rewritten: an earlier run's marker no longer
    # describes them (whichever input wrote it)
    with contextlib.suppress(FileNotFoundError):
        (out_dir / DONE_MARKER).unlink()


def _note_failure(failures, bar, index: int, name: str, record: dict) -> None:
    """Feed one frame to the run's :class:`~lanetorch.output.failures.FailureLog` (None:
    no failure lines); a stretch of frames without lanes that ends is printed above the
    progress bar."""
    if failures is None:
        return
    line = failures.add(index, name, bool(record.get("detected")), record.get("reason", ""))
    if line:
        bar.write(line)


def _close_failures(failures, bar) -> None:
    if failures is not None and (line := failures.close()):
        bar.write(line)  # a stretch does not run on into the next input


def _batches(items: Iterable, size: int) -> Iterator[list]:
    batch: list = []
    for item in items:
        batch.append(item)
        if len(batch) >= size:
            yield batch
            batch = []
    if batch:
        yield batch


# ------------------------------------------------------------------------------ videos

def process_video(det, video: Path, out_dir: Path, opts: FrameOptions,
                  show_progress: bool | None = None, failures=None) -> BagResult:
    """One video into ``out_dir``; never raises for a bad video or a failed write."""
    start = time.perf_counter()
    key = options_key(opts)
    try:
        signature = file_signature(video)
    except OSError as exc:
        return _failed_result(str(video), str(out_dir), f"{video}: {describe_error(exc)}",
                              start)
    done = None if opts.force else _read_marker(out_dir)
    if done and same_input(done.get("video"), video) and done.get("signature") == signature and \
            done.get("key") == key and all((out_dir / n).exists() for n in VIDEO_OUTPUTS):
        return BagResult(str(video), str(out_dir), "skipped", done.get("frames", 0),
                         done.get("detected", 0), done.get("seconds", 0.0),
                         outputs=list(VIDEO_OUTPUTS))
    created = not out_dir.exists()
    try:
        reader = VideoFrames(video)
        _prepare_folder(out_dir, set())
        _drop_marker(out_dir)
        fps = opts.fps or reader.fps
        det.reset()
        frames = detected = 0
        # the three files appear together (the videos read back first) or not at all
        with contextlib.ExitStack() as stack:
            group = stack.enter_context(AtomicGroup())
            stack.push(group.commit_on_success)
            ann = stack.enter_context(VideoWriter(out_dir / "annotated.mp4", fps, group=group))
            bev = stack.enter_context(VideoWriter(out_dir / "birdseye.mp4", fps, group=group))
            lanes = stack.enter_context(open(group.path(out_dir / "lanes.jsonl"), "w"))
            bar = stack.enter_context(Progress(len(reader) or None, f"detect {video.name}",
                                               enabled=show_progress))
            for batch in _batches(reader, opts.batch_size):
                results = det.process([f.bgr for f in batch],
                                      [f"{video} frame {f.name}" for f in batch])
                for f, r in zip(batch, results, strict=True):
                    rec = full_record(frames, str(video), f.stamp_ns, r.record)
                    lanes.write(json.dumps(rec) + "\n")
                    ann.write(r.annotated_bgr)
                    bev.write(r.birdseye_bgr)
                    _note_failure(failures, bar, frames, f"{video.name} frame {frames}",
                                  r.record)
                    detected += int(r.detected)
                    frames += 1
                bar.update(len(batch))
            _close_failures(failures, bar)
    except Exception as exc:  # a bad video, or its outputs cannot be written
        if created:
            with contextlib.suppress(OSError):
                out_dir.rmdir()  # only if empty; a folder that was there stays
        message = describe_error(exc)
        if str(video) not in message:
            message = f"{video}: {message}"
        return _failed_result(str(video), str(out_dir), message, start)
    seconds = time.perf_counter() - start
    short = reader.shortfall()
    if short:
        return BagResult(str(video), str(out_dir), "partial", frames, detected, seconds,
                         error=short, outputs=list(VIDEO_OUTPUTS))
    with contextlib.suppress(OSError):  # without it the video is merely redone next time
        atomic_write_text(out_dir / DONE_MARKER, json.dumps(
            {"video": str(video), "key": key, "signature": signature, "frames": frames,
             "detected": detected, "seconds": seconds, "outputs": list(VIDEO_OUTPUTS)}) + "\n")
    return BagResult(str(video), str(out_dir), "ok", frames, detected, seconds,
                     outputs=list(VIDEO_OUTPUTS))


# ------------------------------------------------------------------------------ images

def _read(path: Path) -> tuple:
    """(bgr, warnings) of an image; warnings are the decoder's complaints, named."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", InputWarning)
        bgr = read_image(path)
    return bgr, [str(w.message) for w in caught if issubclass(w.category, InputWarning)]


class _Journal:
    """``.images.jsonl``: the records of the images done, in the order they were done."""

    def __init__(self, out: Path, key: dict, force: bool):
        self.path = out / JOURNAL
        self.key = key
        self.entries: dict[str, dict] = {}
        if not force:
            self._load()
        self._file = None

    def _load(self) -> None:
        try:
            lines = self.path.read_text(encoding="utf-8", errors="replace").splitlines()
        except OSError:
            return
        if not lines:
            return
        try:
            head = json.loads(lines[0])
        except ValueError:
            return
        if not isinstance(head, dict) or head.get("format") != JOURNAL_FORMAT or \
                head.get("key") != self.key:
            return  # another checkpoint or options: nothing carries over
        for line in lines[1:]:
            try:
                entry = json.loads(line)
            except ValueError:
                continue  # the line a killed run was writing
            if isinstance(entry, dict) and isinstance(entry.get("name"), str):
                self.entries[entry["name"]] = entry

    def done(self, name: str, source: Path, signature: dict, out: Path) -> dict | None:
        entry = self.entries.get(name)
        if entry and same_input(entry.get("source"), source) and \
                entry.get("signature") == signature and \
                (out / "annotated" / f"{name}.png").exists() and \
                (out / "birdseye" / f"{name}.png").exists():
            return entry
        return None

    def add(self, entry: dict) -> None:
        if self._file is None:
            # carried-over entries first, so that a kill now loses nothing of them
            with atomic_path(self.path) as tmp:
                tmp.write_text("".join(json.dumps(e) + "\n" for e in
                                       [{"format": JOURNAL_FORMAT, "key": self.key},
                                        *self.entries.values()]))
            self._file = open(self.path, "a", encoding="utf-8")  # noqa: SIM115
        self.entries[entry["name"]] = entry
        self._file.write(json.dumps(entry) + "\n")
        self._file.flush()

    def close(self, keep: list[str]) -> None:
        """Rewrite the journal with the entries of ``keep`` alone."""
        if self._file is not None:
            self._file.close()
            self._file = None
        entries = [self.entries[n] for n in keep if n in self.entries]
        atomic_write_text(self.path, "".join(
            json.dumps(e) + "\n" for e in [{"format": JOURNAL_FORMAT, "key": self.key},
                                           *entries]))


def process_images(det, images: list[tuple[Path, str]], out: Path, opts: FrameOptions,
                   on_result: Callable[[BagResult], None] | None = None,
                   show_progress: bool | None = None, failures=None) -> list[BagResult]:
    """Each image of ``images`` ((path, output name), in order) on its own; returns one
    result per image and writes ``out/lanes.jsonl`` with the records of those done."""
    on_result = on_result or (lambda r: None)
    key = options_key(opts)
    cleaned: set[Path] = set()
    _prepare_folder(out, cleaned)
    for folder in {out / kind / name for _, name in images for kind in ("annotated",
                                                                       "birdseye")}:
        if folder.parent.is_dir() and folder.parent not in cleaned:
            _prepare_folder(folder.parent, cleaned)  # what a killed run left there
    journal = _Journal(out, key, opts.force)
    results: list[BagResult] = []
    records: dict[str, dict] = {}
    output_failures = 0
    with Progress(len(images), "detect images", enabled=show_progress) as bar:
        for index, (path, name) in enumerate(images):
            start = time.perf_counter()
            if output_failures >= MAX_OUTPUT_FAILURES_IN_A_ROW:
                result = _failed_result(str(path), str(out), f"{path}: not processed: "
                                        "the outputs before it could not be written", start)
                results.append(result)
                on_result(result)
                bar.update()
                continue
            try:
                signature = file_signature(path)
                entry = journal.done(name, path, signature, out)
                if entry is not None:
                    records[name] = entry["record"]
                    rec = entry["record"]
                    _note_failure(failures, bar, index, path.name, rec)
                    result = BagResult(str(path), str(out), "skipped", 1,
                                       int(bool(rec.get("detected"))), 0.0)
                else:
                    bgr, notes = _read(path)
                    for note in notes:
                        bar.write(f"warning: {note}")
                    det.reset()  # separate pictures: no tracking from one to the next
                    r = det.process([bgr], [str(path)])[0]
                    for folder, picture in (("annotated", r.annotated_bgr),
                                            ("birdseye", r.birdseye_bgr)):
                        target = out / folder / f"{name}.png"
                        _prepare_folder(target.parent, cleaned)
                        _write_png(target, picture)
                    rec = full_record(0, str(path), None, r.record)
                    journal.add({"name": name, "source": str(path), "signature": signature,
                                 "record": rec})
                    records[name] = rec
                    _note_failure(failures, bar, index, path.name, rec)
                    output_failures = 0
                    result = BagResult(str(path), str(out), "ok", 1, int(r.detected),
                                       time.perf_counter() - start)
            except Exception as exc:  # this image alone fails
                if isinstance(exc, OSError) and not isinstance(exc, InputError):
                    output_failures += 1
                message = describe_error(exc)
                if str(path) not in message:
                    message = f"{path}: {message}"
                result = _failed_result(str(path), str(out), message, start)
            if result.status == "failed":
                bar.write(f"[failed] {result.error}")  # above the progress bar
            results.append(result)
            on_result(result)
            bar.update()
        _close_failures(failures, bar)
    names = [name for _, name in images]
    _write_lanes(out, [records[n] for n in names if n in records],
                 [i for i, n in enumerate(names) if n in records])
    journal.close([n for n in names if n in records])
    return results


def _write_lanes(out: Path, records: list[dict], indices: list[int]) -> None:
    if not records:
        return
    _drop_marker(out)  # lanes.jsonl is rewritten: an earlier single input's marker is stale
    lines = []
    for i, rec in zip(indices, records, strict=True):
        lines.append(json.dumps(dict(rec, frame=i)) + "\n")
    atomic_write_text(out / "lanes.jsonl", "".join(lines))


# ---------------------------------------------------------------------------- sequence

def process_sequence(det, images: list[tuple[Path, str]], out: Path, opts: FrameOptions,
                     show_progress: bool | None = None, failures=None
                     ) -> tuple[BagResult, list[BagResult]]:
    """The images as one drive (tracking across frames, two videos); returns the
    sequence's result and one failed result per frame left out."""
    start = time.perf_counter()
    key = options_key(opts)
    label = f"{len(images)} images as a sequence"
    try:
        signature = {"frames": [[str(p), n, file_signature(p)] for p, n in images]}
    except OSError as exc:
        return _failed_result(label, str(out), describe_error(exc), start), []
    outputs = ["annotated.mp4", "birdseye.mp4", "lanes.jsonl"]
    done = None if opts.force else _read_marker(out)
    if done and done.get("sequence") == signature and done.get("key") == key and \
            all((out / n).exists() for n in outputs):
        return BagResult(label, str(out), "skipped", done.get("frames", 0),
                         done.get("detected", 0), done.get("seconds", 0.0),
                         outputs=outputs), []
    left_out: list[BagResult] = []
    cleaned: set[Path] = set()
    fps = opts.fps or 10.0
    frames = detected = 0

    def readable() -> Iterator[Frame]:
        for path, name in images:
            t0 = time.perf_counter()
            try:
                bgr, notes = _read(path)
                for note in notes:
                    _say(f"warning: {note}")
                det.check_frame(bgr, str(path))
            except InputError as exc:
                left_out.append(_failed_result(str(path), str(out), str(exc), t0))
                _say(f"[failed] {exc}")
                continue
            yield Frame(bgr, str(path), name)

    try:
        _prepare_folder(out, cleaned)
        _drop_marker(out)
        det.reset()
        with contextlib.ExitStack() as stack:
            group = stack.enter_context(AtomicGroup())
            stack.push(group.commit_on_success)
            ann = stack.enter_context(VideoWriter(out / "annotated.mp4", fps, group=group))
            bev = stack.enter_context(VideoWriter(out / "birdseye.mp4", fps, group=group))
            lanes = stack.enter_context(open(group.path(out / "lanes.jsonl"), "w"))
            bar = stack.enter_context(Progress(len(images), "detect sequence",
                                               enabled=show_progress))
            for batch in _batches(readable(), opts.batch_size):
                results = det.process([f.bgr for f in batch], [f.source for f in batch])
                for f, r in zip(batch, results, strict=True):
                    for folder, picture in (("annotated", r.annotated_bgr),
                                            ("birdseye", r.birdseye_bgr)):
                        target = out / folder / f"{f.name}.png"
                        _prepare_folder(target.parent, cleaned)
                        _write_png(target, picture)
                    ann.write(r.annotated_bgr)
                    bev.write(r.birdseye_bgr)
                    lanes.write(json.dumps(full_record(frames, f.source, None, r.record))
                                + "\n")
                    _note_failure(failures, bar, frames, Path(f.source).name, r.record)
                    detected += int(r.detected)
                    frames += 1
                bar.update(len(batch))
            _close_failures(failures, bar)
            if frames == 0:
                raise InputError(f"{label}: no frame could be read")
    except Exception as exc:
        return _failed_result(label, str(out), describe_error(exc), start), left_out
    seconds = time.perf_counter() - start
    if not left_out:
        with contextlib.suppress(OSError):
            atomic_write_text(out / DONE_MARKER, json.dumps(
                {"sequence": signature, "key": key, "frames": frames, "detected": detected,
                 "seconds": seconds, "outputs": outputs}) + "\n")
    status = "partial" if left_out else "ok"
    error = f"{label}: {len(left_out)} frames left out" if left_out else None
    return BagResult(label, str(out), status, frames, detected, seconds, error=error,
                     outputs=outputs), left_out

