"""Crash and resume: `dwbench prepare` and `dwbench train` killed (SIGKILL) or interrupted (SIGINT) part-way,
then rerun, give exactly what an uninterrupted run gives."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from bad_inputs.compare import differences, snapshot
from dwbench.cli import main

PREPARE = ["prepare", "sample", "--quiet", "--max-frames", "100", "--source", "gt", "--source", "synthetic:sb-like",
           "--seed", "5"]
TRAIN = ["--method", "interp-mcc", "--input", "sync", "--interval", "2", "--epochs", "4", "--batch-size", "8",
         "--option", "width=16", "--option", "layers=1", "--option", "frame_stride=10",
         "--option", "max_val_sequences=1", "--quiet"]


def _cli(argv: list[str]) -> None:
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 0, argv


def _start(argv: list[str]) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "dwbench.cli", *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _wait_for(cond, proc: subprocess.Popen, what: str, timeout: float = 120.0) -> None:
    deadline = time.time() + timeout
    while not cond():
        if proc.poll() is not None:
            pytest.fail(f"finished before {what}: {proc.stderr.read()}")
        if time.time() > deadline:
            proc.kill()
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.01)


def _n_parts(out: Path) -> int:
    parts = out.with_name(out.name + ".parts")
    return len(list(parts.glob("*.h5"))) if parts.is_dir() else 0


@pytest.fixture(scope="module")
def reference_store(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "ref.h5"
    _cli([*PREPARE, "--out", str(out)])
    return snapshot(out)


@pytest.mark.parametrize("n_parts", [2, 14])
def test_prepare_sigkill_then_rerun_equals_uninterrupted(n_parts, reference_store, tmp_path):
    out = tmp_path / "s.h5"
    proc = _start([*PREPARE, "--out", str(out)])
    _wait_for(lambda: _n_parts(out) >= n_parts, proc, f"{n_parts} parts")
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not out.exists(), "the killed prepare must not leave a store"
    assert n_parts <= _n_parts(out) < 28
    _cli([*PREPARE, "--out", str(out)])
    assert differences(snapshot(out), reference_store) == []
    assert not out.with_name(out.name + ".parts").exists()


def test_prepare_sigint_says_how_to_resume(reference_store, tmp_path):
    out = tmp_path / "s.h5"
    proc = _start([*PREPARE, "--out", str(out)])
    _wait_for(lambda: _n_parts(out) >= 3, proc, "3 parts")
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode != 0 and "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "rerun" in lines[0] and "resume" in lines[0], err
    assert not out.exists()
    _cli([*PREPARE, "--out", str(out)])
    assert differences(snapshot(out), reference_store) == []


def test_prepare_sigterm_of_the_process_group_with_workers_stops_cleanly(reference_store, tmp_path):
    """SIGTERM stops like Ctrl-C; Ctrl-C of a terminal reaches the whole process group, workers included, and
    only the parent speaks (workers ignore SIGINT: they printed one traceback each)."""
    import os

    for sig in (signal.SIGTERM, signal.SIGINT):
        out = tmp_path / f"s{int(sig)}.h5"
        proc = subprocess.Popen([sys.executable, "-m", "dwbench.cli", *PREPARE, "--jobs", "2", "--out", str(out)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
        _wait_for(lambda out=out: _n_parts(out) >= 2, proc, "2 parts")
        os.killpg(proc.pid, sig)
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 130, err
        lines = err.strip().splitlines()
        assert len(lines) == 1 and "resume" in lines[0], err
        assert not out.exists()
    _cli([*PREPARE, "--out", str(out)])
    assert differences(snapshot(out), reference_store) == []


def test_prepare_sigkill_leaves_no_worker_behind(tmp_path):
    """A SIGKILLed parent cannot clean up: its workers must die with it (PR_SET_PDEATHSIG on Linux)."""
    import os

    if not sys.platform.startswith("linux"):
        pytest.skip("parent-death signal is Linux-only")
    out = tmp_path / "s.h5"
    proc = _start([*PREPARE, "--jobs", "2", "--out", str(out)])
    _wait_for(lambda: _n_parts(out) >= 1, proc, "1 part")
    children = [int(p) for p in Path(f"/proc/{proc.pid}/task/{proc.pid}/children").read_text().split()]
    assert children, "prepare --jobs 2 runs worker processes"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    deadline = time.time() + 20
    while time.time() < deadline and any(Path(f"/proc/{c}").exists() for c in children):
        time.sleep(0.1)
    alive = []
    for c in children:  # a zombie is dead; anything else still runs
        try:
            state = Path(f"/proc/{c}/stat").read_text().split(")")[-1].split()[0]
        except OSError:
            continue
        if state != "Z":
            alive.append(c)
    for c in alive:
        os.kill(c, signal.SIGKILL)
    assert not alive, f"workers {alive} outlived the killed prepare"


@pytest.fixture(scope="module")
def train_store(tmp_path_factory):
    out = tmp_path_factory.mktemp("train") / "t.h5"
    _cli(["prepare", "sample", "--quiet", "--max-frames", "40", "--heatmaps", "none", "--out", str(out)])
    return out


@pytest.fixture(scope="module")
def reference_model(train_store, tmp_path_factory):
    out = tmp_path_factory.mktemp("ref_model")
    _cli(["train", *TRAIN, "--store", str(train_store), "--out", str(out)])
    return out


def _final(out: Path) -> tuple[dict, list]:
    rec = torch.load(out / "model.pt", map_location="cpu", weights_only=True)
    log = [{k: v for k, v in row.items()} for row in rec["log"]]
    return rec["state_dict"], log


def _same_training(a: Path, b: Path) -> None:
    wa, la = _final(a)
    wb, lb = _final(b)
    assert wa.keys() == wb.keys()
    for k in wa:
        assert torch.equal(wa[k], wb[k]), k
    assert la == lb  # losses and validation MPJPE of every step
    assert (a / "train_log.jsonl").read_text() == (b / "train_log.jsonl").read_text()


def _checkpoint_step(out: Path) -> int:
    return torch.load(out / "checkpoint.pt", map_location="cpu", weights_only=True)["step"]


def test_train_sigkill_then_rerun_equals_uninterrupted(train_store, reference_model, tmp_path):
    out = tmp_path / "model"
    proc = _start(["train", *TRAIN, "--store", str(train_store), "--out", str(out)])
    _wait_for(lambda: (out / "checkpoint.pt").exists(), proc, "the first checkpoint")
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (out / "model.pt").exists()
    total = len(_final(reference_model)[1])
    assert 0 < _checkpoint_step(out) < total
    _cli(["train", *TRAIN, "--store", str(train_store), "--out", str(out)])
    _same_training(out, reference_model)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_train_sigint_or_sigterm_stops_cleanly_and_resumes(sig, train_store, reference_model, tmp_path):
    """Ctrl-C and a job runner's SIGTERM alike: a checkpoint of the last step, one line, exactly resumable."""
    out = tmp_path / "model"
    proc = _start(["train", *TRAIN, "--store", str(train_store), "--out", str(out)])
    _wait_for(lambda: (out / "checkpoint.pt").exists(), proc, "the first checkpoint")
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode != 0 and "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "resume" in lines[0], err
    assert not (out / "model.pt").exists()
    _cli(["train", *TRAIN, "--store", str(train_store), "--out", str(out)])
    _same_training(out, reference_model)
    summary = json.loads((out / "train_summary.json").read_text())
    assert summary["steps"] == len(_final(reference_model)[1])
