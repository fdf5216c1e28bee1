"""Trial styles from features: straight, veer, turn and stop, and the turning span."""

from __future__ import annotations

import math

import numpy as np
import pytest

from motionmanifold.control.styles import (
    STOP,
    STRAIGHT,
    TURN,
    VEER,
    StyleConfig,
    classify,
    nearest_in_speed,
    of_kind,
)
from motionmanifold.errors import MotionManifoldError

FPS = 60.0


def _trial(
    turn_deg: float, n: int = 240, speed: float = 1.2, stop: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """A trial that turns ``turn_deg`` in a smooth bump over rows 100..160 and walks at ``speed``."""
    t = np.arange(n)
    bump = np.exp(-0.5 * ((t - 130) / 12.0) ** 2)
    bump[0] = 0.0
    omega = bump / bump[1:].sum() * math.radians(turn_deg) * FPS
    v = np.full(n, speed)
    if stop:
        v[-60:] = 0.0
    return omega, v


def test_kinds_turns_and_spans_are_measured() -> None:
    parts = [_trial(2), _trial(40), _trial(-90), _trial(1, stop=True)]
    omega = np.concatenate([p[0] for p in parts])
    v = np.concatenate([p[1] for p in parts])
    bounds = np.cumsum([0] + [len(p[0]) for p in parts])
    styles = classify(omega, v, bounds, ["a", "b", "c", "d"], FPS, StyleConfig())
    assert [s.kind for s in styles] == [STRAIGHT, VEER, TURN, STOP]
    assert [s.side for s in styles] == [0, 1, -1, 0]
    assert styles[1].turn == pytest.approx(40, abs=1e-6) and styles[2].turn == pytest.approx(-90, abs=1e-6)
    # the span of the turn: around its bump (rows 100-160 of the trial), not the whole trial
    lo, hi = styles[2].rows
    assert bounds[2] + 95 < lo < bounds[2] + 130 < hi < bounds[2] + 165
    assert styles[2].rate < -60  # degrees per second over the span, to the right
    assert styles[0].rows == (0, 240)  # a straight trial's span is the whole trial
    assert styles[0].speed == pytest.approx(1.2)


def test_choosing_trials_by_kind_side_and_speed() -> None:
    parts = [_trial(-90, speed=0.9), _trial(-90, speed=1.5), _trial(90, speed=1.0), _trial(0, speed=2.0)]
    omega = np.concatenate([p[0] for p in parts])
    v = np.concatenate([p[1] for p in parts])
    bounds = np.cumsum([0] + [len(p[0]) for p in parts])
    styles = classify(omega, v, bounds, ["r1", "r2", "l", "s"], FPS, StyleConfig())
    right = of_kind(styles, (TURN,), -1)
    assert right == [0, 1] and of_kind(styles, (TURN,), 1) == [2] and of_kind(styles, (STRAIGHT,)) == [3]
    assert nearest_in_speed(styles, right, 1.0) == 0 and nearest_in_speed(styles, right, 1.3) == 1
    with pytest.raises(MotionManifoldError):
        nearest_in_speed(styles, [], 1.0)


def test_style_thresholds_are_checked() -> None:
    with pytest.raises(MotionManifoldError):
        StyleConfig(straight=70, turn=60)
    with pytest.raises(MotionManifoldError):
        StyleConfig(section=1.5)


def test_subject_07_walks_straight(trained) -> None:  # type: ignore[no-untyped-def]
    from motionmanifold.control.context import SynthesisContext
    from motionmanifold.control.styles import trial_styles

    styles = trial_styles(trained.latent.frames)
    assert {s.kind for s in styles} == {STRAIGHT}
    ctx = SynthesisContext.for_trained(trained)
    assert sorted(ctx.speeds.tracks) == list(range(len(styles)))
