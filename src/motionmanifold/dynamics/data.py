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
from .latent import LatentSpace, PoseDecoder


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
    """Per-frame tensors the windows index, float32 on the training device: the latents X and real
    poses Y (the loss's targets), and the inputs DYN reads, X_in and their decoded poses F(X_in)
    (Theta's input): X itself, or X with noise (see :meth:`perturbed`)."""

    X: torch.Tensor
    Y: torch.Tensor
    X_in: torch.Tensor
    FX_in: torch.Tensor

    @classmethod
    def build(cls, latent: LatentSpace, device: torch.device) -> FrameTables:
        # decoded where the decoder lives (LatentSpace keeps it on the manifold's device)
        X64 = torch.as_tensor(latent.X, dtype=torch.float64, device=device)
        FX = decode_all(latent.decoder, X64)
        X = X64.float()
        return cls(X, torch.as_tensor(latent.frames.Y).float().to(device), X, FX.float().to(device))

    def perturbed(self, std: float, decoder: PoseDecoder) -> FrameTables:
        """Inputs with Gaussian noise of ``std`` per latent dimension, drawn from torch's global
        generator, their poses decoded from the noisy latents; the targets stay clean. One draw per
        frame, shared by all the windows that hold the frame (training draws it once per epoch:
        decoding N frames once is ~20x cheaper than decoding every window's frames)."""
        X_in = self.X + std * torch.randn_like(self.X)
        return FrameTables(self.X, self.Y, X_in, decode_all(decoder, X_in).float())


def decode_all(decoder: PoseDecoder, X: torch.Tensor, chunk: int = 2048) -> torch.Tensor:
    """F(X) for many latents, in chunks (a chunk's kernel is chunk x N), without autograd."""
    with torch.no_grad():
        return torch.cat([decoder.decode_mean(X[k : k + chunk]) for k in range(0, len(X), chunk)])
