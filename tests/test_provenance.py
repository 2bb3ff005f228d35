"""dwbench.provenance: the code fingerprint follows every source that computes results, the compiled kernels' C
included, and so does a sweep cell's hash."""

from __future__ import annotations

import shutil
from pathlib import Path

import yaml

import dwbench
import dwbench.provenance as prov
import dwbench.sweep.plan as plan
from dwbench.sweep import load_config, plan_sweep


def _package_copy(tmp_path: Path, monkeypatch) -> Path:
    """A copy of the dwbench package (links followed) that :func:`prov.code_hash` reads instead of the real one."""
    pkg = tmp_path / "dwbench"
    shutil.copytree(Path(dwbench.__file__).parent, pkg, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(prov, "__file__", str(pkg / "provenance.py"))
    return pkg


def _edit(path: Path) -> None:
    """Change one byte of ``path``, as a one-character fix would."""
    data = bytearray(path.read_bytes())
    i = data.index(b"PAD")
    data[i:i + 3] = b"PAX"
    path.write_bytes(bytes(data))


def test_kernel_source_changes_the_code_hash(tmp_path, monkeypatch):
    pkg = _package_copy(tmp_path, monkeypatch)
    source = pkg / "methods" / "densewarper" / "deform_warp.c"
    assert source in prov.code_files()
    before = prov.code_hash.__wrapped__()  # the uncached computation: code_hash() keeps the first one
    original = source.read_bytes()
    _edit(source)
    changed = prov.code_hash.__wrapped__()
    assert changed != before
    source.write_bytes(original)
    assert prov.code_hash.__wrapped__() == before
    (pkg.parent / "README.md").write_text("not code\n")  # beside the package: no change
    assert prov.code_hash.__wrapped__() == before


def test_kernel_source_changes_the_sweep_cell_hashes(tmp_path, monkeypatch):
    pkg = _package_copy(tmp_path, monkeypatch)
    monkeypatch.setattr(plan, "code_hash", prov.code_hash.__wrapped__)
    store = tmp_path / "store.h5"
    store.write_bytes(b"")  # planning only looks at the store's path, size and time
    cfg = tmp_path / "sweep.yaml"
    cfg.write_text(yaml.safe_dump({"store": str(store), "grid": {"method": ["triangulate"], "interval": [1, 2]}}))
    config = load_config(cfg)
    before = [c.hash for c in plan_sweep(config, tmp_path / "out").cells]
    assert len(before) == 2
    _edit(pkg / "methods" / "densewarper" / "deform_warp.c")
    after = [c.hash for c in plan_sweep(config, tmp_path / "out").cells]
    assert len(after) == 2 and not set(after) & set(before)
