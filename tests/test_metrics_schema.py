"""metrics.json has a schema_version and a JSON Schema (data_specs/metrics.schema.json) it always matches."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from conftest import metrics_validator
from dwbench.data.prepare import prepare_sample


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    return prepare_sample(tmp_path_factory.mktemp("ms") / "s.h5", sources=["gt"], max_frames=32, quiet=True)


@pytest.mark.parametrize("argv", [["--method", "triangulate", "--input", "sparse", "--interval", "2"],
                                  ["--method", "interp-slerp", "--input", "sync"],
                                  ["--method", "densewarper", "--input", "full", "--option", "ablation=none"]])
def test_cli_runs_write_metrics_that_match_the_schema(store, tmp_path, argv):
    out = tmp_path / "r"
    subprocess.run([sys.executable, "-m", "dwbench.cli", "run", "--store", str(store), *argv, "--quiet",
                    "--out", str(out)], check=True, capture_output=True)
    m = json.loads((out / "metrics.json").read_text())
    assert m["schema_version"] == 1
    errors = list(metrics_validator().iter_errors(m))
    assert not errors, errors[0].message


def test_the_schema_refuses_what_it_should():
    v = metrics_validator()
    assert list(v.iter_errors({"schema_version": 2}))
    assert any("'per_action' is a required property" in e.message
               for e in v.iter_errors({"mpjpe_mm": {"avg": 1.0, "all": 1.0}}))
