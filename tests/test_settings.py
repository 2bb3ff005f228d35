"""Every setting is declared once: the CLI flags, `dwbench options`, sweeps and docs/settings.md come from the specs."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

from dwbench.cli import cli
from dwbench.cli_options import cli_flags, flag, settings
from dwbench.data.prepare_spec import PrepareSpec
from dwbench.errors import DwbenchError
from dwbench.options import Option
from dwbench.run_spec import RunSpec
from dwbench.settings_reference import markdown, spec_settings
from dwbench.train_config import TRAIN_FIELDS, TrainConfig

ROOT = Path(__file__).resolve().parents[1]
PREPARE_FLAGS = {"crop_size": "--crop", "sources": "--source"}
#: (command path, spec options, the settings it takes, its flag spellings, whether defaults are decided elsewhere)
SURFACES = [
    (("run",), RunSpec.options(), None, {}, False),
    (("schedule",), RunSpec.options(), ("interval", "window", "seed", "jitter_ms", "drop", "score_at"), {}, False),
    (("train",), TrainConfig.options(), None, {}, True),
    (("train",), RunSpec.options(), ("source", "input", "interval"), {}, True),
] + [(("prepare", c), PrepareSpec.options(), None, PREPARE_FLAGS, False)
     for c in ("sample", "motion", "h36m", "3dhp", "custom")]


def _command(path):
    cmd = cli
    for name in path:
        cmd = cmd.commands[name]
    return cmd


def _probes(o: Option) -> list:
    """Values on both sides of each bound (and a bad choice) that the option's checks must agree on."""
    if o.choices:
        return [*o.choices, "no-such-choice"]
    if o.kind is int:
        return [b + d for b in (o.minimum, o.maximum) if b is not None for d in (-1, 0, 1)] + [
            b + d for b in (o.above, o.below) if b is not None for d in (-1, 0, 1)] + ["2.5", "x"]
    if o.kind is float:
        return [b + d for b in (o.minimum, o.maximum, o.above, o.below) if b is not None
                for d in (-1e-6, 0.0, 1e-6)] + ["nan", "inf", "x"]
    return []


@pytest.mark.parametrize("path, declared, only, names, optional", SURFACES,
                         ids=[" ".join(s[0]) + (f"[{s[2][0]}..]" if s[2] else "") for s in SURFACES])
def test_each_command_takes_each_setting_as_the_spec_declares_it(path, declared, only, names, optional):
    flags = cli_flags(_command(path))
    for name in only or declared:
        o = declared[name]
        p = flags[names.get(name, flag(name))]
        assert o.help[1:] in p.help, name              # the spec's help, not a second text
        if not optional and not o.many:
            assert p.default == o.default, name
        if optional:
            assert p.default is None and "the method's" in p.help, name
        assert p.multiple == o.many, name
        item = dataclasses.replace(o, many=False, default=None) if o.many else o  # a repeatable flag: one item
        for value in _probes(o):
            try:
                item.coerce(value)
                spec_ok = True
            except ValueError:
                spec_ok = False
            try:
                p.type.convert(str(value), p, None)
                cli_ok = True
            except click.BadParameter:
                cli_ok = False
            assert cli_ok == spec_ok, (name, value)


def test_options_lists_every_setting_and_docs_are_generated():
    out = CliRunner().invoke(cli, ["options"])
    assert out.exit_code == 0, out.output
    for _, _, opts, names in spec_settings():
        for name, o in opts.items():
            assert f"  {names.get(name, flag(name))} " in out.output and o.help in out.output, name
    # the checked-in reference is the generator's output (regenerate: dwbench options --markdown > docs/settings.md)
    assert (ROOT / "docs" / "settings.md").read_text() == markdown()
    md = CliRunner().invoke(cli, ["options", "--markdown"])
    assert md.exit_code == 0 and md.output == markdown()


def test_a_new_setting_is_one_declaration():
    declared = {"alpha": Option(3, "an example", minimum=1), "mode": Option("a", "another", choices=("a", "b")),
                "steps": Option([], "a list", type=int, many=True, minimum=0)}
    seen = {}

    @click.command()
    @settings(declared, into="cfg")
    def cmd(cfg):
        seen.update(cfg)

    r = CliRunner()
    assert r.invoke(cmd, ["--alpha", "5", "--mode", "b", "--steps", "2", "--steps", "4"]).exit_code == 0
    assert seen == {"alpha": 5, "mode": "b", "steps": [2, 4]}
    assert r.invoke(cmd, []).exit_code == 0 and seen == {"alpha": 3, "mode": "a", "steps": []}
    bad = r.invoke(cmd, ["--alpha", "0"])
    assert bad.exit_code == 2 and "--alpha" in bad.output


def test_train_flags_reach_the_training_config(monkeypatch):
    import dwbench.methods as methods

    got = {}
    monkeypatch.setattr(methods, "train_method", lambda name, store, out, **kw: got.update(kw) or {"log": []})
    r = CliRunner().invoke(cli, ["train", "--method", "adafuse", "--store", "x.h5", "--out", "o", "--lr", "0.01",
                                 "--checkpoint-every", "7", "--lr-milestones", "2", "--lr-milestones", "3",
                                 "--input", "sparse", "--interval", "6"])
    assert r.exit_code == 0, r.output
    assert {k: got[k] for k in ("lr", "checkpoint_every", "lr_milestones")} == {
        "lr": 0.01, "checkpoint_every": 7, "lr_milestones": [2, 3]}
    assert got["options"]["input"] == "sparse" and got["options"]["interval"] == 6
    assert "epochs" not in got and "source" not in got["options"]   # left to the method's defaults


def test_training_settings_are_checked_in_python_and_sweeps(tmp_path):
    from dwbench.methods import train_method
    from dwbench.sweep.plan import plan_sweep

    assert set(TRAIN_FIELDS) == set(TrainConfig.options())
    with pytest.raises(DwbenchError, match="lr=-1 is not a number > 0"):
        train_method("adafuse", tmp_path / "none.h5", tmp_path / "o", lr=-1)
    with pytest.raises(DwbenchError, match="no setting 'learning_rate'"):
        train_method("adafuse", tmp_path / "none.h5", tmp_path / "o", learning_rate=1e-3)
    store = tmp_path / "s.h5"
    store.write_bytes(b"")
    config = {"store": str(store), "grid": {"method": ["interp-mcc"], "input": ["sync"]},
              "train": {"checkpoint_every": 0}}
    with pytest.raises(DwbenchError, match="checkpoint_every=0 is not a whole number >= 1"):
        plan_sweep(config, tmp_path / "sweep")


def test_prepare_spec_is_the_store_writers_default():
    import inspect

    from dwbench.data.prepare import build_store

    params = inspect.signature(build_store).parameters
    spec = PrepareSpec()
    for name in ("heatmaps", "heatmap_size", "crop_size", "crop_from", "sigma", "truncate", "seed"):
        assert params[name].default == getattr(spec, name), name
    assert PrepareSpec(truncate="none").truncate is None and PrepareSpec(truncate=None).truncate is None
    with pytest.raises(DwbenchError, match="heatmap_size=2 is not a whole number >= 4"):
        PrepareSpec(heatmap_size=2)
