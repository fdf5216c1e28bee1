"""Projecting new poses into the manifold: Y* -> X* under the GP likelihood.

For each pose y*, x* minimises the negative log predictive density plus the latent prior,
    1/2 ||y* - mu(x*)||^2 / v(x*) + D/2 log v(x*) + 1/2 ||x*||^2,   v = var(x*) + sigma^2,
started at the latent point of the nearest training pose (GPy and GPyTorch users ask for this
"inverse" mapping; the decoder is differentiable, so L-BFGS on all points at once is cheap).

``objective="reconstruction"`` minimises the squared pose error 1/2 ||y* - mu(x*)||^2 alone, from the
same start. For a pose unlike every training pose the likelihood is lowered most by moving x* off
the manifold, where v(x*) is large enough to "explain" the error; where the latent point is to be
used (a control target, a state to step from) it must stay where the decoder is confident, and the
reconstruction objective keeps it there (measured: 07_08 projected into a manifold of 07_04 and 07_12
decodes with a mean squared error 0.21 by likelihood, lower than its start by reconstruction).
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
    objective: str = "likelihood",
) -> tuple[torch.Tensor, torch.Tensor]:
    """Latent points (b, d) for standardized poses (b, D), and each point's objective (b,)."""
    Y_star = torch.as_tensor(Y_star, dtype=DTYPE, device=decoder.Z.device)
    if Y_star.ndim != 2 or Y_star.shape[1] != decoder.out_dim:
        raise MotionManifoldError(
            f"poses to project must be (b, {decoder.out_dim}), got {tuple(Y_star.shape)}"
        )
    if not bool(torch.isfinite(Y_star).all()):
        raise MotionManifoldError("poses to project hold NaN or infinite values")
    if objective not in ("likelihood", "reconstruction"):
        raise MotionManifoldError(
            f"projection objective must be likelihood or reconstruction, got {objective!r}"
        )
    cols = decoder.columns
    y = Y_star[:, cols]
    nearest = torch.cdist(y, Y_train.to(y)[:, cols]).argmin(dim=1)
    x = X_train.to(y)[nearest].clone().requires_grad_(True)
    n_out = len(cols)

    def per_point(x: torch.Tensor) -> torch.Tensor:
        mu = decoder.decode_mean(x)[:, cols]
        if objective == "reconstruction":
            return 0.5 * ((y - mu) ** 2).sum(-1)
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
