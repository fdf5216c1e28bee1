"""Heading control on CMU subject 16: do commanded turns turn like the data, do the trials' styles
hold, and do walk <-> run speed changes work?

    python benchmarks/bench_turning.py RUN [--recipe tracking] [--variant full] [--seconds 60]
        [--speeds 1.0 1.6 2.2] [--lead 0.3] [--engage 10] [--sharp 60] [--pull P] [--veer-pull P] [--ahead 1]
        [--enter S]
        [--figures DIR]
        [--skip-held] [--decoded-yaw] [--gp-pose] [--pose-fade S] [--inertia S] [--no-gap]
        [--top-pull P] [--top-stride F] [--cadence G] [--reset-beyond F]
        [--blend nearest|states|projections] [--align trail|nearest|phase] [--track-align trail|nearest]
        [--confine F] [--pose-gate F] [--joint-gate F]

RUN holds a fitted manifold of subject 16 (or any data with turning trials) and a trained DYN.
Printed (aims of the issue "Beyond straight walking" in brackets):
- the real 90-degree turns: per trial its speed, heading change, duration (10% -> 90% of the
  change), foot skating over the turn (+-0.25 s), stride and cadence over the turn +-1 s;
- commanded turns of +-90 degrees at each speed (default 1.0, 1.6, 2.2 m/s) after 2 s of straight
  walking: the heading change reached (aim: within 10 degrees of the command), the duration (aim:
  within the range of the real turns of that speed class) and skating (aim: no worse than the real
  turns' of that class), frames off the manifold, stride and cadence (over the turn +-1 s; shown
  against the real turns' range of that class, not an aim of the issue);
- held styles: default control (hold) from each trial (not the stops) for --seconds: the mean speed
  against the trial's (aim: within 10%) and, for straight trials, the heading drift (aim: 10 degrees);
- gait changes 1.0 -> 3.0 -> 1.0 m/s: seconds until the trailing 1-s speed is within 10% of the
  command (aim: 2 s), frames off the manifold (aim: 0) and skating of the 2 s after the change
  against the real straight runs' (aim: no spike beyond theirs);
- the README's sequence (walk, turn 90 degrees left, jog at 2.2 m/s, stop; 15 s): per part its
  foot skating, jerk and largest frame-to-frame joint move relative to the root, against the real
  trials' largest move.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from motionmanifold.control.confidence import confine_for
from motionmanifold.control.context import SynthesisContext
from motionmanifold.control.gate import gate_for, joint_gate_for
from motionmanifold.control.heading import HeadingConfig
from motionmanifold.control.speed import BLENDS, SpeedConfig
from motionmanifold.control.styles import STRAIGHT, of_kind
from motionmanifold.control.synthesis import SynthesisConfig
from motionmanifold.dynamics.run import load_trained
from motionmanifold.evaluation.metrics import foot_skating, largest_pose_change
from motionmanifold.evaluation.turning import (
    TurnSample,
    gait_changes,
    held_styles,
    real_pose_changes,
    real_turns,
    sequence_parts,
    turn_figures,
    turns,
)


def speed_class(real: list[TurnSample], speed: float) -> list[TurnSample]:
    """The real turns whose speed is nearest this one's class: within 0.35 m/s of the nearest."""
    nearest = min(real, key=lambda s: abs(s.speed - speed)).speed
    return [s for s in real if abs(s.speed - nearest) <= 0.35]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--recipe", default="tracking")
    ap.add_argument("--variant", default="full")
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--speeds", type=float, nargs="+", default=[1.0, 1.6, 2.2])
    ap.add_argument("--lead", type=float, default=HeadingConfig.lead)
    ap.add_argument("--engage", type=float, default=HeadingConfig.engage)
    ap.add_argument("--sharp", type=float, default=HeadingConfig.sharp)
    ap.add_argument("--pull", type=float, default=HeadingConfig.pull)
    ap.add_argument("--veer-pull", type=float, default=HeadingConfig.veer_pull)
    ap.add_argument("--ahead", type=int, default=HeadingConfig.ahead)
    ap.add_argument("--enter", type=float, default=HeadingConfig.enter, help="HeadingConfig.enter")
    ap.add_argument("--figures", type=Path, default=None)
    ap.add_argument("--skip-held", action="store_true")
    ap.add_argument("--choose", default=HeadingConfig.choose, choices=["speed", "turn"])
    ap.add_argument("--band", type=float, default=HeadingConfig.band)
    ap.add_argument(
        "--decoded-yaw",
        action="store_true",
        help="HeadingConfig(data_yaw=False): a followed turn turns with the GP mean's yaw (the old default)",
    )
    ap.add_argument(
        "--gp-pose",
        action="store_true",
        help="HeadingConfig(data_pose=False): a followed turn's pose is the GP mean's (the old default)",
    )
    ap.add_argument(
        "--pose-fade", type=float, default=HeadingConfig.pose_fade, help="HeadingConfig.pose_fade"
    )
    ap.add_argument("--inertia", type=float, default=HeadingConfig.inertia, help="HeadingConfig.inertia")
    ap.add_argument(
        "--no-gap",
        action="store_true",
        help="SpeedConfig(gap=False): across a gap between trials, the blend speed's nearer trial "
        "(under nearest; the two trials' blend under the others; the old default)",
    )
    ap.add_argument("--top-pull", type=float, default=SpeedConfig.top_pull)
    ap.add_argument("--top-stride", type=float, default=SpeedConfig.top_stride, help="SpeedConfig.top_stride")
    ap.add_argument("--warp", type=float, default=SpeedConfig.warp, help="SpeedConfig.warp")
    ap.add_argument("--track-warp", type=float, default=SpeedConfig.track_warp, help="SpeedConfig.track_warp")
    ap.add_argument("--cadence", type=float, default=SpeedConfig.cadence, help="SpeedConfig.cadence")
    ap.add_argument("--blend", default=SpeedConfig.blend, choices=list(BLENDS), help="SpeedConfig.blend")
    ap.add_argument(
        "--align", default=SpeedConfig.align, choices=["trail", "nearest", "phase"], help="SpeedConfig.align"
    )
    ap.add_argument(
        "--track-align",
        default=SpeedConfig.track_align,
        choices=["trail", "nearest"],
        help="SpeedConfig.track_align (a followed trial's window)",
    )
    ap.add_argument(
        "--reset-beyond", type=float, default=SpeedConfig.reset_beyond, help="SpeedConfig.reset_beyond"
    )
    ap.add_argument(
        "--confine",
        type=float,
        default=SynthesisConfig.confine,
        help="SynthesisConfig.confine (0: off; default: the recipe's, 0.45 under the tracking recipe)",
    )
    ap.add_argument(
        "--pose-gate",
        type=float,
        default=SynthesisConfig.pose_gate,
        help="SynthesisConfig.pose_gate (0: off; default: the recipe's, 1 under the tracking recipe)",
    )
    ap.add_argument(
        "--joint-gate",
        type=float,
        default=SynthesisConfig.joint_gate,
        help="SynthesisConfig.joint_gate (0: off; default: the recipe's, 1 under the tracking recipe)",
    )
    args = ap.parse_args()
    torch.set_num_threads(1)
    ctx = SynthesisContext.for_trained(load_trained(args.run, args.variant, recipe=args.recipe))
    heading = HeadingConfig(
        engage=args.engage,
        sharp=args.sharp,
        lead=args.lead,
        pull=args.pull,
        veer_pull=args.veer_pull,
        ahead=args.ahead,
        enter=args.enter,
        choose=args.choose,
        band=args.band,
        data_yaw=not args.decoded_yaw,
        data_pose=not args.gp_pose,
        pose_fade=args.pose_fade,
        inertia=args.inertia,
    )
    config = SynthesisConfig(
        heading=heading,
        speed=SpeedConfig(
            top_pull=args.top_pull,
            top_stride=args.top_stride,
            warp=args.warp,
            track_warp=args.track_warp,
            cadence=args.cadence,
            blend=args.blend,
            align=args.align,
            track_align=args.track_align,
            gap=not args.no_gap,
            reset_beyond=args.reset_beyond,
        ),
        confine=args.confine,
        pose_gate=args.pose_gate,
        joint_gate=args.joint_gate,
    )
    print(
        f"run {args.run} ({args.variant}, {args.recipe}); {heading}; {config.speed}; "
        f"confine {confine_for(config.confine, args.recipe):g}; "
        f"pose gate {gate_for(config.pose_gate, args.recipe):g}; "
        f"joint gate {joint_gate_for(config.joint_gate, args.recipe):g}"
    )

    real = real_turns(ctx)
    print(
        "\nreal 90-degree turns: trial, speed m/s, change deg, duration s, skating (feet locked), "
        "stride m, cadence steps/min"
    )
    for s in real:
        print(
            f"  {s.name}  {s.speed:.2f}  {s.reached:+6.1f}  {s.duration:.2f}  {s.skating:.2f} "
            f"({s.skating_locked:.2f})  {s.stride:.2f}  {s.cadence:.0f}"
        )

    t0 = time.perf_counter()
    samples, _, _ = turns(ctx, config, speeds=args.speeds)
    seconds = time.perf_counter() - t0
    print(
        f"\ncommanded turns ({seconds:.1f} s): command, reached deg, error, duration s [real range], "
        "skating [real max], with the feet locked (synthesize --foot-lock), off-manifold frames, "
        "stride m and cadence steps/min [real range]"
    )
    ok_heading = ok_duration = ok_skating = ok_locked = ok_gait = 0
    for s in samples:
        cls = speed_class(real, s.speed)
        d_lo, d_hi = min(c.duration for c in cls), max(c.duration for c in cls)
        sk = max(c.skating for c in cls)
        ok_heading += abs(s.error) <= 10
        ok_duration += d_lo <= s.duration <= d_hi
        ok_skating += s.skating <= sk
        ok_locked += s.skating_locked <= sk
        st = [c.stride for c in cls if np.isfinite(c.stride)]
        ca = [c.cadence for c in cls if np.isfinite(c.cadence)]
        gait = (
            f"{s.stride:.2f} [{min(st):.2f}-{max(st):.2f}]  {s.cadence:.0f} [{min(ca):.0f}-{max(ca):.0f}]"
            if st and ca
            else f"{s.stride:.2f}  {s.cadence:.0f}"
        )
        ok_gait += bool(st and ca) and min(st) <= s.stride <= max(st) and min(ca) <= s.cadence <= max(ca)
        print(
            f"  {s.name:16s} {s.reached:+7.1f} {s.error:+7.1f}  {s.duration:.2f} [{d_lo:.2f}-{d_hi:.2f}]"
            f"  {s.skating:.2f} [{sk:.2f}]  {s.skating_locked:.2f}  {s.off_manifold}  {gait}"
        )
    n = len(samples)
    print(
        f"  heading within 10 deg: {ok_heading}/{n}; duration in the real range: {ok_duration}/{n}; "
        f"skating no worse than the real turns': {ok_skating}/{n} ({ok_locked}/{n} with the feet locked); "
        f"stride and cadence in the real range: {ok_gait}/{n}"
    )
    print(f"  mean |error| {np.mean([abs(s.error) for s in samples]):.1f} deg")

    if not args.skip_held:
        t0 = time.perf_counter()
        held = held_styles(ctx, config, args.seconds)
        seconds = time.perf_counter() - t0
        print(
            f"\nheld styles, {args.seconds:g} s of default control (hold) ({seconds:.1f} s): "
            "trial, kind, trial speed, speed, error, heading drift deg, off-manifold frames"
        )
        for h in held:
            print(
                f"  {h.name} {h.kind:8s} {h.trial_speed:.2f} {h.speed:.2f} {100 * h.speed_error:+6.1f}%"
                f" {h.drift:+7.1f}  {h.off_manifold}"
            )
        speed_ok = sum(abs(h.speed_error) <= 0.1 for h in held)
        straight = [h for h in held if h.kind == STRAIGHT]
        drift_ok = sum(abs(h.drift) <= 10 for h in straight)
        print(
            f"  speed within 10%: {speed_ok}/{len(held)}; straight trials' heading within 10 deg: "
            f"{drift_ok}/{len(straight)}"
        )

    changes, _, _ = gait_changes(ctx, config)
    f = ctx.latent.frames
    runs = [k for k in of_kind(ctx.styles, (STRAIGHT,)) if ctx.styles[k].speed > 2.0]
    run_trials = [f.decode_trial(f.names[k]) for k in runs]
    real_skating = [foot_skating(m) for m in run_trials]
    top = max(real_skating) if real_skating else float("nan")
    run_moves = [largest_pose_change(m) for m in run_trials]
    print(
        f"\ngait changes (real straight runs' skating: {', '.join(f'{v:.2f}' for v in real_skating)}; "
        f"their largest joint move {max(run_moves, default=float('nan')):.3f} m):"
    )
    for g in changes:
        settle = "never" if g.settle is None else f"{g.settle:.2f} s"
        print(
            f"  {g.start:g} -> {g.end:g} m/s: within 10% after {settle}, off-manifold {g.off_manifold}, "
            f"skating {g.skating:.2f} [real max {top:.2f}], with the feet locked {g.skating_locked:.2f} "
            f"(largest joint move {g.pose_change_locked:.3f} m)"
        )

    parts, _ = sequence_parts(ctx, config)
    real_moves = real_pose_changes(ctx)
    print(
        "\nthe README's sequence: part (frames), skating, jerk m/s^3, largest joint move m (frame), "
        "frames the gates held back "
        f"[the real trials' most {real_moves.max():.3f}, median {np.median(real_moves):.3f}]"
    )
    for p in parts:
        print(
            f"  {p.name:5s} ({p.first}-{p.last})  {p.skating:.2f}  {p.jerk:7.0f}  "
            f"{p.pose_change:.3f} ({p.at})  {p.gated:.0%}"
        )

    if args.figures is not None:
        for p in turn_figures(ctx, args.figures, config):
            print(f"wrote {p}")


if __name__ == "__main__":
    main()
