"""Shared test fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest

SHARED = Path(__file__).resolve().parents[1].parent / "shared"


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """``../shared`` (real motion, fixtures, specs); tests that need it skip where it is absent."""
    if not SHARED.is_dir():
        pytest.skip("../shared is not available")
    return SHARED


@pytest.fixture(scope="session")
def motion_dir(shared_dir) -> Path:
    d = shared_dir / "data" / "h36m_motion"
    if not (d / "S9.npz").exists():
        pytest.skip("../shared/data/h36m_motion is not available")
    return d


@pytest.fixture
def one_torch_thread():
    """Tiny networks: a second torch thread only adds contention on a shared 2-core machine."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def metrics_validator():
    """A JSON Schema validator of data_specs/metrics.schema.json (the file users read)."""
    import json

    import jsonschema

    schema = json.loads((Path(__file__).resolve().parents[1] / "data_specs" / "metrics.schema.json").read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


@pytest.fixture(autouse=True)
def every_metrics_json_matches_its_schema(monkeypatch):
    """Every metrics.json a run writes in this process during the tests is validated against the schema when it
    is written (runs started as subprocesses are covered by test_metrics_schema.py)."""
    import json

    from dwbench import runner

    validator = metrics_validator()
    original = runner._run_into

    def checked(tmp, *args, **kwargs):
        result = original(tmp, *args, **kwargs)
        errors = sorted(validator.iter_errors(json.loads((tmp / "metrics.json").read_text())), key=str)
        assert not errors, f"metrics.json does not match data_specs/metrics.schema.json: {errors[0].message} " \
                           f"at {list(errors[0].absolute_path)}"
        return result

    monkeypatch.setattr(runner, "_run_into", checked)
