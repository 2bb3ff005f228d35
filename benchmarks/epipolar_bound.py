"""A non-learned bound of frame-specific evidence: held keypoints moved onto the target view's epipolar
line, then triangulated.

At target frame n of a block group only the view m that captured n sees the pose at n; the other views hold
their own captures of the group, from up to 3 intervals away. The view m's keypoint fixes a line in each other
view (its epipolar line) on which that view's joint at frame n lies; this moves each held keypoint to the nearest
point of that line (orthogonal projection, in undistorted pixels) and triangulates (unweighted DLT). It is what
the official fusion's frame-specific evidence (the line-max of the capturing view) says, used geometrically
instead of learned. Prints JSON per interval: root-relative MPJPE (mm, mean of the per-action means) of the held
group keypoints triangulated as they are ("held", DenseWarper none's evidence), moved onto the lines ("epipolar")
or half way ("epipolar_half", as the official fusion's 0.5 line + 0.5 own mixes), and of every view's keypoint at
the target frame ("full", the ceiling), over every block group of the test split.

    .venv/bin/python benchmarks/epipolar_bound.py --store runs/motion.h5 --source synthetic:sb-like [--interval 6]
    .venv/bin/python benchmarks/epipolar_bound.py --quick     # smoke run: the embedded sample, interval 1
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np


def _project_onto_lines(x: np.ndarray, lines: np.ndarray, share: float = 1.0) -> np.ndarray:
    """(N, 2) points moved ``share`` of the way to the nearest point of their (N, 3) unit-normal lines
    ``a u + b v + c = 0`` (1: onto the line)."""
    d = np.einsum("ni,ni->n", lines[:, :2], x) + lines[:, 2]
    return x - share * d[:, None] * lines[:, :2]


def evaluate(store_path: str, source: str, interval: int, split: str = "test") -> dict:
    from dwbench.data.store import open_store
    from dwbench.geometry.camera import undistort_points
    from dwbench.geometry.epipolar import epipolar_lines, fundamental_from_cameras
    from dwbench.geometry.triangulation import triangulate_cameras
    from dwbench.metrics import aggregate_per_action, mpjpe_root_relative
    from dwbench.schedule import make_schedule

    labels = ("held", "epipolar", "epipolar_half", "full")
    store = open_store(store_path)
    errors: dict[str, list] = {label: [] for label in labels}
    actions: list[np.ndarray] = []
    for name in store.sequence_names(split=split):
        seq = store.sequence(name)
        cams = seq.cameras
        V = len(cams)
        kp, _ = seq.keypoints(source)                                          # (V, T, J, 2) image px
        T, J = kp.shape[1], kp.shape[2]
        und = np.stack([undistort_points(cams[v], kp[v].reshape(-1, 2)).reshape(T, J, 2) for v in range(V)])
        F = {(a, b): fundamental_from_cameras(cams[a], cams[b]) for a in range(V) for b in range(V) if a != b}
        if T < V * interval:
            continue
        cap = make_schedule("interleaved", T, V, interval=interval, fps=seq.fps).groups()  # (G, V) capture frames
        G = cap.shape[0]
        held = und[np.arange(V)[None], cap]                                    # (G, V, J, 2)
        gt = np.asarray(seq.gt3d, dtype=np.float64)
        for m in range(V):                                                     # target frame: view m's capture
            n = cap[:, m]
            moved, half = held.copy(), held.copy()
            for v in range(V):
                if v == m:
                    continue
                lines = epipolar_lines(F[(m, v)], held[:, m].reshape(-1, 2)[None])[0]
                for out, share in ((moved, 1.0), (half, 0.5)):
                    out[:, v] = _project_onto_lines(held[:, v].reshape(-1, 2), lines, share).reshape(G, J, 2)
            full = und[:, n]                                                   # (V, G, J, 2)
            for label, uv in (("held", held.transpose(1, 0, 2, 3)), ("epipolar", moved.transpose(1, 0, 2, 3)),
                              ("epipolar_half", half.transpose(1, 0, 2, 3)), ("full", full)):
                X = triangulate_cameras(cams, uv, undistort=False)
                errors[label].append(mpjpe_root_relative(X, gt[n], root=store.root_joint))
            actions.append(np.full(G, seq.action, dtype=object))
    actions = np.concatenate(actions)
    out = {"interval": interval, "frames": int(actions.size)}
    for label in labels:       # the runner's aggregation: the mean of the per-action means
        out[f"{label}_mm"] = round(aggregate_per_action(np.concatenate(errors[label]), actions)["avg"], 2)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--store", help="a store with a test split (default: the embedded sample)")
    ap.add_argument("--source", default="synthetic:sb-like")
    ap.add_argument("--interval", type=int, action="append", help="repeatable (default 1, 6, 12)")
    ap.add_argument("--quick", action="store_true", help="the sample's first 60 frames a clip, interval 1 (smoke)")
    args = ap.parse_args()

    from dwbench.data.prepare import prepare_sample

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        store = args.store or prepare_sample(Path(tmp) / "s.h5", sources=[args.source],
                                             max_frames=60 if args.quick else None, quiet=True)
        for k in args.interval or ([1] if args.quick else [1, 6, 12]):
            t = time.perf_counter()
            row = evaluate(store, args.source, k)
            row["seconds"] = round(time.perf_counter() - t, 1)
            rows.append(row)
            print(json.dumps(row), flush=True)
    print(json.dumps({"store": str(args.store or "sample"), "source": args.source, "rows": rows}))


if __name__ == "__main__":
    main()
