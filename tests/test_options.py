"""Typed method and training options: declared once, coerced and checked in one place, listed by the CLI."""

from __future__ import annotations

import pytest
from click.testing import CliRunner

from dwbench.cli import cli
from dwbench.errors import DwbenchError
from dwbench.methods import METHODS, available, get_method
from dwbench.options import Option, check_options


@pytest.mark.parametrize("opt, value, want", [
    (Option(True, "b"), "off", False), (Option(True, "b"), "Yes", True), (Option(False, "b"), 1, True),
    (Option(3, "i"), "4", 4), (Option(3, "i"), 5.0, 5), (Option(0.5, "f"), "1e-3", 1e-3), (Option(0.5, "f"), 2, 2.0),
    (Option("a", "s", choices=("a", "b")), "b", "b"), (Option(None, "p"), "x.pt", "x.pt"),
    (Option(None, "n", type=int, minimum=2), "6", 6),
])
def test_values_are_coerced_to_the_declared_type(opt, value, want):
    got = check_options("m", {"k": opt}, {"k": value})["k"]
    assert got == want and type(got) is type(want)


@pytest.mark.parametrize("opt, value, says", [
    (Option(True, "b"), "maybe", "k='maybe' is not true or false"),
    (Option(True, "b"), 2, "k=2 is not true or false"),
    (Option(3, "i"), "abc", "k='abc' is not a whole number"),
    (Option(3, "i"), 2.5, "k=2.5 is not a whole number"),
    (Option(3, "i"), True, "is not a whole number"),
    (Option(3, "i", minimum=1), 0, "k=0 is not a whole number >= 1"),
    (Option(0.5, "f"), "nan", "k='nan' is not a number"),
    (Option(0.5, "f"), [1], "is not a number"),
    (Option("a", "s", choices=("a", "b")), "c", "k='c' is not one of a, b"),
    (Option("a", "s"), {"x": 1}, "is not text"),
])
def test_bad_values_name_the_option_and_what_it_accepts(opt, value, says):
    with pytest.raises(DwbenchError, match="m: option ") as e:
        check_options("m", {"k": opt}, {"k": value})
    assert says in str(e.value)


def test_unknown_option_lists_the_accepted_ones():
    with pytest.raises(DwbenchError, match=r"has no option 'x' \(accepted: a, b\)"):
        check_options("m", {"a": Option(1, ""), "b": Option(2, "")}, {"x": 3})


def test_every_method_declares_typed_options_with_help():
    for name in available():
        cls = METHODS[name]
        for spec in (cls.option_spec(), cls.train_option_spec()):
            for key, opt in spec.items():
                assert isinstance(opt, Option) and opt.help, (name, key)
                if opt.default is not None:  # the default is a value of the declared type
                    assert opt.coerce(opt.default) == opt.default, (name, key)
        assert cls.defaults == {k: o.default for k, o in cls.OPTIONS.items()}
        if cls.learned:
            assert cls.TRAIN_OPTIONS, f"{name} is learned but declares no training options"


def test_cli_option_errors_name_the_option(tmp_path):
    r = CliRunner().invoke(cli, ["run", "--store", str(tmp_path / "none.h5"), "--method", "densewarper",
                                 "--input", "full", "--option", "lam=abc", "--option", "ablation=fusion",
                                 "--out", str(tmp_path / "r")])
    assert r.exit_code == 2 and "lam='abc' is not a number" in r.output, r.output


def test_options_are_coerced_from_cli_strings():
    m = get_method("densewarper", ablation="fusion", weighted="on", batch="4", lam="0.25")
    assert m.options["weighted"] is True and m.options["batch"] == 4 and m.options["lam"] == 0.25
    assert get_method("triangulate", weighted="false").label == "Algebraic"


def test_options_command_lists_every_method():
    r = CliRunner().invoke(cli, ["options"])
    assert r.exit_code == 0
    for name in available():
        assert f"{name}: " in r.output
        for key in METHODS[name].option_spec():
            assert f"    {key} " in r.output, (name, key)
    r = CliRunner().invoke(cli, ["options", "densewarper"])
    assert "training options" in r.output and "group_stride" in r.output and "triangulate:" not in r.output
    r = CliRunner().invoke(cli, ["options", "nosuch"])
    assert r.exit_code == 2 and "unknown method 'nosuch'" in r.output


def test_joint_names_join_with_mmpose_by_name():
    """dwbench's h36m17 names carry mmpose's as aliases: a per-joint table of dwbench joins mmpose's by name."""
    import pandas as pd

    from dwbench.data.specs import skeleton

    sk = skeleton("h36m17")
    mm = sk.names_in("mmpose")
    assert mm[0] == "root" and mm[3] == "right_foot" and mm[9] == "neck_base" and len(set(mm)) == sk.n_joints
    ours = pd.DataFrame({"joint": list(sk.names), "mpjpe_mm": range(sk.n_joints)})
    theirs = pd.DataFrame({"keypoint": list(reversed(mm)), "mmpose_id": list(reversed(range(sk.n_joints)))})
    joined = ours.assign(keypoint=ours.joint.map(sk.rename("mmpose"))).merge(theirs, on="keypoint")
    assert len(joined) == sk.n_joints and (joined.mpjpe_mm == joined.mmpose_id).all()
    with pytest.raises(DwbenchError, match="no 'openpose' names"):
        sk.names_in("openpose")


def test_renamed_run_option_is_refused_with_a_pointer(tmp_path):
    """`--output` (capture | every-frame) became `--score-at`: the old spelling names the new one, in the CLI,
    the Python API and a sweep cell, and nothing is written."""
    from dwbench.run_spec import RunSpec
    from dwbench.runner import run
    from dwbench.sweep.plan import _split_cell

    for argv in (["run", "--store", "x.h5", "--method", "triangulate", "--output", "capture", "--out",
                  str(tmp_path / "o")], ["schedule", "interleaved", "--output", "every-frame"]):
        r = CliRunner().invoke(cli, argv)
        assert r.exit_code == 2 and "--output was renamed --score-at" in r.output, r.output
    assert not (tmp_path / "o").exists()
    with pytest.raises(DwbenchError, match="'output' was renamed 'score_at'"):
        run("x.h5", "triangulate", out=tmp_path / "o", output="capture")
    with pytest.raises(DwbenchError, match="'output' was renamed 'score_at'"):
        _split_cell({"method": "triangulate", "output": "capture"})
    with pytest.raises(DwbenchError, match="has no option 'intervl'"):
        RunSpec.from_fields(intervl=6)
    assert RunSpec.from_fields(score_at="every-frame").score_at == "every-frame"
