"""A picture of the worst-scoring frames with labels and predictions drawn on them."""

from __future__ import annotations

import cv2
import numpy as np

from lanetorch.evaluation.evaluate import FrameScore, badness, prediction_lanes
from lanetorch.io.image_files import imread
from lanetorch.io.labels import LabelledFrame

LABEL_BGR = (0, 220, 0)        # labelled lanes, green; the ego pair drawn thicker
PRED_BGR = {"left": (255, 80, 255), "right": (0, 80, 255)}  # predicted left magenta, right red
TILE_WIDTH_PX = 640
COLUMNS = 2


def draw_frame(image_bgr: np.ndarray, frame: LabelledFrame, record: dict | None,
               caption: str, tile_width_px: int = TILE_WIDTH_PX) -> np.ndarray:
    """``image_bgr`` (H, W, 3) with labelled (green) and predicted lanes and a caption."""
    out = image_bgr.copy()
    scale = max(1, round(out.shape[1] / tile_width_px))  # line width survives the downsizing
    ego = {frame.ego_left, frame.ego_right}
    for i, lane in enumerate(frame.lanes):
        pts = np.round(lane).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(out, [pts], False, LABEL_BGR, (4 if i in ego else 2) * scale, cv2.LINE_AA)
    for side, pts in prediction_lanes(record).items():
        p = np.round(pts).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(out, [p], False, PRED_BGR[side], 2 * scale, cv2.LINE_AA)
    tw = tile_width_px
    tile = cv2.resize(out, (tw, round(out.shape[0] * tw / out.shape[1])),
                      interpolation=cv2.INTER_AREA)
    font = 0.45 * min(1.0, tw / TILE_WIDTH_PX * 1.3)
    cv2.rectangle(tile, (0, 0), (tw, 22), (0, 0, 0), -1)
    cv2.putText(tile, caption, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, font, (255, 255, 255), 1,
                cv2.LINE_AA)
    return tile


def caption(score: FrameScore) -> str:
    acc = "n/a" if score.ts_ego is None else f"{score.ts_ego.accuracy:.2f}"
    err = "n/a" if score.ego_x_error_px is None else f"{score.ego_x_error_px:.0f}px"
    name = score.image.replace("\\", "/").split("/")[-1]
    if score.n_pred == 0:
        return f"{name}  no lanes predicted ({score.n_label} labelled)"
    return (f"{name}  ego acc {acc}  ego TP/FP/FN {score.cu_ego.tp}/{score.cu_ego.fp}/"
            f"{score.cu_ego.fn}  ego dx {err}")


def worst_frames_image(scores: list[FrameScore], frames: list[LabelledFrame],
                       records: list[dict | None], count: int = 6,
                       tile_width_px: int = TILE_WIDTH_PX) -> np.ndarray | None:
    """Grid (BGR) of the ``count`` worst frames, or ``None`` when no image can be read.

    Green: labels (ego lanes thicker); magenta / red: predicted left / right.
    """
    order = sorted(range(len(scores)), key=lambda i: badness(scores[i]), reverse=True)
    tiles = []
    for i in order:
        if len(tiles) == count:
            break
        img = imread(frames[i].image_path, cv2.IMREAD_COLOR)
        if img is None:
            continue
        tiles.append(draw_frame(img, frames[i], records[i], caption(scores[i]), tile_width_px))
    if not tiles:
        return None
    h = max(t.shape[0] for t in tiles)
    tiles = [np.pad(t, ((0, h - t.shape[0]), (0, 0), (0, 0))) for t in tiles]
    while len(tiles) % COLUMNS:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.hstack(tiles[r:r + COLUMNS]) for r in range(0, len(tiles), COLUMNS)]
    grid = np.vstack(rows)
    legend = np.zeros((24, grid.shape[1], 3), np.uint8)
    cv2.putText(legend, "green: label (ego thick)   magenta: predicted left   red: predicted "
                "right   (worst first)", (6, 17), cv2.FONT_HERSHEY_SIMPLEX,
                0.5 * min(1.0, grid.shape[1] / 1280 * 1.3), (255, 255, 255), 1, cv2.LINE_AA)
    return np.vstack([legend, grid])
