"""The data's pace (control/pace.py): the training trials' step lengths, the factor a warped step
is rescaled by, DYN's own step recovered from the pull, and the Driver under SpeedConfig.pace."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from control_spies import pull_gains

from motionmanifold.control.context import SynthesisContext
from motionmanifold.control.driver import Driver, SpeedCommand, TrackCommand
from motionmanifold.control.pace import PACE_RANGE, DataPace, pace_factor, predicted_steps, step_lengths
from motionmanifold.control.schedule import Start
from motionmanifold.control.speed import SpeedConfig, SpeedTarget
from motionmanifold.dynamics.run import TrainedDynamics
from motionmanifold.errors import MotionManifoldError


def test_step_lengths_stay_within_each_trial() -> None:
    # two trials on a line: steps 1, 2 (then the last frame repeats 2) and 10, 10
    X = np.array([[0.0], [1.0], [3.0], [100.0], [110.0], [120.0]])
    assert step_lengths(X, [0, 3, 6]).tolist() == [1.0, 2.0, 2.0, 10.0, 10.0, 10.0]
    with pytest.raises(MotionManifoldError, match="1 frame"):
        step_lengths(X[:3], [0, 2, 3])


def test_the_data_pace_is_the_mean_of_the_nearest_frames_steps() -> None:
    X = np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0], [100.0, 0.0], [110.0, 0.0], [120.0, 0.0]])
    pace = DataPace(X, [0, 3, 6], neighbours=2)
    # next to frames 0 and 1 (steps 1 and 2); next to frames 4 and 5 (10 and 10)
    assert pace.at(np.array([[0.4, 0.0], [116.0, 0.0]])) == pytest.approx([1.5, 10.0])
    assert pace.at(np.zeros((0, 2))).shape == (0,)


def test_the_pace_factor_is_the_ratio_to_a_power_within_its_range() -> None:
    lo, hi = PACE_RANGE
    f = pace_factor(
        np.array([0.1, 0.1, 0.1, 0.1, np.nan, 0.1]), np.array([0.2, 0.05, 1.0, 0.0, 0.1, np.nan]), 1.0
    )
    assert f == pytest.approx([0.5, 2.0, lo, 1.0, 1.0, 1.0])
    assert pace_factor(np.array([0.1]), np.array([0.4]), 0.5) == pytest.approx([0.5])
    assert pace_factor(np.array([0.1]), np.array([0.001]), 1.0) == pytest.approx([hi])
    assert pace_factor(np.array([0.1]), np.array([0.3]), 0.0) == pytest.approx([1.0])


def test_dyns_own_step_is_recovered_from_the_pull() -> None:
    rng = np.random.default_rng(0)
    before, pred, goal = rng.normal(size=(3, 4, 3))
    gains = np.array([0.0, 0.3, -0.4, 0.99])  # the last leaves too little of DYN's step
    after = pred + gains[:, None] * (goal - pred)
    got = predicted_steps(before, after, goal, gains, previous=np.full(4, 7.0))
    assert got[:3] == pytest.approx(np.linalg.norm(pred - before, axis=1)[:3])
    assert got[3] == 7.0
    assert predicted_steps(before, pred, None, None, np.zeros(4)) == pytest.approx(
        np.linalg.norm(pred - before, axis=1)
    )


def test_speed_config_refuses_a_pace_outside_0_to_1() -> None:
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(MotionManifoldError, match="speed pace"):
            SpeedConfig(pace=bad)


def test_under_pace_a_warped_step_is_rescaled_to_the_datas_and_the_root_by_the_rate_alone(
    trained: TrainedDynamics, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Character 0 follows 07_12 (track warp), 1 under a speed command, 2 under default control
    from 07_04 (own warp): each warped step is x_t + rate f (x_pred - x_t) with f the data's step
    length at x_t over DYN's previous step (within PACE_RANGE), while the driver's rate (what
    moves the root) is the warp's alone; DYN's own step is tracked through take and extend."""
    ctx = SynthesisContext(trained.model, trained.latent, recipe="tracking")
    hist = torch.cat([ctx.history(Start("07_04", 0.3))[None]] * 3)
    k4, k12 = ctx.track_names.index("07_04"), ctx.track_names.index("07_12")
    cfg = SpeedConfig(pace=1.0, warp=0.1, track_warp=0.1, own_warp=0.1)
    driver = Driver(ctx, hist, speed=cfg, start_tracks=[k4, k4, k4])
    plain = Driver(
        ctx, hist, speed=SpeedConfig(warp=0.1, track_warp=0.1, own_warp=0.1), start_tracks=[k4] * 3
    )
    for d in (driver, plain):
        monkeypatch.setattr(d.span, "moved", lambda: np.full(3, 1e3))  # all walk a gait
        d.command(0, TrackCommand(k12, "07_12"))
        d.command(1, SpeedCommand(SpeedTarget.hold(1.3), "speed=1.3"))
    assert np.isnan(driver.own_step).all()
    steps: list[tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor] | None, torch.Tensor]] = []
    inner = driver.controller.step

    def spy(target: object = None, mask: object = None, pull: object = None) -> object:
        x = driver.controller.x.clone()
        frame = inner(target, mask, pull)  # type: ignore[arg-type]
        kept = None if pull is None else (pull[0].clone(), pull[1].clone())  # type: ignore[index]
        steps.append((x, kept, frame.latent.clone()))
        return frame

    monkeypatch.setattr(driver.controller, "step", spy)
    pace = DataPace(np.asarray(ctx.latent.X), ctx.latent.frames.bounds)
    for k in range(4):
        own = driver.own_step.copy()
        walked = driver.net_walked.mean().copy()
        driver.step()
        plain.step()
        x, pull, after = steps[-1]
        assert pull is not None
        f = pace_factor(pace.at(x.double().numpy()), own, 1.0)
        if k == 0:
            assert f == pytest.approx(np.ones(3))  # DYN's step is not known yet
        else:
            assert not np.allclose(f, 1.0)
        # where the rate alone (1 - gain) is not below what the warp alone gives, the pace did not
        # slow it: the short-at-the-top rule is for speed commands only, so test the two others
        for b in (0, 2):
            assert float(pull[1][b]) == pytest.approx(1.0 - driver.rate[b] * f[b], abs=1e-5)
            assert torch.equal(pull[0][b], x[b])
        speeds = {0: ctx.track_speeds[k12], 2: ctx.track_speeds[k4]}
        for b, speed in speeds.items():
            assert driver.rate[b] == pytest.approx(np.clip(speed / walked[b], 0.9, 1.1))
        # DYN's own step, recovered from the pull, is what the next step scales by
        g = pull[1].double().numpy()
        pred = (
            pull[0].double().numpy() + (after.double().numpy() - pull[0].double().numpy()) / (1 - g)[:, None]
        )
        assert driver.own_step == pytest.approx(np.linalg.norm(pred - x.double().numpy(), axis=1), rel=1e-4)
    one = driver.take([2, 0])
    assert one.own_step == pytest.approx(driver.own_step[[2, 0]])
    one.extend(driver.take([1]))
    assert one.own_step == pytest.approx(driver.own_step[[2, 0, 1]])
    assert np.isnan(plain.own_step).all()  # pace off: nothing tracked


def test_a_speed_command_short_at_the_top_is_not_slowed_by_the_pace(
    trained: TrainedDynamics, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Two characters whose every step the data's pace would halve (its step lengths made tiny):
    0 under a command the trials cannot reach (the blend held at the fastest trial, the rate at
    its limit, still short) is not slowed (f = 1: the pull is the rate's alone), 1 under a
    command inside the range is (f = 0.5, the bottom of PACE_RANGE)."""
    ctx = SynthesisContext(trained.model, trained.latent, recipe="tracking")
    hist = torch.cat([ctx.history(Start("07_04", 0.3))[None]] * 2)
    speeds = sorted(ctx.track_speeds)
    cfg = SpeedConfig(pace=1.0, extrapolate=True, margin=0.0)
    driver = Driver(ctx, hist, speed=cfg)
    monkeypatch.setattr(driver.span, "moved", lambda: np.full(2, 1e3))
    assert driver._pace is not None
    monkeypatch.setattr(driver._pace, "at", lambda x: np.full(len(x), 1e-6))
    driver.command(0, SpeedCommand(SpeedTarget.hold(speeds[-1] * 1.5), "speed"))
    driver.command(1, SpeedCommand(SpeedTarget.hold((speeds[0] + speeds[-1]) / 2), "speed"))
    seen = pull_gains(driver, monkeypatch)
    for _ in range(40):
        driver.step()
    assert driver.blend_speed[0] == pytest.approx(driver.governor.bounds[1])
    assert driver.blend_speed[1] < driver.governor.bounds[1]
    assert driver.rate[0] == pytest.approx(1.0 + driver.speed.warp)
    lo = PACE_RANGE[0]
    assert float(seen[-1][0]) == pytest.approx(1.0 - driver.rate[0], abs=1e-6)
    assert float(seen[-1][1]) == pytest.approx(1.0 - lo * driver.rate[1], abs=1e-6)
