from __future__ import annotations

import numpy as np

from motionmanifold.features.frames import PoseFrames
from motionmanifold.manifold.quality import (
    knn_accuracy,
    local_joint_positions,
    loop_closure,
    reconstruction_error_cm,
    speed_groups,
)
from motionmanifold.mocap.dataset import MocapDataset


def test_knn_accuracy_on_separable_and_mixed_labels() -> None:
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(50, 3)), rng.normal(size=(50, 3)) + 10.0
    X, y = np.concatenate([a, b]), np.repeat([0, 1], 50)
    assert knn_accuracy(X[::2], y[::2], X[1::2], y[1::2]) == 1.0
    shuffled = rng.permutation(y)
    assert knn_accuracy(X[::2], shuffled[::2], X[1::2], shuffled[1::2]) < 0.8


def test_loop_closure_of_a_circle_and_of_noise() -> None:
    t = np.arange(200) / 50.0  # 1 s period at 50 Hz, 4 loops
    circle = np.stack([np.cos(2 * np.pi * t), np.sin(2 * np.pi * t), np.zeros_like(t)], axis=1)
    assert loop_closure(circle, (0, 200), 50.0, [1.0])[0] < 1e-9
    noise = np.random.default_rng(1).normal(size=(200, 3))
    assert loop_closure(noise, (0, 200), 50.0, [1.0])[0] > 0.2
    assert np.isnan(loop_closure(circle[:30], (0, 30), 50.0, [1.0])[0])  # shorter than a stride


def test_speed_groups() -> None:
    assert list(speed_groups([1.5, 0.9, 1.9, 1.2, 1.0, 1.7])) == [1, 0, 2, 1, 0, 2]


def test_reconstruction_error_is_zero_for_the_data_and_grows_with_noise(dataset60: MocapDataset) -> None:
    ds = MocapDataset(dataset60.root, (dataset60["07_04"], dataset60["07_12"]), dataset60.hashes)
    frames = PoseFrames.from_dataset(ds)
    err, per = reconstruction_error_cm(frames, frames.Y)
    assert err < 1e-6 and set(per) == {"07_04", "07_12"}
    noisy = frames.Y + np.random.default_rng(0).normal(scale=0.05, size=frames.Y.shape)
    assert 0.1 < reconstruction_error_cm(frames, noisy)[0] < 20.0
    # the pose in the heading frame: the root sits at the origin of the ground plane
    local = local_joint_positions(ds["07_12"])
    np.testing.assert_allclose(local[:, 0, [0, 2]], 0.0, atol=1e-12)


def test_a_collapsed_lengthscale_is_told_from_a_short_one() -> None:
    """Subject 07's short third lengthscale (0.065 over a spread of 0.32) is not a collapse; a
    lengthscale of a few hundredths over a spread of 1 is."""
    from motionmanifold.manifold.quality import collapsed_dims, lengthscale_spread
    from motionmanifold.manifold.settings import COLLAPSE_RATIO

    rng = np.random.default_rng(0)
    X07 = rng.normal(size=(500, 3)) * [1.25, 1.12, 0.32]
    assert collapsed_dims(np.array([0.53, 0.37, 0.065]), X07, COLLAPSE_RATIO) == []
    X16 = rng.normal(size=(500, 3))
    assert collapsed_dims(np.array([0.35, 0.016, 0.24]), X16, COLLAPSE_RATIO) == [1]
    np.testing.assert_allclose(lengthscale_spread(np.ones(3), X16), 1 / X16.std(axis=0))
