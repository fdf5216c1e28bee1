"""Control semantics beyond the paper: the closed-loop track of the tracking recipe, open-ended
segments and ``default="hold"``."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from motionmanifold.control.context import SynthesisContext
from motionmanifold.control.driver import SPAN
from motionmanifold.control.schedule import ControlSegment, Start, parse_control
from motionmanifold.control.speed import SpeedConfig
from motionmanifold.control.synthesis import SynthesisConfig, synthesize
from motionmanifold.dynamics.run import TrainedDynamics
from motionmanifold.errors import MotionManifoldError


@pytest.mark.parametrize("track_align", ["nearest", "trail"])
def test_tracking_recipe_aligns_each_window_to_the_nearest_row_or_pair(
    trained: TrainedDynamics, spy: list[tuple[torch.Tensor, torch.Tensor]], track_align: str
) -> None:
    ctx = SynthesisContext(trained.model, trained.latent, recipe="tracking")
    f = ctx.latent.frames
    lo, hi = f.bounds[1], f.bounds[2]  # 07_12
    speed = SpeedConfig(track_align=track_align)
    synthesize(
        ctx,
        [Start(trial="07_04", phase=0.3)],
        [[ControlSegment(5, 20, trial="07_12")]],
        SynthesisConfig(30, speed=speed),
    )
    X = ctx.latent.X
    n = ctx.n
    # the pair's lag, as the driver makes it (SpeedConfig.trail in frames, within the window)
    lag = min(max(1, round(speed.trail * f.fps)), n - 1, max(1, round(SPAN * f.fps)))
    assert lag >= 1
    history = ctx.tracks.history.numpy()
    differ = 0
    for i in range(4 + lag, 24):  # the steps making frames 5 + lag..24: their past states are spied
        states, x = spy[i]
        d = np.linalg.norm(X[lo : hi - 1] - x[0].numpy(), axis=1) ** 2
        nearest = lo + int(np.argmin(d))
        if track_align == "trail":
            # the row r whose states (r - lag, r) lie nearest the character's lag steps ago and now
            past = spy[i - lag][1][0].numpy()
            d = d + np.linalg.norm(X[history[lo : hi - 1, -1 - lag]] - past, axis=1) ** 2
        row = lo + int(np.argmin(d))
        differ += row != nearest
        expect = X[np.maximum(np.arange(row - n + 1, row + 1), lo)]
        assert np.allclose(states[0].numpy(), expect, atol=1e-6)
    assert all(s.numel() == 0 for s, _ in spy[:4] + spy[24:])
    # the pair moves the window off the nearest row at some step (so the check tells them apart)
    assert (differ > 0) == (track_align == "trail")
    with pytest.raises(
        MotionManifoldError, match=r"track alignment \(--track-align\) must be nearest or trail"
    ):
        SpeedConfig(track_align="phase")


def test_paper_recipe_keeps_its_open_loop_track(
    trained: TrainedDynamics, spy: list[tuple[torch.Tensor, torch.Tensor]]
) -> None:
    ctx = SynthesisContext(trained.model, trained.latent, recipe="paper")
    synthesize(
        ctx, [Start(trial="07_04", phase=0.3)], [[ControlSegment(5, 6, trial="07_12")]], SynthesisConfig(12)
    )
    X = torch.as_tensor(ctx.latent.X, dtype=torch.float32)
    rows = [int(torch.cdist(s[0, -1:], X).argmin()) for s, _ in spy[4:10]]
    assert rows == list(range(rows[0], rows[0] + 6))  # one row on per step


@pytest.mark.parametrize("recipe", ["paper", "tracking"])
def test_default_hold_keeps_following_the_last_trial(trained: TrainedDynamics, recipe: str) -> None:
    ctx = SynthesisContext(trained.model, trained.latent, recipe=recipe)
    plan = [ControlSegment(20, 10, trial="07_12"), ControlSegment(40, 5, point=(0.0, 0.0, 0.0))]
    own = synthesize(ctx, [Start(trial="07_04", phase=0.5)], [plan], SynthesisConfig(frames=60))
    held = synthesize(
        ctx, [Start(trial="07_04", phase=0.5)], [plan], SynthesisConfig(frames=60, default="hold")
    )
    assert set(own.control[0, 1:20]) == {""}
    # before any target: the start trial; after one: the last trial target (a point is not a gait)
    assert set(held.control[0, 1:20]) == {"hold 07_04"}
    assert set(held.control[0, 20:30]) == {"07_12"} and set(held.control[0, 30:40]) == {"hold 07_12"}
    assert set(held.control[0, 40:45]) == {"0,0,0"} and set(held.control[0, 45:]) == {"hold 07_12"}
    assert not np.allclose(own.latents[0, 1:20], held.latents[0, 1:20])
    assert np.all(np.isfinite(held.latents))


def test_hold_is_per_character_and_a_point_start_has_nothing_to_hold(trained: TrainedDynamics) -> None:
    ctx = SynthesisContext(trained.model, trained.latent, recipe="tracking")
    x0 = tuple(float(v) for v in ctx.latent.X[3])
    s = synthesize(
        ctx,
        [Start(point=x0), Start(trial="07_12", phase=0.2)],
        [[ControlSegment(10, 5, trial="07_04")], []],
        SynthesisConfig(frames=30, default="hold"),
    )
    assert set(s.control[0, 1:10]) == {""} and set(s.control[0, 15:]) == {"hold 07_04"}
    assert set(s.control[1, 1:]) == {"hold 07_12"}


def test_open_ended_segment_in_synthesis(trained: TrainedDynamics) -> None:
    ctx = SynthesisContext(trained.model, trained.latent, recipe="tracking")
    plan = [parse_control("10:07_12"), parse_control("30:07_04")]
    s = synthesize(ctx, [Start(trial="07_04", phase=0.1)], [plan], SynthesisConfig(frames=50))
    assert set(s.control[0, 10:30]) == {"07_12"} and set(s.control[0, 30:]) == {"07_04"}
    with pytest.raises(MotionManifoldError, match="--default"):
        SynthesisConfig(default="sometimes")


@pytest.mark.parametrize("gain", [0.4, 1.0])
def test_track_gain_pulls_each_state_toward_the_tracks_next_row(
    trained: TrainedDynamics, gain: float
) -> None:
    """Under a trial target each new state is DYN's prediction moved ``gain`` of the way to the
    successor of its window's last row: with gain 1 the frames are that trial's rows, one after
    another; outside the segment nothing changes. The window's row is the nearest row here
    (``track_align="nearest"``; the pair's rows have their own test above)."""
    ctx = SynthesisContext(trained.model, trained.latent, recipe="tracking")
    f = ctx.latent.frames
    lo, hi = f.bounds[1], f.bounds[2]  # 07_12
    start, plan = [Start(trial="07_04", phase=0.3)], [[ControlSegment(5, 20, trial="07_12")]]
    speed = SpeedConfig(track_align="nearest")
    free = synthesize(ctx, start, plan, SynthesisConfig(30, speed=speed))
    pulled = synthesize(ctx, start, plan, SynthesisConfig(30, track_gain=gain, speed=speed))
    X = ctx.latent.X
    np.testing.assert_allclose(pulled.latents[0, :5], free.latents[0, :5], atol=1e-6)
    assert not np.allclose(pulled.latents[0, 5:25], free.latents[0, 5:25], atol=1e-3)
    if gain == 1.0:
        for k in range(5, 25):
            # the row the step's window ended at: 07_12's nearest (with a successor) to frame k - 1
            row = lo + int(np.argmin(np.linalg.norm(X[lo : hi - 1] - pulled.latents[0, k - 1], axis=1)))
            np.testing.assert_allclose(pulled.latents[0, k], X[row + 1], atol=1e-5)


def test_track_gain_out_of_range_is_refused() -> None:
    with pytest.raises(MotionManifoldError, match="--track-gain must be in"):
        SynthesisConfig(track_gain=1.5)
