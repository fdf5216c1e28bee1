from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from motionmanifold.evaluation.experiments import (
    Stabilization,
    Transition,
    TrialLabeller,
    _ratio_matrix,
    real_reference,
)
from motionmanifold.evaluation.metrics import (
    foot_skating,
    largest_pose_change,
    mean_jerk,
    motion_quality,
    npss,
)
from motionmanifold.features.frames import PoseFrames
from motionmanifold.manifold.io import Manifold
from motionmanifold.mocap.dataset import MocapDataset


def test_real_walking_barely_skates_and_a_gliding_pose_does(dataset60: MocapDataset) -> None:
    m = dataset60["07_01"]
    real = foot_skating(m)
    assert 0.0 < real < 0.4  # toe-off and heel-strike slide a little in real walking too
    # the first pose held while the root keeps moving at 1.4 m/s: the feet slide
    n = m.n_frames
    glide = replace(
        m,
        rotations=np.repeat(m.rotations[:1], n, axis=0),
        root_positions=m.root_positions[:1] + np.outer(np.arange(n) / m.fps, [0.0, 0.0, 1.4]),
    )
    assert foot_skating(glide) > 0.9


def test_jerk(dataset60: MocapDataset) -> None:
    m = dataset60["07_01"]
    assert mean_jerk(m) > 1.0
    # no bone-length measure: on a fixed skeleton it is zero by construction for every model
    assert set(motion_quality(m).as_dict()) == {"foot_skating", "jerk"}
    n = m.n_frames
    still = replace(
        m,
        rotations=np.repeat(m.rotations[:1], n, axis=0),
        root_positions=m.root_positions[:1] + np.outer(np.arange(n) / m.fps, [0.0, 0.0, 1.0]),
    )
    assert mean_jerk(still) == pytest.approx(0.0, abs=1e-6)


def test_largest_pose_change_is_a_joints_move_relative_to_the_root(dataset60: MocapDataset) -> None:
    m = dataset60["07_01"].slice(0, 120)
    real = largest_pose_change(m)
    assert 0.0 < real < 0.12  # a real walk's limbs move a few cm a frame
    # the root moved elsewhere, as fast as it likes: the same
    gliding = replace(m, root_positions=m.root_positions * 3.0 + 5.0)
    assert largest_pose_change(gliding) == pytest.approx(real)
    # a pose held for a second, then swapped for another in one frame: a pop, and nothing else
    rotations = m.rotations.copy()
    rotations[:60] = m.rotations[0]
    rotations[60:] = m.rotations[60]
    popped = replace(m, rotations=rotations)
    local = m.joint_positions() - m.root_positions[:, None, :]
    jump = float(np.linalg.norm(local[60] - local[0], axis=-1).max())
    assert jump > real and largest_pose_change(popped) == pytest.approx(jump)
    assert largest_pose_change(m.slice(0, 1)) == 0.0


def test_npss() -> None:
    t = np.arange(200)[:, None] / 60.0
    a = np.concatenate([np.sin(2 * np.pi * 1.0 * t), np.cos(2 * np.pi * 2.0 * t)], axis=1)
    b = np.concatenate([np.sin(2 * np.pi * 3.0 * t), np.cos(2 * np.pi * 5.0 * t)], axis=1)
    assert npss(a, a) == pytest.approx(0.0, abs=1e-12)
    assert npss(a, 2.0 * a) == pytest.approx(0.0, abs=1e-12)  # spectra are normalised
    assert npss(a, b) > 0.5
    with pytest.raises(ValueError):
        npss(a, b[:100])


def test_ratio_matrix_and_masses() -> None:
    r = _ratio_matrix(np.array([0, 0, 1, 1, 2, 2]), np.array([0, 1, 1, 1, 0, 2]), 3)
    np.testing.assert_allclose(r.sum(axis=1), 1.0)
    assert Stabilization.diagonal_mass(r) == pytest.approx((0.5 + 1.0 + 0.5) / 3)
    assert Stabilization.near_diagonal_mass(r) == pytest.approx((1.0 + 1.0 + 0.5) / 3)


def test_transition_scalars() -> None:
    T, switch = 50, 20
    r_q = np.clip((np.arange(T) - switch) / 10.0, 0, 1)
    tr = Transition(
        1 - r_q, r_q, 0 * r_q, switch, 5, 1, np.zeros((5, 2), dtype=np.int64), np.zeros(0), np.zeros(0)
    )
    assert tr.frames_to_half() == 5 and tr.final_r_q() == 1.0
    assert tr.area_r_q() == pytest.approx(np.mean(r_q[switch:]))
    never = Transition(
        1 - 0 * r_q,
        0 * r_q,
        0 * r_q,
        switch,
        5,
        1,
        np.zeros((5, 2), dtype=np.int64),
        np.zeros(0),
        np.zeros(0),
    )
    assert np.isnan(never.frames_to_half())


def test_real_windows_are_labelled_by_their_own_trial_mostly(manifold: Manifold) -> None:
    f = manifold.frames
    lab = TrialLabeller(f.Y, f.bounds)
    ref = real_reference(lab, f.Y, f.bounds, 40)
    assert ref.shape == (2, 2) and Stabilization.diagonal_mass(ref) > 0.9  # two very different speeds


def test_the_labeller_tells_all_twelve_trials_apart(dataset60: MocapDataset) -> None:
    """Two trials of very different speeds are easy; on all 12 real trials the windows of a trial
    must still get their own trial's label far more often than chance (1/12), and a wrong label
    should be a trial of nearby speed. Measured: 10-frame windows 0.53 own label, every trial's own
    share at least 0.3, wrong labels 2.7 trials away in speed order (4.3 if uniform); 40-frame
    windows 0.78 own label."""
    f = PoseFrames.from_dataset(dataset60)
    assert len(f.names) == 12 and list(f.speeds) == sorted(f.speeds)  # rows in speed order
    lab = TrialLabeller(f.Y, f.bounds)
    short = real_reference(lab, f.Y, f.bounds, 10)
    long = real_reference(lab, f.Y, f.bounds, 40)
    np.testing.assert_allclose(short.sum(axis=1), 1.0)
    assert Stabilization.diagonal_mass(short) > 0.45  # chance: 0.083
    assert np.all(np.diag(short) > 0.25)  # no trial is lost among the others
    rank = np.abs(np.arange(12)[:, None] - np.arange(12)[None, :])
    wrong = short * (rank > 0)
    if wrong.sum() > 0:  # (a perfect labeller makes no wrong labels to place)
        assert (wrong * rank).sum() / wrong.sum() < 0.8 * rank.sum() / (12 * 11)  # nearer than uniform
    # longer windows hold more of a trial's distribution: better labels
    assert Stabilization.diagonal_mass(long) > max(0.7, Stabilization.diagonal_mass(short) + 0.15)
