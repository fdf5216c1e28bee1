"""The latent space DYN steps in, and its decoder: the GPLVM's F_GP, or for the no-gplvm ablation
PCA of the same dimension with its linear decoder (so the comparison isolates the GPLVM)."""

from __future__ import annotations

import hashlib
from copy import deepcopy
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

from ..features.frames import PoseFrames
from ..manifold.gplvm import pca
from ..manifold.io import Manifold, pose_hash
from ..manifold.settings import DTYPE


class PoseDecoder(Protocol):
    """What DYN needs of a decoder: latent points (..., d) -> standardized poses (..., D)."""

    def decode_mean(self, x: torch.Tensor) -> torch.Tensor: ...

    def decode_variance(self, x: torch.Tensor, include_noise: bool = False) -> torch.Tensor: ...


def decoder_in(decoder: PoseDecoder, precision: str) -> PoseDecoder:
    """The decoder itself ("float64") or a float32 copy of it ("float32"). The GP is fitted and
    stored in float64; the float32 copy decodes the training latents within 0.002 standardized units
    of it (Y has std 0.5). Training's loss runs through it by default (float64 throughput is a
    fraction of float32's, on GPUs most of all); synthesis may choose it for speed."""
    if precision == "float64" or not isinstance(decoder, nn.Module):
        return decoder
    copy: PoseDecoder = deepcopy(decoder).float()
    return copy


class LinearDecoder(nn.Module):
    """y = mean + x W: PCA's decoder, with a constant variance (PCA has no confidence)."""

    W: torch.Tensor
    mean: torch.Tensor

    def __init__(self, loadings: NDArray[np.float64], mean: NDArray[np.float64]) -> None:
        super().__init__()
        self.register_buffer("W", torch.as_tensor(loadings, dtype=DTYPE))
        self.register_buffer("mean", torch.as_tensor(mean, dtype=DTYPE))

    def decode_mean(self, x: torch.Tensor) -> torch.Tensor:
        return self.mean + x.to(self.W.dtype) @ self.W

    def decode_variance(self, x: torch.Tensor, include_noise: bool = False) -> torch.Tensor:
        return torch.zeros(x.shape[:-1], dtype=self.W.dtype, device=x.device)


@dataclass(frozen=True, eq=False)
class LatentSpace:
    """Per-frame latents X (N, d) of the training trials, the poses Y they stand for, and a
    differentiable decoder X -> Y (``decode_mean``)."""

    kind: str  # "gplvm" or "pca"
    X: NDArray[np.float64]
    frames: PoseFrames
    decoder: PoseDecoder

    @property
    def dim(self) -> int:
        return int(self.X.shape[1])

    @property
    def pose_dim(self) -> int:
        return int(self.frames.Y.shape[1])

    def fingerprint(self) -> str:
        """A hash of the latents and the poses they stand for: a model trained here fits no other space."""
        h = hashlib.sha256(np.ascontiguousarray(self.X).tobytes())
        h.update(pose_hash(self.frames).encode())
        return h.hexdigest()

    @classmethod
    def from_manifold(cls, manifold: Manifold, kind: str = "gplvm") -> LatentSpace:
        if kind == "gplvm":
            return cls("gplvm", manifold.X, manifold.frames, manifold.decoder)
        scores, loadings, mean = pca(manifold.frames.Y, manifold.X.shape[1])
        # on the device of the GPLVM's decoder, as every consumer of a latent space expects
        linear = LinearDecoder(loadings, mean).to(manifold.decoder.Z.device)
        return cls("pca", scores, manifold.frames, linear)
