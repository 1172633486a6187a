"""Make the documentation pictures of the generator (a developer tool, not the generator).

    .venv/bin/python synthetic_data/make_figures.py [--out docs/images]

* ``synthetic_grid.png``: both scenarios, clean and under every condition at strength 1
  (highway: its varied world).
* ``synthetic_vs_real.jpg``: real KITTI road frames (``um``, read from ``../shared/data``)
  beside varied-world highway frames of as many seeds, the plain world below for contrast.
* ``synthetic_gem_vs_sim.png``: a ``gem`` frame beside the simulator's ``test.png`` (read
  from ``../shared/data``; this tool may read it, the generator never does).
* ``synthetic_labels.png``: a frame with its labelled polylines and lane mask.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parent.parent
SHARED = Path(os.environ.get("LANETORCH_SHARED_DATA", REPO.parent / "shared" / "data"))
PNG_OPTS = [cv2.IMWRITE_PNG_COMPRESSION, 9]
SEEDS = {"highway": 11, "gem": 4}


def _frame(scenario: str, conditions=None, seed: int | None = None, index: int = 0):
    from synthetic_data import render_sequence
    seed = SEEDS[scenario] if seed is None else seed
    frames = list(render_sequence(scenario, n_frames=index + 1, seed=seed,
                                  conditions=conditions))
    return frames[-1]


def _tile(rgb: np.ndarray, size: tuple[int, int], text: str) -> np.ndarray:
    bgr = cv2.resize(np.ascontiguousarray(rgb[:, :, ::-1]), size, interpolation=cv2.INTER_AREA)
    cv2.rectangle(bgr, (0, 0), (min(size[0], 9 + 8 * len(text)), 16), (0, 0, 0), -1)
    cv2.putText(bgr, text, (3, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1,
                cv2.LINE_AA)
    return bgr


def _posterise(bgr: np.ndarray, levels: int = 32) -> np.ndarray:
    """Fewer grey levels per channel: the PNG stays small, the picture looks the same."""
    step = 256 / levels
    return np.clip(np.floor(bgr / step) * step + step / 2, 0, 255).astype(np.uint8)


def grid(out: Path) -> Path:
    from synthetic_data import CONDITIONS
    names = (None,) + CONDITIONS
    sections = []
    for scenario, size, cols in (("highway", (310, 94), 4), ("gem", (206, 155), 6)):
        tiles = [_tile(_frame(scenario, {n: 1.0} if n else None).rgb, size,
                       f"{scenario} {n or 'clean'}") for n in names]
        blank = np.zeros_like(tiles[0])
        while len(tiles) % cols:
            tiles.append(blank)
        rows = [np.hstack(tiles[i:i + cols]) for i in range(0, len(tiles), cols)]
        sections.append(np.vstack(rows))
    width = max(s.shape[1] for s in sections)
    sections = [cv2.copyMakeBorder(s, 0, 4, 0, width - s.shape[1], cv2.BORDER_CONSTANT)
                for s in sections]
    path = out / "synthetic_grid.png"
    cv2.imwrite(str(path), _posterise(np.vstack(sections)), PNG_OPTS)
    return path


REAL_FRAMES = ("um_000002", "um_000012", "um_000026", "um_000037", "um_000042", "um_000046")
VARIED_SEEDS = (1004, 1011, 1017, 1019, 1021, 1013)


def synthetic_vs_real(out: Path) -> Path | None:
    """Real KITTI frames (left) beside varied-world frames (right), plain world below."""
    from synthetic_data import render_sequence
    real_dir = SHARED / "kitti_road" / "training" / "image_2"
    if not real_dir.is_dir():
        print(f"skipping synthetic_vs_real.jpg: {real_dir} is absent", file=sys.stderr)
        return None
    size = (414, 125)
    real = [_tile(cv2.imread(str(real_dir / f"{n}.png"))[:, :, ::-1], size, f"real KITTI {n}")
            for n in REAL_FRAMES]
    synth = [_tile(next(iter(render_sequence("highway", n_frames=1, seed=s))).rgb, size,
                   f"synthetic highway seed {s}") for s in VARIED_SEEDS]
    plain = [_tile(next(iter(render_sequence("highway", n_frames=1, seed=s, world="plain")))
                   .rgb, size, f"plain world seed {s}") for s in VARIED_SEEDS[:2]]
    rows = [np.hstack([r, np.zeros((size[1], 6, 3), np.uint8), s])
            for r, s in zip(real, synth, strict=True)]
    rows.append(np.hstack([plain[0], np.zeros((size[1], 6, 3), np.uint8), plain[1]]))
    sep = np.zeros((4, rows[0].shape[1], 3), np.uint8)
    grid_img = np.vstack([x for r in rows for x in (r, sep)][:-1])
    path = out / "synthetic_vs_real.jpg"
    cv2.imwrite(str(path), grid_img, [cv2.IMWRITE_JPEG_QUALITY, 82])
    return path


def gem_vs_sim(out: Path) -> Path | None:
    sim_path = SHARED / "mp1" / "frames" / "test.png"
    if not sim_path.is_file():
        print(f"skipping synthetic_gem_vs_sim.png: {sim_path} is absent", file=sys.stderr)
        return None
    sim = cv2.imread(str(sim_path), cv2.IMREAD_COLOR)
    ours = _frame("gem", seed=0).rgb[:, :, ::-1]
    size = (480, 360)
    left = cv2.resize(ours, size, interpolation=cv2.INTER_AREA)
    right = cv2.resize(sim, size, interpolation=cv2.INTER_AREA)
    for img, text in ((left, "synthetic gem (seed 0)"), (right, "Gazebo simulator test.png")):
        cv2.rectangle(img, (0, 0), (12 + 9 * len(text), 20), (0, 0, 0), -1)
        cv2.putText(img, text, (5, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1,
                    cv2.LINE_AA)
    path = out / "synthetic_gem_vs_sim.png"
    cv2.imwrite(str(path), _posterise(np.hstack([left, np.zeros((360, 6, 3), np.uint8),
                                                 right])), PNG_OPTS)
    return path


def labels_picture(out: Path) -> Path:
    from synthetic_data import render_sequence
    frame = next(iter(render_sequence("highway", n_frames=1, seed=5, params={
        "road_kind": "urban", "right_border": "kerb"})))
    bgr = np.ascontiguousarray(frame.rgb[:, :, ::-1])
    colours = {"ego_left": (0, 0, 255), "ego_right": (0, 255, 0), "other": (255, 128, 0)}
    overlay = bgr.copy()
    lut = np.array([(0, 0, 0)] + [(255, 0, 255), (0, 200, 255), (255, 255, 0), (0, 128, 255),
                                  (128, 255, 0), (255, 0, 128), (128, 128, 255)] * 4, np.uint8)
    m = frame.mask > 0
    overlay[m] = lut[frame.mask[m]]
    for lane in frame.label["lanes"]:
        for x, y in lane["points_px"]:
            centre = (int(round(x)), int(round(y)))
            if lane["kind"] == "kerb":     # kerbs: rings, paint: dots
                cv2.circle(overlay, centre, 4, colours[lane["role"]], 2, cv2.LINE_AA)
            else:
                cv2.circle(overlay, centre, 3, colours[lane["role"]], -1, cv2.LINE_AA)
    both = np.vstack([bgr, overlay])
    small = cv2.resize(both, (828, 500), interpolation=cv2.INTER_AREA)
    path = out / "synthetic_labels.png"
    cv2.imwrite(str(path), _posterise(small), PNG_OPTS)
    return path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default=str(REPO / "docs" / "images"))
    a = p.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    for path in (grid(out), synthetic_vs_real(out), gem_vs_sim(out), labels_picture(out)):
        if path is not None:
            print(f"wrote {path} ({path.stat().st_size // 1024} KiB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
