"""One camera's frames for ``dwbench prepare custom --images``: a folder of images or a video file, read with
OpenCV in blocks (a whole video is never held in memory).

A folder: its files with an extension of :data:`IMAGE_EXTENSIONS` (case-insensitive; other files are ignored),
in sorted file-name order (plain string order: name frames with zero-padded numbers), read by ``cv2.imread``;
frame index = position in that order. A file: a video read by ``cv2.VideoCapture`` (any container and codec the
installed OpenCV's backends decode), frame index = decode order; its frame count is found by grabbing every frame
once (a container's stated count is not always exact). Frames are handed out as RGB uint8 (H, W, 3), H x W the
image size in px.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ...errors import DwbenchError

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm")


class ViewFrames:
    """The frames of one view: ``n_frames``, ``size`` (width, height) px, :meth:`blocks`."""

    def __init__(self, path: str | os.PathLike):
        import cv2

        self.path = Path(path)
        self.files: list[Path] | None       # the images of a folder; None for a video
        if not self.path.exists():
            raise DwbenchError("image folder or video not found", self.path)
        if self.path.is_dir():
            self.files = sorted((p for p in self.path.iterdir()
                                 if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS), key=lambda p: p.name)
            if not self.files:
                raise DwbenchError(f"no image in this folder (extensions: {', '.join(IMAGE_EXTENSIONS)})",
                                   self.path)
            self.n_frames = len(self.files)
            first = self._read_image(self.files[0])
            self.size = (int(first.shape[1]), int(first.shape[0]))
        else:
            from ..blazepose import _native_stderr_silenced

            self.files = None
            with _native_stderr_silenced():     # FFmpeg's own complaint about a bad file would be a second line
                cap = cv2.VideoCapture(str(self.path))
            try:
                if not cap.isOpened():
                    raise DwbenchError("cannot open this video with OpenCV (not a video, or no decoder for its "
                                       "codec); give a folder of images instead", self.path)
                n = 0
                while cap.grab():
                    n += 1
                w, h = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
            finally:
                cap.release()
            if n == 0:
                raise DwbenchError("no frame could be decoded from this video", self.path)
            self.n_frames, self.size = n, (w, h)

    def _read_image(self, path: Path) -> np.ndarray:
        import cv2

        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if img is None:
            raise DwbenchError("cannot read this image with OpenCV (corrupt, or not an image)", path)
        return img

    def _checked(self, bgr: np.ndarray, t: int, where: Path) -> np.ndarray:
        if (bgr.shape[1], bgr.shape[0]) != tuple(self.size):
            raise DwbenchError(f"frame {t} is {bgr.shape[1]}x{bgr.shape[0]} px, the view's first frame "
                               f"{self.size[0]}x{self.size[1]}", where)
        return bgr[..., ::-1]

    def blocks(self, block: int = 32) -> Iterator[tuple[int, np.ndarray]]:
        """Yield ``(t0, frames)``: frames (n <= block, H, W, 3) uint8 RGB of frames t0 .. t0 + n - 1."""
        import cv2

        if self.files is not None:
            for t0 in range(0, self.n_frames, block):
                yield t0, np.stack([self._checked(self._read_image(p), t0 + i, p)
                                    for i, p in enumerate(self.files[t0:t0 + block])])
            return
        cap = cv2.VideoCapture(str(self.path))
        try:
            t0, buf = 0, []
            for t in range(self.n_frames):
                ok, bgr = cap.read()
                if not ok:
                    raise DwbenchError(f"frame {t} of {self.n_frames} could not be decoded", self.path)
                buf.append(self._checked(bgr, t, self.path))
                if len(buf) == block:
                    yield t0, np.stack(buf)
                    t0, buf = t0 + len(buf), []
            if buf:
                yield t0, np.stack(buf)
        finally:
            cap.release()


def open_views(paths: list[str | os.PathLike], cameras) -> list[ViewFrames]:
    """One :class:`ViewFrames` per camera (view i = camera i), checked against the calibration: as many views as
    cameras, every view the same number of frames (frame t of every view is one instant), and each view's
    image size the camera's ``image_size``."""
    if len(paths) != len(cameras):
        raise DwbenchError(f"{len(cameras)} cameras in the calibration but {len(paths)} --images; give one image "
                           f"folder or video per camera, in the calibration's order "
                           f"({', '.join(c.name for c in cameras)})")
    views = [ViewFrames(p) for p in paths]
    for v, cam in zip(views, cameras):
        if tuple(v.size) != tuple(int(s) for s in cam.image_size):
            raise DwbenchError(f"images are {v.size[0]}x{v.size[1]} px but camera {cam.name} of the calibration "
                               f"has image_size {cam.image_size[0]}x{cam.image_size[1]}", v.path)
    counts = {v.n_frames for v in views}
    if len(counts) > 1:
        raise DwbenchError("the views have different frame counts ("
                           + ", ".join(f"{v.path.name}: {v.n_frames}" for v in views)
                           + "); frame t of every view must be the same instant: trim them to one length")
    return views
