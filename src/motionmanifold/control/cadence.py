"""The data's cadence, beyond the paper: a governor that makes a warped character's legs swing at
the rate the training trials' do at the speed it walks.

Why: the root's speed is decoded from *where* a state is, the cadence from *how fast* the state
goes round its gait cycle. DYN gets the first right more often than the second. On subject 07's
tracking model, held on 07_12's track with no warp at all, a character walks at 1.77 m/s with
180 steps/min where 07_12 takes 138: the network itself goes round the cycle about 1.4 times too
fast (its track's aligned row advances 1.1-1.4 rows a frame), and the strides are 1.18 m against
the data's 1.72. The latent step *length* does not show it (the trial's own latent steps are as
irregular as 0.14-0.41 within a cycle, and DYN's are of the same size, which is why
SpeedConfig.pace, which goes by step length, did not fix it); the gait *phase* does.

The sensor: a state's gait phase is that of its nearest training frame (:mod:`.phase`: 0 at a
right-foot touch-down, rising to 1 at the next), and a character's stride rate is the mean wrapped
phase increment over a trailing window. On that model this reads 192, 180 and 80 steps/min where
the decoded motion's own gait measure (evaluation.steering) reads 195, 180 and 82.

The target: the training trials' stride rate at the character's walked speed, interpolated
between the straight trials that bracket it (each trial's own rate: "keep walking like this" keeps
the trial's cadence too).

The actuator: a factor f on the warped step (x_t + rate f (x_pred - x_t), see Driver._warp_pull),
moved by an integral law, log f += gain dt (log target - log measured) within CADENCE_RANGE. As
with the warp's rate, only the rate moves the root: the decoded velocity is the data's at that
place, whatever the pace, so slowing the cycle lengthens the stride at the same speed.

Where it acts: on the speed and track warps, whose control windows are the trials' own, and not
on default control, where DYN reads its own latest states and a slowed history reads as a slower
gait. A character more than Driver's CADENCE_SETTLED from the speed its warp aims at is on its way
to a new gait: it takes DYN's pace (a slowed cycle would reach the new gait's place on the
manifold later) and its factor starts afresh on arrival. A speed command short at the top of the
range is not slowed, and its factor waits.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from ..errors import MotionManifoldError
from .speed import WalkedSpeed

Array = NDArray[np.float64]

# the most the governor slows or quickens a step (log f stays within the logs of these). Slowing
# only (0.5-1) kept fewer held speeds' stride and cadence within 10% on subject 07 (27 of 38
# against 34; held trials' within 15% 66.7% of pairs against 84.8%), and on subject 16 it was no
# better once a transition drops the factor (Driver._warp_pull; bench_turning.py)
CADENCE_RANGE = (0.5, 2.0)


def wrapped_increment(before: Array, after: Array) -> Array:
    """The phase advance from ``before`` to ``after`` (phases in [0, 1)), wrapped to [-0.5, 0.5)."""
    d = np.asarray(after, dtype=np.float64) - np.asarray(before, dtype=np.float64)
    return np.asarray((d + 0.5) % 1.0 - 0.5, dtype=np.float64)


class StrideRates:
    """The training trials' stride rate (strides per frame) as a function of speed (m/s): the
    straight trials' own rates, interpolated linearly between the two that bracket a speed and
    held at the slowest's and the fastest's beyond them."""

    def __init__(self, speeds: Sequence[float], periods: Sequence[float]) -> None:
        v = np.asarray(speeds, dtype=np.float64)
        p = np.asarray(periods, dtype=np.float64)
        if v.shape != p.shape or not len(v):
            raise MotionManifoldError("stride rates need one period per speed, and at least one")
        ok = np.isfinite(v) & np.isfinite(p) & (p > 0)
        if not ok.any():
            raise MotionManifoldError("stride rates: no trial has a stride period")
        order = np.argsort(v[ok], kind="stable")
        self.speeds = v[ok][order]
        self.rates = 1.0 / p[ok][order]

    def at(self, speed: Array) -> Array:
        """(B,) strides per frame at these speeds; NaN where the speed is NaN."""
        s = np.asarray(speed, dtype=np.float64)
        out = np.interp(np.nan_to_num(s, nan=self.speeds[0]), self.speeds, self.rates)
        return np.asarray(np.where(np.isfinite(s), out, np.nan), dtype=np.float64)


class PhaseMeter:
    """Each character's stride rate (strides per frame): the mean wrapped increment of its gait
    phase (its nearest training frame's) over the last ``window`` frames."""

    def __init__(self, X: Array, phase: Array, x0: Array, window: int) -> None:
        X = np.asarray(X, dtype=np.float64)
        if len(phase) != len(X):
            raise MotionManifoldError(f"phase meter: {len(phase)} phases for {len(X)} frames")
        self._tree = cKDTree(X)
        self._phase = np.asarray(phase, dtype=np.float64)
        self.last = self.phase_at(x0)
        self._rate = WalkedSpeed(len(self.last), window)  # a trailing mean, here of increments

    def phase_at(self, x: Array) -> Array:
        _, j = self._tree.query(np.asarray(x, dtype=np.float64).reshape(-1, self._tree.m))
        return np.asarray(self._phase[np.asarray(j, dtype=np.int64)], dtype=np.float64)

    def observe(self, x: Array) -> None:
        """Every character's new latent state (B, d)."""
        now = self.phase_at(x)
        self._rate.observe(wrapped_increment(self.last, now))
        self.last = now

    def rate(self) -> Array:
        """(B,) strides per frame; NaN until a character's window is full."""
        return np.where(self._rate.full(), self._rate.mean(), np.nan)

    def take(self, index: NDArray[np.int64]) -> PhaseMeter:
        out = object.__new__(PhaseMeter)
        out._tree, out._phase = self._tree, self._phase
        out.last, out._rate = self.last[index].copy(), self._rate.take(index)
        return out

    def extend(self, other: PhaseMeter) -> None:
        self.last = np.concatenate([self.last, other.last])
        self._rate.extend(other._rate)


def cadence_update(log_f: Array, target: Array, measured: Array, gain: float) -> Array:
    """One step of the integral law: log f + gain (log target - log measured), within the logs of
    CADENCE_RANGE; unchanged where either rate is unknown (NaN) or not positive (a character
    standing, or going round its cycle backwards, gives no cadence to correct)."""
    t, m = np.asarray(target, dtype=np.float64), np.asarray(measured, dtype=np.float64)
    ok = np.isfinite(t) & np.isfinite(m) & (t > 0) & (m > 0)
    err = np.where(ok, np.log(np.where(ok, t, 1.0)) - np.log(np.where(ok, m, 1.0)), 0.0)
    lo, hi = math.log(CADENCE_RANGE[0]), math.log(CADENCE_RANGE[1])
    return np.asarray(np.clip(np.asarray(log_f, dtype=np.float64) + gain * err, lo, hi), dtype=np.float64)
