"""A job's state on disk, and one job run in a fresh process (``python -m dwbench.sweep JOB.json``)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

from ..interrupts import die_with_parent, sigterm_as_interrupt
from ..outputs import file_locks
from .plan import FAILED, LOG, Job


def metrics_path(job: Job) -> Path:
    return job.dir / "run" / "metrics.json"


def is_done(job: Job) -> bool:
    """Whether a job finished: a training's ``model.pt`` exists, a run's ``metrics.json`` is valid JSON for the
    cell's method with an MPJPE."""
    if job.kind == "train":
        return (job.dir / "model.pt").is_file()
    try:
        m = json.loads(metrics_path(job).read_text())
    except (OSError, ValueError):
        return False
    return isinstance(m, dict) and m.get("method") == job.config["method"] and isinstance(m.get("mpjpe_mm"), dict)


def is_failed(job: Job) -> bool:
    return (job.dir / FAILED).exists()


def _prepare_dir(job: Job) -> None:
    """Make the job folder ready for a fresh attempt: config written, stale partial run output removed."""
    job.dir.mkdir(parents=True, exist_ok=True)
    (job.dir / FAILED).unlink(missing_ok=True)
    (job.dir / "config.json").write_text(json.dumps(job.config, indent=2, sort_keys=True, default=str) + "\n")
    (job.dir / "job.json").write_text(json.dumps(job.work, indent=2, sort_keys=True, default=str) + "\n")


_children: set = set()  # the job processes started by execute() and not yet finished
_lock = threading.Lock()


def execute(work: dict, cpus: int) -> dict:
    """Run one job in a fresh Python process (``python -m dwbench.sweep DIR/job.json``) with ``cpus`` threads,
    its output in ``DIR/log.txt``. Returns ``{"rc": int, "seconds": float}``; used by both executors (inside a
    Ray task for ``ray``)."""
    d = Path(work["dir"])
    env = {**os.environ, "OMP_NUM_THREADS": str(cpus), "MKL_NUM_THREADS": str(cpus),
           "DWBENCH_THREADS": str(cpus)}
    t0 = time.perf_counter()
    with open(d / LOG, "w") as log:
        proc = subprocess.Popen([sys.executable, "-m", "dwbench.sweep", str(d / "job.json")], stdout=log,
                                stderr=subprocess.STDOUT, env=env, cwd=str(d), preexec_fn=die_with_parent)
        with _lock:
            _children.add(proc)
        try:
            rc = proc.wait()
        finally:
            with _lock:
                _children.discard(proc)
    return {"rc": rc, "seconds": time.perf_counter() - t0}


def stop_children(grace_s: float = 60.0) -> None:
    """SIGTERM every job process this process started and still waits for (a training saves its checkpoint, a
    run removes its temporary folder), then SIGKILL those still alive after ``grace_s`` seconds."""
    with _lock:
        procs = list(_children)
    for p in procs:
        if p.poll() is None:
            p.terminate()
    deadline = time.monotonic() + grace_s
    for p in procs:
        try:
            p.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def worker(job_file: str) -> int:
    """Entry point of a job process: take the folder's lock, then train or run (skipping what is done)."""
    with sigterm_as_interrupt():  # a stopped sweep's SIGTERM: a training checkpoints, a run removes its tmp folder
        return _work(job_file)


def _work(job_file: str) -> int:
    work = json.loads(Path(job_file).read_text())
    d = Path(work["dir"])
    threads = int(os.environ.get("DWBENCH_THREADS", "1"))
    import torch

    torch.set_num_threads(threads)
    fcntl = file_locks()
    with open(d / ".lock", "w") as lock:
        # An orphan of a killed sweep may still work here: wait for it, then see what it left.
        fcntl.flock(lock, fcntl.LOCK_EX)
        if work["kind"] == "train":
            from ..methods import train_method

            t = work["train"]
            train_method(work["method"], work["store_path"], d, quiet=True, options=work["options"],
                         **{k: t[k] for k in t})
            return 0
        from ..runner import run

        out = d / "run"
        job = Job("run", "", d, {"method": work["method"]}, work)
        if is_done(job):
            print(f"already finished: {out / 'metrics.json'}")
            return 0
        shutil.rmtree(out, ignore_errors=True)  # a run folder without valid metrics is a leftover
        for stale in d.glob(".run.tmp-*"):
            shutil.rmtree(stale, ignore_errors=True)
        m = run(work["store_path"], work["method"], out=out, options=work["options"], **work["run"])
        print(f"{m['label']} ({m['input_type']}): MPJPE {m['mpjpe_mm']['avg']:.3f} mm -> {out}")
    return 0
