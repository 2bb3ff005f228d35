"""Dataset facts loaded from ``data_specs/`` (YAML/JSON): skeletons, actions, splits.

One loader for every fact; the rest of the code asks these functions.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from functools import lru_cache

import yaml

from ..errors import DwbenchError
from ..geometry.camera import data_specs_dir


@lru_cache(maxsize=None)
def load_yaml(name: str) -> dict:
    """Parse ``data_specs/<name>``."""
    path = data_specs_dir() / name
    with open(path) as f:
        return yaml.safe_load(f)


@lru_cache(maxsize=None)
def load_json(name: str) -> dict:
    """Parse the JSON file ``data_specs/<name>`` (shared: do not modify the result)."""
    return json.loads((data_specs_dir() / name).read_text())


@dataclass(frozen=True)
class Skeleton:
    """A joint layout: ``names`` (J,), ``parents`` (J,) with -1 at the root, left/right index lists."""

    name: str
    names: tuple[str, ...]
    parents: tuple[int, ...]
    left: tuple[int, ...]
    right: tuple[int, ...]
    root: int
    #: the same joints under other toolkits' names, same order (``{"mmpose": (...)}``)
    aliases: tuple[tuple[str, tuple[str, ...]], ...] = ()

    @property
    def n_joints(self) -> int:
        return len(self.names)

    @property
    def bones(self) -> list[tuple[int, int]]:
        """(parent, child) pairs in topological order."""
        return [(p, j) for j, p in enumerate(self.parents) if p >= 0]

    def names_in(self, toolkit: str) -> tuple[str, ...]:
        """The joint names as ``toolkit`` spells them (``"mmpose"``), in this layout's order; ``"dwbench"``
        gives :attr:`names`."""
        if toolkit == "dwbench":
            return self.names
        known = dict(self.aliases)
        if toolkit not in known:
            raise DwbenchError(f"skeleton {self.name!r} has no {toolkit!r} names (known: dwbench, "
                               f"{', '.join(sorted(known))})")
        return known[toolkit]

    def rename(self, toolkit: str) -> dict[str, str]:
        """``{dwbench name: toolkit name}`` (for ``DataFrame.rename``)."""
        return dict(zip(self.names, self.names_in(toolkit)))

    def flip_permutation(self) -> list[int]:
        """Joint permutation that swaps left and right."""
        perm = list(range(self.n_joints))
        for a, b in zip(self.left, self.right):
            perm[a], perm[b] = b, a
        return perm


@lru_cache(maxsize=None)
def skeleton(name: str = "h36m17") -> Skeleton:
    """The joint layout ``name`` from ``data_specs/skeletons.yaml``."""
    spec = load_yaml("skeletons.yaml")
    if name not in spec or "names" not in spec[name]:
        raise DwbenchError(f"unknown skeleton {name!r}")
    s = spec[name]
    aliases = tuple((k, tuple(v)) for k, v in sorted((s.get("aliases") or {}).items()))
    for toolkit, names in aliases:
        if len(names) != len(s["names"]):
            raise DwbenchError(f"skeleton {name!r}: {len(names)} {toolkit} names for {len(s['names'])} joints")
    return Skeleton(name=name, names=tuple(s["names"]), parents=tuple(s.get("parents", [-1] * len(s["names"]))),
                    left=tuple(s.get("left", [])), right=tuple(s.get("right", [])), root=int(s.get("root", 0)),
                    aliases=aliases)


def joint_mapping(src: str, dst: str = "h36m17") -> list[int]:
    """Indices into layout ``src`` that give layout ``dst`` (``data_specs/skeletons.yaml``)."""
    spec = load_yaml("skeletons.yaml")
    key = f"to_{dst}"
    if src not in spec or key not in spec[src]:
        raise DwbenchError(f"no joint mapping from {src!r} to {dst!r}")
    return list(spec[src][key])


# -- actions ---------------------------------------------------------------------------------

@lru_cache(maxsize=1)
def _actions() -> list[dict]:
    return load_yaml("h36m_actions.yaml")["actions"]


def actions() -> list[str]:
    """The 15 canonical Human3.6M action names in the paper's column order."""
    return [a["name"] for a in _actions()]


def action_short(name: str) -> str:
    """Table abbreviation of a canonical action (``"WalkDog"`` -> ``"WalkD"``)."""
    for a in _actions():
        if a["name"] == name:
            return a["short"]
    return name


def _key(text: str) -> str:
    return re.sub(r"[\s_\-]", "", text).lower()


def split_action(raw: str) -> tuple[str, int]:
    """Canonical action and sub-action of a raw sequence name.

    ``"Walking 1"`` -> ``("Walking", 1)``; ``"TakingPhoto"`` -> ``("Photo", 0)``;
    ``"walkingdog_2"`` -> ``("WalkDog", 2)``. Raises :class:`DwbenchError` for anything that is not one of
    the 15 actions.
    """
    m = re.match(r"^(.*?)[\s_\-]*(\d*)$", raw.strip())
    base, num = (m.group(1), m.group(2)) if m else (raw, "")
    k = _key(base)
    for a in _actions():
        if k == _key(a["name"]) or k in a["aliases"]:
            return a["name"], int(num) if num else 0
    raise DwbenchError(f"{raw!r} is not one of the 15 Human3.6M actions ({', '.join(actions())})")


def canonical_action(raw: str) -> str:
    """The canonical action name of a raw sequence name (see :func:`split_action`)."""
    return split_action(raw)[0]


def action_from_id(action_id: int) -> str:
    """Human3.6M action id (2..16, H36M-Toolbox / metadata.xml) -> canonical name."""
    ids = load_yaml("h36m_actions.yaml")["action_ids"]
    if int(action_id) not in ids:
        raise DwbenchError(f"Human3.6M action id {action_id} is not in 2..16")
    return ids[int(action_id)]


def default_split(subject: str) -> str:
    """``"train"`` or ``"test"`` for a Human3.6M subject under the standard split, else ``"other"``."""
    split = load_yaml("h36m_actions.yaml")["split"]
    for name, subjects in split.items():
        if subject in subjects:
            return name
    return "other"
