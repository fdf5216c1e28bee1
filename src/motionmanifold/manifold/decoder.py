"""The GP decoder F_GP: pose mean (paper eq. 3) and variance (eq. 4) at any latent points.

Both the exact and the sparse model predict the mean with one precomputed matrix W and the
variance with one or two triangular factors, never with an explicit inverse:

    mean(x*) = k(x*, Z) W                                        (eq. 3)
    var(x*)  = s^2 - |L1^-1 k(Z, x*)|^2 [+ |L2^-1 L1^-1 k(Z, x*)|^2] (eq. 4)

Exact: Z = X, L1 = chol(K + sigma^2 I), W = K^-1 Y by ``cholesky_solve``. Sparse (Titsias/DTC):
L1 = Lm = chol(K_mm + jitter I), L2 = LB = chol(I + A A^T) with A = Lm^-1 K_mn / sigma, and
W = Lm^-T (I + A A^T)^-1 A Y / sigma, from the factors the bound itself uses
(:func:`.linalg.sparse_factors`, with the jitter the fit's objective used). The explicit
K_mm^-1 - Sigma this replaces is a difference of two ~1/jitter-sized matrices, and with a
numerically singular K_mm it turned the mean into noise (reconstruction RMS 1e6 instead of 0.05).

The variance is computed in float64 from float64 copies of its inputs even in a float32 copy of
the decoder (``.float()`` leaves them alone): s^2 - |L1^-1 k|^2 cancels up to log10(s^2 / var)
digits, which float32 does not have (4% error on the training latents). The forward pass is a
differentiable torch function of x*, so losses can back-propagate through it.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

from .kernels import RBFParams, augmented_points, rbf, rbf_fused
from .linalg import condition_number, robust_cholesky, sparse_factors
from .settings import (
    CONDITION_WARNING,
    DEFAULT_JITTER,
    DTYPE,
    NEGATIVE_VARIANCE_TOLERANCE,
    RANK_TOLERANCE,
    SCREEN_MARGIN,
    SCREEN_POINTS,
    JitterSettings,
)

log = logging.getLogger(__name__)

# the buffers decode_variance reads: they stay float64 when the module is cast (see _apply)
_FLOAT64_BUFFERS = ("var_Z", "var_log_variance", "var_log_lengthscales", "var_log_noise", "L1", "L2")


class GPDecoder(nn.Module):
    """Maps latent points (..., d) to standardized poses (..., D) and their variance (...,)."""

    Z: torch.Tensor
    W: torch.Tensor
    log_variance: torch.Tensor
    log_lengthscales: torch.Tensor
    log_noise: torch.Tensor
    columns: torch.Tensor
    out_mean: torch.Tensor
    var_Z: torch.Tensor
    var_log_variance: torch.Tensor
    var_log_lengthscales: torch.Tensor
    var_log_noise: torch.Tensor
    L1: torch.Tensor
    L2: torch.Tensor

    def __init__(
        self,
        Z: torch.Tensor,
        W: torch.Tensor,
        L1: torch.Tensor,
        L2: torch.Tensor | None,
        params: RBFParams,
        columns: torch.Tensor,
        out_mean: torch.Tensor,
        jitter: float = 0.0,
    ) -> None:
        """``L1``, ``L2``: the lower factors of the variance (``L2`` None for the exact model);
        ``jitter``: what L1's factorisation added to the diagonal."""
        super().__init__()
        self.register_buffer("Z", Z.detach().to(DTYPE))
        self.register_buffer("W", W.detach().to(DTYPE))
        self.register_buffer("log_variance", params.log_variance.detach().to(DTYPE))
        self.register_buffer("log_lengthscales", params.log_lengthscales.detach().to(DTYPE))
        self.register_buffer("log_noise", params.log_noise.detach().to(DTYPE))
        self.register_buffer("columns", columns.detach().to(torch.long))
        self.register_buffer("out_mean", out_mean.detach().to(DTYPE))
        for name in ("Z", "log_variance", "log_lengthscales", "log_noise"):
            self.register_buffer(f"var_{name}", getattr(self, name).clone())
        self.register_buffer("L1", L1.detach().to(DTYPE))
        empty = torch.zeros(0, 0, dtype=DTYPE, device=L1.device)
        self.register_buffer("L2", empty if L2 is None else L2.detach().to(DTYPE))
        self.jitter = jitter
        self._W_full: torch.Tensor | None = None
        self._bias: torch.Tensor | None = None
        self._Z_aug: torch.Tensor | None = None
        self._factors: tuple[torch.Tensor, torch.Tensor] | None = None  # see rank_factors
        self._factored = False  # whether _factors was looked for (it may be None: no saving)
        self._screen: _ScreenTables | None = None  # see _screen_tables
        self._screen_safe: bool | None = None  # see _rounding_within_margin
        # False: may_exceed clears no point, every one gets the exact variance (the same
        # decisions, slower; what benchmarks/bench_driver.py measures the screen against)
        self.screen = True
        self._low: tuple[torch.Tensor, torch.Tensor] | None = None  # _factors over all D columns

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
        fit_jitter: float = 0.0,
    ) -> GPDecoder:
        """Precompute W and the variance factors from the training latents X and poses Y (the
        fitted columns). ``fit_jitter``: the jitter the fit's objective added to K (exact) or K_mm
        (sparse) at its final point; the decoder factorises that same matrix (more jitter only if
        it fails, and then says so)."""
        X = X.detach().to(DTYPE)
        Y = Y.detach().to(DTYPE)
        p = RBFParams(
            params.log_variance.detach(), params.log_lengthscales.detach(), params.log_noise.detach()
        )
        L2: torch.Tensor | None = None
        with torch.no_grad():
            if Z is None:
                K = rbf(X, X, p)
                K.diagonal().add_(p.noise)  # as the objective builds it, for the same bits
                f = robust_cholesky(K, jitter, start=fit_jitter)
                del K
                Zt, W, L1, used = X, torch.cholesky_solve(Y, f.L), f.L, f.jitter
            else:
                Zt = Z.detach().to(DTYPE)
                sf = sparse_factors(X, Zt, p, Y, jitter, start=fit_jitter, quiet=False)
                W = torch.linalg.solve_triangular(sf.Lm.T, sf.beta, upper=True) / p.noise.sqrt()
                Zt, L1, L2, used = Zt, sf.Lm, sf.LB, sf.jitter
                _warn_if_ill_conditioned(Zt, p, used)
        d_out = Y.shape[1] if out_dim is None else out_dim
        cols = torch.arange(Y.shape[1]) if columns is None else torch.as_tensor(columns, dtype=torch.long)
        mean = torch.zeros(d_out, dtype=DTYPE) if out_mean is None else torch.as_tensor(out_mean, dtype=DTYPE)
        return cls(Zt, W, L1, L2, p, cols, mean.to(X.device), used)

    def _apply(self, fn: Callable[..., torch.Tensor], recurse: bool = True) -> GPDecoder:
        # device or dtype changes: rebuild the cached matrices, but factor W first: its rank is
        # told by the float64 digits that a cast to float32 loses (rank_factors)
        factors = self.rank_factors()
        self._W_full = self._bias = self._Z_aug = self._low = self._screen = self._screen_safe = None
        before = {name: self._buffers[name] for name in _FLOAT64_BUFFERS}
        out: GPDecoder = super()._apply(fn, recurse)  # type: ignore[no-untyped-call]
        self._factors = None if factors is None else (fn(factors[0]), fn(factors[1]))
        for name, old in before.items():
            new = self._buffers[name]
            if old is not None and new is not None and new.dtype != old.dtype:
                # follow the device, not the dtype: the variance is float64 (see the module doc)
                self._buffers[name] = old.to(device=new.device)
        return out

    def _load_from_state_dict(self, *args: Any, **kwargs: Any) -> None:
        # the buffers are overwritten in place: every matrix cached from them (and W's rank
        # factors, which a move carried over) belongs to the old values
        super()._load_from_state_dict(*args, **kwargs)
        self._W_full = self._bias = self._Z_aug = self._low = self._factors = self._screen = (
            self._screen_safe
        ) = None
        self._factored = False

    @property
    def params(self) -> RBFParams:
        return RBFParams(self.log_variance, self.log_lengthscales, self.log_noise)

    @property
    def latent_dim(self) -> int:
        return int(self.Z.shape[1])

    @property
    def out_dim(self) -> int:
        return int(self.out_mean.shape[0])

    def mean_terms(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """What :meth:`decode_mean` computes with, for a step that computes it elsewhere
        (dynamics/fused.py): ``(points, weights, bias)``, the pose mean of x being
        ``bias + exp(max(a(x) @ points, log tiny)) @ weights`` (underflow to 0), where a(x) is
        [x / l, -|x / l|^2 / 2, 1] (kernels.rbf_fused); in the decoder's dtype. The weights are
        W itself, not its rank factors: a step for few characters sums only the training points
        near x, which the factors would not make cheaper (0.168 against 0.174 ms a step for one
        character of subject 07, benchmarks/bench_controller.py), and W keeps its numbers."""
        self._mean_caches()
        if self._Z_aug is None:
            with torch.no_grad():
                self._Z_aug = augmented_points(self.Z, self.params).contiguous()
        assert self._W_full is not None and self._bias is not None
        return self._Z_aug, self._W_full, self._bias

    def rank_factors(self) -> tuple[torch.Tensor, torch.Tensor] | None:
        """W (N, D) as left (N, r) @ right (r, D), r its numerical rank, where that saves a
        fifth or more of the mean's multiply-adds (r (N + D') against N D', D' = out_dim, which
        counts the constant columns); else None. The columns of Y, and so of W = K^-1 Y, are
        linearly dependent where pose features are (subject 07: 146 fitted columns of rank 120,
        the 26 smallest singular values 1e-15 of the largest, the next 2e-6): the factors are
        then W to float64 rounding, and the pose mean of a batch, k W, takes 27% fewer
        multiply-adds as (k left) right (decode_mean_factored, benchmarks/bench_controller.py).
        Computed once, in float64 from W's float64 digits (a float32 copy casts the factors).
        decode_mean keeps W (training, the one-character step): its numbers, and so trainings,
        stay."""
        if not self._factored:
            self._factored = True
            W = self.W.detach()
            N, D = W.shape
            # (not on "meta", which has no values; _apply factors W before a move there)
            # (not of a W with NaN or inf, which has no rank and whose poses stay NaN)
            finite = W.device.type != "meta" and bool(torch.isfinite(W).all())
            if W.dtype == torch.float64 and finite and N > 0 and D > 0:
                with torch.no_grad():
                    U, S, Vh = torch.linalg.svd(W, full_matrices=False)
                    r = int((S > S[0] * RANK_TOLERANCE).sum())
                    # against the product decode_mean computes, over all out_dim columns
                    if r * (N + self.out_dim) <= 0.8 * N * self.out_dim:
                        self._factors = ((U[:, :r] * S[:r]).contiguous(), Vh[:r].contiguous())
        return self._factors

    def _mean_caches(self) -> None:
        if self._W_full is None:
            # W spread over all D columns (zeros where a column is constant) and the constants as a
            # bias: one matmul and no scatter in the hot path of training
            W_full = torch.zeros(self.Z.shape[0], self.out_dim, dtype=self.W.dtype, device=self.W.device)
            W_full[:, self.columns] = self.W
            bias = self.out_mean.clone()
            bias[self.columns] = 0.0
            self._W_full, self._bias = W_full, bias
            factors = self.rank_factors()
            self._low = None
            if factors is not None:
                right = torch.zeros(
                    factors[1].shape[0], self.out_dim, dtype=W_full.dtype, device=W_full.device
                )
                right[:, self.columns] = factors[1]
                self._low = (factors[0], right)

    def decode_mean(self, x: torch.Tensor) -> torch.Tensor:
        """Pose mean K_x K^-1 Y (eq. 3), standardized, all D columns (constant ones at their value)."""
        self._mean_caches()
        assert self._bias is not None and self._W_full is not None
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
        if self._differentiable(x):
            k = rbf(x, self.Z, p)
        else:
            k = self._kernel_rows(x.reshape(-1, x.shape[-1])).reshape(*x.shape[:-1], -1)
        return torch.addmm(self._bias, k.reshape(-1, k.shape[-1]), self._W_full).reshape(*k.shape[:-1], -1)

    def _differentiable(self, x: torch.Tensor) -> bool:
        """Whether a decode of x must keep autograd's graph (wrt x or the kernel's parameters)."""
        p = self.params
        return torch.is_grad_enabled() and any(t.requires_grad for t in (x, self.Z, p.log_lengthscales))

    def _kernel_rows(self, flat: torch.Tensor) -> torch.Tensor:
        """k(x, Z) (M, N) of points (M, d) in Z's dtype, without autograd: through the augmented
        points (kernels.rbf_fused), made once, not at every call."""
        if self._Z_aug is None:
            self._Z_aug = augmented_points(self.Z, self.params).contiguous()
        return rbf_fused(flat, self._Z_aug, self.params)

    def decode_mean_factored(self, x: torch.Tensor) -> torch.Tensor:
        """:meth:`decode_mean` of a batch without autograd, through W's rank factors where they
        exist (rank_factors): the same pose to float64 rounding of W (subject 07: 7e-13
        standardized units) for 27% fewer multiply-adds, but not the same bits, so only the
        batched controller step asks for it (dynamics/streaming.py); training, the one-character
        step and every other decode keep W and their numbers. With autograd: decode_mean."""
        self._mean_caches()
        x = x.to(self.Z.dtype)
        if self._low is None or self._differentiable(x):
            return self.decode_mean(x)
        assert self._bias is not None
        k = self._kernel_rows(x.reshape(-1, x.shape[-1]))
        out = torch.addmm(self._bias, k @ self._low[0], self._low[1])
        return out.reshape(*x.shape[:-1], -1)

    @property
    def is_sparse(self) -> bool:
        return self.L2.numel() > 0

    def decode_variance(self, x: torch.Tensor, include_noise: bool = False) -> torch.Tensor:
        """Predictive variance (eq. 4), one value per latent point, computed in float64 and
        returned in the decoder's dtype; low variance means high confidence that the decoded pose
        is plausible."""
        p = RBFParams(self.var_log_variance, self.var_log_lengthscales, self.var_log_noise)
        k = rbf(x.to(DTYPE), self.var_Z, p)
        kt = k.reshape(-1, k.shape[-1]).T
        t1 = torch.linalg.solve_triangular(self.L1, kt, upper=False)
        var: torch.Tensor = p.variance - (t1 * t1).sum(0)
        if self.is_sparse:
            t2 = torch.linalg.solve_triangular(self.L2, t1, upper=False)
            var = var + (t2 * t2).sum(0)
        if var.numel() > 0:
            _check_variance(float(var.detach().min()), float(p.variance))
        # what is left below 0 is rounding (checked above): the variance is >= 0
        var = var.clamp_min(0.0).reshape(k.shape[:-1])
        if include_noise:
            var = var + p.noise
        return var.to(self.W.dtype)

    @property
    def screens(self) -> bool:
        """Whether :meth:`may_exceed` can settle points without the exact variance: an exact
        decoder whose rounding is well inside the screen's margin (see settings.SCREEN_MARGIN),
        with :attr:`screen` on."""
        if not self.screen or self.is_sparse:
            return False
        if self._screen_safe is None:
            self._screen_safe = self._rounding_within_margin()
        return self._screen_safe

    def _rounding_within_margin(self) -> bool:
        """Whether both variances' rounding is far inside the screen's margin: each is about eps
        * cond(A) * s^2 with cond(A) <= 1 + N s^2 / sigma^2 (Gershgorin: A's smallest eigenvalue
        is at least the noise), summed over up to N terms (hence max(1e3, N)); and the variance
        handed out in the decoder's dtype (W's: float32 rounds it to 6e-8 of itself, within a
        quarter of the margin; half precision to 5e-4, beyond it)."""
        n = self.var_Z.shape[0]
        s2, noise = float(self.var_log_variance.exp()), float(self.var_log_noise.exp())
        rounding = max(1e3, n) * torch.finfo(DTYPE).eps * (1.0 + n * s2 / noise)
        # the handed-out variance is within half an ulp of itself (<= s^2): a quarter of the margin
        return rounding <= SCREEN_MARGIN and torch.finfo(self.W.dtype).eps / 2 <= SCREEN_MARGIN / 4

    def _screen_tables(self) -> _ScreenTables:
        """What :meth:`variance_bound` and :meth:`may_exceed` read, made once (see _ScreenTables)."""
        if self._screen is None:
            p = RBFParams(self.var_log_variance, self.var_log_lengthscales, self.var_log_noise)
            Z = self.var_Z
            m = min(SCREEN_POINTS, Z.shape[0])
            s2 = float(p.variance)
            with torch.no_grad():
                # neighbours by kernel value, 1,024 rows at a time (no N x N matrix at once)
                near = torch.cat(
                    [rbf(Z[i : i + 1024], Z, p).topk(m, dim=1).indices for i in range(0, len(Z), 1024)]
                )
                Zs = Z[near]  # (N, m, d)
                A = rbf(Zs, Zs, p)
                # A's diagonal as L1 factorised it (signal + noise + whatever jitter the fit added)
                A.diagonal(dim1=-2, dim2=-1).copy_((self.L1 * self.L1).sum(dim=1)[near])
                L, info = torch.linalg.cholesky_ex(A)
                # kernels.augmented_points' rows: Z / l (d of them), 1, log s^2 - |Z / l|^2 / 2
                aug = augmented_points(Z, p).detach()
            self._screen = _ScreenTables(
                margin=SCREEN_MARGIN * s2,
                variance=s2,
                lengthscales=p.lengthscales.detach(),
                scaled_t=aug[: Z.shape[1]].contiguous(),
                offset=aug[Z.shape[1] + 1].contiguous(),
                near=near,
                factors=L,
                factored=info == 0,
                all_factored=bool((info == 0).all()),
            )
        return self._screen

    def variance_bound(self, x: torch.Tensor) -> torch.Tensor:
        """(M,) float64: an upper bound on the exact decoder's :meth:`decode_variance` at each of
        the latent points ``x`` (M, d): the GP posterior variance given only the SCREEN_POINTS
        training latents around the one nearest it (largest kernel value), s^2 - k_S^T A_SS^-1
        k_S with A = K + sigma^2 I (+ jitter) the matrix L1 factorises, whose quadratic form over
        a subset never exceeds the whole one's (conditioning on fewer frames never makes the GP
        surer). The neighbourhoods' factors are made once, so a point costs a d-long product per
        training latent and an m x m triangular solve, not the N x N one. inf where a
        neighbourhood's factorisation failed. Without autograd."""
        if self.is_sparse:
            raise ValueError("variance_bound is of the exact decoder (a sparse one has no subset bound)")
        t = self._screen_tables()
        with torch.no_grad():
            a = x.reshape(-1, x.shape[-1]).to(DTYPE) / t.lengthscales
            # log k(x, Z) less its part that is the same for every training latent, -|x / l|^2 / 2:
            # enough to find the nearest (as kernels.rbf_fused expands it)
            part = torch.addmm(t.offset, a, t.scaled_t)  # (M, N)
            j = part.argmax(dim=1)
            k_S = (part.gather(1, t.near[j]) - 0.5 * (a * a).sum(-1, keepdim=True)).exp_()
            u = torch.linalg.solve_triangular(t.factors[j], k_S.unsqueeze(-1), upper=False)
            bound = t.variance - u.square().sum((-2, -1))
            return bound if t.all_factored else torch.where(t.factored[j], bound, torch.inf)

    def may_exceed(self, x: torch.Tensor, limit: float) -> torch.Tensor:
        """(M,) bool: whether :meth:`decode_variance` at the points ``x`` (M, d) may be above
        ``limit``. False only where :meth:`variance_bound` is below the limit by the screen's
        margin, so a point it clears has its variance within the limit, decided as the exact
        variance decides it; every point is True for a decoder that does not :attr:`screens`."""
        flat = x.reshape(-1, x.shape[-1])
        if not self.screens or flat.shape[0] == 0:
            return torch.ones(flat.shape[0], dtype=torch.bool, device=x.device)
        return ~(self.variance_bound(flat) <= limit - self._screen_tables().margin)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.decode_mean(x), self.decode_variance(x)


@dataclass(frozen=True)
class _ScreenTables:
    """The variance screen's tables (GPDecoder.may_exceed), made once per decoder: the margin and
    s^2, the lengthscales, the training latents over them transposed (d, N) and log s^2 -
    |z / l|^2 / 2 (N,), each training latent's SCREEN_POINTS nearest ones (N, m) (itself among
    them), the lower Cholesky factor of A over each such neighbourhood (N, m, m), whether each
    factorised (N,) and all."""

    margin: float
    variance: float
    lengthscales: torch.Tensor
    scaled_t: torch.Tensor
    offset: torch.Tensor
    near: torch.Tensor
    factors: torch.Tensor
    factored: torch.Tensor
    all_factored: bool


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


_warned: set[str] = set()


def _warn_once(key: str, message: str, *args: object) -> None:
    if key not in _warned:
        _warned.add(key)
        log.warning(message, *args)


def _check_variance(lowest: float, variance: float) -> None:
    """The computed variance is s^2 - q (+ r) with q <= s^2 exactly; below 0 by more than
    rounding means a broken factorisation, not a confident prediction: say so, once."""
    if lowest < -NEGATIVE_VARIANCE_TOLERANCE * variance:
        _warn_once(
            "negative variance",
            "decoder variance came out at %.3g (signal variance %.3g): beyond rounding, the kernel "
            "factorisation is inaccurate; variances are clamped at 0",
            lowest,
            variance,
        )


def _warn_if_ill_conditioned(Z: torch.Tensor, p: RBFParams, jitter: float) -> None:
    """Warn when K_mm is nearly singular, with its condition number and the closest pair of
    inducing points (in lengthscale units); once per decoder build (a fit builds one)."""
    Kmm = rbf(Z, Z, p)
    cond = condition_number(Kmm)
    if cond > CONDITION_WARNING:
        s = Z / p.lengthscales
        dist = torch.cdist(s, s) + torch.diag(
            torch.full((Z.shape[0],), float("inf"), dtype=Z.dtype, device=Z.device)
        )
        log.warning(
            "inducing kernel matrix has condition number %.3g (> %.0e): the closest inducing points "
            "are %.3g lengthscales apart; the decoder relies on jitter %.3g",
            cond,
            CONDITION_WARNING,
            float(dist.min()),
            jitter,
        )
