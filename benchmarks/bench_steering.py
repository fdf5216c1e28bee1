"""Does control steer? Every figure of the issue "Control that steers", for each recipe side by side.

    python benchmarks/bench_steering.py RUN [--recipes paper tracking] [--variants full]
        [--frames 10000] [--hold 600] [--quick] [--track-gain G] [--confine F] [--pose-gate F]

RUN holds a fitted manifold and the trained DYNs (`motionmanifold train RUN --recipe R`). Printed
per recipe and variant:
- own gait: default control (the paper's: own latest states) and --default hold, from each of the
  12 trials x 3 phases for --frames frames; the slope of the regression of the last-10-s speed on
  the start trial's speed, how many trials keep their speed / stride / cadence within 10%;
- held target control: all 132 ordered pairs (p, q), control by q held from frame 300: the share
  that settles within 10% of q's speed within 90 frames, the median settling time, the share of
  40-frame windows after settling that MMD labels q, stride and cadence against the real
  speed-stride and speed-cadence relations (within 15%), foot skating, the largest pose change;
- released control: q held 300 frames, then 600 frames (10 s) of default control;
- the paper's transition experiment (K = 100, C = 20, 400 samples) and the same with C = 120,
  beside its ceiling: the real trials' own-label rate at the experiment's 10-frame windows;
- the stabilization diagonal mass (Fig. 4) beside the real trials' reference.
``--track-gain G`` synthesizes with SynthesisConfig.track_gain = G (beyond the paper: every state
under a trial's control pulled G of the way to that trial's next row).
``--track-warp W`` synthesizes with SpeedConfig.track_warp = W (beyond the paper: the gait of a
character following a trial time-warped by up to 1 +- W towards the trial's speed; the own-gait
rows' ``--default hold``, the held and the released rows and the transitions; the stabilization
rows are of default control and have no track to follow).
``--own-warp W`` synthesizes with SpeedConfig.own_warp = W (beyond the paper: under default
control, the gait time-warped by up to 1 +- W towards the speed of the gait last followed, the start
trial's or the released target's: the own-gait rows' ``--default own``, the released rows, the
transitions' default control after the target and the stabilization).
``--pace P`` synthesizes with SpeedConfig.pace = P (beyond the paper: every warped step rescaled
towards the training trials' latent step length there, control/pace.py); ``--cadence G`` with
SpeedConfig.cadence = G (the cadence governor's gain, control/cadence.py). ``--track-align
nearest|trail`` with SpeedConfig.track_align (beyond the paper: a followed trial's window at the
row nearest the character's state, the recipe's training rule, or, the default, at the row whose
pair of states 0.1 s apart lies nearest the character's).
``--confine F`` synthesizes everything with SynthesisConfig.confine = F (beyond the paper: each new
state whose GP variance is above F times the prior variance moved back towards the nearest training
latent until it is not, control/confidence.py; below the off-manifold fraction, 0.5, no frame is
off the manifold by construction, and the other figures say what it costs). ``--pose-gate F``
with SynthesisConfig.pose_gate = F (beyond the paper: each part of the shown body moves at most F
times the training frames' change a frame, control/gate.py; 0: off); ``--joint-gate F`` with
SynthesisConfig.joint_gate = F (no joint moves further a frame than F times the data's largest
move; 0: off).
``--quick`` shortens everything (a smoke run: 1,200 frames, a subset of pairs, fewer samples).
``--unseen FILE`` (with RUN fitted with ``fit --exclude`` that trial): control by the file, held
from frame 300 for --hold frames from every trial: its speed against the file's, and the MMD
labels of the held windows against the two training trials nearest to it in speed.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from motionmanifold.control.confidence import confine_for
from motionmanifold.control.context import SynthesisContext
from motionmanifold.control.gate import gate_for, joint_gate_for
from motionmanifold.control.schedule import ControlSegment, Start
from motionmanifold.control.speed import SpeedConfig
from motionmanifold.control.synthesis import SynthesisConfig, synthesize
from motionmanifold.control.targets import load_file_target
from motionmanifold.dynamics.run import load_trained
from motionmanifold.evaluation.experiments import (
    Stabilization,
    StabilizationConfig,
    TransitionConfig,
    TrialLabeller,
    real_reference,
    stabilization,
    transition,
)
from motionmanifold.evaluation.steering import HeldControl, OwnGait, RealGait, held_control, own_gait


def finite_mean(values: list[float]) -> float:
    """The mean of the finite values (a stretch without a periodic leg swing has no stride), NaN if none."""
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    return float(v.mean()) if v.size else float("nan")


def own_row(label: str, g: OwnGait, real: RealGait) -> str:
    K = len(real.names)
    speed_ok = int(np.sum(g.per_trial_error() <= 0.1))
    stride_ok = cadence_ok = 0
    for k in range(K):
        sel = np.flatnonzero(g.initial == k)
        stride = finite_mean([g.tail[i].stride for i in sel])
        cadence = finite_mean([g.tail[i].cadence for i in sel])
        ref = real.samples[k]
        stride_ok += int(abs(stride - ref.stride) <= 0.1 * ref.stride)
        cadence_ok += int(abs(cadence - ref.cadence) <= 0.1 * ref.cadence)
    v = np.array([t.speed for t in g.tail])
    skate = np.nanmean([t.skating for t in g.tail])
    return (
        f"{label:<26} slope {g.slope:5.2f}  speed {speed_ok:2d}/{K}  stride {stride_ok:2d}/{K}  "
        f"cadence {cadence_ok:2d}/{K}  tail speeds {v.min():.2f}-{v.max():.2f} m/s  skating {skate:.3f}  "
        f"off-manifold frames {int(g.off_manifold.sum())} (confined {g.confined})  finite {g.finite}"
    )


def held_rows(label: str, h: HeldControl, real: RealGait, labeller: TrialLabeller) -> list[str]:
    errs = np.array([real.gait_error(a) for a in h.after])
    gait_ok = np.mean((errs[:, 0] <= 0.15) & (errs[:, 1] <= 0.15))
    skate = np.nanmean([a.skating for a in h.after])
    change = max(a.max_pose_change for a in h.after)
    settle = h.settle[np.isfinite(h.settle)]
    rows = [
        f"{label:<26} settled <= 90 frames {h.settled_within(90):6.1%}  median settle "
        f"{(np.median(settle) if settle.size else np.nan):5.0f} frames "
        f"(settled {settle.size}/{len(h.settle)})  labelled q {h.label_share(labeller):6.1%}  "
        f"stride+cadence within 15% {gait_ok:6.1%}  skating {skate:.3f}  max pose change {change:.3f} m  "
        f"off-manifold frames {int(h.off_manifold.sum())} (confined {h.confined})"
    ]
    if np.isfinite(h.released_speed).any():
        ok = np.abs(h.released_speed - h.q_speed) <= 0.1 * h.q_speed
        rows.append(
            f"{'  released, next 10 s':<26} mean speed within 10% of q {np.mean(ok):6.1%}  "
            f"1-s speed in band {np.nanmean(h.released_in_band):6.1%} of frames"
        )
    return rows


def unseen_rows(
    ctx: SynthesisContext,
    real: RealGait,
    labeller: TrialLabeller,
    path: Path,
    hold: int,
    confine: float | None,
    pose_gate: float | None,
    joint_gate: float | None,
    speed: SpeedConfig,
) -> None:
    target = load_file_target(path, ctx.latent.frames, ctx.latent.decoder, ctx.latent.X, ctx.n)
    ctx.add_target(target)
    if target.warning:
        print(f"  warning: {target.warning}")
    names = ctx.latent.frames.names
    starts = [Start(trial=n, phase=0.3) for n in names]
    plan = [[ControlSegment(300, hold, trial=target.name)] for _ in names]
    cfg = SynthesisConfig(
        frames=300 + hold, speed=speed, confine=confine, pose_gate=pose_gate, joint_gate=joint_gate
    )
    s = synthesize(ctx, starts, plan, cfg)
    nearest = set(np.argsort(np.abs(real.speeds - target.speed))[:2].tolist())
    speeds, hits, total = [], 0, 0
    given = np.zeros(len(names), dtype=np.int64)  # how often each trial labels a window
    for y in s.poses:
        m = ctx.latent.frames.decode(y[300 + 90 :])
        speeds.append(m.mean_forward_speed())
        w = y[300 + 90 : 300 + hold]
        n = len(w) // 40
        labels = labeller.label(w[: n * 40].reshape(n, 40, -1))
        hits += int(np.isin(labels, list(nearest)).sum())
        given += np.bincount(labels[labels >= 0], minlength=len(names))
        total += n
    v = np.array(speeds)
    ok = np.abs(v - target.speed) <= 0.1 * target.speed
    near = ", ".join(names[k] for k in sorted(nearest))
    print(
        f"{'unseen target ' + path.name:<26} file speed {target.speed:.2f} m/s; held speed "
        f"{v.min():.2f}-{v.max():.2f} (median {np.median(v):.2f}), within 10% for {int(ok.sum())}/{len(v)} "
        f"starts; 40-frame windows labelled {near} (nearest in speed): {hits / max(total, 1):.1%}  "
        f"off-manifold frames {int(s.off_manifold.sum())}"
    )
    most = np.argsort(-given)[:3]
    print(
        f"{'':<26} labels given most: "
        + ", ".join(f"{names[k]} ({real.speeds[k]:.2f} m/s) {given[k] / max(total, 1):.1%}" for k in most)
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", type=Path)
    ap.add_argument("--recipes", nargs="+", default=["paper", "tracking"])
    ap.add_argument("--variants", nargs="+", default=["full"])
    ap.add_argument("--frames", type=int, default=10_000, help="frames of the own-gait syntheses")
    ap.add_argument("--hold", type=int, default=600, help="frames of held target control")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--skip", nargs="*", default=[], help="parts to skip: own held released transition stab")
    ap.add_argument("--unseen", type=Path, default=None, help="a motion file left out of RUN's fit")
    ap.add_argument(
        "--cross",
        action="store_true",
        help="also the paper-trained DYN under the tracking recipe's closed-loop track rule (which part of a "
        "difference is the training, which the rule)",
    )
    ap.add_argument(
        "--track-gain",
        type=float,
        default=0.0,
        help="beyond the paper: pull each state this fraction of the way to the followed track's next row",
    )
    ap.add_argument(
        "--track-warp",
        type=float,
        default=SpeedConfig.track_warp,
        help="beyond the paper: SpeedConfig.track_warp (a followed trial's speed kept by warping the gait)",
    )
    ap.add_argument(
        "--track-align",
        default=SpeedConfig.track_align,
        choices=["trail", "nearest"],
        help="beyond the paper: SpeedConfig.track_align (a followed trial's window at the row nearest "
        "the character's state, or at the row whose pair of states 0.1 s apart lies nearest its own)",
    )
    ap.add_argument(
        "--own-warp",
        type=float,
        default=SpeedConfig.own_warp,
        help="beyond the paper: SpeedConfig.own_warp (under default control, the speed of the gait last "
        "followed kept by warping the gait)",
    )
    ap.add_argument("--warp-window", type=float, default=SpeedConfig.warp_window, help="SpeedConfig's (s)")
    ap.add_argument(
        "--pace",
        type=float,
        default=SpeedConfig.pace,
        help="beyond the paper: SpeedConfig.pace (the data's pace)",
    )
    ap.add_argument(
        "--cadence",
        type=float,
        default=SpeedConfig.cadence,
        help="beyond the paper: SpeedConfig.cadence (the cadence governor's gain, 1/s)",
    )
    ap.add_argument("--stall-pull", type=float, default=SpeedConfig.stall_pull, help="SpeedConfig's")
    ap.add_argument(
        "--confine",
        type=float,
        default=SynthesisConfig.confine,
        help="SynthesisConfig's (0: off; default: the recipe's, 0.45 under the tracking recipe)",
    )
    ap.add_argument(
        "--pose-gate",
        type=float,
        default=SynthesisConfig.pose_gate,
        help="SynthesisConfig's (0: off; default: the recipe's, 1 under the tracking recipe)",
    )
    ap.add_argument(
        "--joint-gate",
        type=float,
        default=SynthesisConfig.joint_gate,
        help="SynthesisConfig's (0: off; default: the recipe's, 1 under the tracking recipe)",
    )
    args = ap.parse_args()
    speed = SpeedConfig(
        track_warp=args.track_warp,
        track_align=args.track_align,
        own_warp=args.own_warp,
        warp_window=args.warp_window,
        stall_pull=args.stall_pull,
        pace=args.pace,
        cadence=args.cadence,
    )
    frames = 1200 if args.quick else args.frames
    first = load_trained(args.run, args.variants[0], recipe=args.recipes[0])
    ctx0 = SynthesisContext.for_trained(first)
    f = ctx0.latent.frames
    real = RealGait.of(ctx0)
    labeller = TrialLabeller(f.Y, f.bounds)
    print(f"{args.run}: {len(f.names)} trials, {f.Y.shape[0]} frames at {f.fps:g} Hz")
    print("real trials:")
    for name, g in zip(real.names, real.samples, strict=True):
        print(
            f"  {name} speed {g.speed:.2f} m/s  stride {g.stride:.2f} m  cadence {g.cadence:5.1f} steps/min  "
            f"skating {g.skating:.3f}  max pose change {g.max_pose_change:.3f} m"
        )
    r = real.relation
    print(
        f"  relations: stride = {r.stride[0]:.3f} + {r.stride[1]:.3f} v;  cadence = {r.cadence[0]:.1f} + "
        f"{r.cadence[1]:.1f} v;  real skating {np.mean([g.skating for g in real.samples]):.3f} (max "
        f"{max(g.skating for g in real.samples):.3f}); largest pose change "
        f"{max(g.max_pose_change for g in real.samples):.3f} m"
    )
    ceiling10 = float(np.mean(np.diag(real_reference(labeller, f.Y, f.bounds, 10))))
    ceiling40 = float(np.mean(np.diag(real_reference(labeller, f.Y, f.bounds, 40))))
    print(
        f"  MMD labeller ceiling: real windows get their own label {ceiling10:.1%} (10 frames), "
        f"{ceiling40:.1%} (40)"
    )
    K = len(f.names)
    pairs = None
    if args.quick:
        pairs = [(p, q) for p in (0, K // 2, K - 1) for q in range(0, K, 3) if p != q]
    runs = [(v, r, r) for v in args.variants for r in args.recipes]
    if args.cross and "paper" in args.recipes:
        runs += [(v, "paper", "tracking") for v in args.variants]
    for variant, recipe, rule in runs:
        t0 = time.perf_counter()
        trained = load_trained(args.run, variant, recipe=recipe)
        ctx = SynthesisContext(trained.model, trained.latent, recipe=rule)
        gain = f", track gain {args.track_gain:g}" if args.track_gain else ""
        gain += f", track warp {args.track_warp:g}" if args.track_warp else ""
        gain += f", own warp {args.own_warp:g}" if args.own_warp else ""
        gain += f", pace {args.pace:g}" if args.pace else ""
        gain += f", cadence gain {args.cadence:g}" if args.cadence else ""
        gain += f", track align {args.track_align}"
        bound = confine_for(args.confine, rule)
        gain += f", confine {bound:g}" if bound else ""
        gate = gate_for(args.pose_gate, rule)
        gain += f", pose gate {gate:g}" if gate else ""
        joints = joint_gate_for(args.joint_gate, rule)
        gain += f", joint gate {joints:g}" if joints else ""
        print(f"\n== {variant}, recipe {recipe}, track rule {rule}{gain} ({len(trained.log)} epochs)")
        if "own" not in args.skip:
            for default in ("own", "hold"):
                g = own_gait(
                    ctx,
                    real,
                    frames,
                    phases=3,
                    default=default,
                    tail=min(600, frames // 2),
                    track_gain=args.track_gain,
                    speed=speed,
                    confine=args.confine,
                    pose_gate=args.pose_gate,
                    joint_gate=args.joint_gate,
                )
                print(own_row(f"own gait, default {default}", g, real), flush=True)
        if "held" not in args.skip:
            h = held_control(
                ctx,
                real,
                switch=300,
                hold=args.hold,
                pairs=pairs,
                track_gain=args.track_gain,
                speed=speed,
                confine=args.confine,
                pose_gate=args.pose_gate,
                joint_gate=args.joint_gate,
            )
            for row in held_rows("held target control", h, real, labeller):
                print(row, flush=True)
        if "released" not in args.skip:
            h = held_control(
                ctx,
                real,
                switch=300,
                hold=300,
                release=600,
                pairs=pairs,
                track_gain=args.track_gain,
                speed=speed,
                confine=args.confine,
                pose_gate=args.pose_gate,
                joint_gate=args.joint_gate,
            )
            for row in held_rows("held 300, then released", h, real, labeller):
                print(row, flush=True)
        if "transition" not in args.skip:
            samples = 100 if args.quick else 400
            for c in (20, 120):
                tr = transition(
                    ctx,
                    labeller,
                    TransitionConfig(
                        samples=samples,
                        control=c,
                        track_gain=args.track_gain,
                        speed=speed,
                        confine=args.confine,
                        pose_gate=args.pose_gate,
                        joint_gate=args.joint_gate,
                    ),
                )
                within = tr.r_q[tr.switch : tr.switch + 60]
                kept = f"kept {tr.kept}/{samples} (ceiling share {ceiling10 * samples:.0f}, 80%: "
                kept += f"{0.8 * ceiling10 * samples:.0f})"
                rq = f"max r_q within 60 frames {np.nanmax(within):.3f} (80% of ceiling "
                rq += f"{0.8 * ceiling10:.3f})  frames to r_q 0.5 {tr.frames_to_half():.0f}"
                print(
                    f"{f'transition C = {c}':<26} {kept}  {rq}  final r_q {tr.final_r_q():.3f}",
                    flush=True,
                )
        if "stab" not in args.skip:
            stab = StabilizationConfig(
                frames=min(frames, 1000),
                speed=speed,
                confine=args.confine,
                pose_gate=args.pose_gate,
                joint_gate=args.joint_gate,
            )
            st = stabilization(ctx, labeller, stab)
            diag = Stabilization.diagonal_mass
            near = Stabilization.near_diagonal_mass
            text = f"diagonal mass {diag(st.ratios):.3f}  (real {diag(st.reference):.3f}, "
            text += f"chance {1 / K:.3f})  within one trial {near(st.ratios):.3f} "
            text += f"(real {near(st.reference):.3f})"
            print(f"{'stabilization (Fig. 4)':<26} {text}", flush=True)
        if args.unseen is not None:
            unseen_rows(
                ctx,
                real,
                labeller,
                args.unseen,
                args.hold,
                args.confine,
                args.pose_gate,
                args.joint_gate,
                speed,
            )
        print(f"  ({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
