"""2D sources in tables: their canonical keys, section titles, order, and which of the paper's sources a synthetic
profile stands in for."""

from __future__ import annotations

_SOURCE_ALIASES = {"sb": "sb", "simplebaseline": "sb", "simple-baseline": "sb", "simple_baseline": "sb",
                   "gt": "gt", "cpn": "cpn"}
_SOURCE_TITLES = {"gt": "GT", "cpn": "CPN", "sb": "SimpleBaseline"}


def source_key(source: str) -> str:
    """Canonical 2D-source key: ``SimpleBaseline`` / ``simple_baseline`` -> ``sb``; others lower-cased."""
    s = source.strip().lower()
    return _SOURCE_ALIASES.get(s, s)


def source_title(source: str) -> str:
    """Section title of a 2D source: ``gt`` -> ``2D = GT``, ``synthetic:sb-like@2`` ->
    ``2D = synthetic (sb-like@2)``."""
    s = source_key(source)
    if s.startswith("synthetic:"):
        return f"2D = synthetic ({s.split(':', 1)[1]})"
    return f"2D = {_SOURCE_TITLES.get(s, s)}"


#: The real detector a synthetic profile stands in for: its paper rows go beside the profile's runs.
_STANDS_IN_FOR = {"sb-like": "sb", "sb-systematic": "sb", "cpn-like": "cpn"}


def source_name(key: str) -> str:
    """The name of a canonical source key in titles: ``gt`` -> ``GT``, ``sb`` -> ``SimpleBaseline``."""
    return _SOURCE_TITLES.get(key, key)


def paper_source_of(source: str) -> str:
    """The paper's source whose rows go into a section: itself, or for ``synthetic:sb-like[@N]`` the real
    SimpleBaseline rows (``sb``), for ``synthetic:cpn-like[@N]`` the CPN rows."""
    s = source_key(source)
    if s.startswith("synthetic:"):
        return _STANDS_IN_FOR.get(s.split(":", 1)[1].split("@")[0].split(",")[0], s)
    return s


def source_order(sources: list[str]) -> list[str]:
    """The order of a report's sections: GT, CPN, SimpleBaseline, then the others as they first appear."""
    first = [s for s in ("gt", "cpn", "sb") if s in sources]
    return first + [s for s in dict.fromkeys(sources) if s not in first]
