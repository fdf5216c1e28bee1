"""The data's pace, beyond the paper: how far a character's latent state moves in one frame,
against how far the training trials' states move at the same place on the manifold.

Why: the root's speed is decoded from *where* a state is (the GP mean of the root velocity at
it), the cadence from *how fast* the state goes round its gait cycle. DYN gets the first right
more often than the second: on subject 07's tracking model a character held on 07_12's track
(1.91 m/s) walks at 1.88 m/s but moves 0.21 latent units a frame where 07_12's own states move
0.13, so its legs swing at 195 steps/min against the trial's 136 and its strides are 1.16 m
against 1.69 (the feet slide: skating 0.83). ``SpeedConfig.pace`` rescales a warped character's
step towards the data's step length there (the mean of its k nearest training frames'), keeping
the direction DYN gives; the time warp's rate (control/speed.py) multiplies that, and only the
rate moves the root (the decoded velocity already belongs to the data's pace).
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import pairwise

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from ..errors import MotionManifoldError

Array = NDArray[np.float64]

# the most the pace rescales one step (a stalled or wildly jumping state is not chased)
PACE_RANGE = (0.5, 2.0)


def step_lengths(X: Array, bounds: Sequence[int] | NDArray[np.int64]) -> Array:
    """(N,) each training frame's latent step to the next frame of its trial (the last frame of a
    trial takes its predecessor's); ``bounds`` (trials + 1,) the trials' first frames and N."""
    X = np.asarray(X, dtype=np.float64)
    b = np.asarray(bounds, dtype=np.int64)
    out = np.zeros(len(X))
    for lo, hi in pairwise(b):
        if hi - lo < 2:
            raise MotionManifoldError(f"a trial of {hi - lo} frame(s) has no step (frames {lo}..{hi})")
        s = np.linalg.norm(np.diff(X[lo:hi], axis=0), axis=1)
        out[lo : hi - 1], out[hi - 1] = s, s[-1]
    return out


def pace_factor(reference: Array, own: Array, exponent: float) -> Array:
    """The factor a step of length ``own`` is scaled by to go the data's ``reference`` length,
    (reference / own) ** exponent within PACE_RANGE; 1 where either is unknown (NaN) or ``own``
    is 0 (a first step, a held state)."""
    ref, own = np.asarray(reference, dtype=np.float64), np.asarray(own, dtype=np.float64)
    ok = np.isfinite(ref) & np.isfinite(own) & (own > 0) & (ref > 0)
    ratio = np.where(ok, ref / np.where(ok, own, 1.0), 1.0)
    return np.where(ok, np.clip(ratio**exponent, *PACE_RANGE), 1.0)


class DataPace:
    """The training frames' step lengths, looked up by latent position."""

    def __init__(self, X: Array, bounds: Sequence[int] | NDArray[np.int64], neighbours: int = 4) -> None:
        self.steps = step_lengths(X, bounds)
        self.k = max(1, min(int(neighbours), len(self.steps)))
        self._tree = cKDTree(np.asarray(X, dtype=np.float64))

    def at(self, x: Array) -> Array:
        """(B,) the data's step length at latent points x (B, d): the mean of the k nearest
        training frames'."""
        x = np.asarray(x, dtype=np.float64).reshape(-1, self._tree.m)
        if not len(x):
            return np.zeros(0)
        _, j = self._tree.query(x, k=self.k)
        return np.asarray(self.steps[np.asarray(j).reshape(len(x), -1)].mean(axis=1), dtype=np.float64)


def predicted_steps(
    before: Array, after: Array, goals: Array | None, gains: Array | None, previous: Array
) -> Array:
    """(B,) the length of DYN's own step |x_pred - x_t| at the step just made, from the states
    ``before`` and ``after`` it (B, d) and the pull the controller applied (after = x_pred + gain
    (goal - x_pred), so x_pred = goal + (after - goal) / (1 - gain)); ``previous`` where the pull
    leaves too little of DYN's step to recover it (gain >= 0.95)."""
    before, after = np.asarray(before, dtype=np.float64), np.asarray(after, dtype=np.float64)
    if goals is None or gains is None:
        return np.asarray(np.linalg.norm(after - before, axis=1), dtype=np.float64)
    g = np.asarray(gains, dtype=np.float64).reshape(-1)
    goal = np.asarray(goals, dtype=np.float64)
    ok = g < 0.95
    pred = goal + (after - goal) / np.where(ok, 1.0 - g, 1.0)[:, None]
    return np.where(ok, np.linalg.norm(pred - before, axis=1), np.asarray(previous, dtype=np.float64))
