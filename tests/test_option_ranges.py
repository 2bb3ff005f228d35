"""Numeric options have declared ranges: a value outside one is one line, exit 2, nothing written."""

from __future__ import annotations

import subprocess
import sys

import pytest

BAD = [
    ["prepare", "sample", "--sigma", "0"], ["prepare", "sample", "--sigma", "-1"],
    ["prepare", "sample", "--sigma", "nan"],
    ["prepare", "sample", "--heatmap-size", "100000"], ["prepare", "sample", "--jobs", str(2 ** 70)],
    ["prepare", "sample", "--max-frames", "0"], ["prepare", "sample", "--max-frames", "-3"],
    ["prepare", "sample", "--seed", "-1"],
    ["run", "--store", "S", "--method", "triangulate", "--eval-stride", str(2 ** 70)],
    ["run", "--store", "S", "--method", "triangulate", "--eval-stride", "0"],
    ["run", "--store", "S", "--method", "triangulate", "--drop", "1.5"],
    ["run", "--store", "S", "--method", "triangulate", "--jitter-ms", "inf"],
    ["train", "--method", "interp-mcc", "--store", "S", "--batch-size", "0"],
    ["train", "--method", "interp-mcc", "--store", "S", "--batch-size", "-1"],
    ["train", "--method", "interp-mcc", "--store", "S", "--epochs", "-2"],
    ["train", "--method", "interp-mcc", "--store", "S", "--lr", "nan"],
]


@pytest.mark.parametrize("argv", BAD, ids=lambda a: " ".join(a[:2] + a[-2:]))
def test_out_of_range_option_is_one_line_and_exit_2(argv, tmp_path):
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "dwbench.cli", *argv, "--out", str(out)], capture_output=True,
                       text=True, cwd=tmp_path, timeout=120)
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dwbench: error:") and "Traceback" not in r.stderr, r.stderr
    bad_option = next(a for a in reversed(argv) if a.startswith("--"))
    assert bad_option in lines[0], lines[0]          # refused for the value, naming the option
    assert not out.exists()


def test_schedule_views_range():
    r = subprocess.run([sys.executable, "-m", "dwbench.cli", "schedule", "interleaved", "--views", "1"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "--views" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
