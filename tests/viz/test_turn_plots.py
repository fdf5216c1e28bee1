"""Turn figures: paths aligned to start at the origin facing up, a left turn drawn to the left."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from motionmanifold.viz.turn_plots import GroundPath, SteeringTrace, plot_steering, plot_turn_paths


def _left_turn(heading0: float) -> np.ndarray:
    """A quarter circle of radius 1 turning left from heading0 (yaw 0 faces +z, +x is left)."""
    t = np.linspace(0, np.pi / 2, 50)
    forward = np.stack([np.sin(heading0), np.cos(heading0)])
    left = np.stack([np.cos(heading0), -np.sin(heading0)])
    local = np.stack([np.sin(t), 1 - np.cos(t)], axis=1)  # (along, left)
    return 3.0 + local[:, :1] * forward + local[:, 1:] * left


@pytest.mark.parametrize("heading0", [0.0, 1.0, -2.5])
def test_aligned_paths_start_at_the_origin_facing_up_and_turn_left_to_the_left(heading0: float) -> None:
    a = GroundPath("x", _left_turn(heading0), 0, heading0).aligned()
    assert a[0] == pytest.approx([0.0, 0.0], abs=1e-9)
    assert a[-1] == pytest.approx([-1.0, 1.0], abs=1e-9)  # 1 m up, 1 m to the left


def test_figures_are_written(tmp_path: Path) -> None:
    p = tmp_path / "paths.png"
    plot_turn_paths(
        [GroundPath("real", _left_turn(0.3), 0, 0.3)], [GroundPath("synth", _left_turn(1.0), 5, 1.0, 40)], p
    )
    s = tmp_path / "steering.png"
    n = 120
    trace = SteeringTrace("t", np.full(n, 1.0), np.full(n, 1.1), np.linspace(0, 90, n), np.full(n, 90.0))
    plot_steering([trace], 60.0, s)
    for f in (p, s):
        assert Image.open(f).size[0] > 300
