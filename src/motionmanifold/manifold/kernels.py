"""The RBF (squared exponential) kernel with ARD lengthscales, in torch float64.

k(x, x') = s^2 exp(-1/2 sum_q (x_q - x'_q)^2 / l_q^2); the training covariance adds noise
variance sigma^2 on the diagonal. Parameters live in log space so that optimisation is unconstrained.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class RBFParams:
    log_variance: torch.Tensor  # () signal variance s^2
    log_lengthscales: torch.Tensor  # (d,)
    log_noise: torch.Tensor  # () noise variance sigma^2

    @property
    def variance(self) -> torch.Tensor:
        return self.log_variance.exp()

    @property
    def lengthscales(self) -> torch.Tensor:
        return self.log_lengthscales.exp()

    @property
    def noise(self) -> torch.Tensor:
        return self.log_noise.exp()

    def to(self, device: torch.device | str) -> RBFParams:
        return RBFParams(
            self.log_variance.to(device), self.log_lengthscales.to(device), self.log_noise.to(device)
        )

    def as_dict(self) -> dict[str, object]:
        return {
            "variance": float(self.variance),
            "lengthscales": [float(v) for v in self.lengthscales],
            "noise": float(self.noise),
        }


def scaled_sqdist(a: torch.Tensor, b: torch.Tensor, lengthscales: torch.Tensor) -> torch.Tensor:
    """Squared distances between rows of ``a / l`` and ``b / l``, clamped at 0."""
    a = a / lengthscales
    b = b / lengthscales
    d = (a * a).sum(-1)[..., :, None] + (b * b).sum(-1)[..., None, :] - 2.0 * a @ b.transpose(-1, -2)
    return d.clamp_min(0.0)


def rbf(a: torch.Tensor, b: torch.Tensor, p: RBFParams) -> torch.Tensor:
    """Cross-covariance k(a, b) without noise.

    With and without autograd the same operations run in the same order, so both give the same
    bits: the sparse bound (autograd) and the decoder built after the fit (no autograd) must see
    the same K_mm, or a borderline Cholesky can need jitter in one and not in the other.
    """
    a = a / p.lengthscales
    b = b / p.lengthscales
    cross = torch.mm(a, b.T) if a.dim() == 2 and b.dim() == 2 else a @ b.transpose(-1, -2)
    cutoff = _underflow(cross.dtype)
    if torch.is_grad_enabled() and any(t.requires_grad for t in (a, b, p.log_variance)):
        d = ((cross * 2.0 - (a * a).sum(-1)[..., :, None]) - (b * b).sum(-1)[..., None, :]).clamp_max(0.0)
        e = d * 0.5
        return e.masked_fill(e < cutoff, -math.inf).exp() * p.variance
    # no autograd: in place, without N x N temporaries (the exact fit's hot path)
    out = cross
    out.mul_(2.0).sub_((a * a).sum(-1)[..., :, None]).sub_((b * b).sum(-1)[..., None, :]).clamp_max_(0.0)
    out.mul_(0.5)
    return out.masked_fill_(out < cutoff, -math.inf).exp_().mul_(p.variance)


def augmented_points(b: torch.Tensor, p: RBFParams) -> torch.Tensor:
    """Fixed points b (N, d) as the (d + 2, N) matrix that :func:`rbf_fused` multiplies with:
    rows b / l, 1 and log s^2 - |b / l|^2 / 2."""
    s = b / p.lengthscales
    return torch.cat(
        [s, torch.ones_like(s[:, :1]), p.log_variance - 0.5 * (s * s).sum(-1, keepdim=True)], dim=1
    ).T


def rbf_fused(a: torch.Tensor, b_aug: torch.Tensor, p: RBFParams) -> torch.Tensor:
    """k(a, b) (M, N) for points a (M, d) against ``augmented_points(b)``, without autograd: the
    log kernel a.b / l^2 - |a / l|^2 / 2 - |b / l|^2 / 2 + log s^2 is one matmul of augmented
    rows, then exp in place. Three passes over the (M, N) result instead of rbf's ten: at 1,000
    points against 2,179 that is most of a batched decoder's time. Rounding differs from rbf's
    (the same expansion, summed in another order), within a few units of the last place."""
    a = a / p.lengthscales
    aug = torch.cat([a, -0.5 * (a * a).sum(-1, keepdim=True), torch.ones_like(a[:, :1])], dim=1)
    out = torch.mm(aug, b_aug)
    return torch.nn.functional.threshold(out, _underflow(out.dtype), -math.inf, inplace=True).exp_()


def _underflow(dtype: torch.dtype) -> float:
    """The exponent below which exp() leaves the normal floats of ``dtype``. Kernel values there are
    set to exactly 0: they are below the dtype's resolution against any value of order 1, and
    denormal floats slow every operation that reads them by ~10x (a float32 decoder spent 80% of
    a batched synthesis step in exp and in the matmul after it)."""
    return math.log(torch.finfo(dtype).tiny)
