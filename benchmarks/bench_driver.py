"""What a driver's step costs (control/driver.py: the controller's step and everything the
product adds to it: the variance bound, the gates, the warps and governors), and what each of
its costlier parts adds, side by side in one run.

    python benchmarks/bench_driver.py RUN [--recipe tracking] [--batch 1 1000] [--blocks 5]

For each batch size, default control from the straight training trials (phase 0.3, the
characters spread over them), in alternating blocks (the machine's drift hits every row alike;
the first block warms up, uncounted), ms per step:
- the default driver;
- "exact variance": the confinement's variance screen off (GPDecoder.screen = False), so every
  state's variance is the decoder's exact one, the N x N triangular solve (the same decisions);
- "joint gate in torch": the joint gate's torch path instead of its numba kernel (what a GPU
  runs; here on the CPU);
- "gates off": pose_gate = joint_gate = 0;
- "confine off": confine = 0 (no variance at all).
Each row's states and poses after the run are checked against the default's where they must be
the same (the screen's and the joint gate's kernel: the same decisions).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch

import motionmanifold.control.gate as gate_module
from motionmanifold.control.context import SynthesisContext
from motionmanifold.control.driver import Driver
from motionmanifold.control.schedule import Start
from motionmanifold.control.styles import STRAIGHT, of_kind
from motionmanifold.dynamics.run import load_trained
from motionmanifold.features.body import HAVE_NUMBA

# name -> (driver options, variance screen on, joint gate's kernel on, same states as the default)
ROWS: dict[str, tuple[dict[str, float], bool, bool, bool]] = {
    "default": ({}, True, True, True),
    "exact variance": ({}, False, True, True),
    "joint gate in torch": ({}, True, False, True),
    "gates off": ({"pose_gate": 0.0, "joint_gate": 0.0}, True, True, False),
    "confine off": ({"confine": 0.0}, True, True, False),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", type=Path)
    ap.add_argument("--recipe", default="tracking", choices=["tracking", "paper"])
    ap.add_argument("--variant", default="full")
    ap.add_argument("--batch", type=int, nargs="+", default=[1, 1000])
    ap.add_argument("--blocks", type=int, default=5)
    args = ap.parse_args()
    ctx = SynthesisContext.for_trained(load_trained(args.run, args.variant, recipe=args.recipe))
    decoder = ctx.latent.decoder
    screens = bool(getattr(decoder, "screens", False))
    print(
        f"run {args.run} ({args.variant}, {args.recipe}); torch {torch.__version__}, "
        f"{torch.get_num_threads()} threads; variance screen available: {screens}; numba: {HAVE_NUMBA}"
    )
    straight = of_kind(ctx.styles, STRAIGHT) or list(range(len(ctx.track_names)))
    for B in args.batch:
        steps = max(2, round(400 / B**0.5))  # about 400 steps a block for one character, 13 for 1,000
        tracks = [straight[b % len(straight)] for b in range(B)]
        history = torch.stack([ctx.history(Start(ctx.track_names[t], 0.3)) for t in tracks])
        drivers = {
            name: Driver(ctx, history, start_tracks=tracks, **opts) for name, (opts, *_) in ROWS.items()
        }
        took = dict.fromkeys(ROWS, 0.0)
        last = {}
        try:
            for block in range(args.blocks + 1):
                for name, (_, screen, kernel, _) in ROWS.items():
                    if hasattr(decoder, "screen"):
                        decoder.screen = screen
                    gate_module.HAVE_NUMBA = kernel and HAVE_NUMBA
                    t0 = time.perf_counter()
                    for _ in range(steps):
                        last[name] = drivers[name].step()
                    if block:
                        took[name] += (time.perf_counter() - t0) / (steps * args.blocks)
        finally:
            gate_module.HAVE_NUMBA = HAVE_NUMBA
            if hasattr(decoder, "screen"):
                decoder.screen = True
        base = last["default"]
        print(f"\n{B} characters ({steps} steps a block, {args.blocks} blocks):")
        for name, (_, _, _, same) in ROWS.items():
            t = took[name]
            check = ""
            if same and name != "default":
                f = last[name]
                kept = torch.equal(f.latent, base.latent) and torch.allclose(
                    f.pose, base.pose, rtol=0, atol=1e-9
                )
                check = f"; states and shown poses as the default's: {kept}"
            print(
                f"  {name:<20} {t * 1e3:9.3f} ms a step ({t / took['default']:.2f}x the default; "
                f"{1 / t:,.0f} steps/s, {B / t:,.0f} character-frames/s){check}"
            )


if __name__ == "__main__":
    main()
