"""RunSpec: the schedule and scoring settings of a run, defined once and used by the CLI, runner and sweep."""

from __future__ import annotations

import dataclasses
import inspect

import pytest

from dwbench import runner, sweep
from dwbench.cli import cli
from dwbench.cli_options import cli_flags, flag
from dwbench.errors import DwbenchError
from dwbench.run_spec import RunSpec


def test_one_definition_flows_to_cli_runner_and_sweep():
    fields = {f.name: f.default for f in dataclasses.fields(RunSpec)}
    assert sweep.RUN_DEFAULTS == fields and set(sweep.RUN_OPTIONS) == set(fields)
    # the runner takes the spec (or its fields as keywords): no second list of the fields in its signature
    params = set(inspect.signature(runner.run).parameters)
    assert not params & set(fields) and "spec" in params
    # `dwbench run`'s options: one per field, with the field's default
    by_flag = cli_flags(cli.commands["run"])
    for name, default in fields.items():
        assert by_flag[flag(name)].default == default, name


@pytest.mark.parametrize("kw, kind", [({}, "full"), ({"input": "sparse"}, "interleaved"),
                                      ({"input": "sparse", "window": 6}, "nonuniform"), ({"input": "sync"}, "sync")])
def test_kind_of_each_regime(kw, kind):
    assert RunSpec(**kw).kind == kind


@pytest.mark.parametrize("kw, says", [({"interval": 0}, "interval=0 is not a whole number >= 1"),
                                      ({"input": "dense"}, "input='dense' is not one of full, sparse, sync"),
                                      ({"window": 6}, "--window applies to --input sparse only"),
                                      ({"drop": 1.0}, "drop=1.0 is not a number >= 0 and < 1"),
                                      ({"eval_stride": 2.5}, "eval_stride=2.5 is not a whole number")])
def test_bad_values_are_refused_by_name(kw, says):
    with pytest.raises(DwbenchError) as e:
        RunSpec(**kw)
    assert says in str(e.value)


def test_values_are_coerced_and_the_spec_is_frozen():
    s = RunSpec(input="sparse", interval="6", jitter_ms=0)
    assert s.interval == 6 and isinstance(s.jitter_ms, float)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.interval = 1
    sched = s.schedule(96, 4, 50.0)
    assert sched.kind == "interleaved" and sched.interval == 6


def test_run_refuses_a_spec_and_fields_together(tmp_path):
    with pytest.raises(DwbenchError, match="not both"):
        runner.run(tmp_path / "s.h5", "triangulate", out=tmp_path / "r", spec=RunSpec(), interval=2)
