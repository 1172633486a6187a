"""Synthetic scene generator speed at 1242x375 (the highway scenario): frames/s.

    .venv/bin/python benchmarks/bench_synth.py [--frames 60] [--workers 2] [--rounds 1]

Prints frames/s for rendering alone, rendering plus labels, a few conditions, and the
throughput of ``--workers`` processes rendering in parallel (one sequence each, one torch
thread each: on a shared machine that beats intra-op threads). The highway rows render the
scenario's default varied world over six sequences (six worlds: urban roads with kerbs and
scenery, motorways, ...; their cost differs), ``--frames`` frames in all; the plain world's
row renders the one sequence the benchmark always used, side by side. The target is
50 frames/s with labels on one core. The load average is printed because other jobs on the
machine slow every wall-clock figure; frames per CPU-second (one thread) is what one idle
core gives. ``--rounds`` repeats every row and prints each round and the median.

``--against REV`` (a git revision of this repository) also renders the highway rows'
frames with the generator of ``REV`` in the same process, frame by frame alternating with
this checkout's (so both see the same machine), and prints the ratio of their CPU time
per frame (``REV``'s over this checkout's: above 1 means this checkout is faster), and
whether the two give the same frames.
"""

from __future__ import annotations

import argparse
import importlib
import multiprocessing as mp
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TARGET_FPS = 50.0
SEEDS = (1, 2, 3, 4, 5, 6)


def _time_render(scenario: str, frames: int, conditions, labels: bool,
                 seeds=SEEDS, world: str | None = None) -> tuple[float, float]:
    """(wall frames/s, frames per CPU-second of this process) over ``seeds`` sequences."""
    from synthetic_data.sequence import Scene
    scenes = [Scene(scenario, seed, conditions, world=world) for seed in seeds]
    per = max(1, frames // len(scenes))
    jobs = []
    for scene in scenes:
        scene.frame(0)                               # warm-up: textures, caches
        scene.sequence_params()
        jobs += [(scene, i) for i in range(1, per + 1)]
    specs = [(scene, scene.spec(i)) for scene, i in jobs]
    t, c = time.perf_counter(), time.process_time()
    if labels:
        for scene, i in jobs:
            scene.frame(i)
    else:
        for scene, spec in specs:
            scene.renderer.render(spec)
    n = len(jobs)
    return n / (time.perf_counter() - t), n / (time.process_time() - c)


def _load_revision(rev: str, into: str):
    """``synthetic_data`` of git revision ``rev`` as the package ``synthetic_data_rev``
    (its files copied under ``into`` with their imports renamed)."""
    root = Path(__file__).resolve().parents[1]
    tar = subprocess.run(["git", "-C", str(root), "archive", rev, "synthetic_data"],
                         check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", into], input=tar, check=True)
    pkg = Path(into) / "synthetic_data_rev"
    (Path(into) / "synthetic_data").rename(pkg)
    for f in pkg.glob("*.py"):
        f.write_text(re.sub(r"\bsynthetic_data\b", "synthetic_data_rev", f.read_text()))
    sys.path.insert(0, into)
    return importlib.import_module("synthetic_data_rev.sequence")


def _time_against(rev: str, frames: int, rounds: int) -> None:
    """CPU time per frame (with labels) of this checkout and of ``rev``, alternating frame
    by frame over the highway rows' sequences; same frames or not."""
    import numpy as np

    from synthetic_data.sequence import Scene
    with tempfile.TemporaryDirectory() as tmp:
        old_seq = _load_revision(rev, tmp)
        pairs = [(Scene("highway", s, None), old_seq.Scene("highway", s, None))
                 for s in SEEDS]
        per = max(1, frames // len(pairs))
        for new, old in pairs:
            new.frame(0), old.frame(0)
        ratios, same = [], True
        for k in range(rounds):
            t_new = t_old = 0.0
            for j, (new, old) in enumerate(pairs):
                for i in range(1, per + 1):
                    order = (new, old) if (i + j + k) % 2 else (old, new)
                    got = {}
                    for scene in order:
                        c = time.process_time()
                        got[scene is new] = scene.frame(i)
                        dt = time.process_time() - c
                        if scene is new:
                            t_new += dt
                        else:
                            t_old += dt
                    a, b = got[True], got[False]
                    same &= (np.array_equal(a.rgb, b.rgb) and np.array_equal(a.mask, b.mask)
                             and a.label == b.label)
            n = per * len(pairs)
            ratios.append(t_old / t_new)
            print(f"[{k + 1}/{rounds}] against {rev}: this checkout {n / t_new:6.1f}, {rev} "
                  f"{n / t_old:6.1f} frames per CPU-second with labels; ratio "
                  f"{t_old / t_new:.3f}")
        print(f"  speed-up of this checkout over {rev} ({rev}'s CPU time per frame / this "
              f"checkout's, alternating; above 1: faster): median "
              f"{statistics.median(ratios):.3f} ({min(ratios):.3f}-{max(ratios):.3f}); "
              f"frames, masks and labels {'identical' if same else 'DIFFERENT'}")


def _worker(args) -> tuple[int, float]:
    scenario, frames, seed = args
    from synthetic_data.sequence import Scene
    scene = Scene(scenario, seed, None)
    scene.frame(0)
    t = time.perf_counter()
    for i in range(1, frames + 1):
        scene.frame(i)
    return frames, time.perf_counter() - t


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=60)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--rounds", type=int, default=1)
    p.add_argument("--against", metavar="REV", default=None,
                   help="also time the generator of this git revision, alternating")
    a = p.parse_args(argv)
    print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    rows = [
        ("highway render only", "highway", None, False, SEEDS, None),
        ("highway render + labels", "highway", None, True, SEEDS, None),
        ("highway plain world render + labels", "highway", None, True, (1,), "plain"),
        ("highway shadow,vehicles + labels", "highway", {"shadow": 1.0, "vehicles": 1.0}, True,
         SEEDS, None),
        ("highway snow + labels", "highway", {"snow": 1.0}, True, SEEDS, None),
        ("gem 640x480 render + labels", "gem", None, True, (1,), None),
    ]
    results: dict[str, list[tuple[float, float]]] = {r[0]: [] for r in rows}
    for k in range(a.rounds):
        for name, scenario, cond, labels, seeds, world in rows:
            fps, cpu_fps = _time_render(scenario, a.frames, cond, labels, seeds, world)
            results[name].append((fps, cpu_fps))
            tag = f"[{k + 1}/{a.rounds}] " if a.rounds > 1 else ""
            print(f"{tag}{name:38s} {fps:7.1f} frames/s wall ({fps / TARGET_FPS:.2f}x the 50 "
                  f"fps target), {cpu_fps:7.1f} per CPU-second on one core")
    if a.rounds > 1:
        print("median over rounds:")
        for name, vals in results.items():
            fps = statistics.median(v[0] for v in vals)
            cpu = statistics.median(v[1] for v in vals)
            print(f"  {name:38s} {fps:7.1f} frames/s wall, {cpu:7.1f} per CPU-second")
    if a.against:
        _time_against(a.against, a.frames, max(a.rounds, 1))
    if a.workers > 1:
        ctx = mp.get_context("spawn")
        t = time.perf_counter()
        with ctx.Pool(a.workers) as pool:
            done = pool.map(_worker, [("highway", a.frames, s) for s in range(a.workers)])
        wall = time.perf_counter() - t
        per = [n / dt for n, dt in done]
        total = sum(per)
        print(f"{a.workers} processes, render + labels          {total:7.1f} frames/s in all "
              f"({total / TARGET_FPS:.2f}x target; {wall:.1f} s wall incl. start-up)")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
