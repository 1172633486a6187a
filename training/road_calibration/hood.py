"""The bonnet at the bottom of calibrate-road's frames: the rows below which no lane line
is ever seen (:func:`lanetorch.geometry.bonnet.rows_from_line_ends`, on the segments of
the lines that meet in the vanishing point)."""

from __future__ import annotations

from lanetorch.geometry.bonnet import rows_from_line_ends


def hood_rows_px(evidence, image_size: tuple[int, int]) -> int:
    """Rows of bonnet at the bottom of frames of ``image_size`` (W, H), from the
    :class:`training.road_calibration.evidence.FrameEvidence` of the frames (their
    segments kept, the vanishing point's inliers only)."""
    segments = [None if e.segments is None or e.inliers is None or not e.inliers.any()
                else e.segments[e.inliers] for e in evidence]
    return rows_from_line_ends(segments, image_size)
