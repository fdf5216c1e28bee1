"""The turning measures: turn spans and durations, and real turns measured as synthesized ones."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from motionmanifold.control.context import SynthesisContext
from motionmanifold.control.synthesis import SynthesisConfig
from motionmanifold.dynamics.run import load_trained
from motionmanifold.evaluation.metrics import largest_pose_change
from motionmanifold.evaluation.steering import stride_period
from motionmanifold.evaluation.turning import (
    SEQUENCE,
    gait_between,
    real_turns,
    sequence_parts,
    turn_span,
    turns,
)
from motionmanifold.mocap.amc import read_amc
from motionmanifold.mocap.asf import read_asf


def test_turn_span_is_from_10_to_90_percent_of_the_change() -> None:
    heading = np.concatenate([np.zeros(10), np.linspace(0, 1.0, 101), np.ones(30)])
    change, a, b = turn_span(heading, 5, 10)
    assert change == pytest.approx(1.0)
    assert a == 10 + 10 and b == 10 + 90  # 0.1 and 0.9 of the way
    flat = turn_span(np.zeros(20), 3, 5)
    assert flat == (0.0, 3, 3)
    # a turn to the right: the same on the negative side
    change, a, b = turn_span(-heading, 0, 10)
    assert change == pytest.approx(-1.0) and (a, b) == (20, 100)


def test_real_and_commanded_turns_are_measured_alike(turning_run: Path) -> None:
    ctx = SynthesisContext.for_trained(load_trained(turning_run, recipe="tracking"))
    real = real_turns(ctx)
    assert sorted(r.name for r in real) == ["16_17", "16_19"]
    for r in real:
        assert abs(r.reached) == pytest.approx(90, abs=8) and 0.2 < r.duration < 1.5
    # stride and cadence over the turn +-1 s, against the data README's whole-trial figures
    cadence = {r.name: r.cadence for r in real}
    assert cadence["16_17"] == pytest.approx(107, rel=0.1) and cadence["16_19"] == pytest.approx(100, rel=0.1)
    assert all(0.8 < r.stride < 1.2 for r in real)
    samples, motions, switch = turns(ctx, SynthesisConfig(), speeds=(1.2,), after=2.0)
    assert [s.command for s in samples] == [90.0, -90.0] and switch == 120
    assert len(motions) == 2 and all(math.isfinite(s.reached) for s in samples)


@pytest.mark.parametrize(("trial", "steps"), [("16_53", 267), ("16_35", 150), ("16_16", 99)])
def test_gait_between_reads_runs_and_walks(subject16_dir: Path, trial: str, steps: float) -> None:
    """The turns' stride measure reads a run's 0.45 s stride (the data README's cadence, within
    10%), where the walks' lower bound of 0.6 s read two strides as one."""
    m = read_amc(subject16_dir / f"{trial}.amc", read_asf(subject16_dir / "16.asf")).resample(60.0)
    stride, cadence = gait_between(m, 0, m.n_frames - 1)
    assert cadence == pytest.approx(steps, rel=0.1)
    assert stride == pytest.approx(m.mean_forward_speed() * 120.0 / cadence)
    if steps > 200:
        assert 120.0 / stride_period(m) == pytest.approx(steps / 2, rel=0.1)


def test_the_readmes_sequence_is_measured_part_by_part(stopping_run: Path) -> None:
    ctx = SynthesisContext.for_trained(load_trained(stopping_run, recipe="tracking"))
    parts, motion = sequence_parts(ctx, SynthesisConfig())
    assert [p.name for p in parts] == [name for *_, name in SEQUENCE] and motion.n_frames == 900
    assert [p.first for p in parts] == [60, 180, 420, 660] and [p.last for p in parts] == [180, 420, 660, 900]
    for p in parts:
        part = motion.slice(p.first - 1, p.last)  # from the frame before its command
        assert p.pose_change == pytest.approx(largest_pose_change(part)) and p.first <= p.at < p.last
        assert math.isfinite(p.skating) and p.jerk > 0
