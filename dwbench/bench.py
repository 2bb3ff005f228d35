"""``dwbench bench``: run every script of ``benchmarks/`` and gather their JSON into one summary.

Each benchmark script prints one JSON object on stdout (ratios measured side by side in one run); it runs here
as a subprocess (``--quick`` passed through), so a crashing or hanging script is reported, not fatal.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

from .errors import DwbenchError


def default_benchmarks_dir() -> Path:
    """``benchmarks/`` of the source tree (beside the ``dwbench`` package)."""
    return Path(__file__).resolve().parent.parent / "benchmarks"


def machine() -> dict:
    """What the numbers were measured on: CPU count, platform, Python, torch/numpy versions, torch threads."""
    import numpy
    import torch

    return {"cpu_count": os.cpu_count(), "platform": platform.platform(), "processor": platform.processor(),
            "python": platform.python_version(), "torch": torch.__version__, "numpy": numpy.__version__,
            "torch_threads": torch.get_num_threads()}


def _last_json(text: str):
    """The JSON object a script printed: the whole stdout, else its last line that parses."""
    try:
        return json.loads(text)
    except ValueError:
        pass
    for line in reversed(text.strip().splitlines()):
        try:
            return json.loads(line)
        except ValueError:
            continue
    raise ValueError("no JSON object on stdout")


def run_benchmark(script: Path, *, quick: bool = False, timeout_s: float | None = None) -> dict:
    """Run one benchmark script; ``{"result": <its JSON>, "seconds": s}`` or ``{"error": "...", "seconds": s}``."""
    cmd = [sys.executable, str(script)] + (["--quick"] if quick else [])
    t0 = time.perf_counter()
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, cwd=script.parent.parent)
    except subprocess.TimeoutExpired:
        return {"error": f"timed out after {timeout_s:g} s", "seconds": time.perf_counter() - t0}
    seconds = round(time.perf_counter() - t0, 3)
    if p.returncode != 0:
        tail = [ln for ln in p.stderr.strip().splitlines() if ln.strip()]
        return {"error": f"exit status {p.returncode}: {tail[-1] if tail else 'no message'}", "seconds": seconds}
    try:
        return {"result": _last_json(p.stdout), "seconds": seconds}
    except ValueError as e:
        return {"error": str(e), "seconds": seconds}


def run_benchmarks(benchmarks_dir: str | os.PathLike | None = None, *, quick: bool = False,
                   only: list[str] | None = None, timeout_s: float | None = None, progress: bool = False) -> dict:
    """Every ``*.py`` of ``benchmarks_dir`` (sorted; ``only`` keeps those stems), one after the other
    (``progress``: a bar over the scripts, on stderr).

    Returns:
        ``{"quick": bool, "machine": machine(), "benchmarks": {stem: run_benchmark(...)}}``.
    """
    d = Path(benchmarks_dir) if benchmarks_dir else default_benchmarks_dir()
    if not d.is_dir() and not benchmarks_dir:
        # an installed package (site-packages) has no benchmarks/ beside it: they ship with the source tree
        raise DwbenchError(f"no benchmarks/ folder beside the dwbench package (at {d}); pass --benchmarks-dir "
                           f"with the benchmarks/ folder of a dwbench source tree")
    if not d.is_dir():
        raise DwbenchError("benchmarks folder not found", d)
    scripts = sorted(p for p in d.glob("*.py") if not p.name.startswith("_"))
    if only:
        missing = sorted(set(only) - {p.stem for p in scripts})
        if missing:
            raise DwbenchError(f"no benchmark {missing[0]!r} (have: {', '.join(p.stem for p in scripts)})", d)
        scripts = [p for p in scripts if p.stem in only]
    if not scripts:
        raise DwbenchError("no benchmark script (*.py) here", d)
    from .console import progress_bar

    results = {}
    with progress_bar(progress, "scripts", transient=True) as bar:
        task = bar.add_task("bench", total=len(scripts))
        for p in scripts:
            bar.update(task, description=f"bench {p.stem}")
            results[p.stem] = run_benchmark(p, quick=quick, timeout_s=timeout_s)
            bar.advance(task)
    return {"quick": quick, "machine": machine(), "benchmarks": results}
