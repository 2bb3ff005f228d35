"""Train the official-size DenseWarper (128 channels, 20 blocks, offsets at full resolution) for a fixed number of
steps on a device, and print step time, memory and the validation MPJPE (what a GPU user trains).

It is `dwbench train`'s own loop (:func:`dwbench.train.train`) with ``--device``; the step time is the median of
the steps after the first (which fills the item cache and, on CUDA, warms the kernels); memory is the peak
allocated by torch on CUDA, or the process's peak RSS on the CPU. Prints JSON.

    .venv/bin/python benchmarks/train_official.py --store runs/motion.h5 --device cuda --steps 200
    .venv/bin/python benchmarks/train_official.py --quick        # CI smoke run: a tiny model, 3 steps, the CPU
"""

from __future__ import annotations

import json
import resource
import statistics
import tempfile
import time
from pathlib import Path

import click
import torch


@click.command()
@click.option("--store", type=click.Path(exists=True, dir_okay=False), default=None,
              help="A store with heatmaps (default: the embedded sample, prepared here).")
@click.option("--source", default="synthetic:sb-like", show_default=True)
@click.option("--device", default="auto", show_default=True, help="auto, cpu, cuda, cuda:N or mps.")
@click.option("--interval", type=int, default=1, show_default=True)
@click.option("--steps", type=int, default=100, show_default=True)
@click.option("--batch-size", type=int, default=4, show_default=True)
@click.option("--val-stride", type=int, default=64, show_default=True)
@click.option("--max-val-sequences", type=int, default=4, show_default=True)
@click.option("--quick", is_flag=True, help="CI smoke run: 8 channels, 1 block, offsets at 1/4, 3 steps, on the CPU.")
def main(store, source, device, interval, steps, batch_size, val_stride, max_val_sequences, quick):
    from dwbench.device import resolve_device
    from dwbench.methods.densewarper.method import DenseWarperTask
    from dwbench.train import TrainConfig, train

    tmp = tempfile.TemporaryDirectory()
    if store is None or quick:
        from dwbench.data.prepare import prepare_sample

        store = prepare_sample(Path(tmp.name) / "s.h5", sources=["gt", source], max_frames=100, quiet=True)
    arch = {"channels": 8, "blocks": 1, "offset_stride": 4} if quick else {}
    if quick:
        device, steps, batch_size, val_stride, max_val_sequences = "cpu", 3, 2, 16, 1
    dev = resolve_device(device)
    task = DenseWarperTask(store, source=source, interval=interval, arch="official", val_stride=val_stride,
                           max_val_sequences=max_val_sequences, **arch)
    times: list[float] = []
    loss_fn = task.loss

    def timed_loss(model, batch):  # the step's forward + the loss; backward and the update follow in train()
        if dev.type == "cuda":
            torch.cuda.synchronize(dev)
        times.append(time.perf_counter())
        return loss_fn(model, batch)

    task.loss = timed_loss
    if dev.type == "cuda":
        torch.cuda.reset_peak_memory_stats(dev)
    t0 = time.perf_counter()
    record = train(task, Path(tmp.name) / "model", TrainConfig(epochs=10 ** 6, max_steps=steps,
                                                               batch_size=batch_size, val_every=steps),
                   quiet=True, device=str(dev))
    total = time.perf_counter() - t0
    # consecutive loss calls are one step apart (validation only runs at step 0 and at the end)
    step_s = [b - a for a, b in zip(times, times[1:])]
    vals = [row["val_mpjpe_mm"] for row in record["log"] if "val_mpjpe_mm" in row]
    if dev.type == "cuda":
        memory = {"cuda_peak_allocated_mb": torch.cuda.max_memory_allocated(dev) / 2 ** 20,
                  "device_name": torch.cuda.get_device_name(dev)}
    else:
        memory = {"peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}
    print(json.dumps({"device": str(dev), "quick": quick, "store": str(store), "source": source,
                      "interval": interval, "arch": task.arch, "steps": steps, "batch_size": batch_size,
                      "step_s_median": statistics.median(step_s[1:] or step_s) if step_s else None,
                      "first_step_s": step_s[0] if step_s else None, "total_s": total,
                      "val_mpjpe_mm_start": vals[0] if vals else None, "val_mpjpe_mm_end": vals[-1] if vals else None,
                      **memory}, indent=2))
    tmp.cleanup()


if __name__ == "__main__":
    main()
