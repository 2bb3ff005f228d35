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
``$DWBENCH_KERNEL_CACHE`` (else ``$XDG_CACHE_HOME/dwbench/kernels``, else ``~/.cache/dwbench/kernels``; with no
home folder, or a folder that cannot be written, a private temporary folder for the process, with a warning),
named by a hash of the source, the compiler (its name and the first line of its ``--version``), the flags and the
CPU: an upgraded or switched compiler builds its own library. The same build and cache (:func:`_library`, given
another source and flags) serve the compiled epipolar fusion (``fusion_kernel.py``: ``epipolar_fan-<key>.so``).
A cached library is loaded only after its SHA-256 matches the one written beside it (``.so.sha256``) once the
library was on the disk: a truncated, empty or altered file (an interrupted copy, a full disk, a cache shared over
NFS) is rebuilt, never handed to ``dlopen`` (where a truncated library is a SIGBUS). Builds hold an exclusive
``flock`` on ``.lock`` in the cache folder, so processes starting together build once; the compiler's messages
are kept in ``deform_warp-<key>.log`` and the first of them are quoted when a build fails.
``DWBENCH_KERNEL=off`` disables the kernel (the PyTorch code runs); :func:`status` says which is in use and why,
and where it cannot be used without being disabled, one warning line per process says so on stderr. Nothing in
here raises at the first forward: whatever stops the build or the load becomes that warning and the PyTorch path.

The kernel is the operator ``torch.ops.dwbench.deform_warp`` (CPU), its backward ``dwbench::deform_warp_backward``
(``torch.library.custom_op``, with ``register_autograd`` and fake kernels): ``torch.compile`` and meta tensors
trace :func:`deform_warp` through it, and ``torch.library.opcheck`` checks the registration.
The operators are registered on import whether or not the library can be built; they run only where
:func:`usable` holds.
"""

from __future__ import annotations

import atexit
import ctypes
import functools
import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from contextlib import contextmanager
from pathlib import Path

import torch
import torch.nn.functional as F

from ...outputs import fsync_path

#: zero border of the sampled map (``PAD`` in deform_warp.c)
PAD = 3
SOURCE = Path(__file__).with_name("deform_warp.c")
FLAGS = ("-O3", "-march=native", "-fno-trapping-math", "-fno-math-errno", "-fPIC", "-shared", "-pthread")

_I32, _F32 = ctypes.POINTER(ctypes.c_int32), ctypes.POINTER(ctypes.c_float)
_COMMON: list[type] = [ctypes.c_int] * 7 + [_F32, _F32, _I32, _I32, _I32, _F32, _F32, _I32, _I32, _F32, _F32]  # _args


def _cpu_fingerprint() -> str:
    """What ``-march=native`` depends on: the CPU's feature flags where Linux lists them."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(("flags", "Features")):
                return line
    except OSError:
        pass
    return platform.machine() + platform.processor()


def _compiler_id(cc: str) -> str:
    """The first line of ``cc --version`` (e.g. ``cc (Debian 12.2.0-14) 12.2.0``), the compiler behind the name;
    ``""`` where it does not answer (then the build itself says why)."""
    try:
        proc = subprocess.run([cc, "--version"], capture_output=True, text=True, errors="replace", timeout=30)
    except (OSError, subprocess.SubprocessError):
        return ""
    lines = proc.stdout.strip().splitlines()
    return lines[0].strip() if proc.returncode == 0 and lines else ""


def _cache_key(source: bytes, cc: str, compiler_id: str, flags: tuple[str, ...] | None = None) -> str:
    """16 hex digits naming the library built from ``source`` by ``cc`` (answering ``compiler_id``) with
    ``flags`` (default ``FLAGS``) for this CPU."""
    what = "\0".join((cc, compiler_id, *(FLAGS if flags is None else flags), _cpu_fingerprint())).encode()
    return hashlib.sha256(source + b"\0" + what).hexdigest()[:16]


def _cache_dir() -> Path:
    """Where built libraries are kept (module doc); a private temporary folder, with a warning, where there is
    no home folder to keep them in (:func:`_library` also moves to one where this folder cannot be written)."""
    if os.environ.get("DWBENCH_KERNEL_CACHE"):
        return Path(os.environ["DWBENCH_KERNEL_CACHE"])
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    if os.path.isabs(xdg):  # the XDG spec: a relative value is to be ignored
        return Path(xdg) / "dwbench" / "kernels"
    try:
        return Path.home() / ".cache" / "dwbench" / "kernels"
    except (RuntimeError, KeyError, OSError):  # no HOME and no passwd entry (a bare container, an OpenShift uid)
        return _private_dir("no home folder to cache the compiled warp in")


def _writable(folder: Path) -> bool:
    """Whether libraries can be built in ``folder``, which is created where missing."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return os.access(folder, os.W_OK | os.X_OK)


@functools.lru_cache(maxsize=1)
def _temporary_dir() -> Path:
    d = Path(tempfile.mkdtemp(prefix="dwbench-kernels-"))  # mode 0700: no one else can place a library here
    atexit.register(shutil.rmtree, d, ignore_errors=True)
    return d


def _private_dir(why: str) -> Path:
    """The process's temporary build folder (removed at exit), warning once per ``why`` that it is used."""
    _warn_once(f"{why}; building it in a temporary folder (set DWBENCH_KERNEL_CACHE to keep it)")
    return _temporary_dir()


@functools.lru_cache(maxsize=None)
def _warn_once(message: str) -> None:
    """``message`` as one ``dwbench: warning:`` line on stderr, the first time only in this process."""
    print(f"dwbench: warning: {message}", file=sys.stderr)


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _verified(lib_path: Path) -> bool:
    """Whether ``lib_path`` is a whole library as built: non-empty, with the SHA-256 its sidecar records."""
    try:
        want = lib_path.with_name(lib_path.name + ".sha256").read_text().strip()
        return lib_path.stat().st_size > 0 and len(want) == 64 and _sha256(lib_path) == want
    except (OSError, UnicodeDecodeError):
        return False


@contextmanager
def _build_lock(folder: Path):
    """Exclusive ``flock`` on ``folder/.lock`` while held: one builder at a time (none on a platform without
    ``fcntl``, where the atomic renames still keep a reader from a partial library)."""
    try:
        import fcntl
    except ImportError:
        yield
        return
    fd = os.open(folder / ".lock", os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing releases the lock


#: how many of a failing compiler's message lines the warning quotes (all of them are in the log)
QUOTED_LINES = 3


def _build(cc: str, lib_path: Path, log: Path, compiler_id: str = "", source: Path | None = None,
           flags: tuple[str, ...] | None = None) -> None:
    """Compile ``source`` (default ``SOURCE``) with ``flags`` (default ``FLAGS``) into ``lib_path`` and record its
    SHA-256 beside it, each renamed into place after it is on the disk (library first, so a sidecar never vouches
    for a library that is not whole). Raises ``RuntimeError`` (the compiler, its first ``QUOTED_LINES`` stderr
    lines from the first error on) when the compiler fails; all its messages are in ``log``."""
    source, flags = SOURCE if source is None else source, FLAGS if flags is None else flags
    with tempfile.TemporaryDirectory(dir=lib_path.parent) as tmp:
        out = Path(tmp) / lib_path.name
        proc = subprocess.run([cc, *flags, str(source), "-o", str(out), "-lm"], capture_output=True, text=True,
                              errors="replace", timeout=120)
        kept = False
        try:  # the compiler's warnings and errors, for whoever asks why the kernel is not used
            if (proc.stdout + proc.stderr).strip():
                log.write_text(proc.stdout + proc.stderr)
                kept = True
            else:
                log.unlink(missing_ok=True)
        except OSError:
            pass
        if proc.returncode != 0 or not out.is_file() or out.stat().st_size == 0:
            lines = [ln.strip() for ln in proc.stderr.splitlines() if ln.strip()]
            start = next((i for i, ln in enumerate(lines) if "error" in ln.lower()), 0)
            quoted = " | ".join(lines[start:start + QUOTED_LINES]) or f"exit status {proc.returncode}"
            who = f"{cc} ({compiler_id})" if compiler_id else cc
            raise RuntimeError(f"{who} failed: {quoted[:400]}" + (f" (all of it in {log})" if kept else ""))
        fsync_path(out)
        side = Path(tmp) / (lib_path.name + ".sha256")
        side.write_text(_sha256(out) + "\n")
        fsync_path(side)
        os.replace(out, lib_path)
        os.replace(side, lib_path.with_name(lib_path.name + ".sha256"))
    fsync_path(lib_path.parent)


def _library(cc: str, source: Path | None = None, flags: tuple[str, ...] | None = None) -> Path:
    """The verified library built from ``source`` (default ``SOURCE``) by ``cc`` with ``flags`` (default
    ``FLAGS``) in the cache, built (or rebuilt, when it fails verification) first; named after the source
    (``deform_warp-<key>.so``). Shared with the compiled epipolar fusion (``fusion_kernel.py``)."""
    source, flags = SOURCE if source is None else source, FLAGS if flags is None else flags
    compiler_id = _compiler_id(cc)
    key = _cache_key(source.read_bytes(), cc, compiler_id, flags)
    folder = _cache_dir()
    lib_path = folder / f"{source.stem}-{key}.so"
    if _verified(lib_path):  # a read-only cache that holds the library is fine
        return lib_path
    if not _writable(folder):  # HOME=/ under a random uid, a read-only mount
        folder = _private_dir(f"cannot write the compiled warp's cache folder {folder}")
        lib_path = folder / lib_path.name
    with _build_lock(folder):
        if not _verified(lib_path):  # another process may have built it while this one waited
            _build(cc, lib_path, folder / f"{source.stem}-{key}.log", compiler_id, source, flags)
    if not _verified(lib_path):
        raise RuntimeError(f"the library built in {folder} does not match its checksum (is the cache folder "
                           f"shared and being written?)")
    return lib_path


def _open(lib_path: Path) -> ctypes.CDLL:
    lib = ctypes.CDLL(str(lib_path))
    lib.dw_forward.argtypes = _COMMON + [_F32, _F32, ctypes.c_int]
    lib.dw_backward.argtypes = _COMMON + [_I32, _I32, _I32, ctypes.c_int, _F32, _F32, _F32, ctypes.c_int]
    lib.dw_forward.restype = lib.dw_backward.restype = ctypes.c_int
    return lib


@functools.lru_cache(maxsize=None)
def _load() -> tuple[ctypes.CDLL | None, str]:
    """(library, "") or (None, why not); the first call of a process that cannot use the kernel, unless
    ``DWBENCH_KERNEL=off`` asked for that, warns in one line on stderr. Never raises: a failure here would
    otherwise surface at the first forward of a training, as a traceback."""
    if os.environ.get("DWBENCH_KERNEL", "on").lower() in ("off", "0", "no", "false"):
        return None, "disabled by DWBENCH_KERNEL"
    cc = os.environ.get("CC", "cc")
    try:
        return _open(_library(cc)), ""
    except Exception as e:  # the PyTorch path computes the same warp; the warning says why
        why = _why_not(e, cc, SOURCE)
    _warn_once(f"compiled warp unavailable ({why}); using the PyTorch path (4-5x slower training)")
    return None, why


def _why_not(e: Exception, cc: str, source: Path) -> str:
    """One line saying why building or loading ``source`` with ``cc`` failed with ``e``."""
    if isinstance(e, FileNotFoundError) and e.filename == cc:
        return f"could not build {source.name}: no C compiler {cc!r}"
    detail = (str(e).splitlines() or [""])[0][:500]
    if not isinstance(e, (OSError, RuntimeError, subprocess.SubprocessError)):
        detail = f"{type(e).__name__}: {detail}"
    # a failed build names the compiler itself
    return f"could not build or load {source.name}" + ("" if detail.startswith(cc) else f" with {cc!r}") + \
        f": {detail}"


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


# The kernel as two operators of the ``dwbench`` library, so that the dispatcher, ``torch.compile`` and meta
# tensors see it as what it is: a CPU kernel with an output of known shape (the fake kernels) and a backward
# (itself an operator: it reads the output gradient's nonzero pixels, which no tracer can see through). Their
# arguments are those of deform_warp.c's entry points; :func:`deform_warp` pads the map and folds the branch
# mean into the weights around them with ordinary (traceable) torch operations.

# the schemas spelled out: they do not depend on how a torch version reads the (postponed) annotations
@torch.library.custom_op("dwbench::deform_warp", mutates_args=(), device_types="cpu",
                         schema="(Tensor img, Tensor offsets, Tensor wm, int[] dilations, Tensor[] tables) -> Tensor")
def _deform_warp_op(img: torch.Tensor, offsets: torch.Tensor, wm: torch.Tensor, dilations: list[int],
                    tables: list[torch.Tensor]) -> torch.Tensor:
    """(B, J, H, W) warped map of the zero-bordered ``img`` (B, J, H + 2 PAD, W + 2 PAD) by ``offsets``
    (D, B, J, 9, 2, h, w) px, mixed over the tap channels by ``wm`` (J, D * J * 9) (:func:`deform_warp`)."""
    lib = _kernel()
    D, B, J, _, _, h, w = offsets.shape
    H, W = img.shape[-2] - 2 * PAD, img.shape[-1] - 2 * PAD
    img, offsets, wm = img.contiguous(), offsets.contiguous(), wm.contiguous()
    tables = [t.contiguous() for t in tables]
    dil = torch.tensor(dilations, dtype=torch.int32)
    out = torch.empty(B, J, H, W, dtype=img.dtype)
    if lib.dw_forward(B, J, H, W, h, w, D, *_args(img, offsets, dil, tables), _ptr(wm, _F32),
                      _ptr(out, _F32), torch.get_num_threads()) != 0:
        raise MemoryError(f"the compiled warp could not allocate its per-thread buffers ({B}x{J}x{H}x{W} maps)")
    return out


@_deform_warp_op.register_fake
def _(img, offsets, wm, dilations, tables):
    B, J = offsets.shape[1:3]
    return img.new_empty(B, J, img.shape[-2] - 2 * PAD, img.shape[-1] - 2 * PAD)


@torch.library.custom_op("dwbench::deform_warp_backward", mutates_args=(), device_types="cpu",
                         schema="(Tensor gout, Tensor img, Tensor offsets, Tensor wm, int[] dilations, "
                                "Tensor[] tables) -> (Tensor, Tensor)")
def _deform_warp_backward_op(gout: torch.Tensor, img: torch.Tensor, offsets: torch.Tensor, wm: torch.Tensor,
                             dilations: list[int], tables: list[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
    """The gradients (D, B, J, 9, 2, h, w) of the offsets and (J, D * J * 9) of ``wm`` of ``dwbench::deform_warp``
    for the output gradient ``gout`` (B, J, H, W); the other arguments are the forward's."""
    lib = _kernel()
    D, B, J, _, _, h, w = offsets.shape
    H, W = img.shape[-2] - 2 * PAD, img.shape[-1] - 2 * PAD
    # detached: a ``wm`` that needs a gradient would send the matmul below down another path (a fold with
    # copies: slower, and not the same rounding by contract)
    img, offsets, wm = img.contiguous(), offsets.contiguous(), wm.detach().contiguous()
    tables = [t.contiguous() for t in tables]
    dil = torch.tensor(dilations, dtype=torch.int32)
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
    if lib.dw_backward(B, J, H, W, h, w, D, *_args(img, offsets, dil, tables), _ptr(ay, _I32),
                       _ptr(ax, _I32), _ptr(cnt, _I32), A, _ptr(G, _F32), _ptr(S, _F32), _ptr(g_off, _F32),
                       torch.get_num_threads()) != 0:
        raise MemoryError(f"the compiled warp's backward pass could not allocate its per-thread buffers "
                          f"({A} active pixels)")
    return g_off, torch.matmul(g_act, S.transpose(1, 2)).sum(0)                 # (J, T)


@_deform_warp_backward_op.register_fake
def _(gout, img, offsets, wm, dilations, tables):
    return offsets.new_empty(offsets.shape), wm.new_empty(wm.shape)


def _setup_context(ctx, inputs, output):
    img, offsets, wm, dilations, tables = inputs
    ctx.dilations = dilations
    ctx.save_for_backward(img, offsets, wm, *tables)


def _backward(ctx, gout):
    img, offsets, wm, *tables = ctx.saved_tensors
    g_off, g_wm = _deform_warp_backward_op(gout, img, offsets, wm, ctx.dilations, tables)
    return None, g_off, g_wm, None, [None] * len(tables)


_deform_warp_op.register_autograd(_backward, setup_context=_setup_context)


def _kernel() -> ctypes.CDLL:
    """The loaded library; the operators run only where :func:`usable` holds (else the PyTorch path)."""
    lib = _load()[0]
    if lib is None:
        raise RuntimeError(f"the compiled warp is not available here ({_load()[1]}): use the PyTorch path")
    return lib


def _args(img, offsets, dil, tables):
    """The arguments both entry points of deform_warp.c begin with, after the sizes (``_COMMON``)."""
    r0, r1, ra0, ra1, c0, c1, cb0, cb1 = tables
    return (_ptr(img, _F32), _ptr(offsets, _F32), _ptr(dil, _I32), _ptr(r0, _I32),
            _ptr(r1, _I32), _ptr(ra0, _F32), _ptr(ra1, _F32), _ptr(c0, _I32), _ptr(c1, _I32), _ptr(cb0, _F32),
            _ptr(cb1, _F32))


def deform_warp(img: torch.Tensor, offsets: torch.Tensor, weight: torch.Tensor, dilations: tuple[int, ...],
                tables: tuple[torch.Tensor, ...]) -> torch.Tensor:
    """The Warper's warp with the compiled kernel, ``dwbench::deform_warp`` (:func:`usable` must hold for
    ``img``); differentiable in ``offsets`` and ``weight``, traceable by ``torch.compile``.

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
    D, _, J = offsets.shape[:3]
    padded = F.pad(img, (PAD,) * 4).contiguous()                               # zero border (deform_warp.c)
    # the joint mixing (J_out, T) over the tap channels t = (d * J + ji) * 9 + k, the branch mean folded in
    wm = (weight / D).permute(1, 0, 2, 3, 4).reshape(J, D * J * 9).contiguous()
    return _deform_warp_op(padded, offsets, wm, [int(d) for d in dilations], list(tables))
