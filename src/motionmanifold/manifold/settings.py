"""Numerical settings of the GP code, in one place."""

from __future__ import annotations

from dataclasses import dataclass

import torch

DTYPE = torch.float64

# Condition number of the inducing kernel K_mm above which a fit warns (once, with the number): past
# it a float64 solve keeps fewer than 6 of its 16 digits, and the model leans on the jitter.
CONDITION_WARNING = 1e10

# Inducing points closer than this (in lengthscale units) are duplicates: their kernel rows agree to
# 1 - d^2/2 > 1 - 5e-9, below the smallest jitter, so one of them adds nothing but ill-conditioning.
# A fit drops them before it builds the decoder.
DUPLICATE_INDUCING_DISTANCE = 1e-4

# A decoder variance below -this * s^2 is more than rounding (s^2 - |L^-1 k|^2 loses about
# N * 1e-16 * s^2): it is reported (once) before it is clamped at 0.
NEGATIVE_VARIANCE_TOLERANCE = 1e-9

# The variance screen (GPDecoder.may_exceed): an upper bound on the exact decoder's variance at a
# point from its SCREEN_POINTS nearest training latents (the GP posterior given fewer observations
# is never more confident), which settles "is the variance above a limit?" without the N x N
# triangular solve wherever the bound is below the limit by SCREEN_MARGIN * s^2 or more. The
# margin covers the rounding of both computations: each is s^2 - |L^-1 k|^2 with an error of
# about eps * cond(K + sigma^2 I) * s^2, and cond <= 1 + N s^2 / sigma^2 (Gershgorin); the screen
# is off (every point gets the exact variance) for a decoder where eps * that bound * max(1e3, N)
# exceeds the margin, or whose dtype rounds the variance it hands out coarser than a quarter of it.
# Subject 07's: cond <= 5.5e5, eps * cond * N = 2.6e-7.
SCREEN_POINTS = 32
SCREEN_MARGIN = 1e-6

# Floor on the latent spread V of the temporal prior S / V: below it the latents have collapsed to
# a point and the ratio (and its gradient S / V^2) would overflow.
MIN_LATENT_SPREAD = 1e-12


# Frames above which `fit` fits a sparse GPLVM with AUTO_INDUCING points unless told otherwise
# (--inducing M, or 0 for the exact model): the exact model costs O(N^3) per iteration, the sparse
# one O(N M^2). Subject 16's 6,790 frames: exact 21.6 min with a lengthscale collapsed to 0.0145;
# sparse M = 512 in 46 s, lengthscales 1.08 / 0.22 / 0.94, held-out frames reconstructed as well as
# with M = 1,024 (2.85 against 2.90 cm). Subject 07's 2,179 frames (the paper's model) stay exact.
AUTO_SPARSE_FRAMES = 4000
AUTO_INDUCING = 512


# A latent dimension has collapsed when its lengthscale is below this fraction of the latents'
# spread (standard deviation) along it: the GP then varies across it far faster than the paths
# move, the latents fold into thin bands and the variance is near the prior around them. `fit`
# reports it. Measured (lengthscale / spread, smallest dimension): subject 07's fits 0.18-0.20;
# subject 16's sparse fit 0.21; subject 16's exact fit, the collapse, 0.011 (lengthscale 0.0145).
COLLAPSE_RATIO = 0.05

# singular values of the decoder's W = K^-1 Y below this fraction of its largest are taken for
# rounding (the solves leave a zero direction at 1e-16-1e-14 of the largest; subject 07's
# smallest true one is 2e-6 of it, subject 16's 4e-9): GPDecoder.rank_factors drops them
RANK_TOLERANCE = 1e-12


@dataclass(frozen=True)
class JitterSettings:
    """Cholesky jitter escalation: try no jitter, then ``initial * mean(diag)``, growing by
    ``factor`` up to ``max_tries`` times, before giving up with a clear error.

    A factorisation counts only if every pivot L_ii^2 is at least ``min_pivot * mean(diag)``: a
    numerically singular matrix can factorise with pivots at rounding level (1e-16 relative),
    whether it does depends on the BLAS kernel's rounding, and solves with such a factor are noise.
    The floor is far above rounding and below ``initial``, so a jittered factor always passes it.
    """

    initial: float = 1e-8
    factor: float = 10.0
    max_tries: int = 6
    min_pivot: float = 1e-10


DEFAULT_JITTER = JitterSettings()
