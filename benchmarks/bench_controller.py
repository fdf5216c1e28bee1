"""Streaming controller speed: frames per second for one character, and how many characters a
batched controller steps at 60 Hz, with a profile of where a step's time goes.

    python benchmarks/bench_controller.py RUN [--variant full] [--steps 2000] [--batches 1 100 1000 2000]

RUN holds a fitted manifold and a trained DYN (`motionmanifold train RUN`). Every step is a full
Algorithm-1 step under default control: DYN (Theta of the new state, Psi over the n control states,
Phi, Omega) and the GP decoder's pose mean of the new state. Last, one ``--long``-frame synthesis
from every trial: walking frames (before freezing or leaving the manifold), frames off the
manifold, and the forward speed of the first and last 10 s against the trial's own.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch
from torch.profiler import ProfilerActivity, profile

from motionmanifold.control import controller as controller_module
from motionmanifold.control.controller import CACHED_PSI_BATCH as DEFAULT_THRESHOLD
from motionmanifold.control.controller import Controller
from motionmanifold.control.schedule import Start
from motionmanifold.control.synthesis import SynthesisConfig, SynthesisContext, synthesize, to_motion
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
    ap.add_argument(
        "--long", type=int, default=10_000, help="frames of the long default-control run (0: skip)"
    )
    args = ap.parse_args()
    trained = load_trained(args.run, args.variant)
    ctx = SynthesisContext(trained.model, trained.latent)
    names = ctx.latent.frames.names
    print(f"torch threads {torch.get_num_threads()}, n = {ctx.n}, N = {ctx.latent.X.shape[0]} frames")
    for precision in ("float64", "float32"):
        print(f"decoder {precision}:")
        print(f"{'characters':>10} {'ms/step':>9} {'frames/s':>11} {'x real time (60 Hz)':>20}")
        best = 0
        for b in args.batches:
            starts = [Start(trial=names[k % len(names)], phase=(k * 0.137) % 1.0) for k in range(b)]
            hist = torch.stack([ctx.history(s) for s in starts])
            c = Controller(trained.model, trained.latent.decoder, hist, precision=precision)
            sec = per_step(c, max(20, args.steps // b))
            rate = b / sec
            if sec <= 1 / 60:
                best = max(best, b)
            print(f"{b:>10} {sec * 1e3:>9.3f} {rate:>11.0f} {rate / 60:>20.1f}")
        print(f"largest batch stepped at 60 Hz: {best} characters (of those tried)")
    # Psi on cached input projections (the controller's choice from CACHED_PSI_BATCH on) vs nn.GRU
    for b in (1, 10, 100, 1000):
        hist = torch.stack([ctx.history(Start(trial=names[k % len(names)], phase=0.3)) for k in range(b)])
        times = []
        for threshold in (1, 10**9):
            controller_module.CACHED_PSI_BATCH = threshold
            times.append(
                per_step(Controller(trained.model, trained.latent.decoder, hist), max(20, args.steps // b))
            )
        controller_module.CACHED_PSI_BATCH = DEFAULT_THRESHOLD
        print(
            f"{b:>5} characters: Psi cached {times[0] * 1e3:.3f} ms/step, nn.GRU {times[1] * 1e3:.3f} ms/step"
        )
    for b in (1, max(args.batches)):
        starts = [Start(trial=names[k % len(names)], phase=0.3) for k in range(b)]
        c = Controller(trained.model, trained.latent.decoder, torch.stack([ctx.history(s) for s in starts]))
        per_step(c, 5)
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            for _ in range(20):
                c.step()
        print(f"profile, {b} character(s), 20 steps, top operators by self CPU time:")
        print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=10))

    if args.long:
        long_run(ctx, args.long)


def long_run(ctx: SynthesisContext, frames: int) -> None:
    """One long synthesis per trial under default control: does it stay finite, on the manifold and
    walking, and at what speed (against the trial's own)?"""
    f = ctx.latent.frames
    starts = [Start(trial=n, phase=0.3) for n in f.names]
    t0 = time.perf_counter()
    s = synthesize(ctx, starts, [[] for _ in starts], SynthesisConfig(frames=frames))
    print(f"{frames} frames from each of {len(starts)} trials in {time.perf_counter() - t0:.1f} s")
    print(
        f"{'trial':<7} {'speed':>6} {'first 10 s':>10} {'last 10 s':>10} "
        f"{'walking':>8} {'off':>5} {'finite':>6}"
    )
    for b, name in enumerate(f.names):
        m = to_motion(ctx, s, b)
        first = m.slice(0, min(600, m.n_frames)).mean_forward_speed()
        last = m.slice(max(0, m.n_frames - 600), m.n_frames).mean_forward_speed()
        ok = bool(np.all(np.isfinite(s.latents[b])) and np.all(np.isfinite(s.poses[b])))
        print(
            f"{name:<7} {f.speeds[b]:>6.2f} {first:>10.2f} {last:>10.2f} {s.stable_frames[b]:>8d} "
            f"{int(s.off_manifold[b].sum()):>5d} {ok!s:>6}"
        )


if __name__ == "__main__":
    main()
