"""Faults of the machine, not the input: a full device or a file-size limit while a command writes is one line
with exit status 3, nothing partial at the final path, and the same command afterwards gives the result of a
clean run. The limit is ``RLIMIT_FSIZE`` in a child process (writes past it fail with EFBIG, as a full disk's
fail with ENOSPC)."""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from cli_helpers import TINY_MCC, cli_exit

FRAMES = ["--max-frames", "20"]
TRAIN = TINY_MCC + ["--epochs", "1"]


def _limited(argv: list[str], max_bytes: int, cwd: Path) -> subprocess.CompletedProcess:
    """``dwbench ARGV`` in a child that may write files of at most ``max_bytes`` bytes."""
    def limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # EFBIG instead of the signal, as Python itself does
        resource.setrlimit(resource.RLIMIT_FSIZE, (max_bytes, max_bytes))

    return subprocess.run([sys.executable, "-m", "dwbench.cli", *argv], preexec_fn=limit, capture_output=True,
                          text=True, cwd=cwd, timeout=300)


def _one_line(r: subprocess.CompletedProcess, *expect: str) -> str:
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 3, (r.returncode, r.stderr[-2000:])
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert lines[0].startswith("dwbench: error: "), lines
    for e in expect:
        assert e in lines[0], lines
    return lines[0]


@pytest.fixture(scope="module")
def clean(tmp_path_factory) -> Path:
    """A store written without any fault, and a run folder of it."""
    d = tmp_path_factory.mktemp("clean")
    assert cli_exit(["prepare", "sample", "--quiet", *FRAMES, "--jobs", "1", "--out", str(d / "s.h5")])[0] == 0
    assert cli_exit(["run", "--store", str(d / "s.h5"), "--method", "triangulate", "--out", str(d / "run"),
                 "--quiet"])[0] == 0
    return d


def _store_content(path: Path) -> dict:
    """Every dataset and attribute of a store; of the provenance, all but the command line."""
    out = {}
    with h5py.File(path, "r") as f:
        root = {k: v for k, v in f.attrs.items() if k != "provenance"}
        prov = json.loads(f.attrs["provenance"])
        prov.pop("command")
        out["/"] = (root, prov)

        def visit(name, obj):
            attrs = {k: str(v) for k, v in obj.attrs.items()}
            out[name] = (attrs, (obj.dtype.str, obj[()].tobytes()) if isinstance(obj, h5py.Dataset) else None)

        f.visititems(visit)
    return out


def test_report_to_a_full_device_is_an_error(clean, capsys):
    if not Path("/dev/full").exists():
        pytest.skip("no /dev/full")
    rc, err = cli_exit(["report", str(clean / "run"), "--format", "latex", "--out", "/dev/full"], capsys)
    assert rc == 3
    assert err == ["dwbench: error: /dev/full: no space left on device (writing the LaTeX tables)"]


def test_report_under_a_file_size_limit_keeps_the_old_file(clean, tmp_path):
    out = tmp_path / "table.tex"
    out.write_text("the tables of an earlier report\n")
    r = _limited(["report", str(clean / "run"), "--format", "latex", "--out", str(out)], 200, tmp_path)
    _one_line(r, str(out), "file too large", "(writing the LaTeX tables)")
    assert out.read_text() == "the tables of an earlier report\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["table.tex"]  # no temporary file left beside it
    figures = tmp_path / "figures"
    r = _limited(["report", str(clean / "run"), "--plots", str(figures), "--quiet"], 2000, tmp_path)
    _one_line(r, "file too large", "(writing the figures)")
    assert not [p for p in figures.iterdir() if ".tmp-" in p.name]


def test_prepare_under_a_file_size_limit_then_rerun(clean, tmp_path):
    size = (clean / "s.h5").stat().st_size
    want = _store_content(clean / "s.h5")
    # before the first byte (the output's lock), mid-way (refused before a part is written: libhdf5 may crash on
    # a failed write, so each write is checked against the limit first, with a margin), one byte short of the
    # store (every part fits, the assembled store does not: the rerun assembles the parts kept)
    for limit in (0, size // 2, size - 1):
        d = tmp_path / f"limit{limit}"
        d.mkdir()
        r = _limited(["prepare", "sample", "--quiet", *FRAMES, "--out", "s.h5"], limit, d)
        _one_line(r, "s.h5: ", "file")
        assert not (d / "s.h5").exists() and not (d / "s.h5.partial").exists()
        assert not list(d.glob("s.h5.parts/*.tmp-*")) and not list(d.glob(".s.h5.lock"))
        assert bool(list(d.glob("s.h5.parts/*.h5"))) == (limit == size - 1)
        # the rerun in this process (--jobs does not change a store): it resumes from the parts that fit
        assert cli_exit(["prepare", "sample", "--quiet", *FRAMES, "--jobs", "1", "--out", str(d / "s.h5")])[0] == 0
        assert _store_content(d / "s.h5") == want, limit
        assert not (d / "s.h5.parts").exists()


def test_train_under_a_file_size_limit_then_rerun(clean, tmp_path):
    ref, out = tmp_path / "ref", tmp_path / "model"
    assert cli_exit(["train", "--store", str(clean / "s.h5"), *TRAIN, "--out", str(ref)])[0] == 0
    r = _limited(["train", "--store", str(clean / "s.h5"), *TRAIN, "--out", str(out)],
                 (ref / "checkpoint.pt").stat().st_size - 1, tmp_path)
    _one_line(r, "checkpoint.pt: ", "file too large", "(writing the checkpoint)")
    assert not (out / "model.pt").exists() and not list(tmp_path.glob("model/*.tmp"))
    assert cli_exit(["train", "--store", str(clean / "s.h5"), *TRAIN, "--out", str(out)])[0] == 0
    a, b = (torch.load(p / "model.pt", weights_only=True) for p in (ref, out))
    assert a["log"] == b["log"]
    for k in a["state_dict"]:
        assert torch.equal(a["state_dict"][k], b["state_dict"][k]), k


def test_hdf5_errors_of_a_full_disk_are_faults_of_the_machine(tmp_path):
    from dwbench.data.store import environment_fault
    from dwbench.errors import DwbenchError, EnvironmentFault

    e = RuntimeError("Can't decrement id ref count (unable to extend file properly, errno = 28, error message = "
                     "'No space left on device')")
    fault = environment_fault(e, tmp_path / "s.h5")
    assert isinstance(fault, EnvironmentFault) and fault.exit_status == 3
    assert str(fault) == f"{tmp_path / 's.h5'}: no space left on device (writing the store)"
    assert environment_fault(OSError(27, "File too large"), tmp_path).exit_status == 3
    assert environment_fault(RuntimeError("Unable to open object (bad symbol table)"), tmp_path) is None
    assert environment_fault(ValueError("errno = 28"), tmp_path) is None
    assert isinstance(fault, DwbenchError)  # a DwbenchError all the same: one line, wherever it is caught


def test_out_of_memory_is_one_line(clean, capsys, monkeypatch):
    import dwbench.report as report

    def no_memory(*args, **kwargs):
        raise MemoryError()

    monkeypatch.setattr(report, "build_table", no_memory)
    rc, err = cli_exit(["report", str(clean / "run")], capsys)
    assert rc == 3 and len(err) == 1 and err[0].startswith("dwbench: error: out of memory"), err


def test_a_failed_torch_allocation_is_one_line_and_a_bug_keeps_its_traceback(clean, capsys, monkeypatch):
    import torch

    import dwbench.report as report

    def huge(*args, **kwargs):  # a real allocator failure: torch's CPU allocator refuses 16 TiB
        torch.empty(2 ** 44, dtype=torch.uint8)

    monkeypatch.setattr(report, "build_table", huge)
    rc, err = cli_exit(["report", str(clean / "run")], capsys)
    assert rc == 3 and len(err) == 1 and err[0].startswith("dwbench: error: out of memory in `dwbench report` (can't "
                                                            "allocate"), err
    assert "lower --batch-size" in err[0]

    def bug(*args, **kwargs):
        raise RuntimeError("mat1 and mat2 shapes cannot be multiplied")

    monkeypatch.setattr(report, "build_table", bug)
    with pytest.raises(RuntimeError, match="shapes cannot be multiplied"):
        cli_exit(["report", str(clean / "run")], capsys)


def test_written_checks_the_last_bytes_and_removes_a_partial_file(tmp_path):
    from dwbench.errors import EnvironmentFault
    from dwbench.outputs import write_output, written

    if Path("/dev/full").exists():
        with pytest.raises(EnvironmentFault, match="no space left on device"):
            with written("/dev/full", "wb") as f:
                f.write(b"x")  # buffered: the error shows at the flush, not here
    out = tmp_path / "o.bin"
    with pytest.raises(KeyError):
        with written(out, "wb") as f:
            f.write(np.zeros(10).tobytes())
            raise KeyError("interrupted mid-write")
    assert not out.exists()
    write_output(out, b"whole")
    assert out.read_bytes() == b"whole" and os.listdir(tmp_path) == ["o.bin"]


def test_a_platform_without_file_locks_is_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "fcntl", None)  # what `import fcntl` finds on Windows: nothing
    rc, err = cli_exit(["prepare", "sample", "--quiet", *FRAMES, "--out", str(tmp_path / "s.h5")], capsys)
    assert rc == 2 and len(err) == 1 and "no fcntl file locks" in err[0], err
    assert list(tmp_path.iterdir()) == []
    # the modules that lock import all the same: the lock is refused where it is taken, not at import
    r = subprocess.run([sys.executable, "-c", "import sys; sys.modules['fcntl'] = None; import dwbench.sweep.jobs, "
                        "dwbench.sweep.loop, dwbench.outputs, dwbench.cli"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
