"""A confidence bound on the latent path, beyond the paper.

The GP decoder's variance (eq. 4) says how confident the decoded pose is: low near the training
latents, rising to the prior's far from them, where the GP mean decays to the data's mean pose.
The paper reads it as the measure of a plausible pose; the controller does not enforce it, and
DYN's predictions (under a blend of two trials' control windows, or on a smooth manifold whose
paths lie further apart) can step into the gaps between the trials' paths. ``confine`` moves a
state whose variance is above a limit back along the straight line towards the nearest training
latent (nearest in the kernel's lengthscales), to the point where the variance meets the limit,
found by bisection: the least move along that line that brings it back, not a jump onto the path
(pulling every state onto the paths freezes the gait; a state inside the limit is not touched).
"""

from __future__ import annotations

from collections.abc import Callable

import torch

BISECTIONS = 12  # the segment is halved this often: the state lands within 1/4096 of it from the limit
# the bisection's halvings decided per variance call: the 2^LEVELS - 1 points the next LEVELS
# halvings can visit, in one call. The exact variance's triangular solve reads the whole N x N
# Cholesky factor each call, so more points a call cost less than as many calls, though not
# nothing (subject 07: 1.7 ms for one point, 2.8 for 3, 5.5 for 7, 7.5 for 15): confining one
# state took 23.5 ms at 1 level, 18.2 at 2, 16.6 at 3, 19.9 at 4; ten at once 76 / 58 / 52 / 56 ms
# (benchmarks/bench_confine.py, one run). With many states at once the solve is no longer bound by
# reading the factor, and more points cost in proportion: 100 states took 318 ms at 1 level and
# 405 at 3, 500 states 830 and 1,899; 40 states 210 / 163 / 179 at 1 / 2 / 3. So each call takes
# at most POINTS_PER_CALL points, with fewer levels where the states are many (1 beyond 53)
LEVELS = 3
POINTS_PER_CALL = 160

# the limit (a fraction of the prior variance) where none is asked for: on under the tracking
# recipe, off under the paper's, whose Algorithm 1 stays as published. Below the off-manifold
# fraction (0.5), so no frame leaves the manifold; a tighter limit costs the gait (subject 07's
# --acceleration 1e5 manifold, one trial's window: stride and cadence within 10% at 38 held speeds
# 38/38 at 0.45, 34/38 at 0.4, 35/38 at 0.3; benchmarks/bench_speed.py --also confine=F). "The
# recipe" is the synthesis context's (SynthesisContext.recipe)
TRACKING_CONFINE = 0.45


def confine_for(confine: float | None, recipe: str) -> float:
    """The limit a synthesis runs under: ``confine`` as given, or for None the recipe's default."""
    if confine is not None:
        return confine
    return TRACKING_CONFINE if recipe == "tracking" else 0.0


def _decided(
    variance: Callable[[torch.Tensor], torch.Tensor],
    screen: Callable[[torch.Tensor, float], torch.Tensor] | None,
    x: torch.Tensor,
    limit: float,
    test: Callable[[torch.Tensor], torch.Tensor],
    cleared: bool,
) -> torch.Tensor:
    """(M,) bool: ``test`` of the variance at the points ``x`` (M, d) float64, the exact variance
    taken only at those the screen (if any) does not clear; a cleared point (its variance surely
    within ``limit``) is ``cleared``. The callers' tests are those of confine before the screen
    (``var > limit`` for the states, ``var <= limit`` in the bisection; they differ on NaN)."""
    if screen is None:
        return test(variance(x).to(torch.float64))
    maybe = torch.nonzero(screen(x, limit)).flatten()
    out = torch.full((len(x),), cleared, dtype=torch.bool, device=x.device)
    if maybe.numel():
        out[maybe] = test(variance(x[maybe]).to(torch.float64))
    return out


def confine(
    variance: Callable[[torch.Tensor], torch.Tensor],
    x: torch.Tensor,
    anchors: torch.Tensor,
    limit: float,
    scale: torch.Tensor | None = None,
    bisections: int = BISECTIONS,
    screen: Callable[[torch.Tensor, float], torch.Tensor] | None = None,
    levels: int = LEVELS,
) -> tuple[torch.Tensor, torch.Tensor]:
    """States ``x`` (B, d) -> (the states confined, the indices (k,) of those moved).

    ``variance``: latent points (M, d) float64 -> GP variance (M,); ``anchors`` (N, d): the training
    latents; ``limit``: the largest variance kept; ``scale`` (d,): the kernel's lengthscales, the
    metric of "nearest" (None: Euclidean). A moved state lies on the segment from its anchor to
    where it was, at the last bisection point whose variance is within the limit (the anchor itself
    if none is: the training latents' variance is the noise's, far below any useful limit).
    ``screen``: (points (M, d), limit) -> (M,) bool, False only for points whose variance is
    surely within the limit (GPDecoder.may_exceed): the exact variance is then taken only at the
    others, with the same decisions (a state on the manifold costs a small bound, not the
    decoder's N x N triangular solve), up to the exact variance's own rounding on fewer rows at
    once (a triangular solve's bits may depend on its number of right-hand sides: a state within
    an ulp of the limit could in principle be decided the other way; none was in the tests or
    the benchmark).

    ``levels``: the most halvings decided per variance call (fewer where the states are so many
    that a call would take more than POINTS_PER_CALL points). The call takes every point the
    next ``levels`` halvings could visit (2^levels - 1 per state, dyadic fractions of the segment,
    computed as the bisection computes them), and the halvings then follow their path through
    those decisions: the same points decided, so the same states as one halving per call
    (``levels=1``), up to the exact variance's rounding on more rows at once (the same in every
    test and benchmark run so far)."""
    if levels < 1:
        raise ValueError(f"confine: levels must be >= 1, got {levels}")
    xd = x.to(torch.float64)
    bad = torch.nonzero(_decided(variance, screen, xd, limit, lambda v: v > limit, False)).flatten()
    if bad.numel() == 0:
        return x, bad
    out = xd[bad]
    A = anchors.to(device=xd.device, dtype=torch.float64)
    s = torch.ones(xd.shape[-1], dtype=torch.float64, device=xd.device) if scale is None else scale.to(A)
    nearest = torch.cdist(out / s, A / s).argmin(dim=1)
    anchor = A[nearest]
    lo = torch.zeros(len(bad), dtype=torch.float64, device=xd.device)  # within the limit (the anchor)
    hi = torch.ones_like(lo)  # beyond it (the state)
    rows = torch.arange(len(bad), device=xd.device)
    per_round = max([j for j in range(1, levels + 1) if (2**j - 1) * len(bad) <= POINTS_PER_CALL] or [1])
    done = 0
    while done < bisections:
        k = min(per_round, bisections - done)
        # the grid j / 2^k of [lo, hi], j = 1 .. 2^k - 1: dyadic fractions of at most 12 bits, exact
        # in float64, so each point is the bisection's own midpoint to the bit
        frac = torch.arange(1, 2**k, dtype=torch.float64, device=xd.device) / 2**k
        grid = lo[:, None] + (hi - lo)[:, None] * frac  # (S, 2^k - 1)
        at = torch.lerp(anchor[:, None, :], out[:, None, :], grid[..., None])
        ok = _decided(variance, screen, at.reshape(-1, at.shape[-1]), limit, lambda v: v <= limit, True)
        ok = ok.reshape(grid.shape)
        a = torch.zeros(len(bad), dtype=torch.long, device=xd.device)  # the interval in grid steps
        b = torch.full_like(a, 2**k)
        for _ in range(k):  # the bisection's k halvings, each reading its midpoint's decision
            m = (a + b) // 2
            inside = ok[rows, m - 1]
            a, b = torch.where(inside, m, a), torch.where(inside, b, m)
        width = hi - lo
        lo, hi = lo + width * a / 2**k, lo + width * b / 2**k
        done += k
    confined = x.clone()
    confined[bad] = torch.lerp(anchor, out, lo[:, None]).to(x.dtype)
    return confined, bad
