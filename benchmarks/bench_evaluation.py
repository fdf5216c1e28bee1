"""Time and results of the evaluation (both experiments of the paper's Section 3, at the paper's
sizes) for each trained variant in RUN.

    python benchmarks/bench_evaluation.py RUN [--variants full no-attention no-gplvm] [--samples 400]

RUN holds a fitted manifold and trained variants (`motionmanifold train RUN --variant V`).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from motionmanifold.evaluation.experiments import StabilizationConfig, TransitionConfig, TrialLabeller
from motionmanifold.evaluation.reproduce import evaluate_variant
from motionmanifold.manifold.io import load_manifold


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("run", type=Path)
    ap.add_argument("--variants", nargs="+", default=["full", "no-attention", "no-gplvm"])
    ap.add_argument("--samples", type=int, default=400)
    args = ap.parse_args()
    frames = load_manifold(args.run / "manifold.npz").frames
    t0 = time.perf_counter()
    labeller = TrialLabeller(frames.Y, frames.bounds)
    print(f"MMD bandwidth {labeller.sigma:.3f} ({time.perf_counter() - t0:.1f} s)")
    keys = ["diagonal_mass", "near_diagonal_mass", "transition_kept", "frames_to_half_r_q", "final_r_q",
            "area_r_q", "foot_skating", "jerk", "npss", "gp_variance", "speed_error", "val_loss"]  # fmt: skip
    print(f"{'variant':<13} {'seconds':>7} " + " ".join(f"{k:>18}" for k in keys))
    for v in args.variants:
        t0 = time.perf_counter()
        _, r = evaluate_variant(
            args.run, v, labeller, StabilizationConfig(), TransitionConfig(samples=args.samples)
        )
        sec = time.perf_counter() - t0
        s = r.scalars()
        print(f"{v:<13} {sec:>7.1f} " + " ".join(f"{s[k]:>18.3f}" for k in keys))


if __name__ == "__main__":
    main()
