"""The compiled warp's cache cannot hurt: a truncated, empty or altered library is rebuilt before anything loads
it, concurrent first uses build once, no home folder is no crash, and a kernel that cannot be used says so once.

Loading happens in child processes: a process keeps the first library it loaded from a path, so only a new
process shows what the next command would do with the damaged cache."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import torch

from dwbench.methods.densewarper import kernel

HAS_CC = shutil.which(os.environ.get("CC", "cc")) is not None
needs_kernel = pytest.mark.skipif(not HAS_CC, reason="no C compiler: the PyTorch code runs instead")

# what the next command does: report the kernel in use, then warp (forward and backward) with it
PROBE = textwrap.dedent("""
    import sys, torch
    torch.set_num_threads(1)
    from dwbench.methods.densewarper import kernel
    from dwbench.methods.densewarper.warper import Warper
    print(kernel.status())
    torch.manual_seed(0)
    w = Warper(3, 8, 2, offset_stride=4)
    x, phi = torch.rand(1, 3, 16, 16), torch.randn(1, 3, 16, 16)
    y = w(phi, x)
    y.square().sum().backward()
    assert torch.isfinite(y).all()
    print(kernel.status())
""")


def _probe(cache: Path, script: str = PROBE, **env) -> subprocess.CompletedProcess:
    e = {**os.environ, "DWBENCH_KERNEL_CACHE": str(cache), **env}
    e.pop("DWBENCH_KERNEL", None)
    return subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=e, timeout=300)


def _lib(cache: Path) -> Path:
    (lib,) = cache.glob("deform_warp-*.so")
    return lib


def _sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


@needs_kernel
def test_damaged_cached_library_is_rebuilt_and_loaded(tmp_path):
    cache = tmp_path / "cache"
    first = _probe(cache)
    assert first.returncode == 0 and first.stdout.split() == ["c", "c"], first.stderr
    lib = _lib(cache)
    side = cache / (lib.name + ".sha256")
    good = lib.read_bytes()
    assert side.read_text().strip() == _sha(lib)
    damages = {"truncated": lambda: lib.write_bytes(good[: len(good) // 2]),  # an interrupted copy, a full disk
               "empty": lambda: lib.write_bytes(b""),
               "altered": lambda: lib.write_bytes(good[:-64] + bytes(64)),
               "without its checksum": side.unlink}
    for what, damage in damages.items():
        damage()
        again = _probe(cache)
        assert again.returncode == 0, (what, again.returncode, again.stderr)
        assert again.stdout.split() == ["c", "c"] and again.stderr == "", (what, again.stdout, again.stderr)
        assert lib.read_bytes() == good and side.read_text().strip() == _sha(lib), what


@needs_kernel
def test_concurrent_first_uses_build_once(tmp_path):
    counter, cc = tmp_path / "builds", tmp_path / "counting-cc"
    real = shutil.which(os.environ.get("CC", "cc"))
    # counts the compilations, not the `--version` each process asks for its cache key
    cc.write_text(f'#!/bin/sh\n[ "$1" = --version ] || echo build >> {counter}\nexec {real} "$@"\n')
    cc.chmod(0o755)
    cache = tmp_path / "cache"
    script = "from dwbench.methods.densewarper import kernel; print(kernel.status())"
    env = {**os.environ, "DWBENCH_KERNEL_CACHE": str(cache), "CC": str(cc)}
    procs = [subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True, env=env) for _ in range(3)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert [o.strip() for o, _ in outs] == ["c"] * 3, outs
    assert counter.read_text().splitlines() == ["build"]


@needs_kernel
def test_no_home_folder_is_no_crash(tmp_path):
    script = textwrap.dedent("""
        import pathlib
        def no_home(cls):
            raise RuntimeError("Could not determine home directory.")
        pathlib.Path.home = classmethod(no_home)
        from dwbench.methods.densewarper import kernel
        print(kernel.status()); print(kernel._cache_dir())
    """)
    env = {k: v for k, v in os.environ.items() if k not in ("HOME", "XDG_CACHE_HOME", "DWBENCH_KERNEL_CACHE",
                                                            "DWBENCH_KERNEL")}
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    status, folder = r.stdout.split()
    assert status == "c"
    warnings = r.stderr.strip().splitlines()
    assert len(warnings) == 1 and warnings[0].startswith("dwbench: warning: no home folder"), r.stderr
    assert not Path(folder).exists()  # a temporary folder, removed when the process ends


def test_cache_folder_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.delenv("DWBENCH_KERNEL_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert kernel._cache_dir() == tmp_path / "xdg" / "dwbench" / "kernels"
    monkeypatch.setenv("DWBENCH_KERNEL_CACHE", str(tmp_path / "mine"))
    assert kernel._cache_dir() == tmp_path / "mine"
    monkeypatch.delenv("DWBENCH_KERNEL_CACHE")
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert kernel._cache_dir() == tmp_path / "home" / ".cache" / "dwbench" / "kernels"


@pytest.fixture
def fresh_kernel():
    kernel._load.cache_clear()
    kernel._warn_once.cache_clear()
    yield
    kernel._load.cache_clear()
    kernel._warn_once.cache_clear()


def test_unusable_kernel_warns_once_per_process(monkeypatch, tmp_path, capsys, fresh_kernel):
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    monkeypatch.setenv("DWBENCH_KERNEL_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv("DWBENCH_KERNEL", raising=False)
    x = torch.zeros(1, 1, 4, 4)
    assert not kernel.usable(x) and not kernel.usable(x)
    assert kernel.status().startswith("torch (could not build")
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("dwbench: warning: compiled warp unavailable (") and \
        err[0].endswith("; using the PyTorch path (4-5x slower training)"), err
    assert "no-such-cc" in err[0]


def test_compiler_errors_are_kept(monkeypatch, tmp_path, capsys, fresh_kernel):
    cc = tmp_path / "failing-cc"
    cc.write_text("#!/bin/sh\necho 'deform_warp.c:1:1: error: this compiler refuses' >&2\nexit 1\n")
    cc.chmod(0o755)
    monkeypatch.setenv("CC", str(cc))
    monkeypatch.setenv("DWBENCH_KERNEL_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv("DWBENCH_KERNEL", raising=False)
    assert "this compiler refuses" in kernel.status()
    (log,) = (tmp_path / "cache").glob("deform_warp-*.log")
    assert "this compiler refuses" in log.read_text()
    assert not list((tmp_path / "cache").glob("*.so"))
    assert "this compiler refuses" in capsys.readouterr().err


def test_switched_off_kernel_does_not_warn(monkeypatch, capsys, fresh_kernel):
    monkeypatch.setenv("DWBENCH_KERNEL", "off")
    assert not kernel.usable(torch.zeros(1, 1, 4, 4))
    assert capsys.readouterr().err == ""


@needs_kernel
def test_kernel_allocation_failure_is_an_error_not_a_crash(tmp_path):
    """Per-thread buffers too large for any machine: the kernel returns its failure instead of writing through a
    null pointer, and the warp raises MemoryError (the CLI's one line)."""
    script = textwrap.dedent("""
        import ctypes, resource, torch
        from dwbench.methods.densewarper import kernel
        lib = kernel._load()[0]
        vm = next(int(ln.split()[1]) * 1024 for ln in open("/proc/self/status") if ln.startswith("VmSize"))
        resource.setrlimit(resource.RLIMIT_AS, (vm + 2**30, resource.getrlimit(resource.RLIMIT_AS)[1]))
        J, A = 1000, 2**30   # forward: (9 J, 2^31) floats of samples per thread; backward: 2 x 2^30 floats
        f = torch.zeros(9 * J * J)
        i = torch.zeros(16, dtype=torch.int32)
        F, I = (lambda t: ctypes.cast(t.data_ptr(), kernel._F32)), (lambda t: ctypes.cast(t.data_ptr(), kernel._I32))
        rc = lib.dw_forward(1, J, 1, 2**31 - 1, 1, 1, 1, F(f), F(f), I(i), I(i), I(i), F(f), F(f), I(i), I(i),
                            F(f), F(f), F(f), F(f), 1)
        print(rc)
        rc = lib.dw_backward(1, 1, 1, 1, 1, 1, 1, F(f), F(f), I(i), I(i), I(i), F(f), F(f), I(i), I(i), F(f),
                             F(f), I(i), I(i), I(i), A, F(f), F(f), F(f), 1)
        print(rc)
    """)
    r = _probe(tmp_path / "cache", script)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["-1", "-1"]


def test_kernel_failure_raises_memory_error(monkeypatch):
    class Failing:
        def dw_forward(self, *args):
            return -1

    monkeypatch.setattr(kernel, "_load", lambda: (Failing(), ""))
    D, B, J, h, w, H, W = 1, 1, 2, 4, 4, 8, 8
    with pytest.raises(MemoryError, match="could not allocate"):
        kernel.deform_warp(torch.rand(B, J, H, W), torch.zeros(D, B, J, 9, 2, h, w), torch.zeros(D, J, J, 3, 3),
                           (1,), kernel.upsample_tables(h, w, H, W))


def _script(path: Path, body: str) -> Path:
    path.write_text("#!/bin/sh\n" + body)
    path.chmod(0o755)
    return path


@needs_kernel
def test_a_different_compiler_builds_a_different_library(monkeypatch, tmp_path):
    """Same name, same flags, another compiler behind them (an upgrade, a switched alternative): its own
    library, and the first compiler's library is still found for it."""
    version, counter = tmp_path / "version", tmp_path / "builds"
    real = shutil.which(os.environ.get("CC", "cc"))
    cc = _script(tmp_path / "cc", f'if [ "$1" = --version ]; then cat {version}; exit 0; fi\n'
                                  f'echo build >> {counter}\nexec {real} "$@"\n')
    monkeypatch.setenv("DWBENCH_KERNEL_CACHE", str(tmp_path / "cache"))
    version.write_text("cc (Fake) 12.2.0\nCopyright\n")
    old = kernel._library(str(cc))
    version.write_text("cc (Fake) 13.1.0\nCopyright\n")
    new = kernel._library(str(cc))
    assert new != old and old.is_file() and new.is_file()
    version.write_text("cc (Fake) 12.2.0\nCopyright\n")
    assert kernel._library(str(cc)) == old
    assert counter.read_text().splitlines() == ["build", "build"]


def test_compiler_identity_is_the_first_version_line(tmp_path):
    cc = _script(tmp_path / "cc", 'echo "fakecc version 7.1.0 (build 3)"\necho "Target: x86_64"\n')
    assert kernel._compiler_id(str(cc)) == "fakecc version 7.1.0 (build 3)"
    assert kernel._compiler_id(str(tmp_path / "no-such-cc")) == ""
    key = kernel._cache_key(b"source", "cc", "fakecc version 7.1.0 (build 3)")
    assert key != kernel._cache_key(b"source", "cc", "fakecc version 7.2.0 (build 1)")
    assert key != kernel._cache_key(b"source", "gcc", "fakecc version 7.1.0 (build 3)")


@needs_kernel
def test_unwritable_cache_folder_builds_in_a_temporary_one(tmp_path):
    """A cache folder that cannot be created (HOME=/ under a random uid, a read-only mount; here a path through a
    file, which no uid can create): the kernel is built in a temporary folder, with one warning naming why."""
    (tmp_path / "file").write_text("")
    cache = tmp_path / "file" / "cache"
    r = _probe(cache)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["c", "c"], r.stderr
    lines = r.stderr.strip().splitlines()
    assert lines == [f"dwbench: warning: cannot write the compiled warp's cache folder {cache}; building it in a "
                     f"temporary folder (set DWBENCH_KERNEL_CACHE to keep it)"], r.stderr


def test_relative_xdg_cache_home_is_ignored(monkeypatch, tmp_path):
    monkeypatch.delenv("DWBENCH_KERNEL_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/cache")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert kernel._cache_dir() == tmp_path / "home" / ".cache" / "dwbench" / "kernels"


def test_failed_build_names_the_compiler_and_its_first_lines(monkeypatch, tmp_path, capsys, fresh_kernel):
    cc = _script(tmp_path / "fakecc", 'if [ "$1" = --version ]; then echo "fakecc 9.9.1"; exit 0; fi\n'
                                      "printf \"deform_warp.c: In function 'f':\\n\" >&2\n"
                                      'printf "deform_warp.c:1:1: error: first\\n" >&2\n'
                                      'printf "deform_warp.c:2:1: error: second\\n" >&2\n'
                                      'printf "note: third\\nfourth\\n" >&2\nexit 1\n')
    monkeypatch.setenv("CC", str(cc))
    monkeypatch.setenv("DWBENCH_KERNEL_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv("DWBENCH_KERNEL", raising=False)
    assert kernel.status().startswith("torch (")
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert f"{cc} (fakecc 9.9.1) failed: deform_warp.c:1:1: error: first | deform_warp.c:2:1: error: second | " \
           f"note: third (all of it in {tmp_path / 'cache'}" in line, line
    assert "fourth" not in line and line.endswith("using the PyTorch path (4-5x slower training)")


def test_any_failure_to_load_is_the_pytorch_path_not_an_exception(monkeypatch, capsys, fresh_kernel):
    def broken(cc):
        raise ValueError("embedded null byte")

    monkeypatch.setattr(kernel, "_library", broken)
    monkeypatch.delenv("DWBENCH_KERNEL", raising=False)
    x = torch.zeros(1, 1, 4, 4)
    assert not kernel.usable(x) and not kernel.usable(x)
    assert "ValueError: embedded null byte" in kernel.status()
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_kernel_backward_failure_raises_memory_error(monkeypatch):
    class Failing:
        def dw_forward(self, *args):
            return 0

        def dw_backward(self, *args):
            return -1

    monkeypatch.setattr(kernel, "_load", lambda: (Failing(), ""))
    D, B, J, h, w, H, W = 1, 1, 2, 4, 4, 8, 8
    offsets = torch.zeros(D, B, J, 9, 2, h, w, requires_grad=True)
    out = kernel.deform_warp(torch.rand(B, J, H, W), offsets, torch.zeros(D, J, J, 3, 3), (1,),
                             kernel.upsample_tables(h, w, H, W))
    with pytest.raises(MemoryError, match="backward pass could not allocate"):
        out.backward(torch.ones_like(out))
