"""Provenance records: what produced an output, so every number can be traced back.

Every store, run folder and checkpoint carries :func:`provenance` as JSON.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import platform
import subprocess
import sys
from pathlib import Path
from typing import Any, Iterable

from . import __version__
from .errors import DwbenchError


@functools.lru_cache(maxsize=1)
def git_hash() -> str:
    """The git commit of the dwbench source tree (``+dirty`` if modified), or ``unknown``."""
    root = Path(__file__).resolve().parent.parent
    try:
        out = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True,
                             text=True, timeout=5)
        if out.returncode != 0:
            return "unknown"
        head = out.stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5).stdout.strip()
        return head + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


# data_specs files that only steer which cells a sweep runs or how a report looks: not part of what a cell computes
_NOT_CODE = {"reproduce.yaml", "paper_results.yaml"}


@functools.lru_cache(maxsize=1)
def code_hash() -> str:
    """Hash of what computes results: every ``.py`` and ``.c`` file of the dwbench package (the compiled kernels'
    sources are code too) and its resources (data specs, the embedded sample), by relative path and content.
    Unlike :func:`git_hash` it does not change when only the README, the tests or the changelog do, so a sweep
    keeps its finished cells across such commits."""
    pkg = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for p in code_files():
        h.update(str(p.relative_to(pkg)).encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def code_files() -> list[Path]:
    """The files :func:`code_hash` reads, in its order."""
    pkg = Path(__file__).resolve().parent
    files = sorted(p for ext in ("*.py", "*.c") for p in pkg.rglob(ext) if "__pycache__" not in p.parts)
    # resources/data_specs is a link to the repository's data_specs/: walk through it
    for folder, _, names in sorted(os.walk(pkg / "resources", followlinks=True)):
        files += sorted(Path(folder) / n for n in names if n not in _NOT_CODE)
    return files


def file_hash(path: str | os.PathLike, algo: str = "sha256", chunk: int = 1 << 20) -> str:
    """Hex digest of a file's bytes (``sha256:...``)."""
    h = hashlib.new(algo)
    try:
        with open(path, "rb") as f:
            while True:
                block = f.read(chunk)
                if not block:
                    break
                h.update(block)
    except OSError as e:
        raise DwbenchError(f"cannot read the input file: {e.strerror}", path) from None
    return f"{algo}:{h.hexdigest()}"


def config_hash(config: Any) -> str:
    """Stable short hash of a JSON-serialisable configuration."""
    blob = json.dumps(config, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def provenance(config: dict | None = None, seed: int | None = None,
               inputs: Iterable[str | os.PathLike] = (), command: list[str] | None = None) -> dict:
    """A provenance record.

    Args:
        config: the options that produced the output.
        seed: the random seed used (``None`` if nothing random).
        inputs: input files; each is hashed.
        command: the command line (defaults to ``sys.argv``).

    Returns:
        dict with ``tool``, ``version``, ``git``, ``command``, ``config``, ``seed``, ``inputs``
        (path -> hash), ``python``, ``platform``.
    """
    return {
        "tool": "dwbench",
        "version": __version__,
        "git": git_hash(),
        "command": list(sys.argv if command is None else command),
        "config": config or {},
        "seed": seed,
        "inputs": {os.fspath(p): file_hash(p) for p in inputs},
        "python": platform.python_version(),
        "platform": platform.platform(),
    }
