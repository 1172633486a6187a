"""Start a fit for a camera of another image size from an existing checkpoint."""

from __future__ import annotations

from lanetorch.checkpoint import Checkpoint, from_camera
from lanetorch.geometry.camera import bev_range_m


def adapt_to_image_size(ckpt: Checkpoint, image_size: tuple[int, int]) -> Checkpoint:
    """``ckpt`` moved to frames of ``image_size``: the focal length scales with the width
    (square pixels), the principal point with each axis; the pose, the bird's-eye view and
    all thresholds stay. The region of interest is dropped: drawn for another camera's
    horizon it can cut the new camera's road in half (the highway's ROI hid everything
    above row 355 of TuSimple's 720), and the bird's-eye footprint limits the pixels
    anyway. This is the "hand-tuned for another camera" starting point a user has before
    fitting."""
    if tuple(image_size) == tuple(ckpt.image_size):
        return ckpt
    if not ckpt.camera:
        raise ValueError(f"checkpoint '{ckpt.name}' has no camera block to adapt")
    sx = image_size[0] / ckpt.image_size[0]
    sy = image_size[1] / ckpt.image_size[1]
    cam = dict(ckpt.camera)
    z_near = cam.pop("z_near_m")
    cam.update(fx=cam["fx"] * sx, fy=cam["fy"] * sx, cx=cam["cx"] * sx, cy=cam["cy"] * sy)
    return from_camera(ckpt.name, tuple(image_size), ckpt.bev_size, ckpt.metres_per_pixel,
                       z_near, cam, thresholds=ckpt.thresholds, roi=None,
                       morphology=ckpt.morphology, line_fit=ckpt.line_fit,
                       denoise=ckpt.denoise, calibration=ckpt.calibration,
                       notes=f"{ckpt.name} adapted to {image_size[0]}x{image_size[1]}")


def with_focal_length(ckpt: Checkpoint, fx_px: float) -> Checkpoint:
    """``ckpt`` with the camera's focal length ``fx_px`` (pixels; ``fy`` scaled alike), its
    pose refocused so that the horizon row and the lanes' slopes in the image stay
    (``road_calibration.focal.refocus``), and the bird's-eye range of the refocused camera
    (:func:`lanetorch.geometry.camera.bev_range_m`): a focal length given for a real camera,
    whose start came from another one. The thresholds and the head stay.

    Example:
        >>> from lanetorch.checkpoint import load_preset
        >>> hw = load_preset("highway")
        >>> c = with_focal_length(hw, 1000.0).camera
        >>> round(c["fx"]), round(c["cy"] - c["fy"] * __import__("math").tan(c["pitch"]), 1)
        (1000, 170.7)
    """
    from training.road_calibration.focal import refocus

    if not ckpt.camera:
        raise ValueError(f"checkpoint '{ckpt.name}' has no camera block to refocus")
    cam = dict(ckpt.camera)
    cam.pop("z_near_m")
    cam = refocus(cam, float(fx_px))
    z_near, z_far = bev_range_m(cam, ckpt.image_size)
    rows = max(1, int(round((z_far - z_near) / ckpt.metres_per_pixel[1])))
    return from_camera(ckpt.name, ckpt.image_size, (ckpt.bev_size[0], rows),
                       ckpt.metres_per_pixel, z_near, cam, thresholds=ckpt.thresholds,
                       roi=ckpt.roi, morphology=ckpt.morphology, line_fit=ckpt.line_fit,
                       denoise=ckpt.denoise, calibration=ckpt.calibration,
                       notes=f"{ckpt.name} refocused to fx {fx_px:.0f} px")
