"""Does heading control turn like the data, and do styles and gait changes hold? (issue "Beyond
straight walking", CMU subject 16)

- turns: from a straight walk at a speed, a commanded turn of +-90 degrees: the heading change
  reached (the mean heading over the last 0.5 s against the heading when the command came), its
  error, the turn's duration (from 10% to 90% of the change, the same measure on the real trials),
  foot skating during the turn (that span with 0.25 s either side), stride and cadence (the span
  with 1 s either side) and frames off the manifold;
- real turns: the same duration and skating on the training trials that turn 90 degrees;
- held styles: default control (``hold``) from each trial's style: the mean speed and the heading
  drift over the synthesis against the trial's own;
- gait changes: a speed step from a walk to a run and back, the time until the trailing 1-s speed
  is within 10% of the command, frames off the manifold, and the foot skating around the change;
- the README's sequence (walk, a 90-degree turn, jog, stop): foot skating, jerk and the largest
  frame-to-frame joint move (relative to the root) of each part, against the real trials'.

Headings and speeds come from the decoded motion (its root), not from the controller's estimates.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from itertools import pairwise
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..control.context import SynthesisContext
from ..control.heading import HeadingTarget
from ..control.schedule import ControlSegment, Start
from ..control.speed import SpeedTarget
from ..control.styles import STOP, STRAIGHT, TURN, TrialStyle, nearest_in_speed, of_kind
from ..control.synthesis import SynthesisConfig, synthesize
from ..features.footlock import foot_lock
from ..mocap.motion import Motion
from .metrics import foot_skating, largest_pose_change, mean_jerk, pose_changes
from .speed import settling_time
from .steering import stride_period, window_speed

Array = NDArray[np.float64]

MARGIN = 0.25  # seconds either side of a turn's span that its skating is measured over
GAIT_MARGIN = 1.0  # seconds either side of it that its stride and cadence are (two strides or so)


def unwrapped_headings(motion: Motion) -> Array:
    """Headings (N,) in radians, without the jumps at +-pi."""
    return np.asarray(np.unwrap(motion.headings()), dtype=np.float64)


def turn_span(heading: Array, first: int, tail: int) -> tuple[float, int, int]:
    """The heading change from frame ``first`` to the mean of the last ``tail`` frames (radians)
    and the frames at which the heading passes 10% and 90% of it."""
    h = heading - heading[first]
    change = float(h[-tail:].mean())
    if abs(change) < 1e-9:
        return change, first, first
    progress = h[first:] / change
    a = first + int(np.argmax(progress >= 0.1))
    b = first + int(np.argmax(progress >= 0.9))
    return change, a, max(a, b)


def gait_between(motion: Motion, a: int, b: int) -> tuple[float, float]:
    """Stride length (m) and cadence (steps a minute) of frames a..b and GAIT_MARGIN seconds
    either side (steering.stride_period, its forward speed); NaN where no stride shows. Strides
    from 0.35 s: subject 16's runs stride in 0.47 s (257 steps a minute), below the 0.6 s that
    suits walks, and were read as two strides."""
    m = round(GAIT_MARGIN * motion.fps)
    part = motion.slice(max(0, a - m), min(motion.n_frames, b + m + 1))
    period = stride_period(part, shortest=0.35, longest=1.5)
    return part.mean_forward_speed() * period, 120.0 / period


def skating_between(motion: Motion, a: int, b: int) -> float:
    """Foot skating (metrics.foot_skating) of frames a..b and MARGIN seconds either side."""
    m = round(MARGIN * motion.fps)
    lo, hi = max(0, a - m), min(motion.n_frames, b + m + 1)
    return foot_skating(motion.slice(lo, hi)) if hi - lo >= 4 else float("nan")


@dataclass(frozen=True)
class TurnSample:
    """One turn, synthesized or real: its speed class (m/s), the commanded (or, for a real trial,
    reached) turn and the reached one (degrees), its duration (s) and skating."""

    name: str
    speed: float
    command: float
    reached: float
    duration: float
    skating: float
    off_manifold: int = 0
    skating_locked: float = float("nan")  # the same span with the feet locked (features.footlock)
    stride: float = float("nan")  # m, over the span and GAIT_MARGIN either side
    cadence: float = float("nan")  # steps a minute, the same

    @property
    def error(self) -> float:
        return self.reached - self.command


def real_turns(ctx: SynthesisContext) -> list[TurnSample]:
    """The training trials that turn (90-degree turns), measured as synthesized turns are."""
    f = ctx.latent.frames
    out = []
    tail = round(0.5 * f.fps)
    for k in of_kind(ctx.styles, (TURN,)):
        motion = f.decode_trial(f.names[k])
        change, a, b = turn_span(unwrapped_headings(motion), 0, tail)
        s = ctx.styles[k]
        stride, cadence = gait_between(motion, a, b)
        out.append(
            TurnSample(
                s.name,
                s.speed,
                math.degrees(change),
                math.degrees(change),
                (b - a) / f.fps,
                skating_between(motion, a, b),
                skating_locked=skating_between(foot_lock(motion), a, b),
                stride=stride,
                cadence=cadence,
            )
        )
    return out


def _straight_start(styles: Sequence[TrialStyle], speed: float) -> Start:
    return Start(styles[nearest_in_speed(styles, of_kind(styles, (STRAIGHT,)), speed)].name, 0.3)


def turns(
    ctx: SynthesisContext,
    config: SynthesisConfig,
    speeds: Sequence[float] = (1.0, 1.6, 2.2),
    angles: Sequence[float] = (90.0, -90.0),
    lead_in: float = 2.0,
    after: float = 6.0,
) -> tuple[list[TurnSample], list[Motion], int]:
    """Each speed x angle: ``lead_in`` s walking straight at the speed (from the straight trial
    nearest it), then the turn commanded, measured over the ``after`` s that follow. Returns the
    samples, their motions and the frame the turns were commanded at."""
    fps = ctx.latent.frames.fps
    switch, frames = round(lead_in * fps), round((lead_in + after) * fps)
    pairs = [(within_range(ctx, v), a) for v in speeds for a in angles]
    starts = [_straight_start(ctx.styles, v) for v, _ in pairs]
    schedules = [
        [
            ControlSegment(1, switch - 1, speed=SpeedTarget.hold(v)),
            ControlSegment(switch, None, heading=HeadingTarget(SpeedTarget.hold(v), turn=a)),
        ]
        for v, a in pairs
    ]
    syn = synthesize(ctx, starts, schedules, replace(config, frames=frames, default="hold"))
    tail = round(0.5 * fps)
    out, motions = [], []
    for b, (v, a) in enumerate(pairs):
        motion = ctx.latent.frames.decode(syn.poses[b])
        motions.append(motion)
        change, lo, hi = turn_span(unwrapped_headings(motion), switch, tail)
        stride, cadence = gait_between(motion, lo, hi)
        out.append(
            TurnSample(
                f"{v:g} m/s, {a:+g}",
                v,
                a,
                math.degrees(change),
                (hi - lo) / fps,
                skating_between(motion, lo, hi),
                int(syn.off_manifold[b].sum()),
                skating_between(foot_lock(motion), lo, hi),
                stride,
                cadence,
            )
        )
    return out, motions, switch


@dataclass(frozen=True)
class HeldStyle:
    """Default control from a trial's style: the speed over the synthesis against the trial's, and
    the heading drift (for a straight trial: from the start to the last 0.5 s, degrees)."""

    name: str
    kind: str
    trial_speed: float
    speed: float
    drift: float
    off_manifold: int

    @property
    def speed_error(self) -> float:
        return (self.speed - self.trial_speed) / self.trial_speed


def held_styles(ctx: SynthesisContext, config: SynthesisConfig, seconds: float = 60.0) -> list[HeldStyle]:
    """Every trial but the stops, from phase 0.3 under default control (``hold``) for ``seconds``."""
    f = ctx.latent.frames
    chosen = [k for k, s in enumerate(ctx.styles) if s.kind != STOP]
    starts = [Start(f.names[k], 0.3) for k in chosen]
    frames = round(seconds * f.fps)
    syn = synthesize(ctx, starts, [[] for _ in chosen], replace(config, frames=frames, default="hold"))
    tail = round(0.5 * f.fps)
    out = []
    for b, k in enumerate(chosen):
        motion = f.decode(syn.poses[b])
        h = unwrapped_headings(motion)
        s = ctx.styles[k]
        out.append(
            HeldStyle(
                s.name,
                s.kind,
                s.speed,
                motion.mean_forward_speed(),
                math.degrees(float(h[-tail:].mean() - h[0])),
                int(syn.off_manifold[b].sum()),
            )
        )
    return out


@dataclass(frozen=True)
class GaitChange:
    """A speed step ``start`` -> ``end`` m/s: seconds until the trailing 1-s speed is within 10% of
    the command and stays (None: not within it by the next change), frames off the manifold, and
    the skating of the 2 s after the step."""

    start: float
    end: float
    settle: float | None
    off_manifold: int
    skating: float
    skating_locked: float = float("nan")  # the same 2 s with the feet locked (features.footlock)
    # their largest frame-to-frame joint move relative to the root with the feet locked (m)
    pose_change_locked: float = float("nan")


def gait_changes(
    ctx: SynthesisContext,
    config: SynthesisConfig,
    walk: float = 1.0,
    run: float = 3.0,
    hold: float = 5.0,
) -> tuple[list[GaitChange], Array, Array]:
    """From a walk at ``walk`` m/s: ``run`` after ``hold`` s, back to ``walk`` after another ``hold``
    s, measured over the ``hold`` s after each change. Also returns the commanded speed (NaN at
    the start frame) and the trailing 1-s speed per frame."""
    fps = ctx.latent.frames.fps
    k = round(hold * fps)
    schedule = [
        ControlSegment(1, k - 1, speed=SpeedTarget.hold(walk)),
        ControlSegment(k, k, speed=SpeedTarget.hold(run)),
        ControlSegment(2 * k, None, speed=SpeedTarget.hold(walk)),
    ]
    syn = synthesize(ctx, [_straight_start(ctx.styles, walk)], [schedule], replace(config, frames=3 * k))
    motion = ctx.latent.frames.decode(syn.poses[0])
    speed = window_speed(motion, round(fps))
    locked = foot_lock(motion)
    out = []
    for a, (v0, v1) in ((k, (walk, run)), (2 * k, (run, walk))):
        frames = settling_time(speed[: a + k], v1, 0.1 * v1, a)
        settle = None if frames is None else frames / fps
        end = min(a + round(2 * fps), motion.n_frames)
        off = int(syn.off_manifold[0, a : a + k].sum())
        part, part_locked = motion.slice(a, end), locked.slice(a, end)
        out.append(
            GaitChange(
                v0,
                v1,
                settle,
                off,
                foot_skating(part),
                foot_skating(part_locked),
                largest_pose_change(part_locked),
            )
        )
    assert syn.speed_command is not None
    return out, syn.speed_command[0], speed


# the sequence the steering figure shows: walk, turn left, jog, turn right towards an absolute
# heading, walk (frame, speed, control beside it) at 60 Hz
STEERING_SEQUENCE = (
    (60, 1.0, ""),
    (180, 1.0, "turn=90"),
    (420, 2.2, ""),
    (660, 2.2, "heading=-45"),
    (900, 1.3, ""),
)


# the README's GIF: walk at 1 m/s, turn 90 degrees left, jog at 2.2 m/s, stop (frame, speed,
# control beside it, as STEERING_SEQUENCE, and the part's name) at 60 Hz, 15 s in all
SEQUENCE = (
    (60, 1.0, "", "walk"),
    (180, 1.0, "turn=90", "turn"),
    (420, 2.2, "", "jog"),
    (660, None, "stop", "stop"),
)
SEQUENCE_FRAMES = 900


def _scheduled(
    ctx: SynthesisContext, steps: Sequence[tuple[int, float | None, str]]
) -> list[tuple[int, str]]:
    """(frame at the data's rate, control spec) for each (frame at 60 Hz, speed or None, control
    beside it), its speed moved within the range speed control accepts."""
    fps = ctx.latent.frames.fps
    out = []
    for k, v, extra in steps:
        spec = [] if v is None else [f"speed={within_range(ctx, v):g}"]
        out.append((round(k * fps / 60.0), ",".join(spec + ([extra] if extra else []))))
    return out


@dataclass(frozen=True)
class SequencePart:
    """One part of SEQUENCE, from its command to the next: foot skating, mean jerk (m/s^3) and
    the largest frame-to-frame joint move relative to the root (m), and at which frame; the share
    of its frames whose shown pose a gate held back (SynthesisConfig.pose_gate, joint_gate)."""

    name: str
    first: int
    last: int  # exclusive
    skating: float
    jerk: float
    pose_change: float
    at: int
    gated: float = 0.0


def sequence_parts(ctx: SynthesisContext, config: SynthesisConfig) -> tuple[list[SequencePart], Motion]:
    """SEQUENCE synthesized from the straight walk nearest 1 m/s (speeds within the data's
    range), each part measured; also returns the motion."""
    from ..control.schedule import parse_control

    f = ctx.latent.frames
    steps = _scheduled(ctx, [(k, v, extra) for k, v, extra, _ in SEQUENCE])
    plan = [parse_control(f"{k}:{spec}") for k, spec in steps]
    frames = round(SEQUENCE_FRAMES * f.fps / 60.0)
    syn = synthesize(ctx, [_straight_start(ctx.styles, 1.0)], [plan], replace(config, frames=frames))
    motion = f.decode(syn.poses[0])
    out = []
    firsts = [k for k, _ in steps]
    for (a, b), (*_, name) in zip(pairwise([*firsts, frames]), SEQUENCE, strict=True):
        part = motion.slice(a - 1, b)  # from the frame before the command: its first change counts
        moves = pose_changes(part)
        held = 0.0 if syn.gated is None else float(syn.gated[0, a:b].mean())
        out.append(
            SequencePart(
                name,
                a,
                b,
                foot_skating(part),
                mean_jerk(part),
                float(moves.max()),
                a + int(moves.argmax()),
                held,
            )
        )
    return out, motion


def real_pose_changes(ctx: SynthesisContext) -> Array:
    """Each training trial's largest frame-to-frame joint move relative to the root (m)."""
    f = ctx.latent.frames
    return np.asarray([largest_pose_change(f.decode_trial(name)) for name in f.names])


def within_range(ctx: SynthesisContext, speed: float) -> float:
    """A speed moved inside the range speed control accepts (the data's straight trials'), to
    0.01 m/s rounded inwards."""
    lo, hi = math.ceil(ctx.speeds.low * 100) / 100, math.floor(ctx.speeds.high * 100) / 100
    return min(max(round(speed, 2), lo), hi)


def turn_figures(ctx: SynthesisContext, out: Path, config: SynthesisConfig) -> list[Path]:
    """``turn_paths.png`` (the commanded turns of :func:`turns` over the real 90-degree turns) and
    ``steering.png`` (speed and heading against their commands along STEERING_SEQUENCE)."""
    from ..control.schedule import parse_control
    from ..viz.turn_plots import GroundPath, SteeringTrace, plot_steering, plot_turn_paths

    f = ctx.latent.frames
    out.mkdir(parents=True, exist_ok=True)
    samples, motions, switch = turns(ctx, config)
    # each real turn from 0.5 s before its turning span, each synthesized one from its command,
    # both for 3.5 s
    real, lead, length = [], round(0.5 * f.fps), round(3.5 * f.fps)
    for k in of_kind(ctx.styles, (TURN,)):
        m = f.decode_trial(f.names[k])
        a = max(0, ctx.styles[k].rows[0] - f.bounds[k] - lead)
        h = float(unwrapped_headings(m)[a])
        real.append(GroundPath(f.names[k], m.root_positions[:, [0, 2]], a, h, a + length))
    synth = []
    for s, m in zip(samples, motions, strict=True):
        h = float(unwrapped_headings(m)[switch])
        label = f"{s.name} (reached {s.reached:+.0f})"
        synth.append(GroundPath(label, m.root_positions[:, [0, 2]], switch, h, switch + length))
    paths = out / "turn_paths.png"
    plot_turn_paths(real, synth, paths)
    frames = round(1200 * f.fps / 60.0)
    steps = _scheduled(ctx, STEERING_SEQUENCE)
    plan = [parse_control(f"{k}:{c}") for k, c in steps]
    start = _straight_start(ctx.styles, 1.0)
    syn = synthesize(ctx, [start], [plan], replace(config, frames=frames, default="hold"))
    motion = f.decode(syn.poses[0])
    assert syn.speed_command is not None and syn.heading_command is not None
    trace = SteeringTrace(
        f"from {start.trial}: " + ", ".join(c for _, c in steps),
        window_speed(motion, round(f.fps)),
        syn.speed_command[0],
        np.degrees(unwrapped_headings(motion)),
        np.degrees(syn.heading_command[0]),
    )
    steering = out / "steering.png"
    plot_steering([trace], f.fps, steering)
    return [paths, steering]
