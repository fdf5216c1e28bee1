from __future__ import annotations

import numpy as np
import pytest
import torch

from motionmanifold.control.controller import Controller
from motionmanifold.control.schedule import ControlSegment, Start
from motionmanifold.control.synthesis import SynthesisConfig, SynthesisContext, synthesize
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


def test_target_control_follows_the_aligned_target_track(
    ctx: SynthesisContext, trained: TrainedDynamics
) -> None:
    """The control states of a trial target are the aligned rows of that trial, one row on per step."""
    seen: list[torch.Tensor] = []
    original = Controller.step

    def spy(self: Controller, target=None, mask=None):  # type: ignore[no-untyped-def]
        seen.append(target.states.clone() if target is not None else torch.empty(0))
        return original(self, target, mask)

    Controller.step = spy  # type: ignore[method-assign]
    try:
        synthesize(
            ctx,
            [Start(trial="07_04", phase=0.3)],
            [[ControlSegment(5, 6, trial="07_12")]],
            SynthesisConfig(frames=12),
        )
    finally:
        Controller.step = original  # type: ignore[method-assign]
    X = torch.as_tensor(ctx.latent.X, dtype=torch.float32)
    windows = seen[4:10]  # steps making frames 5..10
    rows = [int(torch.cdist(w[0, -1:], X).argmin()) for w in windows]
    assert rows == list(range(rows[0], rows[0] + 6))
    lo, hi = ctx.latent.frames.bounds[1], ctx.latent.frames.bounds[2]
    assert lo <= rows[0] < hi  # inside 07_12
    assert all(s.numel() == 0 for s in seen[:4] + seen[10:])  # default control around it


def test_ten_thousand_frames_stay_finite_and_leaving_the_manifold_is_reported(ctx: SynthesisContext) -> None:
    s = synthesize(ctx, [Start(trial="07_04", phase=0.0)], [[]], SynthesisConfig(frames=10_000))
    assert np.all(np.isfinite(s.latents)) and np.all(np.isfinite(s.poses))
    assert s.off_manifold.shape == (1, 10_000) and 0 <= s.stable_frames[0] <= 10_000
    # the flag is the GP variance against half the prior's: far from every training latent it is set
    d = np.linalg.norm(s.latents[0][:, None, :] - ctx.latent.X[None, ::10, :], axis=-1).min(axis=1)
    ls = float(np.exp(ctx.latent.decoder.log_lengthscales.detach().numpy()).max())  # type: ignore[attr-defined]
    far = d > 4 * ls
    assert np.all(s.off_manifold[0][far])
    assert not s.off_manifold[0][0]  # the start is a training frame
