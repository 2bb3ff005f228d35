"""Click options generated from typed settings (:class:`dwbench.options.Option`), so a setting is declared once.

:func:`settings` turns a mapping of options (``RunSpec.options()``, ``TrainConfig.options()``,
``PrepareSpec.options()``) into one click option each: flag ``--name-with-dashes``, the click type and range of
the option's type and bounds, its default and its help. The command receives the values as one dict (or, with
``build``, as the object built from them), so a command never restates a setting it takes from a spec.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from importlib import import_module
from typing import Any, Callable, Iterable

import click

from .options import Option, format_default

_MAX_INT = 2 ** 31 - 1


class FiniteFloat(click.FloatRange):
    """A float range that also refuses NaN and infinities (``FloatRange`` lets NaN through its comparisons)."""

    def convert(self, value, param, ctx):
        rv = super().convert(value, param, ctx)
        if not math.isfinite(rv):
            self.fail(f"{value!r} is not a finite number.", param, ctx)
        return rv


class _OptionType(click.ParamType):
    """Any other option: checked by :meth:`Option.coerce` (lists, the ``none`` word), one line on failure."""

    def __init__(self, option: Option):
        self.option = option
        self.name = option.kind.__name__

    def convert(self, value, param, ctx):
        try:
            return self.option.coerce(value)
        except (TypeError, ValueError):
            self.fail(f"{value!r} is not {self.option.accepted()}.", param, ctx)

    def get_metavar(self, param, ctx=None):
        return "LIST" if self.option.many else self.option.kind.__name__.upper()


class RegistryChoice(click.Choice):
    """A :class:`click.Choice` of the names in a registry ``"module:attribute"`` (a tuple of names, a dict whose
    keys are the names, or a function returning them), imported the first time click needs it (parsing,
    ``--help``, completion): the registries of methods, metrics and table kinds live beside torch or numpy, and
    ``import dwbench.cli`` (every command's start) stays free of them. Case-sensitive, like ``click.Choice``."""

    def __init__(self, registry: str) -> None:
        module, sep, attribute = registry.partition(":")
        if not sep or not module or not attribute:
            raise ValueError(f"RegistryChoice needs 'module:attribute', got {registry!r}")
        self.registry = registry
        self.case_sensitive = True

    @property
    def choices(self) -> tuple[str, ...]:
        module, _, attribute = self.registry.partition(":")
        names = getattr(import_module(module), attribute)
        return tuple(names() if callable(names) else names)

    @choices.setter
    def choices(self, value) -> None:  # click's __init__ assigns it; the registry is the one source
        pass

    def __repr__(self) -> str:
        return f"RegistryChoice({self.registry!r})"


def flag(name: str) -> str:
    """The command-line spelling of a setting: ``eval_stride`` -> ``--eval-stride``."""
    return "--" + name.replace("_", "-")


def click_type(option: Option) -> click.ParamType:
    """The click type that accepts what ``option`` accepts (choices, bounded ints, finite bounded floats); for a
    list setting, the type of one item (the option is repeatable)."""
    if option.many:
        option = dataclasses.replace(option, many=False, default=None)
    if option.none is not None:
        return _OptionType(option)
    if option.choices:
        return click.Choice([str(c) for c in option.choices])
    kind = option.kind
    if kind is bool:
        return click.BOOL
    if kind is int:
        lo = option.minimum if option.minimum is not None else (None if option.above is None else option.above + 1)
        hi = option.maximum if option.maximum is not None else (None if option.below is None else option.below - 1)
        return click.IntRange(None if lo is None else int(lo), _MAX_INT if hi is None else int(hi))
    if kind is float:
        lo = option.minimum if option.minimum is not None else option.above
        hi = option.maximum if option.maximum is not None else option.below
        return FiniteFloat(lo, hi, min_open=option.above is not None and option.minimum is None,
                           max_open=option.below is not None and option.maximum is None)
    return click.STRING


def help_text(option: Option, *, optional: str | None = None) -> str:
    """The ``--help`` line of a setting: its help, unit and default (or, for ``optional``, who decides)."""
    text = option.help[:1].upper() + option.help[1:]
    if option.unit:
        text += f" ({option.unit})"
    if optional is not None:
        fallback = "" if option.default is None or option.default == [] else f", else {format_default(option.default)}"
        return f"{text} [default: {optional}{fallback}]"
    if option.default is None or option.default == []:
        return text
    return f"{text} [default: {format_default(option.default)}]"


def settings(declared: dict[str, Option], *, into: str, build: Callable[..., Any] | None = None,
             only: Iterable[str] | None = None, exclude: Iterable[str] = (), optional: str | None = None,
             names: dict[str, str] | None = None) -> Callable:
    """Decorator: one click option per setting of ``declared``; the command gets them as keyword ``into``.

    Args:
        declared: the settings (name -> :class:`Option`), e.g. ``RunSpec.options()``.
        into: the command's keyword that receives the values: a dict name -> value, or ``build(**values)``.
        build: builds the object the command receives (``RunSpec.from_fields``); None passes the dict.
        only, exclude: the settings to generate (default: all of ``declared``, in declaration order).
        optional: every option defaults to None, meaning "decided elsewhere" (e.g. ``"the method's"``, for a
            training whose defaults are the method's); the dict then holds only the settings given.
        names: command-line spellings that differ from :func:`flag` (setting name -> ``"--crop"``).
    """
    keep = [n for n in declared if (only is None or n in set(only)) and n not in set(exclude)]
    names = names or {}
    dest = {n: f"{into}__{n}" for n in keep}

    def deco(f: Callable) -> Callable:
        @functools.wraps(f)
        def command(*args, **kwargs):
            values = {n: kwargs.pop(dest[n]) for n in keep}
            for n in keep:  # a repeatable option gives a tuple, () when left out
                if declared[n].many:
                    values[n] = list(values[n]) if values[n] else None
            if optional is not None:
                values = {n: v for n, v in values.items() if v is not None}
            else:
                values = {n: (list(declared[n].default) if v is None and declared[n].many else v)
                          for n, v in values.items()}
            kwargs[into] = build(**values) if build is not None else values
            return f(*args, **kwargs)

        for n in reversed(keep):
            opt = declared[n]
            kw: dict[str, Any] = {"type": click_type(opt), "help": help_text(opt, optional=optional)}
            if opt.many:
                kw.update(multiple=True, default=None)
            elif opt.kind is bool and opt.default is False and optional is None:
                kw.update(is_flag=True, default=False)
                del kw["type"]
            else:
                kw["default"] = None if optional is not None else opt.default
            command = click.option(names.get(n, flag(n)), dest[n], **kw)(command)
        return command

    return deco


def given(ctx: click.Context, into: str, name: str) -> bool:
    """Whether setting ``name`` of a :func:`settings` group ``into`` was given on the command line (not its
    default)."""
    from click.core import ParameterSource

    return ctx.get_parameter_source(f"{into}__{name}") not in (ParameterSource.DEFAULT, None)


def cli_flags(command: click.Command) -> dict[str, click.Option]:
    """The options of a click command by their (first) long flag, for the tests that check CLI and specs agree."""
    return {p.opts[0]: p for p in command.params if isinstance(p, click.Option)}
