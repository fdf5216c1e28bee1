"""Cholesky factorisation with jitter escalation that reports what it added, and the factors of
the sparse (Titsias/DTC) model that its bound and its decoder share."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import torch

from ..errors import MotionManifoldError
from .kernels import RBFParams, rbf
from .settings import DEFAULT_JITTER, JitterSettings

log = logging.getLogger(__name__)


class CholeskyError(MotionManifoldError):
    """The kernel matrix is not positive definite even with the largest jitter allowed."""


@dataclass(frozen=True)
class Factor:
    L: torch.Tensor  # lower Cholesky factor of K + jitter * I
    jitter: float  # what was added to the diagonal (0.0 when none was needed)


def _accept(L: torch.Tensor, info: torch.Tensor, floor: float) -> bool:
    # a tiny positive pivot is as bad as a failed one (see JitterSettings.min_pivot)
    return int(info) == 0 and float(L.diagonal().min()) ** 2 >= floor


def robust_cholesky(
    K: torch.Tensor,
    settings: JitterSettings = DEFAULT_JITTER,
    what: str = "kernel",
    start: float = 0.0,
    quiet: bool = False,
) -> Factor:
    """Cholesky of a symmetric matrix, adding growing jitter to the diagonal until it factorises
    with no pivot below ``settings.min_pivot`` (relative to the mean diagonal).

    ``start``: the jitter to try first (a decoder passes the one its fit's objective used, so
    both factorise the same matrix). Any jitter added is returned and, unless ``quiet`` (the
    objective, called hundreds of times per fit, reports it once through the fit), logged.
    Non-finite input and failure after ``settings.max_tries`` raise :class:`CholeskyError`, never NaN.
    """
    if not bool(torch.isfinite(K).all()):
        raise CholeskyError(f"{what} matrix holds NaN or infinite values (diverged parameters?)")
    scale = float(K.diagonal().abs().mean()) or 1.0
    floor = settings.min_pivot * scale
    eye = torch.eye(K.shape[0], dtype=K.dtype, device=K.device)
    jitter = start
    if jitter > 0.0:
        L, info = torch.linalg.cholesky_ex(K + jitter * eye)
    else:
        L, info = torch.linalg.cholesky_ex(K)
    if _accept(L, info, floor):
        return Factor(L, jitter)
    jitter = max(settings.initial * scale, start * settings.factor)
    for _ in range(settings.max_tries):
        L, info = torch.linalg.cholesky_ex(K + jitter * eye)
        if _accept(L, info, floor):
            if not quiet:
                log.warning("%s matrix needed jitter %.3g on the diagonal to factorise", what, jitter)
            return Factor(L, jitter)
        jitter *= settings.factor
    raise CholeskyError(
        f"{what} matrix ({K.shape[0]}x{K.shape[0]}) is not positive definite even with jitter "
        f"{jitter / settings.factor:.3g}; try more noise variance or fewer duplicate frames"
    )


def condition_number(K: torch.Tensor) -> float:
    """2-norm condition number of a symmetric positive semi-definite matrix (inf if singular)."""
    ev = torch.linalg.eigvalsh(K.detach())
    lo, hi = float(ev[0]), float(ev[-1])
    return hi / lo if lo > 0.0 else float("inf")


@dataclass(frozen=True)
class SparseFactors:
    """What the Titsias bound and the sparse decoder both need, for latents X (N, d), inducing
    inputs Z (M, d) and centred outputs Y (N, D); differentiable where the inputs are.

    Lm = chol(K_mm + jitter I), A = Lm^-1 K_mn / sigma, LB = chol(I + A A^T),
    beta = (I + A A^T)^-1 A Y (the ridge solution), so that the DTC mean weights are
    Lm^-T beta / sigma and the data term y^T (Q_nn + sigma^2 I)^-1 y is
    (|Y - A^T beta|^2 + |beta|^2) / sigma^2: a sum of squares, where the textbook
    |Y|^2 / sigma^2 - |c|^2 is a difference of two ~1e10-sized terms on a large data set.
    """

    Lm: torch.Tensor
    A: torch.Tensor
    LB: torch.Tensor
    beta: torch.Tensor
    jitter: float


def sparse_factors(
    X: torch.Tensor,
    Z: torch.Tensor,
    params: RBFParams,
    Y: torch.Tensor,
    settings: JitterSettings = DEFAULT_JITTER,
    start: float = 0.0,
    quiet: bool = True,
) -> SparseFactors:
    m = Z.shape[0]
    eye = torch.eye(m, dtype=Z.dtype, device=Z.device)
    Kmm = rbf(Z, Z, params)
    f = robust_cholesky(Kmm.detach(), settings, what="inducing kernel", start=start, quiet=quiet)
    if Kmm.requires_grad:  # the same matrix again, for autograd (rbf gives the same values either way)
        Lm = torch.linalg.cholesky(Kmm + f.jitter * eye if f.jitter > 0.0 else Kmm)
    else:
        Lm = f.L
    A = torch.linalg.solve_triangular(Lm, rbf(Z, X, params), upper=False) / params.noise.sqrt()
    LB = torch.linalg.cholesky(torch.addmm(eye, A, A.T))  # eigenvalues >= 1: never needs jitter
    beta = torch.cholesky_solve(A @ Y, LB)
    return SparseFactors(Lm, A, LB, beta, f.jitter)
