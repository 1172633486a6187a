"""Lane detection over many ROS bags: one output folder per bag, parallel processes or Ray
tasks, resumable (finished bags are skipped), a summary table at the end.

Per bag, into its folder: ``annotated.mp4``, ``birdseye.mp4``, ``lanes.jsonl`` (``stamp_ns``
from each message header) and ``annotated.bag`` (ROS1, ``lane_detection/annotate`` and
``lane_detection/birdseye``, bgr8, the input's header stamp and frame_id). Each file is
written under a temporary name and renamed when the bag is complete; ``.done`` (JSON: the
bag's size and mtime, the checkpoint's hash and the options, the numbers of the run) is
written last, so a folder with a matching ``.done`` is finished and any other is redone.

Example:
    >>> from lanetorch.checkpoint import load_preset
    >>> opts = BagOptions(load_preset("gem"))
    >>> jobs = plan_jobs(["a.bag", "b.bag"], "out", opts)  # doctest: +SKIP
    >>> print(summary_table(run_jobs(jobs, workers=2)))  # doctest: +SKIP
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path

from lanetorch.checkpoint import Checkpoint
from lanetorch.errors import InputError, describe_error
from lanetorch.io import bag_outputs
from lanetorch.io.atomic import atomic_write_text, remove_stale_temporaries
from lanetorch.io.bag_outputs import (
    OUTPUT_FILES,
    WRITER_UNAVAILABLE,
    BagOutputs,
    WriterProcess,
)
from lanetorch.io.progress import Progress
from lanetorch.io.rosbag import DEFAULT_TOPIC, BagFrame, BagImages

DONE_MARKER = ".done"
ANNOTATE_TOPIC, BIRDSEYE_TOPIC = bag_outputs.ANNOTATE_TOPIC, bag_outputs.BIRDSEYE_TOPIC


def is_bag(path: str | Path) -> bool:
    """A ROS1 ``.bag`` file (any case), a ROS2 bag folder (has ``metadata.yaml``) or its
    .db3/.mcap."""
    path = Path(path)
    if path.suffix.lower() == ".bag":
        return True
    if path.is_dir():
        return (path / "metadata.yaml").exists()
    return path.suffix.lower() in (".db3", ".mcap") and (path.parent / "metadata.yaml").exists()


@dataclass
class BagOptions:
    """How to process each bag. ``fps`` None: taken from the bag's header stamps."""

    ckpt: Checkpoint
    topic: str = DEFAULT_TOPIC
    batch_size: int = 4
    resize: bool = False
    backend: str = "opencv"
    fps: float | None = None
    default_fps: float = 30.0
    torch_threads: int | None = None
    calibration: str | None = None  # calibration JSON: undistort frames first
    force: bool = False  # redo bags even if finished


@dataclass
class BagJob:
    bag: Path
    out_dir: Path
    options: BagOptions


@dataclass
class BagResult:
    """What happened to one bag; ``status`` is ok, skipped (finished earlier) or failed."""

    bag: str
    out_dir: str
    status: str
    frames: int = 0
    detected: int = 0
    seconds: float = 0.0
    error: str | None = None
    outputs: list[str] = field(default_factory=list)

    @property
    def detected_pct(self) -> float:
        return 100.0 * self.detected / self.frames if self.frames else 0.0

    @property
    def fps(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else 0.0


def file_signature(path: Path) -> dict:
    """Size and mtime of an input (a folder: of its files), to notice a changed input."""
    path = Path(path)
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    return {"size": sum(p.stat().st_size for p in files),
            "mtime_ns": max((p.stat().st_mtime_ns for p in files), default=0)}


bag_signature = file_signature


def same_input(recorded, path: Path) -> bool:
    """Whether a marker's recorded input is ``path`` (the same file, however spelled)."""
    return isinstance(recorded, str) and os.path.realpath(recorded) == os.path.realpath(path)


def run_key(options: BagOptions) -> dict:
    """What decides a bag's outputs besides the bag: a changed key means redo."""
    ckpt = json.dumps(options.ckpt.to_json(), sort_keys=True, default=str)
    return {"topic": options.topic.strip("/"), "checkpoint": hashlib.sha1(ckpt.encode()
                                                                          ).hexdigest(),
            "resize": options.resize, "backend": options.backend, "fps": options.fps,
            "calibration": options.calibration}


def finished_result(job: BagJob) -> BagResult | None:
    """The result of an earlier complete run of this job, if its outputs are all there."""
    marker = job.out_dir / DONE_MARKER
    if job.options.force or not marker.exists():
        return None
    try:
        done = json.loads(marker.read_text())
        signature = bag_signature(job.bag)
    except (OSError, ValueError):
        return None
    if not isinstance(done, dict) or not same_input(done.get("bag"), job.bag) or \
            done.get("signature") != signature or \
            done.get("key") != run_key(job.options):
        return None
    if not all((job.out_dir / name).exists() for name in done.get("outputs", OUTPUT_FILES)):
        return None
    return BagResult(str(job.bag), str(job.out_dir), "skipped", done.get("frames", 0),
                     done.get("detected", 0), done.get("seconds", 0.0),
                     outputs=done.get("outputs", []))


def bag_output_names(bags: list[Path], reserved: tuple[str, ...] = ()) -> tuple[list[str],
                                                                                  list[str]]:
    """A unique folder name per bag, from its path relative to the bags' common root
    (:mod:`lanetorch.io.output_names`); returns (names, notes on renames)."""
    from lanetorch.io.output_names import RESERVED, OutputNames, common_root, relative_stem

    paths = [b.parent if b.suffix.lower() in (".db3", ".mcap") else b for b in bags]
    root = common_root(paths)
    names = OutputNames(RESERVED + tuple(reserved), folders=True)
    out = [names.claim(relative_stem(p, root, keep_suffix=p.is_dir()), p) for p in paths]
    return out, names.notes


def plan_jobs(bags: Iterable[str | Path], out: str | Path, options: BagOptions,
              subfolders: bool | None = None) -> list[BagJob]:
    """One job per bag. A single bag writes into ``out``, several (or ``subfolders``) into
    ``out/<name>``, the bag's path relative to the bags' common root without its suffix
    (``_bag``, ``_2``, ... appended when two bags would share a name)."""
    bags = [Path(b) for b in bags]
    out = Path(out)
    if not (len(bags) > 1 if subfolders is None else subfolders):
        return [BagJob(bags[0], out, options)]
    names, _ = bag_output_names(bags)
    return [BagJob(bag, out / name, options) for bag, name in zip(bags, names, strict=True)]


def _batches(frames: Iterator[BagFrame], size: int) -> Iterator[list[BagFrame]]:
    batch: list[BagFrame] = []
    for frame in frames:
        batch.append(frame)
        if len(batch) >= size:
            yield batch
            batch = []
    if batch:
        yield batch


# a frame rate from header stamps outside this is not a camera's (stamps an hour apart,
# or all equal): the videos then take the fallback
STAMP_FPS_RANGE = (1.0, 1000.0)


def _stamp_fps(batch: list[BagFrame], fallback: float) -> float:
    """Frame rate from the header stamps of the first frames (median spacing), or
    ``fallback`` when that is not a camera's rate (:data:`STAMP_FPS_RANGE`)."""
    import numpy as np

    gaps = np.diff([f.stamp_ns for f in batch]) if len(batch) > 1 else np.array([])
    gaps = gaps[gaps > 0]
    if not gaps.size:
        return fallback
    fps = float(1e9 / np.median(gaps))
    return fps if STAMP_FPS_RANGE[0] <= fps <= STAMP_FPS_RANGE[1] else fallback


def process_bag(job: BagJob, show_progress: bool | None = None) -> BagResult:
    """Detect lanes in every image of one bag and write its outputs; never raises for a bad
    bag (the result says ``failed`` and why)."""
    existing = finished_result(job)
    if existing is not None:
        return existing
    start = time.perf_counter()
    created = not job.out_dir.exists()
    try:
        frames, detected = _process(job, show_progress)
        signature = bag_signature(job.bag)
    except InputError as exc:
        return _failed(job, str(exc), start, created)
    except Exception as exc:  # an unexpected bug or a failed write must not stop the others
        message = describe_error(exc)
        return _failed(job, message if str(job.bag) in message else f"{job.bag}: {message}",
                       start, created)
    seconds = time.perf_counter() - start
    result = BagResult(str(job.bag), str(job.out_dir), "ok", frames, detected, seconds,
                       outputs=list(OUTPUT_FILES))
    with contextlib.suppress(OSError):  # without the marker the bag is merely redone
        atomic_write_text(job.out_dir / DONE_MARKER, json.dumps(
            {"bag": str(job.bag), "key": run_key(job.options), "signature": signature,
             "frames": frames, "detected": detected, "seconds": seconds,
             "outputs": list(OUTPUT_FILES)}) + "\n")
    return result


def _failed(job: BagJob, message: str, start: float, created: bool) -> BagResult:
    if created:  # a folder this job made, and only if empty: the user's folders stay
        with contextlib.suppress(OSError):
            job.out_dir.rmdir()
    return BagResult(str(job.bag), str(job.out_dir), "failed",
                     seconds=time.perf_counter() - start, error=message)


def _process(job: BagJob, show_progress: bool | None) -> tuple[int, int]:
    import torch

    opts = job.options
    if opts.torch_threads:
        torch.set_num_threads(opts.torch_threads)
    with contextlib.ExitStack() as stack:
        try:  # started first: its start-up overlaps with opening the bag
            writer: WriterProcess | bool = stack.enter_context(WriterProcess())
        except WRITER_UNAVAILABLE:
            writer = False  # no second process here: write from a thread
        return _process_with(job, show_progress, writer)


def _process_with(job: BagJob, show_progress: bool | None,
                  writer: WriterProcess | bool) -> tuple[int, int]:
    from lanetorch.output.records import full_record
    from lanetorch.pipeline import LaneDetector

    opts = job.options
    # fails early on a missing topic or broken bag; the detector only reads the frames
    images = BagImages(job.bag, opts.topic, writable=False)
    if len(images) == 0:
        raise InputError(f"{job.bag}: topic {opts.topic!r} has no messages")
    undistort = None
    if opts.calibration:
        from lanetorch.conditioning.calibration import Undistorter
        undistort = Undistorter.from_file(opts.calibration).apply
    batches = _batches(iter(images), max(1, opts.batch_size))
    first = next(batches)
    fps = opts.fps or _stamp_fps(first, opts.default_fps)
    out = job.out_dir
    out.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(out)  # what killed runs left here
    # If a previous run left a marker for an older input, it no longer describes the outputs.
    with contextlib.suppress(FileNotFoundError):
        (out / DONE_MARKER).unlink()
    wb, hb = opts.ckpt.bev_size
    frames = detected = 0
    with BagOutputs(out, fps, first[0].bgr.shape, (hb, wb, 3), writer) as outputs, \
            Progress(len(images), job.bag.name, enabled=show_progress) as progress:
        detector = LaneDetector(opts.ckpt, backend=opts.backend, resize=opts.resize,
                                undistort=undistort, quiet=True)
        source = str(job.bag)
        for batch in _chain_first(first, batches):
            results = detector.process([f.bgr for f in batch],
                                       [f"{source} message {f.index}" for f in batch])
            for f, r in zip(batch, results, strict=True):
                line = json.dumps(full_record(f.index, source, f.stamp_ns, r.record))
                annotated, birdseye = outputs.buffers()
                r.draw(annotated, birdseye)  # straight into the writer's shared memory
                outputs.write(annotated, birdseye, line, f.bag_time_ns or f.stamp_ns,
                              f.frame_id, f.stamp_ns)
                detected += r.detected
            frames += len(batch)
            progress.update(len(batch))
    return frames, detected


def _chain_first(first, rest):
    yield first
    yield from rest


# ------------------------------------------------------------------------------- running

def run_jobs(jobs: list[BagJob], workers: int = 1, ray_address: str | None = None,
             on_result: Callable[[BagResult], None] | None = None) -> list[BagResult]:
    """Run every job (in parallel processes, or Ray tasks with ``ray_address``); results come
    back in job order. ``on_result`` is called as each bag finishes."""
    on_result = on_result or (lambda r: None)
    results: dict[int, BagResult] = {}
    for i, job in enumerate(jobs):  # finished bags are skipped without starting a worker
        if (done := finished_result(job)) is not None:
            results[i] = done
            on_result(done)
    todo = [i for i in range(len(jobs)) if i not in results]
    pending = [jobs[i] for i in todo]
    if not pending:
        fresh = []
    elif ray_address:
        fresh = _run_ray(pending, ray_address, on_result)
    elif min(workers, len(pending)) <= 1:
        fresh = []
        for job in pending:
            fresh.append(process_bag(job))
            on_result(fresh[-1])
    else:
        fresh = _run_processes(pending, min(workers, len(pending)), on_result)
    results.update(zip(todo, fresh, strict=True))
    return [results[i] for i in range(len(jobs))]


class _Worker:
    """One worker process and its end of a pipe; it runs one job at a time."""

    def __init__(self, ctx):
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker_main, args=(child,), daemon=True)
        self.proc.start()
        child.close()
        self.job: int | None = None

    def stop(self, timeout: float = 10.0) -> None:
        with contextlib.suppress(OSError, ValueError):
            self.conn.send(None)
        self.proc.join(timeout)
        if self.proc.is_alive():
            self.proc.terminate()
            self.proc.join(5)
        self.conn.close()


def _worker_main(conn) -> None:
    """A worker: run the jobs it is sent until it gets None (or the parent is gone)."""
    import signal

    # Ctrl-C goes to the whole process group; the parent decides and stops the workers
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return
        if job is None:
            return
        conn.send(process_bag(job, False))


def _death(job: BagJob, exitcode: int | None) -> str:
    import signal

    if exitcode is not None and exitcode < 0:
        try:
            how = f"killed by signal {-exitcode} ({signal.Signals(-exitcode).name})"
        except ValueError:
            how = f"killed by signal {-exitcode}"
    else:
        how = f"exit code {exitcode}"
    return f"{job.bag}: the worker process died ({how}; out of memory?)"


def _run_processes(jobs, workers, on_result) -> list[BagResult]:
    """Jobs on ``workers`` processes. A worker that dies (killed, out of memory) fails the
    bag it was on and no other: a new worker takes its place for the bags still to do."""
    import multiprocessing
    from multiprocessing.connection import wait

    threads = max(1, (os.cpu_count() or 1) // workers)
    for job in jobs:
        if job.options.torch_threads is None:
            job.options.torch_threads = threads
    # spawn, not fork: forking a process that already runs torch threads can deadlock
    ctx = multiprocessing.get_context("spawn")
    todo = list(range(len(jobs)))
    results: dict[int, BagResult] = {}
    created = {i: not job.out_dir.exists() for i, job in enumerate(jobs)}
    pool: list[_Worker] = []
    try:
        while todo or any(w.job is not None for w in pool):
            for w in [w for w in pool if w.job is None and not w.proc.is_alive()]:
                w.conn.close()  # died between bags (killed): nothing of ours is lost
                pool.remove(w)
            while todo and (len(pool) < workers or any(w.job is None for w in pool)):
                idle = next((w for w in pool if w.job is None), None)
                if idle is None:
                    idle = _Worker(ctx)
                    pool.append(idle)
                i = todo.pop(0)
                idle.job = i
                try:
                    idle.conn.send(jobs[i])
                except (OSError, ValueError):
                    pass  # it died already: noticed below
            busy = [w for w in pool if w.job is not None]
            ready = wait([w.conn for w in busy] + [w.proc.sentinel for w in busy])
            for w in busy:
                i = w.job
                result, dead = None, w.proc.sentinel in ready
                if w.conn in ready:
                    try:
                        result = w.conn.recv()
                    except (EOFError, OSError):
                        dead = True  # its end of the pipe closed: it is exiting
                if result is None and dead:
                    w.proc.join(5)
                    job = jobs[i]
                    _clean_after_death(job, created[i])
                    result = BagResult(str(job.bag), str(job.out_dir), "failed",
                                       error=_death(job, w.proc.exitcode))
                    w.conn.close()
                    pool.remove(w)  # replaced by a fresh worker when there is work
                if result is not None:
                    w.job = None
                    results[i] = result
                    on_result(result)
    finally:
        for w in pool:
            if w.job is not None:  # interrupted: stop at once
                w.proc.terminate()
            w.stop()
            if w.job is not None:  # and leave no trace of the bag it was on
                _clean_after_death(jobs[w.job], created[w.job])
    return [results[i] for i in range(len(jobs))]


def _clean_after_death(job: BagJob, created: bool) -> None:
    """What a dead worker could not clean up itself: its temporaries, and its folder if
    it made it and it is empty."""
    quiet = 0
    for _ in range(50):  # the worker's writer process removes its own files: wait for it
        remove_stale_temporaries(job.out_dir)
        try:
            busy = any(".tmp" in p.name for p in job.out_dir.iterdir())
        except OSError:
            break
        quiet = 0 if busy else quiet + 1
        if quiet >= 2:
            break
        time.sleep(0.1)
    if created:
        with contextlib.suppress(OSError):
            job.out_dir.rmdir()


def check_ray_address(address: str, timeout_s: float = 5.0) -> None:
    """Refuse, in seconds, a ``--ray ADDRESS`` nothing answers at (``ray.init`` would
    retry for minutes): ``host:port`` or ``ray://host:port``; ``auto`` is always fine."""
    import socket

    if address == "auto":
        return
    hostport = address.split("://", 1)[-1].rstrip("/")
    host, _, port = hostport.rpartition(":")
    try:
        number = int(port)
        if not host or not 0 < number < 65536:
            raise ValueError
    except ValueError:
        raise InputError(f"--ray {address}: expected auto or HOST:PORT (e.g. 10.0.0.5:6379)"
                         ) from None
    try:
        socket.create_connection((host.strip("[]"), number), timeout=timeout_s).close()
    except OSError as exc:
        raise InputError(f"--ray {address}: no Ray cluster answers there "
                         f"({exc.strerror or exc})") from exc


def _run_ray(jobs, address: str, on_result) -> list[BagResult]:
    check_ray_address(address)
    try:
        import ray
    except ImportError as exc:
        raise InputError("--ray needs the optional dependency: pip install 'lanetorch[ray]'"
                         ) from exc
    started_here = False
    if not ray.is_initialized():
        if address == "auto":
            try:
                ray.init(address="auto", log_to_driver=False)
            except ConnectionError:  # no cluster running: start a local one
                ray.init(include_dashboard=False, log_to_driver=False)
                started_here = True
        else:
            ray.init(address=address, log_to_driver=False)
    try:
        task = ray.remote(num_cpus=1)(_ray_process_bag)
        for job in jobs:
            if job.options.torch_threads is None:
                job.options.torch_threads = 1
        refs = [task.remote(job) for job in jobs]
        index = {ref: i for i, ref in enumerate(refs)}
        results: dict[int, BagResult] = {}
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            i = index[done[0]]
            try:
                results[i] = ray.get(done[0])
            except Exception as exc:  # the task's worker died
                job = jobs[i]
                results[i] = BagResult(str(job.bag), str(job.out_dir), "failed",
                                       error=f"{job.bag}: ray task failed: {exc}")
            on_result(results[i])
        return [results[i] for i in range(len(jobs))]
    finally:
        if started_here:
            ray.shutdown()


def _ray_process_bag(job: BagJob) -> BagResult:
    return process_bag(job, False)


def summary_table(results: list[BagResult], what: str = "bag",
                  names: list[str] | None = None) -> str:
    """A plain-text table: input (``names``, default the file names), status, frames,
    detected %, frames/s, output folder; then the counts and one line per problem."""
    names = names or [Path(r.bag).name for r in results]
    head = (what, "status", "frames", "detected %", "frames/s", "output")
    rows = [(name, r.status, str(r.frames), f"{r.detected_pct:.1f}",
             f"{r.fps:.1f}", "-" if r.status == "failed" else r.out_dir)
            for name, r in zip(names, results, strict=True)]
    widths = [max(len(x) for x in col) for col in zip(head, *rows, strict=True)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    lines = [fmt.format(*head).rstrip(), fmt.format(*("-" * w for w in widths))]
    lines += [fmt.format(*row).rstrip() for row in rows]
    failed = [r for r in results if r.status == "failed"]
    partial = [r for r in results if r.status == "partial"]
    total = sum(r.frames for r in results)
    lines.append(f"{len(results)} {what}s, {total} frames, "
                 f"{sum(r.status == 'skipped' for r in results)} skipped (already done), "
                 f"{len(failed)} failed" + (f", {len(partial)} partial" if partial else ""))
    lines += [f"PARTIAL {r.error}" for r in partial]
    lines += [f"FAILED {r.error}" for r in failed]
    return "\n".join(lines)


def check_summary_json(path: str | Path | None) -> None:
    """Refuse a ``--summary-json`` that cannot be written, before any work is done."""
    if path is None:
        return
    from lanetorch.io.atomic import check_output_file

    p = Path(path)
    if p.is_dir():
        raise InputError(f"--summary-json {p}: is a folder; give a file name such as "
                         f"{p / 'summary.json'}")
    check_output_file(p, "--summary-json")


def run_bags(bags: list[str | Path], out: str | Path, options: BagOptions, workers: int = 1,
             ray_address: str | None = None, summary_json: str | Path | None = None,
             subfolders: bool | None = None, stream=None) -> int:
    """Process bags, print a line per finished bag and the summary; 1 if any bag failed."""
    stream = stream or sys.stdout
    check_summary_json(summary_json)
    jobs = plan_jobs(bags, out, options, subfolders)

    def report(r: BagResult) -> None:
        what = r.error if r.status == "failed" else \
            f"{r.bag}: {r.frames} frames, {r.fps:.1f} frames/s"
        print(f"[{r.status}] {what}", file=sys.stderr)

    results = run_jobs(jobs, workers, ray_address, report if len(jobs) > 1 else None)
    print(summary_table(results), file=stream)
    if summary_json:
        atomic_write_text(summary_json, json.dumps([asdict(r) for r in results], indent=1))
    return 1 if any(r.status == "failed" for r in results) else 0
