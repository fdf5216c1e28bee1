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
- None is default control, the character's own n latest states (Algorithm 1 line 4); with
  ``default="hold"`` it is instead the last trial followed (at first the start trial) or the last
  speed commanded, held: a point command leaves what is held as it was.

:func:`.synthesis.synthesize` drives it from a schedule; the public API (``motionmanifold.api``)
drives it one command at a time.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from numpy.typing import NDArray

from ..errors import MotionManifoldError
from ..features.pose import FORWARD
from .context import SynthesisContext
from .controller import ControlContext, Controller, Frame
from .speed import SpeedConfig, SpeedGovernor, SpeedTarget, WalkedSpeed

Array = NDArray[np.float64]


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


Command = TrackCommand | PointCommand | SpeedCommand | None


class Driver:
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
    ) -> None:
        """``history`` (B, n, d): each character's n latest latent states. ``default``: what None
        means, "own" or "hold" (see the module); ``start_tracks`` (B,): the track each character
        starts in (None for a latent-point start), what "hold" holds before any command."""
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
        self._governor: SpeedGovernor | None = None
        self.walked = WalkedSpeed(B, max(1, round(self.speed.window * ctx.latent.frames.fps)))
        # the governor's blend speed at the last step (NaN for characters not under a speed command)
        self.blend_speed = np.full(B, np.nan)
        self.default = default
        self._held: list[Command] = [None] * B  # what None stands for under "hold"
        for b, t in enumerate(start_tracks or ()):
            if t is not None:
                self._held[b] = self._hold_of(TrackCommand(t, ""))
        if default == "hold":
            for b in range(B):
                self.command(b, None)
        self._observe(self.controller.pose)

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
        where = {int(b): i for i, b in enumerate(idx)}
        out._points = {where[b]: pk for b, pk in self._points.items() if b in where}
        out.walked = self.walked.take(idx)
        out._governor = None if self._governor is None else self._governor.take(idx)
        return out

    def extend(self, other: Driver) -> None:
        """Append ``other``'s characters (their commands and state) to this batch."""
        if other.ctx is not self.ctx:
            raise MotionManifoldError("extend: the drivers control different runs")
        if (other.speed, other.default, other.track_gain) != (self.speed, self.default, self.track_gain):
            raise MotionManifoldError("extend: the drivers have different speed, default or track settings")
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
        self._points.update({B + b: pk for b, pk in other._points.items()})
        self.walked.extend(other.walked)

    def walked_speed(self) -> Array:
        """Each character's forward speed over the trailing window (m/s, SpeedConfig.window)."""
        return self.walked.mean()

    def commanded_speed(self, b: int) -> float:
        """Character b's commanded speed now (m/s), NaN if it is not under a speed command."""
        cmd = self.commands[b]
        return cmd.target.at(int(self._since[b])) if isinstance(cmd, SpeedCommand) else float("nan")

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
        old = self.commands[b]
        # an equal command continues the current one, but a ramp given again starts again
        if cmd == old and not (isinstance(cmd, SpeedCommand) and cmd.target.ramp):
            return
        if isinstance(cmd, TrackCommand) and not 0 <= cmd.track < len(self.ctx.track_names):
            raise MotionManifoldError(f"no control track {cmd.track}")
        if isinstance(cmd, PointCommand) and len(cmd.point) != self.ctx.latent.dim:
            raise MotionManifoldError(
                f"a latent point needs {self.ctx.latent.dim} values, got {len(cmd.point)}"
            )
        if isinstance(cmd, SpeedCommand):
            for v in {cmd.target.start, cmd.target.end}:
                self.ctx.speeds.check(v, cmd.label, self.speed.extrapolate)
            if not isinstance(old, SpeedCommand):
                self.governor.reset(np.asarray([b]))
        if isinstance(cmd, TrackCommand | SpeedCommand):
            self._held[b] = self._hold_of(cmd)
        self.commands[b] = cmd
        self._since[b] = 0
        self._points.pop(b, None)

    def _hold_of(self, cmd: TrackCommand | SpeedCommand) -> Command:
        """What "hold" keeps after ``cmd``: its track, or its (final) speed."""
        if isinstance(cmd, TrackCommand):
            return TrackCommand(cmd.track, f"hold {self.ctx.track_names[cmd.track]}")
        end = SpeedTarget.hold(cmd.target.end)
        return SpeedCommand(end, f"hold {end.spec}")

    def label(self, b: int) -> str:
        """What character b follows now ("" for default control)."""
        cmd = self.commands[b]
        return "" if cmd is None else cmd.label

    def step(self) -> Frame:
        ctx, n, B = self.ctx, self.ctx.n, self.batch
        x = self.controller.x
        kinds = [type(c) for c in self.commands]
        on_track = [b for b, k in enumerate(kinds) if k is TrackCommand]
        on_point = [b for b, k in enumerate(kinds) if k is PointCommand]
        on_speed = [b for b, k in enumerate(kinds) if k is SpeedCommand]
        target: ControlContext | None = None
        mask: torch.Tensor | None = None
        pull: tuple[torch.Tensor, torch.Tensor] | None = None
        self.blend_speed[[b for b, k in enumerate(kinds) if k is not SpeedCommand]] = np.nan
        track = np.full(B, -1, dtype=np.int64)
        for b in on_track:
            track[b] = self._track_of(b)
        if on_track or on_point or on_speed:
            idx = np.zeros((B, n), dtype=np.int64)
            if on_track:
                self._rows[on_track] = self._track_rows(x, on_track, track)
                rows = torch.as_tensor(self._rows[on_track], device=ctx.device)
                idx[on_track] = ctx.tracks.history[rows].cpu().numpy()
            it = torch.as_tensor(idx, device=ctx.device)
            states, projected = ctx.track_X[it], ctx.projected[it]
            for b in on_point:
                pk = self._point_context(b)
                states[b], projected[b] = pk.states, pk.projected
            speed_pull = bool(on_speed) and self.speed.pull > 0
            track_pull = bool(on_track) and self.track_gain > 0
            gains = np.zeros(B)
            goals = torch.zeros_like(x) if speed_pull or track_pull else x
            if on_speed:
                c = np.asarray(on_speed, dtype=np.int64)
                sc, next_states = self._speed_states(x, c)
                states[c], projected[c] = sc.states, sc.projected
                if speed_pull:
                    gains[c], goals[c] = self.speed.pull, next_states
            target = ControlContext(states, projected)
            if track_pull:
                gains[on_track] = self.track_gain
                goals[on_track] = self._track_goals(track)[on_track]
            if speed_pull or track_pull:
                pull = (goals, torch.as_tensor(gains, device=ctx.device))
            if len(on_track) + len(on_point) + len(on_speed) < B:
                on = np.zeros(B, dtype=bool)
                on[on_track + on_point + on_speed] = True
                mask = torch.as_tensor(on, device=ctx.device)
        frame = self.controller.step(target, mask, pull)
        self._observe(frame.pose)
        self._since += 1
        self._track_before = track
        return frame

    def _track_of(self, b: int) -> int:
        cmd = self.commands[b]
        assert isinstance(cmd, TrackCommand)
        return cmd.track

    def _observe(self, pose: torch.Tensor) -> None:
        mean, std = self._forward
        self.walked.observe(pose[:, FORWARD].double().cpu().numpy() * std + mean)

    def _point_context(self, b: int) -> ControlContext:
        if b not in self._points:
            cmd = self.commands[b]
            assert isinstance(cmd, PointCommand)
            one = torch.as_tensor(cmd.point, dtype=torch.float32, device=self.ctx.device)
            with torch.inference_mode():
                states = one.expand(self.ctx.n, -1)
                self._points[b] = ControlContext(states, self.controller.net.embed_window(states[None])[0])
        return self._points[b]

    def _speed_states(self, x: torch.Tensor, chars: NDArray[np.int64]) -> tuple[ControlContext, torch.Tensor]:
        """Control states of speed-commanded characters (the blend of the bracketing trials'
        windows) and the blend of the windows' next rows (what SpeedConfig.pull pulls to)."""
        ctx = self.ctx
        command = np.asarray(
            [self._speed_target(int(b)).at(int(self._since[b])) for b in chars], dtype=np.float64
        )
        blend = self.governor.blend_speed(chars, command, self.walked.mean()[chars])
        self.blend_speed[chars] = blend
        slow, fast, w = ctx.speeds.bracket(blend)
        xc = x[torch.as_tensor(chars, device=ctx.device)]
        both = torch.as_tensor(np.stack([slow, fast]), device=ctx.device)
        rows = list(ctx.tracks.align(xc, both, ctx.track_X).cpu().numpy())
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
            else:
                projected = self.controller.net.embed_window(states)
            goal = torch.lerp(nxt[0], nxt[1], weight[:, :, 0])
        return ControlContext(states, projected), goal

    def _speed_target(self, b: int) -> SpeedTarget:
        cmd = self.commands[b]
        assert isinstance(cmd, SpeedCommand)
        return cmd.target

    def _track_rows(
        self, x: torch.Tensor, chars: Sequence[int], track: NDArray[np.int64]
    ) -> NDArray[np.int64]:
        """The last row of each of ``chars``' control windows at this step, by the recipe's rule."""
        ctx = self.ctx
        c = np.asarray(chars, dtype=np.int64)
        if ctx.recipe == "tracking":
            trials = torch.as_tensor(track[c], device=ctx.device)
            return np.asarray(ctx.tracks.align(x[c], trials, ctx.track_X).cpu().numpy(), dtype=np.int64)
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
