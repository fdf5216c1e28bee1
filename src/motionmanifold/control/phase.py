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

import logging
from dataclasses import dataclass
from itertools import pairwise

import numpy as np
from numpy.typing import NDArray

from ..errors import DatasetError
from ..features.contacts import _runs, foot_contacts
from ..features.frames import PoseFrames

Array = NDArray[np.float64]

log = logging.getLogger(__name__)


def stride_phase(touchdowns: NDArray[np.int64], n: int) -> Array:
    """Phase in [0, 1) of frames 0..n-1 from the touch-down frames of one foot (at least two)."""
    t = np.arange(n, dtype=np.float64)
    td = np.asarray(touchdowns, dtype=np.float64)
    k = np.clip(np.searchsorted(td, t, side="right") - 1, 0, len(td) - 2)
    phase = (t - td[k]) / (td[k + 1] - td[k])
    return np.asarray(np.mod(phase, 1.0), dtype=np.float64)


def few_touchdowns_phase(
    touchdowns: NDArray[np.int64], others: NDArray[np.int64], n: int, period: float
) -> tuple[Array, float]:
    """Phase of frames 0..n-1 from fewer than two touch-downs of the phased foot, with the other
    foot's touch-downs (``others``) at phase 0.5, and the stride period (frames) it implies; with
    fewer than two events in all, ``period`` from the one touch-down there is (or frame 0)."""
    events = sorted([(int(t), 0.0) for t in touchdowns] + [(int(t), 0.5) for t in others])
    t = np.arange(n, dtype=np.float64)
    if len(events) < 2:
        t0, p0 = events[0] if events else (0, 0.0)
        return np.asarray(np.mod((t - t0) / period + p0, 1.0), dtype=np.float64), period
    times = np.array([e[0] for e in events], dtype=np.float64)
    # unwrapped phase at each event: half a stride from one foot to the other, a whole one from a
    # foot to itself (a missed contact)
    steps = [0.5 if a[1] != b[1] else 1.0 for a, b in pairwise(events)]
    u = events[0][1] + np.concatenate([[0.0], np.cumsum(steps)])
    slope = (u[-1] - u[0]) / max(times[-1] - times[0], 1.0)  # strides per frame
    inside = np.interp(t, times, u)
    inside = np.where(t < times[0], u[0] + (t - times[0]) * slope, inside)
    inside = np.where(t > times[-1], u[-1] + (t - times[-1]) * slope, inside)
    return np.asarray(np.mod(inside, 1.0), dtype=np.float64), float(1.0 / slope) if slope > 0 else period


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
        """The phases of every trial. A trial with fewer than two touch-downs of ``foot`` (a short
        run has one or two contacts per foot) is phased from both feet's touch-downs, the other
        foot's at phase 0.5; with fewer than two in all (a stop), at the median period of the
        others from its one touch-down (or its first frame). Such trials are logged."""
        other = {"right": "left", "left": "right"}[foot]
        phase = np.empty(frames.Y.shape[0])
        periods = np.full(len(frames.names), np.nan)
        pending: list[tuple[int, NDArray[np.int64], NDArray[np.int64]]] = []
        for k, (lo, hi) in enumerate(pairwise(frames.bounds)):
            motion = frames.decode(frames.Y[lo:hi], frames.starts[k], frames.names[k])
            contacts = foot_contacts(motion.joint_positions(), motion.skeleton, motion.fps).contacts
            td = np.array([s for s, _ in _runs(contacts[foot]) if s > 0], dtype=np.int64)
            if len(td) >= 2:
                phase[lo:hi] = stride_phase(td, hi - lo)
                periods[k] = float(np.mean(np.diff(td)))
            else:
                td_other = np.array([s for s, _ in _runs(contacts.get(other, np.zeros(0, bool))) if s > 0])
                pending.append((k, td, td_other.astype(np.int64)))
        if np.isnan(periods).all():
            raise DatasetError(f"no trial has two {foot}-foot touch-downs: no gait phase to measure")
        median = float(np.nanmedian(periods))
        for k, td, td_other in pending:
            lo, hi = frames.bounds[k], frames.bounds[k + 1]
            phase[lo:hi], periods[k] = few_touchdowns_phase(td, td_other, hi - lo, median)
        if pending:
            names = ", ".join(frames.names[k] for k, _, _ in pending)
            log.info(
                "gait phase: fewer than two %s-foot touch-downs in %s, phased from both feet", foot, names
            )
        return cls(phase, tuple(frames.bounds), periods)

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
