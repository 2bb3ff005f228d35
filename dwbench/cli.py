"""The ``dwbench`` command line: thin click commands, each calling one library function.

Errors: a :class:`dwbench.errors.DwbenchError` (or an unreadable file) is printed as one line on stderr
and exits with status 2, a fault of the machine (:class:`dwbench.errors.EnvironmentFault`: a full disk) with
status 3; ``--verbose`` shows the traceback instead.
"""

from __future__ import annotations

import sys

import click

from .device import DEVICES
from .errors import DwbenchError, exit_with
from .cli_options import FiniteFloat, RegistryChoice, given, settings
from .data.prepare_spec import PrepareSpec
from .run_spec import RunSpec
from .train_config import TrainConfig


class _Group(click.Group):
    """Top-level group that turns expected failures into one line and exit status 2."""

    def invoke(self, ctx):
        from .interrupts import sigterm_as_interrupt

        try:
            with sigterm_as_interrupt():  # a job runner's SIGTERM stops a command like Ctrl-C, nothing left behind
                return super().invoke(ctx)
        except (DwbenchError, KeyboardInterrupt) as e:
            if isinstance(e, DwbenchError) and ctx.obj and ctx.obj.get("verbose"):
                raise
            exit_with(e)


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


#: Ranges of the numeric options, checked by click before any work starts (one line and exit 2 otherwise).
_MAX_INT = 2 ** 31 - 1
COUNT = click.IntRange(1, _MAX_INT)                       # frames, steps, strides, sizes: at least one
SEED = click.IntRange(0, 2 ** 32 - 1)                     # numpy seeds are non-negative 32-bit
JOBS = click.IntRange(0, 1024)                            # 0 = one per CPU
HEATMAP_SIZE = click.IntRange(4, 1024)
POSITIVE = FiniteFloat(0.0, min_open=True)
NON_NEGATIVE = FiniteFloat(0.0)
PROBABILITY = FiniteFloat(0.0, 1.0, max_open=True)


class _Device(click.ParamType):
    """``auto``, ``cpu``, ``cuda``, ``cuda:N`` or ``mps``, checked by spelling here and for presence when used."""

    name = "device"

    def convert(self, value, param, ctx):
        text = str(value).lower()
        kind, _, index = text.partition(":")
        if kind not in DEVICES or (index and (kind != "cuda" or not index.isdigit())):
            self.fail(f"{value!r} is not one of {', '.join(DEVICES)} or cuda:N", param, ctx)
        return text

    def get_metavar(self, param, ctx=None):
        return "[" + "|".join(DEVICES) + "|cuda:N]"


DEVICE = _Device()


def renamed(old: str, new: str):
    """A hidden option ``old`` that refuses itself with a pointer to ``new`` (one line, exit 2)."""
    def refuse(ctx, param, value):
        if value is not None:
            raise click.UsageError(f"{old} was renamed {new} (same values)")

    return click.option(old, hidden=True, expose_value=False, callback=refuse, default=None, is_eager=True)


@cli.command("schedule", epilog="""\b
Example:
  dwbench schedule interleaved --interval 2 --views 4 --frames 48 --show
  dwbench schedule nonuniform --window 10 --seed 1 --plot nonuniform.png""")
@click.argument("kind", type=click.Choice(["full", "interleaved", "nonuniform", "sync"]))
@settings(RunSpec.options(), into="run", only=("interval", "window", "seed", "jitter_ms", "drop", "score_at"))
@click.option("--views", type=click.IntRange(2, 64), default=4, show_default=True, help="Number of views V.")
@click.option("--frames", type=COUNT, default=48, show_default=True, help="Frames in the sequence.")
@click.option("--fps", type=POSITIVE, default=50.0, show_default=True, help="Frame rate (Hz).")
@renamed("--output", "--score-at")
@click.option("--show", is_flag=True, help="Print the timeline (views x frames).")
@click.option("--plot", type=click.Path(dir_okay=False), default=None, help="Draw the timeline into a PNG.")
def schedule_cmd(kind, run, views, frames, fps, show, plot):
    """Show which view captures which frame under a schedule KIND."""
    from .console import results_console
    from .schedule import make_schedule
    from .schedule_view import plot_timeline, summary, timeline_text

    s = make_schedule(kind, frames, views, interval=run["interval"], window=run["window"], seed=run["seed"], fps=fps,
                      jitter_ms=run["jitter_ms"], drop=run["drop"], output=run["score_at"])
    click.echo(summary(s))
    if show:
        results_console().print(timeline_text(s))
    if plot:
        plot_timeline(s, plot)
        click.echo(f"wrote {plot}")


@cli.command("run", epilog="""\b
Example:
  dwbench run --store runs/sample.h5 --method triangulate --input sparse --interval 6 --out runs/sparse6
  dwbench run --store runs/sample.h5 --method interp-slerp --input sync --interval 1 --out runs/slerp1""")
@click.option("--store", "store", required=True, type=click.Path(), help="The store (dwbench prepare).")
@click.option("--method", required=True, type=RegistryChoice("dwbench.methods:available"), help="Registered method.")
@settings(RunSpec.options(), into="spec", build=lambda **fields: RunSpec.from_fields("run", **fields))
@renamed("--output", "--score-at")
@click.option("--fill", type=click.Choice(["hold", "linear"]), default=None,
              help="Sparse triangulation: hold each view's last 2D, or interpolate it.")
@click.option("--checkpoint", type=click.Path(), default=None, help="model.pt of a learned method.")
@click.option("--option", "option", multiple=True, metavar="KEY=VALUE",
              help="Method option (repeatable); `dwbench options METHOD` lists them.")
@click.option("--out", required=True, type=click.Path(file_okay=False), help="Run folder to create.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
@click.option("--device", type=DEVICE, default="auto", show_default=True,
              help="Where a torch method runs (auto: CUDA when present; numpy methods use the CPU).")
def run_cmd(store, method, spec, fill, checkpoint, option, out, quiet, device):
    """Run a METHOD on a store's split and write predictions, schedule and metrics to --out."""
    from .runner import method_options, run

    m = run(store, method, out=out, spec=spec, options=method_options(option, fill=fill, checkpoint=checkpoint),
            progress=not quiet, device=device)
    regime = f"window {m['window']}" if m.get("window") else f"interval {m['interval']}"
    if m.get("no_gt3d"):
        click.echo(f"{m['label']} ({m['input_type']}, {regime}): {m['no_gt3d']} -> {out}")
        return
    n_left_out = (m.get("excluded") or {}).get("poses", 0)
    if m["mpjpe_mm"] is None:  # every scored pose has a joint the method could not estimate
        click.echo(f"{m['label']} ({m['input_type']}, {regime}): no pose scored, all {n_left_out} have a joint "
                   f"fewer than 2 views saw (NaN in predictions.h5) -> {out}")
        return
    left_out = f" ({n_left_out} left out: a joint fewer than 2 views saw)" if n_left_out else ""
    click.echo(f"{m['label']} ({m['input_type']}, {regime}): MPJPE {m['mpjpe_mm']['avg']:.2f} mm "
               f"avg over {len(m['mpjpe_mm']['per_action'])} actions, {m['n_frames']} frames{left_out} -> {out}")


@cli.command("report", epilog="""\b
Examples:
  dwbench report runs/sparse6 runs/full --format markdown
  dwbench report runs/* --format latex --paper --out table.tex --plots figures/
  dwbench report runs/k1 runs/k6 runs/k12 --table interval --format csv""")
@click.argument("run_dirs", nargs=-1, required=True, type=click.Path(exists=True, file_okay=False))
@click.option("--format", "fmt", type=click.Choice(["latex", "markdown", "csv", "json"]), default=None,
              help="Output format (default: from --out's suffix, else markdown); csv/json are tidy: one row per "
                   "run x action x metric.")
@click.option("--out", type=click.Path(dir_okay=False), default=None, help="Write here instead of stdout.")
@click.option("--table", "kind", type=RegistryChoice("dwbench.report.tables:TABLE_KINDS"),
              default="per-action", show_default=True, help="Which table of the paper.")
@click.option("--metric", type=RegistryChoice("dwbench.metrics:REPORT_METRICS"),
              default="mpjpe", show_default=True, help="Error shown in the table.")
@click.option("--paper", is_flag=True, help="Add the paper's published rows and ours - paper deltas.")
@click.option("--standalone/--no-standalone", default=None,
              help="LaTeX: a whole compilable document (default: on when --out ends with .tex).")
@click.option("--plots", "plots_dir", type=click.Path(file_okay=False), default=None,
              help="Also write figures (PNG and PDF) into this folder.")
@click.option("--quiet", is_flag=True, help="No progress bar (drawn while --plots renders).")
def report_cmd(run_dirs, fmt, out, kind, metric, paper, standalone, plots_dir, quiet):
    """Tables (and figures) from run folders of `dwbench run`."""
    from .report import build_table, format_for, render, write_plots

    fmt = format_for(out, fmt)
    if standalone is None:
        standalone = bool(out and out.endswith(".tex"))
    if out:  # a report never replaces what it reads
        from pathlib import Path

        from .outputs import refuse_own_input

        refuse_own_input(out, [Path(d) / n for d in run_dirs
                               for n in ("metrics.json", "predictions.h5", "schedule.json", "train_log.jsonl")])
    text = render(build_table(run_dirs, kind, metric, paper), fmt, standalone=standalone)
    if out:
        from .outputs import write_output

        # whole or not at all, and a full disk is an error, not "wrote"
        write_output(out, text, what=f"the {_FORMAT_NAMES[fmt]} tables")
        click.echo(f"wrote {out}", err=True)
    else:
        click.echo(text, nl=False)
    if plots_dir:
        for p in write_plots(run_dirs, plots_dir, metric, progress=not quiet):
            click.echo(f"wrote {p}", err=True)


_FORMAT_NAMES = {"latex": "LaTeX", "markdown": "Markdown", "csv": "CSV", "json": "JSON"}


def _prepare_options(f):
    """Options shared by every ``prepare`` subcommand: :class:`PrepareSpec`'s settings, ``--out``, ``--overwrite``
    and ``--quiet`` (:func:`_build_options` turns them into :func:`dwbench.data.prepare.build_store` keywords)."""
    f = click.option("--quiet", is_flag=True, help="No progress bar.")(f)
    f = settings(PrepareSpec.options(), into="store_settings", names={"crop_size": "--crop", "sources": "--source"},
                 build=lambda **fields: PrepareSpec(**fields).build_options())(f)
    f = click.option("--out", required=True, type=click.Path(dir_okay=False), help="Store file to write.")(f)
    f = click.option("--overwrite", is_flag=True, help="Replace a file at --out that is not a dwbench store (an "
                     "existing store is replaced anyway; an input never is).")(f)
    return f


def _build_options(opts: dict) -> dict:
    """The ``_prepare_options`` of a command as :func:`dwbench.data.prepare.build_store` keywords."""
    opts = dict(opts)
    return {**opts.pop("store_settings"), **opts}


@cli.group("prepare", epilog="""\b
Examples:
  dwbench prepare sample --out runs/sample.h5 --source gt --source synthetic:sb-like
  dwbench prepare motion --motion-dir ../shared/data/h36m_motion --source synthetic:sb-like --out runs/motion.h5
  dwbench prepare sample --out runs/sys.h5 --source synthetic:sb-systematic,share=0.25
  dwbench prepare sample --out runs/mine.h5 --source gt --source heatmaps:my_hrnet.h5 --heatmaps dense
  dwbench prepare custom --calibration rig.yaml --keypoints cam0.json --keypoints cam1.json --out runs/rec.h5""")
def prepare_group():
    """Turn a dataset into a dwbench store (HDF5; see data_specs/store.md).

    A killed prepare resumes where it stopped when rerun with the same arguments."""


@prepare_group.command("sample", epilog="""\b
Example:
  dwbench prepare sample --out runs/sample.h5
  dwbench prepare sample --out runs/sample_sb.h5 --source gt --source synthetic:sb-like --heatmaps dense""")
@_prepare_options
@click.option("--max-frames", type=COUNT, default=None, help="Keep only the first N frames of each sequence.")
def prepare_sample_cmd(out, max_frames, **build_opts):
    """The embedded sample: 10 s of every action of S1 (train) and S9 (test), real Human3.6M cameras."""
    from .data.prepare import prepare_sample

    path = prepare_sample(out, max_frames=max_frames, **_build_options(build_opts))
    click.echo(f"wrote {path}")


@prepare_group.command("motion", epilog="""\b
Example:
  dwbench prepare motion --motion-dir ../shared/data/h36m_motion --subjects S1,S9 --out runs/motion.h5""")
@_prepare_options
@click.option("--motion-dir", required=True, type=click.Path(file_okay=False), help="Folder of S<k>.npz files.")
@click.option("--subjects", default=None, help="Comma-separated subjects, e.g. S1,S9 [default: all files].")
@click.option("--rig", default="h36m", show_default=True,
              help="Camera rig the motion is seen by: h36m (per-subject real cameras), 3dhp (MPI-INF-3DHP cameras "
                   "0, 2, 7, 8) or a camera.calibration file.")
@click.option("--max-frames", type=COUNT, default=None, help="Keep only the first N frames of each sequence.")
@click.option("--skip-outside", is_flag=True, help="Leave out (with a warning) sequences with a joint outside "
              "an image, instead of stopping.")
def prepare_motion_cmd(out, motion_dir, subjects, rig, max_frames, skip_outside, **build_opts):
    """Human3.6M motion (../shared/data/h36m_motion) seen by a camera rig (default: the real H36M cameras)."""
    from .data.prepare import prepare_motion

    path = prepare_motion(motion_dir, out, subjects=_csv(subjects), rig=rig, max_frames=max_frames,
                          skip_outside=skip_outside, **_build_options(build_opts))
    click.echo(f"wrote {path}")


@cli.command("inspect", epilog="""\b
Example:
  dwbench inspect runs/sample.h5 --sequences      # with the sequence names and frame counts an import must match""")
@click.argument("store", type=click.Path(dir_okay=False))
@click.option("--sequences", is_flag=True, help="Also list every sequence: name, subject, action, split, frames.")
@click.option("--json", "as_json", is_flag=True, help="Print the whole summary as JSON (sequences included).")
def inspect_cmd(store, sequences, as_json):
    """Show what a STORE holds: subjects, actions, frames, views and cameras, 2D sources and their error, size.

    Files of your own heatmaps or detections are matched to a store by its sequence names, frame counts and
    camera order: --sequences lists them."""
    import json

    from .console import results_console
    from .data.store_summary import inspect_store, inspect_table

    info = inspect_store(store)
    if as_json:
        click.echo(json.dumps(info, indent=2))
    else:
        results_console().print(inspect_table(info, sequences=sequences))


def _csv(text: str | None) -> list[str] | None:
    return [s.strip() for s in text.split(",") if s.strip()] if text else None


@prepare_group.command("h36m", epilog="""\b
Examples:
  dwbench prepare h36m --positions-3d data_3d_h36m.npz --positions-2d data_2d_h36m_cpn_ft_h36m_dbb.npz \\
      --source gt --source cpn --out runs/h36m.h5
  dwbench prepare h36m --toolbox-pkl h36m_validation.pkl --toolbox-cameras camera_data.pkl --out runs/h36m.h5
  dwbench prepare h36m --mmpose-npz h36m_test.npz --mmpose-cameras cameras.pkl --out runs/h36m.h5
  dwbench prepare h36m --expmap-dir h3.6m/dataset --subjects S9,S11 --out runs/h36m_expmap.h5""")
@_prepare_options
@click.option("--positions-3d", type=click.Path(dir_okay=False), help="VideoPose3D data_3d_h36m.npz.")
@click.option("--positions-2d", multiple=True, type=click.Path(dir_okay=False),
              help="VideoPose3D data_2d_h36m_<detector>.npz (repeatable; sources cpn, detectron, detectron_coco, "
                   "gt2d).")
@click.option("--toolbox-pkl", type=click.Path(dir_okay=False), help="H36M-Toolbox h36m_train/validation.pkl.")
@click.option("--toolbox-cameras", type=click.Path(dir_okay=False), help="H36M-Toolbox camera_data.pkl.")
@click.option("--mmpose-npz", type=click.Path(dir_okay=False), help="mmpose *_h36m_body3d.npz / h36m_test.npz.")
@click.option("--mmpose-cameras", type=click.Path(dir_okay=False), help="mmpose cameras.pkl.")
@click.option("--expmap-dir", type=click.Path(file_okay=False), help="Exp-map release: S*/<action>_<n>.txt.")
@click.option("--subjects", default=None, help="Comma-separated subjects, e.g. S9,S11 [default: all].")
@click.option("--split", type=click.Choice(["train", "test", "all"]), default="all", show_default=True,
              help="Keep only the sequences of this split (train S1,S5-S8; test S9,S11).")
def prepare_h36m_cmd(out, positions_3d, positions_2d, toolbox_pkl, toolbox_cameras, mmpose_npz, mmpose_cameras,
                     expmap_dir, subjects, split, **build_opts):
    """Human3.6M from a published release (VideoPose3D, H36M-Toolbox, mmpose or the exp-map text files)."""
    from .data.converters.releases import prepare_h36m

    path = prepare_h36m(out, split=split, subjects=_csv(subjects), positions_3d=positions_3d,
                        positions_2d=list(positions_2d), toolbox_pkl=toolbox_pkl, toolbox_cameras=toolbox_cameras,
                        mmpose_npz=mmpose_npz, mmpose_cameras=mmpose_cameras, expmap_dir=expmap_dir,
                        **_build_options(build_opts))
    click.echo(f"wrote {path}")


@prepare_group.command("3dhp", epilog="""\b
Examples:
  dwbench prepare 3dhp --root mpi_inf_3dhp --views 0,2,7,8 --out runs/3dhp.h5
  dwbench prepare 3dhp --root mpi_inf_3dhp --test --subjects TS1,TS2,TS3,TS4 --out runs/3dhp_test.h5""")
@_prepare_options
@click.option("--root", required=True, type=click.Path(file_okay=False), help="Folder with S*/Seq*/ (and TS*/).")
@click.option("--views", default="0,2,7,8", show_default=True, help="Comma-separated camera indices.")
@click.option("--test", is_flag=True, help="The monocular test set TS*/annot_data.mat instead.")
@click.option("--subjects", default=None, help="Comma-separated subjects, e.g. S1,S2 or TS1 [default: all].")
def prepare_3dhp_cmd(out, root, views, test, subjects, **build_opts):
    """MPI-INF-3DHP: training sequences seen by the chosen views, or the test set."""
    from .data.converters.releases import prepare_3dhp

    try:
        view_list = tuple(int(v) for v in _csv(views) or ())
    except ValueError:
        raise click.BadParameter(f"--views must be comma-separated integers, got {views!r}") from None
    path = prepare_3dhp(root, out, views=view_list, test=test, subjects=_csv(subjects), **_build_options(build_opts))
    click.echo(f"wrote {path}")


@prepare_group.command("custom", epilog="""\b
Examples:
  dwbench prepare custom --calibration rig.yaml --keypoints cam0.json --keypoints cam1.json \\
      --keypoints cam2.json --gt3d mocap.npy --fps 50 --action Walking --out runs/mine.h5
  dwbench prepare custom --calibration rig.json --keypoints views.npy --out runs/mine_nogt.h5
  dwbench prepare custom --calibration rig.yaml --keypoints c0.json --keypoints c1.json --timing timestamp \\
      --fps 100 --out runs/interleaved.h5
  dwbench prepare custom --calibration rig.yaml --images cam0/ --images cam1.mp4 --images cam2/ --out runs/vid.h5
  dwbench run --store runs/mine.h5 --method triangulate --input full --source detections --out runs/mine_tri""")
@_prepare_options
@click.option("--calibration", required=True, type=click.Path(dir_okay=False),
              help="OpenCV calibration: YAML/XML of cv2.FileStorage or JSON (data_specs/custom.md).")
@click.option("--keypoints", multiple=True, type=click.Path(dir_okay=False),
              help="2D detections of one view (repeat once per camera, in the calibration's order): COCO JSON, "
                   "mmpose inferencer JSON, or npy (T, J, 3) / (V, T, J, 3).")
@click.option("--images", multiple=True, type=click.Path(),
              help="Instead of --keypoints: one view's image folder or video (repeat once per camera, in the "
                   "calibration's order), seen by the packaged BlazePose -> the 2D source `blazepose` (needs the "
                   "render extra).")
@click.option("--gt3d", type=click.Path(dir_okay=False), default=None,
              help="Optional ground truth npy (T, 17, 3), mm, the calibration's world frame, h36m17 order.")
@click.option("--fps", type=POSITIVE, default=50.0, show_default=True, help="Frame rate of the store (Hz).")
@click.option("--timing", type=click.Choice(["frame", "timestamp"]), default="frame", show_default=True,
              help="Frames from the files' frame ids, or from each detection's timestamp_ms at --fps.")
@click.option("--t0-ms", type=float, default=None,
              help="With --timing timestamp: the time of frame 0 [default: the earliest detection].")
@click.option("--layout", default=None,
              help="Joint layout of the keypoints (coco17, h36m17, ...) [default: a COCO file's category names, "
                   "else coco17].")
@click.option("--subject", default="custom", show_default=True, help="Subject label of the sequence.")
@click.option("--action", default="recording", show_default=True, help="Action label of the sequence.")
@click.option("--split", type=click.Choice(["train", "test", "other"]), default="test", show_default=True,
              help="Split of the sequence (dwbench run reads test by default).")
@click.pass_context
def prepare_custom_cmd(ctx, out, calibration, keypoints, images, gt3d, fps, timing, t0_ms, layout, subject, action,
                       split, **build_opts):
    """Your own multi-camera recording: an OpenCV calibration, one keypoint file per view and optional 3D
    ground truth -> a store with the 2D source `detections` (h36m17; a frame without a detection has
    confidence 0). --source adds sources beside it (gt, synthetic:... need --gt3d); crops are around the GT
    joints with --gt3d, else around the detections. With --images instead: BlazePose on the frames (a two-pass
    crop from the images alone) -> the 2D source `blazepose` with the network's heatmaps."""
    from .data.converters.custom import prepare_custom

    opts = _build_options(build_opts)
    if not given(ctx, "store_settings", "sources"):
        opts["sources"] = None  # the detections only (the shared default, gt, needs ground truth)
    if not given(ctx, "store_settings", "crop_from"):
        opts["crop_from"] = None
    path = prepare_custom(calibration, list(keypoints), out, gt3d=gt3d, fps=fps, timing=timing, t0_ms=t0_ms,
                          layout=layout, subject=subject, action=action, split=split, images=list(images),
                          **opts)
    click.echo(f"wrote {path}")


@cli.command("train", epilog="""\b
Examples:
  dwbench train --method interp-mcc --store runs/sample.h5 --input sync --interval 6 --out runs/mcc6
  dwbench train --method adafuse --store runs/sample.h5 --input full --width cpu --loss mse --out runs/adafuse
  dwbench run --store runs/sample.h5 --method adafuse --input sync --checkpoint runs/adafuse \\
      --option interp=mcc --option mcc_checkpoint=runs/mcc6 --interval 6 --out runs/adafuse_mcc6
Rerunning the same command resumes from OUT/checkpoint.pt.""")
@click.option("--method", required=True, help="Learned method (interp-mcc, adafuse, ...).")
@click.option("--store", "store", required=True, type=click.Path(), help="The store (dwbench prepare).")
@settings(RunSpec.options(), into="regime", only=("source", "input", "interval"), optional="the method's")
@settings(TrainConfig.options(), into="train", optional="the method's")
@click.option("--width", default=None, help="Network width (adafuse: cpu, official or conv,feat,dist,mlp...).")
@click.option("--loss", default=None, help="Training loss (adafuse: smooth2d, the default, or mse).")
@click.option("--option", "option", multiple=True, metavar="KEY=VALUE",
              help="Training option (repeatable); `dwbench options METHOD` lists them.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
@click.option("--device", type=DEVICE, default="auto", show_default=True,
              help="Where the model trains (auto: CUDA when present; methods without device support use the CPU).")
@click.option("--out", required=True, type=click.Path(file_okay=False), help="Training folder (model.pt).")
def train_cmd(method, store, regime, train, width, loss, option, quiet, device, out):
    """Train a learned METHOD on the store's train split into --out (resumable)."""
    from .methods import train_method
    from .runner import method_options

    options = method_options(option, width=width, loss=loss, **regime)
    rec = train_method(method, store, out, quiet=quiet, device=device, options=options, **train)
    last = rec["log"][-1] if rec["log"] else {}
    val = {k: round(v, 3) for k, v in last.items() if k.startswith("val_") and isinstance(v, float)}
    loss_now = last.get("loss", float("nan"))
    click.echo(f"trained {method}: {last.get('step', 0)} steps, loss {loss_now:.4g} {val} -> {out}")


@cli.command("import-checkpoint", epilog="""\b
Example (the released Human3.6M model; its Warpers expect 96 px heatmaps of 384 px crops):
  dwbench import-checkpoint h36m.pth.tar --out runs/dw_official
  dwbench prepare h36m ... --heatmap-size 96 --crop 384 --out runs/h36m96.h5
  dwbench run --store runs/h36m96.h5 --method densewarper --input sparse --interval 1 \\
      --checkpoint runs/dw_official --out runs/dw_official_run""")
@click.argument("checkpoint", type=click.Path(dir_okay=False))
@click.option("--out", required=True, type=click.Path(file_okay=False), help="Training folder to write (model.pt).")
def import_checkpoint_cmd(checkpoint, out):
    """Turn the official DenseWarper CHECKPOINT (lingli1724/DenseWarper-ICLR2026 h36m.pth.tar) into a densewarper
    training folder, as `dwbench train --option arch=official` writes (read as data only; backbone ignored)."""
    from .methods.densewarper.official import import_official

    rec = import_official(checkpoint, out)
    arch, imp = rec["config"]["arch"], rec["config"]["imported"]
    click.echo(f"imported {imp['warpers']} ({arch['channels']} channels, {arch['blocks']} blocks, "
               f"{imp['heatmap_channels']} -> {arch['n_joints']} joints; {arch['heatmap_size']} px heatmaps) from "
               f"{imp['sha256']} -> {out}")


def _exit_if_failed(failed: list[str], what: str, how: str) -> None:
    """Name each failed job's log and exit with status 1 (finished cells stay reusable)."""
    for log in failed:
        click.echo(f"failed: see {log}", err=True)
    if failed:
        click.echo(f"dwbench: {len(failed)} {what} failed; fix the cause and {how}", err=True)
        sys.exit(1)


def _echo_sweep(result: dict) -> None:
    """The sweep's summary; exit status 1 when a job failed (finished cells stay reusable: rerun, or rerun with
    --retry-failed once the cause is fixed), 3 in one line when every failed job was stopped by a fault of the
    machine (a full disk: the same command retries them)."""
    counts = ", ".join(f"{n} {k}" for k, n in sorted(result["counts"].items()))
    click.echo(f"cells: {counts}; report {result['report'][0]}; index {result['index']}")
    faults = result.get("faults") or {}
    if result["failed"] and set(result["failed"]) <= set(faults):
        from .errors import EnvironmentFault

        log, error = next(iter(faults.items()))
        more = f" (and {len(faults) - 1} more job(s))" if len(faults) > 1 else ""
        exit_with(EnvironmentFault(f"{error.removeprefix('dwbench: error: ') or 'a fault of the machine'}{more}; "
                                   f"log: {log}; rerun the same command to resume"))
    _exit_if_failed(result["failed"], "job(s)", "rerun with --retry-failed")


def _sweep_options(f):
    """Executor options shared by ``sweep`` and ``reproduce``."""
    f = click.option("--retry-failed", is_flag=True, help="Rerun the cells that failed before (FAILED marker).")(f)
    f = click.option("--max-parallel", type=click.IntRange(1, 1024), default=None,
                     help="At most this many CPUs busy at once [default: os.cpu_count()].")(f)
    f = click.option("--address", default=None, help="Existing Ray cluster (ray executor); default: a local "
                     "Ray started for the sweep, loopback only.")(f)
    f = click.option("--executor", type=click.Choice(["local", "ray"]), default="local", show_default=True,
                     help="Process pool on this machine, or Ray tasks (pip install -e .[ray]).")(f)
    f = click.option("--quiet", is_flag=True, help="No progress bar.")(f)
    return f


@cli.command("options", epilog="""\b
Examples:
  dwbench options densewarper
  dwbench options            # the run, training and prepare settings, then every method
  dwbench options --markdown > docs/settings.md""")
@click.argument("methods", nargs=-1)
@click.option("--markdown", is_flag=True, help="Print the whole reference as Markdown (docs/settings.md).")
def options_cmd(methods, markdown):
    """List the run, training and prepare settings, and each METHOD's run options (--option of `dwbench run`)
    and training options (of `dwbench train`)."""
    from .methods import METHODS, available
    from .options import describe
    from .settings_reference import markdown as reference, spec_lines

    if markdown:
        click.echo(reference(), nl=False)
        return
    names = available()
    for name in methods:
        if name not in names:
            raise DwbenchError(f"unknown method {name!r} (available: {', '.join(names)})")
    if not methods:
        for line in spec_lines():
            click.echo(line)
    for name in methods or names:
        cls = METHODS[name]
        click.echo(f"{name}: {cls.label} (--input {', '.join(cls.inputs)})")
        click.echo("  run options:" if cls.option_spec() else "  run options: none")
        for line in describe(cls.option_spec()):
            click.echo("  " + line)
        if cls.learned:
            click.echo("  training options (dwbench train --option):")
            for line in describe(cls.train_option_spec()):
                click.echo("  " + line)
            if cls.train_defaults:
                click.echo("  training defaults: " + ", ".join(f"{k}={v}" for k, v in cls.train_defaults.items()))


@cli.command("sweep", epilog="""\b
Example (sweep.yaml):
  store: runs/sample.h5
  train: {max_steps: 50}
  grid: {method: [triangulate, interp-slerp, interp-mcc], input: [sparse, sync], interval: [1, 6]}
  dwbench sweep sweep.yaml --out runs/sweep --executor local --max-parallel 2
Cells live in OUT/cells/<method>-<hash>; rerunning skips finished ones; OUT/report.md and OUT/sweep.json.""")
@click.argument("config", type=click.Path(exists=True, dir_okay=False))
@click.option("--out", type=click.Path(file_okay=False), default=None, help="Sweep folder [default: `out:` of "
              "the YAML].")
@_sweep_options
def sweep_cmd(config, out, executor, address, max_parallel, retry_failed, quiet):
    """Run a grid of runs (and the trainings they need) from a YAML CONFIG, resumably."""
    from .sweep import run_sweep

    _echo_sweep(run_sweep(config, out, executor=executor, address=address, max_parallel=max_parallel,
                          retry_failed=retry_failed, progress=not quiet, echo=click.echo))


@cli.command("reproduce", epilog="""\b
Example:
  dwbench reproduce --store runs/sample.h5 --quick --out runs/reproduce_quick
\b
Cost: --quick on the store of all of ../shared/data/h36m_motion (S9 test, ~60,000 frames) ran 19 trainings of
4 steps and 48 cells in 20 minutes on 2 cores shared with a training (it scores about 300 test frames a cell). The full
setting trains every learned method with its default epochs for each source and interval it is run at (about
10 trainings per source plus about 40 cells on the sample store): expect hours on 2 cores, dominated by training.
Estimate it for your store as the sum of `seconds` in OUT/sweep.json of a --quick run, with each training's
seconds scaled by (default steps / 4).""")
@click.option("--store", "store", required=True, type=click.Path(exists=True, dir_okay=False), help="The store.")
@click.option("--out", type=click.Path(file_okay=False), default="reproduce", show_default=True,
              help="Sweep folder.")
@click.option("--quick", is_flag=True,
              help="4 training steps, about 300 scored test frames a cell (minutes, not hours).")
@click.option("--methods", default=None, help="Comma-separated methods to keep [default: every registered one].")
@_sweep_options
def reproduce_cmd(store, out, quick, methods, executor, address, max_parallel, retry_failed, quiet):
    """Every table of the paper the STORE allows (data_specs/reproduce.yaml), with the paper's numbers."""
    from .reproduce import reproduce

    _echo_sweep(reproduce(store, out, quick=quick, executor=executor, address=address, max_parallel=max_parallel,
                          retry_failed=retry_failed, methods=_csv(methods), progress=not quiet, echo=click.echo))


@cli.command("bench", epilog="""\b
Example:
  dwbench bench --quick > bench.json""")
@click.option("--quick", is_flag=True, help="Pass --quick to every benchmark (CI smoke run).")
@click.option("--benchmarks-dir", type=click.Path(file_okay=False), default=None,
              help="Folder of benchmark scripts [default: benchmarks/ of the source tree].")
@click.option("--only", default=None, help="Comma-separated benchmark names (script stems).")
@click.option("--timeout", "timeout_s", type=POSITIVE, default=None, help="Seconds allowed per benchmark.")
@click.option("--quiet", is_flag=True, help="No progress bar (on stderr; the JSON goes to stdout).")
def bench_cmd(quick, benchmarks_dir, only, timeout_s, quiet):
    """Run every benchmark script and print one JSON summary (each result or error, and the machine)."""
    import json

    from .bench import run_benchmarks

    click.echo(json.dumps(run_benchmarks(benchmarks_dir, quick=quick, only=_csv(only), timeout_s=timeout_s,
                                         progress=not quiet), indent=2))


@cli.command("demo", epilog="""\b
Example:
  dwbench demo --out demo_out
Rerunning continues where it stopped (finished runs are kept, trainings resume).""")
@click.option("--out", default="demo_out", show_default=True, type=click.Path(file_okay=False),
              help="Folder for the store, trainings, runs, tables and figures.")
@click.option("--max-frames", type=COUNT, default=200, show_default=True,
              help="Use the first N frames (50 Hz) of each 500-frame sample clip.")
@click.option("--quiet", is_flag=True, help="No progress bars.")
def demo_cmd(out, max_frames, quiet):
    """Prepare the embedded sample, train briefly, run every method, report (tables + figures)."""
    from .demo import run_demo

    summary = run_demo(out, max_frames=max_frames, quiet=quiet, echo=click.echo)
    _exit_if_failed(summary["failed"], "demo job(s)", "rerun")  # a rerun retries them


def _command_of(args: list[str]) -> str:
    """``dwbench COMMAND [SUBCOMMAND]`` of a command line (what an error says was being done)."""
    words: list[str] = ["dwbench"]
    group: click.Group = cli
    for a in args:
        cmd = group.commands.get(a)
        if cmd is None:
            if words[1:]:
                break
            continue
        words.append(a)
        if not isinstance(cmd, click.Group):
            break
        group = cmd
    return " ".join(words)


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
        exit_with(DwbenchError(e.format_message()))
    except (MemoryError, RuntimeError) as e:  # the machine, not the input: the same command fits with less at once
        from .errors import memory_fault

        fault = memory_fault(e, _command_of(sys.argv[1:] if argv is None else argv))
        if fault is None:
            raise
        exit_with(fault)
    except OSError as e:  # unreadable/unwritable paths that slipped past the checks
        from .errors import ENVIRONMENT_ERRNOS, write_error

        exit_with(write_error(e) if e.errno in ENVIRONMENT_ERRNOS else DwbenchError(str(e)))
    except ValueError as e:
        exit_with(DwbenchError(str(e)))
    sys.exit(rv if isinstance(rv, int) else 0)


if __name__ == "__main__":  # pragma: no cover
    main()
