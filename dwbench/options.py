"""Typed options of methods and training tasks, declared once and checked in one place.

A method (or its training task) declares each option as an :class:`Option`: default, type, what it accepts
and one line of help. :func:`check_options` coerces what the CLI (``--option KEY=VALUE``, parsed as YAML
scalars), a sweep's YAML or Python gave, and refuses an unknown name or a bad value with one line naming the
option, the value and what is accepted. ``dwbench options METHOD`` lists them (:func:`describe`).

No torch here: the CLI and the sweep planner check options before anything heavy is imported.
"""

from __future__ import annotations

import builtins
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
        maximum: the largest accepted number.
        above: numbers must be strictly greater than this (a learning rate > 0).
        below: numbers must be strictly smaller than this (a probability < 1).
        unit: the unit of a number (``"ms"``, ``"px"``), shown in help.
        many: the value is a list of ``type`` (a YAML list, or comma-separated text; a repeatable CLI option).
        none: the word that spells ``None`` on the command line (``"none"``), for an option whose ``None`` is a
            value a user may choose (not just "absent").
    """

    default: Any
    help: str
    type: type | None = None
    choices: tuple | None = None
    minimum: float | None = None
    maximum: float | None = None
    above: float | None = None
    below: float | None = None
    unit: str | None = None
    many: bool = False
    none: str | None = None

    @property
    def kind(self) -> builtins.type:  # the field ``type`` shadows the builtin in the class body
        """The type of the value (of each item, for ``many``)."""
        if self.type is not None:
            return self.type
        if self.many:
            return type(self.default[0]) if self.default else str
        return str if self.default is None else type(self.default)

    def accepted(self) -> str:
        """What the option accepts, in words."""
        if self.choices:
            what = "one of " + ", ".join(str(c) for c in self.choices)
        elif self.kind is bool:
            what = "true or false"
        else:
            what = {int: "a whole number", float: "a number"}.get(self.kind, "text")
            if self.kind in (int, float):
                limits = ((">=", self.minimum), (">", self.above), ("<=", self.maximum), ("<", self.below))
                bounds = [f"{op} {_number(b)}" for op, b in limits if b is not None]
                what += (" " + " and ".join(bounds)) if bounds else ""
        if self.many:
            what = f"a list of {what.replace('a whole number', 'whole numbers').replace('a number', 'numbers')}"
        if self.none:
            what += f", or {self.none}"
        return what

    def coerce(self, value: Any) -> Any:
        """``value`` as this option's type; raises ``ValueError`` when it is not one."""
        if value is None:
            return None
        if self.none is not None and isinstance(value, str) and value.strip().lower() == self.none:
            return None
        if self.many:
            if isinstance(value, str):
                value = [v for v in (p.strip() for p in value.split(",")) if v]
            if not isinstance(value, (list, tuple)):
                raise ValueError
            return [self._coerce_one(v) for v in value]
        return self._coerce_one(value)

    def _coerce_one(self, value: Any) -> Any:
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
        if kind in (int, float) and not self.in_range(out):
            raise ValueError
        return out

    def in_range(self, x: float) -> bool:
        """Whether the number ``x`` is within the bounds."""
        return not ((self.minimum is not None and x < self.minimum) or (self.maximum is not None and x > self.maximum)
                    or (self.above is not None and x <= self.above) or (self.below is not None and x >= self.below))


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
        if value is None:  # not given, unless None is a value of the option (its ``none`` word)
            out[name] = None if opt.none is not None and name in given else opt.default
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
        default = format_default(opt.default)
        lines.append(f"  {name:<{width}}  {opt.help} ({opt.accepted()}; default {default})")
    return lines


def format_default(value: Any) -> str:
    """A default as a user spells it: ``none``, ``true``/``false``, ``1,2`` for a list."""
    if value is None:
        return "none"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, (list, tuple)):
        return ",".join(format_default(v) for v in value) or "none"
    return str(value)


def _number(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else f"{x:g}"
