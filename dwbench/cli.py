"""The ``dwbench`` command line: thin click commands, each calling one library function.

Errors: a :class:`dwbench.errors.DwbenchError` (or an unreadable file) is printed as one line on stderr
and exits with status 2; ``--verbose`` shows the traceback instead.
"""

from __future__ import annotations

import sys

import click

from .errors import DwbenchError


class _Group(click.Group):
    """Top-level group that turns expected failures into one line and exit status 2."""

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except DwbenchError as e:
            if ctx.obj and ctx.obj.get("verbose"):
                raise
            click.echo(f"dwbench: error: {e}", err=True)
            sys.exit(2)
        except KeyboardInterrupt:
            click.echo("dwbench: interrupted; rerun the same command to resume where it stopped", err=True)
            sys.exit(130)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.version_option(package_name="dwbench")
@click.option("--verbose", is_flag=True, help="Show full tracebacks on errors.")
@click.pass_context
def cli(ctx, verbose):
    """dwbench: benchmark multi-view 3D human pose from sparse interleaved cameras.

    \b
    Quick start:
      dwbench demo --out demo_out
      dwbench prepare sample --out runs/sample.h5
      dwbench run --store runs/sample.h5 --method triangulate --input sparse --interval 6 --out runs/sparse6
      dwbench report runs/sparse6 --format markdown
    """
    ctx.ensure_object(dict)
    ctx.obj["verbose"] = verbose


def main(argv: list[str] | None = None) -> None:
    """Console entry point: click usage errors also become one line and exit status 2."""
    try:
        rv = cli.main(args=argv, prog_name="dwbench", standalone_mode=False)
    except click.exceptions.Exit as e:
        sys.exit(e.exit_code)
    except click.Abort:
        click.echo("dwbench: aborted", err=True)
        sys.exit(130)
    except click.ClickException as e:
        click.echo(f"dwbench: error: {e.format_message()}", err=True)
        sys.exit(2)
    except (OSError, ValueError) as e:  # unreadable/unwritable paths that slipped past the checks
        click.echo(f"dwbench: error: {e}", err=True)
        sys.exit(2)
    sys.exit(rv if isinstance(rv, int) else 0)


if __name__ == "__main__":  # pragma: no cover
    main()
