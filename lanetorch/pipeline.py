"""``LaneDetector``: checkpoint -> conditioning -> combined binary -> bird's-eye warp ->
lane tracking -> records and pictures.

Example:
    >>> import numpy as np
    >>> from lanetorch.checkpoint import load_preset
    >>> det = LaneDetector(load_preset("gem"), quiet=True)
    >>> det.process([np.zeros((480, 640, 3), np.uint8)])[0].record["detected"]
    False
"""

from __future__ import annotations

import sys

import cv2
import numpy as np
import torch

from lanetorch.checkpoint import Checkpoint
from lanetorch.errors import InputError
from lanetorch.lanes.tracker import LaneTracker, TrackResult
from lanetorch.output.annotate import annotate_frame, birdseye_picture
from lanetorch.output.failures import UNABLE
from lanetorch.output.records import frame_record
from lanetorch.threshold.border import LazyBorders, border_enabled

# frames this many pixels off the checkpoint's size in each axis are the same camera
# through an encoder's rounding: padded or cropped, not refused
ENCODER_SLACK_PX = 2


class FrameResult:
    """One frame's result: the tracked lanes (``track``), the binary bird's-eye view
    (``binary_bev``, (Hb, Wb) uint8: 1 the lane binary, 2 road-border pixels where the
    head looked at them, :mod:`lanetorch.threshold.border`) and, built on first access,
    the lane ``record`` and the pictures ``annotated_bgr`` (the input frame's size) and
    ``birdseye_bgr``.

    Each is built once, when first asked for: callers that need only the record
    (evaluation, fitting) skip the drawing, and a bag run draws straight into its writer's
    shared memory (:meth:`draw`). The pictures are drawn from the frame that was passed
    in, so it must not be changed before they are built.
    """

    def __init__(self, frame_bgr: np.ndarray, input_size: tuple[int, int],
                 track: TrackResult, binary_bev: np.ndarray, ckpt: Checkpoint,
                 padded: bool = False):
        self.track, self.binary_bev = track, binary_bev
        self._frame, self._input_size, self._ckpt = frame_bgr, tuple(input_size), ckpt
        # the input differed from the checkpoint's size by a row or column, cut off or
        # added at the bottom / right: pixel coordinates are the input's as they are
        self._padded = padded
        self._record: dict | None = None
        self._annotated: np.ndarray | None = None
        self._birdseye: np.ndarray | None = None

    @property
    def detected(self) -> bool:
        return self.track.detected

    def _input_scale(self) -> tuple[float, float] | None:
        w0, h0 = self._input_size
        w, h = self._ckpt.image_size
        return None if (w0, h0) == (w, h) or self._padded else (w0 / w, h0 / h)

    def _to_input(self, picture: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """A picture at the checkpoint's size back at the input's: cropped or padded at
        the bottom / right (``--pad`` inputs) or resized (``--resize``)."""
        w0, h0 = self._input_size
        if picture.shape[:2] == (h0, w0):
            if out is not None:
                out[:] = picture
                return out
            return picture
        if not self._padded:
            return cv2.resize(picture, (w0, h0), dst=out, interpolation=cv2.INTER_LINEAR)
        dst = out if out is not None else np.empty((h0, w0, 3), np.uint8)
        h, w = picture.shape[:2]
        dst[:min(h, h0), :min(w, w0)] = picture[:h0, :w0]
        if h0 > h:
            dst[h:] = dst[h - 1:h]
        if w0 > w:
            dst[:, w:] = dst[:, w - 1:w]
        return dst

    @property
    def record(self) -> dict:
        if self._record is None:
            record = frame_record(self.track, self._ckpt)
            scale = self._input_scale()
            if scale is not None:
                # --resize: report points in the input's own pixels
                for side in ("left", "right"):
                    if record[side]:
                        record[side]["points"] = [[round(x * scale[0], 2),
                                                   round(y * scale[1], 2)]
                                                  for x, y in record[side]["points"]]
            self._record = record
        return self._record

    def draw(self, annotated_out: np.ndarray, birdseye_out: np.ndarray) -> None:
        """Draw the two pictures into the given (H, W, 3) uint8 arrays (e.g. the slots
        of an output ring), which then stand for ``annotated_bgr`` and ``birdseye_bgr``."""
        if tuple(self._input_size) == tuple(self._ckpt.image_size):
            self._annotated = annotate_frame(self._frame, self.track, self._ckpt,
                                             out=annotated_out)
        else:
            small = annotate_frame(self._frame, self.track, self._ckpt)
            self._annotated = self._to_input(small, annotated_out)
        self._birdseye = birdseye_picture(self.binary_bev, self.track, out=birdseye_out)

    @property
    def annotated_bgr(self) -> np.ndarray:
        if self._annotated is None:
            self._annotated = self._to_input(annotate_frame(self._frame, self.track,
                                                            self._ckpt))
        return self._annotated

    @property
    def birdseye_bgr(self) -> np.ndarray:
        if self._birdseye is None:
            self._birdseye = birdseye_picture(self.binary_bev, self.track)
        return self._birdseye


class TorchBackend:
    """Hard-mode tensor ops: BGR uint8 frames -> binary bird's-eye (B, Hb, Wb) uint8 (the
    lane binary, and the border pixels as bit 1: :mod:`lanetorch.threshold.border`)."""

    def __init__(self, ckpt: Checkpoint):
        # imported here so that the OpenCV path does not load the tensor ops
        from lanetorch.geometry.perspective import PerspectiveTransform
        from lanetorch.threshold.lane_binary import LaneBinary

        self.ckpt = ckpt
        self.binary = LaneBinary(ckpt).eval()
        self.perspective = PerspectiveTransform(ckpt.src_points, ckpt.dst_points,
                                                ckpt.image_size, ckpt.bev_size)
        self.perspective.src_points.requires_grad_(False)

    def condition(self, rgb: torch.Tensor) -> torch.Tensor:
        if self.ckpt.denoise.kind == "none":
            return rgb
        from lanetorch.conditioning.denoise import denoise
        return denoise(rgb, self.ckpt.denoise)

    @torch.no_grad()
    def binary_bev(self, frames_bgr: list[np.ndarray], with_border: bool = True) -> np.ndarray:
        from lanetorch.io.frames import bgr_to_tensor
        from lanetorch.threshold.border import pack
        from lanetorch.threshold.morphology import bev_length_filter, bev_length_px

        rgb = self.condition(bgr_to_tensor(frames_bgr))
        bev = self.perspective(self.binary(rgb, "hard"))
        out = (bev[:, 0] >= 0.5).to(torch.uint8).numpy()
        k = bev_length_px(self.ckpt)
        if k > 1:
            out = np.stack([bev_length_filter(np.ascontiguousarray(m), k) for m in out])
        if self.binary.use_border and with_border:
            out = pack(out, self._border_bev(rgb))
        return out

    @torch.no_grad()
    def border_bev(self, frame_bgr: np.ndarray) -> np.ndarray:
        """The road-border pixels of one BGR uint8 frame in the bird's-eye view, (Hb, Wb)
        uint8 0/1 (zeros when the checkpoint has none)."""
        from lanetorch.io.frames import bgr_to_tensor

        if not self.binary.use_border:
            wb, hb = self.ckpt.bev_size
            return np.zeros((hb, wb), np.uint8)
        return self._border_bev(self.condition(bgr_to_tensor([frame_bgr])))[0]

    def _border_bev(self, rgb: torch.Tensor) -> np.ndarray:
        from lanetorch.threshold.border import border_length_px
        from lanetorch.threshold.morphology import bev_length_filter

        border = (self.perspective(self.binary.border(rgb, "hard"))[:, 0] >= 0.5)
        border = border.to(torch.uint8).numpy()
        k = border_length_px(self.ckpt)
        if k > 1:
            border = np.stack([bev_length_filter(np.ascontiguousarray(m), k) for m in border])
        return border


def make_backend(name: str, ckpt: Checkpoint):
    if name == "torch":
        return TorchBackend(ckpt)
    if name == "opencv":
        from lanetorch.backends.opencv import OpenCVBackend
        return OpenCVBackend(ckpt)
    raise ValueError(f"unknown backend {name!r} (torch or opencv)")


class LaneDetector:
    """Detect lanes in a sequence of frames from one camera.

    Args:
        ckpt: the camera's checkpoint.
        backend: ``"opencv"`` (the default: the fitted parameters run through OpenCV,
            the fastest path) or ``"torch"`` (the tensor ops in hard mode); the bird's-eye
            masks agree on >= 99.9 % of pixels (tests/test_opencv_backend.py).
        resize: resize frames of another size to ``ckpt.image_size`` instead of failing.
        undistort: optional callable BGR -> BGR applied first (camera calibration).
        quiet: do not print ``unable to detect lanes: SOURCE: REASON`` (on stderr, at the
            first frame of each stretch without lanes; ``lanetorch detect`` prints one
            line per stretch itself, with the frames, through
            :class:`lanetorch.output.failures.FailureLog`).
    """

    def __init__(self, ckpt: Checkpoint, backend: str = "opencv", resize: bool = False,
                 undistort=None, quiet: bool = False):
        self.ckpt = ckpt
        self.backend = make_backend(backend, ckpt)
        self.resize, self.undistort, self.quiet = resize, undistort, quiet
        self.tracker = LaneTracker(ckpt.line_fit, ckpt.bev_size, ckpt.metres_per_pixel,
                                   (ckpt.camera or {}).get("height_m"),
                                   (ckpt.camera or {}).get("z_near_m"))
        self._failing = False
        self._noticed = False

    def reset(self) -> None:
        """Forget the temporal state (a new sequence starts)."""
        self.tracker.reset()
        self._failing = False

    def check_frame(self, bgr: np.ndarray, source: str) -> None:
        """Raise :class:`InputError` (naming ``source``) if this frame cannot be processed
        (empty, another size without ``resize``, not the calibration's size)."""
        self._prepare(bgr, source)

    def _prepare(self, bgr: np.ndarray, source: str) -> tuple[np.ndarray, bool]:
        """The frame at the checkpoint's size, and whether it was padded / cropped."""
        w, h = self.ckpt.image_size
        if bgr is None or bgr.size == 0:
            raise InputError(f"{source}: empty frame")
        if self.undistort is not None:
            try:
                bgr = self.undistort(bgr)
            except InputError as exc:  # name the frame, not just "frame"
                raise InputError(f"{source}: {str(exc).removeprefix('frame: ')}") from exc
        h0, w0 = bgr.shape[:2]
        if (h0, w0) == (h, w):
            return bgr, False
        if abs(w0 - w) <= ENCODER_SLACK_PX and abs(h0 - h) <= ENCODER_SLACK_PX \
                and not self.resize:
            # the same camera through an encoder that rounds sizes (mp4v stores even
            # sizes: 375 rows come back as 374): the pixels are where they were
            if not self._noticed:
                print(f"notice: {source}: frame is {w0}x{h0}, checkpoint "
                      f"'{self.ckpt.name}' expects {w}x{h}: padding / cropping the bottom "
                      "rows and right columns (an encoder's rounding; pixel coordinates "
                      "unchanged)", file=sys.stderr)
                self._noticed = True
            fixed = cv2.copyMakeBorder(bgr[:h, :w], 0, max(0, h - h0), 0, max(0, w - w0),
                                       cv2.BORDER_REPLICATE)
            return fixed, True
        if not self.resize:
            raise InputError(
                f"{source}: frame is {w0}x{h0} but checkpoint '{self.ckpt.name}' expects "
                f"{w}x{h}: this is another camera or calibration; fit a checkpoint for it "
                "(`lanetorch fit`, see docs/fitting.md), or pass --resize to scale the "
                "frames (which does not make the checkpoint fit another camera)")
        return cv2.resize(bgr, (w, h), interpolation=cv2.INTER_AREA), False

    def process(self, frames_bgr: list[np.ndarray], sources: list[str] | None = None
                ) -> list[FrameResult]:
        """Process frames (BGR uint8, in time order) as one batch for the image ops."""
        sources = sources or ["frame"] * len(frames_bgr)
        prepared = [self._prepare(f, s) for f, s in zip(frames_bgr, sources, strict=True)]
        if not prepared:
            return []
        frames = [f for f, _ in prepared]
        # road borders on demand: only the frames whose paint leaves the head in doubt pay
        # for them (lanetorch.threshold.border)
        lazy = border_enabled(self.ckpt)
        bevs = self.backend.binary_bev(frames, with_border=not lazy)
        results = []
        for original, (frame, padded), bev, source in zip(frames_bgr, prepared, bevs, sources,
                                                          strict=True):
            if lazy:
                borders = LazyBorders(bev, lambda f=frame: self.backend.border_bev(f))
                track = self.tracker.update(bev, borders)
                bev = borders.packed()   # the bird's-eye picture shows the borders looked at
            else:
                track = self.tracker.update(bev)
            if not track.detected and not self._failing and not self.quiet:
                print(f"{UNABLE}: {source}: {track.reason or 'no reason given'}",
                      file=sys.stderr)
            self._failing = not track.detected
            h0, w0 = original.shape[:2]
            results.append(FrameResult(frame, (w0, h0), track, bev, self.ckpt, padded))
        return results
