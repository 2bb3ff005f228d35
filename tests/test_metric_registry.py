"""The metric and table-kind registries: what the runner computes, the schema lists, the report titles and the CLI
offers all come from them, and each metric's function computes what its name says (direct per-pose formulas)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from dwbench import metrics
from dwbench.cli import cli
from dwbench.metrics import METRIC_KEYS, METRICS, REPORT_METRICS, metric_by_key
from dwbench.report import build_table, render
from dwbench.report.tables import TABLE_KINDS
from dwbench.runner import frame_metrics

SCHEMA = Path(__file__).resolve().parents[1] / "data_specs" / "metrics.schema.json"
ROOT = 3  # not joint 0, so that a function that ignores its root argument is caught


def test_the_schema_lists_the_registry_metrics_in_order():
    schema = json.loads(SCHEMA.read_text())
    metric_blocks = [k for k, v in schema["properties"].items() if v == {"$ref": "#/$defs/metric"}]
    assert metric_blocks == list(METRIC_KEYS)
    assert set(METRIC_KEYS) <= set(schema["required"])


def test_names_keys_and_titles_are_unique_and_units_match_the_titles():
    for field in ("name", "key", "title"):
        values = [getattr(m, field) for m in METRICS]
        assert len(set(values)) == len(values), field
    for m in METRICS:
        assert m.unit in ("mm", "mm/frame", "%")
        # an error's title names its unit; a percentage's does not
        assert m.title.endswith(f"({m.unit})") == (m.unit != "%"), m
        assert m.lower_is_better == (m.unit != "%"), m
        assert metric_by_key(m.key) is m


def test_the_cli_offers_the_registries_and_nothing_else():
    params = {p.name: p for p in cli.commands["report"].params}
    assert params["metric"].type.choices == tuple(m.name for m in METRICS if m.report) == REPORT_METRICS
    assert params["kind"].type.choices == tuple(TABLE_KINDS)
    assert params["metric"].default in REPORT_METRICS and params["kind"].default in TABLE_KINDS
    runner = CliRunner()
    for bad in (["--metric", "pck150"], ["--metric", "MPJPE"], ["--table", "main"]):
        r = runner.invoke(cli, ["report", ".", *bad])
        assert r.exit_code == 2 and "Invalid value" in r.output, (bad, r.output)
    help_text = runner.invoke(cli, ["report", "--help"]).output
    assert "[" + "|".join(REPORT_METRICS) + "]" in help_text
    assert "[" + "|".join(TABLE_KINDS) + "]" in help_text


def test_building_the_command_line_imports_neither_numpy_nor_the_registries():
    code = ("import sys, dwbench.cli; print(sorted(m for m in ('numpy', 'dwbench.metrics', 'dwbench.report') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout
    assert out.strip() == "[]"


def _poses(rng, n=6, joints=17):
    gt = rng.normal(0.0, 300.0, (n, joints, 3))
    return gt, gt + rng.normal(0.0, 90.0, gt.shape)


def _direct(key, pred, gt, frames):
    """Each metric of one pose at a time with plain loops (root ROOT), the independent reference."""
    n, joints = pred.shape[:2]
    out = np.full(n, np.nan)
    for i in range(n):
        p, g = pred[i] - pred[i, ROOT], gt[i] - gt[i, ROOT]
        d = [float(np.sqrt(((p[j] - g[j]) ** 2).sum())) for j in range(joints)]
        if key == "mpjpe_mm":
            out[i] = np.mean(d)
        elif key == "mpjpe_abs_mm":
            out[i] = np.mean([np.sqrt(((pred[i, j] - gt[i, j]) ** 2).sum()) for j in range(joints)])
        elif key == "n_mpjpe_mm":
            s = (p * g).sum() / (p * p).sum()
            out[i] = np.mean([np.sqrt(((s * p[j] - g[j]) ** 2).sum()) for j in range(joints)])
        elif key == "mpjve_mm" and i > 0:
            gap = frames[i] - frames[i - 1]
            vp, vg = (pred[i] - pred[i - 1]) / gap, (gt[i] - gt[i - 1]) / gap
            out[i] = np.mean([np.sqrt(((vp[j] - vg[j]) ** 2).sum()) for j in range(joints)])
        elif key == "pck150":
            out[i] = 100.0 * sum(x <= 150.0 for x in d) / joints
        elif key == "auc":
            out[i] = np.mean([100.0 * sum(x <= t for x in d) / joints for t in range(0, 151, 5)])
    return out


@pytest.mark.parametrize("key", [k for k in METRIC_KEYS if k != "p_mpjpe_mm"])
def test_each_function_computes_what_its_key_says(key):
    gt, pred = _poses(np.random.default_rng(4))
    frames = np.array([0, 2, 3, 7, 8, 20])  # uneven gaps: velocities must be divided by them
    got = metric_by_key(key).function(pred, gt, frames, ROOT)
    np.testing.assert_allclose(got, _direct(key, pred, gt, frames), rtol=1e-12, atol=1e-9)


def test_p_mpjpe_is_the_error_left_after_a_similarity():
    gt, _ = _poses(np.random.default_rng(5))
    c, s = np.cos(0.7), np.sin(0.7)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    pred = 1.3 * gt @ R.T + np.array([120.0, -40.0, 15.0])
    frames = np.arange(len(gt))
    values = {m.key: m.function(pred, gt, frames, ROOT) for m in METRICS}
    np.testing.assert_allclose(values["p_mpjpe_mm"], 0.0, atol=1e-9)
    assert (values["mpjpe_mm"] > 1.0).all() and (values["n_mpjpe_mm"] > 1.0).all()


def test_better_predictions_score_better_in_each_metrics_direction():
    rng = np.random.default_rng(6)
    gt = rng.normal(0.0, 300.0, (8, 17, 3))
    noise = rng.normal(0.0, 1.0, gt.shape)
    frames = np.arange(8)
    for m in METRICS:
        close = np.nanmean(m.function(gt + 20.0 * noise, gt, frames, ROOT))
        far = np.nanmean(m.function(gt + 120.0 * noise, gt, frames, ROOT))
        assert (close < far) == m.lower_is_better, m.name


def test_frame_metrics_gives_every_registered_metric_in_order():
    gt, pred = _poses(np.random.default_rng(7))
    fm = frame_metrics(pred, gt, np.arange(len(gt)), ROOT)
    assert list(fm) == list(METRIC_KEYS)
    np.testing.assert_array_equal(fm["mpjpe_mm"], metrics.mpjpe_root_relative(pred, gt, ROOT))
    assert np.isnan(fm["mpjve_mm"][0]) and np.isfinite(fm["mpjve_mm"][1:]).all()


def _write_run(root: Path, name: str, base: float) -> Path:
    """A run folder whose metric of registry index i is base + 10 i (avg and all), in every action."""
    m = {"method": "triangulate", "label": name, "input": "sparse", "input_type": "Sparse", "interval": 1,
         "interval_ms": 20.0, "window": None, "source": "gt", "dataset": "3dhp", "split": "test",
         "ablation": "full", "n_frames": 10, "model": {"params": 10, "flops_per_group": None, "latency_ms": None},
         "schedule": {"kind": "interleaved", "n_views": 4}}
    for i, metric in enumerate(METRICS):
        v = base + 10.0 * i
        m[metric.key] = {"avg": v, "per_action": {"TS1": v}, "all": v}
    (root / name).mkdir()
    (root / name / "metrics.json").write_text(json.dumps(m))
    return root / name


def test_tables_read_keys_titles_and_directions_from_the_registry(tmp_path):
    runs = [_write_run(tmp_path, "worse", 5.0), _write_run(tmp_path, "better", 1.0)]
    for i, m in enumerate(METRICS):
        if not m.report:
            continue
        for kind in TABLE_KINDS:
            t = build_table(runs, kind, m.name)
            assert t.caption.startswith(f"{m.title}, {kind} table"), (kind, t.caption)
            cells = {r.cells["method"]: r.cells for s in t.sections for r in s.rows}
            value = cells["better"].get("avg", cells["better"].get("k1", cells["better"].get("x4")))
            assert value == 1.0 + 10.0 * i, (m.name, kind)
    # the 3dhp table's PCK and AUC columns: their titles, and the larger value is the best one (bold)
    md = render(build_table(runs, "3dhp", "mpjpe"), "markdown")
    header = next(line for line in md.splitlines() if line.startswith("| Method"))
    assert header.endswith(f"| {metric_by_key('pck150').title} | {metric_by_key('auc').title} |")
    worse = next(line for line in md.splitlines() if line.startswith("| worse"))
    pck, auc_ = (f"{5.0 + 10.0 * METRIC_KEYS.index(k):.1f}" for k in ("pck150", "auc"))
    assert f"**{pck}**" in worse and f"**{auc_}**" in worse and "**5.00**" not in worse
