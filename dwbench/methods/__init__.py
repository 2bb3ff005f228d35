"""The method registry: every 3D pose method of the benchmark, by name.

Each module of this package defines one :class:`dwbench.methods.base.Method` subclass decorated with
``@register("name")``. The modules are discovered on first use of :data:`METHODS` (:func:`available`), so a
method that is not implemented is simply absent from ``dwbench run --method``.
"""

from __future__ import annotations

import importlib
import pkgutil
from typing import Callable

from ..errors import DwbenchError
from .base import Method

METHODS: dict[str, type[Method]] = {}

# Modules of this package that are helpers, not methods.
_NOT_METHODS = {"base", "observations"}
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
    for info in pkgutil.iter_modules(__path__):
        if not info.name.startswith("_") and info.name not in _NOT_METHODS:
            importlib.import_module(f"{__name__}.{info.name}")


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
    if not cls.learned or not hasattr(cls, "train_task"):
        trained = ", ".join(n for n in available() if METHODS[n].learned and hasattr(METHODS[n], "train_task"))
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
    from ..train import TrainConfig, train

    task = make_train_task(name, store, **(options or {}))
    given = {k: v for k, v in train_options.items() if v is not None}
    cfg = TrainConfig(**{**getattr(METHODS[name], "train_defaults", {}), **given})
    return train(task, out, cfg, quiet=quiet, inputs=[store], device=device)


__all__ = ["METHODS", "Method", "register", "get_method", "available", "make_train_task", "train_method"]
