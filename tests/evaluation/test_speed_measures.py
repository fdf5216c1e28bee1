"""The speed measures (evaluation/speed.py): settling and the within-step speed modulation."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from motionmanifold.evaluation.speed import settling_time, speed_modulation
from motionmanifold.mocap.dataset import MocapDataset
from motionmanifold.mocap.motion import Motion


def test_settling_time_counts_from_the_switch_to_the_last_frame_outside() -> None:
    v = np.array([0.5, 0.7, 1.15, 1.05, 0.85, 0.95, 1.0, 1.08, 1.0])
    assert settling_time(v, 1.0, 0.1, 1) == 4  # absolute tolerance: frame 4 (0.85) is the last out
    assert settling_time(v, 1.0, 0.1, 5) == 0
    assert settling_time(v, 1.5, 0.1, 1) is None  # outside at the end


def _along_x(m: Motion, speed: np.ndarray) -> Motion:
    """``m``'s poses with its root moved along x at ``speed`` (m/s, one per frame)."""
    root = np.zeros((m.n_frames, 3))
    root[:, 0] = np.concatenate([[0.0], np.cumsum(speed[1:]) / m.fps])
    root[:, 1] = m.root_positions[:, 1]
    return replace(m, root_positions=root)


def test_speed_modulation_is_zero_for_a_glide_and_the_sd_over_the_mean_of_a_pulsed_walk(
    dataset60: MocapDataset,
) -> None:
    m = dataset60["07_08"]
    t = np.arange(m.n_frames) / m.fps
    assert speed_modulation(_along_x(m, np.full(m.n_frames, 1.3))) == pytest.approx(0.0, abs=1e-9)
    # +-10% at a step frequency of 1.8 Hz: SD/mean 0.1/sqrt(2), less what a 0.1-s window averages
    # out of it (sinc(1.8 Hz x 0.1 s) = 0.95)
    pulsed = _along_x(m, 1.3 * (1 + 0.1 * np.sin(2 * np.pi * 1.8 * t)))
    assert speed_modulation(pulsed) == pytest.approx(0.1 / np.sqrt(2) * np.sinc(0.18), rel=0.05)
    # a real walk's root does speed up and slow down with each step
    assert 0.05 < speed_modulation(m) < 0.2
    assert np.isnan(speed_modulation(_along_x(m, np.zeros(m.n_frames))))  # standing
