"""Outputs never destroy what a command reads or a file dwbench did not write (issue 16, "no self-destruction").

Every command that writes a file checks its output path against its inputs before it starts: an output that is
one of the inputs (``dwbench report RUN --out RUN/metrics.json``, ``prepare motion --out DIR/S11.npz``) is
refused with one line; and an existing file at the output is replaced only when it is a complete dwbench output
of the same kind (a store over a store), or when ``--overwrite`` says so.
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterable

from .errors import DwbenchError


def _same(a: Path, b: Path) -> bool:
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def refuse_own_input(out: str | os.PathLike, inputs: Iterable[str | os.PathLike], what: str = "--out") -> None:
    """Raise if ``out`` is (the same file as, or resolves to) one of ``inputs``."""
    o = Path(out)
    for i in inputs:
        p = Path(i)
        if o.resolve() == p.resolve() or _same(o, p):
            raise DwbenchError(f"{what} is one of this command's inputs: writing it would destroy what is read; "
                               f"choose another {what}", o)


def refuse_foreign_file(out: str | os.PathLike, is_ours: Callable[[Path], bool], kind: str,
                        overwrite: bool = False) -> None:
    """Raise if a file exists at ``out`` that ``is_ours`` does not recognise as a complete ``kind``, unless
    ``overwrite``."""
    o = Path(out)
    if overwrite or not o.exists():
        return
    if o.is_dir():
        raise DwbenchError(f"is a folder; the output is a {kind} file", o)
    if not is_ours(o):
        raise DwbenchError(f"exists and is not a dwbench {kind}; remove it, choose another --out, or pass "
                           f"--overwrite", o)


@contextmanager
def output_lock(out: str | os.PathLike):
    """Hold an exclusive lock on ``out`` for the duration (a ``.<name>.lock`` file beside it, holding the PID).

    A second writer of the same output gets one line naming the holder's PID instead of interleaving its
    partial files with the first's; the lock file is removed on release (a kill -9 leaves it behind, unlocked,
    and the next writer takes it over).
    """
    import fcntl

    o = Path(out)
    lock = o.with_name(f".{o.name}.lock")
    if not o.parent.is_dir():
        raise DwbenchError("output folder does not exist", o.parent)
    while True:
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as e:
            raise DwbenchError(f"cannot create the output's lock file: {e.strerror}", lock) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "another process"
            os.close(fd)
            raise DwbenchError(f"is being written by process {holder}; wait for it to finish (or stop it), "
                               f"then rerun", o) from None
        try:  # the file we locked may have been removed by its last holder: lock the one at the path
            same = os.fstat(fd).st_ino == os.stat(lock).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        yield
    finally:
        try:
            os.unlink(lock)
        except OSError:
            pass
        os.close(fd)
