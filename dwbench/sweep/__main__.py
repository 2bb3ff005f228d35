"""``python -m dwbench.sweep JOB.json``: the entry point of one job process (:func:`.jobs.worker`).

An expected failure (a :class:`DwbenchError`, a stop) is one line in the job's log, as on the command line; a
bug keeps its traceback there.
"""

import sys

from ..errors import DwbenchError
from .jobs import worker

try:
    rc = worker(sys.argv[1])
except DwbenchError as e:
    print(f"dwbench: error: {e}", file=sys.stderr)
    rc = 2
except KeyboardInterrupt:
    print("dwbench: interrupted; rerun the sweep to resume where it stopped", file=sys.stderr)
    rc = 130
sys.exit(rc)
