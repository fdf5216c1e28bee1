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
    the benchmark)."""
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
    for _ in range(bisections):
        mid = (lo + hi) / 2
        at = torch.lerp(anchor, out, mid[:, None])
        ok = _decided(variance, screen, at, limit, lambda v: v <= limit, True)
        lo, hi = torch.where(ok, mid, lo), torch.where(ok, hi, mid)
    confined = x.clone()
    confined[bad] = torch.lerp(anchor, out, lo[:, None]).to(x.dtype)
    return confined, bad
