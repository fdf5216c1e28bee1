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
from motionmanifold.evaluation.metrics import bone_error, foot_skating, mean_jerk, npss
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


def test_jerk_and_bone_lengths(dataset60: MocapDataset) -> None:
    m = dataset60["07_01"]
    assert mean_jerk(m) > 1.0 and bone_error(m) < 1e-9
    n = m.n_frames
    still = replace(
        m,
        rotations=np.repeat(m.rotations[:1], n, axis=0),
        root_positions=m.root_positions[:1] + np.outer(np.arange(n) / m.fps, [0.0, 0.0, 1.0]),
    )
    assert mean_jerk(still) == pytest.approx(0.0, abs=1e-6)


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
