"""What confining a state costs (control/confidence.py), by the number of the bisection's halvings
decided per variance call, side by side in one run.

    python benchmarks/bench_confine.py RUN [--recipe tracking] [--states 1 10] [--levels 1 2 3 4 6]

States beyond the confidence limit (0.45 of the prior variance, the tracking recipe's default),
made by moving training latents 1 latent unit at random (those whose variance is beyond it kept),
are confined by ``confine`` with the decoder's screen (as the driver calls it): for each number
of states at once and each ``levels`` (1: one halving per variance call, the bisection as first
written), ms per call, in alternating blocks, and whether the states are those of ``levels=1``
to the bit. A driver's step pays this once for the characters it confines at that step.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from motionmanifold.control.confidence import TRACKING_CONFINE, confine
from motionmanifold.control.context import SynthesisContext
from motionmanifold.dynamics.run import load_trained


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", type=Path)
    ap.add_argument("--recipe", default="tracking", choices=["tracking", "paper"])
    ap.add_argument("--states", type=int, nargs="+", default=[1, 10])
    ap.add_argument("--levels", type=int, nargs="+", default=[1, 2, 3, 4, 6])
    ap.add_argument("--blocks", type=int, default=5)
    ap.add_argument("--calls", type=int, default=20, help="calls a block")
    args = ap.parse_args()
    ctx = SynthesisContext.for_trained(load_trained(args.run, "full", recipe=args.recipe))
    dec = ctx.latent.decoder
    screen = dec.may_exceed if getattr(dec, "screens", False) else None
    limit = TRACKING_CONFINE * ctx.prior_variance
    X = ctx.X.double()
    rng = np.random.default_rng(0)
    with torch.inference_mode():
        cand = X[rng.integers(0, len(X), 4000)] + torch.as_tensor(rng.normal(size=(4000, X.shape[1])))
        beyond = cand[dec.decode_variance(cand) > limit]
    print(
        f"run {args.run} ({args.recipe}); torch {torch.__version__}, {torch.get_num_threads()} threads; "
        f"N = {len(X)} training latents; screen: {screen is not None}; {len(beyond)} states beyond the limit"
    )
    for S in args.states:
        took = dict.fromkeys(args.levels, 0.0)
        result: dict[int, torch.Tensor] = {}
        if len(beyond) < S:
            raise SystemExit(f"bench_confine: only {len(beyond)} states beyond the limit, fewer than {S}")
        batches = [beyond[(i * S) % (len(beyond) - S + 1) :][:S] for i in range(args.calls)]
        with torch.inference_mode():
            for block in range(args.blocks + 1):  # the first block warms up, uncounted
                for k in args.levels:
                    t0 = time.perf_counter()
                    outs = [
                        confine(dec.decode_variance, x, X, limit, ctx.kernel_scale, screen=screen, levels=k)[
                            0
                        ]
                        for x in batches
                    ]
                    if block:
                        took[k] += (time.perf_counter() - t0) / (args.calls * args.blocks)
                    result[k] = torch.cat(outs)
        base = args.levels[0]
        print(f"\n{S} state(s) beyond the limit a call ({args.calls} calls a block, {args.blocks} blocks):")
        for k in args.levels:
            same = torch.equal(result[k], result[base])
            print(
                f"  levels {k:2d}: {took[k] * 1e3:8.3f} ms a call ({took[base] / took[k]:.2f}x faster "
                f"than levels {base}); states as levels {base}'s: {same}"
            )


if __name__ == "__main__":
    main()
