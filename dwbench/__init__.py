"""dwbench: multi-view 3D human pose from sparse interleaved cameras.

Reproduces DenseWarper (ICLR 2026) and its baselines on one store format, one
camera model and one metric module.
"""

__version__ = "0.1.0"
