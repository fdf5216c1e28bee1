"""The fused step (dynamics/fused.py) is the torch streaming step: its exp, one step from the same
state for every network shape, decoder and batch size (both sides of SMALL_BATCH, where its
products switch from loops to BLAS), the decoder's skipped kernel values within their bound, and
the controller's choice between the two steps (both sides of FUSED_BATCH)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from motionmanifold.control.controller import Controller
from motionmanifold.dynamics import fused
from motionmanifold.dynamics.config import NetworkConfig
from motionmanifold.dynamics.fused import FUSED_BATCH, POSE_CUTOFF, SMALL_BATCH, FusedStep
from motionmanifold.dynamics.latent import LinearDecoder, PoseDecoder, decoder_in
from motionmanifold.dynamics.network import DYN
from motionmanifold.dynamics.streaming import StreamingDYN
from motionmanifold.errors import MotionManifoldError
from motionmanifold.manifold.gplvm import make_decoder
from motionmanifold.manifold.kernels import RBFParams

D_LATENT, D_POSE = 3, 7


def linear() -> LinearDecoder:
    g = torch.Generator().manual_seed(1)
    return LinearDecoder(
        torch.randn(D_LATENT, D_POSE, generator=g).numpy(), torch.randn(D_POSE, generator=g).numpy()
    )


def gp(inducing: int = 0, rank: int = 0) -> PoseDecoder:
    """A GP decoder on 80 points of a curve, short lengthscales (so that most kernel values of a
    point are tiny: what the cutoff skips); sparse with ``inducing`` points; with poses of
    ``rank`` (linearly dependent columns, as pose features are: the decoder then sums W's rank
    factors, GPDecoder.rank_factors)."""
    g = torch.Generator().manual_seed(3)
    t = torch.linspace(0, 6, 80, dtype=torch.float64)
    X = torch.stack([torch.cos(t), torch.sin(t), 0.3 * t], dim=1)
    Y = np.asarray(torch.randn(80, D_POSE, generator=g, dtype=torch.float64))
    if rank:
        Y = Y[:, :rank] @ np.asarray(torch.randn(rank, D_POSE, generator=g, dtype=torch.float64))
    p = RBFParams(torch.tensor(0.0), torch.log(torch.tensor([0.2, 0.3, 0.25])), torch.tensor(-4.0))
    Z = X[:: 80 // inducing].clone() if inducing else None
    return make_decoder(X, Y, p, Z)


def float32_bound(exact: PoseDecoder, x: np.ndarray) -> np.ndarray:
    """First-order bound (B, D) on the pose error of a float32 copy of ``exact`` at x: each log
    kernel a(x) . z_i is a dot product of d + 2 float32 terms (relative error up to (d + 4) eps on
    the sum of their magnitudes S_i, and the exp passes it on: dk_i <= k_i (d + 4) eps S_i), each
    weight is rounded (eps |W_i|), and the sum of the products adds eps |mean| per term. Where
    torch sums W's rank factors instead (GPDecoder.rank_factors), ``right`` passes the bound of
    that sum on (|right|) and adds its own rounding and its product's (2 eps |sum| |right|)."""
    points, weights, _ = (t.numpy() for t in exact.mean_terms())  # type: ignore[attr-defined]
    factors = exact.rank_factors()  # type: ignore[operator]
    ls = exact.params.lengthscales.numpy()  # type: ignore[attr-defined]
    a = x.astype(np.float64) / ls
    aug = np.c_[a, -0.5 * (a * a).sum(1), np.ones(len(a))]
    k = np.exp(aug @ points)
    S = np.abs(aug) @ np.abs(points)
    eps = float(np.finfo(np.float32).eps)
    d = x.shape[1]
    fused = ((k * S * (d + 4) + 2 * k) @ np.abs(weights)) * eps + 1e-7
    if factors is None:
        return np.asarray(fused)
    cols = exact.columns.numpy()  # type: ignore[attr-defined]
    left, right = np.abs(factors[0].numpy()), np.zeros((factors[1].shape[0], weights.shape[1]))
    right[:, cols] = np.abs(factors[1].numpy())
    return np.maximum(fused, ((k * S * (d + 4) + 4 * k) @ left @ right) * eps + 1e-7)


def model(cfg: NetworkConfig) -> DYN:
    torch.manual_seed(0)
    m = DYN(D_LATENT, D_POSE, cfg).eval()
    for p in m.parameters():  # away from the initialisation's symmetric small weights
        p.data.add_(0.3 * torch.randn_like(p))
    return m


def test_exp_is_libms_to_an_ulp() -> None:
    v = np.concatenate([np.linspace(-708.0, 709.0, 200_001), np.random.default_rng(0).normal(0, 3, 10_000)])
    got = v.copy()
    fused._exp_inplace(got)
    np.testing.assert_allclose(got, np.exp(v), rtol=4.5e-16, atol=0)  # 2 units in the last place: both round


CONFIGS = [
    NetworkConfig(hidden=16, embed=12, mlp_hidden=20, n_control=5),
    NetworkConfig(hidden=8, embed=8, mlp_hidden=8, n_control=3, variant="no-attention", predict_delta=False),
    NetworkConfig(hidden=8, embed=8, mlp_hidden=8, n_control=1, attention_scale=False),
]
DECODERS = {
    "linear": linear,
    "linear float32": lambda: decoder_in(linear(), "float32"),
    "gp": gp,
    "gp float32": lambda: decoder_in(gp(), "float32"),
    "gp sparse": lambda: gp(inducing=20),
    "gp rank 3": lambda: gp(rank=3),
    "gp rank 3 float32": lambda: decoder_in(gp(rank=3), "float32"),
    "gp sparse rank 2": lambda: gp(inducing=20, rank=2),
}


@pytest.mark.parametrize("batch", [1, 5, SMALL_BATCH + 3])
@pytest.mark.parametrize("decoder", list(DECODERS))
@pytest.mark.parametrize("cfg", CONFIGS)
def test_one_fused_step_is_the_torch_step(cfg: NetworkConfig, decoder: str, batch: int) -> None:
    dec = DECODERS[decoder]()
    net = StreamingDYN(model(cfg), dec)
    step = FusedStep(net)
    g = torch.Generator().manual_seed(batch)
    n = cfg.n_control
    states = torch.randn(n, batch, D_LATENT, generator=g)
    window = net.embed_window(states)  # (n, B, 2, 4H')
    x = torch.randn(batch, D_LATENT, generator=g)
    e = net.embed(x, net.decode(x))[0]
    h = torch.randn(2, batch, cfg.hidden, generator=g)
    goal, gain = torch.randn(batch, D_LATENT, generator=g), torch.rand(batch, 1, generator=g)
    exact = {"gp float32": gp, "gp rank 3 float32": lambda: gp(rank=3)}.get(decoder, lambda: None)()
    with torch.no_grad():
        for pull in (False, True):
            want_x, want_h = net.advance(x, e, h, net.keys(window))
            if pull:
                want_x = torch.lerp(want_x, goal, gain)
            got = step.step(
                x.numpy(),
                e.numpy(),
                h.numpy(),
                window.numpy(),
                *((goal.numpy(), gain.numpy()) if pull else ()),
            )
            got_x, got_h, got_pose, got_e, got_gi = got
            for a, b in zip(got, (want_x, want_h, want_x @ torch.zeros(D_LATENT, D_POSE)), strict=False):
                assert a.dtype == np.float32 and a.shape == tuple(b.shape)
            np.testing.assert_allclose(got_x, want_x.numpy(), atol=1e-5, rtol=1e-5)
            np.testing.assert_allclose(got_h, want_h.numpy(), atol=1e-5, rtol=1e-5)
            # each piece from the step's own input: the pose of its state, Theta of that pose
            xt = torch.from_numpy(got_x)
            # torch's pose of one state (W) and of the batched step (W's rank factors, where the
            # decoder has them): the fused step (W) agrees with both
            for want_pose in (net.decode(xt).numpy(), net.decode_batch(xt).numpy()):
                if exact is None:
                    np.testing.assert_allclose(got_pose, want_pose, atol=1e-5, rtol=1e-5)
                else:
                    # a float32 GP copy: torch and the fused step compute its kernel in float32 in
                    # another order, so they differ by the copy's own error. Both must be within the
                    # first-order bound of that error against the float64 decoder (which does not
                    # hang on either's rounding: under MKL_CBWR=AVX2 torch's error here is half of
                    # this one's)
                    ref = exact.decode_mean(xt).numpy()
                    bound = float32_bound(exact, got_x)
                    assert (np.abs(got_pose - ref) <= bound).all()
                    assert (np.abs(want_pose - ref) <= bound).all()  # the bound is not too tight
            want_e, want_gi = net.embed(xt, torch.from_numpy(got_pose))
            np.testing.assert_allclose(got_e, want_e.numpy(), atol=1e-5, rtol=1e-5)
            np.testing.assert_allclose(got_gi, want_gi.numpy(), atol=1e-5, rtol=1e-5)


def test_the_decoders_skipped_kernel_values_stay_within_their_bound() -> None:
    """For few characters the pose mean sums only the kernel values above a cutoff; it differs
    from the full sum by at most POSE_CUTOFF, and the cutoff does skip points."""
    dec = gp()
    step = FusedStep(StreamingDYN(model(CONFIGS[0]), dec))
    points, weights, bias = (t.numpy() for t in dec.mean_terms())  # type: ignore[attr-defined]
    ls = dec.params.lengthscales.numpy()  # type: ignore[attr-defined]
    x = np.random.default_rng(1).normal(0, 1, (3, D_LATENT)).astype(np.float32)
    pose = np.empty((3, D_POSE))  # float64: the bound is far below float32's resolution
    under = math.log(np.finfo(np.float64).tiny)
    fused._decode_kernel(x, ls, points, weights, bias, under, step.cutoff, SMALL_BATCH, pose)
    want = dec.decode_mean(torch.from_numpy(x)).numpy()
    assert np.abs(pose - want).max() <= POSE_CUTOFF
    k = np.exp(np.c_[x / ls, -0.5 * ((x / ls) ** 2).sum(1), np.ones(3)] @ points)
    assert 0 < (k > step.cutoff).mean() < 0.7


def _pair(batch: int, **kwargs: object) -> tuple[Controller, Controller]:
    cfg = NetworkConfig(hidden=16, embed=16, mlp_hidden=16, n_control=4)
    m, dec = model(cfg), gp()
    hist = torch.randn(batch, cfg.n_control, D_LATENT, generator=torch.Generator().manual_seed(5))
    return Controller(m, dec, hist, backend="torch"), Controller(m, dec, hist, **kwargs)  # type: ignore[arg-type]


@pytest.mark.parametrize("batch", [1, 3, FUSED_BATCH + 1])
def test_the_fused_controller_steps_as_the_torch_controller(batch: int) -> None:
    """30 steps of default control, a masked target, a pull and Phi's resets: the same frames."""
    ref, fast = _pair(batch, backend="fused", reset_every=7)
    ref.reset_every = 7
    assert fast.backend == "fused" and ref.backend == "torch"
    g = torch.Generator().manual_seed(6)
    target_states = torch.randn(batch, 4, D_LATENT, generator=g)
    targets = ref.embed(target_states), fast.embed(target_states)
    mask = torch.arange(batch) % 2 == 0
    goal, gain = torch.randn(batch, D_LATENT, generator=g), torch.full((batch,), 0.3)
    for k in range(30):
        kw: list[dict[str, object]] = [{}, {}]
        if 10 <= k < 20:
            kw = [{"target": t, "mask": mask} for t in targets]
        elif k >= 20:
            kw = [{"pull": (goal, gain)}] * 2
        a, b = ref.step(**kw[0]), fast.step(**kw[1])  # type: ignore[arg-type]
        torch.testing.assert_close(b.latent, a.latent, atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(b.pose, a.pose, atol=1e-5, rtol=1e-5)


def test_auto_takes_the_fused_step_up_to_its_batch_size_and_follows_take_and_extend() -> None:
    ref, auto = _pair(FUSED_BATCH + 1)
    assert auto.backend == "torch"
    few, few_ref = auto.take([0, 2, 4]), ref.take([0, 2, 4])
    assert few.backend == "fused"
    for _ in range(5):
        torch.testing.assert_close(few.step().latent, few_ref.step().latent, atol=1e-5, rtol=1e-5)
    few.extend(auto.take(range(FUSED_BATCH)))
    few_ref.extend(ref.take(range(FUSED_BATCH)))
    assert few.backend == "torch"
    torch.testing.assert_close(few.step().latent, few_ref.step().latent, atol=1e-5, rtol=1e-5)


def test_without_numba_auto_steps_with_torch_and_fused_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(fused, "HAVE_NUMBA", False)
    ref, auto = _pair(2)
    assert auto.backend == "torch"
    torch.testing.assert_close(auto.step().latent, ref.step().latent)
    with pytest.raises(MotionManifoldError, match="needs numba"):
        _pair(2, backend="fused")


def test_a_decoder_it_does_not_know_and_bad_options_are_refused() -> None:
    class Odd:
        def decode_mean(self, x: torch.Tensor) -> torch.Tensor:
            return x.double().repeat_interleave(3, dim=-1)[..., :D_POSE]

        def decode_variance(self, x: torch.Tensor, include_noise: bool = False) -> torch.Tensor:
            return torch.zeros(x.shape[:-1])

    m = model(CONFIGS[0])
    hist = torch.zeros(1, 5, D_LATENT)
    assert Controller(m, Odd(), hist).backend == "torch"
    with pytest.raises(MotionManifoldError, match="does not know the decoder Odd"):
        Controller(m, Odd(), hist, backend="fused")
    with pytest.raises(MotionManifoldError, match="backend must be one of"):
        Controller(m, linear(), hist, backend="numpy")
    with pytest.raises(MotionManifoldError, match="compile"):
        Controller(m, linear(), hist, backend="fused", compile=True)


@pytest.mark.parametrize("batch", [1, FUSED_BATCH + 1])
def test_control_states_are_projected_as_the_torch_step_projects_them(batch: int) -> None:
    """Controller.project (what the speed blend embeds its states with every step) is the network's
    embed_window, fused for few characters."""
    ref, auto = _pair(batch)
    states = torch.randn(batch, 4, D_LATENT, generator=torch.Generator().manual_seed(8))
    want = ref.net.embed_window(states)
    got = auto.project(states)
    assert got.shape == want.shape == (batch, 4, 2, 4 * auto.net.psi_width)
    torch.testing.assert_close(got, want, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(auto.embed(states).projected, want, atol=1e-5, rtol=1e-5)
