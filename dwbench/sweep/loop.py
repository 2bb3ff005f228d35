"""The scheduling loop: every unfinished job of a plan, trainings before the runs that need them."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

from .jobs import _prepare_dir, is_done, is_failed
from .plan import FAILED, Job, Plan

def _progress(enabled: bool):
    if not enabled:
        return None
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, \
        TimeRemainingColumn

    return Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                    TextColumn("ETA"), TimeRemainingColumn(), console=Console(stderr=True))


def _last_line(log: Path) -> str:
    try:
        lines = [ln for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return lines[-1][:200] if lines else ""


def execute_plan(plan: Plan, executor, *, retry_failed: bool = False, progress: bool = True,
                 echo: Callable[[str], None] = print) -> dict[str, dict]:
    """Run every job of ``plan`` not finished yet on ``executor``; a run waits for its training.

    Returns ``{hash: {"status", "seconds", "log", "error"}}`` for trainings and cells; status is ``cached``
    (finished before), ``done``, ``failed`` (this time or before, without ``retry_failed``) or ``blocked`` (its
    training failed).
    """
    state: dict[str, dict] = {}
    jobs = {**{h: j for h, j in plan.trains.items()}, **{c.hash: c for c in plan.cells}}
    todo: list[Job] = []
    for job in [*plan.trains.values(), *plan.cells]:
        if is_done(job):
            state[job.hash] = {"status": "cached", "seconds": None}
        elif is_failed(job) and not retry_failed:
            state[job.hash] = {"status": "failed", "seconds": None, "error": "failed before (--retry-failed)"}
        else:
            todo.append(job)
    bar = _progress(progress)
    n_cells = len(plan.cells)
    task = None

    def describe():
        c = [state.get(j.hash, {}).get("status") for j in plan.cells]
        t = [state.get(h, {}).get("status") for h in plan.trains]
        return (f"trainings done {sum(s in ('done', 'cached') for s in t)}/{len(t)}, "
                f"cells done {sum(s in ('done', 'cached') for s in c)}/{n_cells}, running {len(running)}, "
                f"failed {sum(s in ('failed', 'blocked') for s in c + t)}")

    running: dict[Any, Job] = {}
    used = 0
    if bar:
        bar.start()
        task = bar.add_task(describe(), total=len(todo))  # trainings and runs: both take time
    try:
        while todo or running:
            waiting = []
            for job in todo:  # trainings come first in `todo`, so they start before the cells
                dep = state.get(job.needs, {}).get("status") if job.needs else "done"
                if dep in ("failed", "blocked"):
                    state[job.hash] = {"status": "blocked", "seconds": None,
                                       "error": f"its training failed: {jobs[job.needs].log}"}
                    echo(f"blocked {job.dir.name}: training {jobs[job.needs].dir.name} failed, see "
                         f"{jobs[job.needs].log}")
                    if bar:
                        bar.advance(task)
                elif dep not in ("done", "cached") or (running and used + job.cpus > executor.capacity):
                    waiting.append(job)
                else:
                    _prepare_dir(job)
                    running[executor.submit(job)] = job
                    used += job.cpus
            todo = waiting
            if bar:
                bar.update(task, description=describe())
            for handle in executor.wait(list(running), timeout=0.5):
                job = running.pop(handle)
                used -= job.cpus
                res = executor.result(handle)
                ok = res["rc"] == 0 and is_done(job)
                entry = {"status": "done" if ok else "failed", "seconds": res["seconds"]}
                if not ok:
                    entry["error"] = res.get("error") or _last_line(job.log)
                    (job.dir / FAILED).write_text(f"exit status {res['rc']}: {entry['error']}\n")
                    echo(f"failed {job.kind} {job.dir.name} ({entry['error']}); log: {job.log}")
                state[job.hash] = entry
                if bar:
                    bar.advance(task)
            if bar:
                bar.update(task, description=describe())
    finally:
        if bar:
            bar.stop()
    return state
