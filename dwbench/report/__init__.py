"""``dwbench report``: tables and figures from run folders.

``build_table(run_dirs, kind, metric, paper) -> Table``, ``render(table, fmt) -> str`` and
``write_plots(run_dirs, out_dir) -> list[Path]`` are the whole API; the CLI only calls them.
"""

from .formats import FORMATS, format_for, render
from .plots import plot_error_over_time, plot_skeleton, write_plots
from .tables import METRICS, TABLE_KINDS, Table, build_table

__all__ = ["FORMATS", "format_for", "METRICS", "TABLE_KINDS", "Table", "build_table", "render", "write_plots",
           "plot_error_over_time", "plot_skeleton"]
