"""Cholesky factorisation with jitter escalation that reports what it added."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import torch

from ..errors import MotionManifoldError
from .settings import DEFAULT_JITTER, JitterSettings

log = logging.getLogger(__name__)


class CholeskyError(MotionManifoldError):
    """The kernel matrix is not positive definite even with the largest jitter allowed."""


@dataclass(frozen=True)
class Factor:
    L: torch.Tensor  # lower Cholesky factor of K + jitter * I
    jitter: float  # what was added to the diagonal (0.0 when none was needed)


def robust_cholesky(
    K: torch.Tensor, settings: JitterSettings = DEFAULT_JITTER, what: str = "kernel"
) -> Factor:
    """Cholesky of a symmetric matrix, adding growing jitter to the diagonal until it factorises.

    Any jitter added is logged (warning) and returned, so callers can record it. Non-finite input
    and failure after ``settings.max_tries`` raise :class:`CholeskyError`, never NaN.
    """
    if not bool(torch.isfinite(K).all()):
        raise CholeskyError(f"{what} matrix holds NaN or infinite values (diverged parameters?)")
    L, info = torch.linalg.cholesky_ex(K)
    if int(info) == 0:
        return Factor(L, 0.0)
    scale = float(K.diagonal().abs().mean()) or 1.0
    jitter = settings.initial * scale
    eye = torch.eye(K.shape[0], dtype=K.dtype, device=K.device)
    for _ in range(settings.max_tries):
        L, info = torch.linalg.cholesky_ex(K + jitter * eye)
        if int(info) == 0:
            log.warning("%s matrix needed jitter %.3g on the diagonal to factorise", what, jitter)
            return Factor(L, jitter)
        jitter *= settings.factor
    raise CholeskyError(
        f"{what} matrix ({K.shape[0]}x{K.shape[0]}) is not positive definite even with jitter "
        f"{jitter / settings.factor:.3g}; try more noise variance or fewer duplicate frames"
    )
