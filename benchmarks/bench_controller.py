"""Streaming controller speed: frames per second for one character, and how many characters a
batched controller steps at 60 Hz, with a profile of where a step's time goes.

    python benchmarks/bench_controller.py RUN [--variant full] [--steps 2000] [--batches 1 100 1000 2000]

RUN holds a fitted manifold and a trained DYN (`motionmanifold train RUN`). Every step is a full
Algorithm-1 step under default control: DYN (Theta of the new state, Psi over the n control states,
Phi, Omega) and the GP decoder's pose mean of the new state.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch
from torch.profiler import ProfilerActivity, profile

from motionmanifold.control.controller import Controller
from motionmanifold.control.schedule import Start
from motionmanifold.control.synthesis import SynthesisContext
from motionmanifold.dynamics.run import load_trained


def per_step(controller: Controller, steps: int) -> float:
    for _ in range(5):
        controller.step()
    t0 = time.perf_counter()
    for _ in range(steps):
        controller.step()
    return (time.perf_counter() - t0) / steps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("run", type=Path)
    ap.add_argument("--variant", default="full")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 10, 100, 500, 1000, 2000])
    args = ap.parse_args()
    trained = load_trained(args.run, args.variant)
    ctx = SynthesisContext(trained.model, trained.latent)
    names = ctx.latent.frames.names
    print(f"torch threads {torch.get_num_threads()}, n = {ctx.n}, N = {ctx.latent.X.shape[0]} frames")
    print(f"{'characters':>10} {'ms/step':>9} {'frames/s':>11} {'x real time (60 Hz)':>20}")
    best = 0
    for b in args.batches:
        starts = [Start(trial=names[k % len(names)], phase=(k * 0.137) % 1.0) for k in range(b)]
        c = Controller(trained.model, trained.latent.decoder, torch.stack([ctx.history(s) for s in starts]))
        sec = per_step(c, max(20, args.steps // b))
        rate = b / sec
        if sec <= 1 / 60:
            best = max(best, b)
        print(f"{b:>10} {sec * 1e3:>9.3f} {rate:>11.0f} {rate / 60:>20.1f}")
    print(f"largest batch stepped at 60 Hz: {best} characters (of those tried)")
    for b in (1, max(args.batches)):
        starts = [Start(trial=names[k % len(names)], phase=0.3) for k in range(b)]
        c = Controller(trained.model, trained.latent.decoder, torch.stack([ctx.history(s) for s in starts]))
        per_step(c, 5)
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            for _ in range(20):
                c.step()
        print(f"profile, {b} character(s), 20 steps, top operators by self CPU time:")
        print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=10))


if __name__ == "__main__":
    main()
