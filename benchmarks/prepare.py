"""Benchmark of the prepare pipeline: heatmap rendering, rendering + writing per heatmap mode, bytes on disk.

Prints JSON. Every ratio is measured side by side in this one run (the machine's load varies a lot).

    python benchmarks/prepare.py            # full: 24 sample sequences x 500 frames x 4 views
    python benchmarks/prepare.py --quick    # CI smoke run
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from dwbench.data.heatmaps import DEFAULT_TRUNCATE, render_heatmaps, render_heatmaps_reference, to_float16
from dwbench.data.prepare import build_store, n_jobs
from dwbench.data.sample import sample_sequences
from _timing import best_ms


def _best_rate(fn, n_items: int, repeat: int) -> float:
    """Items per second of the fastest of ``repeat`` calls (the least disturbed by other load)."""
    return n_items / (best_ms(fn, repeat) / 1000.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny sizes, for a smoke run")
    args = ap.parse_args()
    n_seq, T, repeat = (4, 24, 1) if args.quick else (24, 500, 2)
    seqs = list(sample_sequences(max_frames=T))[:n_seq]
    frame_views = sum(s.n_frames * s.n_views for s in seqs)
    cpus = n_jobs(0)

    rng = np.random.default_rng(0)
    n = 64 if args.quick else 512
    params = np.zeros((n, 17, 2, 4), np.float32)
    params[..., :2] = rng.uniform(8, 56, (n, 17, 2, 2))
    params[..., 2] = 2.0
    params[..., 0, 3] = 1.0
    n_ref = min(n, 64)
    result = {"quick": args.quick, "cpu_count": os.cpu_count(), "cpus_usable": cpus, "joints": 17,
              "heatmap_size": 64, "truncate_sigmas": DEFAULT_TRUNCATE, "load_average_1min": os.getloadavg()[0]}
    result["render_fv_per_s"] = _best_rate(lambda: render_heatmaps(params, 64), n, repeat + 1)
    result["render_untruncated_fv_per_s"] = _best_rate(lambda: render_heatmaps(params, 64, None), n, repeat + 1)
    result["render_float16_fv_per_s"] = _best_rate(lambda: to_float16(render_heatmaps(params, 64)), n, repeat + 1)
    result["render_reference_fv_per_s"] = _best_rate(lambda: render_heatmaps_reference(params[:n_ref], 64), n_ref,
                                                     repeat + 1)
    result["render_speedup_vs_reference"] = result["render_fv_per_s"] / result["render_reference_fv_per_s"]

    # (name, heatmap mode, jobs, truncate): one process, then one worker per usable CPU (worker start-up included)
    cases = [("none", "none", 1, DEFAULT_TRUNCATE), ("params", "params", 1, DEFAULT_TRUNCATE),
             ("dense", "dense", 1, DEFAULT_TRUNCATE), (f"dense_jobs{cpus}", "dense", cpus, DEFAULT_TRUNCATE),
             ("dense_untruncated", "dense", cpus, None)]
    modes = {}
    with tempfile.TemporaryDirectory() as tmp:
        # warm-up: imports, the provenance's git call and input hash, page cache
        build_store(seqs[:1], Path(tmp) / "warm.h5", dataset="sample", sources=["gt"], config={}, quiet=True)
        for name, mode, jobs, truncate in cases:
            best, size = float("inf"), 0
            for i in range(repeat):
                out = Path(tmp) / f"{name}{i}.h5"
                t = time.perf_counter()
                build_store(seqs, out, dataset="sample", sources=["gt"], heatmaps=mode, truncate=truncate,
                            jobs=jobs, config={}, quiet=True)
                best = min(best, time.perf_counter() - t)
                size = out.stat().st_size
                out.unlink()
            modes[name] = {"jobs": jobs, "truncate": truncate, "fv_per_s": frame_views / best,
                           "bytes_per_fv": size / frame_views}
    for name in modes:
        # what the heatmaps alone cost on disk, beyond a store without them
        modes[name]["heatmap_bytes_per_fv"] = modes[name]["bytes_per_fv"] - modes["none"]["bytes_per_fv"]
    result["prepare"] = modes
    result["dense_speedup_jobs"] = modes[f"dense_jobs{cpus}"]["fv_per_s"] / modes["dense"]["fv_per_s"]
    result["dense_size_ratio_untruncated_vs_truncated"] = (modes["dense_untruncated"]["heatmap_bytes_per_fv"]
                                                           / modes[f"dense_jobs{cpus}"]["heatmap_bytes_per_fv"])
    result["frame_views"] = frame_views
    result["targets"] = {"dense_fv_per_s": 5000, "dense_bytes_per_fv": 12 * 1024, "params_bytes_per_fv": 512}
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
