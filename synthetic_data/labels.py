"""Ground-truth labels of one rendered frame (one ``labels.jsonl`` line).

Polylines come from the same road formula the renderer uses, projected with the frame's
ground-to-image homography, and keep only what a viewer can see: inside the image, on a
dash, wide enough to cover a pixel, not hidden by a vehicle or the bonnet, and with paint
left after wear or snow. ``bev_coeffs_m`` fit the whole line (dash gaps included) over the
bird's-eye view's range. A kerb (varied world) is labelled along its base line on the road,
where the road surface ends, while its step stands at least a pixel high.
"""

from __future__ import annotations

import numpy as np

from lanetorch.checkpoint import from_camera
from lanetorch.geometry.camera import default_dst_points
from synthetic_data.conditions import Effects
from synthetic_data.renderer import FrameSpec, Rendered
from synthetic_data.road import Kerb, Marking, road_normal, road_to_ground
from synthetic_data.scenarios import Scenario

STRAIGHT_RADIUS_M = 1e5      # the radius written for a straight road
START_NS = 1_700_000_000_000_000_000   # first stamp (same default as the bag writer)


def camera_record(scn: Scenario, spec: FrameSpec) -> dict[str, float]:
    c = scn.camera
    return {"fx": c.fx, "fy": c.fy, "cx": c.cx, "cy": c.cy, "pitch": float(spec.pitch),
            "yaw": float(spec.yaw), "roll": float(spec.roll), "height_m": c.height_m}


def bev_geometry(scn: Scenario, ground_to_image: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                                        np.ndarray]:
    """``image_to_bev``, ``src_points`` and ``dst_points`` of
    :func:`lanetorch.checkpoint.from_camera` for the frame's camera, from the frame's own
    ground-to-image homography (the renderer made it with the same camera model): the same
    matrices to rounding (tested), at a tenth of the cost of building a checkpoint."""
    bev = scn.bev
    w, h = bev.bev_size
    mx, my = bev.metres_per_pixel
    bev_to_ground = np.array([[mx, 0.0, -mx * w / 2.0], [0.0, -my, bev.z_near_m + my * h],
                              [0.0, 0.0, 1.0]])
    bev_to_image = ground_to_image @ bev_to_ground
    image_to_bev = np.linalg.inv(bev_to_image)
    image_to_bev /= image_to_bev[2, 2]
    dst = default_dst_points(bev.bev_size)
    # (the inverse of image_to_bev up to its scale, which the division cancels)
    p = np.c_[dst, np.ones(len(dst))] @ bev_to_image.T
    return image_to_bev, p[:, :2] / p[:, 2:3], dst


def _samples(length_m: float, coarse: bool) -> np.ndarray:
    """Arc lengths along a line: every 0.1 m (the plain world, as it always was), or in the
    varied world every 0.1 m up to 10 m, 0.2 m up to 30 m and 0.4 m beyond (a row of the
    image spans more road further away)."""
    if not coarse:
        return np.arange(0.0, length_m, 0.1)
    return np.concatenate([np.arange(0.0, 10.0, 0.1), np.arange(10.0, 30.0, 0.2),
                           np.arange(30.0, length_m, 0.4)])


def _polyline(scn: Scenario, spec: FrameSpec, m: Marking | Kerb, r: Rendered,
              effects: Effects) -> tuple[list[list[float]], list[float] | None]:
    c, bev, road = scn.camera, scn.bev, scn.road
    W, H = c.image_size
    kerb = isinstance(m, Kerb)
    z_far = road.label_z_max_m or 1.5 * bev.z_far_m
    s = _samples(z_far * 1.5 + 10.0, scn.world == "varied")
    x, z = road_to_ground(s, np.full_like(s, m.offset_m), spec.pose)
    # bird's-eye polynomial over the view's range
    fit = (z >= bev.z_near_m) & (z <= bev.z_far_m)
    if fit.sum() >= 3:
        coeffs = [float(v) for v in np.polyfit(z[fit], x[fit], 2)]
    else:
        coeffs = None      # the line never crosses the bird's-eye view's range
    p = r.ground_to_image @ np.stack([x, z, np.ones_like(x)])
    ok = (p[2] > 1e-9) & (z > 0.5) & (z <= z_far)
    with np.errstate(divide="ignore", invalid="ignore"):
        px, py = p[0] / p[2], p[1] / p[2]
    bottom = H - 1 - c.hood_rows_px
    ok &= (px >= 0.5) & (px <= W - 1.5) & (py >= 0) & (py <= bottom)
    if kerb:
        # the step must stand at least a pixel high, and its face must turn towards the
        # camera by enough that the base line is not hidden behind the kerb stone (the
        # inner kerb of a bend, far ahead, is seen from the sidewalk's side)
        ok &= m.height_m * c.fy / np.maximum(z, 1e-6) >= 1.0
        nx, nz = road_normal(s, spec.pose)
        facing = m.side * (x * nx + z * nz)      # camera-to-base distance along the face
        ok &= facing * m.height_m / c.height_m >= 0.6 * z / c.fx
    else:
        ok &= m.width_m * c.fx / np.maximum(z, 1e-6) >= 1.5
    if not kerb and m.dashed:
        period = m.dash_m + m.gap_m
        phase = np.mod(spec.pose.s_m + s - m.phase_m, period)
        margin = 1.5 * z ** 2 / (c.fy * c.height_m) + 0.05   # ~1.5 px along the road
        ok &= (phase > margin) & (phase < m.dash_m - margin)
    ix = np.clip(np.rint(np.nan_to_num(px)), 0, W - 1).astype(np.int64)
    iy = np.clip(np.rint(np.nan_to_num(py)), 0, H - 1).astype(np.int64)
    ok &= ~r.occluded[iy, ix]
    paint_alpha = None if kerb else r.paint_alpha
    if paint_alpha is not None:
        ok &= paint_alpha[iy, ix] >= effects.paint_visible_alpha + 0.1
    # one point where the line crosses every label_row_step_px-th row (nearest crossing):
    # rows bottom - step * k; each visible segment crosses the rows between its ends
    step = road.label_row_step_px
    both = ok[:-1] & ok[1:]
    y0, y1 = py[:-1], py[1:]
    seg = np.nonzero(both & (y0 != y1))[0]
    if not len(seg):
        return [], coeffs
    lo = np.minimum(y0[seg], y1[seg])
    hi = np.maximum(y0[seg], y1[seg])
    k_lo = np.ceil((bottom - hi) / step).astype(np.int64)
    k_hi = np.floor((bottom - lo) / step).astype(np.int64)
    k_lo = np.maximum(k_lo, 0)
    k_hi = np.minimum(k_hi, int(bottom // step))
    n = np.maximum(k_hi - k_lo + 1, 0)
    if not n.sum():
        return [], coeffs
    seg_k = np.repeat(seg, n)
    ks = np.repeat(k_lo, n) + (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n))
    # the nearest crossing of each row: the first segment (segments run outwards)
    ks_u, first = np.unique(ks, return_index=True)
    i = seg_k[first]
    row = bottom - step * ks_u.astype(np.float64)
    t = (row - y0[i]) / (y1[i] - y0[i])
    x_k = px[i] + t * (px[i + 1] - px[i])
    # the samples either side were visible; check the pixel the point itself lands on
    jx = np.clip(np.rint(x_k), 0, W - 1).astype(np.int64)
    jy = row.astype(np.int64)
    keep = ~r.occluded[jy, jx]
    if paint_alpha is not None:
        keep &= paint_alpha[jy, jx] >= effects.paint_visible_alpha + 0.1
    return [[round(float(a), 2), float(b)] for a, b in zip(x_k[keep], row[keep],
                                                         strict=True)], coeffs


def _polylines_batch(scn: Scenario, spec: FrameSpec, bounds, r: Rendered,
                     effects: Effects) -> list[tuple[list[list[float]], list[float] | None]]:
    """:func:`_polyline` for all borders at once (the varied world: coarse sampling, the
    bird's-eye fit by batched normal equations on a scaled distance)."""
    c, bev, road = scn.camera, scn.bev, scn.road
    W, H = c.image_size
    n_b = len(bounds)
    if not n_b:
        return []
    z_far = road.label_z_max_m or 1.5 * bev.z_far_m
    s = _samples(z_far * 1.5 + 10.0, True)
    offs = np.array([b.offset_m for b in bounds])
    S = np.broadcast_to(s, (n_b, len(s)))
    x, z = road_to_ground(S, np.broadcast_to(offs[:, None], S.shape), spec.pose)
    # X = a Z^2 + b Z + c over the view's range, in t = Z / scale for a well-posed system
    fit = (z >= bev.z_near_m) & (z <= bev.z_far_m)
    scale = bev.z_far_m
    t = z / scale
    A = np.stack([t * t, t, np.ones_like(t)], axis=-1) * fit[..., None]
    AtA = np.einsum("lni,lnj->lij", A, A)
    Atx = np.einsum("lni,ln->li", A, x)
    enough = fit.sum(axis=1) >= 3
    coeffs = [None] * n_b
    if enough.any():
        sol = np.linalg.solve(AtA[enough], Atx[enough][..., None])[..., 0]
        for j, (a, b_, c0) in zip(np.nonzero(enough)[0], sol, strict=True):
            coeffs[j] = [float(a / scale ** 2), float(b_ / scale), float(c0)]
    G = r.ground_to_image
    p0 = G[0, 0] * x + G[0, 1] * z + G[0, 2]
    p1 = G[1, 0] * x + G[1, 1] * z + G[1, 2]
    p2 = G[2, 0] * x + G[2, 1] * z + G[2, 2]
    ok = (p2 > 1e-9) & (z > 0.5) & (z <= z_far)
    with np.errstate(divide="ignore", invalid="ignore"):
        px, py = p0 / p2, p1 / p2
    bottom = H - 1 - c.hood_rows_px
    ok &= (px >= 0.5) & (px <= W - 1.5) & (py >= 0) & (py <= bottom)
    zz = np.maximum(z, 1e-6)
    for j, m in enumerate(bounds):
        if isinstance(m, Kerb):
            ok[j] &= m.height_m * c.fy / zz[j] >= 1.0
            nx, nz = road_normal(s, spec.pose)
            facing = m.side * (x[j] * nx + z[j] * nz)
            ok[j] &= facing * m.height_m / c.height_m >= 0.6 * z[j] / c.fx
        else:
            ok[j] &= m.width_m * c.fx / zz[j] >= 1.5
            if m.dashed:
                period = m.dash_m + m.gap_m
                phase = np.mod(spec.pose.s_m + s - m.phase_m, period)
                margin = 1.5 * z[j] ** 2 / (c.fy * c.height_m) + 0.05
                ok[j] &= (phase > margin) & (phase < m.dash_m - margin)
    ix = np.clip(np.rint(np.nan_to_num(px)), 0, W - 1).astype(np.int64)
    iy = np.clip(np.rint(np.nan_to_num(py)), 0, H - 1).astype(np.int64)
    ok &= ~r.occluded[iy, ix]
    paint = np.array([not isinstance(m, Kerb) for m in bounds])
    alpha_ok = None
    if r.paint_alpha is not None:
        alpha_ok = r.paint_alpha[iy, ix] >= effects.paint_visible_alpha + 0.1
        ok &= alpha_ok | ~paint[:, None]
    pts = _crossings_batch(ok, px, py, bottom, road.label_row_step_px, W, r,
                           effects.paint_visible_alpha + 0.1, paint)
    return list(zip(pts, coeffs, strict=True))


def _crossings_batch(ok, px, py, bottom, step, W, r: Rendered, alpha_min: float,
                     paint: np.ndarray) -> list[list[list[float]]]:
    """The nearest crossing of every ``step``-th row by the visible segments of each line
    (``ok``, ``px``, ``py``: (lines, samples)), all lines at once; not behind an occluder,
    and for ``paint`` (lines,) lines where paint is left (``r.paint_alpha >= alpha_min``).
    """
    n_b = ok.shape[0]
    both = ok[:, :-1] & ok[:, 1:]
    y0, y1 = py[:, :-1], py[:, 1:]
    line, seg = np.nonzero(both & (y0 != y1))
    out: list[list[list[float]]] = [[] for _ in range(n_b)]
    if not len(seg):
        return out
    a0, a1 = y0[line, seg], y1[line, seg]
    lo, hi = np.minimum(a0, a1), np.maximum(a0, a1)
    k_lo = np.maximum(np.ceil((bottom - hi) / step).astype(np.int64), 0)
    k_hi = np.minimum(np.floor((bottom - lo) / step).astype(np.int64), int(bottom // step))
    n = np.maximum(k_hi - k_lo + 1, 0)
    total = int(n.sum())
    if not total:
        return out
    ks = np.repeat(k_lo, n) + (np.arange(total) - np.repeat(np.cumsum(n) - n, n))
    # the nearest crossing of a row: its first segment along the line (segments are in
    # order within each line, lines one after the other)
    kmax = int(bottom // step) + 1
    _, first = np.unique(np.repeat(line, n) * kmax + ks, return_index=True)
    j = np.repeat(line, n)[first]
    i = np.repeat(seg, n)[first]
    row = bottom - step * ks[first].astype(np.float64)
    t = (row - py[j, i]) / (py[j, i + 1] - py[j, i])
    x_k = px[j, i] + t * (px[j, i + 1] - px[j, i])
    H = r.occluded.shape[0]
    jx = np.clip(np.rint(x_k), 0, W - 1).astype(np.int64)
    jy = np.clip(row.astype(np.int64), 0, H - 1)
    keep = ~r.occluded[jy, jx]
    if r.paint_alpha is not None and paint.any():
        keep &= ~paint[j] | (r.paint_alpha[jy, jx] >= alpha_min)
    j, x_k, row = j[keep], x_k[keep], row[keep]
    xs, rs = x_k.tolist(), row.tolist()
    bounds = np.searchsorted(j, np.arange(n_b + 1))
    for b in range(n_b):
        a, e = bounds[b], bounds[b + 1]
        if e > a:
            out[b] = [[round(x, 2), y] for x, y in zip(xs[a:e], rs[a:e], strict=True)]
    return out


def build_label(scn: Scenario, spec: FrameSpec, r: Rendered, frame: int, seed: int,
                effects: Effects, params: dict) -> dict:
    """The ``labels.jsonl`` record of frame ``frame``."""
    c, bev = scn.camera, scn.bev
    camera = camera_record(scn, spec)
    if scn.world == "varied":
        image_to_bev, src, dst = bev_geometry(scn, r.ground_to_image)
    else:         # the plain world, exactly as it always was
        ckpt = from_camera(scn.name, c.image_size, bev.bev_size, bev.metres_per_pixel,
                           bev.z_near_m, camera)
        image_to_bev, src, dst = ckpt.image_to_bev, ckpt.src_points, ckpt.dst_points
    lanes = []
    bounds = spec.layout.boundaries
    if scn.world == "varied":
        polys = _polylines_batch(scn, spec, bounds, r, effects)
    else:         # the plain world, exactly as it always was
        polys = [_polyline(scn, spec, m, r, effects) for m in bounds]
    for m, (pts, coeffs) in zip(bounds, polys, strict=True):
        if isinstance(m, Kerb):
            lanes.append({"id": m.id, "role": m.role, "kind": "kerb", "color": None,
                          "dashed": False, "width_m": m.top_width_m, "height_m": m.height_m,
                          "offset_m": m.offset_m, "points_px": pts, "bev_coeffs_m": coeffs})
        else:
            lanes.append({"id": m.id, "role": m.role, "kind": "paint", "color": m.color,
                          "dashed": m.dashed, "width_m": m.width_m, "offset_m": m.offset_m,
                          "points_px": pts, "bev_coeffs_m": coeffs})
    k = spec.pose.curvature_inv_m
    radius = STRAIGHT_RADIUS_M if abs(k) < 1.0 / STRAIGHT_RADIUS_M else 1.0 / abs(k)
    period_ns = round(1e9 / c.rate_hz)
    return {
        "frame": frame, "stamp_ns": START_NS + frame * period_ns,
        "image": f"frames/{frame:06d}.png", "mask": f"masks/{frame:06d}.png",
        "scenario": scn.name, "seed": seed, "image_size": list(c.image_size),
        "camera": camera, "bev_size": list(bev.bev_size),
        "metres_per_pixel": list(bev.metres_per_pixel), "z_near_m": bev.z_near_m,
        "image_to_bev": image_to_bev.tolist(), "src_points": src.tolist(),
        "dst_points": dst.tolist(), "lanes": lanes,
        "lane_width_m": spec.layout.lane_width_m, "ego_offset_m": spec.pose.offset_m,
        "heading_rad": spec.pose.heading_rad, "curvature_radius_m": radius,
        "curvature_inv_m": k, "s_m": spec.pose.s_m,
        "conditions": dict(spec.conditions), "params": params,
    }
