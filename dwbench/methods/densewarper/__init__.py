"""DenseWarper (ICLR 2026): epipolar fusion, the Warper (deformable convolutions), soft-argmax decoding.

Modules: ``deform`` (pure-PyTorch DCN v1), ``fusion`` (heatmap-space epipolar max and the fused maps),
``warper`` (the per-temporal-mode Warper), ``kernel`` (its compiled CPU warp, ``deform_warp.c``),
``concurrent`` (the modes' Warpers side by side on the cores), ``decode`` (windowed soft-argmax, 2D loss),
``model``, ``official`` (the official checkpoint as a dwbench training folder).
"""

from . import method  # noqa: F401  registers "densewarper"
