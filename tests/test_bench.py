"""dwbench.bench: every benchmark script run as a subprocess, one JSON summary."""

from __future__ import annotations

import json

import pytest

from dwbench.cli import main
from dwbench.errors import DwbenchError

GOOD = """import json, sys
print("warming up")
print(json.dumps({"quick": "--quick" in sys.argv, "ratio": 2.5}))
"""
BAD = "import sys\nsys.stderr.write('boom: no data\\n')\nsys.exit(3)\n"
SILENT = "print('no json here')\n"


def test_bench_quick_summary(tmp_path, capsys):
    for name, text in {"good.py": GOOD, "bad.py": BAD, "silent.py": SILENT}.items():
        (tmp_path / name).write_text(text)
    with pytest.raises(SystemExit) as e:
        main(["bench", "--quick", "--benchmarks-dir", str(tmp_path)])
    assert e.value.code == 0
    out = json.loads(capsys.readouterr().out)
    assert out["quick"] is True and set(out["benchmarks"]) == {"good", "bad", "silent"}
    assert out["benchmarks"]["good"]["result"] == {"quick": True, "ratio": 2.5}
    assert out["benchmarks"]["bad"]["error"] == "exit status 3: boom: no data"
    assert "no JSON" in out["benchmarks"]["silent"]["error"]
    import os

    import torch
    m = out["machine"]
    assert m["cpu_count"] == os.cpu_count() and m["torch"] == torch.__version__ and m["torch_threads"] >= 1


def test_bench_errors(tmp_path):
    from dwbench.bench import run_benchmarks

    with pytest.raises(DwbenchError, match="no benchmark script"):
        run_benchmarks(tmp_path)
    (tmp_path / "a.py").write_text(GOOD)
    with pytest.raises(DwbenchError, match="no benchmark 'b'"):
        run_benchmarks(tmp_path, only=["b"])
    assert run_benchmarks(tmp_path, only=["a"])["benchmarks"]["a"]["result"]["quick"] is False
