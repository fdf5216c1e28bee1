"""The MMD measures of the paper's Section 3: the unbiased MMD^2 of Gretton et al. 2012, its batched
window-vs-trial form, the labelling by lowest MMD, the median-heuristic bandwidth and the windows."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
import torch
from scipy.spatial.distance import pdist

from motionmanifold.errors import MotionManifoldError
from motionmanifold.evaluation.mmd import (
    label_windows,
    median_bandwidth,
    mmd2_unbiased,
    mmd2_windows_vs_sets,
    sliding_windows,
)


def _gen(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def _randn(g: torch.Generator, *shape: int) -> torch.Tensor:
    return torch.randn(*shape, generator=g, dtype=torch.float64)


def _loop_mmd2(x: torch.Tensor, y: torch.Tensor, sigma: float) -> float:
    """Gretton et al. 2012 eq. 3 written out term by term with Python loops."""
    xs = x.tolist()
    ys = y.tolist()

    def k(a: list[float], b: list[float]) -> float:
        return math.exp(-sum((p - q) ** 2 for p, q in zip(a, b, strict=True)) / (2.0 * sigma**2))

    n, m = len(xs), len(ys)
    kxx = sum(k(xs[i], xs[j]) for i in range(n) for j in range(n) if i != j) / (n * (n - 1))
    kyy = sum(k(ys[i], ys[j]) for i in range(m) for j in range(m) if i != j) / (m * (m - 1))
    kxy = sum(k(a, b) for a in xs for b in ys) / (n * m)
    return kxx + kyy - 2.0 * kxy


def _biased_mmd2(x: torch.Tensor, y: torch.Tensor, sigma: float) -> float:
    """The biased V-statistic (diagonal terms kept), to show what leaving them out changes."""

    def km(a: torch.Tensor, b: torch.Tensor) -> float:
        return float(torch.exp(-(torch.cdist(a, b) ** 2) / (2 * sigma**2)).mean())

    return km(x, x) + km(y, y) - 2 * km(x, y)


@pytest.mark.parametrize(("n", "m", "sigma"), [(7, 5, 1.3), (2, 2, 0.7), (11, 3, 4.0)])
def test_mmd2_matches_double_loop(n: int, m: int, sigma: float) -> None:
    g = _gen(n * 100 + m)
    x = _randn(g, n, 4)
    y = _randn(g, m, 4) * 1.5 + 0.4
    got = mmd2_unbiased(x, y, sigma)
    assert got.dim() == 0 and got.dtype == torch.float64
    assert abs(float(got) - _loop_mmd2(x, y, sigma)) < 1e-10


def test_mmd2_is_unbiased_under_the_null_and_positive_for_a_shift() -> None:
    g = _gen(1)
    dim, n, m, sigma, draws = 3, 20, 25, 1.5, 60
    same = []
    biased = []
    shifted = []
    for _ in range(draws):
        x, y = _randn(g, n, dim), _randn(g, m, dim)
        same.append(float(mmd2_unbiased(x, y, sigma)))
        biased.append(_biased_mmd2(x, y, sigma))
        shifted.append(float(mmd2_unbiased(x, _randn(g, m, dim) + 1.0, sigma)))
    same_a, shifted_a = np.array(same), np.array(shifted)
    sem = same_a.std(ddof=1) / math.sqrt(draws)
    # Zero in expectation: the mean over draws is within 3 standard errors of 0, and single draws
    # do go negative (a biased estimate never would).
    assert abs(same_a.mean()) < 3 * sem
    assert (same_a < 0).any()
    # The V-statistic on the same draws is biased upwards by many standard errors.
    assert np.mean(biased) > same_a.mean() + 8 * sem
    # A unit shift of the mean is clearly detected: every shifted draw is positive and their mean is
    # many null standard deviations above 0.
    assert shifted_a.min() > 0
    assert shifted_a.mean() > 5 * same_a.std(ddof=1)


def test_mmd2_is_symmetric_and_ignores_row_order() -> None:
    g = _gen(2)
    x, y = _randn(g, 9, 5), _randn(g, 14, 5) + 0.3
    a, b = mmd2_unbiased(x, y, 2.0), mmd2_unbiased(y, x, 2.0)
    assert abs(float(a) - float(b)) < 1e-13
    # Row order is irrelevant to a two-sample statistic.
    perm = torch.randperm(14, generator=g)
    assert abs(float(mmd2_unbiased(x, y[perm], 2.0)) - float(a)) < 1e-13


def test_mmd2_casts_to_float64_on_the_input_device() -> None:
    g = _gen(3)
    x, y = _randn(g, 6, 3), _randn(g, 8, 3)
    got = mmd2_unbiased(x.float(), y.float(), 1.0)
    assert got.dtype == torch.float64 and got.device == x.device
    ref = mmd2_unbiased(x.float().double(), y.float().double(), 1.0)
    assert float(got) == pytest.approx(float(ref), abs=1e-14)


@pytest.mark.parametrize("batch_windows", [None, 1, 2, 5])
def test_windows_vs_sets_equals_pairwise_calls(batch_windows: int | None) -> None:
    g = _gen(4)
    windows = _randn(g, 7, 5, 3)
    sets = [_randn(g, 4, 3), _randn(g, 9, 3) + 0.5, _randn(g, 6, 3) * 2.0]
    got = mmd2_windows_vs_sets(windows, sets, 1.7, batch_windows=batch_windows)
    assert got.shape == (7, 3) and got.dtype == torch.float64
    want = torch.tensor(
        [[float(mmd2_unbiased(w, s, 1.7)) for s in sets] for w in windows], dtype=torch.float64
    )
    assert torch.allclose(got, want, rtol=0, atol=1e-12)


def test_windows_vs_sets_accepts_a_strided_view() -> None:
    g = _gen(5)
    frames = _randn(g, 30, 4)
    sets = [_randn(g, 10, 4), _randn(g, 12, 4)]
    view = sliding_windows(frames, 6, 2)
    got = mmd2_windows_vs_sets(view, sets, 1.0, batch_windows=3)
    want = mmd2_windows_vs_sets(view.contiguous(), sets, 1.0)
    assert torch.allclose(got, want, rtol=0, atol=1e-13)


def test_label_windows_recovers_the_generating_cluster() -> None:
    g = _gen(6)
    dim = 5
    centres = torch.zeros(3, dim, dtype=torch.float64)
    centres[1, 0] = 4.0
    centres[2, 1] = 4.0
    sets = [_randn(g, size, dim) + centres[k] for k, size in enumerate((30, 45, 60))]
    truth = torch.tensor([0, 2, 1, 1, 0, 2, 2, 0, 1, 2, 0, 1])
    windows = _randn(g, len(truth), 10, dim) + centres[truth][:, None, :]
    sigma = median_bandwidth(torch.cat(sets))
    labels = label_windows(windows, sets, sigma)
    assert labels.dtype == torch.int64 and labels.shape == truth.shape
    assert torch.equal(labels, truth)


@pytest.mark.parametrize("n", [6, 20])  # 15 pairs (odd: the middle one) and 190 (even: the mean of two)
def test_median_bandwidth_equals_numpy_median_of_pdist(n: int) -> None:
    g = _gen(7)
    ref = _randn(g, n, 4) * torch.tensor([1.0, 2.0, 0.5, 3.0], dtype=torch.float64)
    assert median_bandwidth(ref) == pytest.approx(float(np.median(pdist(ref.numpy()))), rel=1e-12)


def test_median_bandwidth_subsamples_evenly_and_deterministically() -> None:
    g = _gen(8)
    n, rows = 501, 40
    ref = _randn(g, n, 3)
    ref[::2] += 3.0  # alternate rows differ, so which rows are taken changes the median
    a = median_bandwidth(ref, max_rows=rows)
    assert a == median_bandwidth(ref, max_rows=rows) == median_bandwidth(ref.clone(), max_rows=rows)
    # The documented rows: i * (N - 1) // (max_rows - 1), first and last included.
    idx = np.arange(rows) * (n - 1) // (rows - 1)
    assert idx[0] == 0 and idx[-1] == n - 1 and len(np.unique(idx)) == rows
    assert a == pytest.approx(float(np.median(pdist(ref.numpy()[idx]))), rel=1e-12)
    # max_rows >= N takes every row.
    assert median_bandwidth(ref, max_rows=n) == pytest.approx(float(np.median(pdist(ref.numpy()))), rel=1e-12)


@pytest.mark.parametrize(("n", "length", "step"), [(10, 3, 1), (10, 3, 4), (12, 4, 4), (5, 5, 2), (7, 1, 3)])
def test_sliding_windows_count_content_and_view(n: int, length: int, step: int) -> None:
    frames = torch.arange(n * 2, dtype=torch.float64).reshape(n, 2)
    win = sliding_windows(frames, length, step)
    count = (n - length) // step + 1
    assert win.shape == (count, length, 2)
    for w in range(count):
        assert torch.equal(win[w], frames[w * step : w * step + length])
    # A view: writing through the frames shows in the windows.
    frames[0, 0] = -1.0
    assert win[0, 0, 0] == -1.0


def _ok() -> tuple[torch.Tensor, torch.Tensor]:
    g = _gen(9)
    return _randn(g, 5, 3), _randn(g, 4, 3)


X, Y = _ok()
W = torch.zeros(2, 4, 3, dtype=torch.float64)
NAN = X.clone()
NAN[1, 2] = float("nan")
INF = X.clone()
INF[0, 0] = float("inf")

ERROR_CASES: list[tuple[str, Callable[[], object], str]] = [
    ("x 1-D", lambda: mmd2_unbiased(X[0], Y, 1.0), "x must be a 2-D"),
    ("y 3-D", lambda: mmd2_unbiased(X, Y[None], 1.0), "y must be a 2-D"),
    ("x not a tensor", lambda: mmd2_unbiased(X.numpy(), Y, 1.0), "x must be a torch.Tensor"),  # type: ignore[arg-type]
    ("D mismatch", lambda: mmd2_unbiased(X, Y[:, :2], 1.0), "y has 2 feature columns"),
    ("x one row", lambda: mmd2_unbiased(X[:1], Y, 1.0), "x needs at least 2 rows"),
    ("y one row", lambda: mmd2_unbiased(X, Y[:1], 1.0), "y needs at least 2 rows"),
    ("x NaN", lambda: mmd2_unbiased(NAN, Y, 1.0), "x holds non-finite"),
    ("y inf", lambda: mmd2_unbiased(X, INF, 1.0), "y holds non-finite"),
    ("x bool", lambda: mmd2_unbiased(X > 0, Y, 1.0), "x must hold real numbers"),
    ("sigma 0", lambda: mmd2_unbiased(X, Y, 0.0), "sigma must be a finite number > 0"),
    ("sigma < 0", lambda: mmd2_unbiased(X, Y, -1.0), "sigma must be a finite number > 0"),
    ("sigma NaN", lambda: mmd2_unbiased(X, Y, float("nan")), "sigma must be a finite number > 0"),
    ("sigma inf", lambda: mmd2_unbiased(X, Y, float("inf")), "sigma must be a finite number > 0"),
    ("windows 2-D", lambda: mmd2_windows_vs_sets(X, [Y], 1.0), "windows must be a 3-D"),
    ("windows 1 frame", lambda: mmd2_windows_vs_sets(W[:, :1], [Y], 1.0), "windows needs at least 2 frames"),
    ("no windows", lambda: mmd2_windows_vs_sets(W[:0], [Y], 1.0), "windows holds no window"),
    ("windows NaN", lambda: mmd2_windows_vs_sets(NAN[None], [Y], 1.0), "windows holds non-finite"),
    ("no sets", lambda: mmd2_windows_vs_sets(W, [], 1.0), "sets must be a non-empty sequence"),
    (
        "set D mismatch",
        lambda: mmd2_windows_vs_sets(W, [Y, X[:, :2]], 1.0),
        r"sets\[1\] has 2 feature columns",
    ),
    ("set one row", lambda: mmd2_windows_vs_sets(W, [Y[:1]], 1.0), r"sets\[0\] needs at least 2 rows"),
    ("set 1-D", lambda: mmd2_windows_vs_sets(W, [Y[0]], 1.0), r"sets\[0\] must be a 2-D"),
    ("set inf", lambda: mmd2_windows_vs_sets(W, [Y, INF], 1.0), r"sets\[1\] holds non-finite"),
    ("windows sigma 0", lambda: mmd2_windows_vs_sets(W, [Y], 0.0), "sigma must be"),
    ("batch 0", lambda: mmd2_windows_vs_sets(W, [Y], 1.0, batch_windows=0), "batch_windows must be"),
    ("label sigma < 0", lambda: label_windows(W, [Y], -2.0), "sigma must be"),
    ("label D mismatch", lambda: label_windows(W[..., :2], [Y], 1.0), r"sets\[0\] has 3 feature columns"),
    ("reference 1-D", lambda: median_bandwidth(X[0]), "reference must be a 2-D"),
    ("reference one row", lambda: median_bandwidth(X[:1]), "reference needs at least 2 rows"),
    ("reference NaN", lambda: median_bandwidth(NAN), "reference holds non-finite"),
    (
        "reference identical rows",
        lambda: median_bandwidth(torch.ones(5, 3)),
        "reference: the median distance",
    ),
    ("max_rows 1", lambda: median_bandwidth(X, max_rows=1), "max_rows must be"),
    ("frames 3-D", lambda: sliding_windows(W, 2), "frames must be a 2-D"),
    ("frames NaN", lambda: sliding_windows(NAN, 2), "frames holds non-finite"),
    ("length 0", lambda: sliding_windows(X, 0), "length must be"),
    ("length > N", lambda: sliding_windows(X, 6), "length 6 is longer than frames"),
    ("step 0", lambda: sliding_windows(X, 2, 0), "step must be"),
]


@pytest.mark.parametrize(("call", "message"), [c[1:] for c in ERROR_CASES], ids=[c[0] for c in ERROR_CASES])
def test_bad_input_raises_motionmanifold_error(call: Callable[[], object], message: str) -> None:
    with pytest.raises(MotionManifoldError, match=message) as info:
        call()
    assert "\n" not in str(info.value)
