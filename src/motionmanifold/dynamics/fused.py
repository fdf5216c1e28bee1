"""The streaming step for one or a few characters on a CPU, compiled: StreamingDYN's step and the
decoder's pose mean as three numba kernels over preallocated NumPy arrays, the same function as
:class:`.streaming.StreamingDYN` (to float32 rounding; ``tests/dynamics/test_fused.py``).

Why: at one character a torch step is ~90 small operators of 3-5 µs each (dispatch, not
arithmetic; a step is ~1 M multiply-adds), so it runs ~600-1,000 frames/s whatever the arithmetic
costs. Here a step is three calls, the loops are compiled, and no temporary is allocated per
operator. What is left is arithmetic and the weights' memory traffic: 4.8 MB a step for subject
07 (3.2 MB of it the exact decoder), more than a core's L2 cache. ``benchmarks/bench_controller.py``
measures both steps side by side, and that floor.

- The matrix products run as plain loops for up to ``SMALL_BATCH`` rows (a BLAS call costs more
  than a 1 x 128 by 128 x 384 product) and as BLAS beyond; both are tested. BLAS's threads then
  compete with torch's for the cores, so the controller keeps to the loops.
- exp (the gates' sigmoid and tanh, the kernel's exp) is computed here by range reduction and a
  degree-13 polynomial in float64, within an ulp of libm's. The reason is speed: compiled libm
  calls are not vectorised, and they took half the step (exp of 2,179 values: 6 µs against 10).
- Gates are computed in float64 from float32 inputs and stored as float32. Torch computes them in
  float32; the two agree to about 1e-7.
- For up to ``SMALL_BATCH`` characters the decoder sums only the training points whose kernel value
  exceeds a cutoff, set so that the skipped ones change a pose by at most ``POSE_CUTOFF``: that
  halves its memory traffic on subject 07.

Beyond 16 characters torch's own step is faster (its elementwise work runs on every core, these
loops on one), so :class:`~motionmanifold.control.controller.Controller` uses this step only up to
``FUSED_BATCH`` characters and only on a CPU.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch

from ..errors import MotionManifoldError
from ..jit import HAVE_NUMBA, jit
from .streaming import StreamingDYN

SMALL_BATCH = 16  # rows up to which a product is a plain loop rather than a BLAS call
POSE_CUTOFF = 1e-9  # the largest pose change the decoder's skipped kernel values may make
FUSED_BATCH = 16  # characters up to which the controller takes this step (bench_controller.py)

_LOG2E = 1.4426950408889634
_LN2_HI = 6.93147180369123816490e-01  # ln 2 split so that k * LN2_HI is exact for |k| < 2^20
_LN2_LO = 1.90821492927058770002e-10
# adding 1.5 * 2^52 rounds to an integer, which lands in the low bits of the sum's mantissa: k
# without a float-to-int conversion (which does not vectorise)
_ROUND = 6755399441055744.0
_ROUND_BITS = int(np.float64(_ROUND).view(np.int64))
# 1 / j! for j = 13 .. 0: Horner's rule from the highest power
_EXP_COEFFS = tuple(1.0 / math.factorial(j) for j in range(13, -1, -1))


@jit
def _exp_inplace(v: np.ndarray) -> None:  # pragma: no cover - compiled
    """exp of a 1-D float64 array in place, for arguments in [-708, 709] (clamped there), within
    one unit in the last place (tests/dynamics/test_fused.py)."""
    n = v.shape[0]
    t = np.empty(n)
    for i in range(n):
        x = min(max(v[i], -708.0), 709.0)
        ti = x * _LOG2E + _ROUND
        t[i] = ti
        k = ti - _ROUND  # round(x / ln 2), exactly
        r = (x - k * _LN2_HI) - k * _LN2_LO  # |r| <= ln2 / 2: the series' error is below 1e-17
        p = _EXP_COEFFS[0]
        for c in _EXP_COEFFS[1:]:  # Horner's rule, unrolled by the compiler
            p = p * r + c
        v[i] = p
    bits = t.view(np.int64)
    for i in range(n):
        bits[i] = (bits[i] - _ROUND_BITS + 1023) << 52  # 2^k, built in the exponent bits
    for i in range(n):
        v[i] *= t[i]


@jit
def _accumulate(
    row: np.ndarray, a: np.ndarray, w: np.ndarray, rows: np.ndarray, m: int
) -> None:  # pragma: no cover
    """row += sum over the first m indices i in rows of a[i] * w[i], four rows of w at a time
    (one pass over row per four instead of per one)."""
    N = row.shape[0]
    q = m - m % 4
    for s in range(0, q, 4):
        i0, i1, i2, i3 = rows[s], rows[s + 1], rows[s + 2], rows[s + 3]
        a0, a1, a2, a3 = a[i0], a[i1], a[i2], a[i3]
        w0, w1, w2, w3 = w[i0], w[i1], w[i2], w[i3]
        for j in range(N):
            row[j] += a0 * w0[j] + a1 * w1[j] + a2 * w2[j] + a3 * w3[j]
    for s in range(q, m):
        i = rows[s]
        ai, wi = a[i], w[i]
        for j in range(N):
            row[j] += ai * wi[j]


@jit
def _matmul(a: np.ndarray, w: np.ndarray, out: np.ndarray, small: int) -> None:  # pragma: no cover
    """out = a @ w for a (B, K), w (K, N) C-contiguous; plain loops for B <= small, else BLAS."""
    if a.shape[0] > small:
        out[:] = np.dot(a, w)
        return
    rows = np.arange(w.shape[0])
    for b in range(a.shape[0]):
        out[b] = 0.0
        _accumulate(out[b], a[b], w, rows, w.shape[0])


@jit
def _relu_of_two(  # pragma: no cover - compiled
    a: np.ndarray, wa: np.ndarray, c: np.ndarray, wc: np.ndarray, bias: np.ndarray, small: int
) -> np.ndarray:
    """relu((a @ wa + bias) + c @ wc), summed in torch's addmm order: a Linear over a
    concatenation [a, c] (Omega's first layer, f_join's after the folds of streaming.py)."""
    out = np.empty((a.shape[0], wa.shape[1]), np.float32)
    other = np.empty((a.shape[0], wa.shape[1]), np.float32)
    _matmul(a, wa, out, small)
    _matmul(c, wc, other, small)
    for b in range(a.shape[0]):
        for j in range(out.shape[1]):
            out[b, j] = max(np.float32(out[b, j] + bias[j]) + other[b, j], np.float32(0.0))
    return out


@jit
def _gru_cell(  # pragma: no cover - compiled
    inp: np.ndarray,
    h: np.ndarray,
    w_ih: np.ndarray,
    w_hh: np.ndarray,
    b_ih: np.ndarray,
    b_hh: np.ndarray,
    out: np.ndarray,
    small: int,
) -> None:
    """One GRU layer's step (torch.gru_cell's equations), weights transposed (in, 3H), (H, 3H)."""
    B, H = h.shape
    gi = np.empty((B, 3 * H), np.float32)
    gh = np.empty((B, 3 * H), np.float32)
    _matmul(inp, w_ih, gi, small)
    _matmul(h, w_hh, gh, small)
    rz = np.empty((B, 2 * H))
    n_in = np.empty((B, H))
    hn = np.empty((B, H))
    for b in range(B):
        for j in range(2 * H):
            rz[b, j] = np.float64(gi[b, j]) + b_ih[j] + gh[b, j] + b_hh[j]
        for j in range(H):
            n_in[b, j] = np.float64(gi[b, 2 * H + j]) + b_ih[2 * H + j]
            hn[b, j] = np.float64(gh[b, 2 * H + j]) + b_hh[2 * H + j]
    _gates(rz, n_in, hn, h, out)


@jit
def _gates(  # pragma: no cover - compiled
    rz: np.ndarray, n_in: np.ndarray, hn: np.ndarray, h: np.ndarray, out: np.ndarray
) -> None:
    """A GRU's gates from its pre-activations (M rows): r, z = sigmoid(rz) (M, 2H), the candidate
    tanh(n_in + r * hn) and out = cand + z (h - cand), in float64 (exp of both r and z in one call)."""
    M, H = h.shape
    e = np.empty(M * 2 * H)
    for m in range(M):
        for j in range(2 * H):
            e[m * 2 * H + j] = -rz[m, j]
    _exp_inplace(e)
    y = np.empty(M * H)
    for m in range(M):
        for j in range(H):
            r = 1.0 / (1.0 + e[m * 2 * H + j])
            y[m * H + j] = 2.0 * (n_in[m, j] + r * hn[m, j])
    _exp_inplace(y)
    for m in range(M):
        for j in range(H):
            z = 1.0 / (1.0 + e[m * 2 * H + H + j])
            c = 1.0 - 2.0 / (1.0 + y[m * H + j])  # tanh
            out[m, j] = c + z * (np.float64(h[m, j]) - c)


@jit
def _advance(  # pragma: no cover - compiled
    x: np.ndarray,
    e: np.ndarray,
    h: np.ndarray,
    window: np.ndarray,
    w_psi: np.ndarray,
    phi0: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    phi1: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    omega: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    scale: float,
    attend: bool,
    delta: bool,
    small: int,
    x_out: np.ndarray,
    h_out: np.ndarray,
) -> None:
    """StreamingDYN.keys and .advance: Psi over the window (n, B, 2, 4H') of input projections,
    Phi's two layers from h (2, B, H), Omega -> X_{t+1} into x_out, Phi's state into h_out."""
    n, B = window.shape[0], window.shape[1]
    hh = w_psi.shape[1]
    outs = np.empty((n, 2, B, hh), np.float32)  # [t, 0]: forward at t; [t, 1]: reverse's t-th step
    g = np.empty((B, 3 * hh), np.float32)
    # both directions' rows (2B) of each recurrence step, gated in one call
    rz = np.empty((2 * B, 2 * hh))
    n_in = np.empty((2 * B, hh))
    hn = np.empty((2 * B, hh))
    hp = np.zeros((2 * B, hh), np.float32)
    step = np.empty((2 * B, hh), np.float32)
    for t in range(n):
        for dr in range(2):
            src = t if dr == 0 else n - 1 - t
            _matmul(hp[dr * B : (dr + 1) * B], w_psi[dr], g, small)
            for b in range(B):
                m = dr * B + b
                for j in range(2 * hh):
                    rz[m, j] = np.float64(window[src, b, dr, j]) + g[b, j]
                for j in range(hh):
                    n_in[m, j] = window[src, b, dr, 3 * hh + j]
                    hn[m, j] = np.float64(window[src, b, dr, 2 * hh + j]) + g[b, 2 * hh + j]
        _gates(rz, n_in, hn, hp, step)
        hp[:] = step
        for dr in range(2):
            outs[t, dr] = step[dr * B : (dr + 1) * B]
    _gru_cell(e, h[0], phi0[0], phi0[1], phi0[2], phi0[3], h_out[0], small)
    _gru_cell(h_out[0], h[1], phi1[0], phi1[1], phi1[2], phi1[3], h_out[1], small)
    q = h_out[1]
    H = 2 * hh
    q_atn = np.zeros((B, H), np.float32)
    s = np.empty(n)
    for b in range(B):
        # the key at position p is [forward at p, reverse at n - 1 - p] (StreamingDYN.positions)
        for p in range(n):
            acc = 0.0
            for j in range(hh):
                acc += (
                    np.float64(q[b, j]) * outs[p, 0, b, j]
                    + np.float64(q[b, hh + j]) * outs[n - 1 - p, 1, b, j]
                )
            s[p] = acc * scale if attend else 0.0
        top = s.max()
        for p in range(n):
            s[p] = math.exp(s[p] - top)
        total = s.sum()
        for p in range(n):
            w = s[p] / total
            for j in range(hh):
                q_atn[b, j] += w * outs[p, 0, b, j]
                q_atn[b, hh + j] += w * outs[n - 1 - p, 1, b, j]
    w_oa, w_oq, b_o1, w_o2, b_o2 = omega
    hid = _relu_of_two(q_atn, w_oa, q, w_oq, b_o1, small)
    _matmul(hid, w_o2, x_out, small)
    for b in range(B):
        for j in range(x_out.shape[1]):
            v = x_out[b, j] + b_o2[j]
            x_out[b, j] = x[b, j] + v if delta else v


@jit
def _decode_kernel(  # pragma: no cover - compiled
    x: np.ndarray,
    lengthscales: np.ndarray,
    points: np.ndarray,
    weights: np.ndarray,
    bias: np.ndarray,
    underflow: float,
    cutoff: float,
    small: int,
    pose: np.ndarray,
) -> None:
    """The GP pose mean (GPDecoder.decode_mean) of x (B, d) float32 into pose (B, D). The kernel's
    arguments are in the decoder's dtype (as torch computes them); for up to ``small`` characters
    the kernel and the sum over the training points are float64 whatever that dtype (a float32
    copy then saves memory traffic, and its sum does not lose digits to cancellation: the weights
    K^-1 Y are large), beyond in the decoder's dtype through BLAS."""
    B, d = x.shape
    N = points.shape[1]
    dt = weights.dtype
    aug = np.empty((B, d + 2), dt)
    for b in range(B):
        sq = 0.0
        for j in range(d):
            a = x[b, j] / lengthscales[j]
            aug[b, j] = a
            sq += np.float64(aug[b, j]) * aug[b, j]
        aug[b, d] = -0.5 * sq
        aug[b, d + 1] = 1.0
    logk = np.empty((B, N), dt)
    _matmul(aug, points, logk, small)
    k = np.empty(B * N)
    for b in range(B):
        for i in range(N):
            k[b * N + i] = logk[b, i]
    _exp_inplace(k)
    for b in range(B):
        for i in range(N):
            if not logk[b, i] > underflow:
                k[b * N + i] = 0.0
    mean = np.empty((B, weights.shape[1]))
    if B > small:
        kd = np.empty((B, N), dt)
        for b in range(B):
            for i in range(N):
                kd[b, i] = k[b * N + i]
        mean[:] = np.dot(kd, weights)
    else:
        # only the training points whose kernel value exceeds the cutoff: the rest change the
        # pose by less than cutoff * max_j sum_i |W_ij| (FusedStep sets that bound to 1e-9)
        rows = np.empty(N, np.int64)
        for b in range(B):
            m = 0
            for i in range(N):
                if k[b * N + i] > cutoff:
                    rows[m] = i
                    m += 1
            mean[b] = 0.0
            _accumulate(mean[b], k[b * N : (b + 1) * N], weights, rows, m)
    for b in range(B):
        for j in range(mean.shape[1]):
            pose[b, j] = mean[b, j] + bias[j]


@jit
def _decode_linear(  # pragma: no cover - compiled
    x: np.ndarray, loadings: np.ndarray, mean: np.ndarray, small: int, pose: np.ndarray
) -> None:
    """PCA's decoder (LinearDecoder): pose = mean + x W, in W's dtype."""
    xd = np.empty(x.shape, loadings.dtype)
    xd[:] = x
    out = np.empty((x.shape[0], loadings.shape[1]), loadings.dtype)
    _matmul(xd, loadings, out, small)
    for b in range(x.shape[0]):
        for j in range(out.shape[1]):
            pose[b, j] = out[b, j] + mean[j]


@jit
def _embed(  # pragma: no cover - compiled
    x: np.ndarray,
    pose: np.ndarray,
    theta: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    w_out: np.ndarray,
    b_out: np.ndarray,
    small: int,
    out: np.ndarray,
) -> None:
    """StreamingDYN.embed: Theta of (x, pose) and Psi's input projections, (B, E + 8H') into out."""
    wx1, bx1, wy1, by1, wja, wjb, bj = theta
    B = x.shape[0]
    hx = np.empty((B, wx1.shape[1]), np.float32)
    hy = np.empty((B, wy1.shape[1]), np.float32)
    _matmul(x, wx1, hx, small)
    _matmul(pose, wy1, hy, small)
    for b in range(B):
        for j in range(hx.shape[1]):
            hx[b, j] = max(hx[b, j] + bx1[j], np.float32(0.0))
        for j in range(hy.shape[1]):
            hy[b, j] = max(hy[b, j] + by1[j], np.float32(0.0))
    join = _relu_of_two(hx, wja, hy, wjb, bj, small)
    _matmul(join, w_out, out, small)
    for b in range(B):
        for j in range(out.shape[1]):
            out[b, j] += b_out[j]


def _np(t: torch.Tensor, dtype: Any = np.float32) -> np.ndarray:
    return np.ascontiguousarray(t.detach().cpu().numpy(), dtype=dtype)


class FusedStep:
    """StreamingDYN's step (advance, optional pull, decode, embed) as compiled kernels on NumPy
    arrays. Raises MotionManifoldError where it cannot run: numba missing, a device other than
    the CPU, or a decoder it does not know (the controller then steps with torch)."""

    def __init__(self, net: StreamingDYN, small: int = SMALL_BATCH) -> None:
        from ..manifold.decoder import GPDecoder  # a lower package: the data flow allows it
        from .latent import LinearDecoder

        if not HAVE_NUMBA:
            raise MotionManifoldError("the fused step needs numba, which is not installed")
        if net.w_hh.device.type != "cpu":
            raise MotionManifoldError(f"the fused step runs on the CPU, the network is on {net.w_hh.device}")
        self.n, self.small = net.n, small
        self.psi = _np(net.w_hh)
        self.phi = tuple(
            (_np(w_ih.T), _np(w_hh.T), _np(b_ih), _np(b_hh)) for w_ih, w_hh, b_ih, b_hh in net.phi
        )
        if len(self.phi) != 2:
            raise MotionManifoldError(f"the fused step has two Phi layers, the network {len(self.phi)}")
        self.omega = tuple(_np(t) for t in (net.w_oa, net.w_oq, net.b_o1, net.w_o2, net.b_o2))
        self.theta = tuple(_np(t) for t in (net.wx1, net.bx1, net.wy1, net.by1, net.wja, net.wjb, net.bj))
        self.w_out, self.b_out = _np(net.wout), _np(net.bout)
        self.scale, self.attend, self.delta = float(net.scale), bool(net.attend), bool(net.predict_delta)
        self.embed_dim, self.psi_width = net.embed_dim, net.psi_width
        dec = net.decoder
        self.cutoff = 0.0
        self._decode: Any
        if isinstance(dec, GPDecoder):
            points, weights, bias = dec.mean_terms()
            dt = np.float64 if weights.dtype == torch.float64 else np.float32
            ls = _np(dec.params.lengthscales, dt)
            w = _np(weights, dt)
            # kernel values below the cutoff are skipped (few characters only): a pose error of at
            # most POSE_CUTOFF standardized units, where float64's own rounding of the full sum is
            # ~1e-11 (Y has std 0.5); 40-60% of the training points remain for subject 07
            self.cutoff = POSE_CUTOFF / max(float(np.abs(w).sum(axis=0).max()), 1e-300)
            args = (ls, _np(points, dt), w, _np(bias, dt), math.log(np.finfo(dt).tiny), self.cutoff)
            self._decode = lambda x, pose: _decode_kernel(x, *args, self.small, pose)
        elif isinstance(dec, LinearDecoder):
            dt = np.float64 if dec.W.dtype == torch.float64 else np.float32
            lin = (_np(dec.W, dt), _np(dec.mean, dt))
            self._decode = lambda x, pose: _decode_linear(x, *lin, self.small, pose)
        else:
            raise MotionManifoldError(f"the fused step does not know the decoder {type(dec).__name__}")
        self.pose_dim = int(self.theta[2].shape[0])
        arrays = [self.psi, *sum(self.phi, ()), *self.omega, *self.theta, self.w_out, self.b_out]
        # what one step reads (the memory-traffic floor of a step for one character)
        self.network_bytes = sum(a.nbytes for a in arrays)
        decoder_arrays = args[:4] if isinstance(dec, GPDecoder) else lin
        self.decoder_bytes = sum(a.nbytes for a in decoder_arrays if isinstance(a, np.ndarray))

    def project(self, states: np.ndarray) -> np.ndarray:
        """StreamingDYN.embed_window: Psi input projections (M, 2, 4H') of latent states (M, d),
        their poses decoded here (what a control window of blended states needs every step)."""
        states = np.ascontiguousarray(states, dtype=np.float32)
        pose = np.empty((states.shape[0], self.pose_dim), np.float32)
        self._decode(states, pose)
        out = np.empty((states.shape[0], self.w_out.shape[1]), np.float32)
        _embed(states, pose, self.theta, self.w_out, self.b_out, self.small, out)
        return out[:, self.embed_dim :].reshape(states.shape[0], 2, 4 * self.psi_width)

    def step(
        self,
        x: np.ndarray,
        e: np.ndarray,
        h: np.ndarray,
        window: np.ndarray,
        goal: np.ndarray | None = None,
        gain: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """x (B, d), its embedding e (B, E), Phi's state h (2, B, H), Psi's input projections of
        the control window (n, B, 2, 4H'), oldest first, and optionally the pull (goals (B, d),
        gains (B, 1)) -> X_{t+1}, Phi's state, pose, embedding, projections (new arrays, float32)."""
        # one layout for every call: a strided view would compile the kernels again
        x, e, h, window = (np.ascontiguousarray(a, dtype=np.float32) for a in (x, e, h, window))
        B, d = x.shape
        x_out = np.empty((B, d), np.float32)
        h_out = np.empty_like(h)
        _advance(
            x, e, h, window, self.psi, self.phi[0], self.phi[1], self.omega, self.scale,
            self.attend, self.delta, self.small, x_out, h_out,
        )  # fmt: skip
        if goal is not None and gain is not None:
            # torch's lerp, whose rounding (two formulas either side of 0.5) the controller's is
            pulled = torch.lerp(torch.from_numpy(x_out), torch.from_numpy(goal), torch.from_numpy(gain))
            x_out = pulled.numpy()
        pose = np.empty((B, self.pose_dim), np.float32)
        self._decode(x_out, pose)
        out = np.empty((B, self.w_out.shape[1]), np.float32)
        _embed(x_out, pose, self.theta, self.w_out, self.b_out, self.small, out)
        E = self.embed_dim
        return x_out, h_out, pose, out[:, :E], out[:, E:].reshape(B, 2, 4 * self.psi_width)
