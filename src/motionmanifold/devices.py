"""Which compute device a command or an API call may use: checked once, with one line on misuse."""

from __future__ import annotations

from .errors import MotionManifoldError


def check_device(device: object, what: str = "--device") -> str:
    """``device`` if it names cpu, cuda or cuda:N and that device exists here."""
    import torch

    if not isinstance(device, str) or (device not in ("cpu", "cuda") and not device.startswith("cuda:")):
        raise MotionManifoldError(f"{what} must be cpu or cuda, got {device!r}")
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise MotionManifoldError(f"{what} {device}: no CUDA device is available here")
    return device
