from __future__ import annotations

import numpy as np
import pytest

from motionmanifold.control.phase import GaitPhases, circular_distance, stride_phase
from motionmanifold.features.contacts import gait_stats
from motionmanifold.manifold.io import Manifold


def test_stride_phase_is_linear_between_touchdowns() -> None:
    p = stride_phase(np.array([10, 20, 40]), 50)
    assert p[10] == 0.0 and p[15] == pytest.approx(0.5) and p[20] == 0.0 and p[30] == pytest.approx(0.5)
    assert p[5] == pytest.approx(0.5)  # extrapolated back with the first stride
    assert p[45] == pytest.approx(0.25)  # and forward with the last
    assert np.all((p >= 0) & (p < 1))


def test_circular_distance() -> None:
    assert circular_distance(0.95, 0.05) == pytest.approx(0.1)
    assert circular_distance(0.2, 0.7) == pytest.approx(0.5)


@pytest.fixture(scope="module")
def phases(manifold: Manifold) -> GaitPhases:
    return GaitPhases.from_frames(manifold.frames)


def test_periods_match_the_gait_stats(manifold: Manifold, phases: GaitPhases) -> None:
    f = manifold.frames
    for k, name in enumerate(f.names):
        m = f.decode_trial(name)
        period = gait_stats(m.joint_positions(), m.skeleton, m.fps).stride_period * f.fps
        assert phases.periods[k] == pytest.approx(period, rel=0.15)
    assert np.all((phases.phase >= 0) & (phases.phase < 1))


@pytest.mark.parametrize("target", [0.0, 0.3, 0.75])
def test_align_finds_the_phase_with_a_full_history(phases: GaitPhases, target: float) -> None:
    n = 6
    for k in range(len(phases.periods)):
        row = phases.align(k, target, n)
        lo, hi = phases.bounds[k], phases.bounds[k + 1]
        assert lo + n - 1 <= row < hi
        assert circular_distance(phases.phase[row], target) <= 1.0 / phases.periods[k] + 1e-9


def test_advance_wraps_to_the_next_phase(phases: GaitPhases) -> None:
    k, n = 1, 4
    hi = phases.bounds[k + 1]
    assert phases.advance(k, hi - 10, n) == hi - 9
    back = phases.advance(k, hi - 1, n)
    step = 1.0 / phases.periods[k]
    assert back <= hi - phases.periods[k] / 2
    assert circular_distance(phases.phase[back], phases.phase[hi - 1] + step) <= 2 * step


def test_few_touchdowns_are_phased_from_both_feet() -> None:
    from motionmanifold.control.phase import few_touchdowns_phase

    # one right touch-down at 10, left ones at 30 and 70 (a missed right one at 50): half a stride
    # from foot to foot, a whole one from the left to the left
    phase, period = few_touchdowns_phase(np.array([10]), np.array([30, 70]), 100, 55.0)
    assert (
        phase[10] == pytest.approx(0.0)
        and phase[30] == pytest.approx(0.5)
        and phase[70] == pytest.approx(0.5)
    )
    assert phase[20] == pytest.approx(0.25) and period == pytest.approx(40.0)
    # one event in all: the given period from it
    phase, period = few_touchdowns_phase(np.array([5]), np.zeros(0, dtype=np.int64), 20, 10.0)
    assert period == 10.0 and phase[5] == pytest.approx(0.0) and phase[10] == pytest.approx(0.5)
    phase, _ = few_touchdowns_phase(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), 4, 8.0)
    assert phase.tolist() == pytest.approx([0.0, 0.125, 0.25, 0.375])
