"""Numerics that must not hang on rounding: the decoders against an independent high-precision
reference, on ill-conditioned kernels where an explicit inverse or a rounding-level Cholesky pivot
gave noise (issue 11). ``.ci/run`` repeats this file under several MKL kernel paths."""

from __future__ import annotations

import logging
import math
from copy import deepcopy

import mpmath as mp
import numpy as np
import pytest
import torch

from motionmanifold.manifold.decoder import GPDecoder
from motionmanifold.manifold.gplvm import (
    drop_duplicate_inducing,
    exact_objective_and_grad,
    pca,
    sparse_objective,
    temporal_prior,
    temporal_prior_value,
)
from motionmanifold.manifold.kernels import RBFParams, augmented_points, rbf, rbf_fused
from motionmanifold.manifold.linalg import robust_cholesky
from motionmanifold.manifold.settings import DEFAULT_JITTER

D64 = torch.float64


def toy(n: int, D: int = 5, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    basis = rng.normal(size=(2, D))
    return np.stack([np.cos(t), np.sin(t)], axis=1) @ basis + 0.05 * rng.normal(size=(n, D))


def failing_case(n: int = 200, m: int = 20) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, RBFParams]:
    """The kernel that ``test_sparse_fit_runs_and_learns``'s fit reached on an AVX-512 Xeon: large
    signal variance, long lengthscales, so that K_mm (cond ~1e18) is singular in float64 and
    factorised without jitter only by the luck of rounding."""
    Y = torch.as_tensor(toy(n))
    X = torch.as_tensor(pca(Y.numpy(), 2)[0])
    Z = X[np.sort(np.random.default_rng(0).choice(n, size=m, replace=False))].clone()
    p = RBFParams(
        torch.tensor(math.log(596.49), dtype=D64),
        torch.tensor([math.log(6.4516), math.log(80.515)], dtype=D64),
        torch.tensor(math.log(1.8383e-3), dtype=D64),
    )
    return X, Y - Y.mean(0), Z, p


def _mp_kernel(a: np.ndarray, b: np.ndarray, p: RBFParams) -> mp.matrix:
    s2 = mp.exp(mp.mpf(float(p.log_variance)))
    ls = [mp.exp(mp.mpf(float(v))) for v in p.log_lengthscales]
    return mp.matrix(
        [
            [
                s2
                * mp.exp(
                    -sum(((mp.mpf(x) - mp.mpf(z)) / ell) ** 2 for x, z, ell in zip(ai, bj, ls, strict=True))
                    / 2
                )
                for bj in b
            ]
            for ai in a
        ]
    )


def _mp_solve(A: mp.matrix, B: mp.matrix) -> mp.matrix:
    cols = [mp.lu_solve(A, B.column(j)) for j in range(B.cols)]
    return mp.matrix([[c[i] for c in cols] for i in range(A.rows)])


def reference(
    X: torch.Tensor, Y: torch.Tensor, Z: torch.Tensor | None, p: RBFParams, xs: torch.Tensor, jitter: float
) -> tuple[np.ndarray, np.ndarray]:
    """Mean and variance at ``xs`` in 40-digit arithmetic, by the textbook normal equations (no
    Cholesky, no triangular solve): exact, mean = k*^T (K + s I)^-1 Y and var = s^2 - k*^T (K + s I)^-1 k*;
    DTC, Sigma^-1 = K_mm + jitter I + K_mn K_nm / sigma^2, mean = k*^T Sigma K_mn Y / sigma^2 and
    var = s^2 - k*^T (K_mm + jitter I)^-1 k* + k*^T Sigma k*."""
    with mp.workdps(40):
        noise = mp.exp(mp.mpf(float(p.log_noise)))
        s2 = mp.exp(mp.mpf(float(p.log_variance)))
        Yn, Xn, xn = mp.matrix(Y.tolist()), X.numpy(), xs.numpy()
        if Z is None:
            K = _mp_kernel(Xn, Xn, p) + (noise + mp.mpf(jitter)) * mp.eye(len(Xn))
            Ks = _mp_kernel(xn, Xn, p)
            mean = Ks * _mp_solve(K, Yn)
            a = _mp_solve(K, Ks.T)
            var = [s2 - sum(Ks[i, j] * a[j, i] for j in range(Ks.cols)) for i in range(Ks.rows)]
        else:
            Zn = Z.numpy()
            Kmm = _mp_kernel(Zn, Zn, p) + mp.mpf(jitter) * mp.eye(len(Zn))
            Kmn = _mp_kernel(Zn, Xn, p)
            Sinv = Kmm + Kmn * Kmn.T / noise
            Ks = _mp_kernel(xn, Zn, p)
            mean = Ks * _mp_solve(Sinv, Kmn * Yn / noise)
            a, b = _mp_solve(Kmm, Ks.T), _mp_solve(Sinv, Ks.T)
            var = [s2 - sum(Ks[i, j] * (a[j, i] - b[j, i]) for j in range(Ks.cols)) for i in range(Ks.rows)]
        return np.array(mean.tolist(), dtype=float), np.array([float(v) for v in var])


def test_sparse_decoder_matches_a_high_precision_reference_on_the_failing_case() -> None:
    X, Y, Z, p = failing_case()
    dec = GPDecoder.from_training(X, Y, p, Z)
    # K_mm is singular in float64: the decoder must factorise it with jitter, every time
    assert dec.jitter > 0.0
    xs = X[::25]
    ref_mean, ref_var = reference(X, Y, Z, p, xs, dec.jitter)
    mean, var = dec.decode_mean(xs).numpy(), dec.decode_variance(xs).numpy()
    # measured: 3e-12 and 3e-13 (the explicit-inverse decoder: 0.04 and 4e-5 at this jitter, 3e5
    # and 447 where K_mm factorised without jitter)
    assert np.abs(mean - ref_mean).max() < 1e-8 * np.abs(ref_mean).max()
    assert np.abs(var - ref_var).max() < 1e-6 * ref_var.max()
    # and it reconstructs the data (the failing test's check, by far)
    assert float((dec.decode_mean(X) - Y).pow(2).mean().sqrt()) < 0.2


def test_near_duplicate_inducing_points_warn_once_and_decode_accurately(
    caplog: pytest.LogCaptureFixture,
) -> None:
    X, Y, Z, p = failing_case(n=120, m=12)
    p = RBFParams(p.log_variance.new_tensor(0.0), p.log_lengthscales.new_zeros(2), p.log_noise)
    Zd = torch.cat([Z, Z[:3] + 1e-7])  # three points doubled, 1e-7 lengthscales apart
    with caplog.at_level(logging.WARNING):
        dec = GPDecoder.from_training(X, Y, p, Zd)
    cond = [r.getMessage() for r in caplog.records if "condition number" in r.getMessage()]
    assert len(cond) == 1 and "e+" in cond[0]  # once, with the number
    xs = torch.cat([X[::30], torch.tensor([[0.3, -0.2], [5.0, 5.0]], dtype=D64)])
    ref_mean, ref_var = reference(X, Y, Zd, p, xs, dec.jitter)
    assert np.abs(dec.decode_mean(xs).numpy() - ref_mean).max() < 1e-8 * np.abs(ref_mean).max()
    assert np.abs(dec.decode_variance(xs).numpy() - ref_var).max() < 1e-8
    # a fit drops such duplicates before it builds its decoder; distinct points all stay
    kept = drop_duplicate_inducing(Zd.numpy(), np.ones(2))
    np.testing.assert_array_equal(kept, Z.numpy())
    assert len(drop_duplicate_inducing(Z.numpy(), np.ones(2))) == len(Z)


def test_exact_decoder_matches_a_high_precision_reference() -> None:
    Y = torch.as_tensor(toy(40, 3))
    X = torch.as_tensor(pca(Y.numpy(), 2)[0])
    # small noise, large signal: s^2 - k^T K^-1 k cancels ~6 digits on the training latents
    p = RBFParams(
        torch.tensor(math.log(30.0), dtype=D64), torch.zeros(2, dtype=D64), torch.tensor(-8.0, dtype=D64)
    )
    dec = GPDecoder.from_training(X, Y, p)
    xs = torch.cat([X[::8], torch.tensor([[0.1, 0.2], [3.0, -3.0]], dtype=D64)])
    ref_mean, ref_var = reference(X, Y, None, p, xs, dec.jitter)
    assert np.abs(dec.decode_mean(xs).numpy() - ref_mean).max() < 1e-8
    # absolute error at the rounding level of s^2 (30 * 1e-16 * N); the inverse form lost 3 digits more
    assert np.abs(dec.decode_variance(xs).numpy() - ref_var).max() < 1e-11
    assert float(dec.decode_variance(xs).min()) >= 0.0


def test_sparse_with_every_training_latent_inducing_equals_exact_on_an_ill_conditioned_kernel() -> None:
    Y = torch.as_tensor(toy(30, 3))
    X = torch.as_tensor(pca(Y.numpy(), 2)[0])
    p = RBFParams(
        torch.tensor(0.0, dtype=D64), torch.tensor([0.3, 0.5], dtype=D64), torch.tensor(-2.0, dtype=D64)
    )
    sparse = GPDecoder.from_training(X, Y, p, Z=X.clone())
    exact = GPDecoder.from_training(X, Y, p)
    xs = torch.cat([X[::5], torch.randn(4, 2, dtype=D64)])
    # the jitter K_mm needs (if any) is 1e-8 of the signal: well inside the tolerance
    torch.testing.assert_close(sparse.decode_mean(xs), exact.decode_mean(xs), rtol=1e-6, atol=1e-7)
    torch.testing.assert_close(sparse.decode_variance(xs), exact.decode_variance(xs), rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("sparse", [False, True])
def test_float32_copy_decodes_the_variance_in_float64(sparse: bool) -> None:
    X, Y, Z, p = failing_case(n=100, m=15)
    p = RBFParams(p.log_variance.new_tensor(2.0), p.log_lengthscales.new_zeros(2), p.log_noise)
    dec = GPDecoder.from_training(X, Y, p, Z if sparse else None)
    copy = deepcopy(dec).float()
    xs = X[::7]
    assert copy.decode_mean(xs).dtype == torch.float32  # the mean is what the copy is for
    v64, v32 = dec.decode_variance(xs), copy.decode_variance(xs)
    # only the final cast to float32 differs (the float32 formula was 4% off on such points)
    torch.testing.assert_close(v32.double(), v64, rtol=1e-6, atol=0.0)
    # gradients still flow through it (projection and losses need them)
    x = xs.float().clone().requires_grad_(True)
    copy.decode_variance(x).sum().backward()
    assert x.grad is not None and bool(torch.isfinite(x.grad).all())


def dependent_poses(n: int, rank: int = 3, D: int = 12, seed: int = 0, weak: float = 0.0) -> np.ndarray:
    """Poses whose D columns span only ``rank`` directions, as pose features do (subject 07's 146
    fitted columns have rank 120), and with ``weak`` one more direction of that size (a true
    one, small: subject 07's smallest singular value of W is 2e-6 of its largest)."""
    rng = np.random.default_rng(seed)
    Y = toy(n, rank, seed) @ rng.normal(size=(rank, D))
    return Y + weak * np.sin(np.linspace(0, 9, n))[:, None] * rng.normal(size=(1, D))


@pytest.mark.parametrize("weak", [0.0, 1e-6])
@pytest.mark.parametrize("sparse", [False, True])
def test_rank_factors_decode_as_w_against_a_high_precision_reference(sparse: bool, weak: float) -> None:
    Y = torch.as_tensor(dependent_poses(40, weak=weak))
    rank = 3 if weak == 0.0 else 4  # a weak direction is W's too: it stays
    X = torch.as_tensor(pca(Y.numpy(), 2)[0])
    p = RBFParams(
        torch.tensor(math.log(3.0), dtype=D64), torch.zeros(2, dtype=D64), torch.tensor(-6.0, dtype=D64)
    )
    Z = X[::4].clone() if sparse else None
    dec = GPDecoder.from_training(X, Y, p, Z)
    factors = dec.rank_factors()
    assert factors is not None and factors[0].shape[1] == rank and factors[1].shape == (rank, 12)
    W = dec.W
    assert float((factors[0] @ factors[1] - W).abs().max()) < 1e-12 * float(W.abs().max())
    xs = torch.cat([X[::8], torch.tensor([[0.1, 0.2], [3.0, -3.0]], dtype=D64)])
    ref_mean, _ = reference(X, Y, Z, p, xs, dec.jitter)
    unfactored = deepcopy(dec)
    # as a decoder whose W has no factors
    unfactored._factored, unfactored._factors, unfactored._low, unfactored._W_full = True, None, None, None
    with torch.no_grad():
        mean = dec.decode_mean_factored(xs)  # through the factors
        plain = dec.decode_mean(xs)  # W itself
        assert torch.equal(plain, unfactored.decode_mean(xs))  # the same bits as without factors
        assert torch.equal(unfactored.decode_mean_factored(xs), plain)
    assert np.abs(mean.numpy() - ref_mean).max() < 1e-8 * np.abs(ref_mean).max()
    assert not torch.equal(mean, plain)  # the factored product is another sum than W's
    # the differentiable path (W itself) gives the same pose
    x = xs.clone().requires_grad_(True)
    torch.testing.assert_close(dec.decode_mean_factored(x).detach(), mean, rtol=1e-10, atol=1e-12)
    # a float32 copy keeps the factors (told from the float64 digits, then cast), also of a
    # decoder that has not looked for them yet: within float32 rounding of the float64 pose
    copy = GPDecoder.from_training(X, Y, p, Z).float()
    low = copy.rank_factors()
    assert low is not None and low[0].dtype == torch.float32 and low[0].shape[1] == rank
    with torch.no_grad():
        err = (copy.decode_mean_factored(xs.float()).double() - mean).abs().max()
    assert float(err) < 1e-4 * float(mean.abs().max())


def test_loading_a_state_drops_the_factors_of_the_old_one() -> None:
    """A move factors W (and carries the factors over); a state loaded after it is another W,
    whose factors (and every other cached matrix) must be made anew."""
    X = torch.as_tensor(pca(dependent_poses(40), 2)[0])
    p = RBFParams(
        torch.tensor(math.log(3.0), dtype=D64), torch.zeros(2, dtype=D64), torch.tensor(-6.0, dtype=D64)
    )
    one = GPDecoder.from_training(X, torch.as_tensor(dependent_poses(40, seed=1)), p).to(torch.float64)
    other = GPDecoder.from_training(X, torch.as_tensor(dependent_poses(40, seed=2)), p)
    xs = X[::7]
    with torch.no_grad():
        one.decode_mean_factored(xs)  # every cache filled from the first W
        one.load_state_dict(other.state_dict())
        torch.testing.assert_close(one.decode_mean_factored(xs), other.decode_mean(xs), rtol=1e-9, atol=1e-12)
        torch.testing.assert_close(one.decode_mean(xs), other.decode_mean(xs), rtol=0, atol=0)


def test_a_decoder_with_non_finite_weights_is_not_factored() -> None:
    X = torch.as_tensor(pca(dependent_poses(40), 2)[0])
    p = RBFParams(
        torch.tensor(math.log(3.0), dtype=D64), torch.zeros(2, dtype=D64), torch.tensor(-6.0, dtype=D64)
    )
    dec = GPDecoder.from_training(X, torch.as_tensor(dependent_poses(40)), p)
    dec.W[3, 2] = float("nan")
    assert dec.rank_factors() is None
    with torch.no_grad():  # NaN poses, not an error from the SVD (also on a cast)
        assert bool(torch.isnan(dec.float().decode_mean_factored(X[:4].float())).any())


def test_poses_of_full_rank_are_not_factored() -> None:
    Y = torch.as_tensor(toy(40, 5))
    X = torch.as_tensor(pca(Y.numpy(), 2)[0])
    p = RBFParams(torch.tensor(0.0, dtype=D64), torch.zeros(2, dtype=D64), torch.tensor(-4.0, dtype=D64))
    dec = GPDecoder.from_training(X, Y, p)
    assert dec.rank_factors() is None
    with torch.no_grad():
        mean = dec.decode_mean_factored(X[:5])
    torch.testing.assert_close(mean, rbf(X[:5], dec.Z, p) @ dec.W, rtol=1e-12, atol=1e-12)


def test_rbf_gives_the_same_bits_with_and_without_autograd() -> None:
    # the bound (autograd) and the decoder (none) must see the same K_mm, or their jitters differ
    torch.manual_seed(1)
    a, b = torch.randn(23, 3, dtype=D64), torch.randn(17, 3, dtype=D64)
    p = RBFParams(
        torch.tensor(1.7, dtype=D64), torch.tensor([0.2, -0.4, 1.1], dtype=D64), torch.tensor(-3.0, dtype=D64)
    )
    with torch.no_grad():
        plain = rbf(a, b, p)
    tracked = rbf(a.clone().requires_grad_(True), b, p)
    assert tracked.requires_grad and torch.equal(tracked.detach(), plain)


def test_cholesky_refuses_rounding_level_pivots() -> None:
    _, _, Z, p = failing_case()
    K = rbf(Z, Z, p)
    f = robust_cholesky(K)
    scale = float(K.diagonal().mean())
    # plain Cholesky may or may not succeed here (it depends on the BLAS kernel); the factor we
    # accept has no pivot below the floor, and so needed jitter
    assert f.jitter > 0.0
    assert float(f.L.diagonal().min()) ** 2 >= DEFAULT_JITTER.min_pivot * scale
    torch.testing.assert_close(f.L @ f.L.T, K + f.jitter * torch.eye(len(Z), dtype=D64))
    # a start jitter (a decoder passes its fit's) is used as it is when it works
    g = robust_cholesky(K, start=3 * f.jitter)
    assert g.jitter == 3 * f.jitter
    # a well-conditioned matrix needs none
    assert robust_cholesky(torch.eye(4, dtype=D64) * 2.0).jitter == 0.0


def test_sparse_bound_matches_the_textbook_form_and_the_exact_objective() -> None:
    Y = torch.as_tensor(toy(60, 4))
    X = torch.as_tensor(pca(Y.numpy(), 2)[0])
    p = RBFParams(
        torch.tensor(0.2, dtype=D64), torch.tensor([0.1, 0.3], dtype=D64), torch.tensor(-2.5, dtype=D64)
    )
    Z = X[::4].clone()
    bound, jit = sparse_objective(X, Z, p, Y)
    # the textbook form of the same bound
    n, D = Y.shape
    Lm = torch.linalg.cholesky(rbf(Z, Z, p) + jit * torch.eye(len(Z), dtype=D64))
    A = torch.linalg.solve_triangular(Lm, rbf(Z, X, p), upper=False) / p.noise.sqrt()
    LB = torch.linalg.cholesky(torch.eye(len(Z), dtype=D64) + A @ A.T)
    c = torch.linalg.solve_triangular(LB, A @ Y, upper=False) / p.noise.sqrt()
    textbook = (
        0.5 * n * D * math.log(2 * math.pi)
        + 0.5 * D * (n * torch.log(p.noise) + 2 * torch.log(LB.diagonal()).sum())
        + 0.5 * ((Y * Y).sum() / p.noise - (c * c).sum())
        + 0.5 * D * (n * p.variance / p.noise - (A * A).sum())
        + 0.5 * (X * X).sum()
        + 0.5 * X.numel() * math.log(2 * math.pi)
    )
    assert float(bound) == pytest.approx(float(textbook), rel=1e-10)
    exact, *_ = exact_objective_and_grad(X, p, Y)
    assert float(bound) > exact


def test_temporal_prior_survives_collapsed_latents() -> None:
    links = torch.ones(5, dtype=D64)
    X = torch.randn(6, 2, dtype=D64)
    for scale in (1.0, 1e-155, 0.0):  # at 1e-155, V ~ 1e-310 and V^2 underflows to 0
        value, grad = temporal_prior(X * scale, links, 2.0)
        assert math.isfinite(value) and bool(torch.isfinite(grad).all())
        Xg = (X * scale).clone().requires_grad_(True)
        (auto,) = torch.autograd.grad(temporal_prior_value(Xg, links, 2.0), Xg)
        assert bool(torch.isfinite(auto).all())
        assert value == pytest.approx(float(temporal_prior_value(X * scale, links, 2.0)))
        if scale == 1.0:
            torch.testing.assert_close(grad, auto)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_kernel_values_below_the_normal_floats_are_exactly_zero(dtype: torch.dtype) -> None:
    """No denormal kernel value (they slow every operation reading them ~10x): what would fall
    below the dtype's smallest normal float is 0, in rbf with and without autograd and in the
    decoder's fused kernel, and both kernels agree elsewhere."""
    tiny = torch.finfo(dtype).tiny
    p = RBFParams(
        torch.tensor(0.0, dtype=dtype),
        torch.tensor([0.1, 0.2], dtype=dtype).log(),
        torch.tensor(-4.0, dtype=dtype),
    )
    g = torch.Generator().manual_seed(0)
    a = (torch.randn(50, 2, generator=g) * 5).to(dtype)
    b = (torch.randn(70, 2, generator=g) * 5).to(dtype)
    plain = rbf(a, b, p)
    fused = rbf_fused(a, augmented_points(b, p), p)
    grad = rbf(a.clone().requires_grad_(True), b, p).detach()
    for k in (plain, fused, grad):
        assert bool(((k == 0) | (k >= tiny)).all()), "denormal kernel values"
        assert 0 < int((k == 0).sum()) < k.numel()  # far pairs underflow, near ones do not
    # both expand |a - b|^2 = |a|^2 + |b|^2 - 2 a.b, in different orders: against a float64
    # reference by the difference itself, each is within the expansion's rounding bound, relative
    # eps * (|a / l|^2 + |b / l|^2) (a fixed tolerance held on one MKL kernel path and not on another)
    a64, b64, ls = a.double(), b.double(), p.lengthscales.double()
    ref = torch.exp(-0.5 * (((a64[:, None] - b64[None]) / ls) ** 2).sum(-1))
    scale = ((a64 / ls) ** 2).sum(-1)[:, None] + ((b64 / ls) ** 2).sum(-1)[None]
    bound = ref * (4 * torch.finfo(dtype).eps * scale + 1e-6) + 2 * tiny
    for k in (plain, fused):
        assert bool(((k.double() - ref).abs() <= bound).all())
    torch.testing.assert_close(grad, plain, atol=0.0, rtol=0.0)


def _screened_decoder(n: int = 300, log_noise: float = -6.0) -> tuple[GPDecoder, torch.Tensor]:
    Y = torch.as_tensor(toy(n, 4))
    X = torch.as_tensor(pca(Y.numpy(), 2)[0])
    p = RBFParams(
        torch.tensor(0.0, dtype=D64),
        torch.tensor([-1.0, -1.0], dtype=D64),
        torch.tensor(log_noise, dtype=D64),
    )
    return GPDecoder.from_training(X, Y, p), X


def test_the_variance_bound_is_never_below_the_exact_variance() -> None:
    """GPDecoder.variance_bound (the posterior given a neighbourhood of SCREEN_POINTS training
    latents) is an upper bound on decode_variance everywhere: on, near and far from the latents,
    and tight (to rounding) on them; a sparse decoder has none."""
    dec, X = _screened_decoder()
    rng = np.random.default_rng(0)
    xs = torch.cat(
        [X[::7]]
        + [
            X[rng.integers(0, len(X), 200)] + torch.as_tensor(rng.normal(scale=s, size=(200, 2)))
            for s in (0.05, 0.3, 1.0, 5.0)
        ]
    )
    exact = dec.decode_variance(xs).double()
    bound = dec.variance_bound(xs)
    s2 = float(dec.var_log_variance.exp())
    assert bool((bound >= exact - 1e-12 * s2).all())
    assert float((bound - exact)[: len(X[::7])].abs().max()) < 1e-3 * s2  # on the latents: near
    assert float(bound.max()) <= s2 * (1 + 1e-12) and float(bound.min()) > 0.0
    sparse = GPDecoder.from_training(X, torch.as_tensor(toy(300, 4)), dec.params, Z=X[::10].clone())
    with pytest.raises(ValueError, match="sparse"):
        sparse.variance_bound(xs)
    assert sparse.may_exceed(xs, 0.5 * s2).all()


def test_the_screen_clears_only_points_within_the_limit() -> None:
    """GPDecoder.may_exceed: at each limit, no point it clears has its exact variance above the
    limit, and it clears most points on the latents; off (``screen = False``), or for a decoder
    whose rounding could reach its margin, it clears none."""
    dec, X = _screened_decoder()
    assert dec.screens
    rng = np.random.default_rng(1)
    xs = torch.cat(
        [
            X[rng.integers(0, len(X), 300)] + torch.as_tensor(rng.normal(scale=s, size=(300, 2)))
            for s in (0.01, 0.2, 0.6)
        ]
    )
    exact = dec.decode_variance(xs).double()
    s2 = float(dec.var_log_variance.exp())
    for frac in (0.01, 0.1, 0.45, 0.9):
        maybe = dec.may_exceed(xs, frac * s2)
        assert not bool((exact[~maybe] > frac * s2).any())
        assert bool(maybe[exact > frac * s2].all())
    assert int((~dec.may_exceed(xs[:300], 0.45 * s2)).sum()) > 250
    dec.screen = False
    assert dec.may_exceed(xs, 0.45 * s2).all()
    tight, _ = _screened_decoder(log_noise=-30.0)  # cond up to 1e15: the margin is not safe
    assert not tight.screens and tight.may_exceed(xs, 0.45).all()


def test_the_screens_margin_and_tables_follow_the_decoder() -> None:
    """A point whose bound is within the margin of the limit is not cleared, one below it by more
    is; with jitter in the fit the bound still holds (A's diagonal is L1's); the tables are made
    again after a state is loaded or the decoder is cast."""
    dec, X = _screened_decoder()
    xs = X[:5] + 0.05
    bound = dec.variance_bound(xs)
    margin = 1e-6 * float(dec.var_log_variance.exp())
    for b in range(5):
        assert bool(dec.may_exceed(xs[b : b + 1], float(bound[b]) + margin / 2)[0])
        assert not bool(dec.may_exceed(xs[b : b + 1], float(bound[b]) + 2 * margin)[0])
    Y = torch.as_tensor(toy(300, 4))
    jittered = GPDecoder.from_training(X, Y, dec.params, fit_jitter=1e-2)
    assert jittered.jitter > 0
    rng = np.random.default_rng(4)
    pts = X[rng.integers(0, len(X), 200)] + torch.as_tensor(rng.normal(scale=0.3, size=(200, 2)))
    s2 = float(dec.var_log_variance.exp())
    assert bool((jittered.variance_bound(pts) >= jittered.decode_variance(pts) - 1e-12 * s2).all())
    other, _ = _screened_decoder(log_noise=-4.0)
    dec.load_state_dict(other.state_dict())  # the same shapes, another kernel's noise
    assert bool((dec.variance_bound(pts) >= dec.decode_variance(pts) - 1e-12 * s2).all())
    torch.testing.assert_close(dec.variance_bound(pts), other.variance_bound(pts), rtol=0, atol=1e-12)
    single = deepcopy(dec).float()
    assert single.screens
    torch.testing.assert_close(single.variance_bound(pts), dec.variance_bound(pts), rtol=0, atol=1e-12)
    assert not deepcopy(dec).half().screens  # its variance's rounding exceeds the margin
