from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from motionmanifold.errors import MotionManifoldError
from motionmanifold.manifold.decoder import GPDecoder
from motionmanifold.manifold.gplvm import (
    GPLVMConfig,
    exact_objective_and_grad,
    fit_gplvm,
    pca,
    sparse_objective,
)
from motionmanifold.manifold.kernels import RBFParams, rbf
from motionmanifold.manifold.linalg import CholeskyError, robust_cholesky

D64 = torch.float64


def toy(n: int = 60, D: int = 5, seed: int = 0) -> np.ndarray:
    """A noisy loop in D dims: the latent structure of walking, small."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    basis = rng.normal(size=(2, D))
    return np.stack([np.cos(t), np.sin(t)], axis=1) @ basis + 0.05 * rng.normal(size=(n, D))


def params(d: int, var: float = 1.3, ell: float = 0.8, noise: float = 0.05) -> RBFParams:
    return RBFParams(
        torch.tensor(math.log(var), dtype=D64),
        torch.full((d,), math.log(ell), dtype=D64) + torch.arange(d, dtype=D64) * 0.1,
        torch.tensor(math.log(noise), dtype=D64),
    )


def reference_objective(X: torch.Tensor, p: RBFParams, Y: torch.Tensor) -> torch.Tensor:
    """The textbook formula, by autograd-friendly torch ops."""
    n, D = Y.shape
    K = rbf(X, X, p) + p.noise * torch.eye(n, dtype=D64)
    L = torch.linalg.cholesky(K)
    alpha = torch.cholesky_solve(Y, L)
    nll = D * torch.log(L.diagonal()).sum() + 0.5 * (Y * alpha).sum() + 0.5 * n * D * math.log(2 * math.pi)
    return nll + 0.5 * (X * X).sum() + 0.5 * X.numel() * math.log(2 * math.pi)


def test_analytic_gradient_matches_finite_differences() -> None:
    Y = torch.as_tensor(toy(25, 4), dtype=D64)
    X = torch.as_tensor(pca(Y.numpy(), 2)[0], dtype=D64) * 0.7
    p = params(2)
    value, dX, dth, _ = exact_objective_and_grad(X, p, Y)
    assert value == pytest.approx(float(reference_objective(X, p, Y)), rel=1e-12)
    theta = torch.cat([p.log_variance[None], p.log_lengthscales, p.log_noise[None]])
    h = 1e-6
    for i, j in [(0, 0), (3, 1), (24, 0)]:
        Xp, Xm = X.clone(), X.clone()
        Xp[i, j] += h
        Xm[i, j] -= h
        fd = (float(reference_objective(Xp, p, Y)) - float(reference_objective(Xm, p, Y))) / (2 * h)
        assert float(dX[i, j]) == pytest.approx(fd, rel=1e-5, abs=1e-6)
    for k in range(theta.numel()):
        tp, tm = theta.clone(), theta.clone()
        tp[k] += h
        tm[k] -= h

        def f(t: torch.Tensor) -> float:
            return float(reference_objective(X, RBFParams(t[0], t[1:3], t[3]), Y))

        assert float(dth[k]) == pytest.approx((f(tp) - f(tm)) / (2 * h), rel=1e-5, abs=1e-6)


def test_sparse_bound_is_exact_when_inducing_points_are_the_data() -> None:
    Y = torch.as_tensor(toy(30, 4), dtype=D64)
    X = torch.as_tensor(pca(Y.numpy(), 2)[0], dtype=D64)
    p = params(2, noise=0.1)
    exact, *_ = exact_objective_and_grad(X, p, Y)
    bound, _ = sparse_objective(X, X.clone(), p, Y)
    assert float(bound) == pytest.approx(exact, rel=1e-8)
    # with fewer inducing points the bound is an upper bound of the negative log likelihood
    fewer, _ = sparse_objective(X, X[::3].clone(), p, Y)
    assert float(fewer) > exact


def test_fit_improves_on_pca_and_reconstructs() -> None:
    Y = toy(80, 6)
    fit = fit_gplvm(Y, GPLVMConfig(latent_dim=2, max_iters=60))
    assert fit.objective < fit.history[0].objective
    objs = [h.objective for h in fit.history]
    assert all(b <= a + 1e-6 for a, b in itertools.pairwise(objs))  # L-BFGS never goes up
    Yhat = fit.decoder.decode_mean(torch.as_tensor(fit.X)).numpy()
    scores, loadings, mean = pca(Y, 2)
    err_gp = np.sqrt(((Yhat - Y) ** 2).mean())
    err_pca = np.sqrt(((scores @ loadings + mean - Y) ** 2).mean())
    assert err_gp < err_pca
    assert 1e-4 <= float(fit.params.noise) < 0.1  # noise floor respected; it learns the 0.05^2 noise scale


def test_warm_start_uses_segments() -> None:
    Y = np.concatenate([toy(64, 5, seed=1), toy(48, 5, seed=2)])
    fit = fit_gplvm(
        Y,
        GPLVMConfig(latent_dim=2, max_iters=10, warm_start_stride=4, warm_start_iters=20),
        segments=[0, 64, 112],
    )
    stages = [h.stage for h in fit.history]
    assert stages[0] == "coarse" and stages[-1] == "full" and "coarse" in stages and fit.X.shape == (112, 2)
    with pytest.raises(MotionManifoldError, match="segments"):
        fit_gplvm(Y, GPLVMConfig(latent_dim=2, max_iters=1), segments=[0, 50])


def test_decoder_mean_and_variance_match_the_formulas() -> None:
    Y = torch.as_tensor(toy(40, 3), dtype=D64)
    X = torch.as_tensor(pca(Y.numpy(), 2)[0], dtype=D64)
    p = params(2)
    dec = GPDecoder.from_training(X, Y, p)
    xs = torch.randn(7, 2, dtype=D64)
    K = rbf(X, X, p) + p.noise * torch.eye(40, dtype=D64)
    Ks = rbf(xs, X, p)
    mean = Ks @ torch.linalg.solve(K, Y)  # eq. 3
    var = p.variance - (Ks * torch.linalg.solve(K, Ks.T).T).sum(-1)  # eq. 4
    torch.testing.assert_close(dec.decode_mean(xs), mean)
    torch.testing.assert_close(dec.decode_variance(xs), var)
    # confidence is high on the data, low far from it
    assert float(dec.decode_variance(X).max()) < 0.2 * float(p.variance)
    assert float(dec.decode_variance(torch.full((1, 2), 10.0, dtype=D64))) == pytest.approx(float(p.variance))
    # gradients flow through the decoder (the dynamics loss needs them)
    x = xs.clone().requires_grad_(True)
    dec.decode_mean(x).sum().backward()
    assert x.grad is not None and bool(torch.isfinite(x.grad).all()) and float(x.grad.abs().sum()) > 0


def test_sparse_decoder_equals_exact_with_all_points_inducing() -> None:
    Y = torch.as_tensor(toy(30, 3), dtype=D64)
    X = torch.as_tensor(pca(Y.numpy(), 2)[0], dtype=D64)
    p = params(2, noise=0.1)
    exact = GPDecoder.from_training(X, Y, p)
    sparse = GPDecoder.from_training(X, Y, p, Z=X.clone())
    xs = torch.randn(9, 2, dtype=D64)
    torch.testing.assert_close(sparse.decode_mean(xs), exact.decode_mean(xs), rtol=1e-6, atol=1e-8)
    torch.testing.assert_close(sparse.decode_variance(xs), exact.decode_variance(xs), rtol=1e-6, atol=1e-8)


def test_decoder_restores_constant_columns() -> None:
    Y = toy(50, 4)
    Y = np.concatenate([Y, np.full((50, 1), 0.25)], axis=1)
    fit = fit_gplvm(Y, GPLVMConfig(latent_dim=2, max_iters=5))
    out = fit.decoder.decode_mean(torch.zeros(3, 2, dtype=D64))
    assert out.shape == (3, 5)
    torch.testing.assert_close(out[:, 4], torch.full((3,), 0.25, dtype=D64))


def test_jitter_escalation_reports_and_fails_cleanly() -> None:
    X = torch.zeros(5, 2, dtype=D64)  # five identical points: a rank-one kernel
    K = rbf(X, X, params(2))
    f = robust_cholesky(K)
    assert f.jitter > 0
    torch.testing.assert_close(f.L @ f.L.T, K + f.jitter * torch.eye(5, dtype=D64))
    with pytest.raises(CholeskyError, match="NaN"):
        robust_cholesky(torch.full((3, 3), float("nan"), dtype=D64))
    with pytest.raises(CholeskyError, match="not positive definite"):
        robust_cholesky(-torch.eye(3, dtype=D64))


def test_bad_input_is_refused() -> None:
    with pytest.raises(MotionManifoldError, match="NaN"):
        fit_gplvm(np.full((10, 3), np.nan))
    with pytest.raises(MotionManifoldError, match="inducing"):
        fit_gplvm(toy(10, 3), GPLVMConfig(inducing=20))
    with pytest.raises(MotionManifoldError, match="latent-dim"):
        GPLVMConfig(latent_dim=0)


def test_sparse_fit_runs_and_learns() -> None:
    Y = toy(200, 5)
    fit = fit_gplvm(Y, GPLVMConfig(latent_dim=2, inducing=20, max_iters=40))
    assert fit.Z is not None and fit.Z.shape == (20, 2)
    assert fit.objective < fit.history[0].objective
    Yhat = fit.decoder.decode_mean(torch.as_tensor(fit.X)).numpy()
    assert np.sqrt(((Yhat - Y) ** 2).mean()) < 0.5 * Y.std()


def test_back_constraint_maps_equal_poses_to_equal_latents() -> None:
    Y = toy(60, 5)
    Y = np.concatenate([Y, Y[[5, 17]]])  # two poses seen twice, at other times
    # the smoothness prior ties each frame to its neighbours in time, which differ for the repeats
    fit = fit_gplvm(Y, GPLVMConfig(latent_dim=2, max_iters=30, back_constraint_basis=40))
    np.testing.assert_allclose(fit.X[60], fit.X[5], atol=1e-10)
    np.testing.assert_allclose(fit.X[61], fit.X[17], atol=1e-10)
    assert fit.objective < fit.history[0].objective
    free = fit_gplvm(Y, GPLVMConfig(latent_dim=2, max_iters=30))
    assert np.linalg.norm(free.X[60] - free.X[5]) > 1e-6  # without it nothing ties them


def test_temporal_prior_gradient_and_scale_freedom() -> None:
    from motionmanifold.manifold.gplvm import temporal_prior

    X = torch.randn(6, 2, dtype=D64)
    links = torch.tensor([1.0, 1.0, 0.0, 1.0, 1.0], dtype=D64)  # two trials: rows 0-2 and 3-5
    value, grad = temporal_prior(X, links, 3.0)
    S = sum(float(((X[t + 1] - X[t]) ** 2).sum()) for t in (0, 1, 3, 4))
    V = float(((X - X.mean(0)) ** 2).sum())
    assert value == pytest.approx(1.5 * 6 * S / V)
    Xg = X.clone().requires_grad_(True)
    d = (Xg[1:] - Xg[:-1]) * links[:, None]
    c = Xg - Xg.mean(0)
    (1.5 * 6 * (d * d).sum() / (c * c).sum()).backward()
    torch.testing.assert_close(grad, Xg.grad)
    # shrinking the latent space does not lower it
    assert temporal_prior(0.1 * X, links, 3.0)[0] == pytest.approx(value)


def test_acceleration_prior_counts_second_differences_within_trials() -> None:
    from motionmanifold.manifold.gplvm import acceleration_prior

    X = torch.randn(7, 2, dtype=D64)
    links = torch.tensor([1.0, 1.0, 1.0, 0.0, 1.0, 1.0], dtype=D64)  # trials: rows 0-3 and 4-6
    value = float(acceleration_prior(X, links, 3.0))
    # by an independent loop: the frames with both neighbours in their trial are 1, 2 and 5
    A = sum(float(((X[t + 1] - 2 * X[t] + X[t - 1]) ** 2).sum()) for t in (1, 2, 5))
    V = float(((X - X.mean(0)) ** 2).sum())
    assert value == pytest.approx(1.5 * 7 * A / V)
    assert float(acceleration_prior(0.1 * X, links, 3.0)) == pytest.approx(value)  # scale-free
    # a path that moves at constant velocity within each trial costs nothing, whatever the jump
    line = torch.cat([torch.arange(4.0)[:, None] * torch.tensor([[1.0, 2.0]]), 10 + torch.zeros(3, 2)])
    assert float(acceleration_prior(line.to(D64), links, 3.0)) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("inducing", [None, 30])
def test_acceleration_prior_smooths_the_fitted_paths(inducing: int | None) -> None:
    """Noisy poses give MAP latents that zig-zag frame to frame; the prior straightens them (in
    the exact model's analytic gradient and in the sparse model's autograd alike)."""

    def zigzag(fit_X: np.ndarray) -> float:
        v = np.diff(fit_X, axis=0)
        return float(
            np.median(np.linalg.norm(np.diff(v, axis=0), axis=1)) / np.median(np.linalg.norm(v, axis=1))
        )

    Y = toy(120, 6, seed=3)
    cfg = GPLVMConfig(latent_dim=2, max_iters=60, warm_start_stride=1, inducing=inducing)
    plain = fit_gplvm(Y, cfg)
    smooth = fit_gplvm(Y, replace(cfg, temporal_acceleration=1e5))
    assert zigzag(smooth.X) < 0.5 * zigzag(plain.X)
    assert np.isfinite(smooth.objective)


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_fused_decoder_gradient_equals_autograd(dtype: torch.dtype) -> None:
    torch.manual_seed(0)
    X, Y = torch.randn(40, 3, dtype=D64), torch.randn(40, 6, dtype=D64)
    p = RBFParams(
        torch.tensor(0.3, dtype=D64), torch.tensor([0.1, -0.2, 0.4], dtype=D64), torch.tensor(-3.0, dtype=D64)
    )
    dec = GPDecoder.from_training(X, Y, p, columns=np.array([0, 1, 3, 4, 5, 6]), out_dim=7).to(dtype)
    x = torch.randn(2, 5, 3, dtype=dtype, requires_grad=True)
    w = torch.randn(2, 5, 7, dtype=dtype)
    out = dec.decode_mean(x)  # the fused path: x requires grad, the GP does not
    (gx,) = torch.autograd.grad((out * w).sum(), x)
    # the reference: autograd through the kernel, made to take that path by a parameter needing grad
    ls = dec.log_lengthscales.clone().requires_grad_(True)
    k = rbf(x.reshape(-1, 3), dec.Z, RBFParams(dec.log_variance, ls, dec.log_noise))
    ref = (k @ dec._W_full + dec._bias).reshape(2, 5, 7)  # type: ignore[operator]
    (gref,) = torch.autograd.grad((ref * w).sum(), x)
    tol = 1e-10 if dtype == torch.float64 else 1e-4
    torch.testing.assert_close(out, ref, atol=tol, rtol=tol)
    torch.testing.assert_close(gx, gref, atol=tol, rtol=tol)
