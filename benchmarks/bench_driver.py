"""What a driver's step costs (control/driver.py: the controller's step and everything the
product adds to it: the variance bound, the gates, the warps and governors), and what each of
its costlier parts adds, side by side in one run.

    python benchmarks/bench_driver.py RUN [--recipe tracking] [--batch 1 1000] [--blocks 5] [--speed V]

For each batch size, default control from the straight training trials (phase 0.3, the
characters spread over them), or with ``--speed`` every character under a held speed command of
V m/s, in alternating blocks (the machine's drift hits every row alike; the first block warms
up, uncounted), ms per step:
- the default driver;
- "exact variance": the confinement's variance screen off (GPDecoder.screen = False), so every
  state's variance is the decoder's exact one, the N x N triangular solve (the same decisions);
- "joint gate in torch": the joint gate's torch path instead of its numba kernel (what a GPU
  runs; here on the CPU);
- "gates off": pose_gate = joint_gate = 0;
- "confine off": confine = 0 (no variance at all);
- with ``--speed``, "speed window decoded": the speed blend's nearest-trial window decoded and
  embedded anew every step (Controller.project, as before the lookup of
  SynthesisContext.decoded_projections; the same to float32 rounding, so not checked).
Each row's states and poses after the run are checked against the default's where they must be
the same (the screen's and the joint gate's kernel: the same decisions).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, field
from pathlib import Path

import torch

import motionmanifold.control.gate as gate_module
from motionmanifold.control.context import SynthesisContext
from motionmanifold.control.driver import Driver, SpeedCommand
from motionmanifold.control.schedule import Start
from motionmanifold.control.speed import SpeedTarget
from motionmanifold.control.styles import STRAIGHT, of_kind
from motionmanifold.dynamics.run import load_trained
from motionmanifold.features.body import HAVE_NUMBA


@dataclass(frozen=True)
class Row:
    options: dict[str, float] = field(default_factory=dict)  # the driver's
    screen: bool = True  # the variance screen on
    kernel: bool = True  # the joint gate's kernel on
    same: bool = True  # the same states as the default's
    lookup: bool = True  # the speed window's projections looked up
    speed_only: bool = False  # a row only under --speed


ROWS: dict[str, Row] = {
    "default": Row(),
    "exact variance": Row(screen=False),
    "joint gate in torch": Row(kernel=False),
    "gates off": Row({"pose_gate": 0.0, "joint_gate": 0.0}, same=False),
    "confine off": Row({"confine": 0.0}, same=False),
    "speed window decoded": Row(lookup=False, same=False, speed_only=True),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", type=Path)
    ap.add_argument("--recipe", default="tracking", choices=["tracking", "paper"])
    ap.add_argument("--variant", default="full")
    ap.add_argument("--batch", type=int, nargs="+", default=[1, 1000])
    ap.add_argument("--blocks", type=int, default=5)
    ap.add_argument("--speed", type=float, default=None, help="a held speed command (m/s) for all")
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
        rows = {k: r for k, r in ROWS.items() if args.speed is not None or not r.speed_only}
        drivers = {name: Driver(ctx, history, start_tracks=tracks, **r.options) for name, r in rows.items()}
        if args.speed is not None:
            for d in drivers.values():
                for b in range(B):
                    d.command(b, SpeedCommand(SpeedTarget.hold(args.speed), "speed"))
        took = dict.fromkeys(rows, 0.0)
        last = {}
        try:
            for block in range(args.blocks + 1):
                for name, r in rows.items():
                    if hasattr(decoder, "screen"):
                        decoder.screen = r.screen
                    gate_module.HAVE_NUMBA = r.kernel and HAVE_NUMBA
                    if not r.lookup:  # the window decoded anew, as before the lookup
                        project = drivers[name].controller.project
                        ctx.decoded_projections = lambda rows, p=project: p(ctx.track_X[rows])  # type: ignore[method-assign]
                    t0 = time.perf_counter()
                    for _ in range(steps):
                        last[name] = drivers[name].step()
                    if block:
                        took[name] += (time.perf_counter() - t0) / (steps * args.blocks)
                    if not r.lookup:
                        del ctx.decoded_projections
        finally:
            gate_module.HAVE_NUMBA = HAVE_NUMBA
            if hasattr(decoder, "screen"):
                decoder.screen = True
            ctx.__dict__.pop("decoded_projections", None)
        base = last["default"]
        command = "default control" if args.speed is None else f"a held speed of {args.speed} m/s"
        print(f"\n{B} characters, {command} ({steps} steps a block, {args.blocks} blocks):")
        for name, r in rows.items():
            t = took[name]
            check = ""
            if r.same and name != "default":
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
