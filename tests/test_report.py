"""dwbench.report: tables from fake run folders, renderers, --paper deltas, refusals, figures, the CLI."""

from __future__ import annotations

import io
import json
import re
import shutil
import subprocess

import numpy as np
import pandas as pd
import pytest

from dwbench.data.specs import action_short, actions
from dwbench.errors import DwbenchError
from dwbench.report import build_table, render, write_plots
from dwbench.report.paper import paper_results

ACTIONS = actions()


def make_run(root, name, label, input_type, source, avg, *, interval=1, window=None, ablation=None,
             dataset="h36m", split="test", missing=(), model=None):
    """A run folder whose per-action MPJPE is avg + 0.5 * (index of the action) (except ``missing`` ones)."""
    per_action = {a: avg + 0.5 * i for i, a in enumerate(ACTIONS) if a not in missing}
    block = {"avg": float(np.mean(list(per_action.values()))), "per_action": per_action, "all": avg}
    m = {"method": label.lower(), "label": label, "input": input_type.lower(), "input_type": input_type,
         "interval": interval, "interval_ms": 20.0 * interval, "window": window, "source": source,
         "dataset": dataset, "split": split, "ablation": ablation, "n_frames": 100,
         "mpjpe_mm": block, "p_mpjpe_mm": {"avg": avg - 5.0, "per_action": {}, "all": avg - 5.0},
         "pck150": {"avg": 90.0 - avg / 10}, "auc": {"avg": 50.0 - avg / 10},
         "model": model or {"params": None, "flops_per_group": None, "latency_ms": None},
         "schedule": {"kind": "interleaved", "n_views": 4}}
    d = root / name
    d.mkdir(parents=True)
    (d / "metrics.json").write_text(json.dumps(m))
    return d


@pytest.fixture
def runs(tmp_path):
    return [
        make_run(tmp_path, "dw_sb", "DenseWarper", "Sparse", "sb", 22.0),
        make_run(tmp_path, "ada_sb", "Adafuse", "Full", "sb", 20.0, missing=("Walking",)),
        make_run(tmp_path, "tri_gt", "Triangulate", "Sparse", "gt", 30.0),
        make_run(tmp_path, "tri_syn", "Triangulate", "Sparse", "synthetic:sb-like", 40.0),
        make_run(tmp_path, "tri_cpn", "Triangulate", "Sparse", "cpn", 35.0),
    ]


def _row(table, method, origin="run"):
    return next(r for s in table.sections for r in s.rows if r.cells["method"] == method and r.origin == origin)


def test_per_action_numbers_sections_and_bold(runs):
    t = build_table(runs, "per-action", "mpjpe")
    assert [s.title for s in t.sections] == ["2D = GT", "2D = CPN", "2D = SimpleBaseline",
                                             "2D = synthetic (sb-like)"]
    headers = [c.header for c in t.columns]
    assert headers == ["Method", "Input type"] + [action_short(a) for a in ACTIONS] + ["Avg"]
    for d in runs:
        m = json.loads((d / "metrics.json").read_text())
        section = next(s for s in t.sections if any(r.runs.get("avg") == d.name for r in s.rows))
        row = next(r for r in section.rows if r.runs.get("avg") == d.name)
        assert row.cells["avg"] == pytest.approx(m["mpjpe_mm"]["avg"])
        for a in ACTIONS:
            assert row.cells[a] == (pytest.approx(m["mpjpe_mm"]["per_action"][a])
                                    if a in m["mpjpe_mm"]["per_action"] else None)
    sb = next(s for s in t.sections if s.source == "sb")
    best = t.best_cells(sb)
    ada = [r.cells["method"] for r in sb.rows].index("Adafuse")
    assert best["Directions"] == {ada} and best["avg"] == {ada}
    assert "Walking" not in best  # only one row has a value there: nothing to compare
    md = render(t, "markdown")
    ada_line = next(line for line in md.splitlines() if line.startswith("| Adafuse |"))
    cells = [c.strip() for c in ada_line.strip("|").split("|")]
    assert cells[2] == "**20.0**"
    assert cells[2 + ACTIONS.index("Walking")] == "–"
    dw_line = next(line for line in md.splitlines() if line.startswith("| DenseWarper |"))
    assert "**" not in dw_line  # DenseWarper is worse than Adafuse in every column of its section


def test_other_metric_and_missing_metric(runs, tmp_path):
    t = build_table(runs, "per-action", "p-mpjpe")
    assert _row(t, "DenseWarper").cells["avg"] == pytest.approx(17.0)
    with pytest.raises(DwbenchError, match="n_mpjpe_mm"):
        build_table(runs, "per-action", "n-mpjpe")


def test_tidy_csv_and_json_read_back_with_pandas(runs):
    t = build_table(runs, "per-action", "mpjpe")
    cols = ["run", "method", "input_type", "source", "interval", "window", "action", "metric", "value"]
    df_csv = pd.read_csv(io.StringIO(render(t, "csv")))
    df_json = pd.read_json(io.StringIO(render(t, "json")), orient="records")
    for df in (df_csv, df_json):
        assert set(cols) <= set(df.columns)
        # 5 runs x (15 actions + Avg), minus the one missing action
        assert len(df) == 5 * 16 - 1
        v = df[(df.run == "dw_sb") & (df.action == "Eating")]["value"]
        assert v.tolist() == [pytest.approx(23.0)]
        assert set(df.metric) == {"mpjpe"}
        assert df[df.run == "tri_syn"]["source"].unique().tolist() == ["synthetic:sb-like"]


def test_refuses_mixed_dataset_or_split(tmp_path):
    a = make_run(tmp_path, "a", "Triangulate", "Sparse", "gt", 30.0)
    b = make_run(tmp_path, "b", "Triangulate", "Sparse", "gt", 30.0, split="train")
    c = make_run(tmp_path, "c", "Triangulate", "Sparse", "gt", 30.0, dataset="3dhp")
    with pytest.raises(DwbenchError, match="split"):
        build_table([a, b], "per-action", "mpjpe")
    with pytest.raises(DwbenchError, match="dataset"):
        build_table([a, c], "per-action", "mpjpe")
    with pytest.raises(DwbenchError, match="metrics.json"):
        build_table([tmp_path], "per-action", "mpjpe")
    with pytest.raises(DwbenchError, match="kind"):
        build_table([a], "nonsense", "mpjpe")


def test_paper_rows_and_delta(runs):
    t = build_table(runs, "per-action", "mpjpe", paper=True)
    assert t.columns[-1].key == "delta"
    paper_dw = next(e for e in paper_results()["results"] if e["table"] == "main" and e["source"] == "sb"
                    and e["method"] == "DenseWarper" and e["metric"] == "mpjpe")
    dw = _row(t, "DenseWarper")
    assert dw.cells["delta"] == pytest.approx(dw.cells["avg"] - paper_dw["avg"])
    sb = next(s for s in t.sections if s.source == "sb")
    pdw = next(r for r in sb.rows if r.cells["method"] == "DenseWarper (paper)")
    assert pdw.cells["avg"] == pytest.approx(22.3)
    assert [pdw.cells[a] for a in ACTIONS] == pytest.approx(paper_dw["per_action"])
    assert _row(t, "Triangulate").cells.get("delta") is None  # Algebraic is Full in the paper: no match
    # Beside a synthetic stand-in the paper's real-detector rows appear, labelled as such.
    syn = next(s for s in t.sections if s.source.startswith("synthetic"))
    assert all("(paper, real SimpleBaseline)" in r.cells["method"] for r in syn.rows if r.origin == "paper")
    assert any(r.origin == "paper" for r in syn.rows)
    gt = next(s for s in t.sections if s.source == "gt")
    assert "DenseWarper (paper)" in [r.cells["method"] for r in gt.rows]
    # The paper's DenseWarper (SB) beats ours in the SB section: it, not ours, is bold.
    assert sb.rows.index(pdw) in t.best_cells(sb)["Eating"]
    df = pd.read_csv(io.StringIO(render(t, "csv")))
    delta = df[df.metric == "mpjpe_delta"]
    assert delta.set_index("run")["value"].to_dict() == pytest.approx({"dw_sb": dw.cells["delta"],
                                                                       "ada_sb": _row(t, "Adafuse").cells["delta"]})


def test_paper_yaml_transcribes_every_table():
    res = paper_results()["results"]
    assert {e["table"] for e in res} == {"main", "3dhp", "ablation", "interval", "nonuniform", "efficiency"}
    for e in res:
        assert "per_action" not in e or len(e["per_action"]) == 15
    by = {(e["table"], e.get("source"), e["method"], e.get("input_type"), e.get("metric")): e for e in res
          if e["table"] == "main"}
    # Spot checks against specs/paper.md, and the per-action rows average to the printed avg.
    assert by[("main", "cpn", "Sgraformer", "Full", "mpjpe")]["avg"] == 35.4
    for key in [("main", "gt", "DenseWarper", "Sparse", "mpjpe"), ("main", "sb", "Adafuse", "Full", "mpjpe")]:
        e = by[key]
        assert np.mean(e["per_action"]) == pytest.approx(e["avg"], abs=0.06)
    assert len(paper_results()["training"]) == 3


def test_paper_md_numbers_all_in_yaml(shared_dir):
    text = (shared_dir / "specs" / "paper.md").read_text()
    results_part = text.split("## Results to reproduce")[1].split("Qualitative claims")[0]
    printed = {float(x) for x in re.findall(r"(?<![\w.=])(\d+\.\d+)", results_part)}
    yaml_numbers = set()
    for e in paper_results()["results"]:
        yaml_numbers |= {float(v) for k, v in e.items() if isinstance(v, float)}
        yaml_numbers |= {float(v) for v in e.get("per_action", [])}
    assert printed - yaml_numbers == set()


def test_interval_nonuniform_ablation_efficiency_3dhp(tmp_path):
    r = [make_run(tmp_path, "k1", "DenseWarper", "Sparse", "sb", 22.0),
         make_run(tmp_path, "k6", "DenseWarper", "Sparse", "sb", 40.0, interval=6),
         make_run(tmp_path, "x6", "DenseWarper", "Sparse", "sb", 27.0, window=6),
         make_run(tmp_path, "none", "DenseWarper", "Sparse", "sb", 36.0, ablation="none",
                  model={"params": 2_000_000, "flops_per_group": 3_000_000_000, "latency_ms": 12.5}),
         make_run(tmp_path, "fusion", "DenseWarper", "Sparse", "sb", 31.0, ablation="fusion")]
    t = build_table(r, "interval", "mpjpe", paper=True)
    assert [c.header for c in t.columns[2:]] == ["1 (20 ms)", "6 (120 ms)", "12 (240 ms)"]
    dw = _row(t, "DenseWarper")
    assert dw.cells["k1"] == pytest.approx(np.mean([22.0 + 0.5 * i for i in range(15)]))
    assert dw.runs == {"k1": "k1", "k6": "k6"}
    delta = _row(t, "DenseWarper − paper", "delta")
    assert delta.cells["k6"] == pytest.approx(dw.cells["k6"] - 39.92)
    assert delta.cells["k12"] is None
    assert "+" in render(t, "markdown").split("DenseWarper − paper")[1].splitlines()[0]

    t = build_table(r, "nonuniform", "mpjpe")
    assert [c.header for c in t.columns[2:]] == ["4 (20 ms)", "6 (40 ms)"]  # (x - M) frames, 20 ms each
    assert _row(t, "DenseWarper").cells["x6"] == pytest.approx(27.0 + 3.5)

    t = build_table(r, "ablation", "mpjpe", paper=True)
    ours = [row for row in t.sections[0].rows if row.origin == "run"]
    assert [(row.cells["fusion"], row.cells["warper"]) for row in ours] == [("✗", "✗"), ("✓", "✗")]
    assert ours[0].cells["delta"] == pytest.approx(ours[0].cells["avg"] - 36.06)

    t = build_table(r, "efficiency", "mpjpe")
    row = next(row for row in t.sections[0].rows if row.runs.get("avg") == "none")
    assert (row.cells["params_m"], row.cells["gflops"], row.cells["latency_ms"]) == (2.0, 3.0, 12.5)
    assert row.cells["size_mb"] == pytest.approx(8.0)  # float32 weights

    t = build_table(r, "3dhp", "mpjpe")
    assert [c.header for c in t.columns[2:]] == ["MPJPE", "PCK", "AUC"]
    best = t.best_cells(t.sections[0])
    k1 = [row.runs.get("avg") for row in t.sections[0].rows].index("k1")
    assert best["avg"] == {k1} and best["pck150"] == {k1}  # lower error, higher PCK

    with pytest.raises(DwbenchError, match="ablation"):
        build_table(r[:3], "ablation", "mpjpe")


def test_duplicate_cell_in_interval_table_refused(tmp_path):
    r = [make_run(tmp_path, "a", "DenseWarper", "Sparse", "sb", 22.0),
         make_run(tmp_path, "b", "DenseWarper", "Sparse", "sb", 23.0)]
    with pytest.raises(DwbenchError, match="both give"):
        build_table(r, "interval", "mpjpe")


# -- LaTeX ---------------------------------------------------------------------------------------

def _check_latex_structure(tex: str, n_cols: int):
    body = re.sub(r"\\[{}&%$#_]", "", tex)  # escaped specials are not structure
    depth = 0
    for ch in body:
        depth += {"{": 1, "}": -1}.get(ch, 0)
        assert depth >= 0
    assert depth == 0
    envs = re.findall(r"\\(begin|end)\{(\w+)\}", body)
    stack = []
    for kind, name in envs:
        if kind == "begin":
            stack.append(name)
        else:
            assert stack.pop() == name
    assert not stack
    for rule in (r"\toprule", r"\midrule", r"\bottomrule"):
        assert rule in tex
    tab = body.split(r"\begin{tabular}")[1].split(r"\end{tabular}")[0]
    align = re.match(r"\{(\w+)\}", tab).group(1)
    assert len(align) == n_cols
    for line in tab.splitlines():
        if line.rstrip().endswith(r"\\"):
            spans = sum(int(n) - 1 for n in re.findall(r"\\multicolumn\{(\d+)\}", line))
            assert line.count("&") + 1 + spans == n_cols, line


@pytest.mark.parametrize("kind", ["per-action", "interval", "ablation"])
def test_latex_structure(tmp_path, kind):
    r = [make_run(tmp_path, "dw_sb", "Dense_Warper & co", "Sparse", "sb", 22.0, ablation="fusion"),
         make_run(tmp_path, "dw6", "DenseWarper", "Sparse", "sb", 40.0, interval=6, ablation="full"),
         make_run(tmp_path, "tri_gt", "Triangulate", "Sparse", "gt", 30.0, ablation="none")]
    t = build_table(r, kind, "mpjpe", paper=True)
    for standalone in (False, True):
        tex = render(t, "latex", standalone=standalone)
        _check_latex_structure(tex, len(t.columns))
        assert r"Dense\_Warper \& co" in tex
        assert (r"\documentclass" in tex) == standalone
    tex = render(t, "latex")
    if kind == "per-action":
        assert r"\cmidrule(lr){3-17}" in tex and r"\multirow{2}{*}{Method}" in tex
        assert r"\textbf{" in tex


@pytest.mark.skipif(shutil.which("pdflatex") is None, reason="no pdflatex on this machine")
def test_latex_compiles(runs, tmp_path):
    tex = tmp_path / "table.tex"
    tex.write_text(render(build_table(runs, "per-action", "mpjpe", paper=True), "latex", standalone=True))
    subprocess.run(["pdflatex", "-interaction=nonstopmode", "-halt-on-error", tex.name], cwd=tmp_path,
                   check=True, capture_output=True, timeout=120)
    assert (tmp_path / "table.pdf").stat().st_size > 1000


# -- figures -------------------------------------------------------------------------------------

def _png_size(path):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def test_write_plots(runs, tmp_path):
    extra = [make_run(tmp_path, "k6", "DenseWarper", "Sparse", "sb", 40.0, interval=6),
             make_run(tmp_path, "x6", "DenseWarper", "Sparse", "sb", 27.0, window=6)]
    log = "\n".join(json.dumps({"step": s, "loss": 1.0 / (s + 1), **({"val_mpjpe_mm": 50 - s / 10} if s % 20 == 0
                                                                     else {})}) for s in range(0, 100, 5))
    (runs[0] / "train_log.jsonl").write_text(log + "\n")
    files = write_plots(runs + extra, tmp_path / "figs")
    names = {p.name for p in files}
    assert {"per_action_mpjpe.png", "per_action_mpjpe.pdf", "vs_interval.png", "vs_window.png",
            "train_dw_sb.png", "train_dw_sb.pdf"} <= names
    for p in files:
        assert p.stat().st_size > 1000
        if p.suffix == ".png":
            w, h = _png_size(p)
            assert 300 < w < 6000 and 200 < h < 4000
        else:
            assert p.read_bytes()[:5] == b"%PDF-"


def test_validation_curves_of_several_trainings(tmp_path):
    """The training log is found through the checkpoint a run read when metrics.json has no train_dir, and the
    validation curves of two trainings share one figure as their change from the first validation."""
    from dwbench.report import plots
    from dwbench.report.runs import load_run

    def log(values):
        return "".join(json.dumps({"step": 10 * i, "loss": 1.0, "val_mpjpe_mm": v}) + "\n"
                       for i, v in enumerate(values))

    (tmp_path / "train_a").mkdir()
    (tmp_path / "train_a" / "train_log.jsonl").write_text(log([40.0, 39.0, 38.0]))
    (tmp_path / "train_b").mkdir()
    (tmp_path / "train_b" / "train_log.jsonl").write_text(log([20.0, 20.5]))
    a = make_run(tmp_path, "a", "DenseWarper", "Sparse", "sb", 40.0, interval=6,
                 model={"options": {"checkpoint": str(tmp_path / "train_a")}})               # a folder
    b = make_run(tmp_path, "b", "Adafuse", "Full", "sb", 20.0,
                 model={"options": {"checkpoint": str(tmp_path / "train_b" / "checkpoint.pt")}})  # a file in it
    assert plots.train_log_path(load_run(a)) == tmp_path / "train_a" / "train_log.jsonl"
    assert plots.train_log_path(load_run(b)) == tmp_path / "train_b" / "train_log.jsonl"
    seen = {}
    original = plots._line_plot
    plots._line_plot = lambda series, *args, **kw: seen.update(series) or original(series, *args, **kw)
    try:
        files = write_plots([a, b], tmp_path / "figs")
    finally:
        plots._line_plot = original
    assert {"validation_curves.png", "validation_curves.pdf", "train_a.png", "train_b.png"} <= {p.name for p in files}
    curves = {k.split(":")[0]: v for k, v in seen.items() if k.endswith(" mm")}
    assert curves == {"DenseWarper Sparse k=6 [SimpleBaseline]": [(0, 0.0), (10, -2.5), (20, -5.0)],
                      "Adafuse Full [SimpleBaseline]": [(0, 0.0), (10, 2.5)]}, seen
    assert any(k.endswith("40.00 -> 38.00 mm") for k in seen)
    assert not any(p.name.startswith("validation_curves") for p in write_plots([a], tmp_path / "one"))


def test_error_over_time_plot(tmp_path):
    h5py = pytest.importorskip("h5py")
    d = make_run(tmp_path, "run", "DenseWarper", "Sparse", "sb", 22.0)
    rng = np.random.default_rng(0)
    frames = np.arange(0, 40, 2)
    gt = rng.normal(size=(frames.size, 17, 3)) * 200
    with h5py.File(d / "predictions.h5", "w") as f:
        g = f.create_group("sequences/S9/Walking_1")
        g.attrs["n_frames"] = 40
        g["frames"], g["gt3d"], g["pred3d"] = frames.astype(np.int32), gt, gt + rng.normal(size=gt.shape) * 20
    caps = {"frame": list(range(40)), "view": [i % 4 for i in range(40)], "time_ms": [20.0 * i for i in range(40)],
            "group": [i // 4 for i in range(40)]}
    (d / "schedule.json").write_text(json.dumps({"40": {"kind": "interleaved", "captures": caps}}))
    files = write_plots([d], tmp_path / "figs")
    # a folder called `run` (as in a sweep cell) is named after what the run is
    png = next(p for p in files if p.name.startswith("error_over_time_") and p.suffix == ".png")
    assert png.name == "error_over_time_densewarper_sparse_k1_sb.png", png.name
    w, h = _png_size(png)
    assert w > 600 and h > 400


# -- CLI -----------------------------------------------------------------------------------------

def test_cli_report(runs, tmp_path, capsys):
    from dwbench.cli import main

    out = tmp_path / "t.tex"
    with pytest.raises(SystemExit) as e:
        main(["report", *map(str, runs), "--paper", "--out", str(out), "--plots", str(tmp_path / "p")])
    assert e.value.code == 0
    assert out.read_text().startswith(r"\documentclass")  # .tex: LaTeX, standalone by default
    assert (tmp_path / "p" / "per_action_mpjpe.png").is_file()
    bad = make_run(tmp_path, "bad", "X", "Sparse", "gt", 1.0, split="train")
    with pytest.raises(SystemExit) as e:
        main(["report", str(runs[0]), str(bad), "--format", "csv"])
    assert e.value.code == 2
    assert "disagree on split" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["report", "--help"])
    assert "Examples:" in capsys.readouterr().out.split("Options:")[-1]


# -- fair labels ----------------------------------------------------------------------

def _labels(table):
    return [r.cells["method"] for s in table.sections for r in s.rows if r.origin == "run"]


def test_rows_that_would_read_alike_say_what_differs(tmp_path):
    dirs = [make_run(tmp_path, f"tri_k{k}", "Triangulate (weighted)", "Sparse", "synthetic:sb-like", 20.0 + k,
                     interval=k) for k in (1, 6, 12)]
    dirs += [make_run(tmp_path / "a", "same", "Algebraic", "Full", "synthetic:sb-like", 27.0),
             make_run(tmp_path / "b", "same", "Algebraic", "Full", "synthetic:sb-like", 27.0)]
    t = build_table(dirs, "per-action", "mpjpe")
    labels = _labels(t)
    assert len(labels) == len(set(labels)), labels
    assert "Triangulate (weighted) [k=6]" in labels


def test_synthetic_profile_versions_get_their_own_sections_and_the_real_detector_rows(tmp_path):
    a = make_run(tmp_path, "v1", "Algebraic", "Full", "synthetic:sb-like", 26.0)
    b = make_run(tmp_path, "v2", "Algebraic", "Full", "synthetic:sb-like", 27.5)
    for d, profile in ((a, "synthetic:sb-like@1"), (b, "synthetic:sb-like@2")):
        m = json.loads((d / "metrics.json").read_text())
        m["source_profile"] = profile
        (d / "metrics.json").write_text(json.dumps(m))
    t = build_table([a, b], "per-action", "mpjpe", paper=True)
    assert [s.title for s in t.sections] == ["2D = synthetic (sb-like@1)", "2D = synthetic (sb-like@2)"]
    paper_rows = [r.cells["method"] for r in t.sections[1].rows if r.origin == "paper"]
    assert "Algebraic (paper, real SimpleBaseline)" in paper_rows


def test_caption_notes_other_stores_and_action_counts(tmp_path):
    a = make_run(tmp_path, "a", "Algebraic", "Full", "gt", 27.0, missing=("Smoking", "Discussion"))
    b = make_run(tmp_path, "b", "Triangulate (weighted)", "Full", "gt", 25.0, missing=("Smoking", "Discussion"))
    for d, store in ((a, "x.h5"), (b, "y.h5")):
        m = json.loads((d / "metrics.json").read_text())
        m["store"] = store
        (d / "metrics.json").write_text(json.dumps(m))
    cap = build_table([a, b], "per-action", "mpjpe").caption
    assert "2 different stores" in cap and "13 actions" in cap


def test_plot_series_never_merge_two_runs_at_one_interval(tmp_path):
    from dwbench.report.plots import _add_point, _unique_run_labels
    from dwbench.report.runs import load_run

    series = {}
    r1 = load_run(make_run(tmp_path, "r1", "X", "Sparse", "gt", 1.0))
    r2 = load_run(make_run(tmp_path, "r2", "X", "Sparse", "gt", 2.0))
    _add_point(series, "X", 20.0, 1.0, r1)
    _add_point(series, "X", 20.0, 2.0, r2)
    assert len(series) == 2
    labels = _unique_run_labels([r1, r2])
    assert len(set(labels)) == 2


def test_figures_fit_a_page_and_no_legend_covers_data(tmp_path, drawn):
    """Issue 15: every figure kind, rendered on a report of 22 runs over two 2D sources: the per-action figure is
    at most ~2000 px wide, no two runs of one panel share colour and marker, and no legend box overlaps an axes'
    plotting area; the training curve has a legend and no offset notation on its validation axis."""
    figs = drawn
    runs = [make_run(tmp_path, f"r{i}", f"Method{i % 7}", ["Sparse", "Full"][i % 2], ["sb", "gt"][i % 2],
                     20.0 + i, interval=1 + (i % 3) * 5) for i in range(22)]
    log = "\n".join(json.dumps({"step": s, "loss": 1.0 / (s + 1), **({"val_mpjpe_mm": 13.2 + s / 1e4}
                                                                     if s % 20 == 0 else {})})
                    for s in range(0, 100, 5))
    (runs[0] / "train_log.jsonl").write_text(log + "\n")
    (runs[1] / "train_log.jsonl").write_text(log + "\n")
    files = write_plots(runs, tmp_path / "figs")
    w, _ = _png_size(next(p for p in files if p.name == "per_action_mpjpe.png"))
    assert w <= 2000, w
    assert {"per_action_mpjpe", "vs_interval", "train_r0"} <= set(figs)
    for name, fig in figs.items():
        axes = [ax for ax in fig.axes if ax.get_visible()]
        for ax in axes:
            leg = ax.get_legend()
            if leg is None:
                continue
            box = leg.get_window_extent()
            for other in axes:
                assert not box.overlaps(other.get_window_extent()), f"{name}: legend over an axes"
            styles = [(tuple(h.get_color()) if not isinstance(h.get_color(), str) else h.get_color(), h.get_marker())
                      for h in leg.legend_handles]
            assert len(set(styles)) == len(styles), f"{name}: two legend entries look alike"
    train = figs["train_r0"]
    assert any(ax.get_legend() is not None for ax in train.axes), "the training curve has a legend"
    val_ax = train.axes[1]
    assert val_ax.yaxis.get_offset_text().get_text() == "", "offset notation on the validation axis"
    # the title says which regime the model was trained for, not only the method
    assert train.axes[0].get_title() == "training: Method0 Sparse [SimpleBaseline]"
    assert figs["train_r1"].axes[0].get_title() == "training: Method1 Full k=6 [GT]"


@pytest.fixture
def drawn(monkeypatch):
    """{figure name: matplotlib figure} of every figure written while the test runs, drawn and kept open."""
    from dwbench.report import plots

    figs = {}
    original = plots._save

    def capture(fig, out):
        fig.canvas.draw()
        figs[out.name] = fig
        return original(fig, out)

    monkeypatch.setattr(plots, "_save", capture)
    monkeypatch.setattr(plots._plt(), "close", lambda fig: None)
    return figs


def _heatmaps(fig):
    """(axes, image) of each heatmap panel of a figure, top to bottom."""
    return [(ax, ax.images[0]) for ax in fig.axes if ax.images]


def _colour_by_variant(fig):
    """{gid: {colours}} of the artists a figure drew in a method's colour."""
    from matplotlib.colors import to_hex

    seen = {}
    for ax in fig.axes:
        for line in ax.get_lines():
            if (line.get_gid() or "").startswith("variant:"):
                seen.setdefault(line.get_gid(), set()).add(to_hex(line.get_color()))
    return seen


def test_per_action_is_a_heatmap_per_source_sorted_by_average(tmp_path, drawn):
    """15 methods and a second source: one heatmap panel per 2D source, one row per run sorted by Avg, one
    column per action plus Avg, every value printed in its cell, the best of each column bold, no legend."""
    runs = [make_run(tmp_path, f"m{i}", f"Method{i}", ["Sparse", "Full"][i % 2], "synthetic:sb-like",
                     40.0 - 1.3 * i if i != 3 else 60.0, missing=("Walking",) if i == 2 else ()) for i in range(15)]
    runs += [make_run(tmp_path, "gt_a", "Triangulate", "Sparse", "gt", 9.0),
             make_run(tmp_path, "gt_b", "Triangulate", "Full", "gt", 3.0)]
    write_plots(runs, tmp_path / "figs")
    fig = drawn["per_action_mpjpe"]
    panels = _heatmaps(fig)
    assert [ax.get_title(loc="left").split(", ")[1] for ax, _ in panels] == [
        "2D = GT (sorted by Avg)", "2D = synthetic (sb-like) (sorted by Avg)"]
    columns = [action_short(a) for a in ACTIONS] + ["Avg"]
    for ax, _ in panels:
        assert ax.get_legend() is None
        assert [t.get_text() for t in ax.get_xticklabels()] == columns
    (gt_ax, gt_im), (syn_ax, syn_im) = panels
    assert gt_im.get_array().shape == (2, 16)
    assert [t.get_text() for t in gt_ax.get_yticklabels()] == ["Triangulate Full", "Triangulate Sparse"]
    assert syn_im.get_array().shape == (15, 16)
    rows = [t.get_text() for t in syn_ax.get_yticklabels()]
    avgs = {f"Method{i} {['Sparse', 'Full'][i % 2]}": 40.0 - 1.3 * i if i != 3 else 60.0 for i in range(15)}
    assert rows == sorted(avgs, key=avgs.get), rows   # best (lowest Avg) on top
    # every cell's value printed where it is; the missing action a dash; the best of each column bold
    texts = {(round(t.get_position()[1]), round(t.get_position()[0])): t for t in syn_ax.texts}
    assert len(texts) == 15 * 16
    m2 = rows.index("Method2 Sparse")
    walking = ACTIONS.index("Walking")
    assert texts[(m2, walking)].get_text() == "–"
    eating = ACTIONS.index("Eating")
    expected = json.loads((runs[5] / "metrics.json").read_text())["mpjpe_mm"]["per_action"]["Eating"]
    assert texts[(rows.index("Method5 Full"), eating)].get_text() == f"{expected:.1f}"
    assert float(syn_im.get_array()[rows.index("Method5 Full"), eating]) == pytest.approx(expected)
    bold = [(r, c) for (r, c), t in texts.items() if t.get_fontweight() == "bold"]
    assert sorted(bold) == [(0, c) for c in range(16)], bold   # Method14 is best in every column
    w, _ = _png_size(tmp_path / "figs" / "per_action_mpjpe.png")
    assert w <= 2000, w


def test_vs_interval_draws_lines_only_for_methods_at_two_or_more_intervals(tmp_path, drawn):
    """A method measured at one interval is a dashed horizontal line labelled with its name and value, never a
    lone dot; a source where no method was measured at two intervals has no panel; no legend."""
    runs = [make_run(tmp_path, f"tri_k{k}", "Triangulate", "Sparse", "sb", 20.0 + 3 * k, interval=k)
            for k in (1, 6, 12)]
    runs += [make_run(tmp_path, "ada", "Adafuse", "Full", "sb", 21.5),
             make_run(tmp_path, "dw", "DenseWarper", "Sparse", "sb", 24.2),
             make_run(tmp_path, "gt_only", "Triangulate", "Sparse", "gt", 7.0)]
    write_plots(runs, tmp_path / "figs")
    fig = drawn["vs_interval"]
    panels = [ax for ax in fig.axes if ax.get_title(loc="left")]
    assert [ax.get_title(loc="left") for ax in panels] == ["MPJPE (mm) vs interval, 2D = SimpleBaseline"]
    ax = panels[0]
    assert ax.get_legend() is None
    drawn_for = [ln for ln in ax.get_lines() if (ln.get_gid() or "").startswith("variant:")]
    lines = [ln for ln in drawn_for if len(ln.get_xdata()) >= 2 and not ln.get_label().startswith("_")]
    assert [list(ln.get_xdata()) for ln in lines] == [[20.0, 120.0, 240.0]]
    assert list(lines[0].get_ydata()) == pytest.approx([26.5, 41.5, 59.5])  # make_run's Avg: base + 3.5
    refs = [ln for ln in drawn_for if ln.get_label().startswith("_ref")]
    assert sorted(float(ln.get_ydata()[0]) for ln in refs) == pytest.approx([25.0, 27.7])
    for ln in refs:   # across the whole panel, dashed
        assert list(ln.get_xdata()) == [0, 1] and ln.get_ydata()[0] == ln.get_ydata()[1]
        assert ln.get_linestyle() != "-"
    labels = {t.get_text() for t in ax.texts}
    assert {"Triangulate Sparse", "Adafuse Full: 25.0", "DenseWarper Sparse: 27.7"} <= labels, labels
    # the labels beside the panel never overlap one another
    boxes = [t.get_window_extent() for t in ax.texts]
    assert not any(a.overlaps(b) for i, a in enumerate(boxes) for b in boxes[i + 1:])


def test_no_vs_interval_figure_without_a_method_at_two_intervals(tmp_path):
    runs = [make_run(tmp_path, "a", "Triangulate", "Sparse", "sb", 20.0, interval=1),
            make_run(tmp_path, "b", "Adafuse", "Sparse", "sb", 30.0, interval=6)]
    assert not any(p.name.startswith("vs_interval") for p in write_plots(runs, tmp_path / "figs"))


def test_a_method_keeps_its_colour_in_every_figure(tmp_path, drawn):
    """The same method variant is drawn in one colour in the heatmap, vs_interval and vs_window; different
    variants in different colours; a method's colour does not depend on which other methods a report holds."""
    from matplotlib.colors import to_hex

    from dwbench.report.colors import Palette
    from dwbench.report.runs import load_run

    runs = [make_run(tmp_path, f"tri_k{k}", "Triangulate", "Sparse", "sb", 20.0 + k, interval=k) for k in (1, 6)]
    runs += [make_run(tmp_path, f"dw_k{k}", "DenseWarper", "Sparse", "sb", 19.0 + k, interval=k) for k in (1, 6)]
    runs += [make_run(tmp_path, "dw_fusion", "DenseWarper (fusion only)", "Full", "sb", 24.0, ablation="fusion"),
             make_run(tmp_path, "ada", "Adafuse", "Full", "sb", 22.0),
             make_run(tmp_path, "dw_x6", "DenseWarper", "Sparse", "sb", 21.0, window=6)]
    for d in runs:  # the variants of one registered method
        m = json.loads((d / "metrics.json").read_text())
        m["method"] = m["method"].split(" ")[0]
        (d / "metrics.json").write_text(json.dumps(m))
    write_plots(runs, tmp_path / "figs")
    assert {"per_action_mpjpe", "vs_interval", "vs_window"} <= set(drawn)
    colours: dict[str, set] = {}
    for name in ("per_action_mpjpe", "vs_interval", "vs_window"):
        for gid, cs in _colour_by_variant(drawn[name]).items():
            colours.setdefault(gid, set()).update(cs)
    assert set(colours) == {"variant:triangulate|Triangulate", "variant:densewarper|DenseWarper",
                            "variant:densewarper|DenseWarper (fusion only)", "variant:adafuse|Adafuse"}
    assert all(len(cs) == 1 for cs in colours.values()), colours
    assert len({next(iter(cs)) for cs in colours.values()}) == len(colours), colours
    # every heatmap row carries its method's swatch
    heat = _colour_by_variant(drawn["per_action_mpjpe"])
    assert sum(len(ln.get_xdata()) for ax, _ in _heatmaps(drawn["per_action_mpjpe"]) for ln in ax.get_lines()
               if (ln.get_gid() or "").startswith("variant:")) == len(runs)
    assert set(heat) == set(colours)
    # a method's colour comes from the registry, not from the other runs of the report
    dw = load_run(runs[2])
    assert to_hex(Palette([dw]).colour(dw)) == to_hex(Palette([load_run(d) for d in runs]).colour(dw))
    ada = load_run(runs[5])
    assert to_hex(Palette([ada, dw]).colour(ada)) == to_hex(Palette([dw, ada]).colour(ada))


def test_direct_labels_spread_apart_only_as_far_as_needed():
    from dwbench.report.plots import _spread

    assert _spread([0.0, 50.0, 100.0], 10.0) == [0.0, 50.0, 100.0]
    placed = _spread([30.0, 10.0, 12.0, 11.0, 80.0], 10.0)
    order = sorted(range(5), key=lambda i: [30.0, 10.0, 12.0, 11.0, 80.0][i])
    assert all(placed[b] - placed[a] >= 10.0 - 1e-9 for a, b in zip(order, order[1:]))
    assert placed[4] == 80.0   # far from the cluster: not moved
    # the four that touch are centred where they wanted to be on average
    assert np.mean(placed[:4]) == pytest.approx(np.mean([30.0, 10.0, 12.0, 11.0]))


@pytest.mark.parametrize("field, value, says", [
    ("label", ["a", "b"], "field 'label' must be text"),
    ("interval", "six", "field 'interval' must be a whole number"),
    ("mpjpe_mm", [1, 2], "field 'mpjpe_mm' must be an object"),
    ("mpjpe_mm", {"avg": "x", "per_action": {}, "all": 1.0}, "field 'mpjpe_mm.avg' must be a number"),
    ("mpjpe_mm", {"avg": 1.0, "per_action": {"Walking": "slow"}, "all": 1.0},
     "field 'mpjpe_mm.per_action.Walking' must be a number"),
    ("mpjve_mm", {"avg": 1.0, "per_action": [], "all": 1.0}, "field 'mpjve_mm.per_action' must be an object"),
    ("model", "big", "field 'model' must be an object"),
    ("model", {"params": 1.5}, "field 'model.params' must be a whole number"),
    ("per_sequence_mpjpe_mm", {"S9/Walking": "x"}, "field 'per_sequence_mpjpe_mm.S9/Walking' must be a number"),
    ("window", 2.5, "field 'window' must be a whole number"),
])
def test_damaged_metrics_json_is_refused_naming_the_field(tmp_path, field, value, says):
    d = make_run(tmp_path, "r", "Triangulate", "Sparse", "gt", 30.0)
    m = json.loads((d / "metrics.json").read_text())
    m[field] = value
    (d / "metrics.json").write_text(json.dumps(m))
    with pytest.raises(DwbenchError) as e:
        build_table([d], "per-action", "mpjpe")
    assert says in str(e.value) and "metrics.json" in str(e.value)


def test_non_utf8_metrics_json_names_the_file(tmp_path):
    d = tmp_path / "r"
    d.mkdir()
    (d / "metrics.json").write_bytes(b"\xff\xfe{}")
    with pytest.raises(DwbenchError, match="not UTF-8") as e:
        build_table([d], "per-action", "mpjpe")
    assert str(d / "metrics.json") in str(e.value)
