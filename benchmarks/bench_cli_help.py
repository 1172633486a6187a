"""How fast `lanetorch --help` and every `lanetorch CMD --help` answer (target: 0.3 s).

    .venv/bin/python benchmarks/bench_cli_help.py [--rounds 5]

Each call is a fresh interpreter running the installed ``lanetorch`` entry point (what a
user types), timed wall-clock from start to exit; medians over the rounds. For scale it
also times a bare ``python -c pass`` and ``python -c "import torch"`` in the same rounds.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

TARGET_S = 0.3
COMMANDS = ["detect", "demo", "synth", "fit", "eval", "info", "ros", "filters", "calibrate"]


def _time(cmd: list[str]) -> float:
    t = time.perf_counter()
    subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
    return time.perf_counter() - t


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=5, help="calls of each (default 5)")
    a = p.parse_args(argv)
    exe = Path(sys.executable).with_name("lanetorch")
    entry = [str(exe)] if exe.exists() else [sys.executable, "-m", "lanetorch"]
    jobs = {"python -c pass": [sys.executable, "-c", "pass"],
            "python -c 'import torch'": [sys.executable, "-c", "import torch"],
            "lanetorch --help": entry + ["--help"],
            "lanetorch --version": entry + ["--version"],
            **{f"lanetorch {c} --help": entry + [c, "--help"] for c in COMMANDS}}
    times: dict[str, list[float]] = {k: [] for k in jobs}
    for _ in range(a.rounds):
        for name, cmd in jobs.items():  # alternating, so load changes hit all alike
            times[name].append(_time(cmd))
    worst = 0.0
    for name, ts in times.items():
        med = statistics.median(ts)
        if name.startswith("lanetorch"):
            worst = max(worst, med)
        print(f"{name:28s} median {med:.3f} s  (min {min(ts):.3f}, max {max(ts):.3f})")
    ok = worst < TARGET_S
    print(f"slowest lanetorch call: {worst:.3f} s / target {TARGET_S} s: "
          f"{'OK' if ok else 'TOO SLOW'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
