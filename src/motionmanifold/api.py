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

import math
import numbers
from collections.abc import Sequence
from functools import cached_property
from pathlib import Path

import numpy as np
import torch
from numpy.typing import NDArray

from .control.context import SynthesisContext
from .control.driver import Command, Driver, PointCommand, SpeedCommand, TrackCommand
from .control.schedule import Start, parse_start
from .control.speed import SpeedConfig, SpeedTarget
from .devices import check_device
from .dynamics.run import load_trained
from .errors import MotionManifoldError
from .features.pose import HEIGHT, ROOT_COLUMNS, RootStart, advance_root, pose_rotations
from .mocap.bvh import write_bvh
from .mocap.kinematics import forward_kinematics
from .mocap.motion import Motion
from .mocap.skeleton import Skeleton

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
    governor's window, SpeedConfig.window);
    ``latent`` (B, d) and ``pose`` (B, D, standardized features) as float64 arrays and ``joints``
    (B, J, 3) world joint positions (m, forward kinematics), each made on first access (a game
    loop that reads only the root pays for nothing else)."""

    def __init__(
        self, root: Array, heading: Array, speed: Array, latent: torch.Tensor, pose: torch.Tensor, run: Run
    ) -> None:
        self.root, self.heading, self.speed = root, heading, speed
        self._latent, self._pose, self._run = latent, pose, run

    @cached_property
    def latent(self) -> Array:
        return _numpy(self._latent)

    @cached_property
    def pose(self) -> Array:
        return _numpy(self._pose)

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
    def skeleton(self) -> Skeleton:
        return self.frames.skeleton

    @property
    def recipe(self) -> str:
        return self.ctx.recipe

    def controller(
        self,
        starts: Sequence[str],
        default: str = "own",
        speed: SpeedConfig | None = None,
        precision: str = "float64",
        compile: bool = False,
        positions: Sequence[Sequence[float]] | None = None,
        headings: Sequence[float] | None = None,
    ) -> Crowd:
        """B characters, one per start (``TRIAL@PHASE``, ``TRIAL`` or a latent point ``x1,x2,...``),
        all under default control until commanded. ``default``: "own" (the paper's: a character's
        own latest states) or "hold" (keep following the last trial or speed commanded, first the
        start trial). ``positions`` (B x (x, z), m) and ``headings`` (B, rad) place the characters
        on the ground (default: all at the origin, facing +z). ``speed`` tunes the speed governor,
        ``precision`` "float32" decodes faster, ``compile`` runs the step through torch.compile
        (see control.controller.Controller)."""
        if isinstance(starts, str):
            starts = [starts]
        if not all(isinstance(s, str) for s in starts):
            raise MotionManifoldError(f"controller: starts must be strings like '07_04@0.3', got {starts!r}")
        if speed is not None and not isinstance(speed, SpeedConfig):
            raise MotionManifoldError(f"controller: speed must be a SpeedConfig, got {speed!r}")
        if not starts:
            raise MotionManifoldError(
                "controller: starts is empty; give at least one start, e.g. ['07_04@0.3']"
            )
        parsed = [parse_start(s) for s in starts]
        return Crowd(self, parsed, default, speed, precision, compile, positions, headings)

    def to_motion(self, frames: Sequence[Frame], character: int = 0, name: str = "synthesis") -> Motion:
        """One character's frames as a Motion on the source skeleton, placed where the frames are."""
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
        return self.frames.decode(poses, start, name)

    def write_bvh(self, path: str | Path, frames: Sequence[Frame], character: int = 0) -> Path:
        """One character's frames as a BVH file (atomically written) on the source skeleton."""
        out = Path(path)
        if not out.parent.is_dir():
            raise MotionManifoldError(f"{out}: folder {out.parent} does not exist")
        if out.suffix.lower() != ".bvh":
            raise MotionManifoldError(f"{out}: name a .bvh file")
        write_bvh(self.to_motion(frames, character, out.stem), out)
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
        history = torch.stack([ctx.history(s) for s in starts])
        self.driver = Driver(
            ctx,
            history,
            speed=speed,
            precision=precision,
            compile=compile,
            default=default,
            start_tracks=[None if s.trial is None else ctx.track_index(s.trial) for s in starts],
        )
        B = self.driver.batch
        self._fps = run.fps
        self._xz = np.zeros((B, 2)) if positions is None else _placement(positions, B, 2, "positions")
        self._heading = np.zeros(B) if headings is None else _placement(headings, B, 1, "headings")[:, 0]
        self._started = False
        self.frame = self._frame(self.driver.controller.x, self.driver.controller.pose)
        self._started = True

    @property
    def batch(self) -> int:
        return self.driver.batch

    def _values(self, values: object, what: str, points: bool = False) -> list[object]:
        """One value per character: a list of B, or one value (with ``points``, a list of numbers
        is one latent point) for all."""
        B = self.batch
        if isinstance(values, (list, tuple, np.ndarray)) and not (points and _is_point(values)):
            if len(values) != B:
                raise MotionManifoldError(f"{what}: {len(values)} values for {B} characters")
            return list(values)
        return [values] * B

    def set_speed(self, speeds: float | Sequence[float | None] | None, over: float = 0.0) -> None:
        """Walk at these speeds (m/s, within :attr:`Run.speed_range` unless the SpeedConfig
        extrapolates; None: default control), reached by a linear ramp over ``over`` seconds from
        each character's current command (or its walked speed), then held."""
        if not (_is_real(over) and math.isfinite(over) and over >= 0):
            raise MotionManifoldError(f"set_speed: over must be >= 0 seconds, got {over!r}")
        ramp = round(over * self._fps)
        lo, hi = self._run.speed_range
        walked = self.driver.walked_speed()
        commands: list[Command] = []
        for b, v in enumerate(self._values(speeds, "set_speed")):
            if v is None:
                commands.append(None)
                continue
            speed = float(v) if _is_real(v) else math.nan  # type: ignore[arg-type]
            if not math.isfinite(speed) or speed <= 0:
                raise MotionManifoldError(f"set_speed: {v!r} is not a positive speed in m/s")
            self._run.ctx.speeds.check(speed, "set_speed", self.driver.speed.extrapolate)
            start = self.driver.commanded_speed(b)
            if not math.isfinite(start):  # not under a speed command: ramp from the walked speed
                start = float(np.clip(walked[b], lo, hi)) if np.isfinite(walked[b]) else speed
            target = SpeedTarget(start, speed, ramp) if ramp else SpeedTarget.hold(speed)
            commands.append(SpeedCommand(target, target.spec))
        self._apply(commands)

    def set_target(self, targets: Target | Sequence[Target]) -> None:
        """Follow these targets: a trial name, a latent point, or None (default control)."""
        ctx = self._run.ctx
        commands: list[Command] = []
        for t in self._values(targets, "set_target", points=True):
            if t is None:
                commands.append(None)
            elif isinstance(t, str):
                if t not in ctx.track_names:
                    raise MotionManifoldError(
                        f"set_target: no trial {t!r} (trials: {', '.join(ctx.track_names)})"
                    )
                commands.append(TrackCommand(ctx.track_index(t), t))
            elif _is_point(t):
                point = tuple(float(v) for v in np.asarray(t, dtype=np.float64))
                if len(point) != ctx.latent.dim or not all(math.isfinite(v) for v in point):
                    raise MotionManifoldError(
                        f"set_target: a latent point needs {ctx.latent.dim} finite values, got {t!r}"
                    )
                commands.append(PointCommand(point, ",".join(f"{v:g}" for v in point)))
            else:
                raise MotionManifoldError(
                    f"set_target: {t!r} is neither a trial name, a latent point nor None"
                )
        self._apply(commands)

    def _apply(self, commands: list[Command]) -> None:
        """Every character's command at once, after all were checked (nothing half-applied)."""
        for b, cmd in enumerate(commands):
            self.driver.command(b, cmd)

    def release(self) -> None:
        """Every character back to default control."""
        for b in range(self.batch):
            self.driver.command(b, None)

    def commands(self) -> list[str]:
        """What each character follows now ("" for default control)."""
        return [self.driver.label(b) for b in range(self.batch)]

    def step(self) -> Frame:
        """One frame (1 / fps s) for every character."""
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
        stats = self._run.frames.stats
        scalars = _numpy(pose_t[:, :ROOT_SCALARS]) * stats.std[:ROOT_SCALARS] + stats.mean[:ROOT_SCALARS]
        if self._started:  # frame 0 is the start state: decoding ignores its velocities too
            self._xz, self._heading = advance_root(self._xz, self._heading, scalars, self._fps)
        root = np.empty((len(scalars), 3))
        root[:, 0], root[:, 1], root[:, 2] = self._xz[:, 0], scalars[:, HEIGHT], self._xz[:, 1]
        return Frame(root, self._heading.copy(), self.driver.walked_speed(), latent_t, pose_t, self._run)


def _numpy(t: torch.Tensor) -> Array:
    """A float64 copy on the CPU (the frame must not change when the controller steps on)."""
    return np.array(t.detach().cpu().numpy(), dtype=np.float64)


def _placement(
    values: Sequence[Sequence[float]] | Sequence[float], batch: int, width: int, what: str
) -> Array:
    """Per-character placement values as (batch, width), checked."""
    try:
        a = np.asarray(values, dtype=np.float64)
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
