"""The one error type users see.

Anything raised as :class:`DwbenchError` is printed by the CLI as a single line on
stderr with exit status 2; everything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import os
import sys
from typing import NoReturn


class DwbenchError(Exception):
    """Bad input or an impossible request, explained in one line.

    ``path`` (optional) names the file the problem is about; it is prefixed to the message.
    """

    def __init__(self, message: str, path: str | os.PathLike | None = None):
        self.path = None if path is None else os.fspath(path)
        self.message = message
        super().__init__(f"{self.path}: {message}" if self.path else message)


def check(condition: bool, message: str, path: str | os.PathLike | None = None) -> None:
    """Raise :class:`DwbenchError` with ``message`` unless ``condition`` holds."""
    if not condition:
        raise DwbenchError(message, path)


def exit_with(e: BaseException, rerun: str = "the same command") -> NoReturn:
    """End the process for an expected failure, in one line on stderr: a :class:`DwbenchError` ->
    ``dwbench: error: ...`` and exit status 2; a ``KeyboardInterrupt`` (Ctrl-C, or SIGTERM through
    :func:`dwbench.interrupts.sigterm_as_interrupt`) -> how to resume (``rerun`` names what to rerun) and 130.
    The one place these lines are worded, for the CLI and for sweep job processes."""
    if isinstance(e, KeyboardInterrupt):
        print(f"dwbench: interrupted; rerun {rerun} to resume where it stopped", file=sys.stderr)
        sys.exit(130)
    print(f"dwbench: error: {e}", file=sys.stderr)
    sys.exit(2)
