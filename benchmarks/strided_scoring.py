"""Strided scoring against every group: does ``--eval-stride N`` estimate the every-group MPJPE?

For each interval, each method (sparse triangulation, weighted as by default, and fusion-only DenseWarper) is run
on every group of the test split and at ``--eval-stride``; prints JSON with both averages, their ratio, the frames
each scored and the seconds each took. The selection rule is :func:`dwbench.schedule.strided_groups` (about
1/N of each clip's frames, whole groups spread over it).

    .venv/bin/python benchmarks/strided_scoring.py --store runs/motion.h5 --source synthetic:sb-like [--stride 16]
        [--interval 1 --interval 6 --interval 12] [--quick]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

METHODS = {"triangulate": {}, "densewarper-fusion": {"ablation": "fusion"}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--store", help="a store with a test split (default: the embedded sample)")
    ap.add_argument("--source", default="synthetic:sb-like")
    ap.add_argument("--stride", type=int, default=16)
    ap.add_argument("--interval", type=int, action="append", help="repeatable (default 1, 6, 12)")
    ap.add_argument("--method", action="append", choices=sorted(METHODS), help="repeatable (default both)")
    ap.add_argument("--quick", action="store_true", help="the sample's first 40 frames a clip, interval 1 (smoke)")
    args = ap.parse_args()

    from dwbench.data.prepare import prepare_sample
    from dwbench.runner import run

    intervals = args.interval or ([1] if args.quick else [1, 6, 12])
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        store = args.store or prepare_sample(Path(tmp) / "s.h5", sources=[args.source],
                                             max_frames=40 if args.quick else None, quiet=True)
        for k in intervals:
            for name in args.method or sorted(METHODS):
                method = "densewarper" if name.startswith("densewarper") else name
                row = {"method": name, "interval": k, "stride": args.stride}
                for label, stride in (("every", 1), ("strided", args.stride)):
                    t = time.perf_counter()
                    m = run(store, method, out=Path(tmp) / f"{name}_k{k}_s{stride}", input="sparse", interval=k,
                            source=args.source, eval_stride=stride, options=METHODS[name])
                    row[f"{label}_mm"] = round(m["mpjpe_mm"]["avg"], 3)
                    row[f"{label}_frames"] = m["n_frames"]
                    row[f"{label}_s"] = round(time.perf_counter() - t, 1)
                row["ratio"] = round(row["strided_mm"] / row["every_mm"], 4)
                rows.append(row)
                print(json.dumps(row), flush=True)
    print(json.dumps({"store": str(args.store or "sample"), "source": args.source, "rows": rows}))


if __name__ == "__main__":
    main()
