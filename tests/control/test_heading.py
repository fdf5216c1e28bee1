"""Heading as a control: parsing, the turn/straight switch, and turns followed from the turning
rows of the trials that turn (the mechanics, on a tiny model of five subject-16 trials)."""

from __future__ import annotations

import math
from dataclasses import replace
from itertools import pairwise
from pathlib import Path

import numpy as np
import pytest
import torch

from motionmanifold.control.context import SynthesisContext
from motionmanifold.control.driver import (
    ROOT_MOTION,
    Driver,
    HeadingCommand,
    SpeedCommand,
    StopCommand,
    TrackCommand,
)
from motionmanifold.control.heading import HeadingConfig, HeadingTarget, parse_heading, steer, wrap
from motionmanifold.control.schedule import Start, parse_control
from motionmanifold.control.speed import SpeedConfig, SpeedTarget
from motionmanifold.control.styles import STOP, TURN, VEER
from motionmanifold.control.synthesis import SynthesisConfig, synthesize
from motionmanifold.dynamics.run import TrainedDynamics, load_trained
from motionmanifold.errors import MotionManifoldError
from motionmanifold.features.pose import FORWARD, LATERAL, YAW_RATE


def test_heading_segments_parse() -> None:
    seg = parse_control("300:speed=1.0,turn=90")
    assert seg.heading == HeadingTarget(SpeedTarget.hold(1.0), turn=90.0) and seg.count is None
    assert seg.spec == "300:speed=1,turn=90" and seg.speed_target == SpeedTarget.hold(1.0)
    seg = parse_control("10:heading=-45+100")
    assert seg.heading == HeadingTarget(None, heading=-45.0) and seg.count == 100 and seg.speed_target is None
    ramp = parse_control("10:speed=1..1.8,turn=-90+240")
    assert (
        ramp.heading is not None and ramp.heading.speed == SpeedTarget(1.0, 1.8, 240) and ramp.count is None
    )
    assert ramp.spec == "10:speed=1..1.8,turn=-90+240"
    for bad, words in [
        ("1:turn=left", "not a number of degrees"),
        ("1:turn=90,heading=10", "exactly one of"),
        ("1:turn=90,turn=10", "given twice"),
        ("1:speed=1.0,turn=90,lean=3", "expected speed=M/S,turn=DEGREES"),
        ("1:turn=720", "at most one full turn"),
        ("1:turn=nan", "finite"),
        ("1:speed=-1,turn=90", "positive number"),
    ]:
        with pytest.raises(MotionManifoldError, match=words):
            parse_control(bad)


def test_goals_and_wrap() -> None:
    assert HeadingTarget(turn=90).goal(0.5) == pytest.approx(0.5 + math.pi / 2)
    assert HeadingTarget(heading=-45).goal(3.0) == pytest.approx(-math.pi / 4)
    assert wrap(np.array([3 * math.pi / 2, -3 * math.pi / 2, 0.1])) == pytest.approx(
        [-math.pi / 2, math.pi / 2, 0.1]
    )
    assert parse_heading("heading=30", None, "x").spec == "heading=30"


def test_steer_starts_ends_and_does_not_restart_while_rotating() -> None:
    cfg = HeadingConfig(engage=10, lead=0.3)
    r = math.radians
    error = np.array([r(90), r(5), r(8), r(-30), r(30)])
    turning = np.array([-1, -1, 3, 3, -1])
    side = np.array([0, 0, 1, 1, 0])
    rate = np.array([0.0, 0.0, r(60), r(60), r(100)])
    start, done = steer(error, turning, side, rate, cfg)
    # 90 degrees off: start; 5 degrees: below engage; 8 degrees left while turning at 60 deg/s
    # (18 degrees carried): done; the error changed sides: done; 30 degrees while still rotating
    # at 100 deg/s (30 carried + 10): does not start again
    assert start.tolist() == [True, False, False, False, False]
    assert done.tolist() == [False, False, True, True, False]
    with pytest.raises(MotionManifoldError):
        HeadingConfig(engage=70, sharp=60)


def test_heading_commands_are_refused_without_turning_trials(trained: TrainedDynamics) -> None:
    ctx = SynthesisContext.for_trained(trained)
    with pytest.raises(MotionManifoldError, match="no training trial turns"):
        synthesize(ctx, [Start("07_04", 0.2)], [[parse_control("2:turn=90")]], SynthesisConfig(frames=5))


@pytest.fixture(scope="module")
def turning(turning_run: Path) -> TrainedDynamics:
    return load_trained(turning_run, recipe="tracking")


def test_a_turn_follows_the_turning_rows_of_a_trial_to_that_side(turning: TrainedDynamics, spy) -> None:  # type: ignore[no-untyped-def]
    ctx = SynthesisContext.for_trained(turning)
    styles = ctx.styles
    left = next(k for k, s in enumerate(styles) if s.kind == TURN and s.side == 1)
    right = next(k for k, s in enumerate(styles) if s.kind == TURN and s.side == -1)
    start = ctx.track_index("16_16")
    hist = torch.stack([ctx.history(Start("16_16", 0.3))] * 3)
    driver = Driver(ctx, hist, start_tracks=[start] * 3)
    driver.command(0, HeadingCommand(HeadingTarget(SpeedTarget.hold(1.2), turn=90), "turn=90"))
    driver.command(1, HeadingCommand(HeadingTarget(SpeedTarget.hold(1.2), turn=-90), "turn=-90"))
    driver.command(2, HeadingCommand(HeadingTarget(SpeedTarget.hold(1.2), turn=3), "turn=3"))
    assert driver.goal == pytest.approx([math.pi / 2, -math.pi / 2, math.radians(3)])
    driver.step()
    assert driver.turning.tolist() == [left, right, -1]  # 3 degrees: below engage, walks straight
    assert np.isfinite(driver.blend_speed[2]) and np.isnan(driver.blend_speed[:2]).all()
    rows = driver._rows[:2]
    enter = round(HeadingConfig().enter * ctx.latent.frames.fps)
    for b, k in ((0, left), (1, right)):
        lo, hi = styles[k].rows
        # the window enters the turn at its start: from 0.3 s before the span to a third into it
        assert lo - enter <= rows[b] <= lo + (hi - lo) // 3
    # while it turns, the window moves on through the trial and never goes back
    seen = [int(driver._rows[1])]
    for _ in range(12):
        driver.step()
        if driver.turning[1] != right:
            break
        seen.append(int(driver._rows[1]))
    assert all(b >= a for a, b in pairwise(seen)) and (len(seen) < 4 or seen[-1] > seen[0])
    # reaching the goal ends the turn: the character walks straight on at its speed
    driver.heading[0] = driver.goal[0] - math.radians(1)
    driver.yaw_rate[0] = 0.0
    driver.step()
    assert driver.turning[0] == -1 and np.isfinite(driver.blend_speed[0])
    assert driver.commanded_speeds() == pytest.approx([1.2, 1.2, 1.2])


def test_a_turn_follows_the_trial_whose_turn_fits_the_error(turning: TrainedDynamics) -> None:
    ctx = SynthesisContext.for_trained(turning)
    # the GP mean's turn along each trial: the sign of every real turn, near its size; and the
    # recorded heading along each trial ends at its real turn
    for k, s in enumerate(ctx.styles):
        lo, hi = ctx.latent.frames.bounds[k], ctx.latent.frames.bounds[k + 1]
        assert ctx.row_headings[lo] == 0.0
        assert math.degrees(ctx.row_headings[hi - 1]) == pytest.approx(s.turn, abs=1e-6)
        if s.kind == TURN:
            assert np.sign(ctx.decoded_turns[k]) == np.sign(s.turn)
            assert abs(ctx.decoded_turns[k] - s.turn) < 45
    # pretend the first four trials are left turns at 1.0, 1.1, 1.6 and 1.0 m/s that decode to
    # 60, 88, 90 and 120 degrees, and whose recorded heading turns 100, 70, 90 and 91 degrees
    # after every row a turn may enter at
    base = ctx.styles
    speeds, decoded, made = (1.0, 1.1, 1.6, 1.0), (60.0, 88.0, 90.0, 120.0), (100.0, 70.0, 90.0, 91.0)
    ctx.__dict__["styles"] = (
        *(replace(s, kind=TURN, turn=90.0, speed=v) for s, v in zip(base[:4], speeds, strict=True)),
        *base[4:],
    )
    ctx.__dict__["decoded_turns"] = np.array([*decoded, *([0.0] * (len(base) - 4))])
    headings = np.zeros(len(ctx.latent.X))
    bounds = ctx.latent.frames.bounds
    for k, turn in enumerate(made):
        lo, hi = ctx.styles[k].rows
        headings[lo + (hi - lo) // 3 + 1 : bounds[k + 1]] = math.radians(turn)
    ctx.__dict__["row_headings"] = headings
    hist = ctx.history(Start("16_16", 0.3))[None]
    start = [ctx.track_index("16_16")]
    by_data = Driver(ctx, hist, start_tracks=start)
    d2 = torch.cdist(by_data.controller.x[:1].float(), ctx.track_X.float()).square()[0].numpy()
    assert by_data._turn_made(3, d2, 1) == pytest.approx(91.0) and by_data._turn_made(3, d2, -1) == 0.0
    # 90 degrees at 1.0 m/s, with the data's yaw: the 91 it makes from its entry (trial 3)
    assert by_data._turn_trial([0, 1, 2, 3], 1.0, math.radians(90), 0) == 3
    assert by_data._turn_trial([0, 1, 2, 3], 1.0, math.radians(75), 0) == 1
    decoded_yaw = Driver(ctx, hist, start_tracks=start, heading=HeadingConfig(data_yaw=False))
    # by the decoded turn: 88 (1.1 m/s), not 90 (1.6 m/s: outside the 30% band)
    assert decoded_yaw._turn_trial([0, 1, 2, 3], 1.0, math.radians(90), 0) == 1
    assert decoded_yaw._turn_trial([0, 1, 2, 3], 1.0, math.radians(115), 0) == 3
    for driver in (by_data, decoded_yaw):
        assert driver._turn_trial([0, 1, 2, 3], 1.6, math.radians(90), 0) == 2  # the only one near 1.6
    by_speed = Driver(ctx, hist, start_tracks=start, heading=HeadingConfig(choose="speed"))
    assert by_speed._turn_trial([0, 1, 2, 3], 1.0, math.radians(90), 0) == 0  # the first of the nearest
    with pytest.raises(MotionManifoldError, match="choose"):
        HeadingConfig(choose="nearest")


def test_a_followed_turn_turns_with_the_recorded_yaw_of_its_rows(turning: TrainedDynamics) -> None:
    ctx = SynthesisContext.for_trained(turning)
    Y = ctx.latent.frames.Y
    hist = torch.stack([ctx.history(Start("16_16", 0.3))] * 2)
    start = [ctx.track_index("16_16")] * 2
    turn = HeadingCommand(HeadingTarget(SpeedTarget.hold(1.2), turn=90), "turn=90")
    # the recorded yaw alone (the recorded pose, data_pose, and inertia are the next tests'; the
    # pose gate, which holds back a fast body, test_gate's)
    alone = HeadingConfig(data_pose=False, inertia=0.0)
    data = Driver(ctx, hist, start_tracks=start, heading=alone, pose_gate=0.0, joint_gate=0.0)
    decoded = Driver(
        ctx, hist, start_tracks=start, heading=replace(alone, data_yaw=False), pose_gate=0.0, joint_gate=0.0
    )
    for driver in (data, decoded):
        driver.command(0, turn)  # character 1 walks straight on
    for _ in range(6):
        frame, other = data.step(), decoded.step()
        assert data.turning[0] >= 0 and not data.confined[0]
        row = int(data._rows[0]) + 1  # the row the step pulled the state to (pull 1)
        # the root turns as the trial did at that row; the rest of the pose is the GP mean's
        assert float(frame.pose[0, YAW_RATE]) == pytest.approx(float(Y[row, YAW_RATE]), abs=1e-6)
        assert float(frame.pose[0, YAW_RATE]) != pytest.approx(
            float(data.controller.pose[0, YAW_RATE]), abs=1e-3
        )
        assert torch.equal(frame.pose[0, FORWARD], data.controller.pose[0, FORWARD])
        assert torch.equal(frame.pose[1], other.pose[1])  # not turning: as without data_yaw
        # without data_yaw the decoded yaw, as the GP mean gives it
        assert torch.equal(other.pose[0], decoded.controller.pose[0])


def test_a_followed_turn_takes_the_recorded_pose_of_its_rows(turning: TrainedDynamics) -> None:
    """HeadingConfig.data_pose: on its turn trial's rows a character's pose (all but the root's
    yaw rate, data_yaw's) moves from the GP mean's to the recorded frame's over pose_fade, as an
    offset from the GP mean, and once off the rows the last offset fades out the same way; a
    character not turning keeps the GP mean's pose."""
    ctx = SynthesisContext.for_trained(turning)
    Y = torch.as_tensor(ctx.latent.frames.Y)
    hist = torch.stack([ctx.history(Start("16_16", 0.3))] * 2)
    start = [ctx.track_index("16_16")] * 2
    fade = 4  # frames
    cfg = HeadingConfig(pose_fade=fade / ctx.latent.frames.fps, inertia=0.0)  # inertia: the next test
    # the gates (test_gate) off: they would hold back the fade's first steps
    driver = Driver(ctx, hist, start_tracks=start, heading=cfg, pose_gate=0.0, joint_gate=0.0)
    plain = Driver(
        ctx, hist, start_tracks=start, heading=replace(cfg, data_pose=False), pose_gate=0.0, joint_gate=0.0
    )
    decoded_yaw = Driver(
        ctx, hist, start_tracks=start, heading=replace(cfg, data_yaw=False), pose_gate=0.0, joint_gate=0.0
    )
    for d in (driver, plain, decoded_yaw):
        d.command(0, HeadingCommand(HeadingTarget(SpeedTarget.hold(1.2), turn=90), "turn=90"))
    rest = [c for c in range(Y.shape[1]) if c != YAW_RATE]
    offset = torch.zeros(Y.shape[1], dtype=torch.float64)
    for k in range(1, 8):
        frame, other, mine = driver.step(), plain.step(), decoded_yaw.step()
        # the yaw is data_yaw's alone: without it, the GP mean's even on the rows
        assert float(mine.pose[0, YAW_RATE]) == float(decoded_yaw.controller.pose[0, YAW_RATE])
        assert driver.turning[0] >= 0 and not driver.confined[0]
        gp = driver.controller.pose[0].double()  # the GP mean's pose of the step's state
        recorded = Y[int(driver._rows[0]) + 1]  # the row the step pulled the state to (pull 1)
        offset = recorded - gp
        weight = min(k / fade, 1.0)
        expect = gp + weight * offset
        assert torch.allclose(frame.pose[0, rest].double(), expect[rest], atol=1e-6)
        assert float(frame.pose[0, YAW_RATE]) == pytest.approx(float(recorded[YAW_RATE]), abs=1e-6)
        assert torch.equal(frame.pose[1], other.pose[1])  # walks straight on: as without data_pose
        # without data_pose the GP mean's pose (and the recorded yaw)
        assert torch.equal(other.pose[0, rest], plain.controller.pose[0, rest])
    assert torch.allclose(frame.pose[0, rest].double(), recorded[rest], atol=1e-6)  # faded in
    assert float(offset[rest].abs().max()) > 1e-2  # the recorded pose is not the GP mean's
    driver.command(0, TrackCommand(start[0], "16_16"))  # off the rows
    body = [c for c in rest if c not in ROOT_MOTION]  # the track's warp scales the root's motion
    for k in range(1, fade + 2):
        frame = driver.step()
        gp = driver.controller.pose[0].double()
        weight = max(1.0 - k / fade, 0.0)  # the last row's offset, fading out
        assert torch.allclose(frame.pose[0, body].double(), gp[body] + weight * offset[body], atol=1e-6)
    assert torch.allclose(frame.pose[0, body].double(), driver.controller.pose[0, body].double(), atol=1e-6)


def test_entering_a_turn_carries_the_pose_jump_and_lets_it_decay(turning: TrainedDynamics) -> None:
    """HeadingConfig.inertia: on the step a character enters a turn window (pull 1) its body
    keeps the pose it was last shown in, as an offset from the new pose that decays smoothly to
    0 over the inertia time; the root's motion, and so every control decision, is untouched, and
    a character not turning is as without it."""
    ctx = SynthesisContext.for_trained(turning)
    hist = torch.stack([ctx.history(Start("16_16", 0.3))] * 2)
    start = [ctx.track_index("16_16")] * 2
    steps = 6
    inertia = HeadingConfig(inertia=steps / ctx.latent.frames.fps)
    # the gates off in both (test_gate): they would bound the entry's jump themselves
    held = Driver(ctx, hist, start_tracks=start, heading=inertia, pose_gate=0.0, joint_gate=0.0)
    plain = Driver(
        ctx, hist, start_tracks=start, heading=HeadingConfig(inertia=0.0), pose_gate=0.0, joint_gate=0.0
    )
    turn = HeadingCommand(HeadingTarget(SpeedTarget.hold(1.2), turn=90), "turn=90")
    root = list(ROOT_MOTION)
    body = [c for c in range(plain.controller.pose.shape[1]) if c not in root]
    for _ in range(3):  # walking straight: the same
        a, b = held.step(), plain.step()
        assert torch.equal(a.pose, b.pose)
    for d in (held, plain):
        d.command(0, turn)
    shown = a.pose[0].double()  # the pose character 0 was last shown in
    a, b = held.step(), plain.step()
    assert held.turning[0] >= 0 and held.turning[0] == plain.turning[0]
    jump = (shown - b.pose[0].double())[body]
    assert float(jump.abs().max()) > 0.1  # the entry jumps (the state is pulled onto the trial's rows)
    for k in range(1, steps + 2):
        s = min(k / (steps + 1), 1.0)
        decay = 1.0 - s * s * (3.0 - 2.0 * s)
        assert torch.allclose(a.pose[0, body].double(), b.pose[0, body].double() + decay * jump, atol=1e-5)
        assert torch.equal(a.pose[:, root], b.pose[:, root]) and torch.equal(a.pose[1], b.pose[1])
        assert torch.equal(a.latent, b.latent)
        a, b = held.step(), plain.step()
    assert torch.equal(a.pose, b.pose)  # decayed: as without it
    # a veer's pull of 0.5 takes 4 steps to leave less than a tenth of its gap: the offset is
    # taken again at each of them; a turn's pull of 1 at its entry alone
    veer = next(k for k, st in enumerate(ctx.styles) if st.kind == VEER)
    assert held._pulled_in(veer) == 4 and held._pulled_in(int(held.turning[0])) == 1


def test_a_stalled_follower_of_a_turning_trial_is_pulled_along_its_track(
    turning: TrainedDynamics, monkeypatch: pytest.MonkeyPatch
) -> None:
    """SpeedConfig.stall_pull on a followed track: a character whose latent path stands still on
    the track of a trial that turns (or veers) is pulled by stall_pull to the successor of its
    track window's last row, and on while it stays stalled (a row past the row last pulled to,
    if that is ahead: not to a fixed point between two rows); on a straight trial's track it is
    not pulled (the warp leaves it, rate 1)."""
    ctx = SynthesisContext.for_trained(turning)
    turn = next(k for k, s in enumerate(ctx.styles) if s.kind == TURN)
    straight = ctx.track_index("16_16")
    hist = torch.stack([ctx.history(Start("16_16", 0.3))] * 2)

    def pulls(
        speed: SpeedConfig, moved: float, steps: int = 1, stuck: bool = False
    ) -> tuple[torch.Tensor, torch.Tensor, Driver, list[int]]:
        driver = Driver(ctx, hist, start_tracks=[straight] * 2, speed=speed)
        monkeypatch.setattr(driver.span, "moved", lambda: np.full(2, moved))
        if stuck:  # the track window's row stays where it first aligned (a fixed point)
            align, first = driver._track_rows, []

            def track_rows(*args: object) -> object:
                first.append(first[0] if first else align(*args))  # type: ignore[arg-type]
                return first[-1]

            monkeypatch.setattr(driver, "_track_rows", track_rows)
        seen: list[tuple[torch.Tensor, torch.Tensor]] = []
        inner = driver.controller.step

        def spy(target: object = None, mask: object = None, pull: object = None) -> object:
            assert pull is not None
            seen.append((pull[0].clone(), pull[1].clone()))  # type: ignore[index]
            return inner(target, mask, pull)  # type: ignore[arg-type]

        monkeypatch.setattr(driver.controller, "step", spy)
        driver.command(0, TrackCommand(turn, ctx.track_names[turn]))
        driver.command(1, TrackCommand(straight, "16_16"))
        rows = []
        for _ in range(steps):
            driver.step()
            rows.append(int(driver._rows[0]))
        return seen[-1][0], seen[-1][1], driver, rows

    goals, gains, driver, rows = pulls(SpeedConfig(stall_pull=0.5), 0.0)  # both stalled
    assert float(gains[0]) == pytest.approx(0.5) and float(gains[1]) == 0.0
    assert torch.equal(goals[0], ctx.track_X[rows[0] + 1].to(goals))
    goals, gains, driver, rows = pulls(SpeedConfig(stall_pull=0.5), 0.0, steps=4, stuck=True)
    assert rows == [rows[0]] * 4  # its window's row stays: each stalled step pulls a row further on
    assert int(driver._stall_row[0]) == rows[0] + 4  # (the trial is long enough here)
    assert torch.equal(goals[0], ctx.track_X[rows[0] + 4].to(goals))
    _, gains, _, _ = pulls(SpeedConfig(stall_pull=0.0), 0.0)
    assert float(gains[0]) == 0.0
    _, gains, driver, _ = pulls(SpeedConfig(stall_pull=0.5), 1e3)  # walking: the warp's pull alone
    assert float(gains[0]) == pytest.approx(1.0 - driver.rate[0], abs=1e-6)
    assert int(driver._stall_row[0]) == -1


def test_a_small_error_veers_and_a_hold_keeps_the_goal(turning: TrainedDynamics) -> None:
    ctx = SynthesisContext.for_trained(turning)
    veer = [k for k, s in enumerate(ctx.styles) if s.kind == VEER]
    hist = ctx.history(Start("16_16", 0.3))[None]
    driver = Driver(ctx, hist, default="hold", start_tracks=[ctx.track_index("16_16")])
    walked = float(driver.walked_speed()[0])
    driver.command(0, HeadingCommand(HeadingTarget(None, heading=30), "heading=30"))
    # no speed commanded: the speed walked when the command starts, within speed control's range
    assert driver.commanded_speed(0) == pytest.approx(min(max(walked, ctx.speeds.low), ctx.speeds.high))
    driver.step()
    assert driver.turning[0] in veer  # 30 degrees left: the left veer (the only one)
    driver.command(0, None)  # under hold: keeps walking towards 30 degrees
    cmd = driver.commands[0]
    assert isinstance(cmd, HeadingCommand) and cmd.target.heading == pytest.approx(30.0)
    # on data that turns, a speed command keeps the heading the character has when it starts
    driver.command(0, SpeedCommand(SpeedTarget.hold(1.2), "speed=1.2"))
    cmd = driver.commands[0]
    assert (
        isinstance(cmd, HeadingCommand)
        and cmd.label == "speed=1.2"
        and cmd.target.speed == SpeedTarget.hold(1.2)
    )
    assert driver.goal[0] == pytest.approx(float(wrap(driver.heading[:1])[0]), abs=1e-6)
    # the same speed again carries on (the page sends it every frame): the goal stays
    goal = float(driver.goal[0])
    driver.heading[0] += 0.3
    driver.command(0, SpeedCommand(SpeedTarget.hold(1.2), "speed=1.2"))
    assert driver.commands[0] is cmd and driver.goal[0] == goal
    # and the hold of a straight trial is its speed towards the heading the character has then
    straight = Driver(ctx, hist, default="hold", start_tracks=[ctx.track_index("16_21")], headings=[0.4])
    held = straight.commands[0]
    assert isinstance(held, HeadingCommand) and held.label == "hold 16_21"
    assert held.target.speed == SpeedTarget.hold(ctx.styles[ctx.track_index("16_21")].speed)
    assert straight.goal[0] == pytest.approx(0.4)
    # without keep, the speed blend alone and the trial's track
    plain = Driver(
        ctx, hist, default="hold", start_tracks=[ctx.track_index("16_21")], heading=HeadingConfig(keep=False)
    )
    assert isinstance(plain.commands[0], TrackCommand)
    plain.command(0, SpeedCommand(SpeedTarget.hold(1.2), "speed=1.2"))
    assert isinstance(plain.commands[0], SpeedCommand) and np.isnan(plain.goal[0])


def test_synthesis_under_a_heading_schedule_is_finite_and_takes_and_splits_batches(
    turning: TrainedDynamics,
) -> None:
    ctx = SynthesisContext.for_trained(turning)
    plan = [parse_control("10:speed=1.2,turn=90+80"), parse_control("90:heading=0")]
    out = synthesize(ctx, [Start("16_16", 0.2), Start("16_21", 0.2)], [plan, []], SynthesisConfig(frames=160))
    assert np.isfinite(out.poses).all()
    assert out.control[0, 10] == "speed=1.2,turn=90" and out.control[0, 100] == "heading=0"
    assert out.speed_command is not None and out.speed_command[0, 10] == pytest.approx(1.2)
    # the heading the driver integrates is the decoded motion's
    hist = torch.stack([ctx.history(Start("16_16", 0.2))] * 2)
    driver = Driver(ctx, hist, headings=[0.0, 1.0])
    driver.command(1, HeadingCommand(HeadingTarget(SpeedTarget.hold(1.2), turn=90), "turn=90"))
    poses = [driver.controller.pose.double().cpu().numpy()]
    for _ in range(40):
        poses.append(driver.step().pose.double().cpu().numpy())
    motion = ctx.latent.frames.decode(np.stack(poses)[:, 1])
    assert float(motion.headings()[-1] - motion.headings()[0]) == pytest.approx(
        float(driver.heading[1] - 1.0), abs=1e-3
    )
    part = driver.take([1])
    assert part.turning.tolist() == driver.turning[[1]].tolist() and part.goal[0] == driver.goal[1]
    part.extend(driver.take([0]))
    assert part.heading.tolist() == pytest.approx([driver.heading[1], driver.heading[0]])


def test_a_stop_is_parsed_and_refused_without_stopping_trials(turning_run: Path) -> None:
    seg = parse_control("30:stop")
    assert seg.stopping and seg.target == "stop" and seg.spec == "30:stop" and seg.count is None
    # the tiny run has no stopping trial: refused with one line
    tiny = SynthesisContext.for_trained(load_trained(turning_run, recipe="tracking"))
    assert not [s for s in tiny.styles if s.kind == STOP]
    with pytest.raises(MotionManifoldError, match="no training trial stops"):
        synthesize(tiny, [Start("16_16", 0.2)], [[seg]], SynthesisConfig(frames=40))


def test_stop_mechanics_on_a_run_with_a_stopping_trial(stopping: TrainedDynamics) -> None:
    ctx = SynthesisContext.for_trained(stopping)
    stop = next(k for k, s in enumerate(ctx.styles) if s.kind == STOP)
    lo, hi = ctx.styles[stop].rows
    assert ctx.latent.frames.bounds[stop] < lo < hi == ctx.latent.frames.bounds[stop + 1]
    hist = ctx.history(Start("16_16", 0.3))[None]
    # the GP mean's pose (HeadingConfig.data_pose, the recorded one, is checked at the end)
    gp_pose = HeadingConfig(data_pose=False)
    driver = Driver(ctx, hist, default="hold", start_tracks=[ctx.track_index("16_16")], heading=gp_pose)
    recorded = Driver(ctx, hist, default="hold", start_tracks=[ctx.track_index("16_16")])
    for d in (driver, recorded):
        d.command(0, StopCommand())
    assert driver.commanded_speed(0) == 0.0
    rows = []
    for _ in range(HeadingConfig().stall * (hi - lo + 30)):  # at least a row every `stall` steps
        driver.step()
        recorded.step()
        rows.append(int(driver._rows[0]))
    assert driver.turning[0] == stop and all(b >= a for a, b in pairwise(rows))
    end = ctx.latent.frames.bounds[stop + 1] - 2
    assert rows[-1] == end  # it stands at the trial's end
    # standing, its root stands still: not as the GP mean there would move, nor the trial's last
    # frame (which still drifts)
    f = ctx.latent.frames
    frame = driver.step()
    cols = [FORWARD, LATERAL, YAW_RATE]
    still = -f.stats.mean[cols] / f.stats.std[cols]  # standardized 0 m/s and 0 rad/s
    np.testing.assert_allclose(frame.pose[0, cols].double().numpy(), still, atol=1e-6)
    mean = ctx.latent.decoder.decode_mean(frame.latent[:1].double()).detach().numpy()[0, cols]
    assert not np.allclose(mean, still, atol=1e-3)  # the GP mean would move
    assert not np.allclose(f.Y[end + 1, cols], still, atol=1e-3)  # so does the last frame
    others = [c for c in range(f.Y.shape[1]) if c not in cols]
    np.testing.assert_allclose(
        frame.pose[0, others].double().numpy(),
        ctx.latent.decoder.decode_mean(frame.latent[:1].double()).detach().numpy()[0, others],
        atol=1e-4,
    )
    # with data_pose (the default) it stands in the trial's last recorded pose, its root still
    assert int(recorded._rows[0]) == end
    pose = recorded.step().pose[0].double().numpy()
    np.testing.assert_allclose(pose[others], f.Y[end + 1, others], atol=1e-6)
    np.testing.assert_allclose(pose[cols], still, atol=1e-6)
    # a later hold keeps standing, it does not stop again from the start of the stopping rows
    driver.command(0, None)
    driver.step()
    assert isinstance(driver.commands[0], StopCommand) and int(driver._rows[0]) == end


@pytest.fixture(scope="module")
def stopping(stopping_run: Path) -> TrainedDynamics:
    return load_trained(stopping_run, recipe="tracking")
