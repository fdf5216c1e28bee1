"""The pose gate (control/gate.py): each part of the shown body moves at most the data's own rate."""

from __future__ import annotations

from dataclasses import replace
from itertools import pairwise
from pathlib import Path

import numpy as np
import pytest
import torch

from motionmanifold.control.context import SynthesisContext
from motionmanifold.control.driver import ROOT_MOTION, Driver, HeadingCommand
from motionmanifold.control.gate import (
    GATE_QUANTILE,
    STILL,
    PoseGate,
    gate_for,
    group_rate_limits,
    joint_gate_for,
)
from motionmanifold.control.heading import HeadingConfig, HeadingTarget
from motionmanifold.control.schedule import Start
from motionmanifold.control.speed import SpeedTarget
from motionmanifold.control.synthesis import SynthesisConfig
from motionmanifold.dynamics.run import TrainedDynamics, load_trained
from motionmanifold.errors import MotionManifoldError
from motionmanifold.features.pose import FORWARD, LATERAL, YAW_RATE


@pytest.fixture(scope="module")
def turning(turning_run: Path) -> TrainedDynamics:
    return load_trained(turning_run, recipe="tracking")


def test_limits_are_each_groups_quantile_of_its_changes_within_the_trials() -> None:
    """A group's limit is the quantile of the norm of its columns' change between consecutive
    frames of one trial; the jump from one trial's last frame to the next one's first is no
    change of either."""
    rng = np.random.default_rng(0)
    a = np.cumsum(rng.normal(size=(50, 3)), axis=0)
    b = 100.0 + np.cumsum(rng.normal(size=(30, 3)), axis=0)  # far from a: the seam is a big jump
    Y = np.concatenate([a, b])
    groups = [slice(0, 2), slice(2, 3)]
    got = group_rate_limits(Y, (0, 50, 80), groups, quantile=0.9)
    steps = np.concatenate([np.diff(a, axis=0), np.diff(b, axis=0)])
    want = [np.quantile(np.linalg.norm(steps[:, g], axis=1), 0.9) for g in groups]
    assert got == pytest.approx(want, rel=1e-12)
    assert group_rate_limits(Y, (0, 50, 80), groups, quantile=1.0)[0] < 10.0  # the seam's 100 not in it
    with pytest.raises(MotionManifoldError, match="quantile"):
        group_rate_limits(Y, (0, 80), groups, quantile=0.0)
    with pytest.raises(MotionManifoldError, match="two frames"):
        group_rate_limits(Y[:1], (0, 1), groups)


def test_a_fast_group_moves_its_limit_towards_the_new_pose_and_catches_up() -> None:
    """A group asked to move further than its limit moves exactly that far, straight towards the
    new pose; groups within their limit and columns outside every group are the new pose's; a
    group whose limit is 0 or rounding (it never moved in the data) is left free; once the new pose stands
    still the shown one reaches it at the limit's rate."""
    gate = PoseGate([slice(0, 2), slice(2, 3), slice(4, 5), slice(5, 6)], np.array([0.5, 1.0, 0.0, 1e-15]))
    shown = torch.zeros(2, 6, dtype=torch.float64)
    new = torch.tensor(
        [[3.0, 4.0, 0.5, 7.0, 9.0, 1e-3], [0.1, 0.1, -0.2, 1.0, 2.0, 0.0]], dtype=torch.float64
    )
    out, held = gate.apply(shown, new)
    assert held.tolist() == [True, False]
    assert out[0, :2].tolist() == pytest.approx([0.3, 0.4])  # 0.5 along (3, 4) / 5
    assert out[0, 2:].tolist() == [0.5, 7.0, 9.0, 1e-3]  # within its limit, ungated, still
    assert torch.equal(out[1], new[1])
    untouched, none = gate.apply(shown[1:], new[1:])
    assert untouched is new[1:] or torch.equal(untouched, new[1:])
    assert not none.any()
    for k in range(2, 12):
        out, held = gate.apply(out, new)
        moved = min(0.5 * k, 5.0) / 5.0
        assert out[0, :2].tolist() == pytest.approx([3.0 * moved, 4.0 * moved])
    assert torch.equal(out[0], new[0]) and not held[0]
    f32, _ = gate.apply(shown.float(), new.float())
    assert f32.dtype == torch.float32 and f32[0, :2].tolist() == pytest.approx([0.3, 0.4])
    with pytest.raises(MotionManifoldError, match="limits"):
        PoseGate([slice(0, 2)], np.array([0.5, 1.0]))
    with pytest.raises(MotionManifoldError, match=">= 0"):
        PoseGate([slice(0, 2)], np.array([-1.0]))
    with pytest.raises(MotionManifoldError, match="overlap"):
        PoseGate([slice(0, 2), slice(1, 3)], np.array([1.0, 1.0]))


def test_the_gates_are_the_tracking_recipes_and_off_under_the_papers() -> None:
    assert gate_for(None, "tracking") == 1.0 and gate_for(None, "paper") == 0.0
    assert joint_gate_for(None, "tracking") == 1.0 and joint_gate_for(None, "paper") == 0.0
    assert joint_gate_for(0.0, "tracking") == 0.0
    assert gate_for(0.0, "tracking") == 0.0 and gate_for(2.0, "paper") == 2.0
    with pytest.raises(MotionManifoldError, match="pose-gate"):
        SynthesisConfig(pose_gate=-1.0)
    with pytest.raises(MotionManifoldError, match="pose-gate"):
        SynthesisConfig(pose_gate=float("nan"))


def test_the_context_gates_the_body_not_the_roots_motion(turning: TrainedDynamics) -> None:
    ctx = SynthesisContext.for_trained(turning)
    cols = {c for g in ctx.gate_groups for c in range(g.start, g.stop)}
    assert cols.isdisjoint({FORWARD, LATERAL, YAW_RATE})
    assert len(cols) == ctx.latent.frames.Y.shape[1] - 3
    f = ctx.latent.frames
    assert ctx.gate_limits == pytest.approx(group_rate_limits(f.Y, f.bounds, ctx.gate_groups, GATE_QUANTILE))
    assert (ctx.gate_limits > 0.1).sum() > len(ctx.gate_groups) // 2  # most parts of the body move


def test_a_gated_driver_shows_the_body_within_its_limits_and_decides_as_without(
    turning: TrainedDynamics,
) -> None:
    """Through a turn's entry (its state pulled onto the trial's rows at once, its pose jumping):
    with the gate each gated group of the shown pose moves at most its limit a frame and the
    frames it held back are flagged; the states, the root's motion and so every control decision
    are those of the same driver without the gate; at a factor so large that nothing is held
    back, the poses are those without the gate."""
    ctx = SynthesisContext.for_trained(turning)
    hist = torch.stack([ctx.history(Start("16_16", 0.3))] * 2)
    start = [ctx.track_index("16_16")] * 2
    heading = HeadingConfig(inertia=0.0)  # the entry's jump unsmoothed: the gate alone acts on it
    factor = 0.5  # tighter than the data's own rate, so that it acts at once on a small fixture
    drivers = [
        Driver(ctx, hist, start_tracks=start, heading=heading, pose_gate=g, joint_gate=0.0)
        for g in (factor, 0.0, 1e6)
    ]
    gated, plain, loose = drivers
    assert gated._gate is not None and plain._gate is None
    turn = HeadingCommand(HeadingTarget(SpeedTarget.hold(1.2), turn=90), "turn=90")
    root = list(ROOT_MOTION)
    limits = torch.as_tensor(factor * ctx.gate_limits)
    shown = gated.controller.pose.double().clone()
    held_any = False
    for k in range(40):
        if k == 3:
            for d in drivers:
                d.command(0, turn)
        a, b, c = (d.step() for d in drivers)
        assert torch.equal(a.latent, b.latent) and torch.equal(a.pose[:, root], b.pose[:, root])
        assert torch.equal(c.pose, b.pose) and not loose.gated.any()
        step = a.pose.double() - shown
        norms = torch.stack([step[:, g].norm(dim=1) for g in ctx.gate_groups], dim=1)
        bounded = limits > STILL  # the others are free
        # (the poses are float32: the limit's last digits are rounded)
        assert bool((norms[:, bounded] <= limits[bounded] * (1 + 1e-6)).all())
        differs = (a.pose != b.pose).any(dim=1).numpy()
        assert not (differs & ~gated.gated).any()  # shown as without it unless held back
        held_any |= bool(gated.gated.any())
        shown = a.pose.double().clone()
    assert held_any


def test_synthesis_reports_the_frames_the_gate_held_back(turning: TrainedDynamics) -> None:
    from motionmanifold.control.schedule import parse_control
    from motionmanifold.control.synthesis import synthesize

    ctx = SynthesisContext.for_trained(turning)
    cfg = SynthesisConfig(frames=40, pose_gate=0.5, joint_gate=0.0, heading=HeadingConfig(inertia=0.0))
    plan = [parse_control("3:speed=1.2,turn=90")]
    gated = synthesize(ctx, [Start("16_16", 0.3)], [plan], cfg)
    plain = synthesize(ctx, [Start("16_16", 0.3)], [plan], replace(cfg, pose_gate=0.0, joint_gate=0.0))
    assert gated.gated is not None and gated.gated.shape == (1, 40) and gated.gated.any()
    assert plain.gated is not None and not plain.gated.any()
    assert np.array_equal(gated.latents, plain.latents)


def test_the_joint_gate_bounds_the_largest_joint_move_and_decides_as_without(
    turning: TrainedDynamics,
) -> None:
    """SynthesisConfig.joint_gate: through a turn's entry no joint of the shown body moves
    further in a frame, relative to the root, than the factor times the data's largest move
    (to the secant steps' precision), the frames it held back are flagged, and the states and
    the root's motion are those without it; its limit is the training frames' 99.9th
    percentile of that move."""
    from motionmanifold.control.gate import joint_move_limit

    ctx = SynthesisContext.for_trained(turning)
    f = ctx.latent.frames
    P = ctx.body.positions(torch.as_tensor(f.Y)).numpy()
    moves = np.concatenate(
        [np.linalg.norm(np.diff(P[a:b], axis=0), axis=-1).max(axis=1) for a, b in pairwise(f.bounds)]
    )
    assert ctx.joint_limit == pytest.approx(np.quantile(moves, GATE_QUANTILE))
    assert joint_move_limit(ctx.body, f.Y, f.bounds, 1.0) == pytest.approx(moves.max())
    hist = torch.stack([ctx.history(Start("16_16", 0.3))] * 2)
    start = [ctx.track_index("16_16")] * 2
    heading = HeadingConfig(inertia=0.0)
    factor = 0.5
    gated = Driver(ctx, hist, start_tracks=start, heading=heading, pose_gate=0.0, joint_gate=factor)
    plain = Driver(ctx, hist, start_tracks=start, heading=heading, pose_gate=0.0, joint_gate=0.0)
    turn = HeadingCommand(HeadingTarget(SpeedTarget.hold(1.2), turn=90), "turn=90")
    root = list(ROOT_MOTION)
    shown = ctx.body.positions(gated.controller.pose)
    held_any = False
    for k in range(40):
        if k == 3:
            for d in (gated, plain):
                d.command(0, turn)
        a, b = gated.step(), plain.step()
        assert torch.equal(a.latent, b.latent) and torch.equal(a.pose[:, root], b.pose[:, root])
        joints = ctx.body.positions(a.pose)
        move = torch.linalg.vector_norm(joints - shown, dim=-1).amax(dim=1)
        assert bool((move <= factor * ctx.joint_limit * 1.01).all())
        differs = (a.pose != b.pose).any(dim=1).numpy()
        assert not (differs & ~gated.gated).any()
        held_any |= bool(gated.gated.any())
        shown = joints
    assert held_any
    with pytest.raises(MotionManifoldError, match="joint-gate"):
        SynthesisConfig(joint_gate=-1.0)


def test_the_joint_gates_kernel_is_its_torch_arithmetic(
    turning: TrainedDynamics, monkeypatch: pytest.MonkeyPatch
) -> None:
    """On a CPU JointGate.apply runs one numba kernel: the same characters held back, the same
    poses and joints as the torch path to rounding (float64 and float32 poses, a NaN pose, none
    held back: the new poses themselves); poses with a gradient, or a machine without numba, run
    torch; mismatched shapes are refused."""
    import motionmanifold.control.gate as gate_module
    from motionmanifold.control.gate import JointGate

    ctx = SynthesisContext.for_trained(turning)
    f = ctx.latent.frames
    rng = np.random.default_rng(3)
    shown = torch.as_tensor(f.Y[rng.choice(len(f.Y), 200)])
    new = shown + torch.as_tensor(rng.normal(scale=0.05, size=shown.shape))
    new[::2] += torch.as_tensor(rng.normal(scale=1.0, size=new[::2].shape))
    new[0, 12] = float("nan")  # neither path holds a NaN pose back (its move is NaN)
    gate = JointGate(ctx.body, ctx.joint_limit, ctx.body_columns)
    joints = ctx.body.positions(shown)
    for dtype in (torch.float64, torch.float32):
        a, b = shown.to(dtype), new.to(dtype)
        pose, held, at = gate.apply_kernel(a, joints, b)
        pose_t, held_t, at_t = gate.apply_torch(a, joints, b)
        assert 20 < int(held.sum()) < 200 and torch.equal(held, held_t) and not held[0]
        assert pose.dtype == dtype and at.dtype == torch.float64 and held.dtype == torch.bool
        torch.testing.assert_close(pose[~held], b[~held], rtol=0, atol=0, equal_nan=True)
        np.testing.assert_allclose(pose.double().numpy(), pose_t.double().numpy(), rtol=0, atol=1e-12)
        np.testing.assert_allclose(at.numpy(), at_t.numpy(), rtol=0, atol=1e-12)
    calm = shown + 1e-4
    pose, held, _ = gate.apply_kernel(shown, joints, calm)
    assert not held.any() and pose is calm

    def refuse(*_: object) -> None:
        raise AssertionError("the other path ran")

    with monkeypatch.context() as m:
        m.setattr(JointGate, "apply_torch", refuse)
        got, want = gate.apply(shown, joints, new)[0], gate.apply_kernel(shown, joints, new)[0]
        torch.testing.assert_close(got, want, rtol=0, atol=0, equal_nan=True)
    with monkeypatch.context() as m:
        m.setattr(JointGate, "apply_kernel", refuse)
        gate.apply(shown, joints, new.clone().requires_grad_())
        m.setattr(gate_module, "HAVE_NUMBA", False)
        gate.apply(shown, joints, new)
    with pytest.raises(MotionManifoldError, match="shown"):
        gate.apply_kernel(shown[:10], joints, new)
    monkeypatch.setattr(gate_module, "HAVE_NUMBA", False)
    with pytest.raises(MotionManifoldError, match="numba"):
        gate.apply_kernel(shown, joints, new)
