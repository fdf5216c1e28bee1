"""The confidence bound (control/confidence.py): the pure function on a variance of known shape, then
the controller's relocation and a synthesis under it on the real manifold."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from motionmanifold.control import confidence
from motionmanifold.control.confidence import confine
from motionmanifold.control.context import SynthesisContext
from motionmanifold.control.controller import Controller
from motionmanifold.control.schedule import ControlSegment, Start
from motionmanifold.control.synthesis import SynthesisConfig, synthesize
from motionmanifold.dynamics.run import TrainedDynamics
from motionmanifold.errors import MotionManifoldError

ANCHORS = torch.tensor([[0.0, 0.0], [4.0, 0.0]], dtype=torch.float64)


def bump_variance(scale: torch.Tensor, anchors: torch.Tensor = ANCHORS) -> object:
    """1 - the largest RBF bump over ``anchors``, lengthscales ``scale``: 0 on one, 1 far away."""

    def variance(x: torch.Tensor) -> torch.Tensor:
        d2 = (((x[:, None, :] - anchors[None]) / scale) ** 2).sum(-1)
        return 1.0 - torch.exp(-0.5 * d2).max(dim=1).values

    return variance


def test_states_within_the_limit_are_not_moved() -> None:
    scale = torch.tensor([1.0, 1.0], dtype=torch.float64)
    x = torch.tensor([[0.3, 0.1], [3.8, -0.2]], dtype=torch.float64)
    out, moved = confine(bump_variance(scale), x, ANCHORS, 0.5, scale)  # type: ignore[arg-type]
    assert moved.numel() == 0
    assert torch.equal(out, x)


def test_a_state_beyond_the_limit_moves_the_least_way_back_to_it() -> None:
    scale = torch.tensor([1.0, 1.0], dtype=torch.float64)
    var = bump_variance(scale)
    x = torch.tensor([[0.1, 0.2], [0.0, 3.0], [5.5, 0.0]], dtype=torch.float64)
    out, moved = confine(var, x, ANCHORS, 0.5, scale)  # type: ignore[arg-type]
    assert moved.tolist() == [1, 2]
    assert torch.equal(out[0], x[0])
    # on the line to the nearest anchor, at the radius where 1 - exp(-r^2 / 2) = 0.5
    r = np.sqrt(2 * np.log(2))
    assert out[1].tolist() == pytest.approx([0.0, r], abs=2e-3)
    assert out[2].tolist() == pytest.approx([4.0 + r, 0.0], abs=2e-3)
    v = var(out)  # type: ignore[operator]
    assert bool((v[1:] <= 0.5).all()) and bool((v[1:] > 0.499).all())


def test_nearest_is_in_the_kernels_lengthscales() -> None:
    # (2, 0) is 2 from the first anchor and 1.5 from the second in plain distance; a lengthscale of
    # 10 along the first dimension makes the first the nearer (and the more confident) one
    anchors = torch.tensor([[0.0, 0.0], [2.0, 1.5]], dtype=torch.float64)
    scale = torch.tensor([10.0, 1.0], dtype=torch.float64)
    var = bump_variance(scale, anchors)
    x = torch.tensor([[2.0, 0.0]], dtype=torch.float64)
    out, moved = confine(var, x, anchors, 1e-3, scale)  # type: ignore[arg-type]
    assert moved.tolist() == [0]
    # towards (0, 0), to where (x / 10)^2 / 2 = -log(1 - 1e-3)
    assert out[0].tolist() == pytest.approx([10 * np.sqrt(-2 * np.log(1 - 1e-3)), 0.0], abs=2e-3)
    out_e, _ = confine(var, x, anchors, 1e-3)  # type: ignore[arg-type]
    assert (
        float(out_e[0, 0]) == pytest.approx(2.0) and float(out_e[0, 1]) > 1.0
    )  # Euclidean: towards (2, 1.5)


@pytest.fixture(scope="module")
def ctx(trained: TrainedDynamics) -> SynthesisContext:
    return SynthesisContext.for_trained(trained)


def test_relocate_remakes_the_pose_and_the_next_input(
    ctx: SynthesisContext, trained: TrainedDynamics
) -> None:
    h = torch.stack([ctx.history(Start(trial=t, phase=0.3)) for t in ("07_04", "07_12")])
    a = Controller(trained.model, ctx.latent.decoder, h)
    b = Controller(trained.model, ctx.latent.decoder, h)
    with pytest.raises(MotionManifoldError, match="no step"):
        a.relocate(torch.tensor([0]), a.x[:1])
    a.step(), b.step()
    # b's second character moved to where a's first is: from then on b steps it as a steps its own
    b.relocate(torch.tensor([1]), a.x[:1].clone())
    assert torch.equal(b.x[1], a.x[0])
    assert torch.allclose(b.pose[1], a.pose[0])
    # the next input and the newest own-history projection are those of the new state
    e, gi = b.net.embed(b.x[1:2], b.pose[1:2])
    assert torch.allclose(b._e[1], e[0])
    newest = b._window()[-1]  # the own window, oldest first: the step just taken is last
    assert torch.allclose(newest[1], gi[0]) and not torch.allclose(newest[1], a._window()[-1][1])
    fa, fb = a.step(), b.step()
    assert not torch.allclose(fb.latent[1], fa.latent[1])
    assert torch.allclose(fb.latent[0], fa.latent[0])  # the others are untouched


def test_a_confined_synthesis_stays_within_its_limit(ctx: SynthesisContext) -> None:
    # a latent point far off the paths as the target: followed, it leaves the manifold
    far = tuple(float(v) for v in ctx.latent.X.max(axis=0) * 3.0)
    starts = [Start(trial="07_04", phase=0.3)]
    plan = [[ControlSegment(5, 60, point=far)]]
    free = synthesize(ctx, starts, plan, SynthesisConfig(frames=80))
    assert free.off_manifold.any() and not free.confined.any()
    bound = synthesize(ctx, starts, plan, SynthesisConfig(frames=80, confine=0.4))
    assert bound.confined.any()
    assert not bound.off_manifold.any()
    assert float(bound.variance.max()) <= 0.4 * ctx.prior_variance * (1 + 1e-6)
    # the frames before the first confined one are the unbound synthesis's
    first = int(np.flatnonzero(bound.confined[0])[0])
    assert np.allclose(bound.latents[0, :first], free.latents[0, :first])
    assert not np.allclose(bound.latents[0, first], free.latents[0, first])


def test_confine_is_refused_outside_0_1() -> None:
    with pytest.raises(MotionManifoldError, match="--confine"):
        SynthesisConfig(confine=1.5)
    with pytest.raises(MotionManifoldError, match="--confine"):
        SynthesisConfig(confine=-0.1)


def test_the_variance_screen_confines_as_the_exact_variance(ctx: SynthesisContext) -> None:
    """confine with the decoder's screen (GPDecoder.may_exceed, what the driver passes) moves the
    same states to the same bits as with the exact variance alone, on states on, near and far
    from the paths, and takes the exact variance at fewer points."""
    dec = ctx.latent.decoder
    assert dec.screens
    rng = np.random.default_rng(0)
    X = ctx.X.double()
    xs = torch.cat(
        [
            X[rng.integers(0, len(X), 100)] + torch.as_tensor(rng.normal(scale=s, size=(100, X.shape[1])))
            for s in (0.01, 0.2, 1.0)
        ]
    )
    calls: list[int] = []

    def counted(x: torch.Tensor) -> torch.Tensor:
        calls.append(len(x))
        return dec.decode_variance(x)

    limit = 0.45 * ctx.prior_variance
    out, moved = confine(counted, xs, X, limit, ctx.kernel_scale)
    exact_points, calls[:] = sum(calls), []
    out_s, moved_s = confine(counted, xs, X, limit, ctx.kernel_scale, screen=dec.may_exceed)
    assert 0 < moved.numel() < len(xs)
    assert torch.equal(moved, moved_s) and torch.equal(out, out_s)
    assert sum(calls) < exact_points


def test_a_nan_variance_on_the_way_back_is_not_taken_for_within_the_limit() -> None:
    """The bisection keeps a point only where its variance is <= the limit: a NaN variance between
    the state and its anchor (a broken decode there) counts as beyond it, so the state lands on
    the anchor's side of it, where the variance meets the limit, not in the NaN."""
    scale = torch.tensor([1.0, 1.0], dtype=torch.float64)
    bump = bump_variance(scale)

    def variance(x: torch.Tensor) -> torch.Tensor:
        v = bump(x)  # type: ignore[operator]
        r = x[:, 1].abs()
        return torch.where((r > 2.0) & (r < 4.0), torch.nan, v)

    x = torch.tensor([[0.0, 5.0]], dtype=torch.float64)
    out, moved = confine(variance, x, ANCHORS, 0.5, scale)
    assert moved.tolist() == [0]
    assert float(out[0, 1]) == pytest.approx(np.sqrt(2 * np.log(2)), abs=2e-3)


@pytest.mark.parametrize("cap", [confidence.POINTS_PER_CALL, 10**9], ids=["capped", "uncapped"])
@pytest.mark.parametrize("levels", [2, 3, 4, 5, 12])
def test_several_halvings_per_variance_call_confine_as_one_per_call(
    ctx: SynthesisContext, levels: int, cap: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    """confine(levels=k) decides the points the bisection visits, up to k halvings per variance
    call (fewer where a call would take more than POINTS_PER_CALL points): the same states to the
    bit as one halving per call (the bisection as written first), with and without the screen, in
    ceil(12 / k') calls after the states' own instead of 12."""
    monkeypatch.setattr(confidence, "POINTS_PER_CALL", cap)
    dec = ctx.latent.decoder
    rng = np.random.default_rng(1)
    X = ctx.X.double()
    xs = torch.cat(
        [
            X[rng.integers(0, len(X), 60)] + torch.as_tensor(rng.normal(scale=s, size=(60, X.shape[1])))
            for s in (0.2, 1.0, 3.0)
        ]
    )
    limit = 0.45 * ctx.prior_variance
    calls: list[int] = []

    def counted(x: torch.Tensor) -> torch.Tensor:
        calls.append(len(x))
        return dec.decode_variance(x)

    for screen in (None, dec.may_exceed):
        ref, moved = confine(dec.decode_variance, xs, X, limit, ctx.kernel_scale, screen=screen, levels=1)
        calls.clear()
        out, moved_k = confine(counted, xs, X, limit, ctx.kernel_scale, screen=screen, levels=levels)
        assert 10 < moved.numel() < len(xs)
        assert torch.equal(moved, moved_k) and torch.equal(out, ref)
        fits = [j for j in range(1, levels + 1) if (2**j - 1) * moved.numel() <= cap]
        per_round = max(fits or [1])
        assert len(calls) <= 1 + -(-12 // per_round)
        assert max(calls[1:], default=0) <= max(cap, 2 * moved.numel())  # no call beyond the cap
    # and on the toy bump, where the answer is known: the radius where the variance meets 0.5
    scale = torch.tensor([1.0, 1.0], dtype=torch.float64)
    x = torch.tensor([[0.0, 3.0], [5.5, 0.0]], dtype=torch.float64)
    out, _ = confine(bump_variance(scale), x, ANCHORS, 0.5, scale, levels=levels)  # type: ignore[arg-type]
    r = np.sqrt(2 * np.log(2))
    np.testing.assert_allclose(out.numpy(), [[0.0, r], [4.0 + r, 0.0]], rtol=0, atol=2e-3)
    with pytest.raises(ValueError, match="levels"):
        confine(bump_variance(scale), x, ANCHORS, 0.5, scale, levels=0)  # type: ignore[arg-type]
