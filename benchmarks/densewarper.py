"""DenseWarper end to end on CPU: streaming latency and throughput, batch throughput, test-set evaluation time.

Runs the CPU default model (untrained weights: the cost does not depend on them) on test sequences of the
embedded sample, measured side by side in one run:

- streaming (the paper's sliding window, one capture at a time: heatmap read + fusion + 3 warps + DLT):
  per-capture latency median / p95, output poses per second, and the real-time factor against four 50 fps
  cameras (200 poses/s);
- batch (block groups, 8 per forward): poses per second, and the ratio to streaming;
- the time to evaluate the full Human3.6M test set (S9 + S11, 117,852 frames) at the official evaluation stride
  (every 64th group), extrapolated from the measured batch time per group.

    .venv/bin/python benchmarks/densewarper.py [--quick] [--threads 2] [--arch cpu|official]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import torch

H36M_TEST_FRAMES = 59527 + 58325  # S9 + S11 at 50 Hz (../shared/data/h36m_motion/README.md)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a few groups only (CI smoke run)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--arch", choices=["cpu", "official"], default="cpu")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    from dwbench.data.prepare import prepare_sample
    from dwbench.data.store import open_store
    from dwbench.methods import get_method
    from dwbench.methods.densewarper.method import CPU_ARCH, OFFICIAL_ARCH
    from dwbench.methods.densewarper.model import DenseWarperModel, count_params, flops_per_group
    from dwbench.schedule import make_schedule

    arch = CPU_ARCH if args.arch == "cpu" else OFFICIAL_ARCH
    n_frames = 40 if args.quick else 200
    source = "synthetic:sb-like"
    with tempfile.TemporaryDirectory() as tmp:
        store = prepare_sample(Path(tmp) / "s.h5", sources=[source], max_frames=n_frames, quiet=True)
        with open_store(store) as st:
            seq = st.sequence(st.sequence_names(split="test")[0])
            sched = make_schedule("interleaved", seq.n_frames, st.n_views, interval=1)
            model = DenseWarperModel(n_views=st.n_views, n_joints=17, heatmap_size=seq.heatmap_size(source),
                                     **arch).eval()

            def method(**opts):
                m = get_method("densewarper", ablation="fusion", **opts)
                m._model = model  # an untrained model of the chosen architecture (cost only)
                model.ablation = "full"
                return m

            stream = method(stream=True)
            t = time.perf_counter()
            stream.predict(seq, source, sched)
            t_stream = time.perf_counter() - t
            d = stream.describe()
            batch = method(grouping="block")
            t = time.perf_counter()
            poses = batch.predict(seq, source, sched)
            t_batch = time.perf_counter() - t
    n_groups = len(poses) / 4
    per_group_s = t_batch / n_groups
    test_groups = H36M_TEST_FRAMES // 4
    print(json.dumps({
        "benchmark": "densewarper", "arch": arch, "threads": args.threads, "params": count_params(model),
        "gflops_per_group": flops_per_group(model) / 1e9,
        "stream": {"captures": int(len(stream._latency_ms)), "latency_median_ms": d["latency_ms"],
                   "latency_p95_ms": d["latency_p95_ms"], "poses_per_second": d["poses_per_second"],
                   "realtime_factor_4x50fps": d["realtime_factor_4x50fps"], "seconds": t_stream},
        "batch": {"poses": int(len(poses)), "poses_per_second": len(poses) / t_batch, "seconds": t_batch,
                  "speedup_vs_stream": (len(poses) / t_batch) / d["poses_per_second"]},
        "h36m_test_set": {"frames": H36M_TEST_FRAMES, "groups": test_groups, "eval_stride": 64,
                          "estimated_seconds": per_group_s * test_groups / 64,
                          "estimated_seconds_every_group": per_group_s * test_groups},
    }, indent=2))


if __name__ == "__main__":
    main()
