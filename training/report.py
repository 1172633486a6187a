"""Fit reports: the JSON record and the loss-curve picture (drawn with OpenCV)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from lanetorch.io.atomic import atomic_path, atomic_write_text
from lanetorch.io.image_files import imwrite

# Tableau 10, BGR: one colour per curve, none repeated for up to 10 curves
COLOURS_BGR = [(180, 119, 31), (14, 127, 255), (44, 160, 44), (40, 39, 214),
               (189, 103, 148), (75, 86, 140), (194, 119, 227), (127, 127, 127),
               (34, 189, 188), (207, 190, 23)]
# stages that are not Adam steps: drawn in their own strips left and right of the steps
BEFORE, AFTER = ("coarse",), ("polish",)
STAGE_TITLES = {"coarse": "coarse search", "polish": "L-BFGS polish"}


def _nice_step(n: int, target_ticks: int = 6) -> int:
    """A round tick spacing (1, 2, 5 x 10^k) giving about ``target_ticks`` ticks."""
    raw = max(n / target_ticks, 1.0)
    mag = 10 ** int(np.floor(np.log10(raw)))
    return int(next(m * mag for m in (1, 2, 5, 10) if m * mag >= raw))


def plot_loss_curves(history: dict[str, list[float]], path: str | Path,
                     title: str = "fit loss", size: tuple[int, int] = (900, 500)) -> None:
    """Loss of every term per step (log scale) as a PNG: each curve its own colour, named
    in the legend; the x axis counts Adam steps (ticks and label), with the coarse
    threshold search before it and the L-BFGS polish after it in strips of their own
    (their x is the sweep / iteration). A loss of exactly 0 cannot be drawn on a log
    scale and is left out."""
    w, h = size
    img = np.full((h, w, 3), 255, np.uint8)
    left, right, top, bottom = 70, 20, 62, 58
    font, grey = cv2.FONT_HERSHEY_SIMPLEX, (90, 90, 90)
    series = {k: np.asarray(v, float) for k, v in history.items()
              if k != "temperature" and len(v) > 0}
    positive = [v[v > 0] for v in series.values()]
    values = np.concatenate(positive) if any(len(p) for p in positive) else np.ones(1)
    lo, hi = np.log10(values.min()), np.log10(values.max())
    if hi - lo < 1e-6:
        lo, hi = lo - 0.5, hi + 0.5
    steps = max([len(v) for k, v in series.items() if k not in BEFORE + AFTER] or [1])
    # x extents: [coarse strip | Adam steps | polish strip]
    strip = 0.1 * (w - left - right)
    has_before = any(k in series for k in BEFORE)
    has_after = any(k in series for k in AFTER)
    x0 = left + (strip if has_before else 0)
    x1 = w - right - (strip if has_after else 0)

    def y_of(v: float) -> int:
        return int(round(top + (h - top - bottom) * (hi - np.log10(max(v, 10**lo))) /
                         (hi - lo)))

    def x_of(name: str, i: int, n: int) -> int:
        if name in BEFORE:
            a, b = left + 8, x0 - 8
        elif name in AFTER:
            a, b = x1 + 8, w - right - 8
        else:
            a, b = x0, x1
        return int(round(a + (b - a) * i / max(n - 1, 1)))

    cv2.rectangle(img, (left, top), (w - right, h - bottom), (180, 180, 180), 1)
    for e in range(int(np.floor(lo)), int(np.ceil(hi)) + 1):
        if lo <= e <= hi:
            y = y_of(10.0**e)
            cv2.line(img, (left, y), (w - right, y), (230, 230, 230), 1)
            cv2.putText(img, f"1e{e}", (8, y + 4), font, 0.45, grey, 1, cv2.LINE_AA)
    # the step axis: round ticks with labels, and the strips' separators and titles
    tick = _nice_step(steps)
    for t in range(0, steps + 1, tick):
        x = x_of("total", min(t, steps - 1) if t == steps else t, steps)
        cv2.line(img, (x, h - bottom), (x, h - bottom + 5), grey, 1)
        (tw, _), _ = cv2.getTextSize(str(t), font, 0.42, 1)
        cv2.putText(img, str(t), (x - tw // 2, h - bottom + 19), font, 0.42, grey, 1,
                    cv2.LINE_AA)
    label = "Adam step"
    (tw, _), _ = cv2.getTextSize(label, font, 0.5, 1)
    cv2.putText(img, label, (int((x0 + x1) / 2 - tw / 2), h - bottom + 40), font, 0.5,
                (60, 60, 60), 1, cv2.LINE_AA)
    for present, xa, xb, names in ((has_before, left, x0, BEFORE), (has_after, x1, w - right,
                                                                    AFTER)):
        if not present:
            continue
        xs = xb if names is BEFORE else xa
        cv2.line(img, (int(xs), top), (int(xs), h - bottom), (180, 180, 180), 1)
        name = next(k for k in names if k in series)
        unit = "iterations" if name in AFTER else "sweeps"
        for k, text in enumerate((*STAGE_TITLES[name].split(" ", 1),
                                  f"{len(series[name])} {unit}")):
            (tw, _), _ = cv2.getTextSize(text, font, 0.38, 1)
            cv2.putText(img, text, (int((xa + xb) / 2 - tw / 2), top + 14 + 14 * k),
                        font, 0.38, grey, 1, cv2.LINE_AA)
    # curves, and the legend in the same colours
    lx = left
    for k, (name, v) in enumerate(series.items()):
        colour = COLOURS_BGR[k % len(COLOURS_BGR)]
        # a log scale cannot show a loss of 0: such points are left out (a gap)
        pts = [(x_of(name, i, len(v)), y_of(val)) if val > 0 else None
               for i, val in enumerate(v)]
        runs, run = [], []
        for p in pts + [None]:
            if p is None:
                if run:
                    runs.append(np.array(run, np.int32))
                run = []
            else:
                run.append(p)
        cv2.polylines(img, runs, False, colour, 2, cv2.LINE_AA)
        if len(v) <= 10:
            for p in (p for p in pts if p is not None):
                cv2.circle(img, p, 3, colour, -1, cv2.LINE_AA)
        cv2.line(img, (lx, top - 14), (lx + 22, top - 14), colour, 3, cv2.LINE_AA)
        cv2.putText(img, name, (lx + 27, top - 9), font, 0.5, colour, 1, cv2.LINE_AA)
        lx += 40 + cv2.getTextSize(name, font, 0.5, 1)[0][0] + 16
    cv2.putText(img, f"{title}: loss per term (log scale)", (left, 22), font, 0.6,
                (40, 40, 40), 1, cv2.LINE_AA)
    with atomic_path(path) as tmp:
        imwrite(tmp, img, ".png")


def write_report(path: str | Path, report: dict) -> None:
    atomic_write_text(path, json.dumps(report, indent=1) + "\n")


def main(argv: list[str] | None = None) -> int:
    """Redraw loss-curve pictures from fit reports, without fitting again::

        .venv/bin/python -m training.report checkpoints/*.report.json
        .venv/bin/python -m training.report checkpoints/highway.report.json \\
            --out docs/images/fit_highway_loss.png
    """
    import argparse

    p = argparse.ArgumentParser(prog="python -m training.report",
                                description="redraw the loss curves of fit reports")
    p.add_argument("reports", nargs="+", metavar="REPORT",
                   help="*.report.json written by `lanetorch fit`")
    p.add_argument("--out", metavar="PNG",
                   help="picture to write (one report only; default: the .loss.png beside it)")
    a = p.parse_args(argv)
    if a.out and len(a.reports) != 1:
        p.error("--out takes one report")
    for report in map(Path, a.reports):
        data = json.loads(report.read_text())
        name = Path(data.get("checkpoint", report.name)).stem.removesuffix(".report")
        out = Path(a.out) if a.out else report.with_name(
            report.name.removesuffix(".report.json") + ".loss.png")
        plot_loss_curves(data["loss"], out, title=f"fit {name}")
        print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
