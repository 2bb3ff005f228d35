"""Renderers of a :class:`dwbench.report.tables.Table`: LaTeX (booktabs), Markdown (GitHub), tidy CSV / JSON."""

from __future__ import annotations

import csv
import io
import json

from ..errors import DwbenchError
from .runs import MISSING
from .tables import Column, Table

FORMATS = ("latex", "markdown", "csv", "json")
TIDY_COLUMNS = ("run", "method", "input_type", "source", "interval", "window", "action", "metric", "value",
                "ablation")

_LATEX_CHARS = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
                "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}",
                "✓": r"\checkmark{}", "✗": r"$\times$", "–": "--", "−": "$-$", "Δ": r"$\Delta$"}


def latex_escape(text: str) -> str:
    """``text`` with LaTeX's special characters (and the table's few Unicode symbols) escaped."""
    return "".join(_LATEX_CHARS.get(c, c) for c in str(text))


def _number(value, col: Column, delta: bool) -> str:
    if not isinstance(value, float):
        return MISSING
    return f"{value:+.{col.digits}f}" if delta else f"{value:.{col.digits}f}"


def _cells(table: Table, section, bold_fmt, escape) -> list[list[str]]:
    best = table.best_cells(section)
    out = []
    for i, row in enumerate(section.rows):
        line = []
        for col in table.columns:
            v = row.cells.get(col.key)
            if col.kind == "text":
                line.append(escape("" if v is None else str(v)))
                continue
            text = escape(_number(v, col, col.kind == "delta" or row.origin == "delta"))
            line.append(bold_fmt(text) if i in best.get(col.key, ()) else text)
        out.append(line)
    return out


def _spans(columns: list[Column]) -> list[tuple[str | None, int, int]]:
    """Runs of consecutive columns sharing a header group: (group, first index, last index)."""
    spans: list[tuple[str | None, int, int]] = []
    for i, c in enumerate(columns):
        if spans and c.group is not None and spans[-1][0] == c.group:
            spans[-1] = (c.group, spans[-1][1], i)
        else:
            spans.append((c.group, i, i))
    return spans


def to_latex(table: Table, standalone: bool = False) -> str:
    """A booktabs tabular (``\\usepackage{booktabs, multirow, amssymb}``); with ``standalone`` a whole
    compilable article document around it."""
    cols = table.columns
    n = len(cols)
    align = "".join("l" if c.kind == "text" else "r" for c in cols)
    lines = [rf"\begin{{tabular}}{{{align}}}", r"\toprule"]
    spans = _spans(cols)
    if any(g is not None for g, _, _ in spans):
        top, rules, second = [], [], []
        for g, a, b in spans:
            if g is None:
                top += [rf"\multirow{{2}}{{*}}{{{latex_escape(cols[i].header)}}}" for i in range(a, b + 1)]
                second += [""] * (b - a + 1)
            else:
                top.append(rf"\multicolumn{{{b - a + 1}}}{{c}}{{{latex_escape(g)}}}")
                rules.append(rf"\cmidrule(lr){{{a + 1}-{b + 1}}}")
                second += [latex_escape(cols[i].header) for i in range(a, b + 1)]
        lines += [" & ".join(top) + r" \\", " ".join(rules), " & ".join(second) + r" \\"]
    else:
        lines.append(" & ".join(latex_escape(c.header) for c in cols) + r" \\")
    for section in table.sections:
        lines += [r"\midrule", rf"\multicolumn{{{n}}}{{l}}{{\textit{{{latex_escape(section.title)}}}}} \\",
                  r"\midrule"]
        lines += [" & ".join(r) + r" \\" for r in _cells(table, section, lambda t: rf"\textbf{{{t}}}",
                                                          latex_escape)]
    lines += [r"\bottomrule", r"\end{tabular}"]
    body = "\n".join(lines)
    if not standalone:
        return body + "\n"
    return "\n".join([
        r"\documentclass{article}",
        r"\usepackage[margin=1cm,landscape]{geometry}",
        r"\usepackage[T1]{fontenc}",
        r"\usepackage{booktabs}", r"\usepackage{multirow}", r"\usepackage{amssymb}", r"\usepackage{graphicx}",
        r"\pagestyle{empty}",
        r"\begin{document}",
        r"\begin{table}[h]", r"\centering",
        rf"\caption{{{latex_escape(table.caption)}}}",
        r"\resizebox{\linewidth}{!}{%", body, r"}", r"\end{table}",
        r"\end{document}", ""])


def to_markdown(table: Table) -> str:
    """A GitHub-flavoured Markdown table, sections as bold rows, best values bold."""

    def esc(text: str) -> str:
        return text.replace("|", r"\|")

    cols = table.columns
    lines = [f"*{table.caption}*", "",
             "| " + " | ".join(esc(c.header) for c in cols) + " |",
             "|" + "|".join(":---" if c.kind == "text" else "---:" for c in cols) + "|"]
    for section in table.sections:
        lines.append(f"| **{esc(section.title)}** |" + " |" * (len(cols) - 1))
        lines += ["| " + " | ".join(r) + " |" for r in _cells(table, section, lambda t: f"**{t}**", esc)]
    return "\n".join(lines) + "\n"


def to_csv(table: Table) -> str:
    """Tidy CSV: one line per run x action x metric (:data:`TIDY_COLUMNS`)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=TIDY_COLUMNS, lineterminator="\n")
    w.writeheader()
    w.writerows(table.tidy())
    return buf.getvalue()


def to_json(table: Table) -> str:
    """Tidy JSON: a list of records with :data:`TIDY_COLUMNS` (``pandas.read_json(..., orient="records")``)."""
    return json.dumps(table.tidy(), indent=1) + "\n"


def format_for(path: str | None, fmt: str | None) -> str:
    """``fmt`` if given, else the format an output file's suffix names (``.tex``, ``.md``, ``.csv``, ``.json``),
    else ``markdown``."""
    if fmt:
        return fmt
    suffix = str(path or "").rsplit(".", 1)[-1].lower() if path and "." in str(path) else ""
    return {"tex": "latex", "md": "markdown", "csv": "csv", "json": "json"}.get(suffix, "markdown")


def render(table: Table, fmt: str = "markdown", standalone: bool = False) -> str:
    """``table`` as text in ``fmt`` (one of :data:`FORMATS`); ``standalone`` only matters for LaTeX."""
    if fmt == "latex":
        return to_latex(table, standalone=standalone)
    renderers = {"markdown": to_markdown, "csv": to_csv, "json": to_json}
    if fmt not in renderers:
        raise DwbenchError(f"unknown format {fmt!r} (one of {', '.join(FORMATS)})")
    return renderers[fmt](table)
