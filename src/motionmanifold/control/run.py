"""``motionmanifold synthesize RUN``: Algorithm 1 on a trained DYN, written as BVH (and optionally
a GIF/MP4 animation and a JSON record of the latent path, its GP variance and the controls)."""

from __future__ import annotations

import sys
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from ..dynamics.run import load_trained
from ..errors import MotionManifoldError
from ..features.contacts import foot_skating, gait_stats
from ..features.footlock import FootLockConfig, foot_lock
from ..fileio import atomic_write_json
from ..mocap.bvh import write_bvh
from ..provenance import provenance
from .confidence import confine_for
from .context import SynthesisContext
from .gate import gate_for, joint_gate_for
from .schedule import ControlSegment, Start, is_file_target
from .synthesis import Synthesis, SynthesisConfig, synthesize, to_motion
from .targets import load_file_target


@dataclass(frozen=True)
class SynthesizeOptions:
    run: Path
    start: Start
    output: Path
    schedule: tuple[ControlSegment, ...] = ()
    variant: str = "full"
    recipe: str = "paper"
    synthesis: SynthesisConfig = field(default_factory=SynthesisConfig)
    gif: Path | None = None
    json: Path | None = None
    device: str = "cpu"
    # beyond the paper: lock the feet that stand (features.footlock) in what is written; None: off
    foot_lock: FootLockConfig | None = None


@dataclass(frozen=True)
class SynthesisReport:
    frames: int
    seconds: float  # of motion
    forward_speed: float  # m/s
    stride_length: float
    stride_period: float
    off_manifold: int  # frames
    stable_frames: int
    # under a speed target: the last frame's commanded speed and the speed walked over the last
    # 10 s (or the whole synthesis if shorter), both m/s; NaN without one
    commanded_speed: float = float("nan")
    walked_speed: float = float("nan")
    # under a heading target: the last frame's goal heading and the mean heading of the last 0.5 s
    # (degrees, + left, 0 the start direction, the heading unwrapped along the way); NaN without one
    commanded_heading: float = float("nan")
    heading: float = float("nan")
    # foot skating (evaluation.metrics) of the motion written, and with --foot-lock of the motion
    # before the feet were locked (NaN without it)
    foot_skating: float = float("nan")
    foot_skating_unlocked: float = float("nan")
    confined: int = 0  # frames whose state --confine moved back within its variance limit
    confine: float = 0.0  # the limit it ran under (a fraction of the prior variance; 0: off)
    gated: int = 0  # frames whose shown pose --pose-gate or --joint-gate held back
    pose_gate: float = 0.0  # the factor it ran under (0: off)
    joint_gate: float = 0.0  # the joint gate's factor (0: off)


def synthesize_run(opts: SynthesizeOptions) -> SynthesisReport:
    for out in (opts.output, opts.gif, opts.json):
        if out is not None and not out.parent.is_dir():
            raise MotionManifoldError(f"{out}: folder {out.parent} does not exist")
    if opts.output.suffix.lower() != ".bvh":
        raise MotionManifoldError(f"-o {opts.output}: the motion is written as BVH; name a .bvh file")
    trained = load_trained(opts.run, opts.variant, opts.device, opts.recipe)
    ctx = SynthesisContext.for_trained(trained)
    for warning in add_file_targets(ctx, opts.schedule):
        print(f"warning: {warning}", file=sys.stderr)
    result = synthesize(ctx, [opts.start], [list(opts.schedule)], opts.synthesis)
    motion = to_motion(ctx, result, 0, opts.output.stem)
    unlocked = float("nan")
    if opts.foot_lock is not None:
        unlocked = foot_skating(motion)
        motion = foot_lock(motion, opts.foot_lock)
    write_bvh(motion, opts.output)
    if opts.gif is not None:
        from ..viz.animation import animate

        animate(
            motion, opts.gif, title=f"{opts.variant}, {opts.recipe}: {describe(opts.start, opts.schedule)}"
        )
    gait = gait_stats(motion.joint_positions(), motion.skeleton, motion.fps)
    report = SynthesisReport(
        frames=motion.n_frames,
        seconds=motion.duration,
        forward_speed=motion.mean_forward_speed(),
        stride_length=gait.stride_length,
        stride_period=gait.stride_period,
        off_manifold=int(result.off_manifold[0].sum()),
        stable_frames=int(result.stable_frames[0]),
        foot_skating=foot_skating(motion),
        foot_skating_unlocked=unlocked,
        confined=int(result.confined[0].sum()),
        confine=confine_for(opts.synthesis.confine, ctx.recipe),
        gated=0 if result.gated is None else int(result.gated[0].sum()),
        pose_gate=gate_for(opts.synthesis.pose_gate, ctx.recipe),
        joint_gate=joint_gate_for(opts.synthesis.joint_gate, ctx.recipe),
    )
    commanded = result.speed_command[0] if result.speed_command is not None else np.full(1, np.nan)
    if np.isfinite(commanded[-1]):
        tail = motion.slice(max(0, motion.n_frames - round(10 * motion.fps)), motion.n_frames)
        report = replace(report, commanded_speed=float(commanded[-1]), walked_speed=tail.mean_forward_speed())
    goal = result.heading_command[0] if result.heading_command is not None else np.full(1, np.nan)
    if np.isfinite(goal[-1]):
        heading = np.unwrap(motion.headings())
        tail = heading[-max(1, round(0.5 * motion.fps)) :].mean()
        # the goal as the turn nearest to where the character faces (a goal is an angle mod 360)
        g = float(goal[-1]) + 2 * np.pi * np.round((tail - float(goal[-1])) / (2 * np.pi))
        report = replace(report, commanded_heading=float(np.degrees(g)), heading=float(np.degrees(tail)))
    if opts.json is not None:
        atomic_write_json(opts.json, record(opts, trained.folder, result, motion.root_positions, report))
    return report


def add_file_targets(ctx: SynthesisContext, schedule: tuple[ControlSegment, ...]) -> list[str]:
    """Load every motion-file target of the schedule as a control track; the warnings to show."""
    warnings = []
    for seg in schedule:
        if seg.trial is None or not is_file_target(seg.trial) or seg.trial in ctx.track_names:
            continue
        if ctx.latent.kind != "gplvm":
            raise MotionManifoldError(
                f"--control {seg.spec}: a file target is projected into the GPLVM manifold; the "
                f"{ctx.latent.kind} latent space has no projection"
            )
        f = ctx.latent.frames
        target = load_file_target(Path(seg.trial), f, ctx.latent.decoder, ctx.latent.X, ctx.n, seg.trial)
        ctx.add_target(target)
        if target.warning is not None:
            warnings.append(target.warning)
    return warnings


def describe(start: Start, schedule: tuple[ControlSegment, ...]) -> str:
    where = (
        f"{start.trial}@{start.phase:g}" if start.trial is not None else ",".join(map(str, start.point or ()))
    )
    return " ".join([where, *(s.spec for s in schedule)])


def record(
    opts: SynthesizeOptions, folder: Path, result: Synthesis, root: np.ndarray, report: SynthesisReport
) -> dict[str, object]:
    off = np.flatnonzero(result.off_manifold[0])
    return {
        "run": str(opts.run),
        "model": str(folder),
        "request": describe(opts.start, opts.schedule),
        "config": {
            "frames": opts.synthesis.frames,
            "reset_every": opts.synthesis.reset_every,
            "default": opts.synthesis.default,
            "confine": report.confine,
            "pose_gate": report.pose_gate,
            "joint_gate": report.joint_gate,
            "off_manifold": opts.synthesis.off_manifold,
            "track_gain": opts.synthesis.track_gain,
            # how speed and heading commands were governed (warps, blend, stay, ...): with the
            # rest, what reproduces this synthesis
            "speed": asdict(opts.synthesis.speed),
            "heading": asdict(opts.synthesis.heading),
            "variant": opts.variant,
            "recipe": opts.recipe,
            "foot_lock": None if opts.foot_lock is None else vars(opts.foot_lock),
        },
        "summary": {
            k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in vars(report).items()
        },
        "off_manifold_frames": off.tolist(),
        "confined_frames": np.flatnonzero(result.confined[0]).tolist(),
        "gated_frames": [] if result.gated is None else np.flatnonzero(result.gated[0]).tolist(),
        "latents": np.round(result.latents[0], 6).tolist(),
        "variance": np.round(result.variance[0], 8).tolist(),
        "control": result.control[0].tolist(),
        # the commanded speed of each frame under a speed target (m/s; null elsewhere)
        "speed_command": (
            None if result.speed_command is None else np.round(result.speed_command[0], 5).tolist()
        ),
        # the goal heading of each frame under a heading target (radians, + left; null elsewhere)
        "heading_command": (
            None if result.heading_command is None else np.round(result.heading_command[0], 6).tolist()
        ),
        "root_positions": np.round(root, 5).tolist(),
        "provenance": provenance(),
    }
