"""SIGTERM (a job runner's stop) of `dwbench run` and `dwbench sweep`: one line, no temporary folder, no child
process left, a resumable state (the training part of a sweep checkpoints)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from dwbench.data.prepare import prepare_sample


@pytest.fixture(scope="module")
def store(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("signals") / "s.h5"
    prepare_sample(out, sources=["gt"], max_frames=200, quiet=True)
    return out


def _start(argv: list[str], cwd: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "dwbench.cli", *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=cwd)


def _wait_for(cond, proc: subprocess.Popen, what: str, timeout: float = 180.0) -> None:
    deadline = time.time() + timeout
    while not cond():
        assert proc.poll() is None, f"finished before {what}: {proc.stderr.read()}"
        if time.time() > deadline:
            proc.kill()
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.05)


def _processes_under(folder: Path) -> list[int]:
    """Live (non-zombie) processes whose command line or working directory is inside ``folder``."""
    pids = []
    for p in Path("/proc").iterdir():
        if not p.name.isdigit() or int(p.name) == os.getpid():
            continue
        try:
            cmd = (p / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            cwd = os.readlink(p / "cwd")
            state = (p / "stat").read_text().split(")")[-1].split()[0]
        except OSError:
            continue
        if state != "Z" and (str(folder) in cmd or cwd.startswith(str(folder))):
            pids.append(int(p.name))
    return pids


def test_run_sigterm_removes_its_temporary_folder(store, tmp_path):
    out = tmp_path / "run"
    # DenseWarper fusion-only on every group of 200 frames takes long enough to be stopped part-way
    proc = _start(["run", "--store", str(store), "--method", "densewarper", "--option", "ablation=fusion",
                   "--input", "sparse", "--quiet", "--out", str(out)], tmp_path)
    _wait_for(lambda: any(tmp_path.glob(".run.tmp-*")), proc, "the run's temporary folder")
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "Traceback" not in err, err
    assert err.strip().splitlines() == ["dwbench: interrupted; rerun the same command to resume where it stopped"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [], "left beside the output"


def test_sweep_sigterm_stops_its_jobs_and_leaves_a_resumable_training(store, tmp_path):
    config = {"store": str(store), "train": {"max_steps": 100000, "checkpoint_every": 1, "epochs": 100000,
                                             "interp-mcc": {"width": 16, "layers": 1, "frame_stride": 10,
                                                            "max_val_sequences": 1}},
              "grid": {"method": "interp-mcc", "input": "sync", "interval": 2}}
    (tmp_path / "sweep.yaml").write_text(yaml.safe_dump(config))
    out = tmp_path / "sw"
    proc = _start(["sweep", str(tmp_path / "sweep.yaml"), "--out", str(out), "--quiet"], tmp_path)
    _wait_for(lambda: any(out.glob("train/*/checkpoint.pt")), proc, "the training's first checkpoint")
    assert _processes_under(out), "the training job should be running"
    proc.send_signal(signal.SIGTERM)   # the sweep's process only, as a job runner would
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "Traceback" not in err, err
    deadline = time.time() + 30
    while _processes_under(out) and time.time() < deadline:
        time.sleep(0.2)
    assert _processes_under(out) == [], "a job process outlived its sweep"
    (train,) = out.glob("train/*")
    log = (train / "log.txt").read_text()
    assert "interrupted at step" in log and "checkpoint saved" in log, log[-1000:]
    assert not (train / "model.pt").exists() and not (train / "FAILED").exists()
