"""Heading as a control, beside speed: turn by an angle, or walk towards a direction. Beyond the
paper, whose model only walks straight.

A turn is not made by rotating the root (the feet would slide): the character follows the turning
rows of a training trial that turns to that side (see :mod:`.styles`), a 90-degree turn for a large
heading error and a veer for a small one, the trial nearest the commanded speed. It enters the
turn at the row nearest its state among the turn's first rows, so from wherever it is in its
stride, then moves on through the trial at most one row per frame, each new state pulled to the
trial's next one (``pull``, ``veer_pull``; see ``Driver._turn_rows``). Once the heading error is
within ``within`` degrees beyond what the turn still carries (the current yaw rate times ``lead``
seconds) it goes back to walking straight at the commanded speed (the speed blend of
:mod:`.speed`); a character under a heading command that drifts more than ``engage`` degrees off
its goal turns back (with a veer). Headings are in degrees here and radians inside the driver; +
is to the left (yaw about +y), 0 the character's start direction unless the caller places it
otherwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..errors import MotionManifoldError
from .speed import SpeedTarget, parse_speed

Array = NDArray[np.float64]


@dataclass(frozen=True)
class HeadingConfig:
    engage: float = 6.0  # degrees of heading error from which a character turns (10: see the README)
    within: float = 3.0  # degrees of error (beyond what the yaw carries) at which a turn ends
    sharp: float = 60.0  # from this error (degrees) a 90-degree turn trial, below it a veer
    lead: float = 0.0  # seconds: the turn ends when the error is below |yaw rate| x lead (0.3: README)
    smooth: float = 0.25  # seconds: time constant of the yaw rate the lead is computed from
    enter: float = 0.3  # seconds before the turning span from which a turn window may start
    ahead: int = 1  # rows a turn window may move on per step (more skips rows, and their yaw)
    stall: int = 2  # steps a turn window may stay on one row before it is moved on
    # like SynthesisConfig.track_gain for the turn's trial: each new state moves this fraction of
    # the way to the successor of the turn window's last row (0: DYN alone); ``pull`` for a
    # 90-degree turn or a stop (1: the data's own turn, as DYN alone follows it only a little),
    # ``veer_pull`` for a veer, the small corrections that keep a heading (more slows speed changes)
    pull: float = 1.0
    veer_pull: float = 0.5
    # which of the 90-degree turning trials (of the side) a turn follows: "speed", the one nearest
    # the commanded speed; "turn", of those within ``band`` (relative) of it, the one whose turn,
    # as the GP mean decodes it along the trial's latents, is nearest the error (veers: by speed)
    choose: str = "turn"
    band: float = 0.3
    # on data with turning trials, a speed command (and the hold of a straight trial) keeps the
    # heading it starts at, turning back with a veer when it drifts (False: the speed blend alone)
    keep: bool = True
    # beyond the paper: a character on a turn trial's row (``pull`` 1, so its state is that row's)
    # turns as the trial did there, its root's yaw rate the recorded one; the pose stays the GP
    # mean's. The GP mean's yaw, smoothed over the frames nearby, turns 16_17's 93 degrees by 76
    # on subject 16, so that a turn ended short and finished with a slow veer; with the data's yaw
    # the turn trial is chosen (``choose="turn"``) by the turn it makes from the row it enters at
    # (False: the decoded yaw, and the choice by the whole trial's decoded turn)
    data_yaw: bool = True
    # beyond the paper: the same character's pose (all but the root's yaw rate, data_yaw's) is
    # the trial's recorded frame of that row (a stop's too, and a standing one's last frame),
    # faded in and out over ``pose_fade`` seconds as an offset from the GP mean (whose feet slide:
    # the GP mean along subject 16's own latents skates 0.76 against the recorded frames' 0.38);
    # False: the GP mean's pose
    data_pose: bool = True
    pose_fade: float = 0.15
    # beyond the paper: a character that enters a turn, veer or stop window has its state pulled
    # onto that trial's rows at once, and its pose jumped (a joint moved 0.22 m in a frame on
    # entering a walking turn, 0.5 m on a stop from a jog; the real trials' most 0.12 m). The jump
    # is carried as an offset from the new pose that decays to 0 over ``inertia`` seconds (an
    # inertialization, as motion matching does at its transitions); the root's motion, and so
    # every control decision, is left as it is. 0: off. 0.1 s against 0.25: the same pops gone,
    # less skating added (a held pose on a moving root slides its feet; bench_turning.py)
    inertia: float = 0.1

    def __post_init__(self) -> None:
        if not (0 <= self.within < self.engage < self.sharp <= 180):
            raise MotionManifoldError(
                f"heading thresholds must be 0 <= within < engage < sharp <= 180, got {self}"
            )
        if not (self.lead >= 0 and self.smooth > 0 and self.enter >= 0):
            raise MotionManifoldError(
                f"heading lead and entry must be >= 0 s and smoothing > 0 s, got {self}"
            )
        if self.choose not in ("speed", "turn") or not self.band >= 0:
            raise MotionManifoldError(f"heading choose must be speed or turn (band >= 0), got {self}")
        if not (0.0 <= self.pull <= 1.0 and 0.0 <= self.veer_pull <= 1.0):
            raise MotionManifoldError(f"heading pulls must be in [0, 1], got {self.pull}, {self.veer_pull}")
        if not (self.pose_fade >= 0 and self.inertia >= 0):
            raise MotionManifoldError(
                f"heading pose_fade and inertia must be >= 0 s, got {self.pose_fade}, {self.inertia}"
            )
        if self.ahead < 1 or self.stall < 1:
            raise MotionManifoldError(f"a turn window moves on by >= 1 row after >= 1 step, got {self}")


@dataclass(frozen=True)
class HeadingTarget:
    """A heading command: ``turn`` degrees from the heading at the command's first frame, or an
    absolute ``heading`` (degrees), at a commanded ``speed`` (None: the speed walked when the
    command starts)."""

    speed: SpeedTarget | None = None
    turn: float | None = None
    heading: float | None = None

    def __post_init__(self) -> None:
        if (self.turn is None) == (self.heading is None):
            raise MotionManifoldError("a heading command needs exactly one of turn= and heading=")
        angle = self.turn if self.turn is not None else self.heading
        assert angle is not None
        if not math.isfinite(angle):
            raise MotionManifoldError(f"a heading command's angle must be finite, got {angle}")
        if self.turn is not None and abs(self.turn) > 360:
            raise MotionManifoldError(f"turn={self.turn:g}: at most one full turn (|turn| <= 360 degrees)")

    @property
    def spec(self) -> str:
        """As written on the command line (``speed=1,turn=90``; a ramp's length as +COUNT)."""
        parts = [] if self.speed is None else [self.speed.spec]
        parts.append(f"turn={self.turn:g}" if self.turn is not None else f"heading={self.heading:g}")
        return ",".join(parts)

    def goal(self, heading: float) -> float:
        """The goal heading (radians) of a command that starts at ``heading`` (radians)."""
        if self.turn is not None:
            return heading + math.radians(self.turn)
        assert self.heading is not None
        return math.radians(self.heading)


KEYS = ("speed", "turn", "heading")


def is_heading_spec(text: str) -> bool:
    """Whether a control target is a heading command (``turn=`` or ``heading=`` among its parts)."""
    return any(p.strip().lower().startswith(("turn=", "heading=")) for p in text.split(","))


def parse_heading(text: str, count: int | None, what: str) -> HeadingTarget:
    """``speed=1.0,turn=90``, ``turn=-90``, ``heading=-45``, ``speed=1.0..1.8,heading=30`` (then
    ``count`` is the ramp's length in frames)."""
    values: dict[str, str] = {}
    for part in text.split(","):
        key, eq, value = part.strip().partition("=")
        key = key.lower()
        if not eq or key not in KEYS or not value:
            raise MotionManifoldError(
                f"{what}: expected speed=M/S,turn=DEGREES or heading=DEGREES, got {part.strip()!r}"
            )
        if key in values:
            raise MotionManifoldError(f"{what}: {key}= given twice")
        values[key] = value
    speed = parse_speed(f"speed={values['speed']}", count, what) if "speed" in values else None
    angles: dict[str, float] = {}
    for key in ("turn", "heading"):
        if key in values:
            try:
                angles[key] = float(values[key])
            except ValueError:
                raise MotionManifoldError(
                    f"{what}: {key}={values[key]!r} is not a number of degrees"
                ) from None
    if len(angles) != 1:
        raise MotionManifoldError(f"{what}: give exactly one of turn= and heading=")
    try:
        return HeadingTarget(speed, angles.get("turn"), angles.get("heading"))
    except MotionManifoldError as e:
        raise MotionManifoldError(f"{what}: {e}") from None


def wrap(angle: Array) -> Array:
    """Angles (radians) wrapped to [-pi, pi)."""
    return np.asarray((np.asarray(angle) + math.pi) % (2 * math.pi) - math.pi, dtype=np.float64)


def wrapped_degrees(angle: Array) -> Array:
    """Angles (radians) in degrees, wrapped to [-180, 180) (as commands state them); NaN stays NaN."""
    return np.asarray(np.degrees(wrap(angle)), dtype=np.float64)


def steer(
    error: Array, turning: NDArray[np.int64], side: NDArray[np.int64], rate: Array, cfg: HeadingConfig
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Which characters start a turn and which end theirs this frame. ``error`` (B,): goal minus
    heading (radians, wrapped); ``turning`` (B,): the trial each one turns with (-1: none);
    ``side`` (B,): the side of that turn; ``rate`` (B,): the smoothed yaw rate (rad/s). A turn ends
    when the error is within what the turn still carries (|rate| x lead) and ``within`` degrees, or
    has changed sides; one
    starts when the error exceeds ``engage`` beyond what the current yaw carries (so that a turn
    just ended, still rotating, does not start again)."""
    on = turning >= 0
    carried = np.abs(rate) * cfg.lead
    done = on & ((np.abs(error) <= carried + math.radians(cfg.within)) | (np.sign(error) != side))
    start = ~on & (np.abs(error) > math.radians(cfg.engage) + carried)
    return start, done
