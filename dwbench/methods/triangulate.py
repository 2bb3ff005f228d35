"""The algebraic baselines: weighted DLT of the captured views (the paper's Full and Sparse triangulation).

With the ``full`` schedule every view is seen at every output frame: the Full algebraic baseline. With an
interleaved (or nonuniform) schedule each view contributes its latest capture (``fill="hold"``) or its 2D
interpolated between its captures (``fill="linear"``): the Sparse baseline, whose error grows with the interval.
"""

from __future__ import annotations

import numpy as np

from ..geometry.triangulation import triangulate_cameras
from . import register
from ..options import Option
from .base import Method
from .observations import FILLS, capture_keypoints, views_at_frames


def fill_invalid(poses: np.ndarray) -> np.ndarray:
    """Replace non-finite joints by the same joint of the nearest earlier finite pose (the first finite one
    before any), so that a frame with fewer than 2 usable views repeats the last estimate.

    Args:
        poses: (N, J, 3) mm.
    Returns:
        (N, J, 3) mm; still NaN for a joint that is never finite.
    """
    poses = np.array(poses, dtype=np.float64)
    ok = np.isfinite(poses).all(axis=-1)  # (N, J)
    n = np.arange(poses.shape[0])[:, None]
    last = np.maximum.accumulate(np.where(ok, n, -1), axis=0)  # latest finite index so far, -1 if none
    first = np.argmax(ok, axis=0)  # first finite index per joint (0 if never, caught below)
    src = np.where(last >= 0, last, first[None, :])
    return np.take_along_axis(poses, src[..., None], axis=0)


def triangulate_views(cameras, uv: np.ndarray, conf: np.ndarray, weighted: bool = True) -> np.ndarray:
    """Weighted DLT of per-view 2D, holding the last estimate where fewer than 2 views are usable.

    Args:
        cameras: V :class:`dwbench.geometry.camera.Camera`.
        uv: (V, N, J, 2) px of the original (distorted) images.
        conf: (V, N, J) confidences; 0 ignores a view.
        weighted: weight each view's DLT rows by its confidence (else every view with confidence > 0 counts 1).
    Returns:
        (N, J, 3) mm, world frame.
    """
    w = conf if weighted else (conf > 0).astype(np.float64)
    return fill_invalid(triangulate_cameras(cameras, uv, w))


@register("triangulate")
class Triangulate(Method):
    """Weighted DLT of each view's latest observation at every output frame."""

    label = "Triangulate"
    inputs = ("full", "sparse")
    OPTIONS = {"fill": Option("hold", "how a view's missing frames are filled from its captures", choices=FILLS),
               "weighted": Option(True, "weight each view by its detector confidence (false: the paper's "
                                        "Algebraic DLT)")}

    def __init__(self, **options):
        super().__init__(**options)
        # table rows must tell the variants apart: the paper's "Algebraic" is the unweighted DLT
        self.label = "Triangulate (weighted)" if self.options["weighted"] else "Algebraic"
        if self.options["fill"] == "linear":
            self.label += ", linear fill"

    def predict(self, seq, source: str, schedule, frames: np.ndarray | None = None) -> np.ndarray:
        kp, cf = seq.keypoints(source)
        uv_cap, cf_cap = capture_keypoints(kp, cf, schedule)
        uv, conf = views_at_frames(schedule, uv_cap, cf_cap, schedule.output_frames, self.options["fill"])
        return self.at_frames(triangulate_views(seq.cameras, uv, conf, self.options["weighted"]), schedule, frames)
