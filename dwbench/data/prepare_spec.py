"""The settings every ``dwbench prepare`` command shares, defined once (:class:`PrepareSpec`).

The options of ``prepare sample|motion|h36m|3dhp|custom``, :func:`dwbench.data.prepare.build_store`'s defaults and
``dwbench options``' prepare section come from here. No numpy: the CLI reads it light.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from ..options import Option, check_options

#: how a store keeps heatmaps: none, dense float16 maps, or Gaussian parameters rendered on read
HEATMAP_MODES = ("none", "dense", "params")
#: the box each source's heatmaps stand for: around the GT joints (the official code) or the source's own 2D
CROP_FROM = ("gt", "source")
#: heatmap side H = W (px) and the image crop side it stands for (px), as in the official code
HEATMAP_SIZE = 64
CROP_SIZE = 256
#: half-width in sigmas of each rendered Gaussian's window (the official generator's 3)
DEFAULT_TRUNCATE = 3.0

_SOURCE_HELP = (
    "2D source (repeatable): gt, synthetic:PROFILE[,seed=N][,share=S] (S in [0, 1]: the systematic share of "
    "sb-systematic's error), render:blazepose[,seed=N] (a real network on rendered people; the 'render' extra), "
    "heatmaps:PATH (your own heatmaps: an .h5 with a group per sequence, a folder of per-sequence .h5/.npz files "
    "or one .npz; channels joined to h36m17 by name; data_specs/heatmaps.md; e.g. --source heatmaps:my_hrnet.h5), "
    "keypoints:PATH (your own 2D keypoints, px, same layouts and joint names, or a folder per sequence of COCO or "
    "mmpose JSON files, one per view; heatmaps rendered from them; e.g. --source keypoints:my_rtmpose.h5), or one "
    "the data provides")


def _field(default: Any, help: str, **kw) -> Any:
    option = Option(default, help, **kw)
    if isinstance(default, list):
        return dataclasses.field(default_factory=lambda: list(default), metadata={"option": option})
    return dataclasses.field(default=default, metadata={"option": option})


@dataclass(frozen=True)
class PrepareSpec:
    """How a store is written (every field a ``dwbench prepare`` option; ``crop_size`` is spelled ``--crop``).

    Attributes:
        sources: 2D source specs (:func:`dwbench.data.sources.parse_source`).
        heatmaps: one of :data:`HEATMAP_MODES`.
        heatmap_size: H = W, heatmap px.
        crop_size: the image crop side the heatmaps stand for, image px.
        crop_from: one of :data:`CROP_FROM`.
        sigma: base Gaussian sigma, heatmap px (None: heatmap size / 32).
        truncate: each Gaussian's window half-width in sigmas (None: whole Gaussians).
        seed: default seed of synthetic sources.
        jobs: worker processes writing sequences side by side (0: one per CPU; the store is the same for any).
    """

    sources: list = _field(["gt"], _SOURCE_HELP, type=str, many=True)
    heatmaps: str = _field("params", "store Gaussian parameters (rendered on read), dense float16 heatmaps, or none",
                           choices=("params", "dense", "none"))
    heatmap_size: int = _field(HEATMAP_SIZE, "heatmap H = W", minimum=4, maximum=1024, unit="px")
    crop_size: int = _field(CROP_SIZE, "image crop side the heatmaps stand for", minimum=1, unit="px")
    crop_from: str = _field("gt", "crop box around the GT joints (official) or around each source's own 2D joints",
                            choices=CROP_FROM)
    sigma: float | None = _field(None, "heatmap Gaussian sigma (default: heatmap size / 32, i.e. 2 at 64)",
                                 type=float, above=0, maximum=256, unit="heatmap px")
    truncate: float | None = _field(DEFAULT_TRUNCATE, "cut each heatmap Gaussian to a window of +-N sigma (3 = the "
                                    "official generator's), or none for whole Gaussians", type=float, above=0,
                                    none="none")
    seed: int = _field(0, "seed of synthetic sources", minimum=0, maximum=2 ** 32 - 1)
    jobs: int = _field(0, "worker processes writing sequences side by side (0 = one per CPU; the store is the "
                          "same for every value)", minimum=0, maximum=1024)

    def __post_init__(self):
        checked = check_options("prepare", self.options(), dataclasses.asdict(self))
        for k, v in checked.items():
            object.__setattr__(self, k, v)

    @classmethod
    def options(cls) -> dict[str, Option]:
        """The fields as typed options."""
        return {f.name: f.metadata["option"] for f in dataclasses.fields(cls)}

    def build_options(self) -> dict[str, Any]:
        """The fields as :func:`dwbench.data.prepare.build_store` keywords."""
        return dataclasses.asdict(self)
