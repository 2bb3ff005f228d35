"""Where jobs run: a local pool of subprocesses, or Ray tasks."""

from __future__ import annotations

from ..errors import DwbenchError
from .jobs import execute
from .plan import Job

EXECUTORS = ("local", "ray")


class LocalExecutor:
    """A pool of ``capacity`` CPUs; each job a subprocess started from a thread."""

    name = "local"

    def __init__(self, capacity: int):
        from concurrent.futures import ThreadPoolExecutor

        self.capacity = capacity
        self._pool = ThreadPoolExecutor(max_workers=capacity)

    def submit(self, job: Job):
        return self._pool.submit(execute, job.work, job.cpus)

    def wait(self, handles: list, timeout: float) -> list:
        from concurrent.futures import FIRST_COMPLETED, wait

        return list(wait(handles, timeout=timeout, return_when=FIRST_COMPLETED)[0]) if handles else []

    def result(self, handle) -> dict:
        return handle.result()

    def close(self) -> None:
        self._pool.shutdown(wait=True)


def import_ray():
    """The ``ray`` module, or a :class:`DwbenchError` saying how to install the optional extra."""
    try:
        import ray
    except ImportError:
        raise DwbenchError("--executor ray needs Ray: pip install -e .[ray]  (or pip install 'ray>=2.9')") from None
    return ray


class RayExecutor:
    """Each job a Ray task declaring its CPUs, on a local Ray started for the sweep (loopback only, no dashboard)
    or on the cluster at ``address`` (whose nodes must see the sweep folder and the store at the same paths)."""

    name = "ray"

    def __init__(self, capacity: int, address: str | None = None):
        ray = self.ray = import_ray()
        self._started = not ray.is_initialized()
        if self._started:
            if address:
                ray.init(address=address, include_dashboard=False, log_to_driver=False)
            else:
                # "local": always a Ray of our own; address=None would join a Ray already running on this
                # machine (another user's, or one a killed run left behind) and then refuse num_cpus
                ray.init(address="local", include_dashboard=False, num_cpus=capacity, log_to_driver=False,
                         _node_ip_address="127.0.0.1")
        total = int(ray.cluster_resources().get("CPU", capacity))
        self.capacity = total if address else min(capacity, total)
        self._task = ray.remote(execute)

    def submit(self, job: Job):
        return self._task.options(num_cpus=job.cpus, max_retries=0).remote(job.work, job.cpus)

    def wait(self, handles: list, timeout: float) -> list:
        if not handles:
            return []
        return self.ray.wait(handles, num_returns=1, timeout=timeout)[0]

    def result(self, handle) -> dict:
        try:
            return self.ray.get(handle)
        except Exception as e:  # a task lost with its worker: report it as a failed job
            return {"rc": -1, "seconds": 0.0, "error": f"{type(e).__name__}: {e}"}

    def close(self) -> None:
        if self._started:
            self.ray.shutdown()


def make_executor(name: str, capacity: int, address: str | None = None):
    """The executor ``name`` (``local`` or ``ray``) running at most ``capacity`` CPUs of jobs at once."""
    if name == "local":
        if address:
            raise DwbenchError("--address applies to --executor ray only")
        return LocalExecutor(capacity)
    if name == "ray":
        return RayExecutor(capacity, address)
    raise DwbenchError(f"unknown executor {name!r} (one of {', '.join(EXECUTORS)})")
