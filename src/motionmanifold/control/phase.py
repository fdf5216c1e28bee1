"""Gait phase of every training frame, and the phase alignment of target control.

The gait phase of a frame is its position in the stride of the right foot: 0 at a touch-down of the
right foot (the first frame of a contact, :mod:`features.contacts`), rising linearly to 1 at the next.
Before the first and after the last touch-down of a trial the phase is extrapolated with the
nearest stride's period.

Alignment rule (target control): a character's current phase is the phase of the training frame
whose latent is nearest to its current state; the target trial's control window then ends at the
frame of that trial whose phase is closest (circularly) to it, among the frames with a full history
of n states, and advances one frame per step. When it would run past the trial's end it jumps back
to the row with the phase the next frame would have, at least half a stride earlier, so any segment
length works.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import pairwise

import numpy as np
from numpy.typing import NDArray

from ..errors import DatasetError
from ..features.contacts import _runs, foot_contacts
from ..features.frames import PoseFrames

Array = NDArray[np.float64]


def stride_phase(touchdowns: NDArray[np.int64], n: int) -> Array:
    """Phase in [0, 1) of frames 0..n-1 from the touch-down frames of one foot (at least two)."""
    t = np.arange(n, dtype=np.float64)
    td = np.asarray(touchdowns, dtype=np.float64)
    k = np.clip(np.searchsorted(td, t, side="right") - 1, 0, len(td) - 2)
    phase = (t - td[k]) / (td[k + 1] - td[k])
    return np.asarray(np.mod(phase, 1.0), dtype=np.float64)


def circular_distance(a: Array | float, b: Array | float) -> Array:
    d = np.abs(np.asarray(a) - np.asarray(b)) % 1.0
    return np.asarray(np.minimum(d, 1.0 - d), dtype=np.float64)


@dataclass(frozen=True, eq=False)
class GaitPhases:
    """Per training frame: its gait phase; per trial: its rows and mean stride period (frames)."""

    phase: Array  # (N,)
    bounds: tuple[int, ...]
    periods: Array  # (K,) frames

    @classmethod
    def from_frames(cls, frames: PoseFrames, foot: str = "right") -> GaitPhases:
        phase = np.empty(frames.Y.shape[0])
        periods = []
        for k, (lo, hi) in enumerate(pairwise(frames.bounds)):
            motion = frames.decode(frames.Y[lo:hi], frames.starts[k], frames.names[k])
            pos = motion.joint_positions()
            flags = foot_contacts(pos, motion.skeleton, motion.fps).contacts[foot]
            td = np.array([s for s, _ in _runs(flags) if s > 0], dtype=np.int64)
            if len(td) < 2:
                raise DatasetError(
                    f"trial {frames.names[k]!r}: fewer than two {foot}-foot touch-downs, no gait phase"
                )
            phase[lo:hi] = stride_phase(td, hi - lo)
            periods.append(float(np.mean(np.diff(td))))
        return cls(phase, tuple(frames.bounds), np.asarray(periods))

    def align(self, trial: int, phase: float, n: int, before: int | None = None) -> int:
        """Row of trial ``trial`` whose phase is closest to ``phase``, among the rows with n - 1 rows
        of the trial before them (where the trial is that long) and below ``before``."""
        lo, hi = self.bounds[trial], self.bounds[trial + 1]
        first = min(lo + n - 1, hi - 1)
        last = hi if before is None else max(min(before, hi), first + 1)
        rows = np.arange(first, last)
        return int(rows[np.argmin(circular_distance(self.phase[rows], phase))])

    def advance(self, trial: int, row: int, n: int) -> int:
        """The next row of a target track: row + 1, or at the trial's end the row with the phase
        that row + 1 would have, at least half a stride earlier."""
        hi = self.bounds[trial + 1]
        if row + 1 < hi:
            return row + 1
        period = float(self.periods[trial])
        return self.align(trial, float(self.phase[row] + 1.0 / period) % 1.0, n, hi - int(period / 2))
