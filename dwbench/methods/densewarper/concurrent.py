"""The temporal modes' Warpers side by side on the CPU's cores, one core each.

A group's 12 Warpers are independent computations (own parameters, own inputs). Their convolutions are small
(16 channels at 64x64, batch 4), and splitting each of them over 2 threads gained less than running two of them
at once with one thread each (``benchmarks/train_step.py``: on 2 cores a step took longer with 2 intra-op threads
than with 1). So on the CPU, with ``torch.get_num_threads()`` = n > 1, :func:`run_warpers` runs the Warpers on
n worker threads with one intra-op thread each, forward and backward:

* forward: each worker builds its Warpers' autograd graphs; :class:`_Concurrent` returns the outputs detached,
  so the caller's graph holds one node for all of them (the reentrant pattern of ``torch.utils.checkpoint``);
* backward: that node hands each output's gradient to its Warper's graph on a worker
  (``torch.autograd.backward``), which accumulates into that Warper's parameters only.

Each Warper is computed entirely by one thread in a fixed order, so the results are those of running the
Warpers one after another with one thread, whatever the number of workers (tests/test_deform_kernel.py).
"""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor
from typing import Callable, Sequence

import torch
import torch.nn as nn

_POOL: ThreadPoolExecutor | None = None
_POOL_SIZE = 0
_LOCK = threading.Lock()


def _pool(workers: int) -> ThreadPoolExecutor:
    global _POOL, _POOL_SIZE
    with _LOCK:
        if _POOL is None or _POOL_SIZE != workers:
            if _POOL is not None:
                _POOL.shutdown(wait=True)
            _POOL, _POOL_SIZE = ThreadPoolExecutor(workers, thread_name_prefix="dwbench-warper"), workers
        return _POOL


def _map(fn: Callable[[int], object], n: int, workers: int, grad: bool) -> list:
    """``[fn(0), ..., fn(n - 1)]`` on ``workers`` threads with one intra-op thread each and grad mode ``grad``."""
    def call(i: int):
        with torch.set_grad_enabled(grad):
            return fn(i)

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # process-wide: each worker's ops then run inline on the worker
    try:
        return list(_pool(workers).map(call, range(n)))
    finally:
        torch.set_num_threads(threads)


class _Concurrent(torch.autograd.Function):
    """Outputs of ``warpers[i](*inputs[i])`` computed on workers; gradients flow back into each Warper's graph."""

    @staticmethod
    def forward(ctx, warpers, inputs, workers, *params):
        ctx.set_materialize_grads(False)  # an output the loss does not read gets None, and its Warper no backward
        outs = _map(lambda i: warpers[i](*inputs[i]), len(warpers), workers, grad=True)
        ctx.outs, ctx.workers, ctx.n_params = outs, workers, len(params)
        return tuple(o.detach() for o in outs)

    @staticmethod
    def backward(ctx, *grads):
        outs = ctx.outs

        def back(i: int):
            if grads[i] is not None and outs[i].requires_grad:
                torch.autograd.backward(outs[i], grads[i])

        _map(back, len(outs), ctx.workers, grad=True)
        ctx.outs = None  # free the graphs
        return (None, None, None) + (None,) * ctx.n_params


def run_warpers(warpers: Sequence[nn.Module], inputs: Sequence[tuple[torch.Tensor, ...]]) -> list[torch.Tensor]:
    """``[warpers[i](*inputs[i]) for i ...]``, on the CPU's cores side by side (module doc) where there are several
    Warpers, several torch threads and CPU tensors; one after another elsewhere (GPU, one thread)."""
    workers = min(torch.get_num_threads(), len(warpers))
    if workers < 2 or inputs[0][0].device.type != "cpu":
        return [w(*a) for w, a in zip(warpers, inputs)]
    params = [p for w in warpers for p in w.parameters() if p.requires_grad]
    if torch.is_grad_enabled() and params:
        return list(_Concurrent.apply(warpers, inputs, workers, *params))
    return _map(lambda i: warpers[i](*inputs[i]), len(warpers), workers, grad=False)
