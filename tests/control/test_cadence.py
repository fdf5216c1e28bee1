"""The data's cadence (control/cadence.py): the phase sensor, the trials' stride rate by speed, the
integral law, and the Driver under SpeedConfig.cadence."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from control_spies import pull_gains

from motionmanifold.control.cadence import (
    CADENCE_RANGE,
    PhaseMeter,
    StrideRates,
    cadence_update,
    wrapped_increment,
)
from motionmanifold.control.context import SynthesisContext
from motionmanifold.control.driver import CADENCE_SETTLED, Driver, SpeedCommand, TrackCommand
from motionmanifold.control.schedule import Start
from motionmanifold.control.speed import SpeedConfig, SpeedTarget
from motionmanifold.dynamics.run import TrainedDynamics
from motionmanifold.errors import MotionManifoldError


def test_the_phase_increment_wraps_round_the_cycle() -> None:
    got = wrapped_increment(np.array([0.1, 0.95, 0.2, 0.0]), np.array([0.15, 0.05, 0.1, 0.5]))
    assert got == pytest.approx([0.05, 0.1, -0.1, -0.5])


def test_stride_rates_interpolate_the_trials_and_hold_beyond_them() -> None:
    # trials at 1.0, 2.0 m/s with periods 100 and 50 frames (0.01 and 0.02 strides a frame); a
    # trial with no period (NaN) is left out
    rates = StrideRates([2.0, 1.0, 1.5], [50.0, 100.0, float("nan")])
    got = rates.at(np.array([1.0, 1.5, 2.0, 0.5, 3.0, np.nan]))
    assert got[:5] == pytest.approx([0.01, 0.015, 0.02, 0.01, 0.02])
    assert np.isnan(got[5])
    with pytest.raises(MotionManifoldError, match="no trial"):
        StrideRates([1.0], [float("nan")])
    with pytest.raises(MotionManifoldError, match="one period per speed"):
        StrideRates([1.0, 2.0], [10.0])


def test_the_phase_meter_reads_the_stride_rate_of_a_path_over_its_window() -> None:
    # training frames on a line, the phase of frame i is (i / 20) mod 1: a character moving 2
    # frames a step goes round at 0.1 strides a frame, one moving back 1 frame a step at -0.05
    X = np.arange(200, dtype=np.float64)[:, None]
    phase = (np.arange(200) / 20.0) % 1.0
    meter = PhaseMeter(X, phase, np.array([[10.0], [150.0]]), window=5)
    for t in range(1, 8):
        if t < 6:
            assert np.isnan(meter.rate()).all()  # the window is not full yet
        meter.observe(np.array([[10.0 + 2 * t], [150.0 - t]]))
    assert meter.rate() == pytest.approx([0.1, -0.05])
    one = meter.take(np.array([1]))
    one.extend(meter.take(np.array([0])))
    assert one.rate() == pytest.approx([-0.05, 0.1])
    with pytest.raises(MotionManifoldError, match="phases"):
        PhaseMeter(X, phase[:10], X[:1], 5)


def test_the_integral_law_moves_towards_the_target_rate_within_its_range() -> None:
    lo, hi = (math.log(r) for r in CADENCE_RANGE)
    log_f = np.zeros(6)
    target = np.array([1.0, 1.0, 1.0, np.nan, 1.0, 1.0])
    measured = np.array([2.0, 0.5, 1.0, 1.0, -0.3, np.nan])
    got = cadence_update(log_f - 0.5, target, measured, gain=0.1)
    assert got == pytest.approx(np.array([-0.1 * math.log(2), 0.1 * math.log(2), 0, 0, 0, 0]) - 0.5)
    ends = cadence_update(np.array([lo, hi]), np.ones(2), np.array([4.0, 0.25]), 1.0)
    assert ends == pytest.approx([lo, hi])


def test_speed_config_refuses_a_bad_cadence_gain() -> None:
    for bad in (-0.1, 1e3, float("nan")):
        with pytest.raises(MotionManifoldError, match="cadence gain"):
            SpeedConfig(cadence=bad)


def test_under_cadence_a_warped_step_is_rescaled_by_the_governor_and_the_root_by_the_rate_alone(
    trained: TrainedDynamics, monkeypatch: pytest.MonkeyPatch
) -> None:
    """From 07_04, character 0 follows 07_04's track (track warp), 1 walks under a speed command,
    2 under default control (own warp), each near its own speed (so settled from the start).
    Their legs are made to go round twice as fast as the trials' at the speed each walks: for 0
    and 1 the governor's log factor falls by gain / fps * log 2 a step, the warped step is x_t +
    rate f (x_pred - x_t) with that factor, and the rate (what moves the root) is the warp's
    alone; default control (2) is warped but not governed. The factors travel through take and
    extend."""
    ctx = SynthesisContext(trained.model, trained.latent, recipe="tracking")
    hist = torch.cat([ctx.history(Start("07_04", 0.3))[None]] * 3)
    k4 = ctx.track_names.index("07_04")
    cfg = SpeedConfig(cadence=2.0, warp=0.1, track_warp=0.1, own_warp=0.1)
    driver = Driver(ctx, hist, speed=cfg, start_tracks=[k4] * 3)
    monkeypatch.setattr(driver.span, "moved", lambda: np.full(3, 1e3))  # all walk a gait
    driver.command(0, TrackCommand(k4, "07_04"))
    near = ctx.track_speeds[k4] + 0.03
    driver.command(1, SpeedCommand(SpeedTarget.hold(near), "speed"))
    assert driver._meter is not None and driver._strides is not None
    strides = driver._strides
    meter_rate: list[np.ndarray] = []

    def fast() -> np.ndarray:
        meter_rate.append(2.0 * strides.at(driver.walked.mean()))
        return meter_rate[-1]

    monkeypatch.setattr(driver._meter, "rate", fast)
    pulls: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = []
    inner = driver.controller.step

    def spy(target: object = None, mask: object = None, pull: object = None) -> object:
        assert pull is not None
        pulls.append((driver.controller.x.clone(), pull[0].clone(), pull[1].clone()))  # type: ignore[index]
        return inner(target, mask, pull)  # type: ignore[arg-type]

    monkeypatch.setattr(driver.controller, "step", spy)
    per_step = cfg.cadence / ctx.latent.frames.fps * math.log(2.0)
    for _ in range(6):
        before = driver.cadence_log.copy()
        driver.step()
        x, goals, gains = pulls[-1]
        # the factor applied at this step is the one the governor held before it
        for b in range(3):
            assert float(gains[b]) == pytest.approx(1.0 - driver.rate[b] * math.exp(before[b]), abs=1e-6)
            assert torch.equal(goals[b], x[b])
        assert driver.cadence_log[:2] == pytest.approx(before[:2] - per_step)
        assert driver.cadence_log[2] == 0.0
        assert (driver.rate[[0, 2]] != 1.0).all()
    assert driver.cadence_log == pytest.approx([-6 * per_step, -6 * per_step, 0.0])
    one = driver.take([2, 0])
    assert one.cadence_log == pytest.approx(driver.cadence_log[[2, 0]])
    one.extend(driver.take([1]))
    assert one.cadence_log == pytest.approx(driver.cadence_log[[2, 0, 1]])
    assert one._meter is not None and len(one._meter.last) == 3
    # off: no meter, and no factor
    plain = Driver(ctx, hist, speed=SpeedConfig(cadence=0.0), start_tracks=[k4] * 3)
    plain.step()
    assert plain._meter is None and (plain.cadence_log == 0).all()


def test_a_speed_command_short_at_the_top_or_on_its_way_is_not_slowed_by_the_cadence(
    trained: TrainedDynamics, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Four characters from 07_04 whose legs are made to go round four times too fast: 0 under a
    command the trials cannot reach (the blend held at the fastest trial, the rate at its limit,
    still short) is not slowed (the pull is the rate's alone) and its governor does not wind up;
    1, commanded its own speed, is slowed to the bottom of CADENCE_RANGE; 2, commanded a speed
    more than CADENCE_SETTLED from its own, and 3, following 07_12 (1.9 m/s), are not slowed
    while they walk that far from the speed they aim at. All start with a factor of 0.6 from an
    earlier command: those on their way drop it (DYN's pace until they arrive)."""
    ctx = SynthesisContext(trained.model, trained.latent, recipe="tracking")
    hist = torch.cat([ctx.history(Start("07_04", 0.3))[None]] * 4)
    speeds = sorted(ctx.track_speeds)
    own = ctx.track_speeds[ctx.track_names.index("07_04")]
    k12 = ctx.track_names.index("07_12")
    cfg = SpeedConfig(cadence=20.0, extrapolate=True, margin=0.0)
    driver = Driver(ctx, hist, speed=cfg)
    monkeypatch.setattr(driver.span, "moved", lambda: np.full(4, 1e3))
    assert driver._meter is not None and driver._strides is not None
    strides = driver._strides
    monkeypatch.setattr(driver._meter, "rate", lambda: 4.0 * strides.at(driver.walked.mean()))
    driver.command(0, SpeedCommand(SpeedTarget.hold(speeds[-1] * 1.5), "speed"))
    driver.command(1, SpeedCommand(SpeedTarget.hold(own + 0.03), "speed"))
    driver.command(2, SpeedCommand(SpeedTarget.hold(own + 0.5 + CADENCE_SETTLED), "speed"))
    driver.command(3, TrackCommand(k12, "07_12"))
    earlier = math.log(0.6)
    driver.cadence_log[:] = earlier
    seen = pull_gains(driver, monkeypatch)
    for _ in range(10):
        driver.step()
        walked = driver.walked.mean()
        assert abs(walked[2] - (own + 0.5 + CADENCE_SETTLED)) > CADENCE_SETTLED  # on its way
        assert abs(walked[3] - ctx.track_speeds[k12]) > CADENCE_SETTLED
        for b in (2, 3):
            assert driver.cadence_log[b] == 0.0
            assert float(seen[-1][b]) == pytest.approx(1.0 - driver.rate[b], abs=1e-6)
    for _ in range(50):
        driver.step()
    assert driver.blend_speed[0] == pytest.approx(driver.governor.bounds[1])
    assert driver.rate[0] == pytest.approx(1.0 + driver.speed.warp)
    assert float(seen[-1][0]) == pytest.approx(1.0 - driver.rate[0], abs=1e-6)
    assert driver.cadence_log[1] == pytest.approx(math.log(CADENCE_RANGE[0]))
    assert float(seen[-1][1]) == pytest.approx(1.0 - CADENCE_RANGE[0] * driver.rate[1], abs=1e-6)
    # held at the top it waited throughout (from its arrival there: it was on its way before)
    assert driver.cadence_log[0] == 0.0


def test_the_cadence_factor_does_not_slow_a_character_that_waits(trained: TrainedDynamics) -> None:
    """_warp_pull with factors of 0.6: a character short at the top (``unslowed``) keeps its factor
    but is not slowed by it, one near the speed its warp aims at is, one further than
    CADENCE_SETTLED from it (or with no speed to aim at) drops its factor, and one not governed
    (default control) ignores it."""
    ctx = SynthesisContext(trained.model, trained.latent, recipe="tracking")
    hist = torch.cat([ctx.history(Start("07_04", 0.3))[None]] * 4)
    driver = Driver(ctx, hist, speed=SpeedConfig(cadence=1.0))
    walked = float(driver.walked.mean()[0])
    driver.cadence_log[:] = math.log(0.6)
    x, rate = driver.controller.x, np.full(4, 1.1)
    gains, goals = np.zeros(4), torch.zeros_like(x)
    chars = np.arange(3)
    aim = np.array([walked, walked + 0.05, walked + 2 * CADENCE_SETTLED])
    driver._warp_pull(x, chars, rate[:3], gains, goals, np.array([True, False, False]), aim)
    assert gains[:3] == pytest.approx([1.0 - 1.1, 1.0 - 1.1 * 0.6, 1.0 - 1.1])
    assert driver.cadence_log[:3] == pytest.approx([math.log(0.6), math.log(0.6), 0.0])
    assert driver._warped[:3].tolist() == [False, True, False]
    # no gait speed to aim at (a frozen character, a stop's track): the same as on its way
    driver.cadence_log[1] = math.log(0.6)
    driver._warp_pull(x, np.array([1]), rate[1:2], gains, goals, aim=np.array([np.nan]))
    assert gains[1] == pytest.approx(1.0 - 1.1) and driver.cadence_log[1] == 0.0
    driver._warp_pull(x, np.array([3]), rate[3:], gains, goals, governed=False)
    assert gains[3] == pytest.approx(1.0 - 1.1) and not driver._warped[3]
