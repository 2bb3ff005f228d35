"""What the command-line tests share: a command's exit status and stderr lines, the smallest store and training."""

from __future__ import annotations

import pytest

from dwbench.cli import main

#: a tiny interp-mcc training (add --epochs or --max-steps, --store and --out)
TINY_MCC = ["--method", "interp-mcc", "--input", "sync", "--interval", "2", "--batch-size", "8",
            "--option", "width=16", "--option", "layers=1", "--option", "frame_stride=10",
            "--option", "max_val_sequences=1", "--quiet"]


def cli_exit(argv, capsys=None) -> tuple[int, list[str]]:
    """``dwbench ARGV`` in this process: its exit status and, with ``capsys``, its stderr lines."""
    if capsys is not None:
        capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        main([str(a) for a in argv])
    err = capsys.readouterr().err.strip().splitlines() if capsys is not None else []
    return e.value.code, err


def tiny_store(out) -> None:
    """``dwbench prepare sample`` of 40 frames, GT 2D only, no heatmaps, at ``out``."""
    code, _ = cli_exit(["prepare", "sample", "--quiet", "--max-frames", "40", "--heatmaps", "none", "--out", out])
    assert code == 0
