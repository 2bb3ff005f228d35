"""Ctrl-C and SIGTERM as one clean stop, and worker processes that never outlive or outshout their parent.

Python turns SIGINT into a ``KeyboardInterrupt`` wherever the main thread happens to be, including inside an
object's finaliser, where it is printed as "Exception ignored" and lost (a prepare interrupted that way ran to
the end and exited 0). :func:`deferred` instead records the signal and :func:`check` raises it at a point the
caller chose (between two sequence parts), so a stop is never lost and never lands inside a half-written file.
SIGTERM is treated as SIGINT, so a killed job cleans up the same way.
"""

from __future__ import annotations

import contextlib
import signal
import threading

_pending: list[int] = []


def _record(signum, frame) -> None:
    _pending.append(signum)


@contextlib.contextmanager
def deferred():
    """Within the block SIGINT and SIGTERM are recorded, not raised; :func:`check` raises them. Outside the
    main thread (where signals cannot be handled) the block changes nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, _record) for s in (signal.SIGINT, signal.SIGTERM)}
    _pending.clear()

    def restore() -> bool:
        for s, h in old.items():
            signal.signal(s, h)
        stopped = bool(_pending)
        _pending.clear()
        return stopped

    try:
        yield
    except BaseException:
        restore()
        raise
    if restore():  # a signal after the last check still stops the command
        raise KeyboardInterrupt


class Interrupted(Exception):
    """SIGINT or SIGTERM arrived inside :func:`abortable` (it stays pending for the enclosing :func:`deferred`)."""


def _abort(signum, frame) -> None:
    _record(signum, frame)
    raise Interrupted


@contextlib.contextmanager
def abortable():
    """Inside :func:`deferred`, for work that may be dropped and redone later (a training's validation, which
    took minutes at interval 12): a signal that arrives in the block, or arrived before it, raises
    :class:`Interrupted` at once instead of waiting for the block to end. The signal stays pending, so the
    caller's checkpoint-and-stop path still runs; should the exception land where Python swallows it (a
    finaliser), the block runs to its end and the stop happens after it, as without this block."""
    if _pending:
        raise Interrupted
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, _abort) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def pending() -> bool:
    """Whether SIGINT or SIGTERM arrived inside :func:`deferred` and was not yet raised (for a caller that
    must save its state before it stops: a training's checkpoint)."""
    return bool(_pending)


def check() -> None:
    """Raise ``KeyboardInterrupt`` if SIGINT or SIGTERM arrived inside :func:`deferred`."""
    if _pending:
        _pending.clear()
        raise KeyboardInterrupt


def worker_init() -> None:
    """Initializer of worker processes: Ctrl-C and SIGTERM are the parent's to handle (a terminal or a job
    runner signals the whole process group; workers printed one traceback each, or died under the parent and
    broke its pool), and on Linux a worker is killed when its parent dies, so a SIGKILLed parent leaves no
    worker behind."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    die_with_parent(signal.SIGKILL)  # not Linux: workers end when their queue closes


def _raise_interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


@contextlib.contextmanager
def sigterm_as_interrupt():
    """Within the block SIGTERM raises ``KeyboardInterrupt`` like Ctrl-C (by default the process dies on the
    spot, its ``finally`` blocks unrun, so a run's temporary folder or a sweep's children were left behind).
    Every command's cleanup is written for ``KeyboardInterrupt``; :func:`deferred` blocks still defer both. The
    previous handler is restored after the block (a command called in-process leaves its caller as it was)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def die_with_parent(sig: int = signal.SIGTERM) -> None:
    """In a child process (a pool initializer): Linux sends it ``sig`` when the *thread* that started it dies
    (prepare's workers, started from its main thread, get SIGKILL; a sweep's jobs, started from pool threads,
    use a lifeline pipe instead: :func:`dwbench.sweep.jobs.start`). Elsewhere it does nothing."""
    try:
        import ctypes

        PR_SET_PDEATHSIG = 1
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, sig)
    except (OSError, AttributeError):
        pass
