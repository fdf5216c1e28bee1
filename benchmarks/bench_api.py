"""What the public API costs on top of the controller underneath it.

    python benchmarks/bench_api.py RUN [--recipe tracking] [--batch 1 100] [--steps 2000] [--joints]

For each batch size and command (default control; a held speed), times ``Crowd.step()`` (the API:
the driver's step, then the root integrated into the world and the frame handed out as arrays)
against ``Driver.step()`` alone (what the API wraps), in alternating blocks of one run, and prints
both per step and the API's overhead in percent (the median ratio of the paired blocks; the aim:
<= 5%), and the API's own work timed alone (the frame made from a driver step's output).
``--joints`` also reads every frame's joint positions (forward kinematics, computed only when read).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

import motionmanifold as mm
from motionmanifold.control.driver import Driver, SpeedCommand
from motionmanifold.control.schedule import parse_start
from motionmanifold.control.speed import SpeedTarget


def per_step(step: object, steps: int) -> float:
    t0 = time.perf_counter()
    for _ in range(steps):
        step()  # type: ignore[operator]
    return (time.perf_counter() - t0) / steps


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", type=Path)
    p.add_argument("--recipe", default="tracking")
    p.add_argument("--batch", type=int, nargs="+", default=[1, 100])
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--blocks", type=int, default=20)
    p.add_argument("--joints", action="store_true")
    args = p.parse_args()
    run = mm.load(args.run, recipe=args.recipe)
    ctx = run.ctx
    print(f"{args.run} ({args.recipe}); torch {torch.__version__}, {torch.get_num_threads()} threads")
    speed = round(sum(run.speed_range) / 2, 2)
    for B in args.batch:
        starts = [f"{run.trials[b % len(run.trials)]}@0.3" for b in range(B)]
        for mode in ("default", "speed"):
            crowd = run.controller(starts=starts)
            parsed = [parse_start(s) for s in starts]
            history = torch.stack([ctx.history(s) for s in parsed])
            # as the API makes it: the start trials known (what the own-gait warp keeps)
            tracks = [None if s.trial is None else ctx.track_index(s.trial) for s in parsed]
            driver = Driver(ctx, history, start_tracks=tracks)
            if mode == "speed":
                crowd.set_speed(speed)
                for b in range(B):
                    driver.command(b, SpeedCommand(SpeedTarget.hold(speed), "speed"))

            def api_step(crowd: mm.Crowd = crowd) -> None:
                frame = crowd.step()
                if args.joints:
                    _ = frame.joints

            per_step(api_step, 50)  # warm up both
            per_step(driver.step, 50)
            n = max(1, args.steps // args.blocks)
            api, raw = [], []
            for _ in range(args.blocks):  # alternate, so that the machine's drift hits both alike
                api.append(per_step(api_step, n))
                raw.append(per_step(driver.step, n))
            # the paired blocks' median ratio: one slow block (the machine busy) moves it least
            ratio = float(np.median(np.array(api) / np.array(raw)))
            # the API's own work alone (what it adds to the driver's step), on the driver's last output
            out = driver.step()
            own = per_step(lambda: crowd._frame(out.latent, out.pose), n)  # noqa: B023
            extra = " (+ joints)" if args.joints else ""
            print(
                f"B={B:4d} {mode:<8} driver {np.mean(raw) * 1e3:7.3f} ms/step  API{extra} "
                f"{np.mean(api) * 1e3:7.3f} ms/step  overhead {100 * (ratio - 1):+5.1f}% (median of "
                f"{args.blocks} paired blocks)  its own work {own * 1e3:.3f} ms "
                f"({100 * own / np.mean(raw):.1f}%)"
            )


if __name__ == "__main__":
    main()
