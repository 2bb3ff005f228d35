"""Typed options of methods and training tasks, declared once and checked in one place.

A method (or its training task) declares each option as an :class:`Option`: default, type, what it accepts
and one line of help. :func:`check_options` coerces what the CLI (``--option KEY=VALUE``, parsed as YAML
scalars), a sweep's YAML or Python gave, and refuses an unknown name or a bad value with one line naming the
option, the value and what is accepted. ``dwbench options METHOD`` lists them (:func:`describe`).

No torch here: the CLI and the sweep planner check options before anything heavy is imported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from .errors import DwbenchError

_TRUE = ("true", "yes", "on", "1")
_FALSE = ("false", "no", "off", "0")


@dataclass(frozen=True)
class Option:
    """One option.

    Attributes:
        default: the value when the option is not given (``None``: absent, e.g. a path to give).
        help: one line for ``dwbench options``.
        type: ``bool``, ``int``, ``float`` or ``str``; ``None`` infers it from ``default`` (``str`` for a None
            default).
        choices: the accepted values (of ``type``), if only some are.
        minimum: the smallest accepted number (ints and floats).
    """

    default: Any
    help: str
    type: type | None = None
    choices: tuple | None = None
    minimum: float | None = None

    @property
    def kind(self) -> type:
        if self.type is not None:
            return self.type
        return str if self.default is None else type(self.default)

    def accepted(self) -> str:
        """What the option accepts, in words."""
        if self.choices:
            return "one of " + ", ".join(str(c) for c in self.choices)
        kind = self.kind
        if kind is bool:
            return "true or false"
        what = {int: "a whole number", float: "a number"}.get(kind, "text")
        if self.minimum is not None and kind in (int, float):
            what += f" >= {self.minimum:g}"
        return what

    def coerce(self, value: Any) -> Any:
        """``value`` as this option's type; raises ``ValueError`` when it is not one."""
        if value is None:
            return None
        kind = self.kind
        if kind is bool:
            if isinstance(value, bool):
                out: Any = value
            elif isinstance(value, int) and value in (0, 1):
                out = bool(value)
            elif isinstance(value, str) and value.strip().lower() in _TRUE + _FALSE:
                out = value.strip().lower() in _TRUE
            else:
                raise ValueError
        elif kind is int:
            if isinstance(value, bool):
                raise ValueError
            if isinstance(value, str):
                value = float(value.strip()) if value.strip() else math.nan
            if isinstance(value, float) and (not math.isfinite(value) or value != int(value)):
                raise ValueError
            if not isinstance(value, (int, float)):
                raise ValueError
            out = int(value)
        elif kind is float:
            if isinstance(value, bool) or not isinstance(value, (int, float, str)):
                raise ValueError
            out = float(value)
            if not math.isfinite(out):
                raise ValueError
        else:
            if isinstance(value, (dict, list, tuple, set)):
                raise ValueError
            out = str(value) if not isinstance(value, str) else value
        if self.choices is not None and out not in self.choices:
            raise ValueError
        if self.minimum is not None and kind in (int, float) and out < self.minimum:
            raise ValueError
        return out


def check_options(owner: str, declared: dict[str, Option], given: dict[str, Any]) -> dict[str, Any]:
    """Every option of ``declared`` with its value: ``given`` (``None`` = not given) coerced, else the default.

    Raises :class:`DwbenchError` naming ``owner`` (``"method 'triangulate'"``), the option, the value and what
    is accepted, for an unknown option or a value of the wrong kind.
    """
    unknown = sorted(k for k, v in given.items() if k not in declared and v is not None)
    if unknown:
        names = ", ".join(sorted(declared)) or "none"
        raise DwbenchError(f"{owner} has no option {unknown[0]!r} (accepted: {names})")
    out = {}
    for name, opt in declared.items():
        value = given.get(name)
        if value is None:
            out[name] = opt.default
            continue
        try:
            out[name] = opt.coerce(value)
        except (TypeError, ValueError, OverflowError):
            raise DwbenchError(f"{owner}: option {name}={value!r} is not {opt.accepted()}") from None
    return out


def describe(declared: dict[str, Option]) -> list[str]:
    """One line per option: ``name  (accepts, default D)  help``."""
    width = max((len(k) for k in declared), default=0)
    lines = []
    for name, opt in sorted(declared.items()):
        default = "none" if opt.default is None else str(opt.default).lower() if isinstance(opt.default, bool) \
            else str(opt.default)
        lines.append(f"  {name:<{width}}  {opt.help} ({opt.accepted()}; default {default})")
    return lines
