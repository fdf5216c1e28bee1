"""The motion-matching baseline: its database, its playback under no command and under a speed
command, inertialized jumps, and what it refuses."""

from __future__ import annotations

import numpy as np
import pytest

from motionmanifold.control.matching import MatchingConfig, MatchingDatabase, match_schedules, motion_match
from motionmanifold.control.schedule import ControlSegment, Start, parse_control
from motionmanifold.errors import MotionManifoldError
from motionmanifold.features.frames import PoseFrames
from motionmanifold.features.pose import FORWARD
from motionmanifold.mocap.dataset import MocapDataset


@pytest.fixture(scope="module")
def frames(dataset60: MocapDataset) -> PoseFrames:
    return PoseFrames.from_dataset(dataset60)


@pytest.fixture(scope="module")
def db(frames: PoseFrames) -> MatchingDatabase:
    return MatchingDatabase.build(frames, MatchingConfig())


def test_database_features_and_jumpable_frames(frames: PoseFrames, db: MatchingDatabase) -> None:
    N = frames.Y.shape[0]
    assert db.features.shape[0] == db.raw.shape[0] == N and np.isfinite(db.features).all()
    H = max(db.horizons)
    for k, (lo, hi) in enumerate(zip(frames.bounds[:-1], frames.bounds[1:], strict=True)):
        assert db.jumpable[lo : hi - H].all() and not db.jumpable[hi - H : hi].any(), k
        assert (db.trial_of[lo:hi] == k).all()
    # each scaled group has a spread of about one (the trajectory weight is 1 by default)
    assert 0.5 < float(db.features.std(axis=0).mean()) < 1.5
    # a frame's future position at the last horizon is about its trial's speed x the horizon
    fwd = db.features[:, db.trajectory][:, -3] * db.scale[db.trajectory][-3]  # last horizon, forward
    for k, (lo, hi) in enumerate(zip(frames.bounds[:-1], frames.bounds[1:], strict=True)):
        assert float(np.median(fwd[lo : hi - H])) == pytest.approx(frames.speeds[k] * H / frames.fps, rel=0.1)


def test_desired_trajectory_walks_straight_at_the_command(db: MatchingDatabase) -> None:
    traj = db.desired_trajectory(np.array([1.2]), np.array([1.2]), 0.3) * db.scale[db.trajectory]
    for i, h in enumerate(db.horizons):
        lateral, forward, sin, cos = traj[0, 4 * i : 4 * i + 4]
        assert (lateral, sin, cos) == pytest.approx((0.0, 0.0, 1.0))
        assert forward == pytest.approx(1.2 * h / db.fps)
    faster = db.desired_trajectory(np.array([1.0]), np.array([1.6]), 0.3) * db.scale[db.trajectory]
    assert 1.0 * 1 < faster[0, -3] < 1.6 * 1  # 60 frames = 1 s ahead: between the two speeds' reach


def test_without_a_command_it_plays_the_trial_on(frames: PoseFrames, db: MatchingDatabase) -> None:
    lo, hi = frames.bounds[5], frames.bounds[6]
    start = lo + 10
    played = motion_match(db, np.array([start]), np.full((1, 60), np.nan), MatchingConfig())
    assert played.rows[0].tolist() == list(range(start, start + 60)) and not played.jumps.any()
    np.testing.assert_allclose(played.raw[0], db.raw[start : start + 60])
    # at its trial's end it must jump, and the jump is inertialized: no step in the pose
    long = motion_match(db, np.array([hi - 30]), np.full((1, 120), np.nan), MatchingConfig())
    assert long.jumps[0][:30].any()  # by frame 29 it reached the trial's last row
    assert not (long.rows[0][1:] == long.rows[0][:-1]).any()  # it never stood still on a row
    steps = np.abs(np.diff(long.raw[0][:, 10:], axis=0)).max(axis=1)
    at = np.flatnonzero(long.jumps[0])
    assert steps[at - 1].max() <= 3 * np.median(steps)


def test_a_speed_command_moves_it_to_faster_trials(frames: PoseFrames, db: MatchingDatabase) -> None:
    slow = frames.names[0]
    poses, played = match_schedules(
        frames, [Start(slow, 0.3)], [[parse_control("30:speed=1.6")]], 600, MatchingConfig(), db
    )
    assert poses.shape == (1, 600, frames.Y.shape[1])
    tail = frames.decode(poses[0][300:])
    assert tail.mean_forward_speed() > frames.speeds[0] + 0.3
    assert played.jumps[0].any()
    assert float(np.mean(db.raw[played.rows[0][300:], FORWARD])) > 1.3


def test_matching_refuses_targets_other_than_speeds(frames: PoseFrames) -> None:
    with pytest.raises(MotionManifoldError, match="speed targets only"):
        schedule = [[ControlSegment(10, 20, trial=frames.names[1])]]
        match_schedules(frames, [Start(frames.names[0])], schedule, 60, MatchingConfig())
    with pytest.raises(MotionManifoldError, match="improvement"):
        MatchingConfig(improvement=1.0)
