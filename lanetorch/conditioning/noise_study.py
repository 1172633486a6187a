"""The noise study (assignment problem 5): which filter removes which noise best.

For every noise kind and level, every filter setting (Gaussian over kernel sizes x
sigmas, median over kernel sizes, and no filter) is applied to the noisy image and
scored against the clean one by PSNR (dB) and SSIM (Kornia, 11 px window). Noisy images
are quantised to 8 bits, as a camera would deliver them.

Example:
    >>> import torch
    >>> clean = torch.rand(1, 3, 32, 32)
    >>> rows = run_study([("rand", clean)], {"gaussian": [0.05]},
    ...                  [FilterSpec("none"), FilterSpec("median", 3)], seed=0)
    >>> sorted(r["filter"] for r in rows)
    ['median k=3', 'none']
"""

from __future__ import annotations

import csv
import io
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import kornia
import numpy as np
import torch

from lanetorch.conditioning.gaussian import gaussian_blur
from lanetorch.conditioning.median import median_blur
from lanetorch.conditioning.noise import add_noise
from lanetorch.io.atomic import atomic_path, atomic_write_text
from lanetorch.io.image_files import imwrite
from lanetorch.io.progress import Progress

# level meaning per kind: fraction of pixels hit; sigma; photons of a white pixel; sigma
DEFAULT_LEVELS: dict[str, list[float]] = {
    "salt_and_pepper": [0.02, 0.05, 0.10],
    "gaussian": [0.03, 0.06, 0.10],
    "poisson": [100.0, 30.0, 10.0],
    "speckle": [0.1, 0.2, 0.4],
}
LEVEL_UNITS = {"salt_and_pepper": "amount", "gaussian": "sigma", "poisson": "peak",
               "speckle": "sigma"}
SSIM_WINDOW_PX = 11
_SHORT = {"salt_and_pepper": "s&p", "gaussian": "gauss."}


@dataclass(frozen=True)
class FilterSpec:
    """One filter setting: ``kind`` is ``none``, ``gaussian`` or ``median``."""
    kind: str
    kernel_size: int = 1
    sigma: float = 0.0

    @property
    def name(self) -> str:
        if self.kind == "gaussian":
            return f"gaussian k={self.kernel_size} s={self.sigma:g}"
        if self.kind == "median":
            return f"median k={self.kernel_size}"
        return "none"

    def apply(self, image: torch.Tensor) -> torch.Tensor:
        """``(B, 3, H, W)`` float in [0, 1] (8-bit valued) -> same shape."""
        if self.kind == "gaussian":
            return gaussian_blur(image, self.kernel_size, self.sigma)
        if self.kind == "median":
            # the selection network is dtype-agnostic; on uint8 it is ~3x faster
            q = (image * 255.0).round().to(torch.uint8)
            return median_blur(q, self.kernel_size).to(image.dtype) / 255.0
        return image


@dataclass
class Sweep:
    gaussian_kernels: tuple[int, ...] = (3, 5, 7)
    gaussian_sigmas: tuple[float, ...] = (0.5, 1.0, 1.5, 2.0)
    median_kernels: tuple[int, ...] = (3, 5, 7)
    levels: dict[str, list[float]] = field(default_factory=lambda: dict(DEFAULT_LEVELS))

    def filters(self) -> list[FilterSpec]:
        specs = [FilterSpec("none")]
        specs += [FilterSpec("gaussian", k, s) for k in self.gaussian_kernels
                  for s in self.gaussian_sigmas]
        specs += [FilterSpec("median", k) for k in self.median_kernels]
        return specs


def psnr_db(image: torch.Tensor, clean: torch.Tensor) -> float:
    return float(kornia.metrics.psnr(image.clamp(0, 1), clean, 1.0))


def ssim(image: torch.Tensor, clean: torch.Tensor) -> float:
    return float(kornia.metrics.ssim(image.clamp(0, 1), clean, SSIM_WINDOW_PX).mean())


def make_noisy(clean: torch.Tensor, kind: str, level: float, seed: int) -> torch.Tensor:
    """Seeded noisy copy of ``clean`` ``(1, 3, H, W)``, quantised to 8 bits."""
    g = torch.Generator().manual_seed(seed)
    return (add_noise(clean, kind, level, generator=g) * 255.0).round() / 255.0


def run_study(images: list[tuple[str, torch.Tensor]], levels: dict[str, list[float]],
              filters: list[FilterSpec], seed: int = 0,
              progress: bool | None = False) -> list[dict]:
    """Score every filter on every noisy version of every image.

    Args:
        images: ``(name, (1, 3, H, W) float RGB in [0, 1])`` pairs.
        levels: noise kind -> levels (see :data:`DEFAULT_LEVELS`).
        filters: the settings to compare.

    Returns:
        One dict per (image, noise, level, filter): ``psnr_db``, ``ssim`` and the setting.
    """
    rows = []
    total = len(images) * sum(len(v) for v in levels.values())
    with Progress(total, "noise study", unit="noisy images", enabled=progress) as bar:
        for name, clean in images:
            for kind, lvls in levels.items():
                for level in lvls:
                    noisy = make_noisy(clean, kind, level, seed)
                    for spec in filters:
                        out = spec.apply(noisy)
                        rows.append({"image": name, "noise": kind, "level": level,
                                     "filter": spec.name, "kind": spec.kind,
                                     "kernel_size": spec.kernel_size, "sigma": spec.sigma,
                                     "psnr_db": psnr_db(out, clean), "ssim": ssim(out, clean)})
                    bar.update()
    return rows


def best_settings(rows: list[dict]) -> list[dict]:
    """Per (noise, level): the best setting of each filter kind by mean PSNR over images.

    Returns one dict per (noise, level) with ``best_<kind>`` (name), ``<kind>_psnr_db``,
    ``<kind>_ssim`` for ``none``, ``gaussian`` and ``median``, and ``winner`` (the kind
    with the highest PSNR; ``winner_ssim`` likewise by SSIM).
    """
    groups: dict[tuple, dict[str, list[dict]]] = defaultdict(lambda: defaultdict(list))
    for r in rows:
        groups[(r["noise"], r["level"])][r["filter"]].append(r)
    out = []
    for (noise, level), by_filter in groups.items():
        summary: dict = {"noise": noise, "level": level}
        for kind in ("none", "gaussian", "median"):
            cands = [(float(np.mean([r["psnr_db"] for r in rs])),
                      float(np.mean([r["ssim"] for r in rs])), name)
                     for name, rs in by_filter.items() if rs[0]["kind"] == kind]
            if not cands:
                continue
            psnr, ss, name = max(cands)
            summary[f"best_{kind}"] = name
            summary[f"{kind}_psnr_db"] = psnr
            summary[f"{kind}_ssim"] = max(c[1] for c in cands)
        kinds = [k for k in ("none", "gaussian", "median") if f"{k}_psnr_db" in summary]
        summary["winner"] = max(kinds, key=lambda k: summary[f"{k}_psnr_db"])
        summary["winner_ssim"] = max(kinds, key=lambda k: summary[f"{k}_ssim"])
        out.append(summary)
    return out


def to_csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]))
    writer.writeheader()
    for r in rows:
        writer.writerow({k: (f"{v:.4f}" if isinstance(v, float) else v) for k, v in r.items()})
    return buf.getvalue()


def to_markdown(summary: list[dict], images: list[str]) -> str:
    lines = [f"# Noise study ({len(images)} image(s): {', '.join(images)})", "",
             "Best setting of each filter by mean PSNR (dB) against the clean image; SSIM is "
             "the best SSIM of that filter kind. `winner` is the kind with the highest PSNR.",
             "",
             "| noise | level | none PSNR | best Gaussian | PSNR | SSIM | best median | PSNR "
             "| SSIM | winner (PSNR) | winner (SSIM) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for s in summary:
        unit = LEVEL_UNITS.get(s["noise"], "level")
        lines.append(
            f"| {s['noise']} | {unit} {s['level']:g} | {s.get('none_psnr_db', float('nan')):.2f} "
            f"| {s.get('best_gaussian', '-')} | {s.get('gaussian_psnr_db', float('nan')):.2f} "
            f"| {s.get('gaussian_ssim', float('nan')):.3f} | {s.get('best_median', '-')} "
            f"| {s.get('median_psnr_db', float('nan')):.2f} "
            f"| {s.get('median_ssim', float('nan')):.3f} | **{s['winner']}** "
            f"| {s['winner_ssim']} |")
    return "\n".join(lines) + "\n"


def _label(tile: np.ndarray, text: str) -> np.ndarray:
    """The tile under a black caption bar."""
    bar = np.zeros((22, tile.shape[1], 3), np.uint8)
    cv2.putText(bar, text, (5, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1,
                cv2.LINE_AA)
    return np.vstack([bar, tile])


def _bgr(t: torch.Tensor) -> np.ndarray:
    arr = (t[0].clamp(0, 1) * 255.0).round().to(torch.uint8).permute(1, 2, 0).numpy()
    return np.ascontiguousarray(arr[..., ::-1])


def make_figure(clean: torch.Tensor, summary: list[dict], seed: int,
                crop_width_px: int = 400, zoom: int = 1) -> np.ndarray:
    """BGR grid: one row per noise kind (its middle level), columns clean / noisy / best
    Gaussian / best median, each labelled with its PSNR. A centred crop keeps detail
    visible; ``zoom`` enlarges it (nearest neighbour, so single pixels stay visible and
    the PNG stays small). ``clean`` is ``(1, 3, H, W)``."""
    _, _, h, w = clean.shape
    cw = min(crop_width_px, w)
    ch = min(h, int(round(cw * 9 / 16)))
    y0, x0 = (h - ch) // 2, (w - cw) // 2
    by_noise: dict[str, list[dict]] = defaultdict(list)
    for s in summary:
        by_noise[s["noise"]].append(s)
    rows = []
    for noise, items in by_noise.items():
        s = sorted(items, key=lambda r: r["level"])[len(items) // 2]
        noisy = make_noisy(clean, noise, s["level"], seed)
        tiles = [(_bgr(clean), "clean"),
                 (_bgr(noisy), f"{_SHORT.get(noise, noise)} {LEVEL_UNITS.get(noise, '')} "
                               f"{s['level']:g}: "
                               f"{psnr_db(noisy, clean):.1f} dB")]
        for kind in ("gaussian", "median"):
            name = s.get(f"best_{kind}")
            if name is None:
                continue
            spec = _parse(name)
            out = spec.apply(noisy)
            tiles.append((_bgr(out), f"{name}: {psnr_db(out, clean):.1f} dB"))
        rows.append(np.hstack([_label(_zoom(t[y0:y0 + ch, x0:x0 + cw], zoom), txt)
                               for t, txt in tiles]))
    width = max(r.shape[1] for r in rows)
    rows = [np.pad(r, ((0, 0), (0, width - r.shape[1]), (0, 0))) for r in rows]
    return np.vstack(rows)


def _zoom(tile: np.ndarray, zoom: int) -> np.ndarray:
    if zoom == 1:
        return tile
    return cv2.resize(tile, None, fx=zoom, fy=zoom, interpolation=cv2.INTER_NEAREST)


def _parse(name: str) -> FilterSpec:
    parts = dict(p.split("=") for p in name.split()[1:])
    kind = name.split()[0]
    return FilterSpec(kind, int(parts.get("k", 1)), float(parts.get("s", 0.0)))


def write_outputs(out_dir: str | Path, rows: list[dict], summary: list[dict],
                  figure_bgr: np.ndarray, image_names: list[str]) -> dict[str, Path]:
    """Write ``results.csv`` (every row), ``summary.csv``, ``summary.md`` and
    ``figure.png`` atomically; return their paths."""
    out = Path(out_dir)
    paths = {"results": out / "results.csv", "summary_csv": out / "summary.csv",
             "summary_md": out / "summary.md", "figure": out / "figure.png"}
    atomic_write_text(paths["results"], to_csv(rows))
    atomic_write_text(paths["summary_csv"], to_csv(summary))
    atomic_write_text(paths["summary_md"], to_markdown(summary, image_names))
    with atomic_path(paths["figure"]) as tmp:
        imwrite(tmp, figure_bgr, ".png")
    return paths
