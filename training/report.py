"""Fit reports: the JSON record and the loss-curve picture (drawn with OpenCV)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from lanetorch.io.atomic import atomic_path, atomic_write_text
from lanetorch.io.image_files import imwrite

COLOURS_BGR = [(40, 40, 40), (200, 80, 0), (0, 140, 255), (0, 160, 0), (160, 0, 160)]


def plot_loss_curves(history: dict[str, list[float]], path: str | Path,
                     title: str = "fit loss", size: tuple[int, int] = (900, 500)) -> None:
    """Loss per step of every term (log scale) as a PNG."""
    w, h = size
    img = np.full((h, w, 3), 255, np.uint8)
    left, right, top, bottom = 70, 20, 40, 50
    series = {k: np.asarray(v, float) for k, v in history.items()
              if k != "temperature" and len(v) > 0}
    values = np.concatenate([v[v > 0] for v in series.values()]) if series else np.ones(1)
    lo, hi = np.log10(values.min()), np.log10(values.max())
    if hi - lo < 1e-6:
        lo, hi = lo - 0.5, hi + 0.5
    n = max(len(v) for v in series.values()) if series else 1

    def xy(i, v):
        x = left + (w - left - right) * i / max(n - 1, 1)
        y = top + (h - top - bottom) * (hi - np.log10(max(v, 10**lo))) / (hi - lo)
        return int(round(x)), int(round(y))

    cv2.rectangle(img, (left, top), (w - right, h - bottom), (180, 180, 180), 1)
    for e in range(int(np.floor(lo)), int(np.ceil(hi)) + 1):
        if lo <= e <= hi:
            y = xy(0, 10.0**e)[1]
            cv2.line(img, (left, y), (w - right, y), (230, 230, 230), 1)
            cv2.putText(img, f"1e{e}", (8, y + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (90, 90, 90), 1,
                        cv2.LINE_AA)
    for k, (name, v) in enumerate(series.items()):
        pts = np.array([xy(i, val) for i, val in enumerate(v)], np.int32)
        colour = COLOURS_BGR[k % len(COLOURS_BGR)]
        cv2.polylines(img, [pts], False, colour, 2, cv2.LINE_AA)
        cv2.putText(img, name, (left + 10 + 120 * k, top - 12), cv2.FONT_HERSHEY_SIMPLEX, 0.55,
                    colour, 2, cv2.LINE_AA)
    cv2.putText(img, f"{title} (log scale) - step", (left, h - 15), cv2.FONT_HERSHEY_SIMPLEX,
                0.55, (60, 60, 60), 1, cv2.LINE_AA)
    cv2.putText(img, str(n), (w - right - 30, h - bottom + 18), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                (90, 90, 90), 1, cv2.LINE_AA)
    with atomic_path(path) as tmp:
        imwrite(tmp, img, ".png")


def write_report(path: str | Path, report: dict) -> None:
    atomic_write_text(path, json.dumps(report, indent=1) + "\n")
