"""The CLI surface: every command listed with a summary, every --help ending with an example."""

from __future__ import annotations

import pytest
from click.testing import CliRunner

from dwbench.cli import cli


def _commands(group, prefix=()):
    for name, cmd in group.commands.items():
        yield prefix + (name,)
        if hasattr(cmd, "commands"):
            yield from _commands(cmd, prefix + (name,))


def test_top_level_help_lists_every_command():
    out = CliRunner().invoke(cli, ["--help"]).output
    for name in cli.commands:
        assert f"  {name} " in out


@pytest.mark.parametrize("path", list(_commands(cli)), ids=lambda p: " ".join(p))
def test_help_ends_with_an_example(path):
    r = CliRunner().invoke(cli, [*path, "--help"])
    assert r.exit_code == 0
    tail = r.output.strip().splitlines()[-8:]
    assert any(line.strip().startswith("dwbench ") for line in tail), r.output


def test_run_quiet_draws_no_progress_bar(tmp_path):
    from dwbench.data.prepare import prepare_sample

    store = prepare_sample(tmp_path / "s.h5", max_frames=20, quiet=True, jobs=1)
    r = CliRunner().invoke(cli, ["run", "--store", str(store), "--method", "triangulate", "--input", "sparse",
                                 "--out", str(tmp_path / "r"), "--quiet"])
    assert r.exit_code == 0, r.output
    assert r.output.count("\n") == 1 and "MPJPE" in r.output     # the one summary line, nothing else
    assert "(Sparse, interval 1)" in r.output
    r = CliRunner().invoke(cli, ["run", "--store", str(store), "--method", "triangulate", "--input", "sparse",
                                 "--window", "6", "--out", str(tmp_path / "w"), "--quiet"])
    assert r.exit_code == 0, r.output
    assert "(Sparse, window 6)" in r.output                      # a non-uniform run says its window


def test_every_command_that_draws_a_bar_takes_quiet():
    """prepare, run, train, sweep, reproduce, demo, report (--plots) and bench draw progress bars on stderr."""
    import click

    from dwbench.cli import cli

    def params(cmd):
        return {p.name for p in cmd.params}

    group = cli.commands["prepare"]
    assert isinstance(group, click.Group)
    for name, cmd in group.commands.items():
        assert "quiet" in params(cmd), f"prepare {name}"
    for name in ("run", "train", "sweep", "reproduce", "demo", "report", "bench"):
        assert "quiet" in params(cli.commands[name]), name
