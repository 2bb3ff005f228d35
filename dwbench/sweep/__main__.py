"""``python -m dwbench.sweep JOB.json``: the entry point of one job process (:func:`.jobs.worker`).

An expected failure (a :class:`DwbenchError`, a stop) is one line in the job's log, as on the command line; a
bug keeps its traceback there.
"""

import sys

from ..errors import DwbenchError, exit_with
from .jobs import worker

try:
    rc = worker(sys.argv[1])
except (DwbenchError, KeyboardInterrupt) as e:
    exit_with(e, rerun="the sweep")
sys.exit(rc)
