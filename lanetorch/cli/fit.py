"""Fit a checkpoint's thresholds and camera pose to labelled frames."""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import tempfile
from pathlib import Path

from lanetorch.cli import types
from lanetorch.errors import InputError, describe_error

HELP = "fit thresholds and bird's-eye geometry to labelled frames"


def add_arguments(p: argparse.ArgumentParser) -> None:
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--data", metavar="DIR", help="folder of labelled frames (with --format)")
    src.add_argument("--render", choices=["highway", "gem"],
                     help="render --frames synthetic frames of this scenario in memory")
    p.add_argument("--format", choices=["synthetic", "culane", "tusimple-masks", "kitti-road"],
                   default="synthetic",
                   help="label format of --data: a `lanetorch synth` folder, CULane "
                   ".lines.txt files, TuSimple instance masks, or the KITTI road layout "
                   "(training/image_2 + gt_image_2 ego-lane masks)")
    p.add_argument("--conditions", default=None, metavar="SETS",
                   help="with --render: generator conditions, e.g. shadow:0.5,worn; several "
                   "sets separated by ';' split the frames between them (one drive each; "
                   "'clear' is none)")
    p.add_argument("--drives", type=types.FIT_FRAMES, default=None, metavar="N",
                   help="with --render: split the frames between N drives (seeds SEED, "
                   "SEED+1, ...; each its own random road and world), the condition sets "
                   "taken in turn (default: one drive per condition set)")
    p.add_argument("--init", default=None, metavar="PRESET|FILE",
                   help="starting checkpoint: a preset name or a file (default: the hand-set "
                   "start that fits the data: the --render scenario's or the synthetic "
                   "folder's, else the one made for the frames' size, else culane-handset "
                   "moved to that size; the choice is printed)")
    p.add_argument("--out", required=True, metavar="JSON",
                   help="checkpoint JSON to write; the report (.report.json) and the "
                   "loss-curve picture (.loss.png) go beside it")
    p.add_argument("--steps", type=types.STEPS, default=300, metavar="N",
                   help="optimisation steps")
    p.add_argument("--frames", type=types.FIT_FRAMES, default=None, metavar="K",
                   help="use the first K frames (default: all; --render: 64)")
    p.add_argument("--skip", type=types.SKIP, default=0, metavar="K",
                   help="skip this many frames first")
    p.add_argument("--seed", type=types.SEED, default=0,
                   help="random seed of the rendered drives (--render) and of the fit")
    p.add_argument("--lane-width-m", type=types.LANE_WIDTH_M, default=3.6, metavar="M",
                   help="lane width assumed where labels carry none (real data)")
    p.add_argument("--fx", type=types.FOCAL_PX, default=None, metavar="PX",
                   help="with --data: the camera's focal length in pixels at the frames' size "
                        "(its data sheet, `lanetorch calibrate`, `lanetorch calibrate-road`), "
                        "held by the fit (default: the start's, scaled with the width)")
    p.add_argument("--name", help="name of the fitted checkpoint (default: from --out)")
    p.add_argument("--geometry-only", action="store_true", help="keep the thresholds")
    p.add_argument("--thresholds-only", action="store_true", help="keep the geometry")
    p.add_argument("--select-bands", action="store_true",
                   help="fit which threshold bands are on as well as their edges")
    p.add_argument("--bands", default=None, metavar="NAMES",
                   help="with --select-bands: the bands it may switch on or off, comma "
                        "separated (default: gradient,color,white_l,yellow_h,marking,edge)")
    p.add_argument("--threshold-fit", choices=["pixels", "detection"], default="pixels",
                   help="how the bands are fitted: the soft pixel loss (and with "
                        "--tune-detection the detection stage after it), or the detection "
                        "stage alone from the start's bands (real labels are too coarse for "
                        "pixel losses: a start fitted on synthetic frames, refined by the "
                        "lanes it finds)")
    p.add_argument("--detection-score", choices=["image", "road", "area"], default="image",
                   help="how the detection stage judges the lanes it finds against the labels: "
                        "in the image, within TuSimple's 20 px (per 1280 px of width) at each "
                        "labelled row (default); on the road, within 0.3 m; or by the "
                        "F-measure of the ego-lane area between them in the image, as the "
                        "KITTI road benchmark scores")
    p.add_argument("--tune-detection", action="store_true",
                   help="last, switch and move bands while the lanes found on the fit "
                        "frames improve (slower; see docs/fitting.md)")
    p.add_argument("--bev-range", choices=["camera", "init"], default="camera",
                   help="bird's-eye range of the result: from the fitted camera (near edge "
                        "at the image's bottom row, far edge where a 3 m dash still spans "
                        "4 rows; default) or the starting checkpoint's")


def threshold_stage(cfg, how: str):
    """The config of the thresholds-only stage: the soft pixel fit, or (``detection``) no
    pixel stage at all, the detection stage alone from the start's bands."""
    cfg = dataclasses.replace(cfg, fit_geometry=False)
    if how == "detection":
        cfg = dataclasses.replace(cfg, steps=0, coarse_step=0.0, select_bands=False,
                                  tune_detection=True)
    return cfg


def _init_checkpoint(spec: str):
    from lanetorch.checkpoint import load, load_preset

    path = Path(spec)
    return load(path) if path.suffix == ".json" or path.exists() else load_preset(spec)


def _output_paths(out: Path) -> list[Path]:
    stem = out.with_suffix("")
    return [out, Path(f"{stem}.report.json"), Path(f"{stem}.loss.png")]


def _save_or_rescue(ckpt, out: Path) -> Path | None:
    """Save the fitted checkpoint at ``out``; if that fails after all the fitting (the disk
    filled up, the folder went read-only), save it in the temporary folder instead and say
    where. Returns the rescue path, None when ``out`` was written."""
    try:
        ckpt.save(out)
        return None
    except OSError as exc:
        print(f"error: {describe_error(exc)}", file=sys.stderr)
        fd, rescue = tempfile.mkstemp(prefix=f"{out.stem}.", suffix=".json")
        os.close(fd)
        ckpt.save(rescue)
        print(f"the fitted checkpoint is saved at {rescue} instead", file=sys.stderr)
        return Path(rescue)


def _usable(frames) -> bool:
    """Whether any frame carries a label the fit can use (lane pixels or ego lanes)."""
    return any(bool(f.lane.any()) or f.ego is not None for f in frames)


def _default_init(args: argparse.Namespace) -> tuple[str, str]:
    """The start for a fit without --init, from the scenario or the frames' size."""
    import json

    from lanetorch.io.frames import read_image
    from lanetorch.io.labels import read_labels
    from training.handset import start_for

    if args.render:
        return start_for(scenario=args.render)
    data = Path(args.data)
    if args.format == "synthetic":
        meta = data / "dataset.json"
        try:
            scenario = json.loads(meta.read_text()).get("scenario")
        except (OSError, ValueError) as exc:
            raise InputError(f"{meta}: cannot read the scenario of the synthetic frames "
                             f"({exc}); name a start with --init") from exc
        if scenario in ("highway", "gem"):
            return start_for(scenario=scenario)
        raise InputError(f"{meta}: unknown scenario {scenario!r}; name a start with --init")
    labelled = read_labels(data, args.format)
    if args.skip >= len(labelled):
        raise InputError(f"{data}: --skip {args.skip} leaves none of the {len(labelled)} "
                         "labelled frames")
    h, w = read_image(labelled[args.skip].image_path).shape[:2]
    return start_for((w, h))


def run(args: argparse.Namespace) -> int:
    import torch

    from lanetorch.checkpoint import CheckpointError
    from lanetorch.geometry.bonnet import bonnet_top_rows, region_above
    from lanetorch.io.frames import read_image
    from lanetorch.io.labels import read_labels
    from training.adapt import adapt_to_image_size, with_focal_length
    from training.dataset import load_frames, render_frames
    from training.fit import FitConfig, candidate_thresholds
    from training.report import plot_loss_curves, write_report

    # fitting works on many small tensors: one thread avoids synchronisation costs that
    # made loading and fitting several times slower on a busy 2-core machine
    torch.set_num_threads(1)
    from lanetorch.io.atomic import check_output_file

    out = Path(args.out)
    try:
        if args.geometry_only and args.thresholds_only:
            raise InputError("--geometry-only and --thresholds-only together leave nothing "
                             "to fit; give one of them")
        for path in _output_paths(out):  # before the fit, not after it
            check_output_file(path)
        if args.init is None:
            args.init, why = _default_init(args)
            print(f"no --init given: starting from {args.init} ({why})")
        init = _init_checkpoint(args.init)
        cfg = FitConfig(steps=args.steps, seed=args.seed,
                        fit_thresholds=not args.geometry_only,
                        fit_geometry=not args.thresholds_only,
                        select_bands=args.select_bands, bev_range=args.bev_range,
                        tune_detection=args.tune_detection,
                        detection_score=args.detection_score)
        if args.bands:
            names = tuple(n.strip() for n in args.bands.split(",") if n.strip())
            unknown = sorted(set(names) - set(FitConfig().candidate_bands))
            if unknown or not names:
                raise InputError(f"--bands: unknown band(s) {', '.join(unknown) or '(none)'}; "
                                 f"choose from {', '.join(FitConfig().candidate_bands)}")
            cfg = dataclasses.replace(cfg, candidate_bands=names)
        if args.threshold_fit == "detection":
            cfg = dataclasses.replace(cfg, tune_detection=True)
        # the frames' feature planes: every candidate band's when the bands are fitted
        features_for = init
        if cfg.select_bands or cfg.tune_detection:
            features_for = dataclasses.replace(init, thresholds=candidate_thresholds(
                init.thresholds, cfg.candidate_bands))
        if args.render and args.fx is not None:
            raise InputError("--fx is for --data: the generator's camera is the scenario's")
        if args.render:
            data = f"synthetic {args.render} seed {args.seed} ({args.conditions or 'clear'})"
            sets = (args.conditions or "").split(";")
            n = args.frames or 64
            drives = args.drives or len(sets)
            if drives < 1 or drives > n:
                raise InputError(f"--drives {drives}: expected 1 to --frames ({n})")
            data += f", {drives} drives"
            frames = []
            for k in range(drives):
                count = n // drives + (1 if k < n % drives else 0)
                cond = sets[k % len(sets)]
                cond = None if cond.strip() in ("", "clear") else cond
                frames += render_frames(args.render, count, args.seed + k, features_for, cond)
        else:
            data = Path(args.data)
            if args.format != "synthetic":
                labelled = read_labels(data, args.format)
                if args.skip >= len(labelled):
                    raise InputError(f"{data}: --skip {args.skip} leaves none of the "
                                     f"{len(labelled)} labelled frames")
                h, w = read_image(labelled[args.skip].image_path).shape[:2]
                init = adapt_to_image_size(init, (w, h))
                features_for = adapt_to_image_size(features_for, (w, h))
                if args.fx is not None:
                    init = with_focal_length(init, args.fx)
                    features_for = with_focal_length(features_for, args.fx)
                    print(f"focal length {args.fx:.0f} px (given), held; the start's pose "
                          "refocused to keep its horizon")
                # the car's bonnet (and burnt-in text) is no road: out of the region of
                # interest, and the bird's-eye view starts above it
                chosen = labelled[args.skip:args.skip + args.frames if args.frames else None]
                bonnet = bonnet_top_rows([read_image(f.image_path) for f in chosen
                                          if f.image_size in (None, (w, h))])
                roi = region_above(bonnet, (w, h),
                                   top_row=float(init.roi[:, 1].min())
                                   if init.roi is not None else 0.0)
                if roi is not None:
                    init = dataclasses.replace(init, roi=roi)
                    features_for = dataclasses.replace(features_for, roi=roi)
                    cfg = dataclasses.replace(cfg, hood_rows_px=int(h - bonnet[w // 2]))
                    print(f"bonnet in view: rows {int(bonnet.min())}-{h - 1}, "
                          f"{h - int(bonnet[w // 2])} rows at the centre; kept out of the "
                          "region of interest")
            frames = load_frames(data, args.format, features_for, args.frames, args.skip,
                                 args.lane_width_m)
        if not _usable(frames):
            raise InputError(f"{data}: no frame carries a usable label (every lane mask is "
                             "empty and no ego lanes are labelled: are the labels empty, or "
                             "for images of another size?)")
    except (InputError, CheckpointError, ValueError, IndexError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"fitting {init.name} to {len(frames)} frames of {data} ({args.steps} steps)")
    try:
        result = _fit(args, init, frames, data, cfg)
    except ValueError as exc:  # e.g. "no loss term applies": no usable label after all
        print(f"error: {data}: cannot fit: {exc}", file=sys.stderr)
        return 2
    ckpt = result.checkpoint
    ckpt.name = args.name or out.stem
    ckpt.notes = f"fitted from {args.init} on {len(frames)} frames of {data}, {args.steps} steps"
    if _save_or_rescue(ckpt, out) is not None:
        return 1
    stem = out.with_suffix("")
    report = {"checkpoint": str(out), "data": str(data),
              "format": "synthetic" if args.render else args.format,
              "init": args.init, "frames": [f.source for f in frames],
              "seconds": round(result.seconds, 2), "config": dataclasses.asdict(cfg),
              "band_selection": result.selection, "detection_tuning": result.detection,
              "before": result.before, "after": result.after,
              "loss": {k: [round(v, 6) for v in vals] for k, vals in result.history.items()}}
    write_report(f"{stem}.report.json", report)
    plot_loss_curves(result.history, f"{stem}.loss.png", title=f"fit {ckpt.name}")
    print(f"wrote {out}, {stem}.report.json, {stem}.loss.png ({result.seconds:.1f} s)")
    for key in ("thresholds", "camera"):
        print(f"  {key}: {result.before[key]} -> {result.after[key]}")
    return 0


def _fit(args, init, frames, data, cfg):
    from training.dataset import load_frames
    from training.fit import candidate_thresholds, fit

    if not args.render and args.format != "synthetic" and cfg.fit_geometry and \
            cfg.fit_thresholds:
        # a new real camera: the start's geometry may be far off, and the pixels that count
        # for the thresholds are those the bird's-eye view sees. So the geometry first (the
        # labelled polylines alone), then the thresholds over the view it gives.
        stage = fit(init, frames, dataclasses.replace(cfg, fit_thresholds=False, w_mask=0.0,
                                                      select_bands=False,
                                                      tune_detection=False))
        before = stage.before
        init = stage.checkpoint
        features_for = init
        if cfg.select_bands or cfg.tune_detection:
            features_for = dataclasses.replace(init, thresholds=candidate_thresholds(
                init.thresholds, cfg.candidate_bands))
        frames = load_frames(data, args.format, features_for, args.frames, args.skip,
                             args.lane_width_m)
        result = fit(init, frames, threshold_stage(cfg, args.threshold_fit))
        result.before = before
    elif args.render and cfg.fit_geometry and cfg.fit_thresholds and \
            _world(args.render) == "varied":
        # the varied world mounts the camera a little differently in every drive (pitch
        # +-1 deg, height +-8 cm): one pose cannot fit many drives (the compromise came out
        # a degree off), so the scenario's camera is fitted on the plain world, whose
        # drives share it, and the thresholds on the varied drives with that camera
        from synthetic_data import SCENARIOS
        from training.dataset import render_frames

        plain = SCENARIOS[args.render].replace(world="plain")
        geo_frames = []
        for k in range(4):
            geo_frames += render_frames(plain, 6, args.seed + k, init)
        stage = fit(init, geo_frames, dataclasses.replace(
            cfg, fit_thresholds=False, w_mask=0.0, select_bands=False, tune_detection=False),
            progress=False)
        print(f"camera fitted on {len(geo_frames)} plain-world frames: "
              f"{_camera_text(stage.checkpoint.camera)}")
        geometry = stage.checkpoint
        init = dataclasses.replace(init, src_points=geometry.src_points,
                                   dst_points=geometry.dst_points,
                                   image_to_bev=geometry.image_to_bev,
                                   bev_size=geometry.bev_size, camera=geometry.camera)
        result = fit(init, frames, dataclasses.replace(cfg, fit_geometry=False))
        result.before = stage.before
    else:
        if args.threshold_fit == "detection":
            # the pose still descends; the bands stay where they start until the last stage
            cfg = dataclasses.replace(cfg, coarse_step=0.0, select_bands=False,
                                      lr_threshold=0.0)
        result = fit(init, frames, cfg)
    return result


def _world(scenario: str) -> str:
    from synthetic_data import SCENARIOS

    return getattr(SCENARIOS[scenario], "world", "plain")


def _camera_text(camera: dict) -> str:
    import math

    return (f"pitch {math.degrees(camera['pitch']):.2f} deg, yaw "
            f"{math.degrees(camera['yaw']):.2f} deg, roll {math.degrees(camera['roll']):.2f} "
            f"deg, height {camera['height_m']:.3f} m")
