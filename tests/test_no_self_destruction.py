"""No command writes over one of its own inputs, or over a file it did not create without --overwrite."""

from __future__ import annotations

import shutil

from click.testing import CliRunner

from dwbench.cli import cli


def _invoke(argv):
    return CliRunner().invoke(cli, argv)


def test_report_refuses_to_write_over_the_run_it_reads(tmp_path):
    store, run = tmp_path / "s.h5", tmp_path / "run"
    assert _invoke(["prepare", "sample", "--max-frames", "16", "--quiet", "--out", str(store)]).exit_code == 0
    r = _invoke(["run", "--store", str(store), "--method", "triangulate", "--quiet", "--out", str(run)])
    assert r.exit_code == 0
    before = (run / "metrics.json").read_bytes()
    r = _invoke(["report", str(run), "--out", str(run / "metrics.json")])
    assert r.exit_code == 2 and "one of this command's inputs" in r.output
    assert (run / "metrics.json").read_bytes() == before
    r = _invoke(["report", str(run), "--out", str(tmp_path / "table.md")])  # elsewhere is fine
    assert r.exit_code == 0 and (tmp_path / "table.md").read_text().strip()


def test_prepare_refuses_its_own_input_and_foreign_files(tmp_path, motion_dir):
    d = tmp_path / "motion"
    d.mkdir()
    shutil.copy(motion_dir / "S9.npz", d / "S9.npz")
    before = (d / "S9.npz").read_bytes()
    for extra in ([], ["--overwrite"]):  # an input is never replaced, even with --overwrite
        r = _invoke(["prepare", "motion", "--motion-dir", str(d), "--subjects", "S9", "--max-frames", "8",
                     "--quiet", "--out", str(d / "S9.npz"), *extra])
        assert r.exit_code == 2 and "one of this command's inputs" in r.output, r.output
    assert (d / "S9.npz").read_bytes() == before
    notes = tmp_path / "notes.h5"
    notes.write_text("my notes")
    r = _invoke(["prepare", "sample", "--max-frames", "8", "--quiet", "--out", str(notes)])
    assert r.exit_code == 2 and "is not a dwbench store" in r.output and notes.read_text() == "my notes"
    r = _invoke(["prepare", "sample", "--max-frames", "8", "--quiet", "--out", str(notes), "--overwrite"])
    assert r.exit_code == 0
    r = _invoke(["prepare", "sample", "--max-frames", "8", "--quiet", "--out", str(notes)])  # a store: replaced
    assert r.exit_code == 0
    from dwbench.data.store import is_store_file

    assert is_store_file(notes)
