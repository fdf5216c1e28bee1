"""The pose gate (SynthesisConfig.pose_gate, control/gate.py) side by side with the gate off.

    python benchmarks/bench_gate.py RUN [--recipe tracking] [--variant full] [--gates 0 1]
        [--joint-gates J ...] [--frames 900] [--switch 300] [--trials 4] [--speeds 1.0 1.8]
        [--cost-only]

RUN holds a fitted manifold and a trained DYN (any subject). The same syntheses under each gate
factor (default 0 = off and 1 = the tracking recipe's default), and with ``--joint-gates`` rows
of the default pose gate and the joint gate at these factors (SynthesisConfig.joint_gate: no joint
moves further a frame than J times the training frames' largest move), printed per case and row:
- the share of character-frames whose shown pose the gate held back;
- the largest frame-to-frame joint move relative to the root (m) after the switch, of any
  character and the median of the characters' largest, against the real trials' largest and
  median (evaluation.metrics.pose_changes);
- foot skating and jerk (m/s^3) after the switch, the characters' mean;
- whether the latent states and the root's motion are those of the gate off (they must be:
  the gate only bounds the body's pose);
- the gates' own cost per step for 1,000 characters (half of them held back) and for one, the
  joint gate's numba kernel (what a CPU runs) beside its torch path (what a GPU runs, timed
  here on the CPU), in one run (``--cost-only``: only these; a driver's whole step with and
  without them: bench_driver.py).
Cases: default control from --trials trials spread over the data's speeds (own gait), held
target control between every ordered pair of them (switch at --switch), and speed steps between
--speeds from the slowest and the fastest of them. On data with turning trials (subject 16) also
the README's sequence (walk, turn 90 left, jog, stop), whose parts bench_turning.py prints.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from functools import partial
from pathlib import Path

import numpy as np
import torch

from motionmanifold.control.context import SynthesisContext
from motionmanifold.control.driver import ROOT_MOTION
from motionmanifold.control.gate import JointGate, PoseGate
from motionmanifold.control.schedule import Start, parse_control
from motionmanifold.control.styles import STRAIGHT, TURN, of_kind
from motionmanifold.control.synthesis import Synthesis, SynthesisConfig, synthesize
from motionmanifold.dynamics.run import load_trained
from motionmanifold.evaluation.metrics import foot_skating, mean_jerk, pose_changes
from motionmanifold.evaluation.turning import real_pose_changes, sequence_parts, within_range


def cases(ctx: SynthesisContext, k: int, switch: int, speeds: list[float]) -> dict[str, tuple]:
    """name -> (starts, schedules)."""
    straight = of_kind(ctx.styles, STRAIGHT) or list(range(len(ctx.track_names)))
    by_speed = sorted(straight, key=lambda t: ctx.track_speeds[t])
    pick = [by_speed[round(i * (len(by_speed) - 1) / max(1, k - 1))] for i in range(k)]
    names = [ctx.track_names[t] for t in dict.fromkeys(pick)]
    out: dict[str, tuple] = {
        "own gait": ([Start(n, 0.3) for n in names], [[] for _ in names]),
    }
    pairs = [(p, q) for p in names for q in names if p != q]
    out["held targets"] = (
        [Start(p, 0.3) for p, _ in pairs],
        [[parse_control(f"{switch}:{q}")] for _, q in pairs],
    )
    lo, hi = (within_range(ctx, v) for v in speeds)
    steps = [(names[0], lo, hi), (names[-1], hi, lo)]
    out["speed steps"] = (
        [Start(n, 0.3) for n, _, _ in steps],
        [[parse_control(f"1:speed={a:g}"), parse_control(f"{switch}:speed={b:g}")] for _, a, b in steps],
    )
    return out


def measure(ctx: SynthesisContext, syn: Synthesis, switch: int) -> dict[str, float]:
    f = ctx.latent.frames
    moves, skating, jerk = [], [], []
    for b in range(len(syn)):
        motion = f.decode(syn.poses[b]).slice(switch - 1, syn.poses.shape[1])
        moves.append(float(pose_changes(motion).max()))
        skating.append(foot_skating(motion))
        jerk.append(mean_jerk(motion))
    gated = 0.0 if syn.gated is None else float(syn.gated[:, switch:].mean())
    return {
        "gated": gated,
        "move_max": max(moves),
        "move_median": float(np.median(moves)),
        "skating": float(np.mean(skating)),
        "jerk": float(np.mean(jerk)),
    }


def best(fn, repeats: int) -> float:
    """The fastest of ``repeats`` calls of ``fn`` (s)."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def costs(ctx: SynthesisContext) -> None:
    """The gates' cost per step for 1,000 characters (half of them far beyond every limit) and
    for one (held back): the pose gate, and the joint gate by its numba kernel (what a CPU runs)
    against its torch path (what a GPU runs), side by side in this run."""
    rng = np.random.default_rng(0)
    D = ctx.latent.frames.Y.shape[1]
    shown = torch.as_tensor(rng.normal(size=(1000, D)))
    new = shown + torch.as_tensor(rng.normal(size=(1000, D))) * 0.05
    new[::2] += 2.0  # half of them far beyond every limit
    gate = PoseGate(ctx.gate_groups, ctx.gate_limits)
    joint = JointGate(ctx.body, ctx.joint_limit, ctx.body_columns)
    shown_joints = ctx.body.positions(shown)
    joint.apply_kernel(shown[:1], shown_joints[:1], new[:1])  # numba compiles (or loads) it here
    print("\nthe gates' cost a step, best of 20 (1,000 characters: half held back; 1: held back):")
    for B in (1000, 1):
        s, j, n = shown[:B], shown_joints[:B], new[:B]
        held = int(joint.apply_kernel(s, j, n)[1].sum())
        pose = best(partial(gate.apply, s, n), 20)
        kernel = best(partial(joint.apply_kernel, s, j, n), 20)
        torch_path = best(partial(joint.apply_torch, s, j, n), 20)
        fk_kernel = best(partial(ctx.body.positions_kernel, n), 20)
        fk_torch = best(partial(ctx.body.positions_torch, n), 20)
        print(
            f"  {B:>5} characters ({held} held back): pose gate {pose * 1e3:.3f} ms; "
            f"joint gate {kernel * 1e3:.3f} ms "
            f"(kernel) against {torch_path * 1e3:.3f} ms (torch, its kinematics in torch too: "
            f"{fk_torch * 1e3:.3f} against {fk_kernel * 1e3:.3f} ms the kernel's), "
            f"{torch_path / kernel:.1f}x"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", type=Path)
    ap.add_argument("--recipe", default="tracking", choices=["tracking", "paper"])
    ap.add_argument("--variant", default="full")
    ap.add_argument("--gates", type=float, nargs="+", default=[0.0, 1.0])
    ap.add_argument("--joint-gates", type=float, nargs="*", default=[])
    ap.add_argument("--frames", type=int, default=900)
    ap.add_argument("--switch", type=int, default=300)
    ap.add_argument("--trials", type=int, default=4)
    ap.add_argument("--speeds", type=float, nargs=2, default=[1.0, 1.8])
    ap.add_argument("--cost-only", action="store_true", help="only the gates' cost a step")
    args = ap.parse_args()
    if args.frames <= args.switch + 1:
        raise SystemExit(f"--frames must exceed --switch + 1, got {args.frames} and {args.switch}")
    torch.set_num_threads(1)
    ctx = SynthesisContext.for_trained(load_trained(args.run, args.variant, recipe=args.recipe))
    real = real_pose_changes(ctx)
    print(
        f"run {args.run} ({args.variant}, {args.recipe}); real trials' largest joint move "
        f"{real.max():.3f} m, median {np.median(real):.3f} m; the joint gate's limit at 1: "
        f"{ctx.joint_limit:.3f} m (the heading removed)"
    )
    if args.cost_only:
        costs(ctx)
        return
    rows = [(g, 0.0) for g in args.gates] + [(1.0, j) for j in args.joint_gates]
    label = {r: f"gate {r[0]:g}" + (f", joint gate {r[1]:g}" if r[1] else "") for r in rows}
    root = list(ROOT_MOTION)
    for name, (starts, schedules) in cases(ctx, args.trials, args.switch, args.speeds).items():
        print(
            f"\n{name} ({len(starts)} characters, {args.frames} frames, measured from frame {args.switch}):"
        )
        base: Synthesis | None = None
        for g, j in rows:
            t0 = time.perf_counter()
            cfg = SynthesisConfig(frames=args.frames, pose_gate=g, joint_gate=j)
            syn = synthesize(ctx, starts, schedules, cfg)
            took = time.perf_counter() - t0
            m = measure(ctx, syn, args.switch)
            same = ""
            if base is None:
                base = syn
            else:
                kept = np.array_equal(syn.latents, base.latents) and np.array_equal(
                    syn.poses[..., root], base.poses[..., root]
                )
                same = f"  states and root as {label[rows[0]]}: {kept}"
            print(
                f"  {label[(g, j)]}: held back {m['gated']:.1%} of frames; largest joint move "
                f"{m['move_max']:.3f} m (median of characters {m['move_median']:.3f}); skating "
                f"{m['skating']:.2f}; jerk {m['jerk']:,.0f}; {took:.0f} s{same}"
            )
    if of_kind(ctx.styles, TURN):
        print("\nthe README's sequence: part, skating, jerk, largest joint move m (frame), frames held back")
        for g, j in rows:
            parts, _ = sequence_parts(ctx, replace(SynthesisConfig(), pose_gate=g, joint_gate=j))
            print(
                f"  {label[(g, j)]}: "
                + "; ".join(
                    f"{p.name} {p.skating:.2f} {p.jerk:,.0f} {p.pose_change:.3f} ({p.at}) {p.gated:.0%}"
                    for p in parts
                )
            )
    costs(ctx)


if __name__ == "__main__":
    main()
