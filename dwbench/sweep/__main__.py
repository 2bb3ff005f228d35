"""``python -m dwbench.sweep JOB.json``: the entry point of one job process (:func:`.jobs.worker`).

An expected failure (a :class:`DwbenchError`, a stop) is one line in the job's log, as on the command line; a
bug keeps its traceback there.
"""

import sys

from ..errors import ENVIRONMENT_ERRNOS, DwbenchError, exit_with, memory_fault, write_error
from .jobs import worker

try:
    rc = worker(sys.argv[1])
except (DwbenchError, KeyboardInterrupt) as e:
    exit_with(e, rerun="the sweep")
except (MemoryError, RuntimeError) as e:  # out of memory: exit status 3 as on the command line; a bug keeps its trace
    fault = memory_fault(e)
    if fault is None:
        raise
    exit_with(fault, rerun="the sweep")
except OSError as e:
    if e.errno not in ENVIRONMENT_ERRNOS:
        raise
    exit_with(write_error(e), rerun="the sweep")
sys.exit(rc)
