"""Real vs synthetic road statistics (a developer tool, not the generator).

    .venv/bin/python synthetic_data/realism.py [--seeds 40] [--frames 2] [--world varied]

Compares the pixels of the road region of the real KITTI road frames (``um_*``, their
road masks; read from ``../shared/data``, which the generator never reads) with those of
synthetic ``highway`` frames (the road surface between the asphalt's edges, from the
generator's own geometry): grey level, HLS saturation and lightness, Sobel magnitude (raw
and scaled per frame to its maximum, as the gradient threshold scales it), the share of
pixels clearly brighter than the road around them (paint, sealant, glare), and, per frame,
the road's median grey. For each it prints quantiles of both and two coverage figures:

* ``overlap``: histogram intersection (1 = the same distribution);
* ``real outside``: the share of real pixels in bins where the synthetic density is under
  a tenth of the real one (0 = the synthetic distribution covers the real one).

Nothing is fitted to the real frames here: the figures only say where the world's ranges
fall short.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parent.parent
SHARED = Path(os.environ.get("LANETORCH_SHARED_DATA", REPO.parent / "shared" / "data"))
KITTI = SHARED / "kitti_road" / "training"
QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)
# statistic -> (histogram range, bins)
STATS = {"grey": (0, 256, 64), "hls_s": (0, 256, 64), "hls_l": (0, 256, 64),
         "sobel": (0, 400, 80), "sobel_scaled": (0, 256, 64),
         "brighter_than_local_road": (0, 1, 2)}


def region_stats(rgb: np.ndarray, region: np.ndarray) -> dict[str, np.ndarray]:
    """Per-pixel statistics (1-D arrays) of an RGB uint8 frame inside ``region`` (bool)."""
    grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    hls = cv2.cvtColor(rgb, cv2.COLOR_RGB2HLS)
    g = grey.astype(np.float32)
    gx = cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=3)
    mag = np.sqrt(gx * gx + gy * gy)
    scaled = 255.0 * mag / max(float(mag.max()), 1e-6)
    # "brighter than the local road": 25 grey levels above the median of a 31 px window
    local = cv2.medianBlur(grey, 31).astype(np.float32)
    bright = (g > local + 25.0).astype(np.float32)
    return {"grey": g[region], "hls_s": hls[..., 2][region].astype(np.float32),
            "hls_l": hls[..., 1][region].astype(np.float32), "sobel": mag[region],
            "sobel_scaled": scaled[region], "brighter_than_local_road": bright[region]}


def kitti_frames():
    """(rgb, road region) of the KITTI ``um`` training frames."""
    for img_path in sorted((KITTI / "image_2").glob("um_*.png")):
        gt = cv2.imread(str(KITTI / "gt_image_2" / img_path.name.replace("um_", "um_road_")))
        rgb = cv2.imread(str(img_path))[:, :, ::-1]
        if gt is None or rgb is None:
            continue
        road = (gt[..., 0] > 200) & (gt[..., 2] > 200) & (gt[..., 1] < 50)
        yield np.ascontiguousarray(rgb), road


def _plain_road_area(label: dict) -> np.ndarray:
    """The plain world's asphalt between its edges, from a label's pose and homography
    (its frames carry no area masks)."""
    import torch

    from synthetic_data.road import RoadPose, ground_to_road
    w, h = label["image_size"]
    lay = label["params"]["layout"]
    pose = RoadPose(label["s_m"], label["curvature_inv_m"], label["ego_offset_m"],
                    label["heading_rad"])
    K = np.array([[label["camera"]["fx"], 0, label["camera"]["cx"]],
                  [0, label["camera"]["fy"], label["camera"]["cy"]], [0, 0, 1.0]])
    from synthetic_data.renderer import rotation
    c = label["camera"]
    R = rotation(c["pitch"], c["yaw"], c["roll"])
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    # pixel rays in the level frame (X right, Y down, Z ahead), to the road plane Y = h
    rays = np.stack([xx, yy, np.ones_like(xx)], axis=-1) @ np.linalg.inv(K).T @ R
    t = c["height_m"] / np.maximum(rays[..., 1], 1e-9)
    X, Z = rays[..., 0] * t, rays[..., 2] * t
    below = rays[..., 1] > 1e-4
    _, d = ground_to_road(torch.from_numpy(X), torch.from_numpy(Z), pose)
    d = d.numpy()
    return below & (d > lay["asphalt_left_m"]) & (d < lay["asphalt_right_m"]) & (Z < 150)


def synthetic_frames(seeds: int, frames: int, world: str):
    from synthetic_data import render_sequence
    for seed in range(seeds):
        for fr in render_sequence("highway", n_frames=frames, seed=1000 + seed, world=world):
            road = fr.road_area
            if road is None:
                road = _plain_road_area(fr.label)
            yield fr.rgb, road


def collect(frames) -> tuple[dict[str, np.ndarray], np.ndarray]:
    parts: dict[str, list] = {k: [] for k in STATS}
    medians = []
    for rgb, region in frames:
        if region.sum() < 500:
            continue
        st = region_stats(rgb, region)
        for k, v in st.items():
            parts[k].append(v)
        medians.append(float(np.median(st["grey"])))
    return {k: np.concatenate(v) for k, v in parts.items()}, np.asarray(medians)


def compare(real: np.ndarray, synth: np.ndarray, lo: float, hi: float, bins: int) -> dict:
    hr, edges = np.histogram(np.clip(real, lo, hi - 1e-6), bins=bins, range=(lo, hi))
    hs, _ = np.histogram(np.clip(synth, lo, hi - 1e-6), bins=bins, range=(lo, hi))
    pr, ps = hr / max(hr.sum(), 1), hs / max(hs.sum(), 1)
    return {"real_q": np.quantile(real, QUANTILES).round(1).tolist(),
            "synthetic_q": np.quantile(synth, QUANTILES).round(1).tolist(),
            "real_mean": round(float(real.mean()), 3),
            "synthetic_mean": round(float(synth.mean()), 3),
            "overlap": round(float(np.minimum(pr, ps).sum()), 3),
            "real_outside": round(float(pr[ps < 0.1 * pr].sum()), 3)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=40)
    p.add_argument("--frames", type=int, default=2, help="frames per seed")
    p.add_argument("--world", default="varied", choices=("plain", "varied"))
    p.add_argument("--json", help="also write the figures here")
    a = p.parse_args(argv)
    if not (KITTI / "image_2").is_dir():
        print(f"{KITTI}: the real KITTI frames are absent", file=sys.stderr)
        return 1
    real, real_med = collect(kitti_frames())
    synth, synth_med = collect(synthetic_frames(a.seeds, a.frames, a.world))
    out = {}
    print(f"road-region pixels: real {len(real['grey'])} (KITTI um, 48 frames), synthetic "
          f"{len(synth['grey'])} ({a.seeds} seeds x {a.frames} frames, world {a.world})")
    print(f"{'statistic':26s} {'real q5/25/50/75/95':>32s} {'synthetic q5/25/50/75/95':>32s}"
          f" {'overlap':>8s} {'real out':>8s}")
    for name, (lo, hi, bins) in STATS.items():
        c = compare(real[name], synth[name], lo, hi, bins)
        out[name] = c
        if name == "brighter_than_local_road":
            print(f"{name:26s} {c['real_mean']:>32.3f} {c['synthetic_mean']:>32.3f}")
            continue
        fmt = "/".join(f"{v:.0f}" for v in c["real_q"])
        fmts = "/".join(f"{v:.0f}" for v in c["synthetic_q"])
        print(f"{name:26s} {fmt:>32s} {fmts:>32s} {c['overlap']:8.3f} {c['real_outside']:8.3f}")
    c = compare(real_med, synth_med, 0, 256, 32)
    out["frame_median_grey"] = c
    fmt = "/".join(f"{v:.0f}" for v in c["real_q"])
    fmts = "/".join(f"{v:.0f}" for v in c["synthetic_q"])
    print(f"{'frame median grey':26s} {fmt:>32s} {fmts:>32s} {c['overlap']:8.3f} "
          f"{c['real_outside']:8.3f}")
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
