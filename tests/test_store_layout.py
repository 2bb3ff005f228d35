"""The store's layout is declared once (dwbench.data.store.layout): a written store and data_specs/store.md hold
exactly its names."""

from __future__ import annotations

import re
from pathlib import Path

import h5py
import pytest

from dwbench.data.prepare import prepare_sample
from dwbench.data.store import layout

SPEC = Path(__file__).resolve().parents[1] / "data_specs" / "store.md"


@pytest.fixture(scope="module", params=["params", "dense"])
def written(request, tmp_path_factory):
    out = tmp_path_factory.mktemp("layout") / f"{request.param}.h5"
    prepare_sample(out, max_frames=12, sources=["gt", "synthetic:sb-like"], heatmaps=request.param, quiet=True,
                   jobs=1)
    return out


def _table_names(text: str, heading: str) -> list[str]:
    """The backticked names of the first column of the first table after ``heading``."""
    part = text[text.index(heading):]
    table = part[part.index("\n|"):]
    table = table[:table.index("\n\n")] if "\n\n" in table else table
    return re.findall(r"^\| `([^`]+)` \|", table, flags=re.M)


def test_a_written_store_holds_exactly_the_declared_names(written):
    with h5py.File(written, "r") as f:
        assert set(f.attrs) == set(layout.FILE_ATTRS)
        for subject in f["sequences"].values():
            for seq in subject.values():
                assert set(layout.SEQUENCE_ATTRS) <= set(seq.attrs) <= set(layout.SEQUENCE_ATTRS) | set(
                    layout.OPTIONAL_SEQUENCE_ATTRS)
                datasets = {k for k in ("gt3d",) if k in seq} | {f"cameras/{k}" for k in seq["cameras"]}
                assert datasets == set(layout.SEQUENCE_DATASETS)
                assert set(seq["cameras"].attrs) == set(layout.CAMERA_ATTRS)
                assert set(seq) == {"gt3d", "cameras", "sources"}
                for src in seq["sources"].values():
                    assert set(src) <= set(layout.SOURCE_DATASETS) and {"keypoints", "confidence"} <= set(src)
                    assert set(src.attrs) <= set(layout.SOURCE_ATTRS) and "attrs" in src.attrs


def test_store_md_documents_exactly_the_declared_names():
    text = SPEC.read_text()
    assert _table_names(text, "## File attributes") == list(layout.FILE_ATTRS)
    assert _table_names(text, "## Sequences") == list(layout.SEQUENCE_DATASETS)
    assert _table_names(text, "### 2D sources") == list(layout.SOURCE_DATASETS)
    for name in (*layout.SEQUENCE_ATTRS, *layout.OPTIONAL_SEQUENCE_ATTRS, *layout.CAMERA_ATTRS, *layout.SOURCE_ATTRS):
        assert f"`{name}`" in text, name
