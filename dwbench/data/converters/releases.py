"""``dwbench prepare h36m`` and ``dwbench prepare 3dhp``: a published release -> converter -> :func:`build_store`."""

from __future__ import annotations

import os
from pathlib import Path

from ...errors import DwbenchError
from ..sequence import SequenceData

SPLITS = ("train", "test", "all")


def _filter_split(seqs: list[SequenceData], split: str) -> list[SequenceData]:
    if split not in SPLITS:
        raise DwbenchError(f"unknown split {split!r} (known: {', '.join(SPLITS)})")
    return seqs if split == "all" else [s for s in seqs if s.split == split]


def h36m_sequences(*, positions_3d=None, positions_2d=(), toolbox_pkl=None, toolbox_cameras=None, mmpose_npz=None,
                   mmpose_cameras=None, expmap_dir=None, subjects=None) -> tuple[list[SequenceData], list[Path], str]:
    """Sequences of exactly one Human3.6M input form, the input files (for provenance) and the form's name."""
    given = {"--positions-3d": positions_3d, "--toolbox-pkl": toolbox_pkl, "--mmpose-npz": mmpose_npz,
             "--expmap-dir": expmap_dir}
    chosen = [k for k, v in given.items() if v is not None]
    if len(chosen) != 1:
        raise DwbenchError("give exactly one of --positions-3d, --toolbox-pkl, --mmpose-npz, --expmap-dir"
                           + (f" (got {', '.join(chosen)})" if chosen else ""))
    if positions_2d and positions_3d is None:
        raise DwbenchError("--positions-2d needs --positions-3d")
    if positions_3d is not None:
        from .videopose3d import load_videopose3d
        return (load_videopose3d(positions_3d, list(positions_2d), subjects=subjects),
                [Path(positions_3d), *map(Path, positions_2d)], "videopose3d")
    if toolbox_pkl is not None:
        from .h36m_toolbox import load_toolbox
        files = [Path(toolbox_pkl)] + ([Path(toolbox_cameras)] if toolbox_cameras else [])
        return load_toolbox(toolbox_pkl, toolbox_cameras, subjects=subjects), files, "h36m-toolbox"
    if mmpose_npz is not None:
        if mmpose_cameras is None:
            raise DwbenchError("--mmpose-npz needs --mmpose-cameras (mmpose's cameras.pkl)")
        from .mmpose import load_mmpose_h36m
        return (load_mmpose_h36m(mmpose_npz, mmpose_cameras, subjects=subjects),
                [Path(mmpose_npz), Path(mmpose_cameras)], "mmpose")
    from .expmap import load_expmap_dir
    seqs = load_expmap_dir(expmap_dir, subjects=subjects)
    return seqs, sorted(Path(expmap_dir).rglob("S*.txt")), "expmap"


def prepare_h36m(out: str | os.PathLike, *, split: str = "all", subjects: list[str] | None = None,
                 positions_3d=None, positions_2d=(), toolbox_pkl=None, toolbox_cameras=None, mmpose_npz=None,
                 mmpose_cameras=None, expmap_dir=None, **build_opts) -> Path:
    """``dwbench prepare h36m``: one Human3.6M release form (see :func:`h36m_sequences`) -> a store.

    ``**build_opts``: :func:`dwbench.data.prepare.build_store`'s options (sources, heatmaps, ..., jobs, quiet)."""
    from ..prepare import build_store

    seqs, files, form = h36m_sequences(subjects=subjects, positions_3d=positions_3d, positions_2d=positions_2d,
                                       toolbox_pkl=toolbox_pkl, toolbox_cameras=toolbox_cameras,
                                       mmpose_npz=mmpose_npz, mmpose_cameras=mmpose_cameras, expmap_dir=expmap_dir)
    seqs = _filter_split(seqs, split)
    config = {"command": "prepare h36m", "form": form, "split": split, "subjects": subjects}
    return build_store(seqs, out, dataset="h36m", config=config, inputs=files, total=len(seqs),
                       **{"sources": ["gt"], **build_opts})


def prepare_3dhp(root: str | os.PathLike, out: str | os.PathLike, *, views=(0, 2, 7, 8), test: bool = False,
                 subjects: list[str] | None = None, **build_opts) -> Path:
    """``dwbench prepare 3dhp``: MPI-INF-3DHP training sequences (or, with ``test``, the test set) -> a store.

    ``**build_opts``: :func:`dwbench.data.prepare.build_store`'s options (sources, heatmaps, ..., jobs, quiet)."""
    from ..prepare import build_store
    from .mpi_inf_3dhp import load_mpi_inf_3dhp

    seqs = load_mpi_inf_3dhp(root, views=views, test=test, subjects=subjects)
    fps = sorted({s.fps for s in seqs})
    if len(fps) > 1:
        raise DwbenchError(f"the selected sequences have different frame rates ({fps} Hz) and a store has one: "
                           f"select subjects of one rate with --subjects (e.g. TS1,TS2,TS3,TS4)", root)
    files = sorted(Path(root).rglob("annot_data.mat" if test else "annot.mat"))
    config = {"command": "prepare 3dhp", "views": list(views), "test": test, "subjects": subjects}
    return build_store(seqs, out, dataset="3dhp", config=config, inputs=files, total=len(seqs),
                       **{"sources": ["gt"], **build_opts})
