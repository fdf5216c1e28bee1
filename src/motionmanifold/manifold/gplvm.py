"""MAP GPLVM (Lawrence 2005): latent X and RBF-ARD kernel parameters fitted jointly.

Objective (minimised), for Y (N x D) under one shared kernel and a unit Gaussian prior on X:

    L = D/2 log|K| + 1/2 tr(K^-1 Y Y^T) + N D/2 log 2 pi  +  1/2 ||X||^2 + N d/2 log 2 pi,

with K = K_f(X, X) + sigma^2 I. The exact model uses the analytic gradient
dL/dK = 1/2 (D K^-1 - alpha alpha^T), alpha = K^-1 Y, pushed through the RBF kernel by hand
(one Cholesky per evaluation, and the explicit K^-1 that the trace term of dL/dK needs; alpha is a
``cholesky_solve``). The sparse model (``inducing=M``) minimises the
negative collapsed variational bound of Titsias (2009) with M inducing inputs Z, by autograd, in
O(N M^2) time and O(N M) memory.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from itertools import pairwise

import numpy as np
import torch
from numpy.typing import NDArray
from scipy.optimize import OptimizeResult, minimize

from ..errors import MotionManifoldError
from .decoder import GPDecoder
from .kernels import RBFParams, rbf
from .linalg import CholeskyError, Factor, robust_cholesky, sparse_factors
from .settings import DEFAULT_JITTER, DTYPE, DUPLICATE_INDUCING_DISTANCE, MIN_LATENT_SPREAD, JitterSettings

LOG2PI = math.log(2.0 * math.pi)
_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class GPLVMConfig:
    latent_dim: int = 3
    max_iters: int = 80
    inducing: int | None = None  # None: exact model; M: sparse with M inducing points
    init: str = "pca"  # "pca" or "random"
    init_variance: float = 1.0
    init_lengthscale: float = 1.0
    init_noise: float = 0.1
    min_noise: float = 1e-4
    warm_start_stride: int = 4  # exact model: first fit every s-th frame (1 = no warm start)
    warm_start_iters: int = 300
    latent_prior: bool = True
    # scale-free smoothness prior on the latent paths (see temporal_prior; 0 = off, the paper's
    # plain GPLVM). Beyond the paper: without it MAP latent paths jump (95th-percentile step 8x the
    # median) and default-control synthesis froze (benchmarks/bench_dynamics_options.py)
    temporal_smoothness: float = 1000.0
    # scale-free prior on the latent paths' second differences (see acceleration_prior; 0 = off)
    temporal_acceleration: float = 0.0
    # kernel back-constraint X = K(Y, Y_basis) A: similar poses get nearby latents (0 = off)
    back_constraint_basis: int = 0
    back_constraint_scale: float = 1.0  # times the median distance between basis poses
    seed: int = 0
    device: str = "cpu"
    jitter: JitterSettings = field(default_factory=JitterSettings)

    def __post_init__(self) -> None:
        if self.latent_dim < 1:
            raise MotionManifoldError(f"--latent-dim must be at least 1, got {self.latent_dim}")
        if self.max_iters < 0:
            raise MotionManifoldError(f"max_iters must be >= 0, got {self.max_iters}")
        if self.inducing is not None and self.inducing < 2:
            raise MotionManifoldError(f"--inducing must be at least 2, got {self.inducing}")
        if not self.temporal_acceleration >= 0:
            raise MotionManifoldError(f"--acceleration must be >= 0, got {self.temporal_acceleration}")
        if self.back_constraint_basis < 0:
            raise MotionManifoldError(f"--back-constraint must be >= 0, got {self.back_constraint_basis}")
        if self.init not in ("pca", "random"):
            raise MotionManifoldError(f"init must be 'pca' or 'random', got {self.init!r}")

    def as_dict(self) -> dict[str, object]:
        return asdict(self)


@dataclass(frozen=True)
class IterationLog:
    iteration: int
    objective: float
    seconds: float
    stage: str = "full"  # "coarse" (warm start on every s-th frame) or "full"


@dataclass(frozen=True, eq=False)
class FittedGPLVM:
    """The result of a fit: latent points, kernel, inducing inputs (sparse) and the decoder."""

    config: GPLVMConfig
    X: NDArray[np.float64]
    params: RBFParams
    Z: NDArray[np.float64] | None
    objective: float
    history: tuple[IterationLog, ...]
    jitter: float
    fit_seconds: float
    decoder: GPDecoder

    @property
    def is_sparse(self) -> bool:
        return self.Z is not None


def pca(
    Y: NDArray[np.float64], d: int
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Principal components: scores (N, d) with unit variance per dim, loadings (d, D) and mean,
    so that ``Y ~ mean + scores @ loadings``."""
    mean = Y.mean(axis=0)
    U, S, Vt = np.linalg.svd(Y - mean, full_matrices=False)
    n = Y.shape[0]
    scores = U[:, :d] * math.sqrt(n)
    loadings = (S[:d, None] / math.sqrt(n)) * Vt[:d]
    # sign convention so the result does not depend on the SVD routine
    signs = np.sign(loadings[np.arange(d), np.abs(loadings).argmax(axis=1)])
    return scores * signs, loadings * signs[:, None], mean


def live_columns(Y: NDArray[np.float64]) -> NDArray[np.int64]:
    """Columns that vary; constant ones carry no information and would only pull the noise down."""
    return np.flatnonzero(np.asarray(Y).var(axis=0) > 1e-12)


def make_decoder(
    X: torch.Tensor,
    Y: NDArray[np.float64],
    params: RBFParams,
    Z: torch.Tensor | None,
    jitter: JitterSettings = DEFAULT_JITTER,
    fit_jitter: float = 0.0,
) -> GPDecoder:
    """The decoder of a model fitted to the live columns of ``Y``, predicting all of its columns.
    ``fit_jitter``: the jitter its objective's factorisation used at the final point (see
    :meth:`GPDecoder.from_training`)."""
    live = live_columns(Y)
    Yt = torch.as_tensor(Y[:, live], dtype=DTYPE, device=X.device)
    return GPDecoder.from_training(
        X,
        Yt,
        params,
        Z,
        jitter,
        columns=live,
        out_dim=Y.shape[1],
        out_mean=Y.mean(axis=0),
        fit_jitter=fit_jitter,
    )


def drop_duplicate_inducing(Z: NDArray[np.float64], lengthscales: NDArray[np.float64]) -> NDArray[np.float64]:
    """Z without the rows that lie within ``DUPLICATE_INDUCING_DISTANCE`` lengthscales of an earlier
    kept row: a duplicate leaves the bound as it is and only makes K_mm singular."""
    s = Z / lengthscales
    keep: list[int] = []
    for i in range(len(s)):
        if (
            not keep
            or float(np.sqrt(((s[keep] - s[i]) ** 2).sum(axis=1)).min()) >= DUPLICATE_INDUCING_DISTANCE
        ):
            keep.append(i)
    return Z[keep]


def _init_latent(Y: NDArray[np.float64], cfg: GPLVMConfig) -> NDArray[np.float64]:
    if cfg.init == "pca":
        return pca(Y, cfg.latent_dim)[0]
    rng = np.random.default_rng(cfg.seed)
    return rng.normal(size=(Y.shape[0], cfg.latent_dim))


def exact_objective_and_grad(
    X: torch.Tensor,
    params: RBFParams,
    Y: torch.Tensor,
    latent_prior: bool = True,
    jitter: JitterSettings = DEFAULT_JITTER,
) -> tuple[float, torch.Tensor, torch.Tensor, float]:
    """Objective L and its analytic gradient: (L, dL/dX, dL/d[log s^2, log l..., log sigma^2], jitter)."""
    n, D = Y.shape
    ell = params.lengthscales
    Kf = rbf(X, X, params)
    K = Kf.clone()
    K.diagonal().add_(params.noise)
    f: Factor = robust_cholesky(K, jitter, quiet=True)  # the fit reports the jitter once
    del K
    alpha = torch.cholesky_solve(Y, f.L)
    Kinv = torch.cholesky_inverse(f.L)  # dL/dK needs all of K^-1 (its trace term), not a solve
    value = D * torch.log(f.L.diagonal()).sum() + 0.5 * (Y * alpha).sum() + 0.5 * n * D * LOG2PI
    G = torch.addmm(Kinv, alpha, alpha.T, beta=float(D), alpha=-1.0).mul_(0.5)  # dL/dK
    del Kinv
    W = G * Kf
    rows = W.sum(dim=1)
    inv_l2 = 1.0 / (ell * ell)
    dX = -2.0 * (rows[:, None] * X - W @ X) * inv_l2
    d_logvar = W.sum()
    # sum_ij W_ij (x_iq - x_jq)^2 = 2 sum_i rows_i x_iq^2 - 2 x_q^T W x_q
    d_logl = (2.0 * (rows @ (X * X)) - 2.0 * ((W @ X) * X).sum(dim=0)) * inv_l2
    d_lognoise = params.noise * G.diagonal().sum()
    if latent_prior:
        value = value + 0.5 * (X * X).sum() + 0.5 * X.numel() * LOG2PI
        dX = dX + X
    dtheta = torch.cat([d_logvar[None], d_logl, d_lognoise[None]])
    return float(value), dX, dtheta, f.jitter


def sparse_objective(
    X: torch.Tensor,
    Z: torch.Tensor,
    params: RBFParams,
    Y: torch.Tensor,
    latent_prior: bool = True,
    jitter: JitterSettings = DEFAULT_JITTER,
) -> tuple[torch.Tensor, float]:
    """Negative Titsias collapsed bound (+ the prior on X), differentiable by autograd.

    Its terms are sums of non-negative parts, not differences of large ones: the data term is
    (|Y - A^T beta|^2 + |beta|^2) / sigma^2 (see :class:`.linalg.SparseFactors`) and the trace
    term sum_n (s^2 - |Lm^-1 k_n|^2) / sigma^2, the Nyström residual of each frame, where
    ``yy / noise - |c|^2`` and ``N s^2 / noise - |A|^2`` each cancel two ~4e10-sized terms at
    100k frames. Returns the value and the jitter K_mm needed."""
    n, D = Y.shape
    noise = params.noise
    sf = sparse_factors(X, Z, params, Y, jitter)
    resid = Y - sf.A.T @ sf.beta
    data = ((resid * resid).sum() + (sf.beta * sf.beta).sum()) / noise
    nystrom = (params.variance - noise * (sf.A * sf.A).sum(0)).sum() / noise
    logdet = n * torch.log(noise) + 2.0 * torch.log(sf.LB.diagonal()).sum()
    neg_bound = 0.5 * n * D * LOG2PI + 0.5 * D * logdet + 0.5 * data + 0.5 * D * nystrom
    if latent_prior:
        neg_bound = neg_bound + 0.5 * (X * X).sum() + 0.5 * X.numel() * LOG2PI
    return neg_bound, sf.jitter


def temporal_prior(X: torch.Tensor, links: torch.Tensor, weight: float) -> tuple[float, torch.Tensor]:
    """Scale-free smoothness prior on latent paths: w/2 N S / V, with S = sum ||x_{t+1} - x_t||^2
    over the ``links`` (N-1,) that join frames of the same trial and V = sum ||x_t - mean||^2.
    A plain random-walk prior w/2 S can be lowered by shrinking the whole latent space (the RBF
    lengthscales shrink with it at no cost to the likelihood); the ratio S / V cannot. Returns the
    value and its gradient wrt X.

    V is floored at ``MIN_LATENT_SPREAD`` (collapsed latents), and the gradient's S / V^2 is
    formed as (S / V) / V: V^2 underflows to 0 long before V does, and gave an infinite gradient."""
    n = X.shape[0]
    diff = (X[1:] - X[:-1]) * links[:, None]
    centred = X - X.mean(dim=0)
    S = (diff * diff).sum()
    V_raw = (centred * centred).sum()
    V = V_raw.clamp_min(MIN_LATENT_SPREAD)
    dS = torch.zeros_like(X)
    dS[1:] += 2.0 * diff
    dS[:-1] -= 2.0 * diff
    c = 0.5 * weight * n
    ratio = S / V
    # below the floor V is a constant: its part of the gradient is 0 (the clamp's derivative)
    dV = (ratio / V) * 2.0 * centred if bool(V_raw >= MIN_LATENT_SPREAD) else torch.zeros_like(X)
    grad = c * (dS / V - dV)
    return float(c * ratio), grad


def acceleration_prior(X: torch.Tensor, links: torch.Tensor, weight: float) -> torch.Tensor:
    """Scale-free prior on the latent paths' second differences: w/2 N A / V, with A = sum
    ||x_{t+1} - 2 x_t + x_{t-1}||^2 over the frames whose both neighbours are of the same trial and
    V as in :func:`temporal_prior`; a torch expression, for autograd."""
    both = links[1:] * links[:-1]
    acc = (X[2:] - 2.0 * X[1:-1] + X[:-2]) * both[:, None]
    centred = X - X.mean(dim=0)
    V = (centred * centred).sum().clamp_min(MIN_LATENT_SPREAD)
    return 0.5 * weight * X.shape[0] * ((acc * acc).sum() / V)


def temporal_prior_value(X: torch.Tensor, links: torch.Tensor, weight: float) -> torch.Tensor:
    """:func:`temporal_prior`'s value as a torch expression, for autograd (the sparse model)."""
    diff = (X[1:] - X[:-1]) * links[:, None]
    centred = X - X.mean(dim=0)
    V = (centred * centred).sum().clamp_min(MIN_LATENT_SPREAD)
    return 0.5 * weight * X.shape[0] * ((diff * diff).sum() / V)


def fit_gplvm(
    Y: NDArray[np.float64],
    config: GPLVMConfig = GPLVMConfig(),
    progress: Callable[[IterationLog], None] | None = None,
    segments: Sequence[int] | None = None,
) -> FittedGPLVM:
    """Fit the manifold to standardized poses ``Y`` (N, D), float64 throughout.

    ``segments`` are the trial boundaries (0, ..., N) of temporally ordered rows. The exact model
    first fits every ``warm_start_stride``-th frame of each trial (an N/s-point problem, s^3 times
    cheaper per step), interpolates those latents along time to all frames, and then refines at full
    resolution; mocap at 60 Hz is smooth enough in time for that start to be close.
    """
    Yn = np.asarray(Y, dtype=np.float64)
    if Yn.ndim != 2 or Yn.shape[0] < 2:
        raise MotionManifoldError(f"pose matrix must be (N, D) with N >= 2, got shape {Yn.shape}")
    if not np.all(np.isfinite(Yn)):
        raise MotionManifoldError("pose matrix holds NaN or infinite values")
    cfg = config
    n, d = Yn.shape[0], cfg.latent_dim
    if cfg.inducing is not None and cfg.inducing > n:
        raise MotionManifoldError(f"--inducing {cfg.inducing} exceeds the {n} frames")
    bounds_list = [0, n] if segments is None else [int(b) for b in segments]
    if bounds_list[0] != 0 or bounds_list[-1] != n or any(b >= c for b, c in pairwise(bounds_list)):
        raise MotionManifoldError(f"segments must rise strictly from 0 to {n}, got {bounds_list[:4]}...")
    device = torch.device(cfg.device)
    torch.manual_seed(cfg.seed)
    live = live_columns(Yn)
    if live.size == 0:
        raise MotionManifoldError("every column of the pose matrix is constant; nothing to embed")
    Yt = torch.as_tensor(Yn[:, live], dtype=DTYPE, device=device)
    X0 = _init_latent(Yn[:, live], cfg)
    theta0 = np.concatenate(
        [
            [math.log(cfg.init_variance)],
            np.full(d, math.log(cfg.init_lengthscale)),
            [math.log(cfg.init_noise)],
        ]
    )
    history: list[IterationLog] = []
    start = time.perf_counter()
    jitter = 0.0
    stride = cfg.warm_start_stride
    warm = cfg.inducing is None and cfg.back_constraint_basis == 0 and cfg.warm_start_iters > 0
    if warm and stride > 1 and n >= 4 * stride:
        idx = _coarse_rows(bounds_list, stride)
        # the coarse rows are ``stride`` frames apart: a random walk's step variance grows with it
        Xc, _, thc, _, jit = _optimize(
            Yt[idx],
            X0[idx],
            None,
            theta0,
            cfg,
            cfg.warm_start_iters,
            "coarse",
            history,
            start,
            progress,
            _links(idx, bounds_list, device),
            cfg.temporal_smoothness / stride,
        )
        X0 = _interpolate_rows(Xc, idx, bounds_list, n)
        theta0, jitter = thc, jit
    Z0: NDArray[np.float64] | None = None
    if cfg.inducing is not None:
        rng = np.random.default_rng(cfg.seed)
        Z0 = X0[np.sort(rng.choice(n, size=cfg.inducing, replace=False))]
    basis = None
    if cfg.back_constraint_basis > 0:
        m = min(cfg.back_constraint_basis, n)
        rows = np.unique(np.linspace(0, n - 1, m).round().astype(np.int64))  # evenly over the frames
        basis = back_constraint_basis(Yt, rows, cfg.back_constraint_scale)
    X_np, Z_np, theta, final, jit = _optimize(
        Yt,
        X0,
        Z0,
        theta0,
        cfg,
        cfg.max_iters,
        "full",
        history,
        start,
        progress,
        _links(np.arange(n), bounds_list, device),
        cfg.temporal_smoothness,
        basis,
        cfg.temporal_acceleration,
    )
    seconds = time.perf_counter() - start
    th = torch.as_tensor(theta, dtype=DTYPE, device=device)
    p = RBFParams(th[0].clone(), th[1 : 1 + d].clone(), th[1 + d].clone())
    if Z_np is not None:
        kept = drop_duplicate_inducing(Z_np, p.lengthscales.cpu().numpy())
        if len(kept) < len(Z_np):
            _log.warning(
                "dropped %d of %d inducing points that duplicated others (closer than %.0e lengthscales)",
                len(Z_np) - len(kept),
                len(Z_np),
                DUPLICATE_INDUCING_DISTANCE,
            )
        Z_np = kept
    if max(jitter, jit) > 0.0:  # the objective is quiet about it, evaluation after evaluation
        _log.warning("the fit's kernel matrices needed jitter up to %.3g on the diagonal", max(jitter, jit))
    Xt = torch.as_tensor(X_np, dtype=DTYPE, device=device)
    Zt = None if Z_np is None else torch.as_tensor(Z_np, dtype=DTYPE, device=device)
    return FittedGPLVM(
        config=cfg,
        X=X_np,
        params=p,
        Z=Z_np,
        objective=final,
        history=tuple(history),
        jitter=max(jitter, jit),
        fit_seconds=seconds,
        decoder=make_decoder(Xt, Yn, p, Zt, cfg.jitter),
    )


def _links(rows: NDArray[np.int64], bounds: list[int], device: torch.device) -> torch.Tensor:
    """1.0 where consecutive rows belong to the same trial, else 0.0."""
    trial = np.searchsorted(np.asarray(bounds), rows, side="right")
    return torch.as_tensor((trial[1:] == trial[:-1]).astype(np.float64), dtype=DTYPE, device=device)


def _coarse_rows(bounds: list[int], stride: int) -> NDArray[np.int64]:
    rows: list[int] = []
    for lo, hi in pairwise(bounds):
        seg = list(range(lo, hi, stride))
        if seg[-1] != hi - 1:
            seg.append(hi - 1)
        rows += seg
    return np.asarray(rows, dtype=np.int64)


def _interpolate_rows(
    Xc: NDArray[np.float64], rows: NDArray[np.int64], bounds: list[int], n: int
) -> NDArray[np.float64]:
    """Latents of all frames, linear in time between the coarse frames of the same trial."""
    X = np.empty((n, Xc.shape[1]))
    for lo, hi in pairwise(bounds):
        sel = (rows >= lo) & (rows < hi)
        t = np.arange(lo, hi)
        for q in range(Xc.shape[1]):
            X[lo:hi, q] = np.interp(t, rows[sel], Xc[sel, q])
    return X


def _optimize(
    Yt: torch.Tensor,
    X0: NDArray[np.float64],
    Z0: NDArray[np.float64] | None,
    theta0: NDArray[np.float64],
    cfg: GPLVMConfig,
    max_iters: int,
    stage: str,
    history: list[IterationLog],
    start: float,
    progress: Callable[[IterationLog], None] | None,
    links: torch.Tensor,
    smoothness: float,
    basis: torch.Tensor | None = None,
    acceleration: float = 0.0,
) -> tuple[NDArray[np.float64], NDArray[np.float64] | None, NDArray[np.float64], float, float]:
    """L-BFGS-B over [latents, Z, log params]; returns X, Z, params, final objective, largest jitter.

    The latents are X itself, or, with a back-constraint ``basis`` B (N, M), the weights A (M, d)
    of X = B A, so that similar poses keep nearby latent points.
    """
    device = Yt.device
    d = X0.shape[1]
    if basis is None:
        lat0 = X0
    else:  # the weights whose X is closest to the start, lightly ridged
        B = basis.cpu().numpy()
        lat0 = np.linalg.solve(B.T @ B + 1e-6 * np.eye(B.shape[1]), B.T @ X0)
    n_lat = lat0.size
    n_z = 0 if Z0 is None else Z0.size
    jitter_seen = [0.0]
    evaluated = [False]  # the start point was: later failures are line-search trial points

    def latents(t: torch.Tensor) -> torch.Tensor:
        lat = t[:n_lat].reshape(-1, d)
        return lat if basis is None else basis @ lat

    def fun(v: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
        t = torch.as_tensor(v, dtype=DTYPE, device=device)
        th = t[n_lat + n_z :]
        p = RBFParams(th[0], th[1 : 1 + d], th[1 + d])
        X = latents(t)
        if Z0 is None:
            value, dX, dth, jit = exact_objective_and_grad(X, p, Yt, cfg.latent_prior, cfg.jitter)
            if smoothness > 0:
                pv, pg = temporal_prior(X, links, smoothness)
                value, dX = value + pv, dX + pg
            if acceleration > 0:
                Xa = X.detach().requires_grad_(True)
                av = acceleration_prior(Xa, links, acceleration)
                (ag,) = torch.autograd.grad(av, Xa)
                value, dX = value + float(av.detach()), dX + ag
            dlat = dX if basis is None else basis.T @ dX
            grad = torch.cat([dlat.reshape(-1), dth])
        else:
            t = t.clone().requires_grad_(True)
            th = t[n_lat + n_z :]
            p = RBFParams(th[0], th[1 : 1 + d], th[1 + d])
            X = latents(t)
            Z = t[n_lat : n_lat + n_z].reshape(-1, d)
            try:
                obj, jit = sparse_objective(X, Z, p, Yt, cfg.latent_prior, cfg.jitter)
            except CholeskyError:
                if not evaluated[0]:
                    raise
                # a trial point of the line search where the kernel overflowed (a lengthscale
                # step too long): worse than any point, so the search steps back from it
                return math.inf, np.zeros_like(v)
            if smoothness > 0:
                obj = obj + temporal_prior_value(X, links, smoothness)
            if acceleration > 0:
                obj = obj + acceleration_prior(X, links, acceleration)
            (grad,) = torch.autograd.grad(obj, t)
            value = float(obj.detach())
        if not math.isfinite(value):
            raise MotionManifoldError(
                "GPLVM objective became non-finite (diverged); try a larger noise floor"
            )
        evaluated[0] = True
        jitter_seen[0] = max(jitter_seen[0], jit)
        return value, grad.detach().cpu().numpy().astype(np.float64)

    v0 = np.concatenate([lat0.ravel(), np.zeros(0) if Z0 is None else Z0.ravel(), theta0])
    value = fun(v0)[0]

    def log(value: float) -> None:
        history.append(IterationLog(len(history), value, time.perf_counter() - start, stage))
        if progress is not None:
            progress(history[-1])

    log(value)

    def callback(intermediate_result: OptimizeResult) -> None:  # scipy passes the result by this name
        log(float(intermediate_result.fun))

    v = v0
    if max_iters > 0:
        res = minimize(
            fun,
            v0,
            jac=True,
            method="L-BFGS-B",
            bounds=[(None, None)] * (v0.size - 1) + [(math.log(cfg.min_noise), None)],
            callback=callback,
            options={"maxiter": max_iters, "maxfun": 2 * max_iters + 20, "ftol": 1e-12, "gtol": 1e-8},
        )
        v, value = np.asarray(res.x, dtype=np.float64), float(res.fun)
    X = latents(torch.as_tensor(v, dtype=DTYPE, device=device)).cpu().numpy().copy()
    Z = None if Z0 is None else v[n_lat : n_lat + n_z].reshape(-1, d).copy()
    return X, Z, v[n_lat + n_z :].copy(), value, jitter_seen[0]


def back_constraint_basis(Y: torch.Tensor, rows: NDArray[np.int64], scale: float) -> torch.Tensor:
    """RBF features k(y_i, y_b) (N, M) on the pose space, lengthscale ``scale`` times the median
    distance between basis poses (Lawrence and Quinonero-Candela 2006's kernel back-constraint)."""
    Yb = Y[torch.as_tensor(rows, device=Y.device)]
    dist = torch.cdist(Yb, Yb)
    ell = scale * float(dist[dist > 0].median())
    return torch.exp(-0.5 * (torch.cdist(Y, Yb) / ell) ** 2)
