"""Maximum Mean Discrepancy between sets of pose-feature frames (paper Section 3).

The paper cannot compare synthesized motion with the captures frame by frame (a synthesized
sequence is far longer than any trial), so it compares distributions: every window of synthesized
frames (40 frames in Section 3.1, 10 frames with a step of 1 in Section 3.2) is scored against each
of the 12 real trials by MMD, and the window takes the label of the trial with the lowest value.

The estimator is the unbiased MMD^2_u of Gretton et al. 2012 ("A Kernel Two-Sample Test", JMLR 13,
Lemma 6, eq. 3). For X = {x_i} (n rows) and Y = {y_j} (m rows)::

    MMD^2_u = 1/(n(n-1)) sum_{i != i'} k(x_i, x_i') + 1/(m(m-1)) sum_{j != j'} k(y_j, y_j')
              - 2/(nm) sum_{i, j} k(x_i, y_j)

with the Gaussian kernel k(a, b) = exp(-||a - b||^2 / (2 sigma^2)). Leaving the i = i' terms out
is what makes it unbiased: its expectation is 0 when X and Y come from the same distribution, so
values can be slightly negative. The paper names neither kernel nor bandwidth; sigma here is the
median heuristic used in the experiments of Gretton et al. 2012: the median Euclidean distance
between the reference (training) frames.

Everything is torch float64 on the device the inputs are on. The measures are for evaluation only
and are computed without autograd.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch

from ..errors import MotionManifoldError

# Elements (windows x frames x reference frames) of the cross-kernel block computed at once by
# mmd2_windows_vs_sets when no batch size is given: 2^22 float64 values is 32 MiB per temporary.
_BLOCK_ELEMENTS = 1 << 22


def _matrix(name: str, t: object, *, min_rows: int = 2) -> torch.Tensor:
    """``t`` checked to be a finite real (rows, D) matrix with >= ``min_rows`` rows, as float64."""
    if not isinstance(t, torch.Tensor):
        raise MotionManifoldError(f"{name} must be a torch.Tensor, got {type(t).__name__}")
    if t.dim() != 2:
        raise MotionManifoldError(f"{name} must be a 2-D (rows, features) tensor, got shape {tuple(t.shape)}")
    _check_values(name, t)
    if t.shape[0] < min_rows:
        raise MotionManifoldError(f"{name} needs at least {min_rows} rows, got {t.shape[0]}")
    if t.shape[1] < 1:
        raise MotionManifoldError(f"{name} has no feature columns (shape {tuple(t.shape)})")
    return t.to(torch.float64)


def _check_values(name: str, t: torch.Tensor) -> None:
    if t.is_complex() or t.dtype == torch.bool:
        raise MotionManifoldError(f"{name} must hold real numbers, got dtype {t.dtype}")
    if not bool(torch.isfinite(t).all()):
        raise MotionManifoldError(f"{name} holds non-finite values (NaN or inf)")


def _gamma(sigma: float) -> float:
    """1 / (2 sigma^2), after checking that sigma is a finite positive number."""
    try:
        s = float(sigma)
    except (TypeError, ValueError):
        raise MotionManifoldError(f"sigma must be a number, got {type(sigma).__name__}") from None
    if not math.isfinite(s) or s <= 0.0:
        raise MotionManifoldError(f"sigma must be a finite number > 0, got {sigma}")
    return 1.0 / (2.0 * s * s)


def _same_device(name: str, t: torch.Tensor, ref_name: str, ref: torch.Tensor) -> None:
    # Moving data between devices silently would hide a slow host-device copy per call.
    if t.device != ref.device:
        raise MotionManifoldError(f"{name} is on {t.device} but {ref_name} is on {ref.device}")


def _gauss(a: torch.Tensor, b: torch.Tensor, gamma: float) -> torch.Tensor:
    """k(a_i, b_j) for row sets a (n, D), b (m, D), or batches of them (B, n, D), (B, m, D).

    The exponent -gamma ||a - b||^2 is expanded as -gamma (||a||^2 + ||b||^2) + 2 gamma a.b so that
    one fused matrix product (addmm / baddbmm) does the bulk of the work, and only three in-place
    passes follow; this is the hot path of mmd2_windows_vs_sets. In float64 the expansion's
    cancellation error is ~1e-13 for standardized features; the exponent is clamped at 0 against it.
    """
    an = (a * a).sum(-1).mul_(-gamma)
    bn = (b * b).sum(-1).mul_(-gamma)
    if a.dim() == 2:
        e = torch.addmm(an[:, None], a, b.T, alpha=2.0 * gamma)
    else:
        e = torch.baddbmm(an[..., :, None], a, b.transpose(-1, -2), alpha=2.0 * gamma)
    return e.add_(bn[..., None, :]).clamp_(max=0.0).exp_()


def _offdiag_mean(k: torch.Tensor) -> torch.Tensor:
    """Mean of a batch of square kernel matrices (..., n, n) over i != j: the U-statistic terms."""
    n = k.shape[-1]
    # Subtract the computed diagonal rather than assume it is exactly 1, so the i = i' terms are
    # removed exactly whatever rounding the distance expansion left on them.
    total = k.sum((-2, -1)) - k.diagonal(dim1=-2, dim2=-1).sum(-1)
    return total / (n * (n - 1))


def median_bandwidth(reference: torch.Tensor, max_rows: int = 2000) -> float:
    """The median heuristic bandwidth: the median Euclidean distance over pairs of distinct rows.

    ``reference`` is (N, D), normally the training frames. "Distinct" means pairs i < j of row
    indices (the condensed distances of ``scipy.spatial.distance.pdist``), so duplicated frames
    count with distance 0; an even number of pairs gives the mean of the two middle values, as
    ``numpy.median`` does.

    When N > ``max_rows`` the median is taken over ``max_rows`` evenly spaced rows,
    ``i * (N - 1) // (max_rows - 1)`` for i = 0 .. max_rows - 1 (the first and last row included).
    Evenly spaced rather than random: no generator to seed, the same rows on every device and torch
    version, and a training set of concatenated trials is sampled across all of its trials. The
    pairs grow as rows^2, so 2000 rows (~2 million distances) keeps this well under a second.
    """
    ref = _matrix("reference", reference)
    if isinstance(max_rows, bool) or not isinstance(max_rows, int) or max_rows < 2:
        raise MotionManifoldError(f"max_rows must be an integer >= 2, got {max_rows!r}")
    n = ref.shape[0]
    if n > max_rows:
        # Integer arithmetic, not rounded linspace: with a spacing >= 1 the floors are all distinct.
        idx = torch.arange(max_rows, device=ref.device) * (n - 1) // (max_rows - 1)
        ref = ref[idx]
    with torch.no_grad():
        # pdist computes each difference directly (no norm expansion), so small distances are exact
        # to rounding and the result agrees with scipy's pdist.
        d = torch.pdist(ref).sort().values
    p = d.numel()
    mid = p // 2
    med = float(d[mid]) if p % 2 else 0.5 * (float(d[mid - 1]) + float(d[mid]))
    if med <= 0.0:
        raise MotionManifoldError(
            "reference: the median distance between its rows is 0 (most rows are identical)"
        )
    return med


def mmd2_unbiased(x: torch.Tensor, y: torch.Tensor, sigma: float) -> torch.Tensor:
    """Unbiased MMD^2_u (Gretton et al. 2012, eq. 3) of the rows of x (n, D) and y (m, D), n, m >= 2.

    Gaussian kernel of bandwidth ``sigma``. Returns a 0-dim float64 tensor on the inputs' device;
    it is symmetric in x and y and can be slightly negative when they share a distribution.
    """
    gamma = _gamma(sigma)
    a = _matrix("x", x)
    b = _matrix("y", y)
    _same_device("y", b, "x", a)
    if a.shape[1] != b.shape[1]:
        raise MotionManifoldError(f"y has {b.shape[1]} feature columns but x has {a.shape[1]}")
    with torch.no_grad():
        return (
            _offdiag_mean(_gauss(a, a, gamma))
            + _offdiag_mean(_gauss(b, b, gamma))
            - 2.0 * _gauss(a, b, gamma).mean()
        )


def mmd2_windows_vs_sets(
    windows: torch.Tensor,
    sets: Sequence[torch.Tensor],
    sigma: float,
    *,
    batch_windows: int | None = None,
) -> torch.Tensor:
    """MMD^2_u of every window against every reference set: (W, K) float64 (paper Section 3).

    ``windows`` is (W, L, D), W windows of L >= 2 frames each (e.g. ``sliding_windows`` of a
    synthesized sequence); ``sets`` holds K reference sets (n_k, D), n_k >= 2, of any sizes (the 12
    trials). Entry (w, k) equals ``mmd2_unbiased(windows[w], sets[k], sigma)`` up to rounding.

    The three terms of eq. 3 are computed so that nothing loops over windows in Python:

    - each set's within-set mean is computed once, not once per window;
    - the window-window means come from one batched product (``baddbmm``) per batch of windows;
    - the window-set means come from one product of the batch's frames with all sets' frames
      stacked, then summed per set by a product with a (frames, K) one-hot matrix.

    Windows are taken ``batch_windows`` at a time (default: as many as keep the cross-kernel block
    near 2^22 values, 32 MiB), so memory stays bounded for thousands of overlapping windows.
    """
    gamma = _gamma(sigma)
    if not isinstance(windows, torch.Tensor):
        raise MotionManifoldError(f"windows must be a torch.Tensor, got {type(windows).__name__}")
    if windows.dim() != 3:
        raise MotionManifoldError(
            f"windows must be a 3-D (windows, frames, features) tensor, got shape {tuple(windows.shape)}"
        )
    _check_values("windows", windows)
    n_win, length, dim = windows.shape
    if n_win < 1:
        raise MotionManifoldError("windows holds no window (its first dimension is 0)")
    if length < 2:
        raise MotionManifoldError(f"windows needs at least 2 frames per window, got {length}")
    if isinstance(sets, torch.Tensor) or not isinstance(sets, Sequence) or len(sets) == 0:
        raise MotionManifoldError("sets must be a non-empty sequence of (rows, features) tensors")
    if batch_windows is not None and (
        isinstance(batch_windows, bool) or not isinstance(batch_windows, int) or batch_windows < 1
    ):
        raise MotionManifoldError(f"batch_windows must be an integer >= 1, got {batch_windows!r}")
    refs = [_matrix(f"sets[{k}]", s) for k, s in enumerate(sets)]
    for k, r in enumerate(refs):
        _same_device(f"sets[{k}]", r, "windows", windows)
        if r.shape[1] != dim:
            raise MotionManifoldError(f"sets[{k}] has {r.shape[1]} feature columns but windows have {dim}")

    device = windows.device
    n_sets = len(refs)
    sizes = torch.tensor([r.shape[0] for r in refs], device=device)
    with torch.no_grad():
        within = torch.stack([_offdiag_mean(_gauss(r, r, gamma)) for r in refs])  # (K,)
        stacked = torch.cat(refs)  # (N_total, D)
        # Row j of `onehot` marks the set frame j belongs to; frame sums @ onehot = per-set sums.
        owner = torch.repeat_interleave(torch.arange(n_sets, device=device), sizes)
        onehot = torch.nn.functional.one_hot(owner, n_sets).to(torch.float64)
        cross_norm = (length * sizes).to(torch.float64)  # L * n_k pairs per (window, set)

        if batch_windows is None:
            batch_windows = max(1, _BLOCK_ELEMENTS // (length * stacked.shape[0]))
        out = torch.empty(n_win, n_sets, dtype=torch.float64, device=device)
        for start in range(0, n_win, batch_windows):
            # The slice may be a strided view (overlapping sliding windows); only this batch is copied.
            w = windows[start : start + batch_windows].to(torch.float64)
            b = w.shape[0]
            self_term = _offdiag_mean(_gauss(w, w, gamma))  # (b,), the batched L x L kernels
            k_cross = _gauss(w.reshape(b * length, dim), stacked, gamma)  # (b L, N_total)
            per_frame = k_cross.view(b, length, -1).sum(1)  # (b, N_total)
            cross = (per_frame @ onehot) / cross_norm  # (b, K)
            out[start : start + b] = self_term[:, None] + within[None, :] - 2.0 * cross
    return out


def label_windows(windows: torch.Tensor, sets: Sequence[torch.Tensor], sigma: float) -> torch.Tensor:
    """The index of the reference set with the lowest MMD^2_u for each window: (W,) int64.

    This is the labelling of the paper's Section 3: a window of synthesized motion takes the label
    of the real trial it is closest to in distribution. Ties go to the lower index.
    """
    return mmd2_windows_vs_sets(windows, sets, sigma).argmin(dim=1)


def sliding_windows(frames: torch.Tensor, length: int, step: int = 1) -> torch.Tensor:
    """Windows of ``length`` consecutive frames every ``step`` frames: (N, D) -> (W, length, D).

    W = (N - length) // step + 1; window w is ``frames[w * step : w * step + length]`` and trailing
    frames that do not fill a window are left out. It is a view of ``frames`` (``unfold``, no copy),
    so overlapping windows cost no memory. Section 3.1 of the paper scores "every 40 frames" (length
    40; step 40 if read as disjoint clips), Section 3.2 length 10 with step 1.
    """
    if not isinstance(frames, torch.Tensor):
        raise MotionManifoldError(f"frames must be a torch.Tensor, got {type(frames).__name__}")
    if frames.dim() != 2:
        raise MotionManifoldError(
            f"frames must be a 2-D (frames, features) tensor, got shape {tuple(frames.shape)}"
        )
    _check_values("frames", frames)
    if isinstance(length, bool) or not isinstance(length, int) or length < 1:
        raise MotionManifoldError(f"length must be an integer >= 1, got {length!r}")
    if isinstance(step, bool) or not isinstance(step, int) or step < 1:
        raise MotionManifoldError(f"step must be an integer >= 1, got {step!r}")
    if length > frames.shape[0]:
        raise MotionManifoldError(f"length {length} is longer than frames ({frames.shape[0]} rows)")
    # unfold puts the window axis last, (W, D, length); the transpose is also a view.
    return frames.unfold(0, length, step).transpose(1, 2)
