"""The prepare pipeline: SequenceData -> 2D sources -> crops and heatmaps -> a store.

Every ``dwbench prepare ...`` command ends in :func:`build_store`. Crops are square boxes around the *ground-truth*
2D joints of each view and frame (padding 1.25), shared by every source of that view and frame, like the official
DenseWarper code (crops from GT boxes), or with ``crop_from="source"`` around each source's own 2D joints; a
detector's own heatmaps keep their own affine.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable, cast

import numpy as np

from ..console import progress_bar
from ..errors import DwbenchError
from ..geometry.camera import project
from ..provenance import config_hash, provenance
from .. import interrupts
from ..outputs import output_lock, refuse_foreign_file, refuse_own_input
from . import specs
from .heatmaps import (DEFAULT_TRUNCATE, check_truncate, crop_boxes, default_sigma, gt_modes, heatmap_affines,
                       heatmap_params)
from .sequence import SequenceData, Source2D
from .prepare_spec import CROP_FROM, CROP_SIZE, HEATMAP_MODES, HEATMAP_SIZE
from .store import SCHEMA_VERSION, SourceHeatmaps, StoreWriter, is_store_file

if TYPE_CHECKING:
    import concurrent.futures as cf




def gt_keypoints(seq: SequenceData) -> np.ndarray:
    """Projection of ``seq.gt3d`` (T, J, 3) world mm through each camera with its distortion -> (V, T, J, 2) px."""
    return np.stack([project(cam, seq.gt3d) for cam in seq.cameras]).astype(np.float32)


def parse_source(source: str) -> tuple[str, str, dict]:
    """Split a 2D-source string into (store name, kind, options).

    ``"gt"`` -> ``("gt", "gt", {})``; ``"synthetic:sb-like,seed=3"`` -> ``("synthetic:sb-like,seed=3",
    "synthetic", {"profile": "sb-like", "seed": 3})``; ``"synthetic:sb-systematic,share=0.25"`` -> its
    options with ``"share": 0.25`` (profiles with a systematic part only); ``"heatmaps:PATH"`` ->
    ``("heatmaps:<file stem>", "heatmaps", {"path": PATH})``, ``"keypoints:PATH"`` likewise with kind
    ``"keypoints"``; anything else is a source a converter read (``"cpn"``).
    """
    for kind in ("heatmaps", "keypoints"):
        if source.strip().startswith(f"{kind}:"):              # a path: its spaces are its own
            path = Path(source.strip()[len(kind) + 1:])
            return f"{kind}:{path.stem}", kind, {"path": path}
    source = source.strip().replace(" ", "")
    if not source:
        raise DwbenchError("empty 2D source name")
    if source == "gt":
        return source, "gt", {}
    if source.startswith("synthetic:"):
        profile, *opts = source[len("synthetic:"):].split(",")
        options: dict = {"profile": profile}
        if not profile:
            raise DwbenchError(f"source {source!r}: name a profile, e.g. synthetic:sb-like")
        for o in opts:
            key, _, value = o.partition("=")
            if key == "seed" and value.lstrip("-").isdigit():
                options["seed"] = int(value)
            elif key == "share":
                options["share"] = _share(source, value)
            else:
                raise DwbenchError(f"source {source!r}: the options are seed=N and share=S (profiles with a "
                                   f"systematic part), got {o!r}")
        if "share" in options:
            from .synthetic import systematic_share
            systematic_share(profile, options["share"])
        return source, "synthetic", options
    if source.startswith("render:"):
        from .render_source import parse_render

        return source, "render", parse_render(source[len("render:"):])
    return source, "given", {}


def _render_model_file() -> Path:
    """The network file of the ``render:`` sources (refused in one line naming the extra when not installed)."""
    from .blazepose import model_path

    return model_path()


def _share(source: str, value: str) -> float:
    """The number after ``share=`` (its range is the profile's to check: :func:`.synthetic.systematic_share`)."""
    try:
        return float(value)
    except ValueError:
        raise DwbenchError(f"source {source!r}: share must be a number in [0, 1], got {value!r}") from None


def heatmap_source(seq: SequenceData, path: Path) -> Source2D:
    """A researcher's own heatmaps (``--source heatmaps:PATH``, the format of ``data_specs/heatmaps.md``): an HDF5
    file with a group per sequence, a folder of one file per sequence or one npz with ``<seq>/heatmaps`` keys;
    channels joined to h36m17 by name, maps padded to square. The heatmaps stay lazy (read in frame blocks by the
    store writer, :class:`dwbench.data.heatmap_import.ImportedHeatmaps`); the keypoints are their argmax with
    sub-pixel refinement through the inverse affine, the confidence the peak clipped to [0, 1]."""
    from .heatmap_import import ImportedHeatmaps

    hm = ImportedHeatmaps(path, seq.name, seq.n_views, seq.n_frames)
    kp, conf = hm.decode()
    # cast: the lazy reader stands in for the (V, T, J, H, W) array, indexed like one in frame blocks
    return Source2D(keypoints=kp, confidence=conf, heatmaps=cast(np.ndarray, hm),
                    heatmap_affine=hm.affine.astype(np.float32),
                    attrs={"kind": "heatmaps", "file": Path(path).name})


def make_source(seq: SequenceData, source: str, gt2d: np.ndarray, seed: int) -> Source2D:
    """The 2D source ``source`` of ``seq`` (see :func:`parse_source`); ``gt2d`` (V, T, J, 2) px."""
    name, kind, opts = parse_source(source)
    if kind == "gt":
        return Source2D(keypoints=gt2d, confidence=np.ones(gt2d.shape[:-1], np.float32), attrs={"kind": "gt"})
    if kind == "synthetic":
        try:
            from .synthetic import synthesize
        except ImportError:
            raise DwbenchError(f"source {source!r}: synthetic 2D sources are not available in this build "
                               f"(dwbench.data.synthetic is missing)") from None
        src = synthesize(gt2d, seq.cameras, opts["profile"], seed=opts.get("seed", seed), key=seq.name,
                         fps=seq.fps, gt3d=seq.gt3d, share=opts.get("share"))
        src.attrs = {"kind": "synthetic", "profile": opts["profile"], "seed": opts.get("seed", seed),
                     **(src.attrs or {})}
        return src
    if kind == "heatmaps":
        return heatmap_source(seq, opts["path"])
    if kind == "keypoints":
        # like a given source (cpn): the store renders its heatmaps from the keypoints and confidence
        from .keypoint_import import imported_keypoints

        kp, conf = imported_keypoints(opts["path"], seq.name, seq.n_views, seq.n_frames, cameras=seq.cameras)
        return Source2D(keypoints=kp, confidence=conf, attrs={"kind": "keypoints", "file": Path(opts["path"]).name})
    if kind == "render":
        from .render_source import render_source

        return render_source(seq, gt2d, opts, seed)
    if name not in seq.sources:
        raise DwbenchError(f"{seq.name}: unknown 2D source {source!r}: use gt, synthetic:PROFILE[,seed=N] or one "
                           f"the dataset provides ({', '.join(sorted(seq.sources)) or 'none'})")
    return seq.sources[name]


def source_heatmaps(src: Source2D, affine: np.ndarray, *, mode: str, size: int, crop_size: int,
                    sigma: float, truncate: float | None = DEFAULT_TRUNCATE,
                    params: np.ndarray | None = None) -> SourceHeatmaps:
    """Heatmap description of one source: modes -> params in heatmap px through the crop ``affine`` (V, T, 2, 3)
    (or ``params`` as given: the ones a synthetic detector's answer was read out of)."""
    if mode == "none":
        return SourceHeatmaps(mode="none", size=size, crop_size=crop_size, affine=affine)
    if src.heatmaps is not None:
        if src.heatmap_affine is None:
            raise DwbenchError("a source with its own heatmaps must give their heatmap_affine")
        hm = src.heatmaps if hasattr(src.heatmaps, "shape") else np.asarray(src.heatmaps)  # lazy: read in blocks
        return SourceHeatmaps(mode="dense", size=int(hm.shape[-1]), crop_size=crop_size,
                              affine=np.asarray(src.heatmap_affine), dense=hm)
    if params is None:
        if src.modes is None:
            modes = gt_modes(src.keypoints)
            modes[..., 3] *= (np.asarray(src.confidence) > 0)[..., None]   # a joint not seen: an empty heatmap
        else:
            modes = np.asarray(src.modes, dtype=np.float32)
        params = heatmap_params(modes, affine, sigma)
    return SourceHeatmaps(mode=mode, size=size, crop_size=crop_size, affine=affine, params=params,
                          truncate=truncate)


def _progress(quiet: bool):
    """The prepare bar: sequences done, and the frame-views written per second."""
    from rich.progress import ProgressColumn
    from rich.text import Text

    class FrameViewRate(ProgressColumn):
        def render(self, task):
            fv = task.fields.get("frame_views", 0)
            el = task.elapsed or 0.0
            return Text(f"{fv / el:,.0f} frame-views/s" if el > 0 else "")

    return progress_bar(not quiet, "seq", extra=(FrameViewRate(),))


def n_jobs(jobs: int | None) -> int:
    """Worker processes for ``jobs``: 0 or None = one per CPU this process may use."""
    if jobs is None or int(jobs) == 0:
        return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    if int(jobs) < 0:
        raise DwbenchError(f"--jobs must be >= 0 (0 = one per CPU), got {jobs}")
    return int(jobs)


def _store_plan(dataset: str, sources: list[str], heatmaps: str, heatmap_size: int, crop_size: int,
                sigma: float | None, truncate: float | None, seed: int, config: dict | None, inputs: list,
                crop_from: str) -> tuple[dict, str, dict]:
    """:func:`build_store`'s options checked, and what follows from them: (provenance, part key, render options
    of :func:`write_part`). The part key hashes everything a part depends on, so changed options or inputs never
    reuse an old part."""
    if heatmaps not in HEATMAP_MODES:
        raise DwbenchError(f"unknown heatmap mode {heatmaps!r} (known: {', '.join(HEATMAP_MODES)})")
    if not sources:
        raise DwbenchError("no 2D source requested (use --source gt)")
    parsed = [parse_source(s) for s in sources]
    names = [name for name, _, _ in parsed]
    if len(set(names)) != len(names):
        raise DwbenchError(f"2D source listed twice: {', '.join(names)}")
    if int(heatmap_size) < 4 or int(crop_size) < 1:
        raise DwbenchError(f"heatmap size must be >= 4 px and crop size >= 1 px, got {heatmap_size}, {crop_size}")
    sigma = default_sigma(heatmap_size) if sigma is None else float(sigma)
    truncate = check_truncate(truncate)
    if crop_from not in CROP_FROM:
        raise DwbenchError(f"--crop-from must be one of {', '.join(CROP_FROM)}, got {crop_from!r}")
    options = {"dataset": dataset, "sources": names, "heatmaps": heatmaps, "heatmap_size": int(heatmap_size),
               "crop_size": int(crop_size), "sigma": sigma, "truncate": truncate, "seed": int(seed)}
    if crop_from != "gt":  # only when set, so that stores written before the option keep their part key
        options["crop_from"] = crop_from
    full_config = {**(config or {}), **options}
    # a heatmaps:PATH or keypoints:PATH source is an input like the dataset's files: its hash goes into
    # provenance and the part key
    from .heatmap_import import files_of

    heatmap_files = [f for _, kind, opts in parsed if kind in ("heatmaps", "keypoints")
                     for f in files_of(opts["path"], kind)]
    # so is the network file a render source runs: another model file is another detector
    model_files = [] if not any(kind == "render" for _, kind, _ in parsed) else [_render_model_file()]
    prov = provenance(full_config, seed, [*inputs, *heatmap_files, *model_files])
    key = config_hash({"schema_version": SCHEMA_VERSION, "config": full_config, "inputs": prov["inputs"],
                       "version": prov["version"]})
    render = {"heatmaps": heatmaps, "size": int(heatmap_size), "crop_size": int(crop_size), "sigma": sigma,
              "truncate": truncate, "seed": int(seed), "crop_from": crop_from}
    return prov, key, render


def build_store(sequences: Iterable[SequenceData], out: str | os.PathLike, *, dataset: str, sources: list[str],
                heatmaps: str = "params", heatmap_size: int = HEATMAP_SIZE, crop_size: int = CROP_SIZE,
                sigma: float | None = None,
                truncate: float | None = DEFAULT_TRUNCATE, seed: int = 0, config: dict | None = None,
                inputs: Iterable[str | os.PathLike] = (), quiet: bool = False, total: int | None = None,
                jobs: int | None = 1, crop_from: str = "gt", overwrite: bool = False) -> Path:
    """Write the store ``out`` from ``sequences`` (crash-safe and resumable, see :class:`StoreWriter`).

    Args:
        sequences: what a converter yields (ground truth, cameras, optional detector sources).
        out: store path.
        dataset: the ``dataset`` attribute (``sample``, ``motion``, ``h36m``...).
        sources: 2D source specs (:func:`parse_source`), e.g. ``["gt", "synthetic:sb-like"]``.
        heatmaps: ``none``, ``dense`` or ``params``.
        heatmap_size: H = W px; crop_size: the image crop side px they stand for (metadata).
        sigma: base Gaussian sigma in heatmap px (default :func:`dwbench.data.heatmaps.default_sigma`).
        truncate: half-width in sigmas of each rendered mode's window (default 3, the official generator's;
            None: whole Gaussians).
        seed: default seed of synthetic sources.
        config: the command's options, recorded in the provenance and the part key.
        inputs: input files, hashed into the provenance (so changed inputs never reuse old parts).
        quiet: hide the progress bar.
        total: number of sequences, for the progress bar's ETA (optional).
        jobs: worker processes that render and write sequence parts side by side (0 = one per CPU). Each part
            depends on its sequence only, so the store is identical for every ``jobs``.
        crop_from: ``gt`` (every source's heatmaps in the crop around the GT joints, like the official code) or
            ``source`` (each source in the crop around its own 2D joints, as a detector pipeline would crop).
        overwrite: replace a file at ``out`` that is not a dwbench store (refused otherwise; an existing store is
            replaced, and ``out`` may never be one of ``inputs``).

    Returns:
        the store path.
    """
    inputs = list(inputs)
    refuse_own_input(out, inputs)
    refuse_foreign_file(out, is_store_file, "store", overwrite)
    prov, key, render = _store_plan(dataset, sources, heatmaps, heatmap_size, crop_size, sigma, truncate, seed,
                                    config, inputs, crop_from)
    workers = n_jobs(jobs)
    skel = specs.skeleton("h36m17")
    with output_lock(out):  # one writer per output: a second one is refused, naming this one's PID
        writer = None
        with interrupts.deferred(), _progress(quiet) as bar, _Workers(workers) as pool:
            task = bar.add_task(Path(out).name, total=total, frame_views=0)

            def done(frame_views: int) -> None:
                bar.update(task, advance=1, frame_views=bar.tasks[0].fields["frame_views"] + frame_views)

            for seq in sequences:
                seq.validate()
                if writer is None:
                    writer = StoreWriter(out, dataset=dataset, fps=seq.fps, n_views=seq.n_views,
                                         joint_names=list(skel.names), joint_parents=list(skel.parents),
                                         root_joint=skel.root, provenance=prov, part_key=key)
                if seq.gt3d.shape[1] != skel.n_joints:
                    raise DwbenchError(f"{seq.name}: {seq.gt3d.shape[1]} joints, stores hold the {skel.n_joints} "
                                       f"h36m17 joints")
                if writer.has_part(seq.name):
                    done(seq.n_frames * seq.n_views)
                    continue
                for name, fv in pool.submit(write_part, writer, seq, sources, render,
                                            key=(seq.name, seq.n_frames * seq.n_views)):
                    writer.adopt_part(name)
                    done(fv)
                interrupts.check()  # Ctrl-C / SIGTERM stop here, between whole parts
            for name, fv in pool.drain():
                assert writer is not None       # a part was submitted: its sequence made the writer
                writer.adopt_part(name)
                done(fv)
                interrupts.check()
        if writer is None:
            raise DwbenchError("no sequences to prepare (check the input folder and the subject filter)")
        return writer.finish()


def write_part(writer: StoreWriter, seq: SequenceData, sources: list[str], render: dict) -> None:
    """Render the sources of ``seq`` and write its part (in this process or a worker)."""
    writer.write_sequence(*_with_sources(seq, sources, **render))


class _Workers:
    """Runs sequence parts in ``n`` worker processes, at most ``2 * n`` sequences waiting in memory; ``n == 1``
    runs each part at once in this process. :meth:`submit` and :meth:`drain` return the keys of the parts that
    finished (in key order). A worker's error is raised here, in this process, and so printed once, as the
    command's one line; a worker prints nothing itself (its warnings are shown here, each once, as with one
    job: :func:`_in_worker`)."""

    def __init__(self, n: int):
        self.n = n
        self.pool: cf.ProcessPoolExecutor | None = None
        self.pending: dict[cf.Future, Any] = {}     # the futures of the parts running, and their keys
        self._warned: dict = {}  # the registry of the workers' warnings shown here (each shown once)

    def __enter__(self) -> "_Workers":
        if self.n > 1:
            import concurrent.futures as cf
            import multiprocessing as mp

            # spawn: a forked child of a process whose torch / OpenMP threads have run can deadlock
            self.pool = cf.ProcessPoolExecutor(self.n, mp_context=mp.get_context("spawn"),
                                               initializer=interrupts.worker_init)
        return self

    def submit(self, fn, *args, key) -> list:
        if self.pool is None:
            fn(*args)
            return [key]
        self.pending[self.pool.submit(_in_worker, fn, *args)] = key
        return self._collect(limit=2 * self.n)

    def drain(self) -> list:
        return self._collect(limit=1)

    def _collect(self, limit: int) -> list:
        """Wait until fewer than ``limit`` parts are pending; the keys of those that finished."""
        import concurrent.futures as cf

        keys = []
        while len(self.pending) >= limit:
            finished, _ = cf.wait(self.pending, return_when=cf.FIRST_COMPLETED)
            for fut in sorted(finished, key=lambda f: self.pending[f]):
                key = self.pending.pop(fut)
                try:
                    caught = fut.result()  # a worker's error (a DwbenchError included) is raised here
                except cf.process.BrokenProcessPool:
                    raise DwbenchError("a worker process died (killed, or out of memory); rerun the same "
                                       "command to resume") from None
                import warnings

                for message, category, filename, lineno in caught:
                    warnings.warn_explicit(message, category, filename, lineno, registry=self._warned)
                keys.append(key)
        return keys

    def __exit__(self, *exc):
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)
        return False


def _in_worker(fn, *args) -> list[tuple]:
    """``fn(*args)`` in a worker process, its warnings recorded instead of printed: ``[(message, category,
    filename, lineno)]``, each distinct one once, for the parent to show (every worker printing its own copy
    repeated the same line once per worker); a part that fails drops its warnings with it, the error says why."""
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fn(*args)
    return list(dict.fromkeys((str(w.message), w.category, w.filename, w.lineno) for w in caught))


def _with_sources(seq: SequenceData, sources: list[str], *, heatmaps: str, size: int, crop_size: int,
                  sigma: float, truncate: float | None, seed: int,
                  crop_from: str = "gt") -> tuple[SequenceData, dict[str, SourceHeatmaps]]:
    gt2d = gt_keypoints(seq)
    affine = heatmap_affines(*crop_boxes(gt2d), size)
    out = SequenceData(subject=seq.subject, action=seq.action, subaction=seq.subaction, gt3d=seq.gt3d,
                       cameras=seq.cameras, fps=seq.fps, split=seq.split, has_gt3d=seq.has_gt3d)
    hms: dict[str, SourceHeatmaps] = {}
    for source in sources:
        name = parse_source(source)[0]
        src = make_source(seq, source, gt2d, seed)
        # with crop_from=source a detector's box comes from its own main modes (its answer needs the crop)
        own = affine if crop_from == "gt" else heatmap_affines(
            *crop_boxes(src.keypoints, seen=src.confidence > 0), size)
        params = None
        if src.answer_is_heatmap:
            from .synthetic import read_out

            assert src.modes is not None        # answer_is_heatmap: the answer is read out of the modes
            kp, conf, params = read_out(src.modes, own, size, sigma, truncate)
            src = dataclasses.replace(src, keypoints=kp, confidence=conf)
        out.sources[name] = src
        hms[name] = source_heatmaps(src, own, mode=heatmaps, size=size, crop_size=crop_size, sigma=sigma,
                                    truncate=truncate, params=params)
    out.validate()
    return out, hms


# -- the prepare commands ---------------------------------------------------------------------
# Each takes its dataset's own options and passes ``**build_opts`` (sources, heatmaps, heatmap_size, crop_size, sigma,
# truncate, seed, jobs, quiet) to :func:`build_store`.

def prepare_sample(out: str | os.PathLike, *, max_frames: int | None = None, **build_opts) -> Path:
    """``dwbench prepare sample``: the embedded S1/S9 sample (:mod:`dwbench.data.sample`) -> a store."""
    from .sample import sample_path, sample_sequences

    seqs = list(sample_sequences(max_frames=max_frames))
    config = {"command": "prepare sample", "max_frames": max_frames}
    return build_store(seqs, out, dataset="sample", config=config, inputs=[sample_path()], total=len(seqs),
                       **{"sources": ["gt"], **build_opts})


def prepare_motion(motion_dir: str | os.PathLike, out: str | os.PathLike, *, subjects: list[str] | None = None,
                   rig: str = "h36m", max_frames: int | None = None, skip_outside: bool = False, **build_opts) -> Path:
    """``dwbench prepare motion``: Human3.6M motion files (``S<k>.npz``) seen by a camera rig -> a store."""
    from .motion import motion_files, motion_sequences

    files = motion_files(motion_dir, subjects)
    total = 0
    for f in files:  # count the clips without decoding them, for the progress bar
        with np.load(f) as z:
            total += sum(k.endswith("/rel") for k in z.files)
    config = {"command": "prepare motion", "subjects": [f.stem for f in files], "rig": rig,
              "max_frames": max_frames, "skip_outside": skip_outside}
    seqs = motion_sequences(motion_dir, subjects, rig=rig, max_frames=max_frames, skip_outside=skip_outside)
    return build_store(seqs, out, dataset="motion", config=config, inputs=files, total=total,
                       **{"sources": ["gt"], **build_opts})
