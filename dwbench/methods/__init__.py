"""The method registry: every 3D pose method of the benchmark, by name.

The modules of :data:`METHOD_MODULES` each define :class:`dwbench.methods.base.Method` subclasses decorated with
``@register("name")``; they are imported on first use of :data:`METHODS` (:func:`available`), which keeps torch
out of commands that need no method. The other modules of the package (``base``, ``observations``, the nets
``adafuse_net`` and ``mcc_net``) are building blocks, not methods.
"""

from __future__ import annotations

import importlib
from typing import Callable

from ..errors import DwbenchError
from .base import Method

METHODS: dict[str, type[Method]] = {}

#: the modules that register methods (the registry lists their methods sorted by name)
METHOD_MODULES = ("triangulate", "interpolate", "mcc", "adafuse", "densewarper")
_discovered = False


def register(name: str) -> Callable[[type[Method]], type[Method]]:
    """Class decorator: add a :class:`Method` subclass to :data:`METHODS` under ``name``."""
    def deco(cls: type[Method]) -> type[Method]:
        if name in METHODS and METHODS[name] is not cls:
            raise DwbenchError(f"method {name!r} is registered twice ({METHODS[name].__module__}, {cls.__module__})")
        cls.name = name
        METHODS[name] = cls
        return cls
    return deco


def _discover() -> None:
    global _discovered
    if _discovered:
        return
    _discovered = True
    for module in METHOD_MODULES:
        importlib.import_module(f"{__name__}.{module}")


def available() -> list[str]:
    """Sorted names of the registered methods."""
    _discover()
    return sorted(METHODS)


def get_method(name: str, **options) -> Method:
    """An instance of method ``name`` built with its options (``fill="linear"``, ``checkpoint=...``)."""
    _discover()
    if name not in METHODS:
        raise DwbenchError(f"unknown method {name!r} (available: {', '.join(available())})")
    return METHODS[name](**options)


def make_train_task(name: str, store, **options):
    """The :class:`dwbench.train.TrainTask` of learned method ``name`` on ``store`` (its class's ``train_task``
    classmethod, given the training options: ``source``, ``input``, ``interval``, method-specific ones)."""
    _discover()
    if name not in METHODS:
        raise DwbenchError(f"unknown method {name!r} (available: {', '.join(available())})")
    cls = METHODS[name]
    if not cls.learned:
        trained = ", ".join(n for n in available() if METHODS[n].learned)
        raise DwbenchError(f"method {name!r} is not trained (trainable: {trained or 'none'})")
    return cls.train_task(store, **cls.check_train_options(options))


def train_method(name: str, store, out, *, quiet: bool = False, options: dict | None = None, device: str = "cpu",
                 **train_options):
    """Train learned method ``name`` on ``store`` into folder ``out`` (resuming a killed run there).

    ``train_options`` are :class:`dwbench.train.TrainConfig` fields (``epochs``, ``max_steps``, ``batch_size``,
    ``lr``, ``seed``, ...); those left ``None`` take the method's ``train_defaults``. ``options`` go to the
    method's training task; ``device`` is where it trains (:func:`dwbench.train.train`). Returns the final record
    of :func:`dwbench.train.train`.
    """
    from ..options import check_options
    from ..train import TrainConfig, train

    unknown = sorted(set(train_options) - set(TrainConfig.options()))
    if unknown:
        raise DwbenchError(f"training has no setting {unknown[0]!r} (known: {', '.join(TrainConfig.options())})")
    given = {k: v for k, v in train_options.items() if v is not None}
    checked = check_options("training", TrainConfig.options(), given)
    given = {k: checked[k] for k in given}
    task = make_train_task(name, store, **(options or {}))
    cfg = TrainConfig(**{**METHODS[name].train_defaults, **given})
    return train(task, out, cfg, quiet=quiet, inputs=[store], device=device)


__all__ = ["METHODS", "Method", "register", "get_method", "available", "make_train_task", "train_method"]
