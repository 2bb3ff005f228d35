"""The one error type users see.

Anything raised as :class:`DwbenchError` is printed by the CLI as a single line on
stderr with exit status 2 (bad input); its subclass :class:`EnvironmentFault` (the machine failed: a full disk, a
read-only or failing device) with exit status 3. Everything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import errno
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


class EnvironmentFault(DwbenchError):
    """The machine failed, not the input (no space left, a file-size limit, a read-only or failing device):
    exit status 3. Outputs are written so that freeing space and rerunning the command resumes it."""

    exit_status = 3


#: errno -> what the user is told; these are faults of the machine, reported with exit status 3
ENVIRONMENT_ERRNOS = {
    errno.ENOSPC: "no space left on device",
    errno.EFBIG: "file too large (the file system's or a file-size limit's)",
    errno.EIO: "input/output error: the device failed",
    errno.EROFS: "read-only file system",
    errno.EDQUOT: "disk quota exceeded",
}


def write_error(e: OSError, path: str | os.PathLike | None = None, what: str = "the output") -> DwbenchError:
    """The one-line error of a failed write of ``path`` (``what`` says which output, e.g. "writing the LaTeX
    tables"): an :class:`EnvironmentFault` for the errnos of :data:`ENVIRONMENT_ERRNOS`, else a
    :class:`DwbenchError` with the system's reason."""
    where = path if path is not None else getattr(e, "filename", None)
    doing = what if what.startswith("writing") else f"writing {what}"
    if e.errno in ENVIRONMENT_ERRNOS:
        return EnvironmentFault(f"{ENVIRONMENT_ERRNOS[e.errno]} ({doing})", where)
    return DwbenchError(f"cannot write: {e.strerror or e} ({doing})", where)


def check(condition: bool, message: str, path: str | os.PathLike | None = None) -> None:
    """Raise :class:`DwbenchError` with ``message`` unless ``condition`` holds."""
    if not condition:
        raise DwbenchError(message, path)


def exit_with(e: BaseException, rerun: str = "the same command") -> NoReturn:
    """End the process for an expected failure, in one line on stderr: a :class:`DwbenchError` ->
    ``dwbench: error: ...`` and exit status 2 (3 for an :class:`EnvironmentFault`); a ``KeyboardInterrupt``
    (Ctrl-C, or SIGTERM through :func:`dwbench.interrupts.sigterm_as_interrupt`) -> how to resume (``rerun``
    names what to rerun) and 130. The one place these lines are worded, for the CLI and for sweep job processes."""
    if isinstance(e, KeyboardInterrupt):
        print(f"dwbench: interrupted; rerun {rerun} to resume where it stopped", file=sys.stderr)
        sys.exit(130)
    print(f"dwbench: error: {e}", file=sys.stderr)
    sys.exit(getattr(e, "exit_status", 2))


#: how the allocators torch uses report a failed allocation (CPU, oneDNN, CUDA, MPS)
_ALLOCATION_FAILURES = ("can't allocate memory", "cannot allocate memory", "could not create a primitive",
                        "out of memory", "std::bad_alloc")


def memory_fault(e: BaseException, doing: str | None = None) -> "EnvironmentFault | None":
    """The one-line fault for an allocation that failed (a ``MemoryError``, or torch's ``RuntimeError`` from its
    CPU allocator, oneDNN or CUDA), else ``None``: any other ``RuntimeError`` is a bug and keeps its traceback.
    ``doing`` names what was being done (``"dwbench train"``)."""
    text = str(e)
    if not isinstance(e, MemoryError) and not any(m in text.lower() for m in _ALLOCATION_FAILURES):
        return None
    detail = text.split("DefaultCPUAllocator: ")[-1].split(". Error code")[0].strip() or "an allocation failed"
    if len(detail) > 160:
        detail = detail[:157] + "..."
    where = f" in `{doing}`" if doing else ""
    return EnvironmentFault(f"out of memory{where} ({detail}); lower --batch-size or --jobs, or free memory, and rerun")
