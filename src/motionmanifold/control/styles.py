"""What each training trial does, measured from its features: walks straight, veers, turns or
stops, at what speed, and which of its rows make the turn. Beyond the paper (which walks straight).

Speed control blends straight trials only (a veer or a turn blended in would bend the path, and a
stop's mean speed understates its walk); heading control follows the turning rows of a veer or a
90-degree turn to that side (see :mod:`.heading`). On subject 07 every trial is straight; subject 16
has veers of 30-50 degrees, 90-degree turns and stops (its README lists them).

The measures are the features' own: the heading change is the summed yaw rate (the same sum that
decoding integrates), the turning rows are where the yaw rate, averaged over ``smooth`` seconds,
exceeds ``section`` of its peak (one contiguous span: from the first such row to the last).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..errors import MotionManifoldError
from ..features.frames import PoseFrames
from ..features.pose import FORWARD, YAW_RATE

Array = NDArray[np.float64]

STRAIGHT, VEER, TURN, STOP = "straight", "veer", "turn", "stop"


@dataclass(frozen=True)
class StyleConfig:
    straight: float = 15.0  # a trial turning less than this (degrees) walks straight
    turn: float = 60.0  # from this (degrees) a trial turns; between the two it veers
    stop: float = 0.3  # a trial whose last `smooth` seconds are slower than this (m/s) stops
    smooth: float = 0.5  # seconds the yaw rate (and the end speed) is averaged over
    section: float = 0.3  # the turning rows: the smoothed yaw rate above this fraction of its peak

    def __post_init__(self) -> None:
        if not 0 < self.straight < self.turn:
            raise MotionManifoldError(f"style thresholds must be 0 < straight < turn, got {self}")
        if not (self.smooth > 0 and 0 < self.section < 1 and self.stop >= 0):
            raise MotionManifoldError(f"style smoothing and section must be > 0 and in (0, 1), got {self}")


@dataclass(frozen=True)
class TrialStyle:
    """One trial: its kind, its heading change (degrees, + = left), its mean forward speed (m/s),
    the rows (of the stacked trials) of its turning span ``[lo, hi)`` (of a stop, its stopping
    rows, from the last at half its top speed to its end; the whole trial when it neither turns
    nor stops) and the mean yaw rate over that span (degrees per second)."""

    name: str
    kind: str
    turn: float
    speed: float
    rows: tuple[int, int]
    rate: float

    @property
    def side(self) -> int:
        """+1 for a turn or veer to the left, -1 to the right, 0 for one that does not turn."""
        return 0 if self.kind in (STRAIGHT, STOP) else (1 if self.turn > 0 else -1)


def _smoothed(values: Array, width: int) -> Array:
    if len(values) < width:
        return np.full_like(values, values.mean() if len(values) else 0.0)
    kernel = np.ones(width) / width
    return np.convolve(values, kernel, mode="same")


def classify(
    yaw_rate: Array, forward: Array, bounds: Sequence[int], names: Sequence[str], fps: float, cfg: StyleConfig
) -> tuple[TrialStyle, ...]:
    """The style of every trial from its raw (not standardized) yaw rate (rad/s) and forward root
    velocity (m/s), both (N,), trial k being rows ``bounds[k]:bounds[k + 1]``."""
    width = max(1, round(cfg.smooth * fps))
    out = []
    for k, name in enumerate(names):
        lo, hi = int(bounds[k]), int(bounds[k + 1])
        omega, v = yaw_rate[lo:hi], forward[lo:hi]
        # frame 0's velocities copy frame 1's (features/pose.py): the heading changes from frame 1
        turn = math.degrees(float(omega[1:].sum()) / fps)
        speed = float(v[1:].mean()) if hi - lo > 1 else float(v.mean())
        end = float(v[-width:].mean())
        if end < cfg.stop:
            kind = STOP
        elif abs(turn) < cfg.straight:
            kind = STRAIGHT
        else:
            kind = TURN if abs(turn) >= cfg.turn else VEER
        rows, rate = (lo, hi), turn / max((hi - lo) / fps, 1e-9)
        if kind == STOP:
            # the stopping rows: from the last row at half the trial's top (smoothed) speed on
            sv = _smoothed(v, width)
            fast = np.flatnonzero(sv >= 0.5 * sv.max())
            rows = (lo + (int(fast[-1]) if fast.size else 0), hi)
        if kind in (VEER, TURN):
            smooth = _smoothed(omega, width) * np.sign(turn)
            span = np.flatnonzero(smooth > cfg.section * smooth.max())
            a, b = lo + int(span[0]), lo + int(span[-1]) + 1
            if b - a >= 2:
                rows = (a, b)
                rate = math.degrees(float(omega[a - lo : b - lo].mean()))
        out.append(TrialStyle(name, kind, turn, speed, rows, rate))
    return tuple(out)


def trial_styles(frames: PoseFrames, cfg: StyleConfig | None = None) -> tuple[TrialStyle, ...]:
    """The style of every trial of a dataset (see :func:`classify`)."""
    raw = frames.stats.unstandardize(frames.Y)
    return classify(
        raw[:, YAW_RATE], raw[:, FORWARD], frames.bounds, frames.names, frames.fps, cfg or StyleConfig()
    )


def of_kind(styles: Sequence[TrialStyle], kinds: Sequence[str], side: int | None = None) -> list[int]:
    """Indices of the trials of these kinds (and, given, turning to this side)."""
    return [k for k, s in enumerate(styles) if s.kind in kinds and (side is None or s.side == side)]


def nearest_in_speed(styles: Sequence[TrialStyle], candidates: Sequence[int], speed: float) -> int:
    """The candidate trial whose mean speed is nearest ``speed`` (the first of equals)."""
    if not candidates:
        raise MotionManifoldError("no trial to choose from")
    return min(candidates, key=lambda k: abs(styles[k].speed - speed))


def speed_trials(styles: Sequence[TrialStyle], speeds: Sequence[float]) -> list[int]:
    """The trials speed control blends: the straight ones, or every trial where fewer than two
    straight trials of different speeds exist (``speeds``: each trial's, what the map is made of)."""
    straight = of_kind(styles, (STRAIGHT,))
    if len({speeds[k] for k in straight}) < 2:
        return list(range(len(styles)))
    return straight
