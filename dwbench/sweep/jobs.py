"""A job's state on disk, and one job run in a fresh process (``python -m dwbench.sweep JOB.json``).

A job process ends with the process that started it, however that one ends (a SIGKILLed sweep leaves no job
behind), and only then: jobs are started from pool threads, and a thread that exits must not take its job along.
So the parent does not use ``PR_SET_PDEATHSIG`` (Linux sends it when the creating *thread* exits) nor a
``preexec_fn`` (not safe in a process with threads). It holds the write end of a pipe, the *lifeline*, for as
long as it lives and passes the read end to each job (:func:`start`); the job watches it (:func:`watch_parent`)
and, when the read returns end-of-file (every write end closed: the parent process is gone), stops itself with
SIGTERM, which a training answers with a checkpoint and a run with the removal of its temporary folder.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

from ..interrupts import sigterm_as_interrupt
from ..outputs import file_locks, write_output
from ..versions import migrate, stamped
from .plan import FAILED, LOG, Job


def metrics_path(job: Job) -> Path:
    """Where a run job writes its ``metrics.json``."""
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
    """Whether the job left a FAILED marker (a failure of the job, not of the machine)."""
    return (job.dir / FAILED).exists()


def _prepare_dir(job: Job) -> None:
    """Make the job folder ready for a fresh attempt: config written, stale partial run output removed.

    ``config.json`` (what the folder's hash was computed from) and ``job.json`` (what the job process reads)
    carry the sweep cell schema version (:mod:`dwbench.versions`), which is not hashed: a new version migrates
    the files it reads, and the folders of finished cells stay valid."""
    job.dir.mkdir(parents=True, exist_ok=True)
    (job.dir / FAILED).unlink(missing_ok=True)
    # whole or not at all (a full disk is one line, exit status 3): a job process reads job.json
    for name, content in (("config.json", job.config), ("job.json", job.work)):
        write_output(job.dir / name, json.dumps(stamped("sweep cell", content), indent=2, sort_keys=True,
                                                default=str) + "\n", "the job's configuration")


_children: set = set()  # the job processes started by execute() and not yet finished
_lock = threading.Lock()
_lifeline: tuple[int, int] | None = None  # (read, write) ends of this process's lifeline pipe, made once
LIFELINE_ENV = "DWBENCH_LIFELINE_FD"


def _lifeline_fd() -> int | None:
    """The read end of this process's lifeline (None where there are no inheritable pipes: not POSIX). Both
    ends stay open for the life of the process; the write end is close-on-exec and never passed on, so the
    read end sees end-of-file exactly when this process is gone."""
    global _lifeline
    if os.name != "posix":
        return None
    with _lock:
        if _lifeline is None:
            _lifeline = os.pipe()  # non-inheritable (close-on-exec) both
        return _lifeline[0]


def start(cmd: list[str], *, env: dict | None = None, **popen_kwargs) -> subprocess.Popen:
    """``subprocess.Popen(cmd, ...)`` of a job process that ends when this process ends, whichever thread
    starts it: the command must call :func:`watch_parent` first (``python -m dwbench.sweep`` does)."""
    env = dict(os.environ if env is None else env)
    fd = _lifeline_fd()
    if fd is not None:
        env[LIFELINE_ENV] = str(fd)
        popen_kwargs["pass_fds"] = (*popen_kwargs.get("pass_fds", ()), fd)
    return subprocess.Popen(cmd, env=env, **popen_kwargs)


def watch_parent() -> None:
    """In a job process started by :func:`start`: a daemon thread that sends this process SIGTERM when the
    process that started it ends (its lifeline reads end-of-file). Nothing where there is no lifeline."""
    given = os.environ.pop(LIFELINE_ENV, None)  # popped: a process this job starts has a lifeline of its own
    if given is None or not given.isdigit():
        return
    fd = int(given)
    try:
        os.set_inheritable(fd, False)
    except OSError:  # not open: the parent is gone already, or this was never started by start()
        return

    def watch() -> None:
        import signal

        while True:
            try:
                if os.read(fd, 1) == b"":
                    break
            except InterruptedError:
                continue
            except OSError:
                break
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=watch, name="dwbench-lifeline", daemon=True).start()


def execute(work: dict, cpus: int) -> dict:
    """Run one job in a fresh Python process (``python -m dwbench.sweep DIR/job.json``) with ``cpus`` threads,
    its output in ``DIR/log.txt``. Returns ``{"rc": int, "seconds": float}``; used by both executors (inside a
    Ray task for ``ray``)."""
    d = Path(work["dir"])
    env = {**os.environ, "OMP_NUM_THREADS": str(cpus), "MKL_NUM_THREADS": str(cpus),
           "DWBENCH_THREADS": str(cpus)}
    t0 = time.perf_counter()
    with open(d / LOG, "w") as log:
        proc = start([sys.executable, "-m", "dwbench.sweep", str(d / "job.json")], stdout=log,
                     stderr=subprocess.STDOUT, env=env, cwd=str(d))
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
        watch_parent()  # after the handler: the lifeline's SIGTERM is that clean stop too
        return _work(job_file)


def _work(job_file: str) -> int:
    work = migrate("sweep cell", json.loads(Path(job_file).read_text()), job_file)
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
