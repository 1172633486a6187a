"""Measure a checkpoint on synthetic snow sequences with known lane positions.

Each sequence is one drive from the generator (``synthetic_data``, imported lazily: it
is not needed to run the detector) with ``conditions={"snow": level}``, detected in
order (tracking carries over). Per detected frame:

* line error (px): mean ``|x_pred - x_label|`` of the ego lines over the label rows both
  cover (labels keep only paint still visible under the slush); a detection is
  *correct* when it is at most ``tolerance_px``;
* centre error (px): the same for the lane centre, the midpoint of left and right, over
  rows where both labelled ego lines and both predictions exist (a checkpoint that
  tracks the wheel tracks reports lines inside the paint but the right centre);
* offset error (m): ``|offset_m - ego_offset_m|`` (both: vehicle right of lane centre
  positive).

Example:
    >>> from lanetorch.checkpoint import load_preset
    >>> r = measure(load_preset("snow"), n_frames=2, seeds=(0,))     # doctest: +SKIP
    >>> r["detected_pct"], r["median_offset_error_m"]               # doctest: +SKIP
    (100.0, 0.02)
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np

from lanetorch.checkpoint import Band, Checkpoint, Denoise, LineFitParams, Morphology
from lanetorch.evaluation.evaluate import score_frame
from lanetorch.io.labels import LabelledFrame
from lanetorch.pipeline import LaneDetector

TOLERANCE_PX = 20.0


def labelled_frame(label: dict) -> LabelledFrame:
    """A generator label record as a :class:`LabelledFrame` (ego roles from the label)."""
    lanes, roles = [], []
    for lane in label["lanes"]:
        pts = np.asarray(lane["points_px"], dtype=np.float64).reshape(-1, 2)
        if len(pts) >= 2:
            lanes.append(pts[np.argsort(-pts[:, 1], kind="stable")])
            roles.append(lane["role"])
    left = roles.index("ego_left") if "ego_left" in roles else None
    right = roles.index("ego_right") if "ego_right" in roles else None
    return LabelledFrame(Path(label["image"]), lanes, left, right,
                         tuple(label["image_size"]))


def render(seed: int, n_frames: int, snow: float = 1.0,
           scenario: str = "highway") -> list[tuple[np.ndarray, dict]]:
    """``(bgr, label)`` pairs of one synthetic drive."""
    from synthetic_data import render_sequence

    return [(np.ascontiguousarray(f.rgb[..., ::-1]), f.label)
            for f in render_sequence(scenario, n_frames=n_frames, seed=seed,
                                     conditions={"snow": snow})]


def score_sequences(ckpt: Checkpoint, sequences: list[list[tuple[np.ndarray, dict]]],
                    tolerance_px: float = TOLERANCE_PX) -> dict:
    """Detection figures of ``ckpt`` over already rendered sequences.

    Returns ``frames``, ``detected_pct`` (both lanes reported), ``correct_pct`` /
    ``wrong_pct`` (detected with line error within / beyond ``tolerance_px``) and, over
    detected frames (``None`` if none), ``median_error_px`` (line),
    ``median_centre_error_px`` and ``median_offset_error_m``.
    """
    frames = detected = correct = wrong = 0
    errors, centre, offsets = [], [], []
    for seq in sequences:
        det = LaneDetector(ckpt, quiet=True)
        for i, (bgr, label) in enumerate(seq):
            rec = det.process([bgr])[0].record
            frames += 1
            if not rec["detected"]:
                continue
            detected += 1
            c = centre_error_px(rec, label)
            if c is not None:
                centre.append(c)
            if rec.get("offset_m") is not None and label.get("ego_offset_m") is not None:
                offsets.append(abs(rec["offset_m"] - label["ego_offset_m"]))
            err = score_frame(i, labelled_frame(label), rec).ego_x_error_px
            if err is None:  # no visible paint to compare with
                continue
            errors.append(err)
            correct += int(err <= tolerance_px)
            wrong += int(err > tolerance_px)
    pct = 100.0 / max(frames, 1)
    return {"frames": frames, "detected_pct": round(detected * pct, 1),
            "correct_pct": round(correct * pct, 1), "wrong_pct": round(wrong * pct, 1),
            "median_error_px": _median(errors), "median_centre_error_px": _median(centre),
            "median_offset_error_m": _median(offsets, 3)}


def _median(values: list[float], digits: int = 1) -> float | None:
    return round(float(np.median(values)), digits) if values else None


def _x_at(points, ys: np.ndarray) -> np.ndarray:
    """x of a polyline (N, 2) at rows ``ys`` (NaN outside its row range)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(p) < 2:
        return np.full(len(ys), np.nan)
    p = p[np.argsort(p[:, 1])]
    x = np.interp(ys, p[:, 1], p[:, 0])
    x[(ys < p[0, 1]) | (ys > p[-1, 1])] = np.nan
    return x


def centre_error_px(record: dict, label: dict) -> float | None:
    """Mean |predicted lane centre - labelled lane centre| (px) over shared rows."""
    lanes = {ln["role"]: ln["points_px"] for ln in label["lanes"]}
    gl, gr = lanes.get("ego_left"), lanes.get("ego_right")
    if not gl or not gr or not record.get("left") or not record.get("right"):
        return None
    ys = np.arange(0.0, float(label["image_size"][1]), 2.0)
    true = (_x_at(gl, ys) + _x_at(gr, ys)) / 2
    pred = (_x_at(record["left"]["points"], ys) + _x_at(record["right"]["points"], ys)) / 2
    ok = np.isfinite(true) & np.isfinite(pred)
    return float(np.abs(pred[ok] - true[ok]).mean()) if ok.any() else None


def measure(ckpt: Checkpoint, n_frames: int = 30, seeds: tuple[int, ...] = (0, 1, 2),
            snow: float = 1.0, scenario: str = "highway") -> dict:
    """Render the sequences and score ``ckpt`` on them (see :func:`score_sequences`)."""
    return score_sequences(ckpt, [render(s, n_frames, snow, scenario) for s in seeds])


# Slush-covered road, from the synthetic generator's snow model and measured on its frames
# after a 5x5 median (HLS L): under full snow, paint still showing through is L 180-188,
# bare slush ~171 (133-213 with its texture), wheel-track ruts ~125-150, snow banks
# 214-218; under half snow paint is 183-201 on a road of ~133. HLS S is 2-30 everywhere
# (nothing coloured is left), so the S band finds nothing. The band and the morphology
# were chosen on 3 x 30 synthetic frames at snow 1.0 and 0.5 (docs/snow.md): the most
# correct minus wrong detections.
PAINT_L_BAND = (182.0, 210.0)
MIN_BLOB_PX = 150
RUT_L_BAND = (100.0, 160.0)
WHEEL_TRACK_SPACING_M = (1.2, 2.2)  # the ruts lie at the lane centre +- ~0.8 m


def snow_checkpoint(base: Checkpoint, mode: str = "paint") -> Checkpoint:
    """Derive a snow checkpoint from ``base`` (same camera and bird's-eye geometry).

    Both modes: a 5x5 median first (snowflakes are salt noise; see the noise study), the
    HLS S band, the gradient and the marking and edge filters off (slush texture and rut
    edges dominate them), a 3 px opening and small-blob removal on the binary, and the
    assignment's strict head (lane bases at the nearest significant peak, coupled
    windows; no lane inferred, no pitch error excused).

    * ``"paint"``: an HLS L band on the faint paint that still shows through the slush.
      Reports the painted lines, or nothing.
    * ``"ruts"``: an L band on the dark wheel tracks, and the head's lane-width check
      set to the spacing of a car's wheels (1.2-2.2 m). ``left``/``right`` are then the
      wheel tracks, about 1 m inside the painted lines; ``offset_m`` and
      ``curvature_m`` are the lane's (traffic drives centred in its lane).
    """
    if mode not in ("paint", "ruts"):
        raise ValueError(f"mode must be paint or ruts, got {mode!r}")
    ckpt = copy.deepcopy(base)
    ckpt.name = "snow" if mode == "paint" else "snow-ruts"
    ckpt.denoise = Denoise(kind="median", kernel_size=5, sigma=1.0)
    th = ckpt.thresholds
    for name in ("color", "gradient", "marking", "edge", "marking_s"):
        band = getattr(th, name)
        setattr(th, name, Band(band.low, band.high, enabled=False))
    th.white_l = Band(*(PAINT_L_BAND if mode == "paint" else RUT_L_BAND), enabled=True)
    ckpt.morphology = Morphology(open_kernel_px=3, min_blob_px=MIN_BLOB_PX)
    # the assignment's head with the nearest-peak bases and coupled windows, strict: in
    # slush a lane is the paint seen, never one put at a lane width beside a rut, nor a
    # pair of snow banks a pitch error could excuse
    ckpt.line_fit = LineFitParams(base_peak_share=0.1, couple_windows=True)
    if mode == "ruts":
        ckpt.line_fit.lane_width_m = WHEEL_TRACK_SPACING_M
    ckpt.notes = (f"derived from '{base.name}' by lanetorch.conditioning.snow_study."
                  f"snow_checkpoint(mode={mode!r}); see docs/snow.md")
    return ckpt


def main(argv: list[str] | None = None) -> int:
    """``python -m lanetorch.conditioning.snow_study``: write the snow checkpoints and/or
    print the highway vs snow comparison on synthetic snow."""
    import argparse
    import json

    from lanetorch.checkpoint import load_preset

    p = argparse.ArgumentParser(description=main.__doc__.splitlines()[0])
    p.add_argument("--base", default="highway", help="checkpoint to derive from")
    p.add_argument("--write", metavar="JSON", help="write the paint-mode snow checkpoint")
    p.add_argument("--write-ruts", metavar="JSON", help="write the wheel-track checkpoint")
    p.add_argument("--measure", action="store_true", help="score base, snow, snow-ruts")
    p.add_argument("--frames", type=int, default=30)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--snow", type=float, nargs="+", default=[1.0, 0.5, 0.0])
    args = p.parse_args(argv)
    base = load_preset(args.base)
    cks = {base.name: base, "snow": snow_checkpoint(base, "paint"),
           "snow-ruts": snow_checkpoint(base, "ruts")}
    if args.write:
        cks["snow"].save(args.write)
    if args.write_ruts:
        cks["snow-ruts"].save(args.write_ruts)
    if args.measure:
        for level in args.snow:
            seqs = [render(s, args.frames, level) for s in args.seeds]
            for name, ck in cks.items():
                print(json.dumps({"snow": level, "checkpoint": name,
                                  **score_sequences(ck, seqs)}), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
