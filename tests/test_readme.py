"""The README's commands run as written: every shell block that makes its own data (`dwbench prepare sample`)
is run line by line in a fresh folder."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def _sample_blocks() -> list[str]:
    blocks = re.findall(r"```sh\n(.*?)```", README.read_text(), flags=re.S)
    return [b for b in blocks if "dwbench prepare sample" in b]


def test_readme_sample_blocks_run_as_written(tmp_path):
    blocks = _sample_blocks()
    assert blocks, "the README shows at least one block on the embedded sample"
    for block in blocks:
        for line in block.splitlines():
            line = line.split("  #")[0].strip()
            if not line:
                continue
            argv = shlex.split(line)
            if argv[:2] == ["mkdir", "-p"]:
                for d in argv[2:]:
                    (tmp_path / d).mkdir(parents=True, exist_ok=True)
                continue
            assert argv[0] == "dwbench", line
            r = subprocess.run([sys.executable, "-m", "dwbench.cli", *argv[1:]], cwd=tmp_path, capture_output=True,
                               text=True, timeout=900)
            assert r.returncode == 0, f"{line}\n{r.stderr[-2000:]}"
