"""The compiled pass of the epipolar fusion (``epipolar_fan.c``): fan bins and line maxima, built on first use.

:func:`~.fusion.epipolar_max` runs this pass where it can (CPU, float32 heatmaps that need no gradient, no NaN,
the library built) and its numpy/torch code elsewhere; both give the same numbers bit for bit
(tests/test_fusion_kernel.py). The numpy prefix of the fans (fundamental matrices, each pixel's epipolar line,
the epipoles, the line angles ``arctan2``, and the bin lines' ``cos``/``sin`` and one matrix-vector product per
fan) stays numpy's, so that no transcendental function or BLAS rounding has to be reproduced; the library does
what follows, with numpy's floating-point operations in numpy's order (its flags forbid FMA contraction):

* ``ef_bins``: per fan, the median of the line angles, their wrap around it and each pixel's bin
  (:func:`~.fusion.line_fans`);
* ``ef_fuse``: the heatmaps as a joint-last table, every bin line clipped, sampled and maxed over its samples
  (a pixel that repeats the sample before is read once; a max does not depend on that), and each pixel's line
  maximum written into the output (``ms per group`` in ``benchmarks/fusion.py``).

The library is built and cached exactly as the compiled warp (:mod:`.kernel`: the same cache folder
``$DWBENCH_KERNEL_CACHE`` / ``$XDG_CACHE_HOME/dwbench/kernels`` / ``~/.cache/dwbench/kernels``, a key hashing
the source, the compiler and its ``--version``, ``FLAGS`` and the CPU, the SHA-256 checked before loading, one
builder at a time under the folder's lock), as ``epipolar_fan-<key>.so``. ``DWBENCH_KERNEL=off`` disables it
too; where it cannot be built or loaded, one warning line per process says why and the numpy/torch path runs.
Nothing here raises for that: :func:`usable` is then false.
"""

from __future__ import annotations

import ctypes
import functools
import os
from pathlib import Path

import numpy as np
import torch

SOURCE = Path(__file__).with_name("epipolar_fan.c")
#: bit-exact IEEE arithmetic: no FMA contraction, no reassociation (no -ffast-math)
FLAGS = ("-O3", "-march=native", "-ffp-contract=off", "-fno-math-errno", "-fno-trapping-math", "-fPIC", "-shared",
         "-pthread")

_I64, _F64, _F32 = (ctypes.POINTER(t) for t in (ctypes.c_int64, ctypes.c_double, ctypes.c_float))


def _open(lib_path: Path) -> ctypes.CDLL:
    lib = ctypes.CDLL(str(lib_path))
    lib.ef_bins.argtypes = [ctypes.c_int, ctypes.c_int, _F64, _F64, _I64, _F64, _I64, ctypes.c_int]
    lib.ef_fuse.argtypes = ([ctypes.c_int] * 5 + [_F32, ctypes.c_int, _F64, _I64, ctypes.c_int, _I64, _I64, _I64,
                                                  _I64, ctypes.c_int, _I64, _I64, _F32, ctypes.c_int])
    lib.ef_bins.restype = lib.ef_fuse.restype = ctypes.c_int
    return lib


def _lib() -> ctypes.CDLL:
    """The loaded library; callers have checked :func:`usable` (a RuntimeError says why not otherwise)."""
    lib, why = _load()
    if lib is None:
        raise RuntimeError(f"compiled epipolar fusion unavailable: {why}")
    return lib


@functools.lru_cache(maxsize=None)
def _load() -> tuple[ctypes.CDLL | None, str]:
    """(library, "") or (None, why not); the first call of a process that cannot use the library, unless
    ``DWBENCH_KERNEL=off`` asked for that, warns in one line on stderr. Never raises."""
    from . import kernel  # the warp kernel's build and cache; imported here, so fusion alone loads no operators

    if os.environ.get("DWBENCH_KERNEL", "on").lower() in ("off", "0", "no", "false"):
        return None, "disabled by DWBENCH_KERNEL"
    cc = os.environ.get("CC", "cc")
    try:
        return _open(kernel._library(cc, SOURCE, FLAGS)), ""
    except Exception as e:  # the numpy/torch path computes the same maps; the warning says why
        why = kernel._why_not(e, cc, SOURCE)
    kernel._warn_once(f"compiled epipolar fusion unavailable ({why}); using the numpy/torch path (~10x slower "
                      f"fusion)")
    return None, why


def status() -> str:
    """``"c"`` when the compiled pass is in use, else ``"numpy (<why>)"``."""
    lib, why = _load()
    return "c" if lib is not None else f"numpy ({why})"


def usable(h: torch.Tensor) -> bool:
    """Whether the compiled pass can fuse ``h``: CPU float32 heatmaps that need no gradient, the library built."""
    return (h.device.type == "cpu" and h.dtype == torch.float32 and not (h.requires_grad and torch.is_grad_enabled())
            and _load()[0] is not None)


def _ptr(a, kind):
    return ctypes.cast(a.data_ptr() if isinstance(a, torch.Tensor) else a.ctypes.data, kind)


def bin_angles(psi: np.ndarray, dpsi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The bins of P fans, as :func:`~.fusion._bin_angles` computes them, or None where the angles are not all
    finite or a fan would have 2^31 bins (the numpy code then decides what they give).

    Args:
        psi: (P, N) float64 line normal angles (rad) of the N pixels of each fan; dpsi: (P,) bin width (rad).

    Returns:
        low (P,) float64, the first bin's angle; k (P, N) int64, each pixel's bin; counts (P,) int64.
    """
    P, N = psi.shape
    if not np.isfinite(psi).all():
        return None
    a = np.array(psi, dtype=np.float64, order="C")                 # the library overwrites it
    dpsi = np.ascontiguousarray(dpsi, dtype=np.float64)
    k = np.empty((P, N), dtype=np.int64)
    low, counts = np.empty(P), np.empty(P, dtype=np.int64)
    rc = _lib().ef_bins(P, N, _ptr(a, _F64), _ptr(dpsi, _F64), _ptr(k, _I64), _ptr(low, _F64),
                            _ptr(counts, _I64), torch.get_num_threads())
    if rc == -2:  # a fan of 2^31 bins or more: numpy's code says what that gives
        return None
    if rc != 0:
        raise MemoryError(f"the compiled epipolar fusion could not allocate its buffers ({P} fans of {N} lines)")
    return low, k, counts


def fuse_lines(E: torch.Tensor, h: torch.Tensor, lines: np.ndarray, line_view: np.ndarray, first: np.ndarray,
               counts: np.ndarray, pixel_bin: np.ndarray, slots: np.ndarray, n_samples: int,
               diagonal: tuple[np.ndarray, np.ndarray] | None = None) -> bool:
    """Write every fan's line maxima into ``E``, as :func:`~.fusion._line_maxima` and the lookup of
    :func:`~.fusion.epipolar_max` do, and the diagonal's heatmaps; False (nothing written) where ``h`` holds a
    NaN.

    Args:
        E: (K, J, H*W) float32 contiguous output; fan f fills ``E[slots[f]]``.
        h: (M, J, H, W) float32 heatmaps of the views the lines are in.
        lines: (L, 3) bin lines in heatmap px; line_view: (L,) the view in ``h`` of each line.
        first, counts: (F,) the lines of fan f are ``lines[first[f]:first[f] + counts[f]]``;
        pixel_bin: (F, H*W) the bin of each pixel within its fan; slots: (F,) its row of ``E``.
        n_samples: S samples per line.
        diagonal: (views, rows): ``E[rows[d]] = h[views[d]]``, copied (the diagonal ``E[v, v] = h[v]``).
    """
    M, J, H, W = h.shape
    h = h.contiguous()
    lines = np.ascontiguousarray(lines, dtype=np.float64)
    diag_view, diag_slot = diagonal if diagonal is not None else (np.zeros(0), np.zeros(0))
    line_view, first, counts, pixel_bin, slots, diag_view, diag_slot = (
        np.ascontiguousarray(a, dtype=np.int64)
        for a in (line_view, first, counts, pixel_bin, slots, diag_view, diag_slot))
    if not (E.is_contiguous() and E.dtype == torch.float32 and E.shape[1:] == (J, H * W)
            and pixel_bin.shape == (len(first), H * W) and len(line_view) == len(lines)
            and len(counts) == len(slots) == len(first) and len(diag_view) == len(diag_slot)
            and all(((a >= 0) & (a < E.shape[0])).all() for a in (slots, diag_slot))):
        raise ValueError("fuse_lines: inconsistent shapes")
    rc = _lib().ef_fuse(M, J, H, W, int(n_samples), _ptr(h, _F32), len(lines), _ptr(lines, _F64),
                            _ptr(line_view, _I64), len(first), _ptr(first, _I64), _ptr(counts, _I64),
                            _ptr(pixel_bin, _I64), _ptr(slots, _I64), len(diag_view), _ptr(diag_view, _I64),
                            _ptr(diag_slot, _I64), _ptr(E, _F32), torch.get_num_threads())
    if rc == 1:
        return False
    if rc == -1:
        raise MemoryError(f"the compiled epipolar fusion could not allocate its buffers ({M}x{J}x{H}x{W} maps, "
                          f"{len(lines)} lines)")
    if rc != 0:
        raise RuntimeError(f"the compiled epipolar fusion rejected its arguments (code {rc})")
    return True
