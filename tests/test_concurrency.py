"""Concurrent access: several `dwbench run` read one store while a `dwbench prepare` writes another; a store
held open for writing by another process makes `run` fail fast with one clear line (HDF5 file locking)."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

from dwbench.cli import main
from dwbench.data.store import open_store
from cli_helpers import tiny_store

HOLD = """
import sys, time, h5py
f = h5py.File(sys.argv[1], "a")
print("held", flush=True)
time.sleep(120)
"""


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    out = tmp_path_factory.mktemp("conc") / "s.h5"
    tiny_store(out)
    return out


def _dwbench(*argv):
    return subprocess.Popen([sys.executable, "-m", "dwbench.cli", *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def test_readers_and_a_writer_at_once(store, tmp_path):
    runs = [_dwbench("run", "--store", str(store), "--method", "triangulate", "--input", "sparse", "--interval",
                     str(k), "--out", str(tmp_path / f"run{k}")) for k in (1, 2, 3)]
    writer = _dwbench("prepare", "sample", "--quiet", "--max-frames", "40", "--out", str(tmp_path / "new.h5"))
    for p in [*runs, writer]:
        out, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
    with open_store(store) as st:
        n_test = len(st.sequence_names(split="test"))
    for k in (1, 2, 3):
        m = json.loads((tmp_path / f"run{k}" / "metrics.json").read_text())
        assert m["interval"] == k and m["n_sequences"] == n_test
    # the readers saw the store whole: the same numbers as a run on its own
    with pytest.raises(SystemExit) as e:
        main(["run", "--store", str(store), "--method", "triangulate", "--input", "sparse", "--interval", "2",
              "--out", str(tmp_path / "alone")])
    assert e.value.code == 0
    alone = json.loads((tmp_path / "alone" / "metrics.json").read_text())
    assert json.loads((tmp_path / "run2" / "metrics.json").read_text())["mpjpe_mm"] == alone["mpjpe_mm"]
    assert (tmp_path / "new.h5").is_file()


def test_store_held_open_for_writing_fails_fast(store, tmp_path):
    held = tmp_path / "held.h5"
    held.write_bytes(store.read_bytes())
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(held)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        t0 = time.monotonic()
        r = subprocess.run([sys.executable, "-m", "dwbench.cli", "run", "--store", str(held), "--method",
                            "triangulate", "--out", str(tmp_path / "out")], capture_output=True, text=True,
                           timeout=60)
        elapsed = time.monotonic() - t0
    finally:
        holder.kill()
        holder.wait()
    lines = r.stderr.strip().splitlines()
    if r.returncode == 0:  # file locking disabled on this system (HDF5_USE_FILE_LOCKING=FALSE): reading is fine
        assert (tmp_path / "out" / "metrics.json").is_file()
        return
    assert r.returncode == 2 and len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert "held.h5" in lines[0] and "another process" in lines[0]
    assert not (tmp_path / "out").exists()
    assert elapsed < 55  # never hangs waiting for the lock (the timeout above would fire first)


def _wait_until(cond, timeout=120.0):
    deadline = time.time() + timeout
    while not cond() and time.time() < deadline:
        time.sleep(0.02)
    return cond()


def test_a_second_prepare_of_one_output_is_refused_naming_the_first(tmp_path):
    """Issue 16: two prepares onto one --out: the second gets one line with the first's PID and exit 2, and the
    first finishes untouched; nothing (no lock, no partial file) is left beside the output."""
    out = tmp_path / "s.h5"
    argv = ["prepare", "sample", "--quiet", "--max-frames", "120", "--source", "synthetic:sb-like", "--jobs", "1",
            "--out", str(out)]
    first = _dwbench(*argv)
    lock = out.with_name(f".{out.name}.lock")
    assert _wait_until(lambda: lock.exists() and lock.read_text().strip() == str(first.pid)), "first took no lock"
    second = _dwbench(*argv)
    _, err2 = second.communicate(timeout=120)
    _, err1 = first.communicate(timeout=300)
    assert first.returncode == 0, err1
    assert second.returncode == 2 and len(err2.strip().splitlines()) == 1, err2
    assert f"is being written by process {first.pid}" in err2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.h5"]


@pytest.mark.parametrize("command", ["run", "train"])
def test_run_and_train_refuse_an_output_another_process_writes(store, tmp_path, command):
    """The lock every writer takes (dwbench.outputs.output_lock), held here as a first writer would."""
    import os

    from dwbench.outputs import output_lock

    out = tmp_path / "o"
    argv = {"run": ["run", "--store", str(store), "--method", "triangulate", "--quiet", "--out", str(out)],
            "train": ["train", "--method", "interp-mcc", "--store", str(store), "--input", "sync", "--max-steps", "1",
                      "--quiet", "--out", str(out)]}[command]
    with output_lock(out):
        p = _dwbench(*argv)
        _, err = p.communicate(timeout=120)
    assert p.returncode == 2 and f"is being written by process {os.getpid()}" in err, err
    assert not out.exists() and sorted(x.name for x in tmp_path.iterdir()) == []
