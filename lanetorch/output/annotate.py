"""Pictures: the lane area filled and blended onto the frame, and the bird's-eye view
with the search windows and fitted curves. Inputs and outputs are BGR uint8 (the edge)."""

from __future__ import annotations

import functools

import cv2
import numpy as np

from lanetorch.checkpoint import Checkpoint
from lanetorch.lanes.extrapolate import lane_x_px, support_rows
from lanetorch.lanes.tracker import TrackResult

LANE_FILL_BGR = (0, 200, 0)
LEFT_BGR, RIGHT_BGR, CURVE_BGR, WINDOW_BGR = (255, 80, 0), (0, 0, 255), (0, 255, 255), (0, 255, 0)
FAIL_BGR = (0, 0, 255)
# a lane that was not seen but put at the lane width from the other (``inferred``)
INFERRED_BGR = (170, 170, 170)


def _curve(coeffs: np.ndarray, hb: int, rows: tuple[float, float] | None = None,
           support: tuple[float, float] | None = None) -> np.ndarray:
    """(N, 2) bird's-eye points of the lane over the whole view, or over ``rows``: the
    curve on its ``support`` rows (default: the whole view) and its tangent beyond
    (:func:`lanetorch.lanes.extrapolate.lane_x_px`), as ``lanes.jsonl`` reports it."""
    y0, y1 = rows if rows is not None else (0.0, hb - 1.0)
    ys = np.linspace(y0, y1, max(int((y1 - y0 + 1.0) // 4), 2))
    return np.column_stack([lane_x_px(coeffs, ys, support or (0.0, hb - 1.0)), ys])


def seen_rows(result: TrackResult) -> tuple[tuple[float, float] | None, ...] | None:
    """Per lane (left, right) the bird's-eye rows ``(first, last)`` this frame's pixels of
    it cover, or None where none did (put at the lane width); None for the whole result
    when its lanes are not this frame's fit (``held``: the average of earlier fits)."""
    if result.status != "fitted" or result.fit is None:
        return None
    return tuple(None if line is None or line.n_pixels == 0 else
                 (float(line.ys.min()), float(line.ys.max()))
                 for line in (result.fit.left, result.fit.right))


def _text(img: np.ndarray, lines: list[str], color=(255, 255, 255)) -> None:
    """Lines of text on a dark box in the top-left corner."""
    scale = max(img.shape[0] / 720.0, 0.4)
    thick = max(1, int(round(2 * scale)))
    sizes = [cv2.getTextSize(t, cv2.FONT_HERSHEY_SIMPLEX, scale, thick)[0] for t in lines]
    step = int(max(s[1] for s in sizes) * 1.8)
    pad = int(10 * scale) + 2
    x1 = min(img.shape[1] - 1, 2 * pad + max(s[0] for s in sizes))
    y1 = min(img.shape[0] - 1, pad + step * len(lines))
    roi = img[:y1, :x1]
    roi[:] = cv2.convertScaleAbs(roi, alpha=0.4)
    for i, line in enumerate(lines):
        cv2.putText(img, line, (pad, pad + step * i + sizes[i][1]), cv2.FONT_HERSHEY_SIMPLEX,
                    scale, color, thick, cv2.LINE_AA)


_SUBPIXEL_BITS = 2  # polygon vertices at 1/4 px


def lane_polygons(left: np.ndarray, right: np.ndarray, ckpt: Checkpoint,
                  inferred: str | None = None,
                  seen: tuple[tuple[float, float] | None, ...] | None = None,
                  support: tuple[tuple[float, float], ...] | None = None
                  ) -> list[tuple[np.ndarray, tuple[int, int, int]]] | None:
    """The lane area and the two lane lines as (image polygon (N, 2), BGR colour), in
    drawing order; the lines are bands ``max(2, Wb // 80)`` bird's-eye pixels wide, so
    they thin with distance as painted lines do. A line is grey where it was not seen:
    the ``inferred`` side (``"left"`` / ``"right"``: put at the lane width) all along,
    and with ``seen`` (:func:`seen_rows`) each line outside the rows its pixels cover,
    where the curve is extrapolated; with ``support`` (per lane,
    :func:`lanetorch.lanes.extrapolate.support_rows`) each lane follows its tangent beyond
    those rows, as in ``lanes.jsonl``. None if the region is not all in front of the
    camera. Bird's-eye x is clipped to the bird's-eye image, as a warp would."""
    wb, hb = ckpt.bev_size
    support = support or (None, None)
    lc, rc = _curve(left, hb, support=support[0]), _curve(right, hb, support=support[1])
    half = np.array([max(2, wb // 80) / 2.0, 0.0])
    shapes = [(np.vstack([lc, rc[::-1]]), LANE_FILL_BGR)]
    for k, (side, coeffs, curve, colour) in enumerate((("left", left, lc, LEFT_BGR),
                                                         ("right", right, rc, RIGHT_BGR))):
        rows = seen[k] if seen is not None else (0.0, hb - 1.0)
        if rows is not None:
            # a gap under a search window's height is within the head's own resolution
            # along the lane: drawn as seen
            step = hb / max(1, ckpt.line_fit.n_windows)
            rows = (0.0 if rows[0] < step else rows[0],
                    hb - 1.0 if rows[1] > hb - 1.0 - step else rows[1])
        if side == inferred or rows is None:
            pieces = [(curve, INFERRED_BGR)]
        elif rows == (0.0, hb - 1.0):
            pieces = [(curve, colour)]
        else:   # grey beyond the seen rows (far, then near), the seen part in colour
            pieces = [(_curve(coeffs, hb, span, support[k]), c) for span, c in (
                ((0.0, rows[0]), INFERRED_BGR), (rows, colour),
                ((rows[1], hb - 1.0), INFERRED_BGR)) if span[1] > span[0]]
        shapes += [(np.vstack([p - half, (p + half)[::-1]]), c) for p, c in pieces]
    pts = np.vstack([poly for poly, _ in shapes])
    u = np.clip(pts[:, 0], -0.5, wb - 0.5)
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = ckpt.bev_to_image
    z = m20 * u + m21 * pts[:, 1] + m22
    if not np.all(z > 1e-9):
        return None
    img = np.column_stack([(m00 * u + m01 * pts[:, 1] + m02) / z,
                           (m10 * u + m11 * pts[:, 1] + m12) / z])
    ends = np.cumsum([len(poly) for poly, _ in shapes])
    return [(img[end - len(poly):end], color) for (poly, color), end in zip(shapes, ends,
                                                                             strict=True)]


def annotate_frame(frame_bgr: np.ndarray, result: TrackResult, ckpt: Checkpoint,
                   alpha: float = 0.35, out: np.ndarray | None = None) -> np.ndarray:
    """The frame with the lane area between the two fits filled and blended, the two lane
    lines drawn (grey where this frame did not see them: an inferred lane, said in the
    text, and a seen one beyond its pixels), and curvature and offset written on it (BGR
    uint8, the frame's size).

    The bird's-eye shapes are mapped into the image with ``bev_to_image`` (a homography
    maps straight edges to straight edges) and filled there, on the lane's bounding box
    only: the classic "draw in the bird's-eye view, warp back with Minv", without warping
    a whole picture per frame. ``out``: draw into this array (the frame's shape) instead
    of a new one."""
    if out is None:
        out = frame_bgr.copy()
    else:
        np.copyto(out, frame_bgr)
    if not result.detected:
        _text(out, ["unable to detect lanes"], FAIL_BGR)
        return out
    h, w = frame_bgr.shape[:2]
    shapes = lane_polygons(result.left, result.right, ckpt, result.inferred,
                           seen_rows(result), support_rows(result, ckpt.bev_size[1]))
    if shapes is not None:
        pts = np.vstack([p for p, _ in shapes])
        x0, y0 = np.clip(np.floor(pts.min(axis=0)).astype(int) - 1, 0, [w, h])
        x1, y1 = np.clip(np.ceil(pts.max(axis=0)).astype(int) + 2, 0, [w, h])
        if x1 > x0 and y1 > y0:
            paint = np.zeros((y1 - y0, x1 - x0, 3), np.uint8)
            mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
            scale = 1 << _SUBPIXEL_BITS
            for poly, color in shapes:
                fixed = np.round((poly - [x0, y0]) * scale).astype(np.int32)
                cv2.fillPoly(paint, [fixed], color, cv2.LINE_8, _SUBPIXEL_BITS)
                cv2.fillPoly(mask, [fixed], 255, cv2.LINE_8, _SUBPIXEL_BITS)
            roi = out[y0:y1, x0:x1]
            blended = cv2.addWeighted(roi, 1.0 - alpha, paint, alpha, 0)
            cv2.copyTo(blended, mask, roi)
    curv = "straight" if result.curvature_m is None or result.curvature_m > 5000 else \
        f"{result.curvature_m:.0f} m"
    side = "right" if (result.offset_m or 0) > 0 else "left"
    lines = [f"Radius of curvature: {curv}",
             f"Offset: {abs(result.offset_m or 0):.2f} m {side} of centre"]
    if result.status == "held":
        lines.append("(holding last good fit)")
    if result.inferred:
        lines.append(f"({result.inferred} lane not seen: put at the lane width)")
    if result.status == "fitted" and result.fit.shear:
        mx, my = ckpt.metres_per_pixel
        deg = abs(np.degrees(np.arctan(result.fit.shear * mx / my)))
        lines.append(f"(heading {deg:.0f} deg off the road: searched along it)")
    _text(out, lines)
    return out


BORDER_GREY = 110   # road-border pixels (lanetorch.threshold.border), under the paint's white
LEGEND = (("search window", WINDOW_BGR), ("left lane pixels", LEFT_BGR),
          ("right lane pixels", RIGHT_BGR), ("fitted lane", CURVE_BGR),
          ("other binary pixels", (255, 255, 255)))
BORDER_LEGEND = (("road-border pixels", (BORDER_GREY,) * 3),)
# bird's-eye values (bit 0 paint, bit 1 border) -> grey level
_BEV_LUT = np.full(256, 255, np.uint8)
_BEV_LUT[0], _BEV_LUT[2] = 0, BORDER_GREY


@functools.lru_cache(maxsize=8)
def legend_patch(bev_width: int, border: bool = False) -> np.ndarray:
    """The bird's-eye picture's legend, (h, w, 3) BGR on a dark box, sized for a view
    ``bev_width`` pixels wide (drawn once per size, pasted on every frame); ``border``:
    with the road-border pixels' entry."""
    entries = LEGEND + (BORDER_LEGEND if border else ())
    scale = 0.33 if bev_width < 320 else 0.4
    font = cv2.FONT_HERSHEY_SIMPLEX
    sizes = [cv2.getTextSize(t, font, scale, 1)[0] for t, _ in entries]
    step, swatch, pad = max(s[1] for s in sizes) + 5, 12, 4
    w = min(bev_width, pad * 3 + swatch + max(s[0] for s in sizes))
    patch = np.full((pad * 2 + step * len(entries) - 5, w, 3), 40, np.uint8)
    for i, ((text, colour), (_, th)) in enumerate(zip(entries, sizes, strict=True)):
        y = pad + step * i
        cv2.rectangle(patch, (pad, y), (pad + swatch, y + th), colour,
                      1 if text == "search window" else -1)
        cv2.putText(patch, text, (pad * 2 + swatch, y + th), font, scale, (230, 230, 230), 1,
                    cv2.LINE_AA)
    patch.setflags(write=False)
    return patch


def birdseye_picture(binary_bev: np.ndarray, result: TrackResult,
                     out: np.ndarray | None = None) -> np.ndarray:
    """(Hb, Wb, 3) BGR: lane pixels, the search windows and the fitted curves (drawn into
    ``out`` if given), with a legend at the bottom centre (between the lanes, where the
    road ahead of the car is usually empty)."""
    hb, wb = binary_bev.shape
    border = bool(binary_bev.max(initial=0) > 1)
    out = cv2.cvtColor(cv2.LUT(binary_bev.astype(np.uint8), _BEV_LUT), cv2.COLOR_GRAY2BGR,
                       dst=out)
    fit = result.fit
    pixels = out.reshape(-1, 3)  # flat indices: one gather instead of two
    for line, color in ((fit.left, LEFT_BGR), (fit.right, RIGHT_BGR)):
        if line is not None:
            pixels[line.ys.astype(np.intp) * wb + line.xs] = color
    for x0, y0, x1, y1 in fit.windows:
        if fit.shear:
            # a window of the search along the car's heading: slanted as the road
            corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], np.float64)
            corners[:, 0] += fit.shear * (corners[:, 1] - fit.shear_row_px)
            cv2.polylines(out, [corners.round().astype(np.int32)], True, WINDOW_BGR, 1)
        else:
            cv2.rectangle(out, (x0, y0), (x1, y1), WINDOW_BGR, 1)
    for coeffs, support in zip((result.left, result.right), support_rows(result, hb),
                               strict=True):
        if coeffs is not None:
            cv2.polylines(out, [_curve(coeffs, hb, support=support).round()
                                .astype(np.int32)], False, CURVE_BGR, 2)
    legend = legend_patch(wb, border)
    lh, lw = legend.shape[:2]
    if lh < hb // 2:
        x0 = (wb - lw) // 2
        out[hb - lh - 2:hb - 2, x0:x0 + lw] = legend
    if not result.detected:
        _text(out, ["unable to detect lanes"], FAIL_BGR)
    return out
