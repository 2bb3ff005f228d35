"""Outputs never destroy what a command reads or a file dwbench did not write (issue 16, "no self-destruction").

Every command that writes a file checks its output path against its inputs before it starts: an output that is
one of the inputs (``dwbench report RUN --out RUN/metrics.json``, ``prepare motion --out DIR/S11.npz``) is
refused with one line; and an existing file at the output is replaced only when it is a complete dwbench output
of the same kind (a store over a store), or when ``--overwrite`` says so.
"""

from __future__ import annotations

import os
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
