"""Every case of the bad-input corpus (``tests/bad_inputs/corpus.py``) through the CLI: exit status 2 (3 for a
fault of the machine, such as a full disk), one line on stderr naming the file and the problem, no traceback,
nothing at the output path."""

from __future__ import annotations

import subprocess
import sys

import pytest

from bad_inputs.corpus import CASES, Unavailable, build_context
from dwbench.cli import main

# A few cases also go through a real process: the console entry point, not only main().
SUBPROCESS_CASES = ("truncated_store_run", "vp3d_without_positions_3d", "schedule_interval_zero")


@pytest.fixture(scope="module")
def ctx(tmp_path_factory):
    return build_context(tmp_path_factory.mktemp("good"))


def _make(name, tmp_path, ctx):
    try:
        return CASES[name](tmp_path, ctx)
    except Unavailable as e:
        pytest.skip(str(e))


def _check(c, code, err):
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == c.status, f"exit status {code}, stderr: {err!r}"
    assert "Traceback" not in err, err
    assert len(lines) == 1, f"{len(lines)} stderr lines: {err!r}"
    missing = [e for e in c.expect if e.lower() not in lines[0].lower()]
    assert not missing, f"{missing} not in {lines[0]!r}"
    if c.out is not None:
        assert not c.out.exists(), f"{c.out} was written"
        siblings = [p.name for p in c.out.parent.glob(c.out.name + "*")] if c.out.parent.exists() else []
        assert siblings == [], f"left beside the output: {siblings}"
    for p in c.extra_absent:
        assert not p.exists(), p


def test_corpus_covers_every_command(tmp_path, ctx):
    assert len(CASES) >= 30
    commands = set()
    for name, fn in CASES.items():
        (tmp_path / name).mkdir()
        try:
            c = fn(tmp_path / name, ctx)
        except Unavailable:
            continue
        commands.add(c.argv[0])
        if c.cleanup:
            c.cleanup()
    assert commands == {"inspect", "schedule", "prepare", "run", "train", "report", "sweep"}


@pytest.mark.parametrize("name", sorted(CASES))
def test_bad_input(name, tmp_path, ctx, capsys):
    c = _make(name, tmp_path, ctx)
    capsys.readouterr()
    try:
        with pytest.raises(SystemExit) as e:
            main(c.argv)
        _check(c, e.value.code, capsys.readouterr().err)
    finally:
        if c.cleanup:
            c.cleanup()


@pytest.mark.parametrize("name", SUBPROCESS_CASES)
def test_bad_input_subprocess(name, tmp_path, ctx):
    c = _make(name, tmp_path, ctx)
    try:
        r = subprocess.run([sys.executable, "-m", "dwbench.cli", *c.argv], capture_output=True, text=True,
                           timeout=120)
        _check(c, r.returncode, r.stderr)
    finally:
        if c.cleanup:
            c.cleanup()
