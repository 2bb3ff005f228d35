"""Outputs never destroy what a command reads or a file dwbench did not write ("no self-destruction").

Every command that writes a file checks its output path against its inputs before it starts: an output that is
one of the inputs (``dwbench report RUN --out RUN/metrics.json``, ``prepare motion --out DIR/S11.npz``) is
refused with one line; and an existing file at the output is replaced only when it is a complete dwbench output
of the same kind (a store over a store), or when ``--overwrite`` says so.
"""

from __future__ import annotations

import errno
import os
import stat
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Callable, Iterable, Iterator

from .errors import DwbenchError, write_error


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


def _fsync(fd: int) -> None:
    """Flush ``fd`` to the disk; a character device or a pipe has nothing to flush (EINVAL), which is fine."""
    try:
        os.fsync(fd)
    except OSError as e:
        if e.errno not in (errno.EINVAL, errno.EROFS, errno.ENOTSUP):
            raise


@contextmanager
def written(path: str | os.PathLike, mode: str = "w", what: str = "the output",
            shown: str | os.PathLike | None = None) -> Iterator[IO]:
    """``open(path, mode)`` whose every failure is one line: leaving the block flushes, fsyncs and closes the
    file, checking each (a full disk shows at flush or close, not at ``write``). An ``OSError`` opening, writing,
    flushing or closing becomes :func:`dwbench.errors.write_error` (exit status 3 for a full disk, a file-size
    limit, a read-only or failing device) and the partial file is removed when it is a regular file.
    ``what`` names the output in the message ("the LaTeX tables"), ``shown`` the path it names (default
    ``path``: the final path where ``path`` is a temporary file beside it)."""
    p = Path(path)
    shown = p if shown is None else shown
    try:
        f = open(p, mode)
    except OSError as e:
        raise write_error(e, shown, what) from None
    ok = False
    try:
        yield f
        f.flush()
        _fsync(f.fileno())
        ok = True
    except OSError as e:
        raise write_error(e, shown, what) from None
    finally:
        try:
            f.close()
        except OSError as e:
            if ok:  # the last buffered bytes failed: the file is not whole
                ok = False
                _remove_partial(p)
                raise write_error(e, shown, what) from None
        if not ok:
            _remove_partial(p)


def _remove_partial(p: Path) -> None:
    try:
        if stat.S_ISREG(os.lstat(p).st_mode):
            os.unlink(p)
    except OSError:
        pass


def fsync_path(path: str | os.PathLike) -> None:
    """Put ``path``'s bytes (a file) or its renames (a folder) on the disk before anything depends on them; a
    failure raises :class:`OSError`."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_dir(folder: Path) -> None:
    """Make a rename in ``folder`` durable (a crash after it keeps the new name)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        _fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def publish(tmp: str | os.PathLike, final: str | os.PathLike, what: str = "the output") -> None:
    """Rename the complete file ``tmp`` over ``final`` (atomic: ``final`` holds the old file or the whole new
    one) and fsync the folder; a failure removes ``tmp`` and is one line, as in :func:`written`."""
    t, f = Path(tmp), Path(final)
    try:
        os.replace(t, f)
    except OSError as e:
        _remove_partial(t)
        raise write_error(e, f, what) from None
    _fsync_dir(f.parent)


def is_stream(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a character device or a pipe (``/dev/stdout``, ``/dev/full``, a FIFO): written in
    place, never replaced by a renamed file."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return False
    return stat.S_ISCHR(mode) or stat.S_ISFIFO(mode)


def write_output(path: str | os.PathLike, data: str | bytes, what: str = "the output") -> None:
    """Write ``data`` to ``path`` whole or not at all: into ``PATH.tmp-PID`` beside it, fsynced, then renamed
    over it (a device or pipe is written in place). A failed write is one line (:func:`written`), with exit
    status 3 for a full disk, and leaves ``path`` as it was."""
    p = Path(path)
    mode = "wb" if isinstance(data, bytes) else "w"
    if is_stream(p):
        with written(p, mode, what) as f:
            f.write(data)
        return
    tmp = p.with_name(f"{p.name}.tmp-{os.getpid()}")
    with written(tmp, mode, what, shown=p) as f:
        f.write(data)
    publish(tmp, p, what)


def file_locks():
    """The ``fcntl`` module (``flock``), or one line saying this platform lacks it: the locks that keep two
    writers of one output apart exist on POSIX systems (Linux, macOS), not on Windows."""
    try:
        import fcntl
    except ImportError:
        raise DwbenchError("this platform has no fcntl file locks, which dwbench needs to keep two writers of one "
                           "output apart; run it on Linux or macOS (or WSL)") from None
    return fcntl


@contextmanager
def output_lock(out: str | os.PathLike):
    """Hold an exclusive lock on ``out`` for the duration (a ``.<name>.lock`` file beside it, holding the PID).

    A second writer of the same output gets one line naming the holder's PID instead of interleaving its
    partial files with the first's; the lock file is removed on release (a kill -9 leaves it behind, unlocked,
    and the next writer takes it over).
    """
    fcntl = file_locks()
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
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, str(os.getpid()).encode(), 0)
        except OSError as e:  # a full disk shows here first, before any output is written
            raise write_error(e, o, "the output's lock file") from None
        yield
    finally:
        try:
            os.unlink(lock)
        except OSError:
            pass
        os.close(fd)
