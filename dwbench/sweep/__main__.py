"""``python -m dwbench.sweep JOB.json``: the entry point of one job process (:func:`.jobs.worker`)."""

import sys

from .jobs import worker

sys.exit(worker(sys.argv[1]))
