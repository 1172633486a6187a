"""The built-in demo: render a 10-second synthetic highway drive (curves, tree and bridge
shadows) with the scene generator, then detect lanes in it with the highway checkpoint."""

from __future__ import annotations

import argparse

from lanetorch.cli import types

HELP = "render a synthetic highway drive and detect lanes in it"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="demo_out", metavar="DIR",
                   help="output folder: input/ (the rendered drive), annotated.mp4, "
                   "birdseye.mp4, the per-frame PNGs and lanes.jsonl")
    p.add_argument("--seconds", type=types.SECONDS, default=10.0, metavar="S",
                   help="length of the drive in seconds, at the scenario's 10 frames/s")
    p.add_argument("--seed", type=types.SEED, default=1,
                   help="scene generator seed: the same seed renders the same drive")
    p.add_argument("--preset", default="highway", metavar="NAME",
                   help="checkpoint to detect with (a 1242x375 one: the drive is the "
                   "highway scenario)")


def run(args: argparse.Namespace) -> int:
    from lanetorch.checkpoint import load_preset
    from lanetorch.cli import main
    from lanetorch.io.atomic import prepare_output_folder
    from synthetic_data import SCENARIOS, write_dataset

    load_preset(args.preset)  # a wrong name is refused before the drive is rendered
    out = prepare_output_folder(args.out)
    scenario = SCENARIOS["highway"]
    n_frames = max(1, int(round(args.seconds * scenario.rate_hz)))
    print(f"rendering {n_frames} frames of a synthetic highway drive into {out / 'input'}")
    write_dataset(out / "input", "highway", n_frames, args.seed,
                  conditions={"shadow": 0.6}, video=True)
    # the PNG frames, not video.mp4: mp4 encoders drop the odd 375th row
    code = main(["detect", str(out / "input" / "frames"), "--preset", args.preset,
                 "--sequence", "--fps", str(scenario.rate_hz), "--out", str(out)])
    if code == 0:
        print(f"open {out / 'annotated.mp4'} to watch the result")
    return code
