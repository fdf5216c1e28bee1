from __future__ import annotations

import numpy as np
import pytest
import torch

from motionmanifold.control.context import SynthesisContext
from motionmanifold.control.controller import Controller
from motionmanifold.control.schedule import ControlSegment, Start
from motionmanifold.control.synthesis import SynthesisConfig, synthesize
from motionmanifold.dynamics.rollout import autoregress
from motionmanifold.dynamics.run import TrainedDynamics
from motionmanifold.errors import MotionManifoldError


@pytest.fixture(scope="module")
def ctx(trained: TrainedDynamics) -> SynthesisContext:
    return SynthesisContext(trained.model, trained.latent)


def histories(ctx: SynthesisContext, *starts: str) -> torch.Tensor:
    return torch.stack(
        [ctx.history(Start(trial=t.split("@")[0], phase=float(t.split("@")[1]))) for t in starts]
    )


def test_default_control_is_the_autoregressive_rollout(
    ctx: SynthesisContext, trained: TrainedDynamics
) -> None:
    h = histories(ctx, "07_04@0.2", "07_12@0.6")
    c = Controller(trained.model, trained.latent.decoder, h)
    ours = torch.stack([c.step().latent for _ in range(40)], dim=1)
    ref = autoregress(trained.model, trained.latent.decoder, h.double(), 40)
    assert torch.allclose(ours, ref, atol=1e-5)
    assert c.steps == 40 and c.pose.shape == (2, trained.latent.pose_dim)


def test_batch_equals_one_at_a_time_and_mask_selects(ctx: SynthesisContext, trained: TrainedDynamics) -> None:
    h = histories(ctx, "07_04@0.2", "07_12@0.6")
    m, dec = trained.model, trained.latent.decoder
    both = Controller(m, dec, h)
    a, b = Controller(m, dec, h[0]), Controller(m, dec, h[1])
    target = both.embed(torch.as_tensor(ctx.latent.X[5], dtype=torch.float32))
    ta = a.embed(torch.as_tensor(ctx.latent.X[5], dtype=torch.float32))
    mask = torch.tensor([True, False])
    for _ in range(15):
        fb = both.step(target, mask)
        fa, f1 = a.step(ta), b.step()
        assert torch.allclose(fb.latent[0], fa.latent[0], atol=1e-5)
        assert torch.allclose(fb.latent[1], f1.latent[0], atol=1e-5)
    assert not torch.allclose(fa.latent[0], f1.latent[0])


def test_controller_refuses_bad_histories(trained: TrainedDynamics) -> None:
    m, dec = trained.model, trained.latent.decoder
    with pytest.raises(MotionManifoldError, match="history must be"):
        Controller(m, dec, torch.zeros(2, 9, 3))
    with pytest.raises(MotionManifoldError, match="NaN"):
        Controller(m, dec, torch.full((4, 3), float("nan")))


def test_synthesis_starts_at_the_start_and_labels_the_controls(ctx: SynthesisContext) -> None:
    start = Start(trial="07_04", phase=0.5)
    plan = [ControlSegment(20, 10, trial="07_12"), ControlSegment(40, 5, point=(0.0, 0.0, 0.0))]
    s = synthesize(ctx, [start, Start(trial="07_12", phase=0.1)], [plan, []], SynthesisConfig(frames=60))
    assert s.latents.shape == (2, 60, 3) and s.poses.shape[:2] == (2, 60) and s.variance.shape == (2, 60)
    row = ctx.start_row(start)
    assert np.allclose(s.latents[0, 0], ctx.latent.X[row], atol=1e-6)
    assert set(s.control[0, 20:30]) == {"07_12"} and set(s.control[0, 40:45]) == {"0,0,0"}
    assert set(s.control[0, :20]) == {""} and set(s.control[1]) == {""}
    assert np.all(np.isfinite(s.latents)) and np.all(s.variance >= 0)


def window_rows(ctx: SynthesisContext, seen: list[tuple[torch.Tensor, torch.Tensor]]) -> list[int]:
    """The training row each target window ends at; and every window must be the n rows up to it
    (clamped at the trial's first row), not only end there."""
    X = ctx.latent.X
    rows = []
    for states, _ in seen:
        row = int(np.linalg.norm(X - states[0, -1].numpy(), axis=1).argmin())
        k = int(np.searchsorted(ctx.latent.frames.bounds, row, side="right")) - 1
        idx = np.maximum(np.arange(row - ctx.n + 1, row + 1), ctx.latent.frames.bounds[k])
        assert np.allclose(states[0].numpy(), X[idx], atol=1e-6)
        rows.append(row)
    return rows


def closest_phase_row(ctx: SynthesisContext, trial: int, phase: float, below: int) -> int:
    """The paper recipe's alignment rule, written out: the row of ``trial`` with a full history and
    below ``below`` whose gait phase is circularly closest to ``phase``."""
    lo = ctx.latent.frames.bounds[trial]
    rows = np.arange(lo + ctx.n - 1, below)
    d = np.abs(ctx.phases.phase[rows] - phase) % 1.0
    return int(rows[np.argmin(np.minimum(d, 1.0 - d))])


def test_target_control_follows_the_aligned_target_track(
    ctx: SynthesisContext, spy: list[tuple[torch.Tensor, torch.Tensor]]
) -> None:
    """The control states of a trial target are the aligned rows of that trial, one row on per step."""
    assert ctx.recipe == "paper"
    synthesize(
        ctx,
        [Start(trial="07_04", phase=0.3)],
        [[ControlSegment(5, 6, trial="07_12")]],
        SynthesisConfig(frames=12),
    )
    rows = window_rows(ctx, spy[4:10])  # steps making frames 5..10
    assert rows == list(range(rows[0], rows[0] + 6))
    lo, hi = ctx.latent.frames.bounds[1], ctx.latent.frames.bounds[2]
    assert lo <= rows[0] < hi  # inside 07_12
    assert all(s.numel() == 0 for s, _ in spy[:4] + spy[10:])  # default control around it
    # aligned at the segment's start: the character's phase is that of the training frame nearest
    # to the state the first controlled step starts from (frame 4), and the first window ends at
    # the 07_12 row of the closest phase
    x4 = spy[4][1][0].numpy()
    phase = float(ctx.phases.phase[np.linalg.norm(ctx.latent.X - x4, axis=1).argmin()])
    assert rows[0] == closest_phase_row(ctx, 1, phase, hi)


def test_a_target_track_jumps_back_a_stride_at_the_trials_end(
    ctx: SynthesisContext, spy: list[tuple[torch.Tensor, torch.Tensor]]
) -> None:
    """A segment longer than the target trial: at the trial's last row the track jumps back at
    least half a stride, to the row with the phase the next frame would have, and goes on."""
    lo, hi = ctx.latent.frames.bounds[1], ctx.latent.frames.bounds[2]
    length = hi - lo + 30  # passes 07_12's end at least once, wherever the alignment starts
    synthesize(
        ctx,
        [Start(trial="07_04", phase=0.3)],
        [[ControlSegment(1, length, trial="07_12")]],
        SynthesisConfig(frames=length + 1),
    )
    rows = window_rows(ctx, spy)
    assert len(rows) == length and all(lo + ctx.n - 1 <= r < hi for r in rows)
    jumps = [i for i in range(len(rows) - 1) if rows[i + 1] != rows[i] + 1]
    assert jumps, "the track never reached the trial's end"
    period = float(ctx.phases.periods[1])
    for i in jumps:
        assert rows[i] == hi - 1  # only at the trial's end
        assert rows[i + 1] <= hi - 1 - period / 2  # at least half a stride back
        want = (ctx.phases.phase[hi - 1] + 1.0 / period) % 1.0
        assert rows[i + 1] == closest_phase_row(ctx, 1, want, hi - int(period / 2))
        d = abs(ctx.phases.phase[rows[i + 1]] - want) % 1.0
        assert min(d, 1.0 - d) < 1.0 / period  # a row of that phase exists: within one frame's phase


def test_ten_thousand_frames_stay_finite_and_leaving_the_manifold_is_reported(ctx: SynthesisContext) -> None:
    X = ctx.latent.X
    ls = float(np.exp(ctx.latent.decoder.log_lengthscales.detach().numpy()).max())  # type: ignore[attr-defined]
    # a second character starts far off the manifold, so that the far-frames check below has frames
    far_start = tuple(float(v) for v in X.mean(axis=0) + 20 * ls)
    s = synthesize(
        ctx,
        [Start(trial="07_04", phase=0.0), Start(point=far_start)],
        [[], []],
        SynthesisConfig(frames=10_000),
    )
    assert np.all(np.isfinite(s.latents)) and np.all(np.isfinite(s.poses))
    assert s.off_manifold.shape == (2, 10_000)
    # the flag is the GP variance against half the prior's: far from every training latent it is
    # set, near one it is not
    for b in range(2):
        d = np.linalg.norm(s.latents[b][:, None, :] - X[None, ::10, :], axis=-1).min(axis=1)
        assert np.all(s.off_manifold[b][d > 4 * ls])
        near = np.linalg.norm(s.latents[b][:, None, :] - X[None, :, :], axis=-1).min(axis=1) < 0.05 * ls
        assert not np.any(s.off_manifold[b][near])
    assert not s.off_manifold[0][0]  # the start is a training frame
    assert s.off_manifold[1][0]  # the far start
    # stable frames follow the rule of dynamics/rollout.py with synthesis's own limits: the first
    # off-manifold frame or the first 60-step window moving less than 0.1 data steps per step
    for b in range(2):
        off = np.flatnonzero(s.variance[b] > 0.5 * ctx.prior_variance)
        np.testing.assert_array_equal(s.off_manifold[b], s.variance[b] > 0.5 * ctx.prior_variance)
        steps = np.linalg.norm(np.diff(s.latents[b], axis=0), axis=1)
        mean60 = np.convolve(steps, np.ones(60) / 60, mode="valid")
        frozen = np.flatnonzero(mean60 < 0.1 * ctx.data_step)
        expect = min([10_000] + [int(v[0]) for v in (off, frozen) if v.size])
        assert s.stable_frames[b] == expect, b
    assert s.stable_frames[1] == 0
