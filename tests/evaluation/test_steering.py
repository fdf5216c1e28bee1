"""The steering measures: windowed speed, settling, the legs' stride period, the real gait relation."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from motionmanifold.evaluation.steering import (
    GaitRelation,
    GaitSample,
    settling_frame,
    stride_period,
    window_speed,
)
from motionmanifold.features.contacts import gait_stats
from motionmanifold.mocap.dataset import MocapDataset


def test_settling_frame() -> None:
    v = np.array([0.5, 0.7, 0.95, 1.05, 0.85, 0.99, 1.0, 1.02, 1.0])
    # within 10% of 1.0 from frame 5 on (frame 4 is out), counted from the switch at frame 1
    assert settling_frame(v, 1.0, 0.1, 1, 9) == 4
    assert settling_frame(v, 1.0, 0.1, 5, 9) == 0
    assert settling_frame(v, 2.0, 0.1, 1, 9) is None  # never within, or not at the end
    assert settling_frame(np.array([1.0, 1.0, 0.5]), 1.0, 0.1, 0, 3) is None


@pytest.mark.parametrize("name", ["07_04", "07_08", "07_12"])
def test_stride_period_agrees_with_the_contacts_on_real_walks(dataset60: MocapDataset, name: str) -> None:
    m = dataset60[name]
    g = gait_stats(m.joint_positions(), m.skeleton, m.fps)
    assert stride_period(m) == pytest.approx(g.stride_period, rel=0.05)
    s = GaitSample.of(m)
    assert s.cadence == pytest.approx(120.0 / g.stride_period, rel=0.05)
    assert s.stride == pytest.approx(s.speed * stride_period(m))
    # the same walk played 1.25x faster: the period shrinks by as much
    fast = replace(m.resample(m.fps / 1.25), fps=m.fps)
    assert stride_period(fast) == pytest.approx(stride_period(m) / 1.25, rel=0.05)


def test_stride_period_of_a_motion_that_does_not_walk(dataset60: MocapDataset) -> None:
    m = dataset60["07_04"]
    still = replace(m, rotations=np.repeat(m.rotations[:1], 200, axis=0), root_positions=np.zeros((200, 3)))
    assert np.isnan(stride_period(still))


def test_window_speed_of_a_straight_walk(dataset60: MocapDataset) -> None:
    m = dataset60["07_08"]
    v = window_speed(m, 60)
    assert np.isnan(v[0]) and np.all(np.isfinite(v[1:]))
    assert np.median(v[60:]) == pytest.approx(m.mean_forward_speed(), rel=0.05)


def test_gait_relation_fits_a_line() -> None:
    v = [1.0, 1.5, 2.0]
    rel = GaitRelation.fit(v, [1.2, 1.45, 1.7], [90.0, 105.0, 120.0])
    assert rel.stride == pytest.approx((0.7, 0.5)) and rel.cadence == pytest.approx((60.0, 30.0))
    assert rel.expected(1.2) == pytest.approx((1.3, 96.0))
