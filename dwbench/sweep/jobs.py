"""A job's state on disk, and one job run in a fresh process (``python -m dwbench.sweep JOB.json``)."""

from __future__ import annotations

import fcntl
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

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
    (job.dir / "job.json").write_text(json.dumps(job.spec, indent=2, sort_keys=True, default=str) + "\n")


def execute(spec: dict, cpus: int) -> dict:
    """Run one job in a fresh Python process (``python -m dwbench.sweep DIR/job.json``) with ``cpus`` threads,
    its output in ``DIR/log.txt``. Returns ``{"rc": int, "seconds": float}``; used by both executors (inside a
    Ray task for ``ray``)."""
    d = Path(spec["dir"])
    env = {**os.environ, "OMP_NUM_THREADS": str(cpus), "MKL_NUM_THREADS": str(cpus),
           "DWBENCH_THREADS": str(cpus)}
    t0 = time.perf_counter()
    with open(d / LOG, "w") as log:
        rc = subprocess.run([sys.executable, "-m", "dwbench.sweep", str(d / "job.json")], stdout=log,
                            stderr=subprocess.STDOUT, env=env, cwd=str(d)).returncode
    return {"rc": rc, "seconds": time.perf_counter() - t0}


def worker(job_file: str) -> int:
    """Entry point of a job process: take the folder's lock, then train or run (skipping what is done)."""
    spec = json.loads(Path(job_file).read_text())
    d = Path(spec["dir"])
    threads = int(os.environ.get("DWBENCH_THREADS", "1"))
    import torch

    torch.set_num_threads(threads)
    with open(d / ".lock", "w") as lock:
        # An orphan of a killed sweep may still work here: wait for it, then see what it left.
        fcntl.flock(lock, fcntl.LOCK_EX)
        if spec["kind"] == "train":
            from ..methods import train_method

            t = spec["train"]
            train_method(spec["method"], spec["store_path"], d, quiet=True, options=spec["options"],
                         **{k: t[k] for k in t})
            return 0
        from ..runner import run

        out = d / "run"
        job = Job("run", "", d, {"method": spec["method"]}, spec)
        if is_done(job):
            print(f"already finished: {out / 'metrics.json'}")
            return 0
        shutil.rmtree(out, ignore_errors=True)  # a run folder without valid metrics is a leftover
        for stale in d.glob(".run.tmp-*"):
            shutil.rmtree(stale, ignore_errors=True)
        m = run(spec["store_path"], spec["method"], out=out, options=spec["options"], **spec["run"])
        print(f"{m['label']} ({m['input_type']}): MPJPE {m['mpjpe_mm']['avg']:.3f} mm -> {out}")
    return 0
