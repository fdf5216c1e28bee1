"""Projecting new poses into the manifold: Y* -> X* under the GP likelihood.

For each pose y*, x* minimises the negative log predictive density plus the latent prior,
    1/2 ||y* - mu(x*)||^2 / v(x*) + D/2 log v(x*) + 1/2 ||x*||^2,   v = var(x*) + sigma^2,
started at the latent point of the nearest training pose (GPy and GPyTorch users ask for this
"inverse" mapping; the decoder is differentiable, so L-BFGS on all points at once is cheap).
"""

from __future__ import annotations

import torch

from ..errors import MotionManifoldError
from .decoder import GPDecoder
from .settings import DTYPE


def project(
    decoder: GPDecoder,
    Y_star: torch.Tensor,
    X_train: torch.Tensor,
    Y_train: torch.Tensor,
    iters: int = 50,
    latent_prior: bool = True,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Latent points (b, d) for standardized poses (b, D), and each point's objective (b,)."""
    Y_star = torch.as_tensor(Y_star, dtype=DTYPE, device=decoder.Z.device)
    if Y_star.ndim != 2 or Y_star.shape[1] != decoder.out_dim:
        raise MotionManifoldError(
            f"poses to project must be (b, {decoder.out_dim}), got {tuple(Y_star.shape)}"
        )
    if not bool(torch.isfinite(Y_star).all()):
        raise MotionManifoldError("poses to project hold NaN or infinite values")
    cols = decoder.columns
    y = Y_star[:, cols]
    nearest = torch.cdist(y, Y_train.to(y)[:, cols]).argmin(dim=1)
    x = X_train.to(y)[nearest].clone().requires_grad_(True)
    n_out = len(cols)

    def per_point(x: torch.Tensor) -> torch.Tensor:
        mu = decoder.decode_mean(x)[:, cols]
        v = decoder.decode_variance(x, include_noise=True)
        nll = 0.5 * ((y - mu) ** 2).sum(-1) / v + 0.5 * n_out * torch.log(v)
        return nll + 0.5 * (x * x).sum(-1) if latent_prior else nll

    opt = torch.optim.LBFGS([x], max_iter=iters, line_search_fn="strong_wolfe", tolerance_change=1e-12)

    def closure() -> torch.Tensor:
        opt.zero_grad()
        loss = per_point(x).sum()
        loss.backward()  # type: ignore[no-untyped-call]
        return loss

    if iters > 0:
        opt.step(closure)  # type: ignore[no-untyped-call]
    with torch.no_grad():
        return x.detach(), per_point(x)
