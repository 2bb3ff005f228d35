"""Peak memory of `prepare` importing a researcher's own heatmaps (``--source heatmaps:FILE.h5``), per clip length.

For each length T a synthetic 4-view T-frame 17 x 64 x 64 import (unit Gaussians at the projected GT joints of
the embedded sample's S9 motion, tiled to T frames) is written, then one fresh process runs ``build_store`` on it
(``--heatmaps dense``, one job) and reports its peak RSS (``ru_maxrss``). The import is read in frame blocks, so
the peak should not grow with T; ``whole_float32_mib`` is what one float32 copy of the clip's maps would take.
Prints JSON.

    python benchmarks/heatmap_import_memory.py                  # 300 and 3000 frames
    python benchmarks/heatmap_import_memory.py --quick          # 60 and 300 frames
    python benchmarks/heatmap_import_memory.py --frames 60,600 --dir /tmp/x
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

V, J, S = 4, 17, 64


def sequence(T: int):
    """The first S9 sample sequence with its motion tiled (forwards, then backwards, ...) to T frames."""
    from dwbench.data.sample import sample_sequences

    seq = next(sample_sequences(subjects=["S9"]))
    idx = np.arange(T) % (2 * seq.n_frames - 2)
    idx = np.where(idx < seq.n_frames, idx, 2 * seq.n_frames - 2 - idx)
    seq.gt3d = np.ascontiguousarray(seq.gt3d[idx])
    return seq


def write_import(path: Path, T: int) -> None:
    """The T-frame import, written block by block (gzip level 1: the maps are mostly zeros)."""
    import h5py

    from dwbench.data.heatmaps import crop_boxes, gt_modes, heatmap_affines, heatmap_params, render_heatmaps
    from dwbench.data.prepare import gt_keypoints

    seq = sequence(T)
    gt2d = gt_keypoints(seq)
    affine = heatmap_affines(*crop_boxes(gt2d), S)
    with h5py.File(path, "w") as f:
        g = f.create_group(seq.name)
        g["affine"] = affine
        ds = g.create_dataset("heatmaps", shape=(V, T, J, S, S), dtype=np.float16, chunks=(1, 16, J, S, S),
                              compression="gzip", compression_opts=1)
        for v in range(V):
            for t0 in range(0, T, 256):
                t1 = min(T, t0 + 256)
                params = heatmap_params(gt_modes(gt2d[v, t0:t1]), affine[v, t0:t1], 2.0)
                ds[v, t0:t1] = render_heatmaps(params, S).astype(np.float16)


def child(path: Path, T: int, out: Path) -> None:
    """Prepare the import in this (fresh) process; print its peak RSS in MiB."""
    import resource

    from dwbench.data.prepare import build_store

    t = time.perf_counter()
    build_store([sequence(T)], out, dataset="bench", sources=[f"heatmaps:{path}"], heatmaps="dense", jobs=1,
                quiet=True, config={})
    seconds = time.perf_counter() - t
    print(json.dumps({"peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                      "seconds": seconds}))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="60 and 300 frames")
    ap.add_argument("--frames", default=None, help="comma-separated clip lengths [default: 300,3000]")
    ap.add_argument("--dir", default=None, help="folder for the imports and stores [default: a temporary one]")
    ap.add_argument("--child", nargs=3, metavar=("IMPORT", "T", "OUT"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(Path(args.child[0]), int(args.child[1]), Path(args.child[2]))
        return
    lengths = [int(x) for x in (args.frames or ("60,300" if args.quick else "300,3000")).split(",")]
    with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
        result = {"views": V, "joints": J, "heatmap_size": S, "peak_rss_mib": {}, "prepare_seconds": {},
                  "whole_float32_mib": {}, "import_file_mib": {}}
        for T in lengths:
            path = Path(tmp) / f"import_{T}.h5"
            write_import(path, T)
            r = subprocess.run([sys.executable, __file__, "--child", str(path), str(T), str(Path(tmp) / f"s{T}.h5")],
                               capture_output=True, text=True, check=False)
            if r.returncode != 0:
                sys.exit(f"prepare of the {T}-frame import failed: {r.stderr.strip().splitlines()[-1:]}")
            got = json.loads(r.stdout.strip().splitlines()[-1])
            result["peak_rss_mib"][T] = round(got["peak_rss_mib"], 1)
            result["prepare_seconds"][T] = round(got["seconds"], 2)
            result["whole_float32_mib"][T] = round(V * T * J * S * S * 4 / 2**20, 1)
            result["import_file_mib"][T] = round(path.stat().st_size / 2**20, 1)
            path.unlink()
    print(json.dumps(result))


if __name__ == "__main__":
    main()
