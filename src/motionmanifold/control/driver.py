"""B characters, each under its own command, one frame per step: what turns a command (follow a
trial's track, steer to a latent point, walk at a speed, or default control) into the control
states of the :class:`Controller`'s next step.

- A track (a training trial or a motion file added as a target) gives the window of the recipe's
  rule (see :mod:`.synthesis`); with ``track_gain`` each new state is also pulled that fraction of
  the way to the track's next row.
- A point is that latent point repeated n times.
- A speed (:mod:`.speed`) blends the windows of the two training trials that bracket the
  governor's blend speed, each aligned to its row nearest the character's state (the tracking
  recipe's rule, under either recipe).
- A heading (:mod:`.heading`) turns with the turning rows of a trial that turns to that side, then
  walks straight at the commanded speed (the speed blend) once the heading is reached.
- None is default control, the character's own n latest states (Algorithm 1 line 4); with
  ``default="hold"`` it is instead the last trial followed (at first the start trial) or the last
  speed commanded, held: a point command leaves what is held as it was.

:func:`.synthesis.synthesize` drives it from a schedule; the public API (``motionmanifold.api``)
drives it one command at a time.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch
from numpy.typing import NDArray

from ..dynamics.tracking import pair_lag
from ..errors import MotionManifoldError
from ..features.pose import FORWARD, LATERAL, YAW_RATE
from .cadence import PhaseMeter, StrideRates, cadence_update
from .confidence import confine, confine_for
from .context import SynthesisContext
from .controller import ControlContext, Controller, Frame
from .gate import JointGate, PoseGate, gate_for, joint_gate_for
from .heading import HeadingConfig, HeadingTarget, steer, wrap, wrapped_degrees
from .pace import DataPace, pace_factor, predicted_steps
from .speed import (
    LatentSpan,
    SpeedConfig,
    SpeedGovernor,
    SpeedTarget,
    WalkedSpeed,
    span_moved,
    warp_rate,
)
from .styles import STOP, STRAIGHT, TURN, VEER, nearest_in_speed, of_kind

Array = NDArray[np.float64]
ROOT_MOTION = (FORWARD, LATERAL, YAW_RATE)  # the pose columns that move the root
# a warped character further than this from the speed its warp aims at (m/s, its walked speed:
# the command, the followed trial's) is on its way to a new gait: the cadence governor leaves it
# DYN's pace (a slowed cycle reaches the new gait's place on the manifold later), and its factor
# starts afresh on arrival
CADENCE_SETTLED = 0.1
# a character whose state moved less than this share of what the training trials' moves in
# SPAN seconds (median) stands frozen, or jitters on the spot: it does not walk a gait
FROZEN, SPAN = 0.25, 0.25


@dataclass(frozen=True)
class TrackCommand:
    track: int  # index into SynthesisContext.track_names
    label: str


@dataclass(frozen=True)
class PointCommand:
    point: tuple[float, ...]
    label: str


@dataclass(frozen=True)
class SpeedCommand:
    target: SpeedTarget
    label: str


@dataclass(frozen=True)
class HeadingCommand:
    target: HeadingTarget
    label: str


@dataclass(frozen=True)
class StopCommand:
    """Come to a stop as the stopping trial nearest the character's speed does, and stand."""

    label: str = field(default="stop", compare=False)


Command = TrackCommand | PointCommand | SpeedCommand | HeadingCommand | StopCommand | None


def _shifted(frame: Frame, chars: NDArray[np.int64], offset: Array) -> Frame:
    """``frame`` with ``offset`` (len(chars), D) added to the poses of characters ``chars``."""
    if chars.size == 0:
        return frame
    pose = frame.pose.clone()
    at = torch.as_tensor(chars, device=pose.device)
    pose[at] += torch.as_tensor(offset, device=pose.device, dtype=pose.dtype)
    return Frame(frame.latent, pose)


def _speed_target(cmd: Command) -> SpeedTarget | None:
    """The speed a command commands (a speed command's, a heading command's if it has one)."""
    if isinstance(cmd, SpeedCommand):
        return cmd.target
    if isinstance(cmd, HeadingCommand):
        return cmd.target.speed
    return None


class Driver:
    # per-character state arrays (B,) that take and extend carry as they are
    _PER_CHARACTER = (
        "heading",
        "yaw_rate",
        "goal",
        "turning",
        "_cruise",
        "_turn_row",
        "_stall",
        "_stalled",
        "_stall_row",
        "_lead",
        "stride",
        "kept_speed",
        "own_step",
        "cadence_log",
        "_warped",
        "confined",
        "_pose_offset",
        "_pose_weight",
        "_snap_offset",
        "_snap_age",
        "gated",
    )

    def __init__(
        self,
        ctx: SynthesisContext,
        history: torch.Tensor,
        reset_every: int = 0,
        track_gain: float = 0.0,
        speed: SpeedConfig | None = None,
        precision: str = "float64",
        compile: bool = False,
        default: str = "own",
        start_tracks: Sequence[int | None] | None = None,
        heading: HeadingConfig | None = None,
        headings: Sequence[float] | None = None,
        confine: float | None = None,
        pose_gate: float | None = None,
        joint_gate: float | None = None,
    ) -> None:
        """``history`` (B, n, d): each character's n latest latent states. ``default``: what None
        means, "own" or "hold" (see the module); ``start_tracks`` (B,): the track each character
        starts in (None for a latent-point start), what "hold" holds before any command;
        ``headings`` (B,): the characters' start headings (radians, default 0), what absolute
        heading commands are measured against. ``confine``: each new state whose GP variance is
        above this fraction of the prior variance is moved back towards the nearest training
        latent until it is not (see :mod:`.confidence`; 0 is off, None the recipe's default:
        0.45 under the tracking recipe, off under the paper's). ``pose_gate``: each part of the
        shown body moves at most this multiple of the training frames' change from one frame to
        the next (see :mod:`.gate`; 0 is off, None the recipe's default: 1 under the tracking
        recipe, off under the paper's). ``joint_gate``: no joint of the shown body moves further
        in a frame, relative to the root, than this multiple of the training frames' largest
        move (their 99.9th percentile; 0 is off, None the recipe's default: 1 under the tracking
        recipe, off under the paper's)."""
        if not 0.0 <= track_gain <= 1.0:
            raise MotionManifoldError(f"track gain must be in [0, 1], got {track_gain}")
        if default not in ("own", "hold"):
            raise MotionManifoldError(f"default must be 'own' or 'hold', got {default!r}")
        self.ctx = ctx
        self.controller = Controller(ctx.model, ctx.latent.decoder, history, reset_every, precision, compile)
        B = self.controller.batch
        self.track_gain = track_gain
        self.speed = SpeedConfig() if speed is None else speed
        self.commands: list[Command] = [None] * B
        self._since = np.zeros(B, dtype=np.int64)  # steps since each character's command began
        self._rows = np.zeros(B, dtype=np.int64)  # last row of each track window
        self._track_before = np.full(B, -1, dtype=np.int64)  # the track followed at the last step
        self._points: dict[int, ControlContext] = {}
        stats = ctx.latent.frames.stats
        self._forward = (float(stats.mean[FORWARD]), float(stats.std[FORWARD]))
        # what _warp_root scales the root-motion columns by, made once (it runs every step)
        cols = list(ROOT_MOTION)
        self._root_cols = torch.as_tensor(cols, device=ctx.device)
        self._root_shift = torch.as_tensor(stats.mean[cols] / stats.std[cols], device=ctx.device)
        self._governor: SpeedGovernor | None = None
        self.walked = WalkedSpeed(B, max(1, round(self.speed.window * ctx.latent.frames.fps)))
        # the same in the network's own time (unwarped; SpeedConfig.warp), what the warp rates by
        fps = ctx.latent.frames.fps
        self.net_walked = WalkedSpeed(B, max(1, round(self.speed.warp_window * fps)))
        self.rate = np.ones(B)  # each character's warp rate at the last step (1: not warped)
        # each character's SpeedConfig.top_stride factor on its root's horizontal steps (1: none)
        self.stride = np.ones(B)
        # how far each character's state moved over the last quarter second, against how far the
        # training trials' does: a frozen one is not warped (its glide would be played at the
        # commanded speed)
        span = max(1, round(SPAN * fps))
        self.span = LatentSpan(torch.as_tensor(history).double().cpu().numpy(), span)
        self._span_data = span_moved(ctx.latent.X, ctx.latent.frames.bounds, span)
        # SpeedConfig.trail in frames: the span keeps that far back, a track row's window as far
        self.trail_lag = min(pair_lag(self.speed.trail, fps, ctx.n), span)
        # SpeedConfig.pace: the data's step lengths, and the length of DYN's own step at each
        # character's last step (NaN: not known yet), what a warped step is rescaled by
        self._pace = DataPace(ctx.latent.X, ctx.latent.frames.bounds) if self.speed.pace > 0 else None
        self.own_step = np.full(B, np.nan)
        # SpeedConfig.cadence: each character's stride rate, the trials' rate at each speed, and
        # the log of the factor its warped step is rescaled by (0: DYN's step)
        self._meter: PhaseMeter | None = None
        self._strides: StrideRates | None = None
        self.cadence_log = np.zeros(B)
        self._warped = np.zeros(B, dtype=bool)  # warped at this step (what the governor updates)
        if self.speed.cadence > 0:
            X = ctx.latent.X
            self._meter = PhaseMeter(
                X,
                ctx.phases.phase[: len(X)],
                history[:, -1].double().cpu().numpy(),
                max(2, round(self.speed.cadence_window * fps)),
            )
            sm = ctx.speeds
            self._strides = StrideRates(sm.speeds, [ctx.phases.periods[t] for t in sm.tracks])
        self.heading_cfg = HeadingConfig() if heading is None else heading
        self._yaw = (float(stats.mean[YAW_RATE]), float(stats.std[YAW_RATE]))
        self.heading = np.zeros(B) if headings is None else np.asarray(headings, dtype=np.float64).copy()
        if self.heading.shape != (B,):
            raise MotionManifoldError(f"headings must be one per character ({B}), got {self.heading.shape}")
        self.yaw_rate = np.zeros(B)  # each character's yaw rate (rad/s), smoothed (HeadingConfig.smooth)
        self.goal = np.full(B, np.nan)  # the goal heading of a heading command (radians), NaN: none
        self.turning = np.full(B, -1, dtype=np.int64)  # the trial it turns (or stops) with, -1: none
        self._turn_row = np.full(B, -1, dtype=np.int64)  # the last row of its turn window, -1: none yet
        self._stall = np.zeros(B, dtype=np.int64)  # steps that row has not moved on
        self._stalled = np.zeros(B, dtype=np.int64)  # steps a speed-commanded gait has been stalled
        # the row a character stalled on a turning trial's track was last pulled to, -1: none
        self._stall_row = np.full(B, -1, dtype=np.int64)
        # HeadingConfig.data_pose and data_yaw: the training frames' poses (standardized), and
        # each character's offset of the recorded pose from the GP mean's at the row it last
        # followed, with the weight it is added at (1 on the rows, fading to 0 after them)
        self._data_pose = torch.as_tensor(ctx.latent.frames.Y)
        self._pose_offset = np.zeros((B, self._data_pose.shape[1]))
        self._pose_weight = np.zeros(B)
        # HeadingConfig.inertia: each character's pose jump on entering a turn, veer or stop window
        # (the last pose shown minus the new one, body columns), and the steps since (inf: none)
        self._snap_offset = np.zeros((B, self._data_pose.shape[1]))
        self._snap_age = np.full(B, np.inf)
        self._body = torch.as_tensor(ctx.body_columns)
        self._cruise = np.full(B, np.nan)  # a heading command's speed when it commands none
        # the trial a speed-commanded character followed at the last step (the heavier-weighted of
        # the two it blends; "nearest" and the gap rule follow it alone), -1: none
        self._lead = np.full(B, -1, dtype=np.int64)
        # the governor's blend speed at the last step (NaN for characters not under a speed command)
        self.blend_speed = np.full(B, np.nan)
        self.default = default
        confine = confine_for(confine, ctx.recipe)
        if not (math.isfinite(confine) and 0.0 <= confine <= 1.0):
            raise MotionManifoldError(f"confine must be in [0, 1] (0: off), got {confine}")
        # the largest GP variance a new state keeps (0: no bound; a decoder without confidence,
        # PCA's, has none to bound)
        self.confine_limit = confine * ctx.prior_variance if ctx.prior_variance > 0 else 0.0
        self.confined = np.zeros(B, dtype=bool)  # whose state was confined at the last step
        gate = gate_for(pose_gate, ctx.recipe)
        if not (math.isfinite(gate) and gate >= 0.0):
            raise MotionManifoldError(f"pose gate must be a number >= 0 (0: off), got {gate}")
        self.pose_gate = gate
        self._gate = None if gate == 0 else PoseGate(ctx.gate_groups, gate * ctx.gate_limits, ctx.device)
        self.gated = np.zeros(B, dtype=bool)  # whose shown pose the gate held back at the last step
        joints = joint_gate_for(joint_gate, ctx.recipe)
        if not (math.isfinite(joints) and joints >= 0.0):
            raise MotionManifoldError(f"joint gate must be a number >= 0 (0: off), got {joints}")
        self.joint_gate = float(joints)
        self._joint_gate = None
        if joints > 0:
            self._joint_gate = JointGate(ctx.body, joints * ctx.joint_limit, ctx.body_columns)
        self._last_joints: torch.Tensor | None = None  # the joints of _last_pose (the joint gate's)
        self._held: list[Command] = [None] * B  # what None stands for under "hold"
        # the speed of the gait each character last followed (its start trial's, a trial's, a
        # speed command's final one), what SpeedConfig.own_warp keeps under default control; NaN:
        # none (a latent-point start or target, a stop)
        self.kept_speed = np.full(B, np.nan)
        for b, t in enumerate(start_tracks or ()):
            if t is not None:
                self._held[b] = self._hold_of(TrackCommand(t, ""), b)
                self.kept_speed[b] = self._track_speed(t)
        if default == "hold":
            for b in range(B):
                self.command(b, None)
        self.net_walked.observe(self._forward_speed(self.controller.pose))
        self._observe(self.controller.pose, first=True)
        # the pose each character was last shown in (kept under HeadingConfig.inertia and the gate)
        self._last_pose = self.controller.pose.clone()

    @property
    def batch(self) -> int:
        return self.controller.batch

    @property
    def governor(self) -> SpeedGovernor:
        if self._governor is None:  # the trials' speed map is built on first use
            self._governor = SpeedGovernor(
                self.batch, self.ctx.latent.frames.fps, self.speed, self.ctx.speeds
            )
        return self._governor

    def take(self, index: Sequence[int]) -> Driver:
        """A driver of these characters (in this order), their commands and state copied, sharing
        the context: with :meth:`extend`, what lets a batch gain and lose characters."""
        idx = np.asarray(index, dtype=np.int64).reshape(-1)
        if idx.size and (idx.min() < 0 or idx.max() >= self.batch):
            raise MotionManifoldError(f"no character {idx.tolist()} in a batch of {self.batch}")
        out = copy.copy(self)
        out.controller = self.controller.take(idx.tolist())
        out.commands = [self.commands[i] for i in idx]
        out._held = [self._held[i] for i in idx]
        out._since, out._rows = self._since[idx].copy(), self._rows[idx].copy()
        out._track_before, out.blend_speed = self._track_before[idx].copy(), self.blend_speed[idx].copy()
        for name in self._PER_CHARACTER:
            setattr(out, name, getattr(self, name)[idx].copy())
        out._meter = None if self._meter is None else self._meter.take(idx)
        out._last_pose = self._last_pose[torch.as_tensor(idx, device=self._last_pose.device)].clone()
        out._last_joints = None  # made again from _last_pose at the next step
        where = {int(b): i for i, b in enumerate(idx)}
        out._points = {where[b]: pk for b, pk in self._points.items() if b in where}
        out.walked, out.net_walked = self.walked.take(idx), self.net_walked.take(idx)
        out.rate, out.span = self.rate[idx].copy(), self.span.take(idx)
        out._governor = None if self._governor is None else self._governor.take(idx)
        return out

    def _settings(self) -> tuple[object, ...]:
        """What two drivers must share for one to extend the other."""
        return (
            self.speed,
            self.default,
            self.track_gain,
            self.heading_cfg,
            self.confine_limit,
            self.pose_gate,
            self.joint_gate,
        )

    def extend(self, other: Driver) -> None:
        """Append ``other``'s characters (their commands and state) to this batch."""
        if other.ctx is not self.ctx:
            raise MotionManifoldError("extend: the drivers control different runs")
        if other._settings() != self._settings():
            raise MotionManifoldError(
                "extend: the drivers have different speed, default, track, confine or gate settings"
            )
        B = self.batch
        if self._governor is not None or other._governor is not None:
            self.governor.extend(other.governor)  # both made on demand, then joined
        self.controller.extend(other.controller)
        self.commands += other.commands
        self._held += other._held
        self._since = np.concatenate([self._since, other._since])
        self._rows = np.concatenate([self._rows, other._rows])
        self._track_before = np.concatenate([self._track_before, other._track_before])
        self.blend_speed = np.concatenate([self.blend_speed, other.blend_speed])
        for name in self._PER_CHARACTER:
            setattr(self, name, np.concatenate([getattr(self, name), getattr(other, name)]))
        self._points.update({B + b: pk for b, pk in other._points.items()})
        self._last_pose = torch.cat([self._last_pose, other._last_pose.to(self._last_pose)])
        self._last_joints = None
        self.walked.extend(other.walked)
        self.net_walked.extend(other.net_walked)
        self.rate = np.concatenate([self.rate, other.rate])
        self.span.extend(other.span)
        if self._meter is not None and other._meter is not None:
            self._meter.extend(other._meter)

    def walked_speed(self) -> Array:
        """Each character's forward speed over the trailing window (m/s, SpeedConfig.window)."""
        return self.walked.mean().copy()

    def commanded_speed(self, b: int) -> float:
        """Character b's commanded speed now (m/s), NaN if it is not under a speed command."""
        cmd = self.commands[b]
        if isinstance(cmd, SpeedCommand):
            return cmd.target.at(int(self._since[b]))
        if isinstance(cmd, HeadingCommand):
            speed = cmd.target.speed
            return float(self._cruise[b]) if speed is None else speed.at(int(self._since[b]))
        if isinstance(cmd, StopCommand):
            return 0.0
        return float("nan")

    def commanded_speeds(self) -> Array:
        """(B,) every character's commanded speed now, NaN where it is not under a speed command."""
        return np.asarray([self.commanded_speed(b) for b in range(self.batch)], dtype=np.float64)

    def command(self, b: int, cmd: Command) -> None:
        """Character b's command from the next step on (an equal command continues the current
        one); None is default control, which under "hold" is what is held."""
        if not 0 <= b < self.batch:
            raise MotionManifoldError(f"no character {b} (the batch has {self.batch})")
        if cmd is None and self.default == "hold":
            cmd = self._held[b]
        kept = self._keeping_heading(cmd, b)
        if kept is not cmd and kept is self.commands[b]:
            return  # the speed it already walks at, keeping a heading (or turning): it carries on
        cmd = kept
        old = self.commands[b]
        # an equal command continues the current one, but a ramp or a turn given again starts again
        again = isinstance(cmd, SpeedCommand) and cmd.target.ramp
        again |= isinstance(cmd, HeadingCommand) and (
            cmd.target.turn is not None or (cmd.target.speed is not None and cmd.target.speed.ramp > 0)
        )
        if cmd == old and not again:
            return
        if isinstance(cmd, TrackCommand) and not 0 <= cmd.track < len(self.ctx.track_names):
            raise MotionManifoldError(f"no control track {cmd.track}")
        if isinstance(cmd, PointCommand) and len(cmd.point) != self.ctx.latent.dim:
            raise MotionManifoldError(
                f"a latent point needs {self.ctx.latent.dim} values, got {len(cmd.point)}"
            )
        speed = _speed_target(cmd)
        if isinstance(cmd, StopCommand) and not of_kind(self.ctx.styles, (STOP,)):
            raise MotionManifoldError(
                f"{cmd.label}: no training trial stops, so there is no stop to follow "
                "(e.g. CMU subject 16 has four)"
            )
        if isinstance(cmd, HeadingCommand):
            self._check_turns(cmd)
        if speed is not None:
            for v in {speed.start, speed.end}:
                self.ctx.speeds.check(v, cmd.label if cmd else "", self.speed.extrapolate)
        fresh = isinstance(cmd, SpeedCommand | HeadingCommand) and not isinstance(
            old, SpeedCommand | HeadingCommand
        )
        if fresh or speed is not None:
            # the governor's integral starts afresh after other control, or on a change of gait
            # a ramp it replaces took the integral as far as its speed now
            was = _speed_target(old)
            reached = self.commanded_speed(b) if was is not None and was.ramp > 0 else np.nan
            if speed is None:
                self.governor.command(b, np.nan, np.nan, fresh)
            else:
                self.governor.command(b, speed.at(0), speed.end, fresh, reached)
        if fresh:
            self._lead[b] = -1
            self._stalled[b] = 0  # a stall under an earlier speed command is not this one's
        if isinstance(cmd, HeadingCommand):
            if speed is None:  # the speed walked now, within the range speed control can hold
                walked = float(self.walked.mean()[b])
                lo, hi = self.ctx.speeds.low, self.ctx.speeds.high
                self._cruise[b] = min(max(walked if np.isfinite(walked) else lo, lo), hi)
            self.goal[b] = cmd.target.goal(float(self.heading[b]))
        else:
            self.goal[b] = np.nan
        self.turning[b] = -1
        self._turn_row[b] = -1
        self._stall_row[b] = -1  # a row of the track it followed: not this command's
        if isinstance(cmd, TrackCommand | SpeedCommand | HeadingCommand | StopCommand):
            self._held[b] = self._hold_of(cmd, b)
        if cmd is not None:
            self.kept_speed[b] = self._kept_speed_of(cmd, b)
        self.commands[b] = cmd
        self._since[b] = 0
        self._points.pop(b, None)

    def _check_turns(self, cmd: HeadingCommand) -> None:
        """Refuse a heading command when no training trial turns at all (subject 07)."""
        if not of_kind(self.ctx.styles, (TURN, VEER)):
            raise MotionManifoldError(
                f"{cmd.label}: no training trial turns or veers, so there is no turn to follow "
                "(heading control needs turning trials, e.g. CMU subject 16)"
            )

    def _keeps_heading(self) -> bool:
        return self.heading_cfg.keep and bool(of_kind(self.ctx.styles, (TURN, VEER)))

    @staticmethod
    def _degrees(angle: float) -> float:
        """A heading (radians) as a command states it: degrees wrapped to [-180, 180), rounded."""
        return round(float(wrapped_degrees(np.asarray(angle))), 6)

    def _window_end(self, k: int) -> int:
        """The last row of trial k a turn (or stop) window may end at: the last with a successor."""
        return int(self.ctx.phases.bounds[k + 1]) - 2

    def _keeping_heading(self, cmd: Command, b: int) -> Command:
        """With HeadingConfig.keep, on data with turning trials, a speed command as a heading
        command: that speed towards the heading the character has when it starts (a plain speed
        blend drifts off its direction: on subject 16 by 160-540 degrees a minute at a walk)."""
        if not (isinstance(cmd, SpeedCommand) and self._keeps_heading()):
            return cmd
        now = self.commands[b]
        if isinstance(now, HeadingCommand) and now.target.speed == cmd.target and not cmd.target.ramp:
            return now  # the same speed again: it keeps the heading it keeps
        return HeadingCommand(HeadingTarget(cmd.target, heading=self._degrees(self.heading[b])), cmd.label)

    def _hold_of(self, cmd: TrackCommand | SpeedCommand | HeadingCommand | StopCommand, b: int) -> Command:
        """What "hold" keeps after ``cmd``: its track, its (final) speed, or its speed and its goal
        heading (absolute). With HeadingConfig.keep, on data with turning trials, a straight trial
        is held as its speed and the heading the character has then (see _keeping_heading)."""
        if isinstance(cmd, TrackCommand):
            style = self.ctx.styles[cmd.track] if cmd.track < len(self.ctx.styles) else None
            if style is not None and style.kind == STRAIGHT and self._keeps_heading():
                lo, hi = self.ctx.speeds.low, self.ctx.speeds.high
                held = SpeedTarget.hold(min(max(style.speed, lo), hi))
                target = HeadingTarget(held, heading=self._degrees(self.heading[b]))
                return HeadingCommand(target, f"hold {self.ctx.track_names[cmd.track]}")
            return TrackCommand(cmd.track, f"hold {self.ctx.track_names[cmd.track]}")
        if isinstance(cmd, StopCommand):
            return StopCommand("hold stop")
        if isinstance(cmd, SpeedCommand):
            end = SpeedTarget.hold(cmd.target.end)
            return SpeedCommand(end, f"hold {end.spec}")
        v = cmd.target.speed
        speed = None if v is None else SpeedTarget.hold(v.end)
        goal = self._degrees(self.goal[b])
        target = HeadingTarget(speed, heading=goal)
        return HeadingCommand(target, f"hold {target.spec}")

    def _track_speed(self, track: int) -> float:
        """A trial's (or file target's) speed, NaN for a stop trial: a gait's speed to keep."""
        styles = self.ctx.styles
        if track < len(styles) and styles[track].kind == STOP:
            return float("nan")
        return float(self.ctx.track_speeds[track])

    def _kept_speed_of(self, cmd: Command, b: int) -> float:
        """The speed of the gait ``cmd`` (not None) leaves character b in (see kept_speed)."""
        if isinstance(cmd, TrackCommand):
            return self._track_speed(cmd.track)
        if isinstance(cmd, SpeedCommand):
            return float(cmd.target.end)
        if isinstance(cmd, HeadingCommand):
            speed = cmd.target.speed
            return float(self._cruise[b]) if speed is None else float(speed.end)
        return float("nan")  # a stop, a latent point

    def label(self, b: int) -> str:
        """What character b follows now ("" for default control)."""
        cmd = self.commands[b]
        return "" if cmd is None else cmd.label

    def step(self) -> Frame:
        ctx, n, B = self.ctx, self.ctx.n, self.batch
        x = self.controller.x
        kinds = [type(c) for c in self.commands]
        turning_before = self.turning.copy()
        on_track = [b for b, k in enumerate(kinds) if k is TrackCommand]
        on_point = [b for b, k in enumerate(kinds) if k is PointCommand]
        on_turn, on_cruise = self._steer([b for b, k in enumerate(kinds) if k is HeadingCommand])
        on_turn += self._stops([b for b, k in enumerate(kinds) if k is StopCommand])
        on_speed = [b for b, k in enumerate(kinds) if k is SpeedCommand] + on_cruise
        target: ControlContext | None = None
        mask: torch.Tensor | None = None
        pull: tuple[torch.Tensor, torch.Tensor] | None = None
        others = np.setdiff1d(np.arange(B), on_speed)
        self.blend_speed[others], self.rate[others], self.stride[others] = np.nan, 1.0, 1.0
        track = np.full(B, -1, dtype=np.int64)
        standing: list[int] = []  # stopped characters that stand (their stop trial has ended)
        for b in on_track:
            track[b] = self._track_of(b)
        # the warp plays a walking character's gait, not a frozen one's glide
        walking = self.span.moved() >= FROZEN * self._span_data
        if on_track or on_point or on_speed or on_turn:
            idx = np.zeros((B, n), dtype=np.int64)
            if on_track:
                self._rows[on_track] = self._track_rows(x, on_track, track)
                rows = torch.as_tensor(self._rows[on_track], device=ctx.device)
                idx[on_track] = ctx.tracks.history[rows].cpu().numpy()
            if on_turn:
                turn_rows = self._turn_rows(x, on_turn)
                self._rows[on_turn] = turn_rows
                idx[on_turn] = ctx.tracks.history[torch.as_tensor(turn_rows, device=ctx.device)].cpu().numpy()
            it = torch.as_tensor(idx, device=ctx.device)
            states, projected = ctx.track_X[it], ctx.projected[it]
            for b in on_point:
                pk = self._point_context(b)
                states[b], projected[b] = pk.states, pk.projected
            sp = self.speed
            speed_pull = bool(on_speed) and max(sp.pull, sp.top_pull, sp.warp, sp.stall_pull) > 0
            track_pull = bool(on_track) and self.track_gain > 0
            turn_pull = bool(on_turn) and max(self.heading_cfg.pull, self.heading_cfg.veer_pull) > 0
            # the paper's recipe follows a track as the paper does (its reproduction stays the paper's)
            track_warp = bool(on_track) and self.speed.track_warp > 0 and not track_pull
            track_warp &= ctx.recipe == "tracking"
            gains = np.zeros(B)
            pulled = speed_pull or track_pull or turn_pull or track_warp
            goals = torch.zeros_like(x) if pulled else x
            if on_speed:
                c = np.asarray(on_speed, dtype=np.int64)
                sc, next_states, speed_gains, rate = self._speed_states(x, c, walking[c])
                states[c], projected[c] = sc.states, sc.projected
                if speed_pull:
                    gains[c], goals[c] = speed_gains, next_states
                    warped = rate != 1.0  # the others keep their speed pull (or none)
                    top = aim = None
                    if self._pace is not None or self._meter is not None:
                        # their commands, read once: what the top rule and the cadence aim at
                        aim = np.asarray([self.commanded_speed(int(b)) for b in c[warped]], dtype=np.float64)
                        top = self._short_at_top(c[warped], rate[warped], aim)
                    self._warp_pull(x, c[warped], rate[warped], gains, goals, top, aim)
                self.rate[c] = rate
            target = ControlContext(states, projected)
            if track_pull:
                gains[on_track] = self.track_gain
                goals[on_track] = self._track_goals(track)[on_track]
            if track_warp:
                chars = np.asarray(on_track, dtype=np.int64)
                self._warp_tracks(x, chars, track, walking[chars], gains, goals)
            if turn_pull:
                # the successor of each turn window's last row (it has one: see _turn_rows)
                nxt = torch.as_tensor(self._rows[on_turn] + 1, device=ctx.device)
                gains[on_turn] = [self._turn_pull(int(t)) for t in self.turning[on_turn]]
                goals[torch.as_tensor(on_turn, device=ctx.device)] = ctx.track_X[nxt]
                # a stop that has reached its trial's end stands: its state is held at the last frame
                standing += [
                    b
                    for b in on_turn
                    if isinstance(self.commands[b], StopCommand)
                    and self._rows[b] >= self._window_end(int(self.turning[b]))
                ]
                gains[standing] = 1.0
            if pulled:
                pull = (goals, torch.as_tensor(gains, device=ctx.device))
            if len(on_track) + len(on_point) + len(on_speed) + len(on_turn) < B:
                on = np.zeros(B, dtype=bool)
                on[on_track + on_point + on_speed + on_turn] = True
                mask = torch.as_tensor(on, device=ctx.device)
        pull = self._warp_own(x, walking, pull)
        before = x.double().cpu().numpy() if self._pace is not None else None
        frame = self.controller.step(target, mask, pull)
        if self.confine_limit > 0:
            frame = self._confine(frame)
        after = frame.latent.double().cpu().numpy()  # what the span and the pace read
        if before is not None:
            goals_, gains_ = (None, None) if pull is None else (p.double().cpu().numpy() for p in pull)
            self.own_step = predicted_steps(before, after, goals_, gains_, self.own_step)
        # the span is read by the warps and the stall pull (frozen or not) and by the pair alignment
        speed = self.speed
        trail = "trail" in (speed.align, speed.track_align)
        if max(speed.warp, speed.track_warp, speed.stall_pull, speed.own_warp) > 0 or trail:
            self.span.observe(after)
        if self._meter is not None:
            self._govern_cadence(after)
        if self.heading_cfg.data_pose:
            frame = self._turn_pose(frame, on_turn)
        if standing:
            frame = self._stand(frame, standing)
        if on_turn and self.heading_cfg.data_yaw:
            frame = self._turn_yaw(frame, on_turn)
        if self.heading_cfg.inertia > 0:
            frame = self._settle(frame, on_turn, turning_before)
        self.gated[:] = False
        if self._gate is not None:
            pose, held = self._gate.apply(self._last_pose, frame.pose)
            self.gated[:] = held.cpu().numpy()
            frame = Frame(frame.latent, pose)
        if self._joint_gate is not None:
            if self._last_joints is None:
                self._last_joints = self.ctx.body.positions(self._last_pose)
            pose, held, self._last_joints = self._joint_gate.apply(
                self._last_pose, self._last_joints, frame.pose
            )
            self.gated[:] |= held.cpu().numpy()
            frame = Frame(frame.latent, pose)
        if self.heading_cfg.inertia > 0 or self._gate is not None or self._joint_gate is not None:
            self._last_pose = frame.pose.clone()
        self.net_walked.observe(self._forward_speed(frame.pose))
        if (self.rate != 1.0).any() or (self.stride != 1.0).any():
            frame = self._warp_root(frame)
        self._observe(frame.pose)
        self._since += 1
        self._track_before = track
        return frame

    def _confine(self, frame: Frame) -> Frame:
        """The step's new states held within the variance limit (SynthesisConfig.confine): those
        beyond it are moved towards the training latents, their poses decoded again."""
        ctx = self.ctx
        decoder = ctx.latent.decoder
        x, moved = confine(
            decoder.decode_variance,
            frame.latent,
            ctx.X,
            self.confine_limit,
            ctx.kernel_scale,
            # the exact GP decoder's bound (PCA's decoder has none, a sparse one no subset bound)
            screen=getattr(decoder, "may_exceed", None) if getattr(decoder, "screens", False) else None,
        )
        self.confined[:] = False
        if moved.numel() == 0:
            return frame
        self.confined[moved.cpu().numpy()] = True
        self.controller.relocate(moved, x[moved])
        return Frame(self.controller.x, self.controller.pose)

    def _govern_cadence(self, after: Array) -> None:
        """SpeedConfig.cadence: the stride rates after this step, and the integral law for the
        characters warped at it, towards the trials' rate at the speed each walks."""
        assert self._meter is not None and self._strides is not None
        self._meter.observe(after)
        chars = np.flatnonzero(self._warped)
        if chars.size:
            target = self._strides.at(self.walked.mean()[chars])
            gain = self.speed.cadence / self.ctx.latent.frames.fps
            self.cadence_log[chars] = cadence_update(
                self.cadence_log[chars], target, self._meter.rate()[chars], gain
            )
        self._warped[:] = False

    def _stand(self, frame: Frame, standing: list[int]) -> Frame:
        """A standing character's root stands still: its state is held at its stop trial's last
        row, but the GP mean there mixes in the walking frames nearby (it crept on at about 0.2
        m/s), and that trial's last frame itself still drifts (0.03-0.07 m/s in subject 16's four
        stops; under a held pose a drift is a slide, and the foot lock stretched the legs after
        it). Its pose is the GP mean's, or with HeadingConfig.data_pose the last frame's."""
        pose = frame.pose.clone()
        at = torch.as_tensor(standing, device=pose.device).unsqueeze(1)
        pose[at, self._root_cols] = -self._root_shift.to(pose)  # standardized 0 m/s, 0 rad/s
        return Frame(frame.latent, pose)

    def _turn_pull(self, trial: int) -> float:
        """The pull of a turn (or stop) window on trial ``trial``: HeadingConfig.veer_pull for a
        veer, HeadingConfig.pull otherwise."""
        cfg = self.heading_cfg
        return cfg.veer_pull if self.ctx.styles[trial].kind == VEER else cfg.pull

    def _on_rows(self, on_turn: list[int], stops: bool) -> list[int]:
        """The characters of ``on_turn`` whose state this step is their turn trial's next row:
        pulled all the way there (pull 1) and not confined; with ``stops``, a stop's too."""
        kinds = (HeadingCommand, StopCommand) if stops else (HeadingCommand,)
        return [
            b
            for b in on_turn
            if isinstance(self.commands[b], kinds)
            and not self.confined[b]
            and self._turn_pull(int(self.turning[b])) >= 1.0
        ]

    def _turn_pose(self, frame: Frame, on_turn: list[int]) -> Frame:
        """HeadingConfig.data_pose: a character on its turn (or stop) trial's row (see _on_rows)
        takes that row's recorded pose, as an offset from the GP mean's pose that is faded in over
        HeadingConfig.pose_fade and, once it leaves the rows, faded out (the last offset, added
        to the GP mean of where it goes): no jump in or out beyond the GP mean's own. The root's
        yaw rate is left to HeadingConfig.data_yaw."""
        chars = self._on_rows(on_turn, stops=True)
        if not chars and not self._pose_weight.any():
            return frame  # no one on the rows, nor fading out of them
        fade = self.heading_cfg.pose_fade * self.ctx.latent.frames.fps
        step = 1.0 if fade <= 1.0 else 1.0 / fade
        if chars:
            rows = torch.as_tensor(self._rows[chars] + 1)  # where the step pulled the state (see step)
            at = torch.as_tensor(chars, device=frame.pose.device)
            recorded = self._data_pose[rows].to(frame.pose.device, torch.float64)
            self._pose_offset[chars] = (recorded - frame.pose[at].double()).cpu().numpy()
            # the root's yaw is data_yaw's: faded out after the rows, the offset of the last row's
            # recorded yaw turned the character on (9 against 12 of 18 turn durations in range)
            self._pose_offset[chars, YAW_RATE] = 0.0
        on = np.zeros(self.batch, dtype=bool)
        on[chars] = True
        self._pose_weight = np.where(on, self._pose_weight + step, self._pose_weight - step).clip(0.0, 1.0)
        shown = np.flatnonzero(self._pose_weight > 0)
        return _shifted(frame, shown, self._pose_weight[shown, None] * self._pose_offset[shown])

    def _settle(self, frame: Frame, on_turn: list[int], turning_before: NDArray[np.int64]) -> Frame:
        """HeadingConfig.inertia: a character of ``on_turn`` that entered a turn, veer or stop
        window this step (its trial is not the one of ``turning_before``) keeps the pose it was
        last shown in, as an offset from the new pose (body columns; the root's motion is the new
        one's) that decays smoothly to 0 over the inertia time, from the first step on; a later
        entry starts again from the pose then shown. Under a pull below 1 (a veer's) the state
        goes on jumping for some steps, each a share of the gap left: the offset is taken again at
        each step until less than a tenth of the gap is left, on the same decay."""
        pose = frame.pose
        entered = [b for b in on_turn if self.turning[b] != turning_before[b]]
        self._snap_age[entered] = 0.0
        caught = [b for b in on_turn if self._snap_age[b] < self._pulled_in(int(self.turning[b]))]
        if caught:
            at = torch.as_tensor(caught, device=pose.device)
            jump = (self._last_pose[at] - pose[at]).double() * self._body.to(pose.device)
            self._snap_offset[caught] = jump.cpu().numpy()
        steps = self.heading_cfg.inertia * self.ctx.latent.frames.fps
        shown = np.flatnonzero(self._snap_age < steps)
        if shown.size == 0:
            return frame
        s = (self._snap_age[shown] + 1.0) / (steps + 1.0)
        decay = 1.0 - s * s * (3.0 - 2.0 * s)  # 1 -> 0, flat at both ends
        self._snap_age[shown] += 1.0
        return _shifted(frame, shown, decay[:, None] * self._snap_offset[shown])

    def _pulled_in(self, trial: int) -> int:
        """The steps a pull onto ``trial``'s rows takes to leave less than a tenth of the gap
        (1 for a pull of 1; 4 for a veer's 0.5; 0 without a pull)."""
        pull = self._turn_pull(trial)
        if pull <= 0:
            return 0
        return 1 if pull >= 1 else math.ceil(math.log(0.1) / math.log(1.0 - pull))

    def _turn_yaw(self, frame: Frame, on_turn: list[int]) -> Frame:
        """HeadingConfig.data_yaw: a character on a turn (not a stop), pulled all the way to its
        trial's next row (pull 1) and not confined this step, turns as the trial turned there: its
        root's yaw rate is the recorded one of that row (the rest of its pose: data_pose)."""
        chars = self._on_rows(on_turn, stops=False)
        if not chars:
            return frame
        rows = torch.as_tensor(self._rows[chars] + 1)  # where the step pulled the state (see step)
        pose = frame.pose.clone()
        at = torch.as_tensor(chars, device=pose.device)
        pose[at, YAW_RATE] = self._data_pose[rows, YAW_RATE].to(pose)
        return Frame(frame.latent, pose)

    def _warp_tracks(
        self,
        x: torch.Tensor,
        chars: NDArray[np.int64],
        track: NDArray[np.int64],
        walking: NDArray[np.bool_],
        gains: Array,
        goals: torch.Tensor,
    ) -> None:
        """SpeedConfig.track_warp: a character following a trial's track (not a stop's), walking a
        gait (``walking``, one per char), is warped towards the trial's speed (into ``gains`` and
        ``goals``); one that has stalled on the track of a trial that turns or veers is pulled
        along it by SpeedConfig.stall_pull."""
        speeds = np.asarray([self._track_speed(int(t)) for t in track[chars]])  # NaN: a stop's, rate 1
        rate = np.where(walking, warp_rate(speeds, self.net_walked.mean()[chars], self.speed.track_warp), 1.0)
        # a frozen character (rate 1) or a stop's track has no gait speed to aim at: not governed
        self._warp_pull(x, chars, rate, gains, goals, aim=np.where(walking, speeds, np.nan))
        if self.speed.stall_pull > 0:
            styles = self.ctx.styles
            turns = np.asarray([t < len(styles) and styles[t].kind in (TURN, VEER) for t in track[chars]])
            stalled = chars[~walking & turns]
            self._stall_row[chars[walking]] = -1
            if stalled.size:
                # on along the trial's own path, a row a step from the row last pulled to (or the
                # track window's, if ahead): the successor of the window's row alone held 16_43
                # at a fixed point between two rows, its root gliding at 1.75 m/s
                bounds = self.ctx.phases.bounds
                base = np.maximum(self._rows[stalled], self._stall_row[stalled])
                ends = np.asarray([self._window_end(int(t)) for t in track[stalled]])
                firsts = np.asarray([int(bounds[int(t)]) for t in track[stalled]])
                base = np.where(base >= ends, firsts, base)  # past its end: the track starts again
                self._stall_row[stalled] = base + 1
                nxt = torch.as_tensor(base + 1, device=self.ctx.device)
                gains[stalled] = self.speed.stall_pull
                goals[torch.as_tensor(stalled, device=self.ctx.device)] = self.ctx.track_X[nxt].to(goals)

    def _warp_own(
        self, x: torch.Tensor, walking: NDArray[np.bool_], pull: tuple[torch.Tensor, torch.Tensor] | None
    ) -> tuple[torch.Tensor, torch.Tensor] | None:
        """SpeedConfig.own_warp: characters under default control ("own", the tracking recipe)
        walking a gait are warped towards the speed of the gait they last followed (kept_speed);
        ``pull`` (this step's, or None) with their warp added."""
        if self.speed.own_warp == 0 or self.ctx.recipe != "tracking":
            return pull
        idle = np.asarray([c is None for c in self.commands]) & np.isfinite(self.kept_speed) & walking
        chars = np.flatnonzero(idle)
        if not chars.size:
            return pull
        rate = warp_rate(self.kept_speed[chars], self.net_walked.mean()[chars], self.speed.own_warp)
        if pull is None:
            goals, gains = x.clone(), np.zeros(self.batch)
        else:
            goals, gains = pull[0].clone(), pull[1].double().cpu().numpy().copy()
        # not the cadence governor: under default control DYN reads its own latest states, and a
        # slowed history reads as a slower gait (on subject 07 the own-gait slope fell from 0.88
        # to 0.72, 07_12's own gait from 1.86 to 1.59 m/s; bench_steering.py --cadence 1)
        self._warp_pull(x, chars, rate, gains, goals, governed=False)
        return goals, torch.as_tensor(gains, device=self.ctx.device)

    def _warp_pull(
        self,
        x: torch.Tensor,
        chars: NDArray[np.int64],
        rate: Array,
        gains: Array,
        goals: torch.Tensor,
        unslowed: NDArray[np.bool_] | None = None,
        aim: Array | None = None,
        governed: bool = True,
    ) -> None:
        """The warp of these characters as the controller's pull: x_t + rate (x_pred - x_t) is the
        pull to x_t by 1 - rate (into ``gains`` and ``goals``); their rates kept for _warp_root.
        Under SpeedConfig.pace the step is also rescaled to the data's pace, and under
        SpeedConfig.cadence by the cadence governor's factor, x_t + rate f (x_pred - x_t), where f
        is not below 1 for the ``unslowed`` (one per char), nor the cadence factor for those
        further than CADENCE_SETTLED from the speed their warp ``aim``s at (one per char, m/s;
        NaN: no gait to aim at, the same), and only where ``governed``; the root moves by the rate
        alone."""
        ct = torch.as_tensor(chars, device=self.ctx.device)
        f = np.ones(len(chars))
        if self._pace is not None and len(chars):
            ref = self._pace.at(x[ct].double().cpu().numpy())
            f = pace_factor(ref, self.own_step[chars], self.speed.pace)
        if unslowed is not None and self._pace is not None:
            f = np.where(unslowed, np.maximum(f, 1.0), f)
        if self._meter is not None and governed and len(chars):
            c = np.exp(self.cadence_log[chars])
            waits = np.zeros(len(chars), dtype=bool) if unslowed is None else unslowed.copy()
            if aim is not None:
                with np.errstate(invalid="ignore"):
                    away = ~(np.abs(self.walked.mean()[chars] - aim) <= CADENCE_SETTLED)
                # on its way to a new gait: DYN's own pace, and the governor starts afresh there
                # (the factor of the gait it leaves is not that of the gait it goes to)
                self.cadence_log[chars[away]] = 0.0
                c = np.where(away, 1.0, c)
                waits |= away
            f = f * np.where(waits, np.maximum(c, 1.0), c)
            self._warped[chars] = ~waits  # a waiting character's governor does not wind up
        gains[chars], goals[ct] = 1.0 - rate * f, x[ct].to(goals)
        self.rate[chars] = rate

    def _short_at_top(self, chars: NDArray[np.int64], rate: Array, command: Array) -> NDArray[np.bool_]:
        """Which of these speed-commanded characters (warped at ``rate``, commanded ``command``
        m/s) are blended at the top of the governor's range and still short of their command at
        that rate: neither the pace nor the cadence may slow them (they walk as fast as the
        trials let them)."""
        at_top = self.governor.at_top(self.blend_speed[chars])
        with np.errstate(invalid="ignore"):
            return np.asarray(at_top & (self.net_walked.mean()[chars] * rate < command), dtype=np.bool_)

    def _warp_root(self, frame: Frame) -> Frame:
        """A warped character covers ``rate`` frames of its gait in one: its root moves (and
        turns) ``rate`` times what the pose at its new state decodes to (standardized columns:
        y r + (mean / std) (r - 1)); its horizontal steps ``stride`` times more (top_stride)."""
        pose, cols = frame.pose.clone(), self._root_cols
        r = torch.from_numpy(self.rate).to(pose)[:, None]
        if (self.stride != 1.0).any():  # SpeedConfig.top_stride: the steps, not the turning
            r = r.repeat(1, len(ROOT_MOTION))
            r[:, :2] *= torch.from_numpy(self.stride).to(pose)[:, None]
        pose[:, cols] = pose[:, cols] * r + self._root_shift.to(pose) * (r - 1.0)
        return Frame(frame.latent, pose)

    def _forward_speed(self, pose: torch.Tensor) -> Array:
        """(B,) the decoded forward root velocity of a frame's poses (m/s)."""
        mean, std = self._forward
        return pose[:, FORWARD].double().cpu().numpy() * std + mean

    def _track_of(self, b: int) -> int:
        cmd = self.commands[b]
        assert isinstance(cmd, TrackCommand)
        return cmd.track

    def _observe(self, pose: torch.Tensor, first: bool = False) -> None:
        """The walked speed, heading and yaw rate after a frame (``first``: the start frame, whose
        yaw rate decoding does not integrate)."""
        self.walked.observe(self._forward_speed(pose))
        mean, std = self._yaw
        yaw = pose[:, YAW_RATE].double().cpu().numpy() * std + mean
        fps = self.ctx.latent.frames.fps
        if first:
            self.yaw_rate = yaw.copy()
            return
        self.heading += yaw / fps
        alpha = min(1.0, 1.0 / (self.heading_cfg.smooth * fps))
        self.yaw_rate += alpha * (yaw - self.yaw_rate)

    def heading_error(self) -> Array:
        """(B,) goal minus heading (radians, wrapped), NaN where there is no heading command."""
        return np.where(np.isfinite(self.goal), wrap(np.nan_to_num(self.goal) - self.heading), np.nan)

    def _steer(self, chars: list[int]) -> tuple[list[int], list[int]]:
        """Split the characters under a heading command into those that turn this step (with the
        trial in ``self.turning``) and those that walk straight, starting and ending turns."""
        if not chars:
            return [], []
        c = np.asarray(chars, dtype=np.int64)
        error = self.heading_error()[c]
        styles = self.ctx.styles
        side = np.asarray([styles[t].side if t >= 0 else 0 for t in self.turning[c]], dtype=np.int64)
        start, done = steer(error, self.turning[c], side, self.yaw_rate[c], self.heading_cfg)
        # a turn whose window has reached its trial's end is over, whatever the error
        trial_end = np.asarray([self._window_end(int(t)) if t >= 0 else 0 for t in self.turning[c]])
        done |= (self.turning[c] >= 0) & (self._turn_row[c] >= trial_end)
        self.turning[c[done]] = -1
        self._turn_row[c[start | done]] = -1
        sharp = math.radians(self.heading_cfg.sharp)
        for i in np.flatnonzero(start):
            b, e = int(c[i]), float(error[i])
            side_b = 1 if e > 0 else -1
            kinds = (TURN, VEER) if abs(e) >= sharp else (VEER, TURN)
            candidates = of_kind(styles, (kinds[0],), side_b) or of_kind(styles, (kinds[1],), side_b)
            if candidates:  # a side no trial turns to: walk straight on (the error stays)
                self.turning[b] = self._turn_trial(candidates, self.commanded_speed(b), e, b)
        on = self.turning[c] >= 0
        return [int(b) for b in c[on]], [int(b) for b in c[~on]]

    def _turn_trial(self, candidates: list[int], speed: float, error: float, b: int) -> int:
        """The trial character b's turn follows (HeadingConfig.choose)."""
        styles, cfg = self.ctx.styles, self.heading_cfg
        nearest = nearest_in_speed(styles, candidates, speed)
        # the veers that keep a heading stay nearest in speed: their small corrections are what
        # holds a speed change on course (by the turn, 3 -> 1 m/s never settled: bench_turning)
        if cfg.choose == "speed" or not math.isfinite(speed) or styles[nearest].kind != TURN:
            return nearest
        near = [k for k in candidates if abs(styles[k].speed - speed) <= cfg.band * speed] or [nearest]
        if cfg.data_yaw:
            # the turn each would make, with the data's yaw, from the row it would be entered at
            x = self.controller.x[b : b + 1].detach().float()
            d2 = torch.cdist(x, self.ctx.track_X.float()).square()[0].cpu().numpy()
            made = {k: self._turn_made(k, d2, 1 if error > 0 else -1) for k in near}
        else:
            made = {k: abs(float(self.ctx.decoded_turns[k])) for k in near}
        return min(near, key=lambda k: abs(made[k] - math.degrees(abs(error))))

    def _entry_row(self, k: int, d2: Array) -> int:
        """The row at which a turn (or stop) window enters trial k: the nearest to the state (its
        squared distances ``d2`` to every track row) from HeadingConfig.enter s before the trial's
        turning span to a third into it (so from wherever the character is in its stride)."""
        lo, hi = self.ctx.styles[k].rows
        first, last = int(self.ctx.phases.bounds[k]), self._window_end(k)
        a = max(first, lo - round(self.heading_cfg.enter * self.ctx.latent.frames.fps))
        z = max(a, min(last, lo + (hi - lo) // 3))
        return a + int(np.argmin(d2[a : z + 1]))

    def _turn_made(self, k: int, d2: Array, side: int) -> float:
        """The most (degrees) that following trial k from its entry row (for a state whose squared
        distances to every track row are ``d2``) turns to ``side`` with the data's yaw
        (HeadingConfig.data_yaw): up to the trial's last window row."""
        r = self._entry_row(k, d2)
        h = self.ctx.row_headings
        # the state is pulled to the successor of the window's row: the rows r + 1 .. end + 1
        turned = side * (h[r + 1 : self._window_end(k) + 2] - h[r])
        return math.degrees(float(turned.max())) if turned.size else 0.0

    def _stops(self, chars: list[int]) -> list[int]:
        """Characters under a stop command, each given (once) the stopping trial nearest its
        walked speed, whose stopping rows it follows like a turn's (see _turn_rows)."""
        styles = self.ctx.styles
        walked = self.walked.mean()
        for b in chars:
            if self.turning[b] < 0:
                v = float(walked[b]) if np.isfinite(walked[b]) else 1.0
                self.turning[b] = nearest_in_speed(styles, of_kind(styles, (STOP,)), v)
        return list(chars)

    def _turn_rows(self, x: torch.Tensor, chars: list[int]) -> NDArray[np.int64]:
        """The last row of each turning character's window. Entering a turn: the row nearest the
        state among the turn's first rows (from ``HeadingConfig.enter`` s before the turning span
        to a third into it). Then the nearest among the next ``ahead`` rows, never going back,
        and one row on when it has not moved for ``stall`` steps: a window always ending at the
        nearest row of the span would, from a straight walk, sit at the span's straightest end and
        the character would freeze there."""
        ctx, cfg = self.ctx, self.heading_cfg
        c = torch.as_tensor(chars, device=ctx.device)
        d2 = torch.cdist(x[c].detach().float(), ctx.track_X.float()).square().cpu().numpy()
        out = np.zeros(len(chars), dtype=np.int64)
        for i, b in enumerate(chars):
            k = int(self.turning[b])
            last = self._window_end(k)
            prev = int(self._turn_row[b])
            if prev < 0:
                r = self._entry_row(k, d2[i])
            else:
                a, z = prev, max(prev, min(last, prev + cfg.ahead))
                r = a + int(np.argmin(d2[i, a : z + 1]))
            if prev >= 0 and r <= prev:
                self._stall[b] += 1
                if self._stall[b] >= cfg.stall:
                    r, self._stall[b] = min(prev + 1, last), 0
            else:
                self._stall[b] = 0
            self._turn_row[b] = out[i] = r
        return out

    def _point_context(self, b: int) -> ControlContext:
        if b not in self._points:
            cmd = self.commands[b]
            assert isinstance(cmd, PointCommand)
            one = torch.as_tensor(cmd.point, dtype=torch.float32, device=self.ctx.device)
            with torch.inference_mode():
                states = one.expand(self.ctx.n, -1)
                self._points[b] = ControlContext(states, self.controller.project(states[None])[0])
        return self._points[b]

    def _speed_states(
        self, x: torch.Tensor, chars: NDArray[np.int64], walking: NDArray[np.bool_]
    ) -> tuple[ControlContext, torch.Tensor, NDArray[np.float64], NDArray[np.float64]]:
        """Control states of speed-commanded characters (the blend of the bracketing trials'
        windows), the blend of the windows' next rows (what SpeedConfig.pull pulls to), the
        gain of that pull (SpeedConfig.pull, or top_pull's where larger) and the warp rate (1
        where there is a pull, or the character does not walk a gait: ``walking``, one per char)."""
        ctx = self.ctx
        command = np.asarray([self.commanded_speed(int(b)) for b in chars], dtype=np.float64)
        # under a warp the governor and the rate go by the speed in the network's own time
        walked = (self.net_walked if self.speed.warp > 0 else self.walked).mean()[chars]
        warping = walking & (self.speed.pull == 0)  # a pull is not warped
        blend = self.governor.blend_speed(chars, command, walked, warping)
        gains = np.maximum(self.speed.pull, self.governor.top_pull(blend, command, walked))
        rate = np.where(warping & (gains == 0), self.governor.rate(command, walked), 1.0)
        if self.speed.top_stride > 0:
            stride = self.governor.top_stride(chars, blend, command, self.walked.mean()[chars])
            # a stalled gait's root is not lengthened, as it is not warped: it would glide on
            self.stride[chars] = np.where(walking, stride, 1.0)
        # a stalled gait (not walking) is pulled along the data's path until it walks again, the
        # harder the longer it stays stalled (SpeedConfig.stall_ramp)
        self._stalled[chars] = np.where(walking, 0, self._stalled[chars] + 1)
        stall = np.full(len(chars), self.speed.stall_pull)
        if self.speed.stall_ramp > 0 and self.speed.stall_pull > 0:  # stall_pull 0: no stall pull at all
            grown = self._stalled[chars] / (self.speed.stall_ramp * self.ctx.latent.frames.fps)
            stall = stall + (1.0 - stall) * np.minimum(grown, 1.0)
        gains = np.where(walking, gains, np.maximum(gains, stall))
        self.blend_speed[chars] = blend
        slow, fast, w = ctx.speeds.bracket(blend)
        if self.speed.blend == "nearest":
            w = np.where(w >= 0.5, 1.0, 0.0)
            if self.speed.stay > 0:
                slow, fast, w = self._stay(chars, blend, slow, fast, w)
        if self.speed.gap and self.speed.warp > 0:
            # across a gap the warp cannot bridge, the command's nearer trial alone (under every
            # blend: a blend of a walk's and a jog's windows is neither gait), not the blend's
            wide, near = ctx.speeds.across_gap(command, self.speed.warp)
            if wide.any():
                g_slow, g_fast, _ = ctx.speeds.bracket(command)
                slow, fast = np.where(wide, g_slow, slow), np.where(wide, g_fast, fast)
                w = np.where(wide, near, w)
                # the blend speed chooses nothing there: its integral would wind down to a
                # bound and carry over into the next command
                self.governor.reset(chars[wide])
        self._lead[chars] = np.where(w >= 0.5, fast, slow)
        xc = x[torch.as_tensor(chars, device=ctx.device)]
        both = torch.as_tensor(np.stack([slow, fast]), device=ctx.device)
        past = self._trail_past(chars) if self.speed.align == "trail" else None
        rows = list(ctx.tracks.align(xc, both, ctx.track_X, past, self.trail_lag).cpu().numpy())
        if self.speed.align == "phase":
            # the lighter-weighted trial's window at the heavier one's gait phase
            for i in range(len(chars)):
                lead = 1 if w[i] >= 0.5 else 0
                other, trial = 1 - lead, (slow, fast)[1 - lead][i]
                phase = float(ctx.phases.phase[rows[lead][i]])
                rows[other][i] = ctx.phases.align(int(trial), phase, ctx.n)
        hist = [ctx.tracks.history[torch.as_tensor(r, device=ctx.device)] for r in rows]
        weight = torch.as_tensor(w, dtype=torch.float32, device=ctx.device)[:, None, None]
        last = np.asarray(ctx.phases.bounds)[1:] - 1
        nxt = [
            ctx.track_X[torch.as_tensor(np.minimum(r + 1, last[t]), device=ctx.device)]
            for r, t in zip(rows, (slow, fast), strict=True)
        ]
        with torch.inference_mode():
            states = torch.lerp(ctx.track_X[hist[0]], ctx.track_X[hist[1]], weight)
            if self.speed.blend == "projections":
                pw = weight[..., None].to(ctx.projected.dtype)
                projected = torch.lerp(ctx.projected[hist[0]], ctx.projected[hist[1]], pw)
            elif self.speed.blend == "nearest":
                # the weights are 0 or 1, so the states are one trial's rows (lerp gives them
                # exactly): their projections are looked up rather than decoded again
                lead_rows = torch.where(weight[:, :, 0] >= 0.5, hist[1], hist[0])
                projected = ctx.decoded_projections(lead_rows, self.controller.precision)
            else:
                projected = self.controller.project(states)
            goal = torch.lerp(nxt[0], nxt[1], weight[:, :, 0])
            stalled = np.flatnonzero(~walking & (gains > 0))
            if stalled.size:
                # a stalled gait's goal is one trial's next row, on its path: the blend of two
                # trials' rows can itself be a fixed point of the nearest-row alignment
                fast_lead = torch.as_tensor(w[stalled] >= 0.5, device=ctx.device)[:, None]
                at = torch.as_tensor(stalled, device=ctx.device)
                goal[at] = torch.where(fast_lead, nxt[1][at], nxt[0][at])
        return ControlContext(states, projected), goal, gains, rate

    def _stay(
        self,
        chars: NDArray[np.int64],
        blend: NDArray[np.float64],
        slow: NDArray[np.int64],
        fast: NDArray[np.int64],
        w: NDArray[np.float64],
    ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
        """SpeedConfig.stay: where the trial a character followed at the last step is within
        ``stay`` of its blend speed, that trial (in the bracket's place on its side) alone."""
        lead = self._lead[chars]
        speeds = np.asarray(self.ctx.track_speeds)  # the speed map's speeds, by track
        lead_speed = np.where(lead >= 0, speeds[np.maximum(lead, 0)], np.nan)
        keep = np.abs(lead_speed - blend) <= self.speed.stay * blend  # False for NaN
        below = keep & (lead_speed <= blend)
        above = keep & ~below
        slow, fast, w = slow.copy(), fast.copy(), w.copy()
        slow[below], w[below] = lead[below], 0.0
        fast[above], w[above] = lead[above], 1.0
        return slow, fast, w

    def _trail_past(self, chars: NDArray[np.int64]) -> torch.Tensor:
        """These characters' states trail_lag frames ago (len(chars), d), what the pair alignment
        (SpeedConfig.align and track_align "trail") matches beside the state now: the direction
        the character's path runs, which the nearest row alone does not tell."""
        return torch.as_tensor(
            self.span.ago(self.trail_lag)[chars], dtype=torch.float32, device=self.ctx.device
        )

    def _track_rows(
        self, x: torch.Tensor, chars: Sequence[int], track: NDArray[np.int64]
    ) -> NDArray[np.int64]:
        """The last row of each of ``chars``' control windows at this step, by the recipe's rule."""
        ctx = self.ctx
        c = np.asarray(chars, dtype=np.int64)
        if ctx.recipe == "tracking":
            trials = torch.as_tensor(track[c], device=ctx.device)
            past = self._trail_past(c) if self.speed.track_align == "trail" else None
            return np.asarray(
                ctx.tracks.align(x[c], trials, ctx.track_X, past, self.trail_lag).cpu().numpy(),
                dtype=np.int64,
            )
        # the paper's: phase-aligned when the track starts, then one row per step (open loop)
        out = np.zeros(len(c), dtype=np.int64)
        fresh = [i for i, b in enumerate(c) if self._track_before[b] != track[b]]
        phase = ctx.current_phase(x[c[fresh]]) if fresh else np.zeros(0)
        for i, b in enumerate(c):
            if i in fresh:
                out[i] = ctx.phases.align(int(track[b]), float(phase[fresh.index(i)]), ctx.n)
            else:
                out[i] = ctx.phases.advance(int(track[b]), int(self._rows[b]), ctx.n)
        return out

    def _track_goals(self, track: NDArray[np.int64]) -> torch.Tensor:
        """Each character's track's next row after its window (B, d): what track_gain pulls to
        (rows of characters without a track are meaningless)."""
        ctx = self.ctx
        hi = np.asarray(ctx.phases.bounds)[np.maximum(track, 0) + 1] - 1  # last row of each track
        goal_rows = np.where(track >= 0, np.minimum(self._rows + 1, hi), 0)
        return ctx.track_X[torch.as_tensor(goal_rows, device=ctx.device)]
