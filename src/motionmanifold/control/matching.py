"""A motion-matching baseline (Clavet 2016; D. Holden's public write-ups): what a game developer
would use instead of a learned controller, driven by the same speed targets, to measure ours
against. Beyond the paper; it plays the training data itself and needs no network.

- The database is every training frame with a feature vector: both feet's positions and
  velocities and the root's velocity, in the character's heading frame, and the root's future
  ground positions and facing at ``horizons`` frames ahead, in the same frame. Each feature group
  is scaled by its spread over the database. Frames whose future runs past their trial's end
  cannot be jumped to.
- Playing advances one database frame per output frame. Every ``search_every`` frames (and at a
  trial's end) a query is made of the playing frame's own pose features and the trajectory the
  command asks for: straight ahead, the velocity approaching the commanded speed exponentially
  with time constant ``response`` from the speed the character walks now. Without a speed command
  the query asks for the playing frame's own future (keep going). The nearest database frame
  (Euclidean) is jumped to unless it is the playing frame or a few frames after it.
- Inertialization: at a jump the difference between the pose being shown and the new frame's pose
  is carried as an offset that decays with half-life ``halflife``, so the jump does not show.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from itertools import pairwise

import numpy as np
from numpy.typing import NDArray

from ..errors import MotionManifoldError
from ..features.frames import PoseFrames
from ..features.pose import FORWARD
from .schedule import ControlSegment, Start, check_request, speed_commands, start_row

Array = NDArray[np.float64]
FEET = ("lfoot", "rfoot")


@dataclass(frozen=True)
class MatchingConfig:
    search_every: int = 6  # frames between searches (0.1 s at 60 Hz)
    horizons: tuple[int, ...] = (20, 40, 60)  # future trajectory samples (frames ahead)
    trajectory_weight: float = 1.0  # of the trajectory features against the pose features
    halflife: float = 0.1  # s, of the inertialization offset
    response: float = 0.3  # s, time constant of the query's approach to the commanded speed
    ignore_near: int = 10  # a best match this few frames after the playing one in its trial is no jump
    # a jump must lower the query's cost by this fraction of what continuing costs (hysteresis: a
    # match barely better than the playing frame is not worth a jump and its blend)
    improvement: float = 0.2

    def __post_init__(self) -> None:
        if self.search_every < 1 or not self.horizons or min(self.horizons) < 1:
            raise MotionManifoldError("matching: search_every and every horizon must be >= 1 frame")
        if not 0.0 <= self.improvement < 1.0:
            raise MotionManifoldError(f"matching: improvement must be in [0, 1), got {self.improvement}")
        if self.halflife <= 0 or self.response <= 0 or self.trajectory_weight < 0:
            raise MotionManifoldError("matching: halflife and response must be > 0, trajectory_weight >= 0")


@dataclass(frozen=True, eq=False)
class MatchingDatabase:
    """Every training frame's raw features (N, D), its matching features (N, F) (scaled), which
    frames may be jumped to (N,), each frame's trial (N,), and where the trajectory features start."""

    raw: Array
    features: Array
    jumpable: NDArray[np.bool_]
    trial_of: NDArray[np.int64]
    bounds: tuple[int, ...]
    scale: Array  # (F,) the scale each feature was divided by
    trajectory: slice  # the trajectory columns of ``features``
    horizons: tuple[int, ...]
    fps: float

    @classmethod
    def build(cls, frames: PoseFrames, cfg: MatchingConfig) -> MatchingDatabase:
        raw = frames.stats.unstandardize(frames.Y)
        N, fps = raw.shape[0], frames.fps
        names = frames.skeleton.names
        missing = [f for f in FEET if f not in names]
        if missing:
            raise MotionManifoldError(f"matching: the skeleton has no {', '.join(missing)} joint")
        feet = [names.index(f) for f in FEET]
        pose_cols, traj_cols = [], []
        jumpable = np.zeros(N, dtype=bool)
        trial_of = np.zeros(N, dtype=np.int64)
        H = max(cfg.horizons)
        for k, (lo, hi) in enumerate(pairwise(frames.bounds)):
            motion = frames.decode(frames.Y[lo:hi], frames.starts[k])
            pos = motion.joint_positions()
            root = motion.root_positions
            heading = motion.headings()
            c, s = np.cos(heading), np.sin(heading)

            def local(v: Array, c: Array = c, s: Array = s) -> Array:
                """Ground vectors (n, 3) in each frame's heading frame: (lateral, forward)."""
                return np.stack([c * v[:, 0] - s * v[:, 2], s * v[:, 0] + c * v[:, 2]], axis=1)

            n = hi - lo
            cols = []
            for j in feet:
                rel = pos[:, j] - root
                cols.append(np.column_stack([local(rel), rel[:, 1]]))  # position (3)
                vel = np.gradient(pos[:, j], axis=0) * fps
                cols.append(np.column_stack([local(vel), vel[:, 1]]))  # velocity (3)
            cols.append(local(np.gradient(root, axis=0) * fps))  # root velocity (2)
            pose_cols.append(np.concatenate(cols, axis=1))
            t = []
            for h in cfg.horizons:
                ahead = np.minimum(np.arange(n) + h, n - 1)
                t.append(local(root[ahead] - root))  # future position (2)
                dh = heading[ahead] - heading
                t.append(np.stack([np.sin(dh), np.cos(dh)], axis=1))  # future facing (2)
            traj_cols.append(np.concatenate(t, axis=1))
            jumpable[lo : max(lo, hi - H)] = True
            trial_of[lo:hi] = k
        pose_f = np.concatenate(pose_cols)
        traj_f = np.concatenate(traj_cols)
        # one scale per group of features (feet positions, ..., each horizon's position): a group
        # keeps its geometry, and the trajectory weight sets the two parts' balance
        groups = [3, 3, 3, 3, 2] + [2, 2] * len(cfg.horizons)
        raw_f = np.concatenate([pose_f, traj_f], axis=1)
        scale = np.empty(raw_f.shape[1])
        start = 0
        for i, g in enumerate(groups):
            spread = float(raw_f[:, start : start + g].std(axis=0).mean())
            weight = cfg.trajectory_weight if i >= 5 else 1.0
            scale[start : start + g] = max(spread, 1e-6) / max(weight, 1e-12)
            start += g
        if cfg.trajectory_weight == 0:
            scale[pose_f.shape[1] :] = np.inf
        return cls(
            raw,
            raw_f / scale,
            jumpable,
            trial_of,
            tuple(frames.bounds),
            scale,
            slice(pose_f.shape[1], raw_f.shape[1]),
            tuple(cfg.horizons),
            fps,
        )

    def desired_trajectory(self, speed_now: Array, command: Array, response: float) -> Array:
        """Trajectory features (B, T) of walking straight ahead with the velocity approaching
        ``command`` from ``speed_now`` (both (B,), m/s) with time constant ``response`` s."""
        parts = []
        for h in self.horizons:
            t = h / self.fps
            ahead = command * t + (speed_now - command) * response * (1 - np.exp(-t / response))
            parts += [np.zeros_like(ahead), ahead, np.zeros_like(ahead), np.ones_like(ahead)]
        traj = np.stack(parts, axis=1)
        return np.asarray(traj / self.scale[self.trajectory], dtype=np.float64)


@dataclass(frozen=True, eq=False)
class Matched:
    """B motions of T frames played by motion matching: raw features (B, T, D), the database row
    each frame shows (B, T) and the frames a jump was made at (B, T)."""

    raw: Array
    rows: NDArray[np.int64]
    jumps: NDArray[np.bool_]


def motion_match(
    db: MatchingDatabase, starts: NDArray[np.int64], commands: Array, cfg: MatchingConfig
) -> Matched:
    """Play B characters from database rows ``starts`` (B,) for T frames under per-frame commanded
    speeds ``commands`` (B, T) (NaN: no command, keep going)."""
    B, T = commands.shape
    D = db.raw.shape[1]
    row = np.asarray(starts, dtype=np.int64).copy()
    offset = np.zeros((B, D))
    decay = 0.5 ** (1.0 / (cfg.halflife * db.fps))  # per frame
    out = np.empty((B, T, D))
    rows = np.empty((B, T), dtype=np.int64)
    jumps = np.zeros((B, T), dtype=bool)
    ends = np.asarray(db.bounds)[db.trial_of + 1] - 1  # the last row of each row's trial
    candidates = np.flatnonzero(db.jumpable)
    cand_f = db.features[candidates]
    for t in range(T):
        if t > 0:
            row = np.minimum(row + 1, ends[row])
        at_end = row >= ends[row]
        due = at_end | (t % cfg.search_every == 0) if t > 0 else np.zeros(B, dtype=bool)
        if due.any():
            b = np.flatnonzero(due)
            query = db.features[row[b]].copy()
            cmd = commands[b, t]
            speed_now = db.raw[row[b], FORWARD]
            steer = np.isfinite(cmd)
            if steer.any():
                query[steer, db.trajectory] = db.desired_trajectory(
                    speed_now[steer], cmd[steer], cfg.response
                )
            cost = ((cand_f[None, :, :] - query[:, None, :]) ** 2).sum(axis=2)
            pick = np.argmin(cost, axis=1)
            best = candidates[pick]
            best_cost = cost[np.arange(len(b)), pick]
            stay_cost = ((db.features[row[b]] - query) ** 2).sum(axis=1)
            ahead = best - row[b]
            same = (db.trial_of[best] == db.trial_of[row[b]]) & (ahead >= 0) & (ahead <= cfg.ignore_near)
            worth = best_cost < (1.0 - cfg.improvement) * stay_cost
            jump = (~same & worth) | at_end[b]
            for i in np.flatnonzero(jump):
                c = b[i]
                # inertialization: keep showing what was shown, and let the difference decay
                offset[c] = db.raw[row[c]] + offset[c] - db.raw[best[i]]
                row[c] = best[i]
                jumps[c, t] = True
        out[:, t] = db.raw[row] + offset
        rows[:, t] = row
        offset *= decay
    return Matched(out, rows, jumps)


def match_schedules(
    frames: PoseFrames,
    starts: Sequence[Start],
    schedules: Sequence[Sequence[ControlSegment]],
    length: int,
    cfg: MatchingConfig,
    db: MatchingDatabase | None = None,
) -> tuple[Array, Matched]:
    """Motion matching under the speed segments of each schedule (other targets are refused): the
    standardized poses (B, T, D) for PoseFrames.decode, and the playback record."""
    db = MatchingDatabase.build(frames, cfg) if db is None else db
    commands = np.empty((len(starts), length))
    rows = np.empty(len(starts), dtype=np.int64)
    for b, (start, schedule) in enumerate(zip(starts, schedules, strict=True)):
        plan = check_request(start, schedule, length, frames.names, 0)
        for seg in plan:
            if seg.speed is None:
                raise MotionManifoldError(f"--control {seg.spec}: motion matching follows speed targets only")
        rows[b] = start_row(frames.names, frames.bounds, start)
        commands[b] = speed_commands(plan, length)
    matched = motion_match(db, rows, commands, cfg)
    return frames.stats.standardize(matched.raw), matched
