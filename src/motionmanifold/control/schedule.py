"""What a synthesis is asked for: where it starts and which control states steer it when.

- A start ``TRIAL@PHASE`` is a frame of a training trial, ``PHASE`` in [0, 1) its position as a
  fraction of the trial's length (the paper's "phase" of a sequence); ``x1,x2,...`` is a latent point.
- A control segment ``FRAME:TARGET+COUNT`` steers frames FRAME .. FRAME+COUNT-1 towards TARGET, a
  trial name, a motion file (``.amc`` or ``.bvh``, see :mod:`.targets`) or a latent point
  ``x1,x2,...``; ``FRAME:TARGET`` (no count) holds until the next
  segment starts or the synthesis ends. Frames outside every segment are under default control.
- A speed target (see :mod:`.speed`): ``FRAME:speed=1.4`` holds 1.4 m/s (``+COUNT``: for COUNT
  frames, like any target); ``FRAME:speed=1.0..1.8+240`` ramps from 1.0 to 1.8 m/s over 240
  frames and then holds 1.8 until the next segment or the end (for a ramp, +COUNT is its length).
- A heading target (see :mod:`.heading`): ``FRAME:speed=1.0,turn=90`` turns 90 degrees left
  (negative: right) at 1.0 m/s and walks on straight; ``FRAME:heading=-45`` walks towards -45
  degrees (0: the start direction), at the speed walked when it starts unless speed= says.
- ``FRAME:stop`` comes to a stop as the data's stopping trials do, and stands.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from itertools import pairwise

import numpy as np
from numpy.typing import NDArray

from ..errors import MotionManifoldError
from .heading import HeadingTarget, is_heading_spec, parse_heading
from .speed import SpeedTarget, parse_speed


@dataclass(frozen=True)
class Start:
    trial: str | None = None
    phase: float = 0.0
    point: tuple[float, ...] | None = None  # a latent point instead of a trial

    def __post_init__(self) -> None:
        if (self.trial is None) == (self.point is None):
            raise MotionManifoldError("a start is either a trial with a phase or a latent point")
        if not (0.0 <= self.phase < 1.0):
            raise MotionManifoldError(f"--start phase must be in [0, 1), got {self.phase}")


@dataclass(frozen=True)
class ControlSegment:
    start: int  # first frame it steers
    count: int | None  # None: until the next segment or the end (see check_request)
    trial: str | None = None
    point: tuple[float, ...] | None = None
    speed: SpeedTarget | None = None
    heading: HeadingTarget | None = None
    stopping: bool = False  # come to a stop (see driver.StopCommand) and stand

    @property
    def speed_target(self) -> SpeedTarget | None:
        """The speed this segment commands (of a speed or a heading target), or None."""
        return self.heading.speed if self.heading is not None else self.speed

    @property
    def stop(self) -> int:
        if self.count is None:
            raise MotionManifoldError(
                f"--control {self.start}:{self.target} holds open-ended; resolve it first"
            )
        return self.start + self.count

    @property
    def spec(self) -> str:
        """The segment as it is written on the command line."""
        ramp = self.speed_target.ramp if self.speed_target is not None else 0
        if ramp:
            return f"{self.start}:{self.target}+{ramp}"
        return f"{self.start}:{self.target}" + ("" if self.count is None else f"+{self.count}")

    @property
    def target(self) -> str:
        if self.stopping:
            return "stop"
        if self.heading is not None:
            return self.heading.spec
        if self.speed is not None:
            return self.speed.spec
        return self.trial if self.trial is not None else ",".join(f"{v:g}" for v in self.point or ())


def _point(text: str, what: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise MotionManifoldError(f"{what}: {text!r} is neither a trial name nor a latent point") from None
    if not all(math.isfinite(v) for v in values):
        raise MotionManifoldError(f"{what}: latent point {text!r} is not finite")
    return values


FILE_SUFFIXES = (".amc", ".bvh")


def is_file_target(text: str) -> bool:
    """Whether a control target names a motion file (see :mod:`.targets`)."""
    return text.lower().endswith(FILE_SUFFIXES)


def _looks_numeric(text: str) -> bool:
    return "," in text or text.lstrip("+-").replace(".", "", 1).replace("e", "", 1).isdigit()


def parse_start(text: str) -> Start:
    """``07_04@0.3`` or a latent point ``0.1,-0.5,0.2``."""
    if "@" in text:
        trial, _, phase = text.rpartition("@")
        try:
            value = float(phase)
        except ValueError:
            raise MotionManifoldError(f"--start {text!r}: phase {phase!r} is not a number") from None
        if not trial:
            raise MotionManifoldError(f"--start {text!r}: no trial before '@'")
        if not (0.0 <= value < 1.0):
            raise MotionManifoldError(f"--start {text!r}: phase must be in [0, 1), got {value}")
        return Start(trial=trial, phase=value)
    if _looks_numeric(text):
        return Start(point=_point(text, "--start"))
    return Start(trial=text, phase=0.0)


SPEED_PREFIX = "speed="


def parse_control(text: str) -> ControlSegment:
    """``100:07_12+20``: from frame 100, 20 frames steered towards trial 07_12; ``100:07_12``: from
    frame 100 on, until the next segment or the end; ``100:speed=1.4``, ``100:speed=1..1.8+240``:
    a speed, held or ramped (see the module)."""
    head, colon, rest = text.partition(":")
    target, plus, count = rest.rpartition("+")
    if not plus or is_file_target(rest):  # a file target's name may hold a "+"
        target, plus, count = rest, "", ""
    if not colon or not target or (plus and not count):
        raise MotionManifoldError(
            f"--control {text!r}: expected FRAME:TARGET[+COUNT], e.g. 100:07_12+20 or 100:07_12"
        )
    try:
        start, n = int(head), (int(count) if count else None)
    except ValueError:
        raise MotionManifoldError(f"--control {text!r}: FRAME and COUNT must be whole numbers") from None
    if start < 1 or (n is not None and n < 1):
        raise MotionManifoldError(f"--control {text!r}: FRAME must be >= 1 and COUNT >= 1")
    if target.lower() == "stop":
        return ControlSegment(start, n, stopping=True)
    if is_heading_spec(target):
        heading = parse_heading(target, n, f"--control {text!r}")
        ramp = heading.speed.ramp if heading.speed is not None else 0
        return ControlSegment(start, None if ramp else n, heading=heading)
    if target.lower().startswith(SPEED_PREFIX):
        speed = parse_speed(target, n, f"--control {text!r}")
        # a ramp's COUNT is its length, and the segment holds on after it
        return ControlSegment(start, None if speed.ramp else n, speed=speed)
    if _looks_numeric(target) and not is_file_target(target):
        return ControlSegment(start, n, point=_point(target, f"--control {text!r}"))
    return ControlSegment(start, n, trial=target)


def check_request(
    start: Start,
    schedule: Sequence[ControlSegment],
    frames: int,
    trials: Sequence[str],
    latent_dim: int,
    start_trials: Sequence[str] | None = None,
) -> list[ControlSegment]:
    """The schedule sorted by frame, after checking it against the trials, the latent dimension and
    the length ``frames`` (frame 0 is the start state), each open-ended segment given the count
    that takes it to the next segment's start or the end."""
    if frames < 2:
        raise MotionManifoldError(f"--frames must be >= 2, got {frames}")
    starts = trials if start_trials is None else start_trials
    for name, point, what, known in [(start.trial, start.point, "--start", starts)] + [
        (s.trial, s.point, f"--control {s.spec}", trials) for s in schedule
    ]:
        if name is not None and name not in known:
            raise MotionManifoldError(f"{what}: no trial {name!r} (trials: {', '.join(known)})")
        if point is not None and len(point) != latent_dim:
            raise MotionManifoldError(f"{what}: a latent point needs {latent_dim} values, got {len(point)}")
    ordered = sorted(schedule, key=lambda s: s.start)
    for i, s in enumerate(ordered):
        if s.start >= frames:
            raise MotionManifoldError(f"--control {s.spec} starts past the end (frame {frames - 1})")
        if s.count is None:
            end = ordered[i + 1].start if i + 1 < len(ordered) else frames
            ordered[i] = replace(s, count=max(end - s.start, 1))
    for s in ordered:
        if s.stop > frames:
            raise MotionManifoldError(
                f"--control {s.spec} runs past the end (frame {s.stop - 1} of {frames})"
            )
    for a, b in pairwise(ordered):
        if b.start < a.stop:
            raise MotionManifoldError(f"--control {a.spec} and {b.spec} overlap")
    return ordered


def point_array(point: tuple[float, ...]) -> NDArray[np.float64]:
    return np.asarray(point, dtype=np.float64)


def start_row(names: Sequence[str], bounds: Sequence[int], start: Start) -> int:
    """The row (of the stacked trials, ``bounds`` as PoseFrames has them) that a trial start is."""
    if start.trial is None or start.trial not in names:
        raise MotionManifoldError(f"--start {start.trial!r}: not a training trial")
    k = list(names).index(start.trial)
    lo, hi = bounds[k], bounds[k + 1]
    return lo + int(start.phase * (hi - lo))


def speed_commands(plan: Sequence[ControlSegment], frames: int) -> NDArray[np.float64]:
    """(frames,) the commanded speed of each frame of a resolved plan (see check_request), NaN
    outside the speed segments."""
    out = np.full(frames, np.nan)
    for seg in plan:
        speed = seg.speed_target
        if speed is not None:
            k = np.arange(seg.start, min(seg.stop, frames))
            out[k] = [speed.at(int(i - seg.start)) for i in k]
    return out
