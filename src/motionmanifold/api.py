"""The public Python API: load a trained run, start characters, command them, step, export.

    import motionmanifold as mm

    run = mm.load("RUN")                                   # manifold + trained DYN, validated
    crowd = run.controller(starts=["07_04@0.3", "07_12@0.5"])   # B = 2 characters
    crowd.set_speed([1.2, 1.6])                            # m/s; or set_target(["07_08", None])
    frames = [crowd.step() for _ in range(600)]            # one Frame per step: joints (B, J, 3) in m, ...
    run.write_bvh("out.bvh", frames, character=1)          # or run.to_motion(frames, 1)

A thin facade over the packages (``control`` steps the characters), beside ``cli.py``; neither
imports the other and no package imports this module.
"""

from __future__ import annotations

import copy
import math
import numbers
from collections.abc import Sequence
from functools import cached_property
from pathlib import Path

import numpy as np
import torch
from numpy.typing import NDArray

from .control.confidence import confine_for
from .control.context import SynthesisContext
from .control.driver import (
    Command,
    Driver,
    HeadingCommand,
    PointCommand,
    SpeedCommand,
    StopCommand,
    TrackCommand,
)
from .control.gate import gate_for, joint_gate_for
from .control.heading import HeadingTarget, wrapped_degrees
from .control.schedule import Start, parse_start
from .control.speed import SpeedConfig, SpeedTarget
from .control.styles import STOP, TURN, VEER, of_kind
from .devices import check_device
from .dynamics.run import load_trained
from .errors import MotionManifoldError
from .features.footlock import foot_lock as lock_feet
from .features.pose import ROOT_COLUMNS, RootStart, pose_rotations, world_root
from .mocap.bvh import write_bvh
from .mocap.kinematics import forward_kinematics
from .mocap.motion import Motion
from .mocap.skeleton import Skeleton

__all__ = ["Crowd", "Frame", "MotionManifoldError", "Recording", "Run", "SpeedConfig", "load"]

Array = NDArray[np.float64]
Target = str | Sequence[float] | None  # a trial name, a latent point, or None (default control)
ROOT_SCALARS = len(ROOT_COLUMNS)  # the first feature columns: height, forward, lateral, yaw rate


def load(run: str | Path, recipe: str = "tracking", variant: str = "full", device: str = "cpu") -> Run:
    """The trained DYN of a run folder (``motionmanifold fit`` + ``train``) and its manifold,
    checked to belong together (see dynamics.run.load_trained)."""
    check_device(device, "load: device")
    folder = Path(run)
    if not folder.is_dir():
        raise MotionManifoldError(f"{folder}: no such run folder")
    return Run(SynthesisContext.for_trained(load_trained(folder, variant, device, recipe)))


class Frame:
    """One step of B characters. ``root`` (B, 3) world root positions (m, y up), ``heading`` (B,)
    yaw (rad), ``speed`` (B,) each character's forward speed over the last second (m/s; the
    governor's window, SpeedConfig.window), ``commanded`` (B,) its commanded speed at this frame
    (m/s; NaN where it is not under a speed command);
    ``latent`` (B, d) and ``pose`` (B, D, standardized features) as float64 arrays, ``joints``
    (B, J, 3) world joint positions (m, forward kinematics) and ``variance`` (B,), each made on
    first access (a game loop that reads only the root pays for nothing else)."""

    def __init__(
        self,
        root: Array,
        heading: Array,
        speed: Array,
        commanded: Array,
        latent: torch.Tensor,
        pose: torch.Tensor,
        run: Run,
    ) -> None:
        self.root, self.heading, self.speed, self.commanded = root, heading, speed, commanded
        self._latent, self._pose, self._run = latent, pose, run

    @cached_property
    def latent(self) -> Array:
        return _numpy(self._latent)

    @cached_property
    def pose(self) -> Array:
        return _numpy(self._pose)

    @cached_property
    def variance(self) -> Array:
        """(B,) the GP's predictive variance at each latent state (eq. 4): the controller's
        confidence, low where the state lies near the training poses (see :attr:`Run.prior_variance`)."""
        with torch.inference_mode():
            x = self._latent.to(torch.float64)
            return _numpy(self._run.ctx.latent.decoder.decode_variance(x))

    def take(self, index: Sequence[int]) -> Frame:
        """These characters' part of the frame."""
        i = list(index)
        t = torch.as_tensor(i, dtype=torch.long, device=self._latent.device)
        return Frame(
            self.root[i],
            self.heading[i],
            self.speed[i],
            self.commanded[i],
            self._latent[t],
            self._pose[t],
            self._run,
        )

    @cached_property
    def joints(self) -> Array:
        f = self._run.frames
        features = f.stats.unstandardize(self.pose)
        rotations = pose_rotations(features, f.layout, f.skeleton, self.heading)
        positions, _ = forward_kinematics(f.skeleton.parents, f.skeleton.offsets, rotations, self.root)
        return positions

    @property
    def batch(self) -> int:
        return int(self.root.shape[0])


class Run:
    """A trained run, ready to drive characters."""

    def __init__(self, ctx: SynthesisContext) -> None:
        self.ctx = ctx
        self.frames = ctx.latent.frames

    @property
    def trials(self) -> tuple[str, ...]:
        """The training trials, slowest first: what ``starts`` and ``set_target`` accept."""
        return tuple(self.frames.names)

    @property
    def speed_range(self) -> tuple[float, float]:
        """The slowest and fastest trials' speeds (m/s): the range ``set_speed`` accepts."""
        return self.ctx.speeds.low, self.ctx.speeds.high

    @property
    def fps(self) -> float:
        return float(self.frames.fps)

    @property
    def trial_speeds(self) -> dict[str, float]:
        """Each training trial's speed (m/s, its mean forward root velocity), slowest first."""
        return {name: float(v) for name, v in zip(self.trials, self.frames.speeds, strict=True)}

    @property
    def prior_variance(self) -> float:
        """The GP variance far from the data (the most a :attr:`Frame.variance` can be)."""
        return self.ctx.prior_variance

    @property
    def skeleton(self) -> Skeleton:
        return self.frames.skeleton

    @property
    def recipe(self) -> str:
        return self.ctx.recipe

    @property
    def can_turn(self) -> bool:
        """Whether some training trial turns or veers: what :meth:`Crowd.set_turn` and
        :meth:`Crowd.set_heading` follow (CMU subject 16 has such trials, subject 07 none)."""
        return bool(of_kind(self.ctx.styles, (TURN, VEER)))

    @property
    def can_stop(self) -> bool:
        """Whether some training trial stops: what :meth:`Crowd.stop` follows (subject 16)."""
        return bool(of_kind(self.ctx.styles, (STOP,)))

    def warm_up(self, precision: str = "float64") -> None:
        """Step one character, once under default control and once under a speed command, so
        that the fused step's kernels are compiled before a real-time loop needs them (numba
        compiles them once per machine, ~20 s, and caches them on disk; a later process loads
        them in under a second) and the speed blend's table is made. The live server calls this
        before it serves."""
        crowd = self.controller([f"{self.trials[0]}@0"], precision=precision)
        crowd.step()
        low, high = self.speed_range
        if high > low:
            crowd.set_speed(round((low + high) / 2, 2))
            crowd.step()
        # the nearest blend's table of window projections (SynthesisContext.decoded_projections),
        # made on a "nearest" crowd's first speed command otherwise (~65 ms, within a tick)
        self.ctx.decoded_projections(torch.zeros(0, dtype=torch.long, device=self.ctx.device), precision)

    def controller(
        self,
        starts: Sequence[str],
        default: str = "own",
        speed: SpeedConfig | None = None,
        precision: str = "float64",
        compile: bool = False,
        positions: Sequence[Sequence[float]] | None = None,
        headings: Sequence[float] | None = None,
        confine: float | None = None,
        pose_gate: float | None = None,
        joint_gate: float | None = None,
    ) -> Crowd:
        """B characters, one per start (``TRIAL@PHASE``, ``TRIAL`` or a latent point ``x1,x2,...``),
        all under default control until commanded. ``default``: "own" (the paper's: a character's
        own latest states) or "hold" (keep following the last trial or speed commanded, first the
        start trial). ``positions`` (B x (x, z), m) and ``headings`` (B, rad) place the characters
        on the ground (default: all at the origin, facing +z). ``speed`` tunes the speed governor,
        ``precision`` "float32" decodes faster, ``compile`` runs the step through torch.compile
        (see control.controller.Controller); ``confine`` > 0 keeps every new latent state's GP
        variance within that fraction of the prior variance (``synthesize --confine``; 0: off,
        None: 0.45 under the tracking recipe, off under the paper's); ``pose_gate`` > 0 lets each
        part of the shown body move at most that multiple of the training frames' change from one
        frame to the next (``synthesize --pose-gate``; 0: off, None: 1 under the tracking recipe,
        off under the paper's); ``joint_gate`` > 0 lets no joint move further in a frame,
        relative to the root, than that multiple of the training frames' largest move
        (``synthesize --joint-gate``; the same defaults)."""
        if isinstance(starts, str):
            starts = [starts]
        if not all(isinstance(s, str) for s in starts):
            raise MotionManifoldError(f"controller: starts must be strings like '07_04@0.3', got {starts!r}")
        if speed is not None and not isinstance(speed, SpeedConfig):
            raise MotionManifoldError(f"controller: speed must be a SpeedConfig, got {speed!r}")
        if confine is not None and not _is_real(confine):
            raise MotionManifoldError(f"controller: confine must be a number in [0, 1], got {confine!r}")
        if pose_gate is not None and not _is_real(pose_gate):
            raise MotionManifoldError(f"controller: pose_gate must be a number >= 0, got {pose_gate!r}")
        if joint_gate is not None and not _is_real(joint_gate):
            raise MotionManifoldError(f"controller: joint_gate must be a number >= 0, got {joint_gate!r}")
        if not starts:
            raise MotionManifoldError(
                "controller: starts is empty; give at least one start, e.g. ['07_04@0.3']"
            )
        parsed = [parse_start(s) for s in starts]
        bound = None if confine is None else float(confine)
        gate = None if pose_gate is None else float(pose_gate)
        joints = None if joint_gate is None else float(joint_gate)
        return Crowd(
            self, parsed, default, speed, precision, compile, positions, headings, bound, gate, joints
        )

    def to_motion(
        self, frames: Sequence[Frame], character: int = 0, name: str = "synthesis", foot_lock: bool = False
    ) -> Motion:
        """One character's frames as a Motion on the source skeleton, placed where the frames are;
        ``foot_lock``: with its standing feet locked by IK (``synthesize --foot-lock``)."""
        if not frames:
            raise MotionManifoldError("to_motion: no frames")
        if not _is_int(character) or not 0 <= character < frames[0].batch:
            raise MotionManifoldError(
                f"to_motion: no character {character} (the frames hold {frames[0].batch})"
            )
        first = frames[0]
        start = RootStart(
            float(first.root[character, 0]), float(first.root[character, 2]), float(first.heading[character])
        )
        poses = np.stack([fr.pose[character] for fr in frames])
        return _locked(self.frames.decode(poses, start, name), foot_lock)

    def write_bvh(
        self, path: str | Path, frames: Sequence[Frame], character: int = 0, foot_lock: bool = False
    ) -> Path:
        """One character's frames as a BVH file (atomically written) on the source skeleton."""
        out = _bvh_path(path)
        write_bvh(self.to_motion(frames, character, out.stem, foot_lock), out)
        return out


class Crowd:
    """B characters stepped together; each command method takes one value for all or one per
    character (a list of length B)."""

    def __init__(
        self,
        run: Run,
        starts: list[Start],
        default: str,
        speed: SpeedConfig | None,
        precision: str,
        compile: bool,
        positions: Sequence[Sequence[float]] | None = None,
        headings: Sequence[float] | None = None,
        confine: float | None = None,
        pose_gate: float | None = None,
        joint_gate: float | None = None,
    ) -> None:
        ctx = run.ctx
        for s in starts:
            if s.trial is not None and s.trial not in run.trials:
                raise MotionManifoldError(
                    f"controller: no trial {s.trial!r} to start from (trials: {', '.join(run.trials)})"
                )
            if s.point is not None and len(s.point) != ctx.latent.dim:
                raise MotionManifoldError(
                    f"controller: a latent start needs {ctx.latent.dim} values, got {len(s.point)}"
                )
        self._run = run
        # what add() starts characters with (the bound and the gate resolved: a crowd joins its like)
        self._options = (
            default,
            speed,
            precision,
            compile,
            confine_for(confine, ctx.recipe),
            gate_for(pose_gate, ctx.recipe),
            joint_gate_for(joint_gate, ctx.recipe),
        )
        history = torch.stack([ctx.history(s) for s in starts])
        B = len(starts)
        self._heading = np.zeros(B) if headings is None else _placement(headings, B, 1, "headings")[:, 0]
        self.driver = Driver(
            ctx,
            history,
            speed=speed,
            precision=precision,
            compile=compile,
            default=default,
            start_tracks=[None if s.trial is None else ctx.track_index(s.trial) for s in starts],
            headings=self._heading.tolist(),
            confine=confine,
            pose_gate=pose_gate,
            joint_gate=joint_gate,
        )
        self._fps = run.fps
        self._xz = np.zeros((B, 2)) if positions is None else _placement(positions, B, 2, "positions")
        self._started = False
        self.frame = self._frame(self.driver.controller.x, self.driver.controller.pose)
        self._started = True

    @property
    def batch(self) -> int:
        return self.driver.batch

    def _values(
        self, values: object, what: str, characters: int | Sequence[int] | None, points: bool = False
    ) -> dict[int, object]:
        """Character -> its value, for ``characters`` (None: all): a list of one value per
        character, or one value (with ``points``, a list of numbers is one latent point) for all."""
        chosen = list(range(self.batch)) if characters is None else self._indices(characters, what)
        if isinstance(values, (list, tuple, np.ndarray)) and not (points and _is_point(values)):
            if len(values) != len(chosen):
                raise MotionManifoldError(f"{what}: {len(values)} values for {len(chosen)} characters")
            return dict(zip(chosen, values, strict=True))
        return dict.fromkeys(chosen, values)

    def set_speed(
        self,
        speeds: float | Sequence[float | None] | None,
        over: float = 0.0,
        characters: int | Sequence[int] | None = None,
    ) -> None:
        """Walk at these speeds (m/s, within :attr:`Run.speed_range` unless the SpeedConfig
        extrapolates; None: default control), reached by a linear ramp over ``over`` seconds from
        each character's current command (or its walked speed), then held. ``characters``: only
        these (one speed for all of them, or one each); the others keep their commands."""
        if not (_is_real(over) and math.isfinite(over) and over >= 0):
            raise MotionManifoldError(f"set_speed: over must be >= 0 seconds, got {over!r}")
        ramp = round(over * self._fps)
        lo, hi = self._run.speed_range
        walked = self.driver.walked_speed()
        commands: dict[int, Command] = {}
        for b, v in self._values(speeds, "set_speed", characters).items():
            if v is None:
                commands[b] = None
                continue
            speed = float(v) if _is_real(v) else math.nan  # type: ignore[arg-type]
            if not math.isfinite(speed) or speed <= 0:
                raise MotionManifoldError(f"set_speed: {v!r} is not a positive speed in m/s")
            self._run.ctx.speeds.check(speed, "set_speed", self.driver.speed.extrapolate)
            start = self.driver.commanded_speed(b)
            if not (math.isfinite(start) and start > 0):  # not walking on command (or stopped):
                # ramp from the walked speed
                start = float(np.clip(walked[b], lo, hi)) if np.isfinite(walked[b]) else speed
            target = SpeedTarget(start, speed, ramp) if ramp else SpeedTarget.hold(speed)
            commands[b] = SpeedCommand(target, target.spec)
        self._apply(commands)

    def set_heading(
        self,
        headings: float | Sequence[float | None] | None,
        speed: float | None = None,
        characters: int | Sequence[int] | None = None,
    ) -> None:
        """Walk towards these absolute headings (degrees; 0 is +z, positive turns left, i.e.
        counter-clockwise seen from above; None: default control), turning as the data's turning
        trials turn, at ``speed`` m/s (None: the speed commanded now, or else the speed walked
        now). Needs training trials that turn (CMU subject 16); ``characters`` as for
        :meth:`set_speed`."""
        self._steer(headings, speed, characters, "set_heading")

    def set_turn(
        self,
        degrees: float | Sequence[float | None] | None,
        speed: float | None = None,
        characters: int | Sequence[int] | None = None,
    ) -> None:
        """Turn by these angles (degrees, positive = left, at most 360) from the current heading,
        then walk straight on; ``speed`` and ``characters`` as for :meth:`set_heading`."""
        self._steer(degrees, speed, characters, "set_turn")

    def _steer(
        self, angles: object, speed: float | None, characters: int | Sequence[int] | None, what: str
    ) -> None:
        if speed is not None:
            if not (_is_real(speed) and math.isfinite(speed) and speed > 0):
                raise MotionManifoldError(f"{what}: speed {speed!r} is not a positive speed in m/s")
            self._run.ctx.speeds.check(float(speed), what, self.driver.speed.extrapolate)
        commands: dict[int, Command] = {}
        for b, a in self._values(angles, what, characters).items():
            if a is None:
                commands[b] = None
                continue
            if not (_is_real(a) and math.isfinite(a)):  # type: ignore[arg-type]
                raise MotionManifoldError(f"{what}: {a!r} is not an angle in degrees")
            v = float(speed) if speed is not None else self.driver.commanded_speed(b)
            if v == 0.0:  # stopped (StopCommand): there is no speed to keep
                raise MotionManifoldError(
                    f"{what}: character {b} has stopped; give a 'speed' (m/s) to walk on"
                )
            held = SpeedTarget.hold(v) if math.isfinite(v) else None
            try:
                if what == "set_turn":
                    target = HeadingTarget(held, turn=float(a))  # type: ignore[arg-type]
                else:
                    target = HeadingTarget(held, heading=float(a))  # type: ignore[arg-type]
            except MotionManifoldError as e:
                raise MotionManifoldError(f"{what}: {e}") from None
            commands[b] = HeadingCommand(target, target.spec)
        self._apply(commands)

    def stop(self, characters: int | Sequence[int] | None = None) -> None:
        """Come to a stop as the data's stopping trials do (the one nearest each character's
        speed), then stand; a later command walks on. Needs stopping trials (CMU subject 16);
        ``characters`` as for :meth:`set_speed`."""
        commands: dict[int, Command] = {b: StopCommand() for b in self._values(None, "stop", characters)}
        self._apply(commands)

    def set_target(
        self, targets: Target | Sequence[Target], characters: int | Sequence[int] | None = None
    ) -> None:
        """Follow these targets: a trial name, a latent point, or None (default control);
        ``characters`` as for :meth:`set_speed`."""
        ctx = self._run.ctx
        commands: dict[int, Command] = {}
        for b, t in self._values(targets, "set_target", characters, points=True).items():
            if t is None:
                commands[b] = None
            elif isinstance(t, str):
                if t not in ctx.track_names:
                    raise MotionManifoldError(
                        f"set_target: no trial {t!r} (trials: {', '.join(ctx.track_names)})"
                    )
                commands[b] = TrackCommand(ctx.track_index(t), t)
            elif _is_point(t):
                point = tuple(float(v) for v in np.asarray(t, dtype=np.float64))
                if len(point) != ctx.latent.dim or not all(math.isfinite(v) for v in point):
                    raise MotionManifoldError(
                        f"set_target: a latent point needs {ctx.latent.dim} finite values, got {t!r}"
                    )
                commands[b] = PointCommand(point, ",".join(f"{v:g}" for v in point))
            else:
                raise MotionManifoldError(
                    f"set_target: {t!r} is neither a trial name, a latent point nor None"
                )
        self._apply(commands)

    def _apply(self, commands: dict[int, Command]) -> None:
        """The characters' commands at once, after all were checked (nothing half-applied)."""
        for b, cmd in commands.items():
            self.driver.command(b, cmd)

    def add(
        self,
        starts: Sequence[str],
        positions: Sequence[Sequence[float]] | None = None,
        headings: Sequence[float] | None = None,
    ) -> list[int]:
        """More characters, started as :meth:`Run.controller` starts them and with this crowd's
        settings, stepped with the others from the next step on; their indices."""
        default, speed, precision, compile, confine, gate, joints = self._options
        new = self._run.controller(
            starts, default, speed, precision, compile, positions, headings, confine, gate, joints
        )
        first = self.batch
        self.join(new)
        return list(range(first, self.batch))

    def remove(self, index: int | Sequence[int]) -> None:
        """Drop these characters; the others keep their order (and renumber from 0)."""
        self.split(index)

    def split(self, index: int | Sequence[int]) -> Crowd:
        """These characters (in this order) as a crowd of their own, taken out of this one: they
        keep their state and commands, and can be stepped apart (a paused group) and joined again."""
        chosen = self._indices(index, "split")
        out = self._take(chosen)
        self._keep([b for b in range(self.batch) if b not in set(chosen)])
        return out

    def join(self, other: Crowd) -> None:
        """Append ``other``'s characters (a copy of their state and commands; ``other`` is left
        as it was) to this crowd, after its own."""
        if not isinstance(other, Crowd):
            raise MotionManifoldError(f"join: {other!r} is not a Crowd")
        if other._run is not self._run:
            raise MotionManifoldError("join: the crowds drive different runs")
        if (other._options[:3], other._options[4:]) != (self._options[:3], self._options[4:]):
            raise MotionManifoldError(
                "join: the crowds have different default, speed, precision, confine or gate settings"
            )
        frame = self.frame
        self.driver.extend(other.driver)
        self._xz = np.concatenate([self._xz, other._xz])
        self._heading = np.concatenate([self._heading, other._heading])
        self.frame = Frame(
            np.concatenate([frame.root, other.frame.root]),
            np.concatenate([frame.heading, other.frame.heading]),
            np.concatenate([frame.speed, other.frame.speed]),
            np.concatenate([frame.commanded, other.frame.commanded]),
            torch.cat([frame._latent, other.frame._latent.to(frame._latent.device)]),
            torch.cat([frame._pose, other.frame._pose.to(frame._pose.device)]),
            self._run,
        )

    def _indices(self, index: int | Sequence[int], what: str) -> list[int]:
        chosen: list[object] = [index] if _is_int(index) else list(index)  # type: ignore[arg-type]
        ok = all(_is_int(b) and 0 <= b < self.batch for b in chosen)  # type: ignore[operator]
        if not ok or len(set(chosen)) != len(chosen):
            raise MotionManifoldError(f"{what}: {index!r} are not distinct characters of 0..{self.batch - 1}")
        return [int(b) for b in chosen]  # type: ignore[call-overload]

    def _take(self, index: list[int]) -> Crowd:
        out = copy.copy(self)
        out.driver = self.driver.take(index)
        out._xz, out._heading = self._xz[index].copy(), self._heading[index].copy()
        out.frame = self.frame.take(index)
        return out

    def _keep(self, index: list[int]) -> None:
        kept = self._take(index)
        self.driver, self._xz, self._heading, self.frame = kept.driver, kept._xz, kept._heading, kept.frame

    def release(self) -> None:
        """Every character back to default control."""
        for b in range(self.batch):
            self.driver.command(b, None)

    def commanded(self) -> Array:
        """(B,) each character's commanded speed now (m/s; NaN where not under a speed command)."""
        return self.driver.commanded_speeds()

    def commanded_headings(self) -> Array:
        """(B,) each character's goal heading now (degrees in [-180, 180), 0 = +z, + left; NaN
        where it has none): a turn's or a heading command's, and on data that turns a speed
        command's, which keeps the heading it starts with."""
        return wrapped_degrees(self.driver.goal)

    def commands(self) -> list[str]:
        """What each character follows now ("" for default control)."""
        return [self.driver.label(b) for b in range(self.batch)]

    def step(self) -> Frame:
        """One frame (1 / fps s) for every character."""
        if self.batch == 0:
            raise MotionManifoldError("step: the crowd has no characters (add some first)")
        out = self.driver.step()
        self.frame = self._frame(out.latent, out.pose)
        return self.frame

    def run(self, frames: int) -> list[Frame]:
        """``frames`` steps under the current commands."""
        if not _is_int(frames) or frames < 0:
            raise MotionManifoldError(f"run: frames must be >= 0, got {frames}")
        return [self.step() for _ in range(frames)]

    def _frame(self, latent_t: torch.Tensor, pose_t: torch.Tensor) -> Frame:
        # the controller makes new tensors every step, so the frame may keep these as they are
        t = pose_t.detach()
        # on a CPU read as an array whole (a torch slice costs more than the kernel); elsewhere
        # the root's columns alone are copied to the host. Frame 0 is the start state: decoding
        # ignores its velocities too
        pose = (t if t.device.type == "cpu" else t[:, :ROOT_SCALARS].cpu()).numpy()
        root = world_root(self._xz, self._heading, pose, self._run.frames.stats, self._fps, self._started)
        walked, commanded = self.driver.walked_speed(), self.driver.commanded_speeds()
        return Frame(root, self._heading.copy(), walked, commanded, latent_t, pose_t, self._run)


class Recording:
    """One character's frames as they were stepped, kept to be written as BVH: the last ``limit``
    frames (None: all), in preallocated float32 arrays (a long live session stays bounded)."""

    def __init__(self, run: Run, limit: int | None = None, name: str = "recording") -> None:
        if limit is not None and (not _is_int(limit) or limit < 1):
            raise MotionManifoldError(f"Recording: limit must be >= 1 frames or None, got {limit!r}")
        self._run, self.limit, self.name = run, limit, name
        width = len(run.frames.stats.mean)
        size = 256 if limit is None else min(limit, 256)
        self._pose = np.zeros((size, width), dtype=np.float32)
        self._place = np.zeros((size, 3))  # root x, z and heading: where the kept frames start
        self._next = 0  # frames added in all

    def __len__(self) -> int:
        return self._next if self.limit is None else min(self._next, self.limit)

    def add(self, frame: Frame, character: int = 0) -> None:
        """Keep ``character``'s part of ``frame``."""
        if self.limit is None and self._next == len(self._pose):  # grow by doubling
            self._pose = np.concatenate([self._pose, np.zeros_like(self._pose)])
            self._place = np.concatenate([self._place, np.zeros_like(self._place)])
        elif self.limit is not None and self._next >= len(self._pose) and len(self._pose) < self.limit:
            grow = min(len(self._pose), self.limit - len(self._pose))
            self._pose = np.concatenate([self._pose, np.zeros((grow, self._pose.shape[1]), np.float32)])
            self._place = np.concatenate([self._place, np.zeros((grow, 3))])
        slot = self._next % len(self._pose)
        self._pose[slot] = frame.pose[character]
        root = frame.root[character]
        self._place[slot] = root[0], root[2], frame.heading[character]
        self._next += 1

    def _ordered(self) -> tuple[Array, Array]:
        size, n = len(self._pose), len(self)
        start = (self._next - n) % size
        order = (start + np.arange(n)) % size
        return self._pose[order].astype(np.float64), self._place[order]

    def copy(self) -> Recording:
        """A copy that later :meth:`add` calls leave as it is (to write while recording goes on)."""
        out = copy.copy(self)
        out._pose, out._place = self._pose.copy(), self._place.copy()
        return out

    def to_motion(self, foot_lock: bool = False) -> Motion:
        """The kept frames as a Motion on the source skeleton, placed where they were (``foot_lock``
        as for :meth:`Run.to_motion`)."""
        if len(self) == 0:
            raise MotionManifoldError(f"{self.name}: nothing recorded")
        poses, place = self._ordered()
        motion = self._run.frames.decode(poses, RootStart(*(float(v) for v in place[0])), self.name)
        return _locked(motion, foot_lock)

    def write_bvh(self, path: str | Path, foot_lock: bool = False) -> Path:
        """The kept frames as a BVH file (atomically written)."""
        out = _bvh_path(path)
        write_bvh(self.to_motion(foot_lock), out)
        return out


def _locked(motion: Motion, foot_lock: object) -> Motion:
    if not isinstance(foot_lock, bool):
        raise MotionManifoldError(f"foot_lock must be True or False, got {foot_lock!r}")
    return lock_feet(motion) if foot_lock else motion


def _bvh_path(path: str | Path) -> Path:
    out = Path(path)
    if not out.parent.is_dir():
        raise MotionManifoldError(f"{out}: folder {out.parent} does not exist")
    if out.suffix.lower() != ".bvh":
        raise MotionManifoldError(f"{out}: name a .bvh file")
    return out


def _numpy(t: torch.Tensor) -> Array:
    """A float64 copy on the CPU (the frame must not change when the controller steps on)."""
    return np.array(t.detach().cpu().numpy(), dtype=np.float64)


def _placement(
    values: Sequence[Sequence[float]] | Sequence[float], batch: int, width: int, what: str
) -> Array:
    """Per-character placement values as (batch, width), checked."""
    try:  # a copy: the crowd moves its positions and headings on in place
        a = np.array(values, dtype=np.float64)
    except (TypeError, ValueError):
        a = np.zeros(0)
    if a.size != batch * width or not np.all(np.isfinite(a)):
        raise MotionManifoldError(
            f"controller: {what} needs {batch} finite {'(x, z) pairs' if width == 2 else 'values'}"
        )
    return a.reshape(batch, width)


def _is_point(value: object) -> bool:
    return isinstance(value, (list, tuple, np.ndarray)) and len(value) > 0 and all(_is_real(v) for v in value)


def _is_real(value: object) -> bool:
    """A real number (numpy's too), not a bool."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def _is_int(value: object) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_))
