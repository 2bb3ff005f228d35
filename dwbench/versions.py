"""The schema version of each kind of file dwbench writes, and the one place where older versions are read.

Every persisted artefact carries ``schema_version`` (:data:`KEY`): the store (a file attribute), a training
checkpoint (``checkpoint.pt`` and ``model.pt``: a top-level key of the saved dict), a run's ``metrics.json`` and a
sweep cell's ``config.json`` / ``job.json``. A reader hands what it loaded (a plain dict: the file's JSON, the
checkpoint's dict, the store's file attributes) to :func:`migrate`, which brings any version dwbench wrote to the
current one through that kind's ordered steps ``vN -> vN+1`` and refuses a newer or an unknown version in one
line naming the file and what to do. The readers after it see the current version only, so a rule for reading an
older version lives here, as a step, and nowhere else (defaults of fields that are optional within one version,
such as the report's for metrics.json fields added within version 1, stay with their readers).

Version 0 is a file without the key (its kind had no version yet). A step is a pure function from the dict of
version N to the dict of version N+1 (it copies what it changes and never mutates its argument). A change of a
kind's format bumps :attr:`Kind.current` and appends the step that fills in or renames what the older files lack.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any, Callable

from .errors import DwbenchError

#: the key (attribute) holding an artefact's schema version
KEY = "schema_version"

Step = Callable[[dict], dict]


@dataclass(frozen=True)
class Kind:
    """One kind of artefact.

    Attributes:
        what: how an error line names it ("checkpoint", "metrics.json").
        current: the version the writers stamp.
        oldest: the oldest version that can be read (0: files without the key can be migrated).
        unversioned: the version of a file without the key; ``None``: such a file is refused.
        steps: ``steps[i]`` brings version ``oldest + i`` to ``oldest + i + 1``; ``current - oldest`` of them.
        redo: how the user makes the file again with this dwbench (a file of a version it cannot read).
    """

    what: str
    current: int
    oldest: int
    unversioned: int | None
    steps: tuple[Step, ...]
    redo: str


def _checkpoint_0_to_1(ck: dict) -> dict:
    """Checkpoints and ``model.pt`` files without a version (version 0) -> version 1.

    What they may lack gets the value that reproduces how they were trained:

    - ``train_config.val_every``: absent when None (unset, or no such option yet): None, validation at the end of
      each epoch only;
    - a resumable checkpoint's (one with an ``optimizer``) ``timing``, ``extended``, ``elapsed_s`` and
      ``validation_due``: no timing rows, never extended, 0 s of training, no validation pending; a ``model.pt``'s
      ``timing`` and ``extended``: none;
    - a ``densewarper`` architecture's ``warp_input``: ``own`` (what the warps moved where the option is absent).
    """
    ck = dict(ck)
    tc = ck.get("train_config")
    if isinstance(tc, dict) and "val_every" not in tc:
        ck["train_config"] = {**tc, "val_every": None}
    resumable = "optimizer" in ck
    for key, empty in (("timing", []), ("extended", []), ("elapsed_s", 0.0), ("validation_due", False)):
        if key not in ck and (resumable or key in ("timing", "extended")):
            ck[key] = empty
    cfg = ck.get("config")
    if ck.get("method") == "densewarper" and isinstance(cfg, dict) and isinstance(cfg.get("arch"), dict) \
            and "warp_input" not in cfg["arch"]:
        ck["config"] = {**cfg, "arch": {**cfg["arch"], "warp_input": "own"}}
    return ck


def _metrics_0_to_1(m: dict) -> dict:
    """A metrics.json without a version -> version 1.

    The version came with its JSON Schema and no field changed with it, so only the version is added. (Fields
    added within version 1, such as ``source_profile``, ``device``, ``excluded``, ``no_gt3d`` or ``train_dir``,
    may be absent from a version-1 file as well: the report reads each of them as "not recorded".)"""
    return dict(m)


def _sweep_cell_0_to_1(work: dict) -> dict:
    """A sweep cell's ``job.json``/``config.json`` without a version: the same fields."""
    return dict(work)


KINDS: dict[str, Kind] = {
    # the store's reader has no steps: a store of another version is refused (`dwbench prepare` rewrites it)
    "store": Kind("store", 1, 1, None, (), "rerun `dwbench prepare`"),
    "checkpoint": Kind("checkpoint", 1, 0, 0, (_checkpoint_0_to_1,), "rerun `dwbench train` into a new folder"),
    "metrics": Kind("metrics.json", 1, 0, 0, (_metrics_0_to_1,), "rerun `dwbench run`"),
    "sweep cell": Kind("sweep cell configuration", 1, 0, 0, (_sweep_cell_0_to_1,),
                       "remove the cell's folder and rerun the sweep"),
}


def current(kind: str) -> int:
    """The version the writers of ``kind`` stamp."""
    return KINDS[kind].current


def stamped(kind: str, obj: dict) -> dict:
    """``obj`` with the current version of ``kind`` as its first key (what a writer saves)."""
    return {KEY: KINDS[kind].current, **{k: v for k, v in obj.items() if k != KEY}}


def version_of(kind: str, obj: dict, where: str | os.PathLike | None = None) -> int:
    """The schema version ``obj`` declares (:attr:`Kind.unversioned` without the key); a value that is not a
    whole number, or a missing key where the kind has no unversioned files, is refused naming ``where``."""
    k = KINDS[kind]
    if KEY not in obj:
        if k.unversioned is None:
            raise DwbenchError(f"{k.what} has no {KEY}: not one dwbench wrote; {k.redo}", where)
        return k.unversioned
    v: Any = obj[KEY]
    if hasattr(v, "item") and getattr(v, "ndim", 1) == 0:  # a numpy scalar (an HDF5 attribute)
        v = v.item()
    if isinstance(v, bool) or not isinstance(v, int):
        raise DwbenchError(f"{k.what} {KEY} {v!r:.40} is not a version dwbench wrote (it reads "
                           f"{_known(k)}); {k.redo}", where)
    return v


def _known(k: Kind) -> str:
    """The versions ``k`` reads, in words ("version 1, or none")."""
    lo = max(k.oldest, 1)
    known = f"version {k.current}" if lo == k.current else f"versions {lo} to {k.current}"
    return known + (", or none" if k.oldest == 0 and k.unversioned == 0 else "")


def migrate(kind: str, obj: dict, where: str | os.PathLike | None = None) -> dict:
    """``obj`` (the loaded dict of an artefact of ``kind``: a key of :data:`KINDS`) brought to the current
    version, with ``schema_version`` set to it; ``obj`` itself is not changed.

    Raises:
        DwbenchError naming ``where`` (the file): a version newer than this dwbench reads, one it never wrote
        (older than :attr:`Kind.oldest`, not a whole number), or no version where the kind requires one.
    """
    k = KINDS[kind]
    if not isinstance(obj, dict):
        raise DwbenchError(f"not a dwbench {k.what} (not a mapping)", where)
    v = version_of(kind, obj, where)
    if v > k.current:
        raise DwbenchError(f"{k.what} schema version {v} is newer than this dwbench reads (up to {k.current}): "
                           f"upgrade dwbench to read it, or {k.redo} with this dwbench", where)
    if v < k.oldest:
        raise DwbenchError(f"{k.what} schema version {v} is not one this dwbench reads ({_known(k)}); {k.redo}",
                           where)
    out = dict(obj)
    for step in k.steps[v - k.oldest:]:
        out = step(out)
    out[KEY] = k.current
    return out


def _check_kinds() -> None:
    for name, k in KINDS.items():
        if len(k.steps) != k.current - k.oldest:
            raise AssertionError(f"{name}: {len(k.steps)} migration steps for versions {k.oldest} to {k.current}")


_check_kinds()
