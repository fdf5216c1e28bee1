"""Training clips for DYN: sliding windows of T frames (stride 1) over each trial's latent path.

Every step i of a window has its input X_i, its target X_{i+1} (and pose Y_{i+1}), and its control
states X_i^h: the n states of its own history up to and including X_i (the paper's X_i^h), with
the trial's first frame repeated where the history would reach before the trial starts.
The last ``validation_fraction`` of every trial is held out: validation windows lie there.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import pairwise

import numpy as np
import torch
from numpy.typing import NDArray

from ..errors import MotionManifoldError
from .latent import LatentSpace


@dataclass(frozen=True, eq=False)
class Windows:
    """Index arrays into the frame tables: ``inputs`` (W, T), ``controls`` (W, T, n); the target
    of a step is the next frame, ``inputs + 1``."""

    inputs: torch.Tensor
    controls: torch.Tensor

    def __len__(self) -> int:
        return int(self.inputs.shape[0])


def history_index(trial_start: int, frame: int, n: int) -> NDArray[np.int64]:
    """Rows of the n states up to ``frame`` (inclusive), clamped at the trial's first frame."""
    return np.maximum(np.arange(frame - n + 1, frame + 1), trial_start)


def make_windows(
    bounds: tuple[int, ...], window: int, n_control: int, validation_fraction: float
) -> tuple[Windows, Windows]:
    """Train and validation windows over trials ``bounds`` (0, ..., N)."""
    train: list[tuple[int, int]] = []
    val: list[tuple[int, int]] = []
    for lo, hi in pairwise(bounds):
        cut = hi - round(validation_fraction * (hi - lo))
        # a window uses frames s .. s + T (T inputs and the target after the last)
        train += [(lo, s) for s in range(lo, cut - window)]
        val += [(lo, s) for s in range(max(cut - 1, lo), hi - window)]
    if not train:
        raise MotionManifoldError(f"no training window of {window} frames fits the trials (too short?)")
    return _index(train, window, n_control), _index(val, window, n_control)


def _index(starts: list[tuple[int, int]], window: int, n: int) -> Windows:
    inputs = np.array([np.arange(s, s + window) for _, s in starts], dtype=np.int64).reshape(-1, window)
    controls = np.array(
        [[history_index(lo, s + i, n) for i in range(window)] for lo, s in starts], dtype=np.int64
    ).reshape(-1, window, n)
    return Windows(torch.as_tensor(inputs), torch.as_tensor(controls))


@dataclass(frozen=True, eq=False)
class FrameTables:
    """Per-frame tensors the windows index: latents X, decoded poses F(X) (Theta's input) and the
    real poses Y (the loss's target), float32 on the training device."""

    X: torch.Tensor
    FX: torch.Tensor
    Y: torch.Tensor

    @classmethod
    def build(cls, latent: LatentSpace, device: torch.device) -> FrameTables:
        X64 = torch.as_tensor(latent.X, dtype=torch.float64)
        with torch.no_grad():
            FX = torch.cat([latent.decoder.decode_mean(X64[k : k + 2048]) for k in range(0, len(X64), 2048)])
        Y = torch.as_tensor(latent.frames.Y)
        return cls(X64.float().to(device), FX.float().to(device), Y.float().to(device))
