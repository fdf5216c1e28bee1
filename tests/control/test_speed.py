"""Speed as a control: command parsing, the blend of the bracketing trials' tracks, the governor on
the walked speed, and synthesis under speed commands."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from motionmanifold.control.context import SynthesisContext
from motionmanifold.control.driver import ROOT_MOTION, Driver, SpeedCommand, TrackCommand
from motionmanifold.control.schedule import ControlSegment, Start, parse_control
from motionmanifold.control.speed import (
    BLENDS,
    LatentSpan,
    SpeedConfig,
    SpeedGovernor,
    SpeedMap,
    SpeedTarget,
    WalkedSpeed,
    span_moved,
    warp_rate,
)
from motionmanifold.control.synthesis import SynthesisConfig, synthesize
from motionmanifold.control.targets import FileTarget
from motionmanifold.dynamics.run import TrainedDynamics
from motionmanifold.errors import MotionManifoldError


def test_speed_segments_parse_hold_and_ramp() -> None:
    held = parse_control("300:speed=1.43")
    assert held.speed == SpeedTarget(1.43, 1.43, 0) and held.count is None and held.spec == "300:speed=1.43"
    timed = parse_control("300:speed=1.43+100")
    assert timed.count == 100 and timed.speed is not None and timed.speed.ramp == 0
    ramp = parse_control("300:speed=1.0..1.8+240")
    # a ramp's count is its length; the segment itself holds on to the next one or the end
    assert ramp.speed == SpeedTarget(1.0, 1.8, 240) and ramp.count is None
    assert ramp.spec == "300:speed=1..1.8+240" and ramp.target == "speed=1..1.8"
    for bad, words in [
        ("300:speed=1.0..1.8", "needs its length"),
        ("300:speed=fast", "expected speed=M/S"),
        ("300:speed=-1", "positive number"),
        ("300:speed=nan", "positive number"),
    ]:
        with pytest.raises(MotionManifoldError, match=words):
            parse_control(bad)


def test_a_ramp_is_linear_then_held() -> None:
    r = SpeedTarget(1.0, 1.8, 4)
    assert [r.at(k) for k in range(7)] == pytest.approx([1.0, 1.2, 1.4, 1.6, 1.8, 1.8, 1.8])
    assert SpeedTarget.hold(1.3).at(0) == 1.3


def test_speed_map_brackets_and_refuses_outside_the_range() -> None:
    m = SpeedMap.of([1.5, 1.0, 2.0])  # tracks 0, 1, 2 at these speeds
    assert m.speeds == (1.0, 1.5, 2.0) and m.tracks == (1, 0, 2)
    slow, fast, w = m.bracket(np.array([1.0, 1.25, 1.5, 1.9, 2.0, 2.5, 0.5]))
    assert slow.tolist() == [1, 1, 0, 0, 0, 0, 1] and fast.tolist() == [0, 0, 2, 2, 2, 2, 0]
    # inside the range the faster track's weight; beyond it the end pair's, extrapolated
    assert w == pytest.approx([0.0, 0.5, 0.0, 0.8, 1.0, 2.0, -1.0])
    m.check(1.2, "x", extrapolate=False)
    with pytest.raises(MotionManifoldError, match=r"2.5 m/s is outside the trials' speeds 1.00-2.00 m/s"):
        m.check(2.5, "--control 300:speed=2.5", extrapolate=False)
    m.check(2.5, "x", extrapolate=True)
    with pytest.raises(MotionManifoldError, match="at least two"):
        SpeedMap.of([1.0])


def test_speed_map_finds_the_gaps_a_warp_cannot_bridge() -> None:
    m = SpeedMap.of([1.0, 1.1, 1.3, 1.7, 2.7])  # 1.7 -> 2.7 alone: (1 + 0.15) 1.7 < (1 - 0.15) 2.7
    v = np.array([1.05, 1.5, 1.9, 2.2, 2.6, 1.7, 2.7, 0.5, 3.0])
    wide, near = m.across_gap(v, 0.15)
    assert wide.tolist() == [False, False, True, True, True, False, False, False, False]
    # the nearer by ratio: 1.9 is nearer 1.7 (x 1.12) than 2.7 (x 1.42); 2.2 nearer 2.7 (1.23 < 1.29)
    assert near[2:5].tolist() == [0.0, 1.0, 1.0]
    assert not m.across_gap(v, 0.3)[0].any()  # a warp of +-30% bridges 1.7 -> 2.7
    assert m.across_gap(np.array([1.5]), 0.0)[0].tolist() == [True]  # no warp: every gap


def test_across_a_wide_gap_the_command_chooses_the_trial_not_the_blend_speed(
    trained: TrainedDynamics,
) -> None:
    """SpeedConfig.gap: a command between two trials the warp cannot bridge follows the trial
    nearer the command, whatever the governor's blend speed (which swings about the midpoint
    there), and the governor's integral is held at 0; with gap=False the blend speed's."""
    ctx = SynthesisContext(trained.model, trained.latent, recipe="tracking")
    t = ctx.speeds.tracks
    slow, fast = t[0], t[-1]
    ctx.__dict__["speeds"] = SpeedMap.of([1.0, 2.0], [slow, fast])  # one wide gap
    start = ctx.history(Start("07_04", 0.3))[None]
    x = start[:, -1]  # the character's state
    fast_rows = ctx.tracks.align(x, torch.tensor([fast]), ctx.track_X)
    fast_states = ctx.track_X[ctx.tracks.history[fast_rows]]  # its window on the faster trial
    for blend in BLENDS:
        for gap, lead in ((True, fast), (False, slow)):
            # aligned by the nearest row, as fast_rows is (the alignments have their own tests)
            speed = SpeedConfig(feedback=False, gap=gap, blend=blend, align="nearest")
            driver = Driver(ctx, start, speed=speed)
            driver.command(0, SpeedCommand(SpeedTarget.hold(1.8), "speed=1.8"))  # nearer 2.0 (x 1.11 < 1.8)
            driver.governor.offset[0] = -0.6  # a blend speed of 1.2, nearer 1.0 (weight 0.2 on 2.0)
            controls, *_ = driver._speed_states(x, np.array([0]), np.array([True]))
            assert int(driver._lead[0]) == lead, blend
            assert driver.governor.offset[0] == pytest.approx(0.0 if gap else -0.6)
            # across the gap, under every blend, the control window is the nearer trial's rows alone
            assert torch.equal(controls.states, fast_states) == gap, blend
            if gap:  # and so are the projections Psi is given
                rows = ctx.tracks.history[fast_rows]
                want = {
                    "projections": ctx.projected[rows],
                    "nearest": ctx.decoded_projections(rows, driver.controller.precision),
                    "states": driver.controller.project(fast_states),
                }[blend]
                torch.testing.assert_close(controls.projected, want, rtol=0, atol=1e-6)


def test_walked_speed_is_the_mean_of_the_trailing_window() -> None:
    w = WalkedSpeed(batch=2, length=3)
    assert np.isnan(w.mean()).all()
    w.observe(np.array([1.0, 2.0]))
    assert w.mean() == pytest.approx([1.0, 2.0])
    for v in (2.0, 3.0, 4.0):
        w.observe(np.array([v, 0.0]))
    assert w.mean() == pytest.approx([3.0, 0.0])  # the last three frames only


def test_walked_speed_mean_follows_each_frame_take_and_extend() -> None:
    """The mean is made once a frame: asked twice it is the same, a new frame makes it anew, and
    the windows taken or joined are counted as they are (a fresh character's NaN)."""
    w = WalkedSpeed(batch=2, length=2)
    w.observe(np.array([1.0, 3.0]))
    assert w.mean() is w.mean() and w.mean() == pytest.approx([1.0, 3.0])
    w.observe(np.array([2.0, 5.0]))
    assert w.mean() == pytest.approx([1.5, 4.0])
    one = w.take(np.array([1]))
    assert one.mean() == pytest.approx([4.0])
    one.extend(WalkedSpeed(batch=1, length=2))  # a character not yet stepped
    got = one.mean()
    assert got[0] == pytest.approx(4.0) and np.isnan(got[1])
    one.observe(np.array([6.0, 1.0]))
    assert one.mean() == pytest.approx([5.5, 1.0])
    assert w.mean() == pytest.approx([1.5, 4.0])  # the taken copy is its own


def plant(blend: float, walked: float, fps: float) -> float:
    """A walker that reaches 0.8 x the blend speed + 0.1 m/s with a 0.5-s lag."""
    return walked + (0.8 * blend + 0.1 - walked) / (0.5 * fps)


def test_governor_corrects_a_biased_response_and_stops_at_the_range() -> None:
    fps, cfg = 60.0, SpeedConfig(gain=0.8, warp=0.0)  # the governor alone
    m = SpeedMap.of([0.9, 1.9])
    for command in (1.1, 1.3, 1.5):  # blend speeds 1.25, 1.5, 1.75: inside the range
        gov, walked = SpeedGovernor(1, fps, cfg, m), 1.0
        for _ in range(int(30 * fps)):
            blend = gov.blend_speed(np.array([0]), np.array([command]), np.array([walked]))
            walked = plant(float(blend[0]), walked, fps)
        assert walked == pytest.approx(command, abs=0.01)
        assert float(blend[0]) == pytest.approx((command - 0.1) / 0.8, abs=0.02)
    # the plant cannot reach 1.85 inside the range: the blend stops at the fastest trial, no windup
    gov, walked = SpeedGovernor(1, fps, cfg, m), 1.0
    for _ in range(int(30 * fps)):
        blend = gov.blend_speed(np.array([0]), np.array([1.85]), np.array([walked]))
        walked = plant(float(blend[0]), walked, fps)
    assert float(blend[0]) == pytest.approx(1.9) and gov.offset[0] == pytest.approx(1.9 - 1.85)
    # open loop: the blend is the command
    gov = SpeedGovernor(1, fps, SpeedConfig(feedback=False), m)
    assert gov.blend_speed(np.array([0]), np.array([1.3]), np.array([0.5]))[0] == pytest.approx(1.3)


def test_the_top_pull_works_only_at_the_top_of_the_range_in_proportion_to_the_shortfall() -> None:
    gov = SpeedGovernor(4, 60.0, SpeedConfig(top_pull=0.8), SpeedMap.of([0.9, 1.9]))
    blend = np.array([1.9, 1.9, 1.9, 1.5])
    command = np.array([2.0, 2.0, 2.0, 2.0])
    walked = np.array([1.7, 1.9, 2.1, 1.0])  # 15% short, 5% short, faster, short below the top
    np.testing.assert_allclose(gov.top_pull(blend, command, walked), [0.8, 0.4, 0.0, 0.0])
    assert gov.top_pull(blend[:1], command[:1], np.array([np.nan]))[0] == 0.0  # no speed walked yet
    with pytest.raises(MotionManifoldError, match="top pull"):
        SpeedConfig(top_pull=1.5)
    with pytest.raises(MotionManifoldError, match="states, projections, nearest, got 'mean'"):
        SpeedConfig(blend="mean")
    with pytest.raises(MotionManifoldError, match=r"reset_beyond must be >= 0, got -0\.1"):
        SpeedConfig(reset_beyond=-0.1)
    with pytest.raises(MotionManifoldError, match=r"stay \(--stay\) needs the nearest blend"):
        SpeedConfig(stay=0.1)  # the default blend is "projections"
    SpeedConfig(stay=0.1, blend="nearest")
    with pytest.raises(MotionManifoldError, match="nearest, phase or trail, got 'crossing'"):
        SpeedConfig(align="crossing")
    for bad in (0.0, -0.1, float("nan")):
        with pytest.raises(MotionManifoldError, match="trail must be > 0 seconds"):
            SpeedConfig(trail=bad)


def test_the_top_stride_integrates_the_shortfall_only_at_the_top_of_the_range_within_its_reach() -> None:
    fps = 60.0
    gov = SpeedGovernor(4, fps, SpeedConfig(top_stride=0.2, gain=0.8), SpeedMap.of([0.9, 1.9]))
    chars = np.arange(4)
    blend = np.array([1.9, 1.9, 1.9, 1.5])  # three at the top, one below it
    command = np.array([2.0, 2.0, 2.0, 2.0])
    walked = np.array([1.5, 1.9, 2.1, 1.0])  # 25% short, 5% short, faster, short below the top
    first = gov.top_stride(chars, blend, command, walked)
    np.testing.assert_allclose(first, [1.0 + 0.8 * 0.25 / fps, 1.0 + 0.8 * 0.05 / fps, 1.0, 1.0])
    for _ in range(int(10 * fps)):
        out = gov.top_stride(chars, blend, command, walked)
    np.testing.assert_allclose(out, [1.2, 1.2, 1.0, 1.0])  # within the reach; faster: never below 1
    assert gov.top_stride(chars[:1], blend[:1], command[:1], np.array([np.nan]))[0] == pytest.approx(1.2)
    # carried by take and extend, dropped below the top and by a reset
    part = gov.take(np.array([1, 3]))
    np.testing.assert_allclose(part.boost, [0.2, 0.0])
    part.extend(gov.take(np.array([0])))
    np.testing.assert_allclose(part.boost, [0.2, 0.0, 0.2])
    assert gov.top_stride(chars[:1], np.array([1.5]), command[:1], walked[:1])[0] == 1.0
    assert gov.boost[0] == 0.0
    gov.reset(np.array([1]))
    assert gov.boost[1] == 0.0
    off = SpeedGovernor(1, fps, SpeedConfig(top_stride=0.0), SpeedMap.of([0.9, 1.9]))
    assert off.top_stride(chars[:1], blend[:1], command[:1], walked[:1])[0] == 1.0
    for bad in (-0.1, 0.5, float("nan")):
        with pytest.raises(MotionManifoldError, match=r"top stride \(--top-stride\) must be in \[0, 0\.5\)"):
            SpeedConfig(top_stride=bad)


def test_a_jump_starts_the_governor_afresh_by_the_speed_its_integral_belongs_to_either_way() -> None:
    m = SpeedMap.of([0.9, 1.9])
    gov = SpeedGovernor(2, 60.0, SpeedConfig(reset_beyond=0.15), m)

    def wound(b: int) -> None:
        gov.offset[b] = 0.2

    def hold(b: int, v: float, fresh: bool = False) -> bool:
        return gov.command(b, v, v, fresh)

    assert hold(0, 1.0, fresh=True) and gov.offset[0] == 0.0 and gov.started_at[0] == 1.0
    wound(0)
    assert not hold(0, 1.1) and gov.offset[0] == 0.2  # within 15%: carried on
    assert not hold(0, 1.14) and gov.started_at[0] == 1.0  # by the start, not by the last command
    assert hold(0, 1.16) and gov.offset[0] == 0.0 and gov.started_at[0] == 1.16
    wound(0)
    assert not hold(0, 1.16 / 1.14)  # down as well as up
    assert hold(0, 1.16 / 1.16) and gov.offset[0] == 0.0
    wound(0)
    assert hold(0, 1.0, fresh=True) and gov.offset[0] == 0.0  # after other control: always
    # a character with no start yet (a heading command that kept the walked speed) starts at once
    assert hold(1, 1.2) and gov.started_at[1] == 1.2
    # the gap rule's reset keeps the speed it belongs to; take and extend carry it
    wound(1)
    gov.reset(np.array([1]))
    assert gov.offset[1] == 0.0 and gov.started_at[1] == 1.2
    gov.extend(gov.take(np.array([1])))
    np.testing.assert_array_equal(gov.started_at, [1.0, 1.2, 1.2])
    # reset_beyond=0: speed to speed always carries the integral on
    keep = SpeedGovernor(1, 60.0, SpeedConfig(reset_beyond=0.0), m)
    keep.command(0, 1.0, 1.0, fresh=True)
    keep.offset[0] = 0.2
    assert not keep.command(0, 1.8, 1.8, fresh=False) and keep.offset[0] == 0.2


def test_a_ramp_carries_the_governor_along_within_a_gait_and_starts_it_afresh_across_a_gap() -> None:
    # subject 16's shape: walks up to 1.7 m/s, a gap a warp of 0.15 does not bridge, runs from 2.67
    m = SpeedMap.of([0.9, 1.1, 1.3, 1.5, 1.7, 2.67, 3.0, 4.0])
    assert [m.gait(v, 0.15) for v in (1.0, 1.7, 2.1, 2.2, 2.67, 4.0)] == [0, 0, 0, 1, 1, 1]  # 2.13 between
    assert m.gait(2.2, 0.0) == 5  # no warp: every two trials of different speeds are apart
    walks = SpeedMap.of([0.91, 1.0, 1.1, 1.2, 1.3, 1.45, 1.6, 1.75, 1.91])  # subject 07's shape
    assert {walks.gait(v, 0.15) for v in (0.91, 1.4, 1.91)} == {0}
    gov = SpeedGovernor(1, 60.0, SpeedConfig(reset_beyond=0.15), m)
    gov.command(0, 1.0, 1.0, fresh=True)
    gov.offset[0] = 0.2
    # a walk's ramp from 1.0 to 1.6: carried along, and the integral belongs to 1.6 after it
    assert not gov.command(0, 1.0, 1.6, fresh=False) and gov.offset[0] == 0.2 and gov.started_at[0] == 1.6
    assert not gov.command(0, 1.5, 1.5, fresh=False)  # a hold within 15% of 1.6 (not of 1.0)
    # a command given partway through a ramp goes by the speed the ramp has reached
    gov.command(0, 1.5, 0.9, fresh=False)  # ramping down from 1.5 to 0.9 ...
    assert not gov.command(0, 1.2, 1.2, fresh=False, reached=1.2)  # ... held where it is: 1.2
    assert gov.offset[0] == 0.2 and gov.started_at[0] == 1.2
    gov.command(0, 1.2, 1.6, fresh=False)
    assert gov.command(0, 1.0, 1.0, fresh=False)  # a jump back to 1.0 (38% from 1.6) resets
    # a ramp that starts away from the speed its integral belongs to is a jump first
    gov.offset[0] = 0.2
    assert gov.command(0, 1.3, 1.4, fresh=False) and gov.offset[0] == 0.0 and gov.started_at[0] == 1.4
    # walk -> run by a ramp from the current speed: a change of gait resets; run -> walk too
    gov.offset[0] = 0.2
    assert gov.command(0, 1.4, 3.0, fresh=False) and gov.offset[0] == 0.0 and gov.started_at[0] == 3.0
    gov.offset[0] = 0.35
    assert gov.command(0, 3.0, 1.0, fresh=False) and gov.offset[0] == 0.0 and gov.started_at[0] == 1.0
    # without the gap rule (or the warp that defines a gap) a ramp never resets
    for cfg in (SpeedConfig(gap=False), SpeedConfig(warp=0.0)):
        other = SpeedGovernor(1, 60.0, cfg, m)
        other.command(0, 3.0, 3.0, fresh=True)
        other.offset[0] = 0.35
        assert not other.command(0, 3.0, 1.0, fresh=False) and other.offset[0] == 0.35


@pytest.mark.parametrize(
    ("align", "blend", "at", "weight", "warps"),
    [
        ("nearest", "states", 0.3, 0.3, True),
        ("phase", "states", 0.3, 0.3, True),
        ("trail", "states", 0.3, 0.3, True),
        # without the warps and the stall pull, which read the latent span too
        ("trail", "states", 0.3, 0.3, False),
        # no blend: the window of the trial nearer the blend speed alone
        ("nearest", "nearest", 0.3, 0.0, True),
        ("nearest", "nearest", 0.7, 1.0, True),
    ],
)
def test_speed_control_states_blend_the_bracketing_trials_windows(
    trained: TrainedDynamics, align: str, blend: str, at: float, weight: float, warps: bool
) -> None:
    ctx = SynthesisContext(trained.model, trained.latent, recipe="tracking")
    lo, hi = ctx.speeds.low, ctx.speeds.high
    command = lo + at * (hi - lo)
    # the fixture's two trials are further apart than the warp bridges: gap=False, or every
    # blend would be the nearer trial alone (SpeedConfig.gap has its own test)
    speed = SpeedConfig(feedback=False, align=align, blend=blend, gap=False)
    if not warps:
        speed = dataclasses.replace(speed, warp=0.0, track_warp=0.0, stall_pull=0.0, own_warp=0.0)
    start = ctx.history(Start("07_04", 0.3))
    driver = Driver(ctx, start[None], speed=speed)
    states = list(start)  # the character's states, oldest first: the start history, then each step's
    driver.command(0, SpeedCommand(SpeedTarget.hold(command), "speed"))
    seen: list[torch.Tensor] = []
    projected: list[torch.Tensor] = []
    original = driver.controller.step

    def step(target=None, mask=None, pull=None):  # type: ignore[no-untyped-def]
        seen.append(target.states.clone())
        projected.append(target.projected.clone())
        return original(target, mask, pull)

    driver.controller.step = step  # type: ignore[method-assign]
    differ = 0  # steps where the pair's rows are not the nearest rows
    for _ in range(8):
        x = driver.controller.x.clone()
        torch.testing.assert_close(states[-1].float(), x[0].float(), rtol=0, atol=1e-6)
        # "trail": each row's pair of states nearest the character's states trail_lag frames ago
        # (kept here, step by step) and now
        lag = driver.trail_lag
        assert 1 <= lag <= ctx.n - 1
        past = states[-1 - lag].float()[None] if align == "trail" else None
        driver.step()
        states.append(driver.controller.x[0].clone())
        slow, fast = ctx.speeds.bracket(np.array([command]))[:2]
        rows = [int(ctx.tracks.align(x, torch.as_tensor(t), ctx.track_X, past, lag)[0]) for t in (slow, fast)]
        nearest = [int(ctx.tracks.align(x, torch.as_tensor(t), ctx.track_X)[0]) for t in (slow, fast)]
        differ += rows != nearest
        if align == "phase":  # the slower trial leads (weight 0.3 < 0.5); the faster follows its phase
            rows[1] = ctx.phases.align(int(fast[0]), float(ctx.phases.phase[rows[0]]), ctx.n)
        a, b = (ctx.track_X[ctx.tracks.history[r]] for r in rows)
        assert torch.allclose(seen[-1][0], torch.lerp(a, b, weight), atol=1e-5)
        assert not torch.allclose(a, b)  # the two windows differ: the blend is not vacuous
        # the window's projections are the network's of these states, whether decoded anew (a
        # blend) or looked up (one trial's rows: SynthesisContext.decoded_projections)
        assert torch.allclose(projected[-1], driver.controller.project(seen[-1]), rtol=0, atol=1e-5)
    assert driver.blend_speed[0] == pytest.approx(command)
    assert np.isfinite(driver.walked_speed()).all()
    # the pair moves the windows off the nearest rows (and so the check above tells them apart)
    assert (differ > 0) == (align == "trail")


def test_decoded_projections_are_the_networks_of_the_track_rows_and_follow_added_targets(
    trained: TrainedDynamics,
) -> None:
    """The table speed control looks a nearest-trial window up in: each track row's projections
    with its pose decoded from its latent (not the data's pose), made once, extended when a
    target file adds rows."""
    ctx = SynthesisContext(trained.model, trained.latent, recipe="tracking")
    rows = ctx.tracks.history[torch.arange(0, len(ctx.track_X), 97)]
    got = ctx.decoded_projections(rows)
    assert got.shape == (*rows.shape, *ctx.projected.shape[1:])
    torch.testing.assert_close(got, ctx.net.embed_window(ctx.track_X[rows]), rtol=0, atol=1e-5)
    made = ctx._decoded_projections["float64"]
    assert len(made) == len(ctx.track_X)
    assert (
        ctx.decoded_projections(rows[:1]) is not None and ctx._decoded_projections["float64"] is made
    )  # once
    n = len(ctx.track_X)
    latents = ctx.track_X[:40].double().numpy() + 0.01
    ctx.add_target(FileTarget("added", latents, np.linspace(0, 2, 40) % 1, 20.0, 1.2, None))
    new = torch.arange(n, n + 40)
    torch.testing.assert_close(
        ctx.decoded_projections(new), ctx.net.embed_window(ctx.track_X[new]), rtol=0, atol=1e-5
    )
    assert len(ctx._decoded_projections["float64"]) == n + 40


def test_the_looked_up_window_is_the_controllers_own_decoders_at_float32_too(
    trained: TrainedDynamics,
) -> None:
    """A float32 controller decodes with a float32 copy of the GP (poses within ~0.002 of
    float64's): the nearest-trial window it is given is that copy's projections, not float64's."""
    ctx = SynthesisContext(trained.model, trained.latent, recipe="tracking")
    start = ctx.history(Start("07_04", 0.3))[None]
    driver = Driver(ctx, start, precision="float32", speed=SpeedConfig(blend="nearest"))
    driver.command(
        0, SpeedCommand(SpeedTarget.hold(ctx.speeds.low + 0.3 * (ctx.speeds.high - ctx.speeds.low)), "speed")
    )
    seen: list[tuple[torch.Tensor, torch.Tensor]] = []
    original = driver.controller.step

    def step(target=None, mask=None, pull=None):  # type: ignore[no-untyped-def]
        seen.append((target.states.clone(), target.projected.clone()))
        return original(target, mask, pull)

    driver.controller.step = step  # type: ignore[method-assign]
    for _ in range(3):
        driver.step()
    own = driver.controller.net  # the controller's network, with its float32 decoder, in torch
    for states, projected in seen:
        torch.testing.assert_close(projected, own.embed_window(states), rtol=0, atol=5e-7)
    assert set(ctx._decoded_projections) == {"float32"}
    # the float32 table is that decoder's, and float64's differs by more than the tolerance
    rows = torch.arange(len(ctx.track_X))
    f32, f64 = ctx.decoded_projections(rows, "float32"), ctx.decoded_projections(rows, "float64")
    torch.testing.assert_close(f32, own.embed_window(ctx.track_X), rtol=0, atol=5e-7)
    assert float((f32 - f64).abs().max()) > 2e-6


def test_stay_keeps_the_trial_followed_while_the_blend_speed_is_within_its_reach(
    trained: TrainedDynamics,
) -> None:
    ctx = SynthesisContext(trained.model, trained.latent, recipe="tracking")
    s, t = ctx.speeds.speeds, ctx.speeds.tracks
    stay = 0.45
    past = s[0] + 0.6 * (s[1] - s[0])  # past the midpoint: the second trial is the nearer
    assert s[1] - s[0] > 0 and past - s[0] <= stay * past and s[-1] - s[0] > stay * s[-1]
    start = ctx.history(Start("07_04", 0.3))[None]
    with pytest.raises(MotionManifoldError, match="stay"):
        SpeedConfig(stay=0.5)
    for reach, then in ((0.0, t[1]), (stay, t[0])):
        # (the fixture's two trials are further apart than the warp bridges: gap has its own test)
        # aligned by the nearest row, as the rows checked below are
        cfg = SpeedConfig(feedback=False, stay=reach, gap=False, blend="nearest", align="nearest")
        driver = Driver(ctx, start, speed=cfg)
        seen: list[torch.Tensor] = []
        original = driver.controller.step

        def step(target=None, mask=None, pull=None, seen=seen, original=original):  # type: ignore[no-untyped-def]
            seen.append(target.states.clone())
            return original(target, mask, pull)

        driver.controller.step = step  # type: ignore[method-assign]
        followed = []
        for speed in (s[0], past, s[-1]):  # speed to speed: the same command kind throughout
            driver.command(0, SpeedCommand(SpeedTarget.hold(speed), f"speed={speed}"))
            x = driver.controller.x.clone()
            driver.step()
            followed.append(int(driver._lead[0]))
            row = int(ctx.tracks.align(x, torch.as_tensor([followed[-1]]), ctx.track_X)[0])
            assert torch.allclose(seen[-1][0], ctx.track_X[ctx.tracks.history[row]], atol=1e-6)
        assert followed == [t[0], then, t[-1]]  # beyond the reach: the nearer trial
    driver.command(0, SpeedCommand(SpeedTarget.hold(s[0]), "first"))
    driver.step()
    driver.command(0, TrackCommand(t[-1], "last"))
    driver.step()
    driver.command(0, SpeedCommand(SpeedTarget.hold(past), "after a trial"))
    driver.step()
    assert driver._lead[0] == t[1]  # after other control the nearer trial again, not the one before


def test_synthesis_under_speed_commands_labels_holds_and_refuses(trained: TrainedDynamics) -> None:
    ctx = SynthesisContext(trained.model, trained.latent, recipe="tracking")
    mid = round((ctx.speeds.low + ctx.speeds.high) / 2, 2)
    ramp = parse_control(f"30:speed={ctx.speeds.low + 0.1:.2f}..{mid}+20")
    schedule = [ramp, parse_control("80:07_12+10")]
    cfg = SynthesisConfig(frames=120)
    syn = synthesize(ctx, [Start("07_04", 0.3)], [schedule], cfg)
    labels = syn.control[0]
    assert set(labels[30:80]) == {ramp.target} and set(labels[80:90]) == {"07_12"} and labels[29] == ""
    held = synthesize(ctx, [Start("07_04", 0.3)], [[ControlSegment(30, 20, speed=SpeedTarget.hold(mid))]],
                      SynthesisConfig(frames=80, default="hold"))  # fmt: skip
    assert held.control[0][1] == "hold 07_04" and set(held.control[0][50:]) == {f"hold speed={mid:g}"}
    fast = ctx.speeds.high + 0.5
    with pytest.raises(MotionManifoldError, match=r"--control 30:speed=.*outside the trials' speeds"):
        synthesize(ctx, [Start("07_04", 0.3)], [[parse_control(f"30:speed={fast}")]], cfg)
    out = synthesize(
        ctx, [Start("07_04", 0.3)], [[parse_control(f"30:speed={fast}")]],
        SynthesisConfig(frames=120, speed=SpeedConfig(extrapolate=True)),
    )  # fmt: skip
    assert np.isfinite(out.poses).all()


def test_a_ramp_given_again_starts_again_and_the_governor_resets_from_other_control_or_gait(
    trained: TrainedDynamics,
) -> None:
    ctx = SynthesisContext(trained.model, trained.latent, recipe="tracking")
    lo, hi = ctx.speeds.low, ctx.speeds.high
    a, b = round(lo + 0.2 * (hi - lo), 2), round(lo + 0.6 * (hi - lo), 2)
    ramp = f"speed={a}..{b}+20"
    schedule = [parse_control(f"10:{ramp}"), parse_control(f"40:{ramp}")]
    syn = synthesize(ctx, [Start("07_04", 0.3)], [schedule], SynthesisConfig(frames=80))
    assert syn.speed_command is not None
    c = syn.speed_command[0]
    assert c[10] == pytest.approx(a) and c[39] == pytest.approx(b)
    assert c[40] == pytest.approx(a) and c[50] == pytest.approx((a + b) / 2)  # the second ramp restarts
    # the governor's integral (the fixture's two trials are further apart than the warp bridges,
    # where SpeedConfig.gap holds it at 0)
    driver = Driver(ctx, ctx.history(Start("07_04", 0.3))[None], speed=SpeedConfig(gap=False))
    driver.command(0, SpeedCommand(SpeedTarget.hold(a), "a"))
    for _ in range(30):
        driver.step()
    offset = float(driver.governor.offset[0])
    assert offset != 0.0
    near = round(a * 1.1, 3)  # speed to a speed within SpeedConfig.reset_beyond: the integral carries on
    driver.command(0, SpeedCommand(SpeedTarget.hold(near), "near"))
    assert driver.governor.offset[0] == offset
    driver.command(0, SpeedCommand(SpeedTarget.hold(b), "b"))  # a change of gait: it restarts
    assert b > 1.15 * near and driver.governor.offset[0] == 0.0
    # small steps carry it on until they add up to more than 15% from the speed it started at
    # (b), down as well as up
    for _ in range(30):
        driver.step()
    for v, kept in ((b / 1.1, True), (b / 1.2, False)):
        before = float(driver.governor.offset[0])
        assert before != 0.0
        driver.command(0, SpeedCommand(SpeedTarget.hold(round(v, 3)), "v"))
        assert (driver.governor.offset[0] == before) == kept, v
        for _ in range(30):
            driver.step()
    now = driver.commanded_speed(0)
    before = float(driver.governor.offset[0])
    assert before != 0.0
    # a ramp from the speed walked now carries the integral along (no gap rule here, one gait);
    # one that starts away from it is a jump
    driver.command(0, SpeedCommand(SpeedTarget(now, round(now * 1.3, 3), 20), "ramp"))
    assert driver.governor.offset[0] == before
    for _ in range(25):  # the ramp done: the integral belongs to its end now
        driver.step()
    before = float(driver.governor.offset[0])
    driver.command(0, SpeedCommand(SpeedTarget(round(now * 1.3, 3), now, 20), "ramp back"))
    assert driver.governor.offset[0] == before
    driver.command(0, SpeedCommand(SpeedTarget(lo, b, 20), "jump and ramp"))
    assert lo < now / 1.15 and driver.governor.offset[0] == 0.0
    for _ in range(30):
        driver.step()
    # held partway through a ramp, at the speed it has reached: the integral carries on
    driver.command(0, SpeedCommand(SpeedTarget(b, lo, 20), "ramp down"))
    for _ in range(10):
        driver.step()
    here, before = driver.commanded_speed(0), float(driver.governor.offset[0])
    assert lo < here < b and before != 0.0 and b > 1.15 * here
    driver.command(0, SpeedCommand(SpeedTarget.hold(round(here, 3)), "here"))
    assert driver.governor.offset[0] == before
    driver.step()
    # reset_beyond=0: speed to speed always carries the integral on
    keep = Driver(ctx, ctx.history(Start("07_04", 0.3))[None], speed=SpeedConfig(gap=False, reset_beyond=0))
    keep.command(0, SpeedCommand(SpeedTarget.hold(a), "a"))
    for _ in range(30):
        keep.step()
    assert keep.governor.offset[0] != 0.0
    kept = float(keep.governor.offset[0])
    keep.command(0, SpeedCommand(SpeedTarget.hold(b), "b"))
    assert keep.governor.offset[0] == kept
    driver.command(0, TrackCommand(0, "07_04"))
    driver.step()
    assert np.isnan(driver.blend_speed[0])  # not under a speed command any more
    driver.command(0, SpeedCommand(SpeedTarget.hold(b), "b"))  # from a track: the integral restarts
    assert driver.governor.offset[0] == 0.0


def test_the_top_pull_reaches_the_controller_only_while_the_governor_is_at_the_top(
    trained: TrainedDynamics, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A command at the top of the range that the character has not reached: the controller gets a
    pull to the fastest trial's next row; a command inside the range gets none."""
    ctx = SynthesisContext(trained.model, trained.latent, recipe="tracking")
    hist = torch.cat([ctx.history(Start("07_04", 0.3))[None]] * 2)
    # no warp's pull to x_t, and no stall pull (the tiny model stalls on one trial's window)
    driver = Driver(ctx, hist, speed=SpeedConfig(top_pull=1.0, warp=0.0, stall_pull=0.0))
    seen: list[torch.Tensor] = []
    step = driver.controller.step

    def spy(target: object = None, mask: object = None, pull: object = None) -> object:
        seen.append(torch.zeros(2) if pull is None else pull[1].clone())  # type: ignore[index]
        return step(target, mask, pull)  # type: ignore[arg-type]

    monkeypatch.setattr(driver.controller, "step", spy)
    lo, hi = ctx.speeds.low, ctx.speeds.high
    driver.command(0, SpeedCommand(SpeedTarget.hold(hi), "top"))
    driver.command(1, SpeedCommand(SpeedTarget.hold((lo + hi) / 2), "middle"))
    for _ in range(39):
        driver.step()
    walked = driver.walked.mean()[0]  # what the 40th step's governor and pull see
    driver.step()
    gains = torch.stack(seen)
    assert (gains[:, 1] == 0).all()  # inside the range: the governor alone
    at_top = driver.blend_speed[0] >= hi - 1e-9
    assert at_top and walked < hi  # the tiny model does not reach its fastest trial
    assert float(gains[-1, 0]) == pytest.approx(min(1.0, (hi - walked) / (0.1 * hi)), rel=1e-5)


def test_the_governor_leaves_to_the_warp_what_the_warp_can_take_up() -> None:
    """Under a warp of 0.1 the governor integrates only the error beyond half its reach (5% of the
    command), and all of it for a character the warp does not play."""
    fps, m = 60.0, SpeedMap.of([0.9, 1.9])
    gov = SpeedGovernor(3, fps, SpeedConfig(gain=0.8, warp=0.1), m)
    chars, command = np.arange(3), np.full(3, 1.5)
    walked = np.array([1.46, 1.3, 1.3])  # inside the band; 0.2 short; 0.2 short and not warped
    gov.blend_speed(chars, command, walked, np.array([True, True, False]))
    np.testing.assert_allclose(gov.offset, [0.0, 0.8 * (0.2 - 0.075) / fps, 0.8 * 0.2 / fps])
    gov.blend_speed(chars, command, np.array([1.7, 1.7, 1.7]))  # None: all warped; too fast now
    assert gov.offset[0] == pytest.approx(-0.8 * (0.2 - 0.075) / fps)


def test_the_warp_rate_is_the_command_over_the_unwarped_speed_within_its_reach() -> None:
    m = SpeedMap.of([0.9, 1.9])
    gov = SpeedGovernor(1, 60.0, SpeedConfig(warp=0.15), m)
    command = np.full(5, 1.2)
    walked = np.array([1.2, 1.25, 1.0, 1.5, np.nan])
    np.testing.assert_allclose(gov.rate(command, walked), [1.0, 1.2 / 1.25, 1.15, 0.85, 1.0])
    off = SpeedGovernor(1, 60.0, SpeedConfig(warp=0.0), m)
    np.testing.assert_array_equal(off.rate(command, walked), np.ones(5))
    # no speed to keep (a stop's track, a latent point): not warped
    np.testing.assert_array_equal(warp_rate(np.array([np.nan]), np.array([1.0]), 0.15), [1.0])
    for bad in (-0.1, 0.5, float("nan")):
        with pytest.raises(MotionManifoldError, match="speed warp"):
            SpeedConfig(warp=bad)
    with pytest.raises(MotionManifoldError, match="warp window"):
        SpeedConfig(warp_window=0.0)


def test_a_latent_span_is_how_far_each_character_moved_and_splits_and_joins() -> None:
    span = LatentSpan(np.zeros((2, 2)), length=3)
    assert span.moved() == pytest.approx([0.0, 0.0])
    for t in range(1, 6):  # character 0 walks 1 a frame along x, character 1 jitters on the spot
        span.observe(np.array([[float(t), 0.0], [0.0, 0.1 * (-1) ** t]]))
    assert span.moved() == pytest.approx([3.0, 0.2])  # from frame 2 to 5
    # the states 0..length frames ago, latest first; no further back than the span keeps
    assert [float(span.ago(lag)[0, 0]) for lag in range(4)] == [5.0, 4.0, 3.0, 2.0]
    for bad in (-1, 4):
        with pytest.raises(MotionManifoldError, match=f"a latent span of 3 frames has no state {bad} ago"):
            span.ago(bad)
    one = span.take(np.array([1]))
    assert one.moved() == pytest.approx([0.2])
    other = LatentSpan(np.zeros((1, 2)), length=3)
    other.observe(np.array([[0.0, 5.0]]))  # a different slot than span's: extend rotates it on
    span.extend(other)
    assert span.moved() == pytest.approx([3.0, 0.2, 5.0])
    span.observe(np.array([[6.0, 0.0], [0.0, 0.1], [0.0, 6.0]]))
    assert span.moved() == pytest.approx([3.0, 0.2, 6.0])
    with pytest.raises(MotionManifoldError, match="different lengths"):
        span.extend(LatentSpan(np.zeros((1, 2)), length=2))
    # from a start history (B, n, d): its last length + 1 states, the oldest held if fewer
    walk = np.arange(10.0)[None, :, None] * np.array([1.0, 0.0])
    assert LatentSpan(walk, length=3).moved() == pytest.approx([3.0])
    assert LatentSpan(walk[:, :2], length=3).moved() == pytest.approx([1.0])
    # the training trials' reference: a trial walking 0.5 a frame, another too short to count
    X = np.concatenate([np.arange(10.0)[:, None] * [0.5, 0.0], np.zeros((2, 2))])
    assert span_moved(X, (0, 10, 12), 4) == pytest.approx(2.0)
    with pytest.raises(MotionManifoldError, match="longer than 20 frames"):
        span_moved(X, (0, 10, 12), 20)


def _warp_spy(
    driver: Driver, monkeypatch: pytest.MonkeyPatch
) -> list[tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor] | None, torch.Tensor]]:
    """Each controller step's (state before it, pull, the controller's own pose)."""
    seen: list[tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor] | None, torch.Tensor]] = []
    step = driver.controller.step

    def spy(target: object = None, mask: object = None, pull: object = None) -> object:
        x = driver.controller.x.clone()
        frame = step(target, mask, pull)  # type: ignore[arg-type]
        kept = None if pull is None else (pull[0].clone(), pull[1].clone())  # type: ignore[index]
        seen.append((x, kept, frame.pose.clone()))
        return frame

    monkeypatch.setattr(driver.controller, "step", spy)
    return seen


def test_a_warped_character_steps_rate_times_dyns_step_and_its_root_rate_times_its_motion(
    trained: TrainedDynamics, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Character 0 under a speed command it walks far from (the rate clamps at 1 + warp); 1 under
    default control. The warp reaches the controller as a pull to the state it steps from, by
    1 - rate; the frame's root moves rate times the pose's decoded root motion; the governor and
    the rate see the unwarped speed."""
    ctx = SynthesisContext(trained.model, trained.latent, recipe="tracking")
    hist = torch.cat([ctx.history(Start("07_04", 0.3))[None]] * 2)
    # the gates off (test_gate): the body's columns are then the decoded pose's to the bit
    driver = Driver(ctx, hist, speed=SpeedConfig(warp=0.15), pose_gate=0.0, joint_gate=0.0)
    monkeypatch.setattr(driver.span, "moved", lambda: np.full(2, 1e3))  # both walk a gait
    seen = _warp_spy(driver, monkeypatch)
    driver.command(0, SpeedCommand(SpeedTarget.hold(ctx.speeds.high), "fast"))
    stats = ctx.latent.frames.stats
    cols = list(ROOT_MOTION)
    strides = []
    for _ in range(20):
        frame = driver.step()
        x, pull, raw = seen[-1]
        rate, stride = driver.rate.copy(), driver.stride.copy()
        strides.append(stride[0])
        assert rate[1] == 1.0 and 1.0 <= rate[0] <= 1.15
        assert stride[1] == 1.0 and 1.0 <= stride[0] <= 1.0 + driver.speed.top_stride
        assert pull is not None
        assert torch.equal(pull[0][0], x[0]) and float(pull[1][0]) == pytest.approx(1.0 - rate[0], abs=1e-6)
        assert float(pull[1][1]) == 0.0
        metres = (frame.pose[:, cols].double().numpy()) * stats.std[cols] + stats.mean[cols]
        decoded = (raw[:, cols].double().numpy()) * stats.std[cols] + stats.mean[cols]
        # ROOT_MOTION is (forward, lateral, yaw rate): the stride lengthens the steps, not the turn
        factor = np.stack([rate * stride, rate * stride, rate], axis=1)
        np.testing.assert_allclose(metres, decoded * factor, rtol=1e-5, atol=1e-5)
        others = [c for c in range(raw.shape[1]) if c not in cols]
        assert torch.equal(frame.pose[:, others], raw[:, others])
    assert rate[0] == pytest.approx(1.15)  # the tiny model walks far slower than the fastest trial
    # held at the top and short, the stride's integral grows every step (the gain's share of the
    # relative shortfall a second)
    assert driver.blend_speed[0] == pytest.approx(driver.governor.bounds[1])
    assert np.all(np.diff(strides) > 0) and strides[-1] > 1.05
    # the speed walked is the warped one; what the rate went by, the unwarped one
    assert driver.walked_speed()[0] > driver.net_walked.mean()[0]


def test_a_stalled_character_at_the_top_has_its_root_steps_left_as_they_are(
    trained: TrainedDynamics, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Two speed-commanded characters whose top stride the governor makes 1.2 (as if both were held
    short at the top of the range): 0 walks a gait and has its root's steps lengthened by it, 1 has
    stalled (its latent span stands still) and has not, as it is not warped: its root would glide on
    further. The governor's own rule has its test above."""
    ctx = SynthesisContext(trained.model, trained.latent, recipe="tracking")
    hist = torch.cat([ctx.history(Start("07_04", 0.3))[None]] * 2)
    driver = Driver(ctx, hist, speed=SpeedConfig(top_stride=0.2), pose_gate=0.0, joint_gate=0.0)
    monkeypatch.setattr(driver.span, "moved", lambda: np.array([1e3, 0.0]))
    monkeypatch.setattr(driver.governor, "top_stride", lambda chars, *_: np.full(len(chars), 1.2))
    for b in range(2):
        driver.command(b, SpeedCommand(SpeedTarget.hold(ctx.speeds.high), "fast"))
    for _ in range(5):
        driver.step()
        assert driver.stride.tolist() == [1.2, 1.0]
        assert driver.rate[1] == 1.0  # nor warped


def test_a_frozen_character_is_not_warped_and_the_governor_takes_all_of_its_error(
    trained: TrainedDynamics, monkeypatch: pytest.MonkeyPatch
) -> None:
    ctx = SynthesisContext(trained.model, trained.latent, recipe="tracking")
    # no stall pull (its own test below): the warp and the governor alone
    speed = SpeedConfig(warp=0.15, stall_pull=0.0)
    driver = Driver(ctx, ctx.history(Start("07_04", 0.3))[None], speed=speed)
    monkeypatch.setattr(driver.span, "moved", lambda: np.zeros(1))  # it stays where it is
    seen = _warp_spy(driver, monkeypatch)
    command = ctx.speeds.high
    driver.command(0, SpeedCommand(SpeedTarget.hold(command), "fast"))
    for _ in range(5):
        walked = float(driver.net_walked.mean()[0])
        before = float(driver.governor.offset[0])
        driver.step()
        assert driver.rate[0] == 1.0
        pull = seen[-1][1]
        assert pull is None or float(pull[1][0]) == 0.0
        # the whole error, no band left to a warp (within the range's clamp)
        expect = min(before + 0.8 * (command - walked) / 60.0, ctx.speeds.high - command)
        assert float(driver.governor.offset[0]) == pytest.approx(expect, abs=1e-9)


def test_a_stalled_gait_is_pulled_along_one_trials_path_until_it_walks_again(
    trained: TrainedDynamics, monkeypatch: pytest.MonkeyPatch
) -> None:
    """SpeedConfig.stall_pull: a speed-commanded character whose latent path stands still gets a
    pull, by stall_pull, to a row of one of the two bracketing trials (on its path, not a blend of
    two rows), and no warp; once it walks again, the warp and no stall pull."""
    ctx = SynthesisContext(trained.model, trained.latent, recipe="tracking")
    driver = Driver(
        ctx, ctx.history(Start("07_04", 0.3))[None], speed=SpeedConfig(stall_pull=0.5, stall_ramp=0.0)
    )
    moved = np.zeros(1)
    monkeypatch.setattr(driver.span, "moved", lambda: moved)
    seen = _warp_spy(driver, monkeypatch)
    lo, hi = ctx.speeds.low, ctx.speeds.high
    driver.command(0, SpeedCommand(SpeedTarget.hold(0.5 * (lo + hi)), "middle"))
    rows = ctx.track_X.double()
    for _ in range(3):
        driver.step()
        pull = seen[-1][1]
        assert pull is not None and float(pull[1][0]) == pytest.approx(0.5)
        assert driver.rate[0] == 1.0
        dist = torch.cdist(pull[0][:1].double(), rows)[0]
        assert float(dist.min()) < 1e-6  # a row of the data, not between two trials' rows
        slow, fast, _ = ctx.speeds.bracket(driver.blend_speed[:1])
        row = int(dist.argmin())
        trial = int(np.searchsorted(np.asarray(ctx.phases.bounds), row, "right")) - 1
        assert trial in (int(slow[0]), int(fast[0]))
    moved[:] = 1e3  # it walks again
    driver.step()
    x, pull, _ = seen[-1]
    assert pull is not None and torch.equal(pull[0][0], x[0])  # the warp's pull, to x_t
    assert float(pull[1][0]) == pytest.approx(1.0 - driver.rate[0], abs=1e-6)
    with pytest.raises(MotionManifoldError, match="stall pull"):
        SpeedConfig(stall_pull=1.5)


def test_a_gait_that_stays_stalled_is_pulled_harder_until_it_walks_again(
    trained: TrainedDynamics, monkeypatch: pytest.MonkeyPatch
) -> None:
    """SpeedConfig.stall_ramp: the stall pull of a gait that stays stalled grows from stall_pull to
    1 over stall_ramp seconds (its state then the lead trial's next row), and starts over once it
    has walked again."""
    ctx = SynthesisContext(trained.model, trained.latent, recipe="tracking")
    fps = ctx.latent.frames.fps
    steps = 6
    speed = SpeedConfig(stall_pull=0.5, stall_ramp=steps / fps)
    driver = Driver(ctx, ctx.history(Start("07_04", 0.3))[None], speed=speed)
    moved = np.zeros(1)
    monkeypatch.setattr(driver.span, "moved", lambda: moved)
    seen = _warp_spy(driver, monkeypatch)
    lo, hi = ctx.speeds.low, ctx.speeds.high
    driver.command(0, SpeedCommand(SpeedTarget.hold(0.5 * (lo + hi)), "middle"))

    def gains(n: int) -> list[float]:
        out = []
        for _ in range(n):
            driver.step()
            pull = seen[-1][1]
            assert pull is not None
            out.append(float(pull[1][0]))
        return out

    ramp = [0.5 + 0.5 * min(k / steps, 1.0) for k in range(1, steps + 3)]
    np.testing.assert_allclose(gains(steps + 2), ramp, atol=1e-6)  # up to 1, and held there
    rows = ctx.track_X.double()
    assert float(torch.cdist(seen[-1][1][0][:1].double(), rows)[0].min()) < 1e-6  # the data's next row
    moved[:] = 1e3  # it walks again: the warp's pull alone
    driver.step()
    assert float(seen[-1][1][1][0]) == pytest.approx(1.0 - driver.rate[0], abs=1e-6)
    moved[:] = 0.0  # stalled again: from stall_pull once more
    np.testing.assert_allclose(gains(2), ramp[:2], atol=1e-6)
    # a new speed command after other control starts its own count, stalled or not before
    driver.command(0, TrackCommand(0, ctx.track_names[0]))
    driver.step()
    driver.command(0, SpeedCommand(SpeedTarget.hold(0.5 * (lo + hi)), "middle again"))
    np.testing.assert_allclose(gains(1), ramp[:1], atol=1e-6)
    with pytest.raises(MotionManifoldError, match=r"stall ramp must be >= 0 s, got -1"):
        SpeedConfig(stall_ramp=-1.0)


def _step_warped_towards(
    driver: Driver,
    seen: list[tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor] | None, torch.Tensor]],
    speed: float,
    reach: float,
) -> None:
    """One step of a batch of two: character 0 warped towards ``speed`` (its rate ``speed`` over
    the unwarped speed walked, within 1 +- ``reach``: a pull to x_t by 1 - rate), 1 not warped."""
    walked = driver.net_walked.mean().copy()
    driver.step()
    x, pull, _ = seen[-1]
    expect = np.clip(speed / walked[0], 1.0 - reach, 1.0 + reach)
    assert driver.rate[0] == pytest.approx(expect) and driver.rate[1] == 1.0
    assert pull is not None and torch.equal(pull[0][0], x[0])
    assert float(pull[1][0]) == pytest.approx(1.0 - expect, abs=1e-6) and float(pull[1][1]) == 0.0


def test_a_character_following_a_trial_is_warped_towards_the_trials_speed(
    trained: TrainedDynamics, monkeypatch: pytest.MonkeyPatch
) -> None:
    """SpeedConfig.track_warp: character 0 follows 07_12 (rate: 07_12's speed over the unwarped
    speed walked, within its reach), 1 stays under default control (not warped); with a track
    gain the pull is the track's and there is no warp."""
    ctx = SynthesisContext(trained.model, trained.latent, recipe="tracking")
    assert ctx.track_speeds == pytest.approx(list(ctx.latent.frames.speeds))
    hist = torch.cat([ctx.history(Start("07_04", 0.3))[None]] * 2)
    driver = Driver(ctx, hist, speed=SpeedConfig(track_warp=0.1))
    monkeypatch.setattr(driver.span, "moved", lambda: np.full(2, 1e3))
    seen = _warp_spy(driver, monkeypatch)
    k = ctx.track_names.index("07_12")
    driver.command(0, TrackCommand(k, "07_12"))
    for _ in range(10):
        _step_warped_towards(driver, seen, ctx.track_speeds[k], reach=0.1)
    pulled = Driver(ctx, hist, track_gain=0.5, speed=SpeedConfig(track_warp=0.1))
    pulled.command(0, TrackCommand(k, "07_12"))
    pulled.step()
    assert (pulled.rate == 1.0).all()
    paper = SynthesisContext(trained.model, trained.latent, recipe="paper")  # follows as the paper does
    as_paper = Driver(paper, hist, speed=SpeedConfig(track_warp=0.1))
    monkeypatch.setattr(as_paper.span, "moved", lambda: np.full(2, 1e3))
    as_paper.command(0, TrackCommand(k, "07_12"))
    as_paper.step()
    assert (as_paper.rate == 1.0).all()
    with pytest.raises(MotionManifoldError, match="track warp"):
        SpeedConfig(track_warp=0.7)


def test_under_default_control_the_gait_last_followed_keeps_its_speed_with_own_warp(
    trained: TrainedDynamics, monkeypatch: pytest.MonkeyPatch
) -> None:
    """SpeedConfig.own_warp: character 0 starts in 07_04 (its speed kept), 1 from a latent point
    (nothing to keep: not warped); after 07_12 is followed and released, 07_12's speed is kept;
    the paper's recipe leaves default control to the network."""
    ctx = SynthesisContext(trained.model, trained.latent, recipe="tracking")
    hist = torch.cat([ctx.history(Start("07_04", 0.3))[None]] * 2)
    k4, k12 = ctx.track_names.index("07_04"), ctx.track_names.index("07_12")
    cfg = SpeedConfig(own_warp=0.1)
    driver = Driver(ctx, hist, speed=cfg, start_tracks=[k4, None])
    monkeypatch.setattr(driver.span, "moved", lambda: np.full(2, 1e3))  # both walk a gait
    seen = _warp_spy(driver, monkeypatch)
    assert driver.kept_speed[0] == pytest.approx(ctx.track_speeds[k4]) and np.isnan(driver.kept_speed[1])
    for _ in range(5):
        _step_warped_towards(driver, seen, ctx.track_speeds[k4], reach=0.1)
    driver.command(0, TrackCommand(k12, "07_12"))
    driver.step()
    driver.command(0, None)  # released: 07_12's speed is kept
    walked = driver.net_walked.mean().copy()
    driver.step()
    assert driver.rate[0] == pytest.approx(np.clip(ctx.track_speeds[k12] / walked[0], 0.9, 1.1))
    one = driver.take([0])
    assert one.kept_speed == pytest.approx([ctx.track_speeds[k12]])
    one.extend(driver.take([1]))
    assert one.kept_speed[0] == pytest.approx(ctx.track_speeds[k12]) and np.isnan(one.kept_speed[1])
    paper = SynthesisContext(trained.model, trained.latent, recipe="paper")
    as_paper = Driver(paper, hist, speed=cfg, start_tracks=[k4, None])
    monkeypatch.setattr(as_paper.span, "moved", lambda: np.full(2, 1e3))
    as_paper.step()
    assert (as_paper.rate == 1.0).all()
