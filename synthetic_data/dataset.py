"""Write and read labelled synthetic datasets.

Layout of ``DIR``::

    frames/000000.png   RGB frame (a normal PNG)
    masks/000000.png    uint8 lane ids (0 background, k = lane id k)
    labels.jsonl        one label record per frame (see docs/synthetic.md)
    dataset.json        scenario, generator parameters, seed, count
    video.mp4           optional, mp4v at the scenario's rate
    camera.bag          optional ROS1 bag, sensor_msgs/Image bgr8 on camera/image_raw
"""

from __future__ import annotations

import json
import multiprocessing as mp
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import cv2
import numpy as np

from lanetorch.errors import InputError
from lanetorch.io.atomic import atomic_path, atomic_write_text
from lanetorch.io.progress import Progress
from synthetic_data.conditions import parse_conditions
from synthetic_data.scenarios import Scenario, get_scenario
from synthetic_data.sequence import Scene

DATASET_FORMAT = "lanetorch-synthetic/1"
GENERATOR_VERSION = 2        # bump when the same seed renders different pixels (2: varied world)
BAG_TOPIC = "camera/image_raw"


def _write_png(path: Path, img: np.ndarray) -> None:
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), img):
            raise OSError(f"{path}: could not write PNG")


_WORKER_SCENES: dict[str, Scene] = {}
CHUNK_FRAMES = 6


def _render_chunk(job: tuple) -> list[str]:
    """Worker: render frames ``indices`` of one scene into ``out``; return label lines."""
    scenario, seed, conds, params, indices, out = job
    key = json.dumps([scenario.name, seed, conds, params], sort_keys=True)
    scene = _WORKER_SCENES.get(key)
    if scene is None:
        _WORKER_SCENES.clear()
        scene = _WORKER_SCENES[key] = Scene(scenario, seed, conds, params)
    seq = scene.sequence_params()
    lines = []
    for i in indices:
        frame = scene.frame(i, seq)
        _write_png(out / frame.label["image"], np.ascontiguousarray(frame.rgb[:, :, ::-1]))
        _write_png(out / frame.label["mask"], frame.mask)
        lines.append(json.dumps(frame.label, separators=(",", ":")))
    return lines


def _read_frame(out: Path, i: int) -> np.ndarray:
    bgr = cv2.imread(str(out / "frames" / f"{i:06d}.png"), cv2.IMREAD_COLOR)
    if bgr is None:
        raise InputError(f"{out / 'frames' / f'{i:06d}.png'}: cannot read back the frame")
    return bgr


def write_dataset(out_dir: str | Path, scenario: str | Scenario = "highway", n_frames: int = 100,
                  seed: int = 0, conditions: dict | str | None = None, video: bool = False,
                  bag: bool = False, progress: bool | None = True,
                  params: dict | None = None, workers: int = 1,
                  world: str | None = None) -> Path:
    """Render ``n_frames`` of one drive into ``out_dir``; returns ``out_dir``.

    ``progress``: ``True`` draws a bar on a terminal, ``False`` is silent. ``workers`` > 1
    renders and encodes in that many processes (the bytes do not change: every frame
    depends only on the seed and its index). ``world``: ``"plain"`` or ``"varied"``
    instead of the scenario's own.
    """
    out = Path(out_dir)
    scn = get_scenario(scenario, world)
    conds = parse_conditions(conditions)
    if n_frames < 1:
        raise ValueError(f"n_frames must be at least 1, got {n_frames}")
    (out / "frames").mkdir(parents=True, exist_ok=True)
    (out / "masks").mkdir(parents=True, exist_ok=True)
    chunks = [list(range(i, min(i + CHUNK_FRAMES, n_frames)))
              for i in range(0, n_frames, CHUNK_FRAMES)]
    jobs = [(scn, int(seed), conds, dict(params or {}), idx, out) for idx in chunks]
    lines: list[str] = []
    with Progress(n_frames, f"synth {scn.name}", enabled=None if progress else False) as bar:
        if workers > 1 and len(chunks) > 1:
            ctx = mp.get_context("spawn")     # torch and fork do not mix
            with ProcessPoolExecutor(min(workers, len(chunks)), mp_context=ctx) as pool:
                for part in pool.map(_render_chunk, jobs):
                    lines.extend(part)
                    bar.update(len(part))
        else:
            for job in jobs:
                part = _render_chunk(job)
                lines.extend(part)
                bar.update(len(part))
    _WORKER_SCENES.clear()
    if video:
        with atomic_path(out / "video.mp4") as tmp:
            writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), scn.rate_hz,
                                     tuple(scn.camera.image_size))
            if not writer.isOpened():
                raise OSError(f"{out / 'video.mp4'}: OpenCV cannot open an mp4v writer")
            try:
                for i in range(n_frames):
                    writer.write(_read_frame(out, i))
            finally:
                writer.release()
    atomic_write_text(out / "labels.jsonl", "\n".join(lines) + "\n")
    if bag:
        from lanetorch.io.rosbag import write_image_bag  # lazily: rosbags is heavy

        def frames_bgr() -> Iterator[np.ndarray]:   # read back: never all frames in memory
            for i in range(n_frames):
                yield _read_frame(out, i)

        write_image_bag(out / "camera.bag", frames_bgr(), topic=BAG_TOPIC,
                        rate_hz=scn.rate_hz, frame_id="camera")
    meta = {"format": DATASET_FORMAT, "scenario": scn.name, "seed": int(seed),
            "generator_version": GENERATOR_VERSION,
            "count": n_frames, "conditions": conds, "rate_hz": scn.rate_hz,
            "params": json.loads(lines[0])["params"], "generator": scn.to_json(),
            "files": {"labels": "labels.jsonl", "video": "video.mp4" if video else None,
                      "bag": "camera.bag" if bag else None}}
    atomic_write_text(out / "dataset.json", json.dumps(meta, indent=2) + "\n")
    return out


def read_dataset(path: str | Path) -> list[dict]:
    """Labels of a dataset folder, each with absolute ``image_path`` and ``mask_path``.

    Raises :class:`lanetorch.errors.InputError` naming the file and the problem.
    """
    root = Path(path)
    labels = root / "labels.jsonl" if root.is_dir() else root
    if not labels.is_file():
        raise InputError(f"{labels}: no labels.jsonl (not a synthetic dataset folder)")
    out = []
    for lineno, line in enumerate(labels.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
            rec["image_path"] = str((labels.parent / rec["image"]).resolve())
            rec["mask_path"] = str((labels.parent / rec["mask"]).resolve())
        except (json.JSONDecodeError, KeyError, TypeError) as exc:
            raise InputError(f"{labels}: line {lineno}: not a synthetic label ({exc})") from exc
        out.append(rec)
    if not out:
        raise InputError(f"{labels}: no labelled frames")
    return out
