"""The scheduling loop: every unfinished job of a plan, trainings before the runs that need them."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

from ..console import progress_bar
from ..errors import EnvironmentFault
from .jobs import _prepare_dir, is_done, is_failed
from .plan import FAILED, Job, Plan


def _last_line(log: Path) -> str:
    try:
        lines = [ln for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return lines[-1][:200] if lines else ""


class _Loop:
    """The state of one :func:`execute_plan`: each job's status, the jobs waiting and running, CPUs in use."""

    def __init__(self, plan: Plan, executor, retry_failed: bool, echo: Callable[[str], None]):
        self.plan, self.executor, self.echo = plan, executor, echo
        self.jobs = {**plan.trains, **{c.hash: c for c in plan.cells}}
        self.state: dict[str, dict] = {}
        self.todo: list[Job] = []
        for job in [*plan.trains.values(), *plan.cells]:  # trainings first, so they start before their cells
            if is_done(job):
                self.state[job.hash] = {"status": "cached", "seconds": None}
            elif is_failed(job) and not retry_failed:
                self.state[job.hash] = {"status": "failed", "seconds": None,
                                        "error": "failed before (--retry-failed)"}
            else:
                self.todo.append(job)
        self.running: dict[Any, Job] = {}
        self.used = 0

    def describe(self) -> str:
        c = [self.state.get(j.hash, {}).get("status") for j in self.plan.cells]
        t = [self.state.get(h, {}).get("status") for h in self.plan.trains]
        return (f"trainings done {sum(s in ('done', 'cached') for s in t)}/{len(t)}, "
                f"cells done {sum(s in ('done', 'cached') for s in c)}/{len(c)}, running {len(self.running)}, "
                f"failed {sum(s in ('failed', 'blocked') for s in c + t)}")

    def start_ready(self) -> int:
        """Start every waiting job whose training is done while CPUs are free (one job always may start);
        block those whose training failed. Returns the number of jobs blocked."""
        waiting, blocked = [], 0
        for job in self.todo:
            dep = self.state.get(job.needs, {}).get("status") if job.needs else "done"
            if dep in ("failed", "blocked") and job.needs is not None:
                train = self.jobs[job.needs]
                self.state[job.hash] = {"status": "blocked", "seconds": None,
                                        "error": f"its training failed: {train.log}"}
                self.echo(f"blocked {job.dir.name}: training {train.dir.name} failed, see {train.log}")
                blocked += 1
            elif dep not in ("done", "cached") or (self.running and self.used + job.cpus > self.executor.capacity):
                waiting.append(job)
            else:
                _prepare_dir(job)
                self.running[self.executor.submit(job)] = job
                self.used += job.cpus
        self.todo = waiting
        return blocked

    def collect(self, timeout: float = 0.5) -> int:
        """Record the jobs that finished within ``timeout`` s (a failure leaves ``FAILED`` with its reason in the
        job's folder; a fault of the machine, exit status 3, does not: rerunning once space is freed retries the
        job without --retry-failed). Returns how many finished."""
        finished = self.executor.wait(list(self.running), timeout=timeout)
        for handle in finished:
            job = self.running.pop(handle)
            self.used -= job.cpus
            res = self.executor.result(handle)
            ok = res["rc"] == 0 and is_done(job)
            entry = {"status": "done" if ok else "failed", "seconds": res["seconds"]}
            if not ok:
                entry["error"] = res.get("error") or _last_line(job.log)
                if res["rc"] == EnvironmentFault.exit_status:
                    entry["fault"] = True
                else:
                    (job.dir / FAILED).write_text(f"exit status {res['rc']}: {entry['error']}\n")
                self.echo(f"failed {job.kind} {job.dir.name} ({entry['error']}); log: {job.log}")
            self.state[job.hash] = entry
        return len(finished)


def execute_plan(plan: Plan, executor, *, retry_failed: bool = False, progress: bool = True,
                 echo: Callable[[str], None] = print) -> dict[str, dict]:
    """Run every job of ``plan`` not finished yet on ``executor``; a run waits for its training.

    Returns ``{hash: {"status", "seconds", "log", "error"}}`` for trainings and cells; status is ``cached``
    (finished before), ``done``, ``failed`` (this time or before, without ``retry_failed``) or ``blocked`` (its
    training failed).
    """
    loop = _Loop(plan, executor, retry_failed, echo)
    with progress_bar(progress, "jobs") as bar:
        task = bar.add_task(loop.describe(), total=len(loop.todo))  # trainings and runs: both take time
        while loop.todo or loop.running:
            bar.advance(task, loop.start_ready())
            bar.update(task, description=loop.describe())
            bar.advance(task, loop.collect())
            bar.update(task, description=loop.describe())
    return loop.state
