"""The GP decoder F_GP: pose mean (paper eq. 3) and variance (eq. 4) at any latent points.

Both the exact and the sparse model predict with the same two precomputed matrices:

    mean(x*) = k(x*, Z) W                      (eq. 3; exact: Z = X, W = K^-1 Y)
    var(x*)  = k(x*, x*) - k(x*, Z) B k(Z, x*)  (eq. 4; exact: B = K^-1)

For the sparse (Titsias/DTC) model, Sigma = (K_mm + sigma^-2 K_mn K_nm)^-1, W = sigma^-2 Sigma K_mn Y
and B = K_mm^-1 - Sigma. W, B and the factorisation are computed once, after fitting; the forward
pass is a differentiable torch function of x*, so losses can back-propagate through it.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

from .kernels import RBFParams, rbf
from .linalg import robust_cholesky
from .settings import DEFAULT_JITTER, DTYPE, JitterSettings


class GPDecoder(nn.Module):
    """Maps latent points (..., d) to standardized poses (..., D) and their variance (...,)."""

    Z: torch.Tensor
    W: torch.Tensor
    B: torch.Tensor
    log_variance: torch.Tensor
    log_lengthscales: torch.Tensor
    log_noise: torch.Tensor
    columns: torch.Tensor
    out_mean: torch.Tensor

    def __init__(
        self,
        Z: torch.Tensor,
        W: torch.Tensor,
        B: torch.Tensor,
        params: RBFParams,
        columns: torch.Tensor,
        out_mean: torch.Tensor,
    ) -> None:
        super().__init__()
        self.register_buffer("Z", Z.detach().to(DTYPE))
        self.register_buffer("W", W.detach().to(DTYPE))
        self.register_buffer("B", B.detach().to(DTYPE))
        self.register_buffer("log_variance", params.log_variance.detach().to(DTYPE))
        self.register_buffer("log_lengthscales", params.log_lengthscales.detach().to(DTYPE))
        self.register_buffer("log_noise", params.log_noise.detach().to(DTYPE))
        self.register_buffer("columns", columns.detach().to(torch.long))
        self.register_buffer("out_mean", out_mean.detach().to(DTYPE))
        self._W_full: torch.Tensor | None = None
        self._bias: torch.Tensor | None = None

    @classmethod
    def from_training(
        cls,
        X: torch.Tensor,
        Y: torch.Tensor,
        params: RBFParams,
        Z: torch.Tensor | None = None,
        jitter: JitterSettings = DEFAULT_JITTER,
        columns: NDArray[np.int64] | None = None,
        out_dim: int | None = None,
        out_mean: NDArray[np.float64] | None = None,
    ) -> GPDecoder:
        """Precompute W and B from the training latents X and poses Y (the fitted columns)."""
        X = X.detach()
        Y = Y.detach()
        p = RBFParams(
            params.log_variance.detach(), params.log_lengthscales.detach(), params.log_noise.detach()
        )
        eye = torch.eye
        if Z is None:
            K = rbf(X, X, p) + p.noise * eye(X.shape[0], dtype=X.dtype, device=X.device)
            L = robust_cholesky(K, jitter).L
            Kinv = torch.cholesky_inverse(L)
            Zt, W, B = X, Kinv @ Y, Kinv
        else:
            Zt = Z.detach()
            m = Zt.shape[0]
            Kmm = rbf(Zt, Zt, p)
            Lm = robust_cholesky(Kmm, jitter, what="inducing kernel").L
            Kmn = rbf(Zt, X, p)
            A = torch.linalg.solve_triangular(Lm, Kmn, upper=False) / p.noise.sqrt()
            LB = robust_cholesky(eye(m, dtype=X.dtype, device=X.device) + A @ A.T, jitter).L
            # Sigma = Lm^-T B^-1 Lm^-1
            Lm_inv = torch.linalg.solve_triangular(Lm, eye(m, dtype=X.dtype, device=X.device), upper=False)
            R = torch.linalg.solve_triangular(LB, Lm_inv, upper=False)
            Sigma = R.T @ R
            W = Sigma @ (Kmn @ Y) / p.noise
            B = Lm_inv.T @ Lm_inv - Sigma
        d_out = Y.shape[1] if out_dim is None else out_dim
        cols = torch.arange(Y.shape[1]) if columns is None else torch.as_tensor(columns, dtype=torch.long)
        mean = torch.zeros(d_out, dtype=DTYPE) if out_mean is None else torch.as_tensor(out_mean, dtype=DTYPE)
        return cls(Zt, W, B, p, cols, mean.to(X.device))

    def _apply(self, fn: Callable[..., torch.Tensor], recurse: bool = True) -> GPDecoder:
        self._W_full = self._bias = None  # device or dtype changes: rebuild the cached matrices
        return super()._apply(fn, recurse)  # type: ignore[no-untyped-call, no-any-return]

    @property
    def params(self) -> RBFParams:
        return RBFParams(self.log_variance, self.log_lengthscales, self.log_noise)

    @property
    def latent_dim(self) -> int:
        return int(self.Z.shape[1])

    @property
    def out_dim(self) -> int:
        return int(self.out_mean.shape[0])

    def decode_mean(self, x: torch.Tensor) -> torch.Tensor:
        """Pose mean K_x K^-1 Y (eq. 3), standardized, all D columns (constant ones at their value)."""
        if self._W_full is None:
            # W spread over all D columns (zeros where a column is constant) and the constants as a
            # bias: one matmul and no scatter in the hot path of training
            W_full = torch.zeros(self.Z.shape[0], self.out_dim, dtype=self.W.dtype, device=self.W.device)
            W_full[:, self.columns] = self.W
            bias = self.out_mean.clone()
            bias[self.columns] = 0.0
            self._W_full, self._bias = W_full, bias
        assert self._bias is not None
        x = x.to(self.Z.dtype)
        p = self.params
        if (
            torch.is_grad_enabled()
            and x.requires_grad
            and not any(t.requires_grad for t in (self.Z, p.log_variance, p.log_lengthscales))
        ):
            # gradient wrt x only (the fitted GP is fixed): one fused backward (see _KernelMean)
            flat = x.reshape(-1, x.shape[-1])
            out = _KernelMean.apply(flat, self.Z, p.lengthscales, p.variance, self._W_full, self._bias)  # type: ignore[no-untyped-call]
            return out.reshape(*x.shape[:-1], -1)  # type: ignore[no-any-return]
        k = rbf(x, self.Z, p)
        return torch.addmm(self._bias, k.reshape(-1, k.shape[-1]), self._W_full).reshape(*k.shape[:-1], -1)

    def decode_variance(self, x: torch.Tensor, include_noise: bool = False) -> torch.Tensor:
        """Predictive variance k(x, x) - K_x^T K^-1 K_x (eq. 4), one value per latent point; low
        variance means high confidence that the decoded pose is plausible."""
        k = rbf(x.to(self.Z.dtype), self.Z, self.params)
        var = (self.log_variance.exp() - ((k @ self.B) * k).sum(-1)).clamp_min(0.0)
        return var + self.log_noise.exp() if include_noise else var

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.decode_mean(x), self.decode_variance(x)


class _KernelMean(torch.autograd.Function):
    """mean(x) = bias + k(x, Z) W for x (M, d), differentiable in x only.

    d mean / d x_i = sum_j k_ij (z_j - x_i) / l^2 W_j, so the backward is G = (dL/dmean W^T) * k and
    dL/dx = (G Z - rowsum(G) x) / l^2: two matmuls over the (M, N) kernel instead of autograd's
    chain of elementwise passes through the squared distances.
    """

    @staticmethod
    def forward(
        ctx: torch.autograd.function.FunctionCtx,
        x: torch.Tensor,
        Z: torch.Tensor,
        lengthscales: torch.Tensor,
        variance: torch.Tensor,
        W: torch.Tensor,
        bias: torch.Tensor,
    ) -> torch.Tensor:
        with torch.no_grad():
            k = rbf(x, Z, RBFParams(variance.log(), lengthscales.log(), variance.new_zeros(())))
        ctx.save_for_backward(x, Z, lengthscales, W, k)
        return torch.addmm(bias, k, W)

    @staticmethod
    def backward(
        ctx: torch.autograd.function.FunctionCtx, grad: torch.Tensor
    ) -> tuple[torch.Tensor | None, ...]:
        x, Z, lengthscales, W, k = ctx.saved_tensors  # type: ignore[attr-defined]
        G = (grad @ W.T).mul_(k)
        inv = lengthscales.pow(-2)
        gx = (G @ Z - G.sum(dim=1, keepdim=True) * x) * inv
        return gx, None, None, None, None, None
