"""Does speed control reach the commanded speed, and with a real gait? (issue "Speed as a control")

- held speeds: from each start, a commanded speed held from a frame on: the mean forward speed of
  the last 10 s against the command, the settling time (the first frame after the switch from
  which the trailing 1-s speed stays within ``tolerance`` m/s of the command), stride and cadence
  against the real speed-stride and speed-cadence relations at the command, foot skating;
- ramps: a linear change of the command over some seconds: the RMS error between the centred 1-s
  speed and the command a lag earlier, over the ramp and the second after it.

Speeds come from the decoded motion (root displacement), not from the governor's own estimate.
Every measure takes the controller as a :data:`Synthesizer`, so that ours (:func:`dyn_synthesizer`)
and the motion-matching baseline (:func:`matching_synthesizer`) are measured by the same code.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from ..control.context import SynthesisContext
from ..control.matching import MatchingConfig, MatchingDatabase, match_schedules
from ..control.schedule import ControlSegment, Start
from ..control.speed import SpeedTarget
from ..control.synthesis import SynthesisConfig, synthesize
from ..errors import MotionManifoldError
from ..features.footlock import foot_lock
from ..features.frames import PoseFrames
from ..mocap.kinematics import windowed_speed
from ..mocap.motion import Motion
from .metrics import foot_skating, largest_pose_change, mean_jerk
from .steering import GaitSample, RealGait, window_speed

Array = NDArray[np.float64]


def centred_speed(motion: Motion, window: int) -> Array:
    """Per frame, the horizontal root speed over the ``window`` frames centred on it (NaN where the
    window does not fit)."""
    return windowed_speed(motion.root_positions, motion.fps, window, centred=True)


def speed_modulation(motion: Motion, seconds: float = 0.1) -> float:
    """How much the walking speed varies within a step: the standard deviation of the horizontal
    root speed over ``seconds`` (centred windows) over its mean, a fraction. A real walk speeds up
    and slows down with each step (subject 07's trials: 0.07-0.16); a root that glides at one
    speed scores 0. NaN for a motion too short or standing."""
    speed = centred_speed(motion, max(2, round(seconds * motion.fps)))
    speed = speed[np.isfinite(speed)]
    if speed.size < 2 or speed.mean() <= 0:
        return float("nan")
    return float(speed.std() / speed.mean())


def settling_time(speed: Array, command: float, tolerance: float, start: int) -> int | None:
    """Frames after ``start`` until ``speed`` enters ``command`` +- ``tolerance`` (absolute, m/s)
    and stays there to the end; None if it is outside at the end."""
    ok = np.abs(speed[start:] - command) <= tolerance
    if not ok.size or not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    return 0 if bad.size == 0 else int(bad[-1] + 1)


@dataclass(frozen=True)
class HeldSpeed:
    """One held command from one start."""

    start: str
    command: float
    tail_speed: float  # mean forward speed over the tail (m/s)
    settling: int | None  # frames after the switch
    gait: GaitSample  # of the tail
    stride_error: float  # relative, against the real relation at the command
    cadence_error: float
    off_manifold: int  # frames
    finite: bool
    jerk: float = float("nan")  # mean |d^3 p / dt^3| of the joints over the tail (m/s^3)
    # foot skating of the tail with the standing feet locked (features.footlock), beyond the paper
    skating_locked: float = float("nan")
    modulation: float = float("nan")  # the tail's within-step speed variation (speed_modulation)
    confined: int = 0  # frames whose state SynthesisConfig.confine moved back within its limit
    # the tail's largest frame-to-frame joint move relative to the root with the feet locked (m):
    # what the lock's IK and its release add (metrics.largest_pose_change)
    pose_change_locked: float = float("nan")

    @property
    def error(self) -> float:
        return self.tail_speed - self.command


@dataclass(frozen=True)
class Ramp:
    start: str
    from_speed: float
    to_speed: float
    rms: float  # m/s, centred 1-s speed against the lagged command
    command: Array  # (T,) the commanded speed per frame (NaN before the switch)
    achieved: Array  # (T,) centred 1-s speed per frame
    # the same against the command itself (no lag): a controller that follows a ramp without lag
    # scores 0 here and the ramp's slope x the lag on ``rms`` (0.1 m/s for 0.8 m/s over 4 s, 0.5 s)
    rms_no_lag: float = float("nan")


@dataclass(frozen=True, eq=False)
class Played:
    """What a controller made of B requests: standardized poses (B, T, D) and the frames each spent
    off the manifold (B,) (0 for a controller that plays the data), and the frames whose state the
    confidence bound moved (B,) (SynthesisConfig.confine; 0 without it)."""

    poses: Array
    off_manifold: NDArray[np.int64]
    confined: NDArray[np.int64]


# a controller under test: (starts, schedules, frames) -> what it played
Synthesizer = Callable[[Sequence[Start], Sequence[Sequence[ControlSegment]], int], Played]


def dyn_synthesizer(ctx: SynthesisContext, config: SynthesisConfig) -> Synthesizer:
    """Our controller: Algorithm 1 with speed targets (control/speed.py)."""

    def run(starts: Sequence[Start], schedules: Sequence[Sequence[ControlSegment]], frames: int) -> Played:
        syn = synthesize(ctx, starts, schedules, replace(config, frames=frames))
        return Played(
            syn.poses,
            syn.off_manifold.sum(axis=1).astype(np.int64),
            syn.confined.sum(axis=1).astype(np.int64),
        )

    return run


def matching_synthesizer(frames: PoseFrames, cfg: MatchingConfig) -> Synthesizer:
    """The motion-matching baseline (control/matching.py), its database built once."""
    db = MatchingDatabase.build(frames, cfg)

    def run(starts: Sequence[Start], schedules: Sequence[Sequence[ControlSegment]], length: int) -> Played:
        poses, _ = match_schedules(frames, starts, schedules, length, cfg, db)
        none = np.zeros(len(starts), dtype=np.int64)
        return Played(poses, none, none)

    return run


def held_speeds(
    frames: PoseFrames,
    real: RealGait,
    synth: Synthesizer,
    starts: Sequence[Start],
    commands: Sequence[float],
    length: int,
    switch: int = 300,
    tail: int = 600,
    tolerance: float = 0.1,
) -> list[HeldSpeed]:
    """Every command from every start, held from frame ``switch`` to the end (``length`` frames)."""
    pairs = [(s, float(c)) for s in starts for c in commands]
    schedules = [[ControlSegment(switch, None, speed=SpeedTarget.hold(c))] for _, c in pairs]
    played = synth([s for s, _ in pairs], schedules, length)
    fps = frames.fps
    out = []
    for b, (s, c) in enumerate(pairs):
        motion = frames.decode(played.poses[b])
        speed = window_speed(motion, round(fps))
        tail_motion = motion.slice(motion.n_frames - tail, motion.n_frames)
        gait = GaitSample.of(tail_motion)
        locked = foot_lock(motion).slice(motion.n_frames - tail, motion.n_frames)
        stride, cadence = real.relation.expected(c)
        out.append(
            HeldSpeed(
                start=label(s),
                command=c,
                tail_speed=gait.speed,
                settling=settling_time(speed, c, tolerance, switch),
                gait=gait,
                stride_error=abs(gait.stride - stride) / stride,
                cadence_error=abs(gait.cadence - cadence) / cadence,
                off_manifold=int(played.off_manifold[b]),
                finite=bool(np.isfinite(played.poses[b]).all()),
                jerk=mean_jerk(tail_motion),
                skating_locked=foot_skating(locked),
                modulation=speed_modulation(tail_motion),
                confined=int(played.confined[b]),
                pose_change_locked=largest_pose_change(locked),
            )
        )
    return out


def ramp_frames(fps: float, switch: int = 300, seconds: float = 4.0) -> int:
    """The shortest synthesis :func:`ramps` can measure."""
    return switch + round(2 * fps) + round(seconds * fps) + round(fps)


def ramps(
    frames: PoseFrames,
    synth: Synthesizer,
    starts: Sequence[Start],
    pairs: Sequence[tuple[float, float]],
    length: int,
    switch: int = 300,
    seconds: float = 4.0,
    lag: float = 0.5,
) -> list[Ramp]:
    """Every (from, to) ramp from every start: ``from`` held from ``switch`` for 2 s, then a linear
    ramp to ``to`` over ``seconds``, then ``to`` held to the end (``length`` frames, at least
    :func:`ramp_frames`). RMS over the ramp and the second after it, of the centred 1-s speed
    against the command ``lag`` s earlier."""
    fps = frames.fps
    hold, ramp_len, delay = round(2 * fps), round(seconds * fps), round(lag * fps)
    ramp_at = switch + hold
    if length < ramp_frames(fps, switch, seconds):
        raise MotionManifoldError(f"ramps need {ramp_frames(fps, switch, seconds)} frames, got {length}")
    jobs = [(s, a, b) for s in starts for a, b in pairs]
    schedules = [
        [
            ControlSegment(switch, hold, speed=SpeedTarget.hold(a)),
            ControlSegment(ramp_at, None, speed=SpeedTarget(a, b, ramp_len)),
        ]
        for _, a, b in jobs
    ]
    played = synth([s for s, _, _ in jobs], schedules, length)
    out = []
    for i, (s, a, b) in enumerate(jobs):
        motion = frames.decode(played.poses[i])
        achieved = centred_speed(motion, round(fps))
        command = np.full(length, np.nan)
        command[switch:ramp_at] = a
        k = np.arange(ramp_at, length)
        command[ramp_at:] = a + (b - a) * np.minimum((k - ramp_at) / ramp_len, 1.0)
        span = np.arange(ramp_at + delay, ramp_at + ramp_len + round(fps))
        err = achieved[span] - command[span - delay]
        now = achieved[span] - command[span]
        rms, rms_now = (float(np.sqrt(np.nanmean(e**2))) for e in (err, now))
        out.append(Ramp(label(s), a, b, rms, command, achieved, rms_now))
    return out


def label(start: Start) -> str:
    if start.trial is not None:
        return f"{start.trial}@{start.phase:g}"
    return ",".join(f"{v:g}" for v in start.point or ())


@dataclass(frozen=True)
class SpeedExperimentConfig:
    """The held speeds and ramps of the issue's measure: every ``step`` m/s from the first multiple
    of it above the slowest trial to the last one a step below the fastest (0.95-1.85 on subject 07),
    from the slowest and the fastest trial, held from ``switch``; the ramps between 1.0 and 1.8 m/s
    (clamped into the trials' range) over 4 s."""

    step: float = 0.05
    frames: int = 1500
    switch: int = 300
    tail: int = 600
    phase: float = 0.3

    def commands(self, low: float, high: float) -> list[float]:
        first = np.ceil(low / self.step - 1e-9) * self.step
        last = np.floor((high - self.step) / self.step + 1e-9) * self.step
        return [round(float(v), 4) for v in np.arange(first, last + self.step / 2, self.step)]


@dataclass(frozen=True)
class SpeedSummary:
    commands: int  # syntheses (commands x starts)
    mean_abs_error: float  # m/s, of the tail's mean speed against the command
    max_abs_error: float
    within_005: float  # share within 0.05 m/s
    settled_90: float  # share settled to 0.1 m/s within 90 frames (1.5 s)
    median_settling: float  # frames (inf: most never settle)
    gait_within_10: float  # share with stride and cadence within 10% of the real relation
    skating: float  # mean foot skating of the tails
    jerk: float  # mean joint jerk of the tails (m/s^3)
    off_manifold: int  # frames, all syntheses
    ramp_rms: float  # m/s, the worst of the ramps
    skating_locked: float = float("nan")  # the same as skating, with the feet locked (footlock)

    def as_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in vars(self).items()}


def speed_experiment(
    frames: PoseFrames,
    real: RealGait,
    synth: Synthesizer,
    speeds: tuple[float, float],
    cfg: SpeedExperimentConfig,
    trials: tuple[str, str] | None = None,
) -> SpeedSummary:
    """Held speeds and ramps of one controller, summarized (benchmarks/bench_speed.py prints the
    per-command rows); ``speeds``: the range of the trials speed control blends (slowest,
    fastest); ``trials``: the two starts (default: the slowest and the fastest trial)."""
    names = frames.names
    first, last = trials if trials is not None else (names[0], names[-1])
    starts = [Start(first, cfg.phase), Start(last, cfg.phase)]
    lo, hi = speeds
    if not cfg.commands(lo, hi):
        raise MotionManifoldError(
            f"speed experiment: no command every {cfg.step:g} m/s fits inside the trials' "
            f"{lo:.2f}-{hi:.2f} m/s"
        )
    held = held_speeds(frames, real, synth, starts, cfg.commands(lo, hi), cfg.frames, cfg.switch, cfg.tail)
    err = np.array([h.error for h in held])
    settle = np.array([np.inf if h.settling is None else h.settling for h in held], dtype=np.float64)
    a, b = float(np.clip(1.0, lo, hi)), float(np.clip(1.8, lo, hi))
    length = max(cfg.frames, ramp_frames(frames.fps, cfg.switch))
    rms = [r.rms for r in ramps(frames, synth, starts, [(a, b), (b, a)], length, cfg.switch)]
    return SpeedSummary(
        commands=len(held),
        mean_abs_error=float(np.abs(err).mean()),
        max_abs_error=float(np.abs(err).max()),
        within_005=float(np.mean(np.abs(err) <= 0.05)),
        settled_90=float(np.mean(settle <= 90)),
        median_settling=float(np.median(settle)),
        gait_within_10=float(np.mean([h.stride_error <= 0.1 and h.cadence_error <= 0.1 for h in held])),
        skating=float(np.mean([h.gait.skating for h in held])),
        jerk=float(np.mean([h.jerk for h in held])),
        off_manifold=int(sum(h.off_manifold for h in held)),
        ramp_rms=float(max(rms)),
        skating_locked=float(np.mean([h.skating_locked for h in held])),
    )
