"""Where torch work runs: ``--device auto|cpu|cuda|mps``.

``auto`` is CUDA when present, else Apple's MPS when present, else the CPU. A device that is named but absent
is a :class:`DwbenchError`. Results on the CPU do not depend on this module: it only places tensors.
"""

from __future__ import annotations

from typing import Any

from .errors import DwbenchError

DEVICES = ("auto", "cpu", "cuda", "mps")


def resolve_device(name: str = "auto"):
    """``"auto"`` / ``"cpu"`` / ``"cuda"`` / ``"cuda:1"`` / ``"mps"`` -> a present :class:`torch.device`."""
    import torch

    name = str(name or "auto").lower()
    kind = name.split(":", 1)[0]
    if kind not in DEVICES:
        raise DwbenchError(f"--device must be one of {', '.join(DEVICES)} (or cuda:N), got {name!r}")
    mps = getattr(torch.backends, "mps", None)
    has_mps = bool(mps is not None and mps.is_available())
    if kind == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "mps" if has_mps else "cpu")
    if kind == "cuda" and not torch.cuda.is_available():
        raise DwbenchError("--device cuda: this torch build sees no CUDA device (use --device cpu or auto)")
    if kind == "cuda" and ":" in name:
        index = name.split(":", 1)[1]
        if not index.isdigit() or int(index) >= torch.cuda.device_count():
            raise DwbenchError(f"--device {name}: this machine has CUDA devices 0..{torch.cuda.device_count() - 1}")
    if kind == "mps" and not has_mps:
        raise DwbenchError("--device mps: MPS is not available here (use --device cpu or auto)")
    return torch.device(name)


def device_for(device: str, supported: tuple[str, ...], who: str):
    """The torch device something that can use ``supported`` device types runs on: ``device`` resolved, or the
    CPU for ``auto`` where it names a type ``who`` cannot use; naming such a type is refused."""
    import torch

    dev = resolve_device(device)
    if dev.type != "cpu" and dev.type not in supported:
        if str(device).lower() == "auto":
            return torch.device("cpu")
        raise DwbenchError(f"{who} runs on the CPU only so far (--device {device} is not supported)")
    return dev


def to_device(obj: Any, device) -> Any:
    """``obj`` with every tensor in it (nested tuples, lists, dicts) moved to ``device``."""
    import torch

    if isinstance(obj, torch.Tensor):
        return obj.to(device)
    if isinstance(obj, (list, tuple)):
        return type(obj)(to_device(o, device) for o in obj)
    if isinstance(obj, dict):
        return {k: to_device(v, device) for k, v in obj.items()}
    return obj


def model_device(model):
    """The device of a module's parameters (the CPU for a module without any)."""
    import torch

    p = next(iter(model.parameters()), None)
    return p.device if p is not None else torch.device("cpu")
