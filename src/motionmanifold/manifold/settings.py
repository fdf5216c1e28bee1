"""Numerical settings of the GP code, in one place."""

from __future__ import annotations

from dataclasses import dataclass

import torch

DTYPE = torch.float64


@dataclass(frozen=True)
class JitterSettings:
    """Cholesky jitter escalation: try no jitter, then ``initial * mean(diag)``, growing by
    ``factor`` up to ``max_tries`` times, before giving up with a clear error."""

    initial: float = 1e-8
    factor: float = 10.0
    max_tries: int = 6


DEFAULT_JITTER = JitterSettings()
