"""Autoregressive synthesis under default control (Algorithm 1 with no target): each step's control
states are the character's own n most recent states. And how long such a rollout stays walking:
the known failures of autoregressive models are a collapse to a frozen pose and a drift off the
manifold, and both are measured here."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from numpy.typing import NDArray

from .latent import PoseDecoder
from .network import DYN


def autoregress(model: DYN, decoder: PoseDecoder, history: torch.Tensor, steps: int) -> torch.Tensor:
    """From ``history`` (B, n, d), the n most recent latent states of B characters, synthesize
    ``steps`` further states (B, steps, d) under default control."""
    model.eval()
    with torch.no_grad():
        cx = history.float()
        cy = decoder.decode_mean(cx.double()).float()
        x, y = cx[:, -1], cy[:, -1]
        h: torch.Tensor | None = None
        out = []
        for _ in range(steps):
            x, h = model.step(x, y, cx, cy, h)
            y = decoder.decode_mean(x.double()).float()
            cx = torch.cat([cx[:, 1:], x.unsqueeze(1)], dim=1)
            cy = torch.cat([cy[:, 1:], y.unsqueeze(1)], dim=1)
            out.append(x)
    return torch.stack(out, dim=1)


@dataclass(frozen=True)
class Stability:
    stable_frames: NDArray[np.int64]  # per character: frames before it froze or left the manifold
    step_ratio: NDArray[np.float64]  # mean latent step over the last window / the data's median step
    variance: NDArray[np.float64]  # mean GP variance along the path (0 for a linear decoder)


def stability(
    path: torch.Tensor,
    variance: NDArray[np.float64],
    data_step: float,
    max_variance: float,
    window: int = 60,
    frozen_ratio: float = 0.1,
) -> Stability:
    """A character counts as failed from the first ``window``-frame stretch whose mean latent step is
    below ``frozen_ratio`` of the data's median step (frozen), or the first frame whose GP variance
    (``variance`` (B, T), e.g. ``decoder.decode_variance(path)``) exceeds ``max_variance`` (off the
    manifold)."""
    p = path.double()
    steps = (p[:, 1:] - p[:, :-1]).norm(dim=-1).cpu().numpy()
    var = np.asarray(variance, dtype=np.float64)
    n_chars, n = var.shape
    stable = np.full(n_chars, n, dtype=np.int64)
    for c in range(n_chars):
        off = np.flatnonzero(var[c] > max_variance)
        if off.size:
            stable[c] = min(stable[c], int(off[0]))
        if steps.shape[1] >= window:
            run = np.convolve(steps[c], np.ones(window) / window, mode="valid")
            frozen = np.flatnonzero(run < frozen_ratio * data_step)
            if frozen.size:
                stable[c] = min(stable[c], int(frozen[0]))
    tail = steps[:, -window:].mean(axis=1) / data_step
    return Stability(stable, tail, var.mean(axis=1))
