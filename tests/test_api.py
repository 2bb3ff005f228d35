"""The Python surface: `import dwbench` is light and exposes predict on plain arrays, metrics, cameras, stores."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import dwbench
from dwbench.errors import DwbenchError

README = Path(__file__).resolve().parents[1] / "README.md"


@pytest.fixture(scope="module")
def s9():
    return next(dwbench.sample_sequences(max_frames=120, subjects=["S9"]))


def test_import_is_light_and_the_surface_is_documented():
    out = subprocess.run([sys.executable, "-c", "import dwbench, sys; print('torch' in sys.modules)"],
                         capture_output=True, text=True, check=True).stdout.strip()
    assert out == "False"
    for name in dwbench.__all__:
        assert getattr(dwbench, name) is not None, name
        assert name in dwbench.__doc__ or name.startswith("__"), f"{name} is not in dwbench's docstring"


def test_full_triangulation_of_exact_2d_is_exact(s9):
    kp = dwbench.project_views(s9.cameras, s9.gt3d)
    out = dwbench.predict("triangulate", cameras=s9.cameras, keypoints=kp, input="full")
    assert out.poses.shape == (len(out.frames), 17, 3)
    assert dwbench.mpjpe(out.poses, s9.gt3d[out.frames]).max() < 0.5  # mm (float32 2D)


def test_the_api_gives_what_the_cli_gives(s9, tmp_path):
    """predict() on a sequence's arrays == dwbench run on a store of the same arrays."""
    from dwbench.data.prepare import build_store
    from dwbench.data.sequence import SequenceData, Source2D

    kp = dwbench.project_views(s9.cameras, s9.gt3d) + np.float32(1.5)
    conf = np.full(kp.shape[:-1], 0.9, np.float32)
    api = dwbench.predict("densewarper", cameras=s9.cameras, keypoints=kp, confidence=conf, input="sparse",
                          interval=2, ablation="fusion")
    seq = SequenceData(subject="S0", action="given", subaction=0, gt3d=s9.gt3d, cameras=s9.cameras,
                       sources={"given": Source2D(keypoints=kp, confidence=conf)}, split="test")
    store = build_store([seq], tmp_path / "s.h5", dataset="given", sources=["given"], quiet=True,
                        crop_from="source")
    dwbench.run(store, "densewarper", out=tmp_path / "r", input="sparse", interval=2, source="given",
                options={"ablation": "fusion"})
    import h5py

    with h5py.File(tmp_path / "r" / "predictions.h5") as f:
        g = f["sequences/S0/given_0"]
        np.testing.assert_array_equal(g["frames"][()], api.frames)
        np.testing.assert_allclose(g["pred3d"][()], api.poses, atol=1e-4)


@pytest.mark.parametrize("kw, says", [({"keypoints": np.zeros((3, 10, 17, 2))}, "keypoints must be (V, T, J, 2)"),
                                      ({"confidence": np.ones((4, 9, 17))}, "confidence must be"),
                                      ({"interval": 0}, "interval=0"),
                                      ({"weighted": "perhaps"}, "weighted='perhaps'"),
                                      ({"input": "sync"}, "does not take --input sync")])
def test_api_errors_are_dwbench_errors(s9, kw, says):
    args = {"cameras": s9.cameras, "keypoints": np.zeros((4, 10, 17, 2), np.float32), **kw}
    with pytest.raises(DwbenchError, match=re.escape(says)):
        dwbench.predict("triangulate", **args)


def test_readme_python_example_runs():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert blocks, "the README shows a Python example"
    for code in blocks:
        namespace: dict = {}
        exec(compile(code, "README.md", "exec"), namespace)  # noqa: S102 - the README's own example
