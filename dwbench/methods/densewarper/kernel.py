"""The fused CPU kernel of the Warper's deformable warp (``deform_warp.c``), built on first use.

:class:`~.warper.Warper` warps with this kernel where it can (CPU, float32, the warped map needs no gradient)
and with its PyTorch code elsewhere (GPU, or no C compiler): both compute the same warp to float rounding
(tests/test_deform_kernel.py). What the kernel saves on 2 cores (``benchmarks/train_step.py``):

* forward: the offsets are upsampled, the taps sampled and the joints mixed in one pass per output row, so
  the full-size sampling grid (20 MB per branch at batch 4) and the (9J, H*W) samples are never written;
* backward: only the pixels where the output gradient is nonzero are visited. The training loss reads each
  warped heatmap through its soft-argmax window (~80 px of 4096 at 64x64), so most of the map has an exact
  zero gradient; skipping it changes no sum but their order.

The library is compiled with the system C compiler (``$CC``, default ``cc``) into
``$DWBENCH_KERNEL_CACHE`` (default ``~/.cache/dwbench/kernels``), named by a hash of the source, the flags and
the CPU, written atomically. ``DWBENCH_KERNEL=off`` disables it (the PyTorch code runs); :func:`status` says
which is in use and why.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import platform
import subprocess
import tempfile
from pathlib import Path

import torch
import torch.nn.functional as F

#: zero border of the sampled map (``PAD`` in deform_warp.c)
PAD = 3
SOURCE = Path(__file__).with_name("deform_warp.c")
FLAGS = ("-O3", "-march=native", "-fno-trapping-math", "-fno-math-errno", "-fPIC", "-shared", "-pthread")

_I32, _F32 = ctypes.POINTER(ctypes.c_int32), ctypes.POINTER(ctypes.c_float)
_COMMON = [ctypes.c_int] * 7 + [_F32, _F32, _I32, _I32, _I32, _F32, _F32, _I32, _I32, _F32, _F32]  # _args


def _cpu_fingerprint() -> str:
    """What ``-march=native`` depends on: the CPU's feature flags where Linux lists them."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(("flags", "Features")):
                return line
    except OSError:
        pass
    return platform.machine() + platform.processor()


def _cache_dir() -> Path:
    return Path(os.environ.get("DWBENCH_KERNEL_CACHE") or Path.home() / ".cache" / "dwbench" / "kernels")


@functools.lru_cache(maxsize=None)
def _load() -> tuple[ctypes.CDLL | None, str]:
    """(library, "") or (None, why not)."""
    if os.environ.get("DWBENCH_KERNEL", "on").lower() in ("off", "0", "no", "false"):
        return None, "disabled by DWBENCH_KERNEL"
    cc = os.environ.get("CC", "cc")
    src = SOURCE.read_bytes()
    key = hashlib.sha256(src + " ".join((cc,) + FLAGS).encode() + _cpu_fingerprint().encode()).hexdigest()[:16]
    lib_path = _cache_dir() / f"deform_warp-{key}.so"
    try:
        if not lib_path.exists():
            lib_path.parent.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory(dir=lib_path.parent) as tmp:
                out = Path(tmp) / lib_path.name
                subprocess.run([cc, *FLAGS, str(SOURCE), "-o", str(out), "-lm"], check=True,
                               capture_output=True, timeout=120)
                os.replace(out, lib_path)  # atomic: concurrent builders leave one complete file
        lib = ctypes.CDLL(str(lib_path))
    except (OSError, subprocess.SubprocessError) as e:
        return None, f"could not build or load {SOURCE.name} with {cc!r}: {str(e).splitlines()[0][:200]}"
    lib.dw_forward.argtypes = _COMMON + [_F32, _F32, ctypes.c_int]
    lib.dw_backward.argtypes = _COMMON + [_I32, _I32, _I32, ctypes.c_int, _F32, _F32, _F32, ctypes.c_int]
    lib.dw_forward.restype = lib.dw_backward.restype = ctypes.c_int
    return lib, ""


def status() -> str:
    """``"c"`` when the compiled kernel is in use, else ``"torch (<why>)"``."""
    lib, why = _load()
    return "c" if lib is not None else f"torch ({why})"


def usable(x: torch.Tensor) -> bool:
    """Whether the kernel can warp ``x``: a CPU float32 map that needs no gradient, and the library built."""
    return (x.device.type == "cpu" and x.dtype == torch.float32 and not x.requires_grad
            and _load()[0] is not None)


def _ptr(t: torch.Tensor, kind):
    return ctypes.cast(t.data_ptr(), kind)


def upsample_tables(h: int, w: int, H: int, W: int) -> tuple[torch.Tensor, ...]:
    """Bilinear upsampling (h, w) -> (H, W) of ``F.interpolate`` (``align_corners=False``) as its two nonzero
    weights per output row and column: ``(r0, r1, ra0, ra1, c0, c1, cb0, cb1)``, int32 indices and float32
    weights of shape (H,) and (W,); the identity where the sizes agree."""
    from .warper import _linear_weights

    def pairs(n_in: int, n_out: int):
        m = _linear_weights(n_in, n_out, "cpu", torch.float32)                        # (n_out, n_in)
        nz = m > 0
        cols = torch.arange(n_in).expand_as(m)
        i0 = torch.where(nz, cols, n_in).min(1).values
        i1 = torch.where(nz, cols, -1).max(1).values
        rows = torch.arange(n_out)
        w0 = m[rows, i0]
        w1 = torch.where(i1 != i0, m[rows, i1], torch.zeros(()))
        return i0.to(torch.int32), i1.to(torch.int32), w0.contiguous(), w1.contiguous()

    return (*pairs(h, H), *pairs(w, W))


class _DeformWarp(torch.autograd.Function):
    """out (B, J, H, W) = the Warper's warp of ``img`` by per-branch offsets (module doc); gradients for the
    offsets and the deformable weights, none for ``img``."""

    @staticmethod
    def forward(ctx, img, offsets, weight, dilations, tables):
        lib = _load()[0]
        D, B, J, _, _, h, w = offsets.shape
        H, W = img.shape[-2:]
        img = F.pad(img, (PAD,) * 4).contiguous()                                  # zero border (deform_warp.c)
        offsets = offsets.contiguous()
        # the joint mixing (J_out, T) over the tap channels t = (d * J + ji) * 9 + k, the branch mean folded in
        wm = (weight / D).permute(1, 0, 2, 3, 4).reshape(J, D * J * 9).contiguous()
        dil = torch.tensor(dilations, dtype=torch.int32)
        out = torch.empty(B, J, H, W, dtype=img.dtype)
        if lib.dw_forward(B, J, H, W, h, w, D, *_args(img, offsets, dil, tables), _ptr(wm, _F32),
                          _ptr(out, _F32), torch.get_num_threads()) != 0:
            raise MemoryError("deform_warp: out of memory")
        ctx.save_for_backward(img, offsets, wm, dil, *tables)
        return out

    @staticmethod
    def backward(ctx, gout):
        lib = _load()[0]
        img, offsets, wm, dil, *tables = ctx.saved_tensors
        D, B, J, _, _, h, w = offsets.shape
        H, W = img.shape[-2] - 2 * PAD, img.shape[-1] - 2 * PAD
        flat = gout.reshape(B, J, H * W)
        active = flat.ne(0).any(1)                                                  # (B, H*W)
        cnt = active.sum(1).to(torch.int32)
        A = max(int(cnt.max()), 1)
        # the active pixels first, row by row, and within a row every s-th column in turn (s = the upsampling
        # factor): consecutive pixels then scatter into different pooled cells, which keeps the kernel's
        # read-modify-writes from waiting on each other
        s_up = max(W // w, 1)
        c = -(-W // s_up)
        x = torch.arange(W).repeat(H)
        key = torch.arange(H).repeat_interleave(W) * (s_up * c) + (x % s_up) * c + x // s_up   # unique per pixel
        act = torch.argsort(torch.where(active, key, key + H * s_up * c), dim=1)[:, :A]
        g_act = flat.gather(2, act[:, None, :].expand(B, J, A))                     # (B, J, A); 0 past cnt[b]
        G = torch.matmul(wm.T, g_act).contiguous()                                 # (B, T, A) per tap channel
        S = torch.empty_like(G)
        ay, ax = (act // W).to(torch.int32).contiguous(), (act % W).to(torch.int32).contiguous()
        g_off = torch.empty_like(offsets)
        lib.dw_backward(B, J, H, W, h, w, D, *_args(img, offsets, dil, tables), _ptr(ay, _I32),
                        _ptr(ax, _I32), _ptr(cnt, _I32), A, _ptr(G, _F32), _ptr(S, _F32), _ptr(g_off, _F32),
                        torch.get_num_threads())
        g_wm = torch.matmul(g_act, S.transpose(1, 2)).sum(0)                        # (J, T)
        g_weight = g_wm.view(J, D, J, 3, 3).permute(1, 0, 2, 3, 4) / D              # (D, J_out, J_in, 3, 3)
        return None, g_off, g_weight, None, None


def _args(img, offsets, dil, tables):
    """The arguments both entry points of deform_warp.c begin with, after the sizes (``_COMMON``)."""
    r0, r1, ra0, ra1, c0, c1, cb0, cb1 = tables
    return (_ptr(img, _F32), _ptr(offsets, _F32), _ptr(dil, _I32), _ptr(r0, _I32),
            _ptr(r1, _I32), _ptr(ra0, _F32), _ptr(ra1, _F32), _ptr(c0, _I32), _ptr(c1, _I32), _ptr(cb0, _F32),
            _ptr(cb1, _F32))


def deform_warp(img: torch.Tensor, offsets: torch.Tensor, weight: torch.Tensor, dilations: tuple[int, ...],
                tables: tuple[torch.Tensor, ...]) -> torch.Tensor:
    """The Warper's warp with the compiled kernel (:func:`usable` must hold for ``img``).

    Args:
        img: (B, J, H, W) the map the taps read (no gradient).
        offsets: (D, B, J, 9, 2, h, w) per branch, joint and tap the ``(dy, dx)`` offsets in heatmap px at the
            offset resolution (h, w) (the official channel order of the offset convs).
        weight: (D, J_out, J_in, 3, 3) deformable weights; the output is the mean over the D branches.
        dilations: (D,) tap dilation of each branch in heatmap px.
        tables: :func:`upsample_tables` of (h, w) -> (H, W).

    Returns:
        (B, J, H, W) warped map.
    """
    return _DeformWarp.apply(img, offsets, weight, tuple(int(d) for d in dilations), tables)
