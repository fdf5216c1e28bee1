"""Speed as a control: does a commanded speed get walked, and with a real gait?

    python benchmarks/bench_speed.py RUN [--recipe tracking] [--variant full] [--frames 1500]
        [--commands 0.95 1.0 ...] [--starts 07_04@0.3 07_12@0.3] [--gain 0.8] [--window 1] [--open-loop]
        [--align trail|nearest|phase] [--blend states|projections|nearest] [--pull P] [--warp W]
        [--also-warp W ...] [--warp-window S] [--stall-pull G] [--also FIELD=VALUE[,...] ...]
        [--per-command] [--extrapolate] [--no-baseline] [--map]

RUN holds a fitted manifold and a trained DYN. Printed, for the governed blend (and with
``--open-loop`` for the blend alone, no feedback on the walked speed and no warp):
- held speeds: each command (default 0.95, 1.00, ..., 1.85 m/s) from each start, held from frame
  300 to --frames: the mean forward speed of the last 10 s against the command (the aim: within
  0.05 m/s for every command), the settling time to within 0.1 m/s of it (aim <= 90 frames, 1.5 s;
  trailing 1-s speed), stride and cadence against the real trials' speed-stride and speed-cadence
  lines at the command (aim within 10%), foot skating against the real trials', frames off the
  manifold, and how much the root's speed varies within a step (the 0.1-s speed's SD over its
  mean) against the real trials' (a warp that follows the speed too closely would flatten it);
- ramps 1.0 -> 1.8 and 1.8 -> 1.0 m/s over 4 s: RMS error of the centred 1-s speed against the
  command 0.5 s earlier, over the ramp and the second after it (aim <= 0.1 m/s);
- the cost: seconds per synthesized frame per character of the batched synthesis;
- the same for the motion-matching baseline (control/matching.py) unless ``--no-baseline``.
``--warp W``: SpeedConfig.warp (default 0.15: the gait time-warped by up to 1 +- W; 0: the
governor alone); ``--also-warp W ...``: more rows of the governed blend with these warps, side by
side. ``--warp-window S``, ``--stall-pull G``: SpeedConfig.warp_window and stall_pull;
``--also warp_window=0.5,stall_pull=0 ...``: more rows, each with these SpeedConfig (or
SynthesisConfig: ``confine=0.45``) fields changed. ``--map``: first, the map the governor drives:
the speed walked (mean of the last 10 s) under the blend alone held at 101 blend speeds across
the trials' range, from the first start.
For the held-out test, fit a run with ``fit --exclude 07_08``, train it, and pass ``--commands 1.35``.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import torch

from motionmanifold.control.context import SynthesisContext
from motionmanifold.control.matching import MatchingConfig
from motionmanifold.control.schedule import Start, parse_start
from motionmanifold.control.speed import BLENDS, SpeedConfig
from motionmanifold.control.synthesis import SynthesisConfig
from motionmanifold.dynamics.run import load_trained
from motionmanifold.evaluation.metrics import largest_pose_change, mean_jerk
from motionmanifold.evaluation.speed import (
    HeldSpeed,
    Synthesizer,
    dyn_synthesizer,
    held_speeds,
    matching_synthesizer,
    ramp_frames,
    ramps,
    speed_modulation,
)
from motionmanifold.evaluation.speed import label as start_label
from motionmanifold.evaluation.steering import RealGait

DEFAULT_COMMANDS = [round(0.95 + 0.05 * k, 2) for k in range(19)]


def finite_median(values: list[float]) -> float:
    """The median of the finite values (a tail without a periodic leg swing has no stride), NaN if none."""
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    return float(np.median(v)) if v.size else float("nan")


def speed_fields(spec: str) -> tuple[dict[str, object], dict[str, object]]:
    """``--also``'s "warp_window=0.5,blend=nearest,confine=0.45" -> (SpeedConfig fields,
    SynthesisConfig fields): a field of either, numbers where the field holds one."""
    speed = {f.name: f for f in fields(SpeedConfig)}
    synthesis = {f.name: f for f in fields(SynthesisConfig) if f.name not in ("speed", "heading")}
    out: tuple[dict[str, object], dict[str, object]] = ({}, {})
    for item in spec.split(","):
        name, _, value = (t.strip() for t in item.partition("="))
        where = 0 if name in speed else 1 if name in synthesis else None
        if where is None:
            raise SystemExit(f"--also {spec}: neither SpeedConfig nor SynthesisConfig has a field {name!r}")
        field = (speed, synthesis)[where][name]
        if isinstance(field.default, str):
            out[where][name] = value
            continue
        try:
            out[where][name] = float(value)
        except ValueError:
            raise SystemExit(f"--also {spec}: {name} needs a number, got {value!r}") from None
    return out


def held_summary(
    label: str,
    rows: list[HeldSpeed],
    real: RealGait,
    real_jerk: list[float],
    real_modulation: list[float],
    seconds: float,
    real_moves: list[float],
) -> list[str]:
    err = np.array([r.error for r in rows])
    settle = np.array([np.inf if r.settling is None else r.settling for r in rows], dtype=np.float64)
    gait_ok = np.array([r.stride_error <= 0.1 and r.cadence_error <= 0.1 for r in rows])
    real_skate = [s.skating for s in real.samples]
    skate = np.array([r.gait.skating for r in rows])
    locked = np.array([r.skating_locked for r in rows])
    moves = np.array([r.pose_change_locked for r in rows])
    jerk = np.array([r.jerk for r in rows])
    frames = sum(1 for _ in rows)
    return [
        f"{label}: {frames} syntheses",
        f"  tail speed error: mean |e| {np.abs(err).mean():.3f} m/s, max {np.abs(err).max():.3f}, "
        f"within 0.05 m/s {int(np.sum(np.abs(err) <= 0.05))}/{len(err)}",
        f"  settling to 0.1 m/s: median {np.median(settle):.0f} frames, within 90 frames "
        f"{int(np.sum(settle <= 90))}/{len(err)}, never {int(np.sum(~np.isfinite(settle)))}",
        f"  stride and cadence within 10% of the real relation: {int(gait_ok.sum())}/{len(err)} "
        f"(stride error median {finite_median([r.stride_error for r in rows]):.1%}, cadence "
        f"{finite_median([r.cadence_error for r in rows]):.1%}; NaN: no periodic leg swing)",
        f"  foot skating {skate.mean():.3f} (max {skate.max():.3f}; real trials {min(real_skate):.3f}-"
        f"{max(real_skate):.3f}), with the feet locked (synthesize --foot-lock) {locked.mean():.3f} "
        f"(max {locked.max():.3f}, within the real trials' most {int(np.sum(locked <= max(real_skate)))}/"
        f"{len(locked)}; their largest joint move in a frame {np.nanmax(moves):.3f} m, median "
        f"{np.nanmedian(moves):.3f}, the real trials' most {max(real_moves):.3f}); "
        f"jerk {np.nanmean(jerk):.0f} m/s^3 (real "
        f"{min(real_jerk):.0f}-{max(real_jerk):.0f}); off-manifold frames "
        f"{sum(r.off_manifold for r in rows)} (confined by --confine {sum(r.confined for r in rows)}); "
        f"all finite {all(r.finite for r in rows)}",
        f"  within-step speed modulation (0.1-s speed SD / mean) median "
        f"{finite_median([r.modulation for r in rows]):.3f} (real trials {min(real_modulation):.3f}-"
        f"{max(real_modulation):.3f}; 0: a root gliding at one speed)",
        f"  cost {seconds * 1e3:.3f} ms per frame per character (batched)",
    ]


def blend_map(ctx: SynthesisContext, real: RealGait, start: Start, frames: int, cfg: SpeedConfig) -> None:
    """The blend alone held at 101 speeds across the trials' range: the speed walked over the
    last 10 s of each, and the gaits it falls into."""
    lo, hi = ctx.speeds.low, ctx.speeds.high
    blends = np.linspace(lo, hi, 101)
    blends[0], blends[-1] = lo, hi  # exactly the range: the refusal is of anything beyond it
    synth = dyn_synthesizer(ctx, SynthesisConfig(speed=cfg))
    rows = held_speeds(ctx.latent.frames, real, synth, [start], blends, frames)
    walked = np.array([r.tail_speed for r in rows])
    print(f"the blend alone, held from frame 300 at {len(blends)} blend speeds from {start_label(start)}:")
    for i in range(0, len(blends), 10):
        pairs = zip(blends[i : i + 10], walked[i : i + 10], strict=True)
        part = "  ".join(f"{b:.3f}:{w:.3f}" for b, w in pairs)
        print(f"  {part}")
    falls = int((np.diff(walked) < 0).sum())
    jumps = np.abs(np.diff(walked))
    print(
        f"  walked speed falls between {falls} of {len(blends) - 1} neighbouring blends; the largest "
        f"change between neighbours ({blends[1] - blends[0]:.3f} m/s apart) is {jumps.max():.3f} m/s"
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", type=Path)
    p.add_argument("--recipe", default="tracking")
    p.add_argument("--variant", default="full")
    p.add_argument("--frames", type=int, default=1500)
    p.add_argument("--commands", type=float, nargs="+", default=DEFAULT_COMMANDS)
    p.add_argument("--starts", nargs="+", default=["07_04@0.3", "07_12@0.3"])
    p.add_argument("--gain", type=float, default=SpeedConfig().gain)
    p.add_argument("--open-loop", action="store_true", help="also the blend without the governor")
    p.add_argument("--align", default=SpeedConfig().align, choices=["nearest", "phase", "trail"])
    p.add_argument("--blend", default=SpeedConfig().blend, choices=list(BLENDS))
    p.add_argument("--pull", type=float, default=SpeedConfig().pull)
    p.add_argument("--top-pull", type=float, default=SpeedConfig().top_pull)
    p.add_argument(
        "--top-stride", type=float, default=SpeedConfig().top_stride, help="SpeedConfig.top_stride"
    )
    p.add_argument("--stall-pull", type=float, default=SpeedConfig().stall_pull, help="SpeedConfig's")
    p.add_argument("--warp-window", type=float, default=SpeedConfig().warp_window, help="(s) SpeedConfig's")
    p.add_argument(
        "--also",
        nargs="*",
        default=[],
        metavar="FIELD=VALUE[,...]",
        help="more rows of the governed blend, each with these SpeedConfig fields changed",
    )
    p.add_argument("--warp", type=float, default=SpeedConfig().warp, help="SpeedConfig.warp")
    p.add_argument("--also-warp", type=float, nargs="*", default=[], help="more rows with these warps")
    p.add_argument("--map", action="store_true", help="the blend alone's walked speed per blend speed")
    p.add_argument("--window", type=float, default=SpeedConfig().window, help="governor's window (s)")
    p.add_argument("--per-command", action="store_true", help="print every synthesis")
    p.add_argument("--no-baseline", action="store_true", help="skip the motion-matching rows")
    p.add_argument("--extrapolate", action="store_true", help="accept commands outside the trials' speeds")
    p.add_argument("--mm-trajectory-weight", type=float, default=MatchingConfig().trajectory_weight)
    args = p.parse_args()

    trained = load_trained(args.run, args.variant, "cpu", args.recipe)
    ctx = SynthesisContext.for_trained(trained)
    frames = ctx.latent.frames
    real = RealGait.of(ctx)
    trials = [frames.decode_trial(n) for n in frames.names]
    real_jerk = [mean_jerk(m) for m in trials]
    real_modulation = [speed_modulation(m) for m in trials]
    real_moves = [largest_pose_change(m) for m in trials]
    starts = [parse_start(s) for s in args.starts]
    print(
        f"{args.run}: {args.variant}, {args.recipe} recipe; "
        f"trials {ctx.speeds.low:.2f}-{ctx.speeds.high:.2f} m/s; torch {torch.get_num_threads()} threads"
    )
    base = SpeedConfig(
        gain=args.gain,
        window=args.window,
        align=args.align,
        blend=args.blend,
        pull=args.pull,
        top_pull=args.top_pull,
        top_stride=args.top_stride,
        warp=args.warp,
        stall_pull=args.stall_pull,
        warp_window=args.warp_window,
        extrapolate=args.extrapolate,
    )
    if args.map:
        blend_map(ctx, real, starts[0], args.frames, replace(base, feedback=False, warp=0.0))
    modes: list[tuple[str, Synthesizer]] = [
        (
            f"governed blend (warp {base.warp:g}, window {base.warp_window:g} s, "
            f"stall pull {base.stall_pull:g})",
            dyn_synthesizer(ctx, SynthesisConfig(speed=base)),
        )
    ]
    for spec in args.also:
        speed_changes, synthesis_changes = speed_fields(spec)
        changed = replace(SynthesisConfig(speed=replace(base, **speed_changes)), **synthesis_changes)
        modes.append((f"governed blend ({spec})", dyn_synthesizer(ctx, changed)))
    for w in args.also_warp:
        warped = SynthesisConfig(speed=replace(base, warp=w))
        modes.append((f"governed blend (warp {w:g})", dyn_synthesizer(ctx, warped)))
    if args.open_loop:
        open_loop = SynthesisConfig(speed=replace(base, feedback=False, warp=0.0))
        modes.append(("blend alone (open loop)", dyn_synthesizer(ctx, open_loop)))
    if not args.no_baseline:
        mm_cfg = MatchingConfig(trajectory_weight=args.mm_trajectory_weight)
        modes.append(("motion matching (baseline)", matching_synthesizer(frames, mm_cfg)))
    length = max(args.frames, ramp_frames(frames.fps))
    for label, synth in modes:
        t0 = time.perf_counter()
        rows = held_speeds(frames, real, synth, starts, args.commands, args.frames)
        seconds = (time.perf_counter() - t0) / (args.frames * len(rows))
        for line in held_summary(label, rows, real, real_jerk, real_modulation, seconds, real_moves):
            print(line)
        if args.per_command:
            for r in rows:
                settle = "never" if r.settling is None else f"{r.settling:4d}"
                print(
                    f"    {r.start:<11} {r.command:4.2f} m/s -> {r.tail_speed:5.3f} ({r.error:+.3f}) "
                    f"settle {settle}  stride {r.gait.stride:4.2f} m ({r.stride_error:5.1%})  cadence "
                    f"{r.gait.cadence:5.1f}/min ({r.cadence_error:5.1%})  skating {r.gait.skating:.3f} "
                    f"(locked {r.skating_locked:.3f})  modulation {r.modulation:.3f}  "
                    f"off {r.off_manifold}  confined {r.confined}"
                )
        for r in ramps(frames, synth, starts, [(1.0, 1.8), (1.8, 1.0)], length):
            print(
                f"  ramp {r.from_speed:.1f} -> {r.to_speed:.1f} m/s over 4 s from {r.start}: "
                f"RMS {r.rms:.3f} m/s (against the command without the lag: {r.rms_no_lag:.3f})"
            )


if __name__ == "__main__":
    main()
