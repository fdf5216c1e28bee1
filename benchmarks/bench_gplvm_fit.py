"""Exact GPLVM fit time on the real 60 Hz frames, side by side with GPy 1.15's GPLVM.

    python benchmarks/bench_gplvm_fit.py [DATA] [--iters 100] [--skip-gpy]

Runs, in one process and one after the other (so the figures compare):
1. one objective+gradient evaluation: our analytic gradient vs autograd through the Cholesky;
2. our fit with the same algorithm as GPy (PCA init, L-BFGS-B on X and kernel jointly, --iters);
3. GPy's GPLVM on the same Y, same d, RBF-ARD, the same unit Gaussian prior on X, --iters;
4. our default fit (coarse-to-fine warm start, then --iters at full resolution).
It prints wall time and the final objective (negative log marginal likelihood + prior, the same
quantity in both libraries) of each.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
import torch

from motionmanifold.features.frames import PoseFrames
from motionmanifold.manifold.gplvm import GPLVMConfig, exact_objective_and_grad, fit_gplvm, live_columns, pca
from motionmanifold.manifold.kernels import RBFParams, rbf
from motionmanifold.mocap.dataset import load_dataset


def autograd_objective(X: torch.Tensor, th: torch.Tensor, Y: torch.Tensor) -> torch.Tensor:
    n, D = Y.shape
    p = RBFParams(th[0], th[1:-1], th[-1])
    K = rbf(X, X, p) + p.noise * torch.eye(n, dtype=X.dtype)
    L = torch.linalg.cholesky(K)
    alpha = torch.cholesky_solve(Y, L)
    val = D * torch.log(L.diagonal()).sum() + 0.5 * (Y * alpha).sum() + 0.5 * n * D * math.log(2 * math.pi)
    return val + 0.5 * (X * X).sum() + 0.5 * X.numel() * math.log(2 * math.pi)


def gradient_timing(Y: np.ndarray, d: int, repeat: int = 5) -> None:
    Yt = torch.as_tensor(Y)
    X0 = torch.as_tensor(pca(Y, d)[0])
    th = torch.tensor([0.0] + [0.0] * d + [math.log(0.1)], dtype=torch.float64)
    t_an, t_ag = [], []
    for _ in range(repeat):
        t0 = time.perf_counter()
        v1, dX1, _, _ = exact_objective_and_grad(X0, RBFParams(th[0], th[1:-1], th[-1]), Yt)
        t_an.append(time.perf_counter() - t0)
        X = X0.clone().requires_grad_(True)
        t = th.clone().requires_grad_(True)
        t0 = time.perf_counter()
        v2 = autograd_objective(X, t, Yt)
        v2.backward()  # type: ignore[no-untyped-call]
        t_ag.append(time.perf_counter() - t0)
    assert X.grad is not None
    agree = float((X.grad - dX1).abs().max() / dX1.abs().max())
    print(
        f"one evaluation (N={Y.shape[0]}, D={Y.shape[1]}): analytic {np.median(t_an):.3f} s, "
        f"autograd {np.median(t_ag):.3f} s, ratio {np.median(t_ag) / np.median(t_an):.2f}x; "
        f"values {v1:.3f} vs {float(v2.detach()):.3f}, max rel grad diff {agree:.1e}"
    )


def run_gpy(Y: np.ndarray, d: int, iters: int) -> tuple[float, float]:
    import GPy

    kern = GPy.kern.RBF(d, ARD=True, variance=1.0, lengthscale=1.0)
    X0 = pca(Y, d)[0]
    m = GPy.models.GPLVM(Y, d, X=X0.copy(), kernel=kern)
    m.likelihood.variance = 0.1
    m.X.set_prior(GPy.priors.Gaussian(0.0, 1.0), warning=False)
    t0 = time.perf_counter()
    m.optimize("lbfgsb", max_iters=iters, messages=False)
    return time.perf_counter() - t0, float(m.objective_function())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("data", nargs="?")
    ap.add_argument("--iters", type=int, default=100)
    ap.add_argument("--latent-dim", type=int, default=3)
    ap.add_argument("--skip-gpy", action="store_true")
    args = ap.parse_args()
    frames = PoseFrames.from_dataset(load_dataset(args.data, fps=60.0))
    Yfull = frames.Y
    Y = Yfull[:, live_columns(Yfull)]
    d, iters = args.latent_dim, args.iters
    print(f"frames {Y.shape[0]} at 60 Hz, {Y.shape[1]} varying feature columns of {Yfull.shape[1]}, d={d}")
    print(f"torch threads {torch.get_num_threads()}")
    gradient_timing(Y, d)

    same = fit_gplvm(Yfull, GPLVMConfig(latent_dim=d, max_iters=iters, warm_start_stride=1))
    print(
        f"ours, GPy's algorithm, {iters} it: {same.fit_seconds:7.1f} s, objective {same.objective:.1f}, "
        f"{len(same.history) - 1} iterations"
    )
    if not args.skip_gpy:
        t_gpy, obj_gpy = run_gpy(Y, d, iters)
        print(f"GPy 1.15 GPLVM,          {iters} it: {t_gpy:7.1f} s, objective {obj_gpy:.1f}")
        print(
            f"time ratio GPy / ours: {t_gpy / same.fit_seconds:.2f}x; objective difference ours - GPy: "
            f"{same.objective - obj_gpy:.1f}"
        )
    default = fit_gplvm(Yfull, GPLVMConfig(latent_dim=d, max_iters=iters), segments=frames.bounds)
    coarse = sum(1 for h in default.history if h.stage == "coarse") - 1
    print(
        f"ours, default (warm start {coarse} coarse it + {iters} full it): {default.fit_seconds:7.1f} s, "
        f"objective {default.objective:.1f}"
    )


if __name__ == "__main__":
    main()
