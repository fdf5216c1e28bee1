"""Streaming controller speed: frames per second for one character, how many characters a batched
controller steps at 60 Hz, how far that is from the machine's matmul limit, and the options
measured and not kept.

    python benchmarks/bench_controller.py RUN [--variant full] [--recipe paper] [--steps 2000]
        [--batches 1 100 1000 2000] [--compile] [--sparse 256 1024] [--long 10000]

RUN holds a fitted manifold and a trained DYN. Every step is a full Algorithm-1 step under default
control: Psi over the n control states (the character's own, from cached input projections), Phi,
Omega, the GP decoder's pose mean of the new state, and Theta of it. Printed:

1. the machine's measured matmul rate (float32 and float64), and the multiply-adds of one step per
   character, layer by layer: the roofline is their time at that rate;
2. ms per step of the controller's torch step and of its fused step (dynamics/fused.py, numba;
   up to --fused-max characters) side by side, then frames/s and multiples of real time (60 Hz)
   of what the controller takes at that size (the fused step up to FUSED_BATCH), with the float64
   GP decoder (the default) and its float32 copy, and the roofline's share;
3. side by side in the same run: the network's own step (``DYN.step``: nn.GRU for Psi and Phi,
   Theta of all n control states at every step), which is what the controller computes;
4. where the GP decoder's W has rank factors (GPDecoder.rank_factors: the pose features' columns
   are linearly dependent), the torch step with them and with W itself, side by side;
5. ``--compile``: the controller's step through ``torch.compile`` (inductor, C++ wrapper); needs a
   C++ compiler and ~15 s per batch size to compile;
6. ``--sparse M ...``: a sparse (DTC) decoder of M inducing points picked from the training latents
   (farthest-point, in lengthscale units), with the fitted kernel: its pose error against the exact
   decoder and its step time;
7. a profile of the operators, and one ``--long``-frame synthesis from every trial.
"""

from __future__ import annotations

import argparse
import copy
import math
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from torch.profiler import ProfilerActivity, profile

from motionmanifold.control.context import SynthesisContext
from motionmanifold.control.controller import Controller
from motionmanifold.control.schedule import Start
from motionmanifold.control.synthesis import SynthesisConfig, synthesize, to_motion
from motionmanifold.dynamics.fused import FUSED_BATCH
from motionmanifold.dynamics.latent import PoseDecoder, decoder_in
from motionmanifold.dynamics.network import DYN
from motionmanifold.dynamics.rollout import autoregress
from motionmanifold.dynamics.run import load_trained
from motionmanifold.dynamics.streaming import StreamingDYN
from motionmanifold.manifold.decoder import GPDecoder
from motionmanifold.manifold.gplvm import make_decoder

DEVICE = torch.device("cpu")  # set by --device
DECODER_MACS = "decoder mean (kernel, then k W or k L R)"


def _sync() -> None:
    if DEVICE.type == "cuda":
        torch.cuda.synchronize()  # a GPU runs asynchronously: time what it did, not what was queued


def per_step(step: Callable[[], object], steps: int) -> float:
    for _ in range(5):
        step()
    _sync()
    t0 = time.perf_counter()
    for _ in range(steps):
        step()
    _sync()
    return (time.perf_counter() - t0) / steps


def matmul_rate(dtype: torch.dtype, m: int = 1000, k: int = 2048, n: int = 512) -> float:
    """GFLOP/s of one (m x k) @ (k x n) product, best of a few."""
    a, b = torch.randn(m, k, dtype=dtype, device=DEVICE), torch.randn(k, n, dtype=dtype, device=DEVICE)
    best = min(per_step(lambda: a @ b, 10) for _ in range(3))
    return 2.0 * m * k * n / best / 1e9


def read_rate(nbytes: int) -> float:
    """GB/s of summing an array of ``nbytes`` over and over (it stays in the cache that holds it)."""
    a = np.ones(max(nbytes // 8, 1))
    best = min(per_step(a.sum, 50) for _ in range(3))
    return nbytes / best / 1e9


def step_macs(model: DYN, decoder: PoseDecoder, d: int, D: int) -> dict[str, int]:
    """Multiply-adds of one controller step for one character, by part."""
    c = model.cfg
    H, E, M, n, h2 = c.hidden, c.embed, c.mlp_hidden, c.n_control, c.hidden // 2
    N = int(decoder.Z.shape[0]) if isinstance(decoder, GPDecoder) else d
    # a batch's pose mean runs through W's rank factors where it has them (GPDecoder.rank_factors)
    factors = decoder.rank_factors() if isinstance(decoder, GPDecoder) else None
    mean = N * D if factors is None else (N + D) * int(factors[0].shape[1])
    return {
        "Psi recurrence (n steps x 2 directions)": n * 2 * h2 * 3 * h2,
        "Phi (2 GRU layers)": 3 * H * (E + H) + 3 * H * (H + H),
        "Omega (attention + f_m)": 2 * n * H + 2 * H * M + M * d,
        DECODER_MACS: N * d + mean,
        "Theta of the new state + Psi/Phi input projections": d * M + D * M + 2 * M * M + M * (E + 6 * h2),
    }


def sparse_decoder(decoder: GPDecoder, X: np.ndarray, Y: np.ndarray, M: int) -> GPDecoder:
    """A DTC decoder of M training latents chosen farthest-point in lengthscale units."""
    ls = decoder.params.lengthscales.detach().cpu().numpy()
    s = X / ls
    idx = [0]
    dist = np.linalg.norm(s - s[0], axis=1)
    for _ in range(M - 1):
        i = int(dist.argmax())
        idx.append(i)
        dist = np.minimum(dist, np.linalg.norm(s - s[i], axis=1))
    Xt = torch.as_tensor(X, dtype=torch.float64, device=DEVICE)
    return make_decoder(Xt, Y, decoder.params, Xt[idx].clone())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", type=Path)
    ap.add_argument("--variant", default="full")
    ap.add_argument("--recipe", default="paper")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 2, 4, 8, 16, 32, 100, 500, 1000, 2000])
    ap.add_argument("--fused-max", type=int, default=100, help="largest batch to time the fused step at")
    ap.add_argument("--device", default="cpu", help="cpu or cuda")
    ap.add_argument("--compile", action="store_true", help="also measure the step through torch.compile")
    ap.add_argument("--sparse", type=int, nargs="*", default=[256, 1024], help="inducing points to try")
    ap.add_argument(
        "--long", type=int, default=10_000, help="frames of the long default-control run (0: skip)"
    )
    args = ap.parse_args()
    global DEVICE
    DEVICE = torch.device(args.device)
    trained = load_trained(args.run, args.variant, args.device, args.recipe)
    ctx = SynthesisContext.for_trained(trained)
    model, decoder = trained.model, trained.latent.decoder
    names = ctx.latent.frames.names
    d, D = trained.latent.dim, trained.latent.pose_dim
    print(
        f"torch {torch.__version__}, threads {torch.get_num_threads()}, n = {ctx.n}, "
        f"N = {ctx.latent.X.shape[0]} frames, d = {d}, D = {D}"
    )

    def histories(b: int) -> torch.Tensor:
        return torch.stack(
            [ctx.history(Start(trial=names[k % len(names)], phase=(k * 0.137) % 1.0)) for k in range(b)]
        )

    rates = {dt: matmul_rate(dt) for dt in (torch.float32, torch.float64)}
    print(
        f"matmul rate: float32 {rates[torch.float32]:.0f} GFLOP/s, float64 {rates[torch.float64]:.0f} GFLOP/s"
    )
    macs = step_macs(model, decoder, d, D)
    total = sum(macs.values())
    print("multiply-adds per character and step:")
    for part, v in macs.items():
        print(f"  {part:<55} {v / 1e3:>8.1f} k")
    print(f"  {'total':<55} {total / 1e3:>8.1f} k")
    dec_macs = macs[DECODER_MACS]

    def roofline(b: int, precision: str) -> float:
        """Seconds per step at the measured matmul rates (the decoder in its precision)."""
        dec_rate = rates[torch.float64 if precision == "float64" else torch.float32]
        return 2 * b * ((total - dec_macs) / (rates[torch.float32] * 1e9) + dec_macs / (dec_rate * 1e9))

    one = Controller(model, decoder, histories(1))
    fused_ok = args.device == "cpu" and one.backend == "fused"
    if fused_ok:
        assert one._fused is not None
        nbytes = one._fused.network_bytes + one._fused.decoder_bytes
        rate = read_rate(nbytes)
        net_mb, dec_mb = one._fused.network_bytes / 1e6, one._fused.decoder_bytes / 1e6
        print(
            f"one character reads {nbytes / 1e6:.2f} MB of weights a step (network {net_mb:.2f} MB, "
            f"float64 decoder {dec_mb:.2f} MB; a core's L2 cache holds 0.5-2 MB on common CPUs); at the "
            f"read rate measured for an array that size, {rate:.0f} GB/s, that is "
            f"{nbytes / (rate * 1e9) * 1e3:.3f} ms, the floor of a step for one character"
        )
    crowd = 1000 if 1000 in args.batches else max(args.batches)  # the crowd where tried
    for precision in ("float64", "float32"):
        print(
            f"\ncontroller, decoder {precision} (the controller takes the faster: fused up to {FUSED_BATCH}):"
        )
        head = (
            "characters",
            "torch ms",
            "fused ms",
            "fused/torch",
            "frames/s",
            "x 60 Hz",
            "roofline ms",
            "share",
        )
        widths = (10, 9, 9, 11, 10, 8, 12, 6)
        print(" ".join(f"{h:>{w}}" for h, w in zip(head, widths, strict=True)))
        best = 0
        for b in args.batches:
            k = max(20, args.steps // b)
            c = Controller(model, decoder, histories(b), precision=precision, backend="torch")
            t_torch = per_step(c.step, k)
            t_fused = math.nan
            if fused_ok and b <= args.fused_max:
                c = Controller(model, decoder, histories(b), precision=precision, backend="fused")
                t_fused = per_step(c.step, k)
            sec = t_fused if b <= FUSED_BATCH and fused_ok else t_torch  # what backend="auto" steps
            if sec <= 1 / 60:
                best = max(best, b)
            roof = roofline(b, precision)
            print(
                f"{b:>10} {t_torch * 1e3:>9.3f} {t_fused * 1e3:>9.3f} {t_torch / t_fused:>10.2f}x "
                f"{b / sec:>10.0f} {b / sec / 60:>8.1f} {roof * 1e3:>12.3f} {roof / sec:>6.0%}"
            )
        print(f"largest batch stepped at 60 Hz: {best} characters (of those tried)")
        floor = products_alone(Controller(model, decoder, histories(1), precision=precision).net, crowd)
        total_floor = sum(sec for _, sec in floor)
        print(
            f"the step's matrix products alone for {crowd} characters, each timed at its shape: "
            f"{total_floor * 1e3:.2f} ms (a 60 Hz frame has 16.67 ms): "
            + ", ".join(f"{name} {sec * 1e3:.2f}" for name, sec in floor)
        )

    print("\nside by side, decoder float64: the network's own step (DYN.step, autoregress) vs the controller")
    for b in sorted({1, max(args.batches) // 2 or 1}):
        hist = histories(b)
        k = max(20, args.steps // (4 * b))
        autoregress(model, decoder, hist, 5)  # warm-up
        _sync()
        t0 = time.perf_counter()
        autoregress(model, decoder, hist, k)
        _sync()
        t_ref = (time.perf_counter() - t0) / k
        c = Controller(model, decoder, hist)
        t_c = per_step(c.step, max(20, args.steps // (4 * b)))
        print(
            f"{b:>6} characters: DYN.step {t_ref * 1e3:.3f} ms/step, controller {t_c * 1e3:.3f} ms/step "
            f"({t_ref / t_c:.1f}x)"
        )

    if isinstance(decoder, GPDecoder) and decoder.rank_factors() is not None:
        rank_factors(ctx, model, decoder, histories, crowd, args.steps)
    if args.compile:
        compiled(model, decoder, histories, sorted({1, max(args.batches)}), args.steps)
    if args.sparse and isinstance(decoder, GPDecoder):
        sparse(ctx, model, decoder, histories, args.sparse, max(args.batches), args.steps)

    for b in (1, max(args.batches)):
        c = Controller(model, decoder, histories(b))
        per_step(c.step, 5)
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            for _ in range(20):
                c.step()
        print(f"\nprofile, {b} character(s), 20 steps, top operators by self CPU time:")
        print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=10))

    if args.long:
        long_run(ctx, args.long)


def rank_factors(
    ctx: SynthesisContext,
    model: DYN,
    decoder: GPDecoder,
    histories: Callable[[int], torch.Tensor],
    batch: int,
    steps: int,
) -> None:
    """The torch step with the pose mean through W's rank factors (the default) against W itself,
    side by side, and the largest pose difference between the two on the training latents."""
    plain = copy.deepcopy(decoder)
    plain._factors, plain._factored, plain._W_full, plain._low = None, True, None, None  # W itself
    factors = decoder.rank_factors()
    assert factors is not None
    r, fitted = int(factors[0].shape[1]), int(decoder.W.shape[1])
    X = torch.as_tensor(np.asarray(ctx.latent.X), dtype=torch.float64, device=DEVICE)
    with torch.no_grad():
        diff = float((decoder.decode_mean_factored(X) - plain.decode_mean_factored(X)).abs().max())
    print(
        f"\nW's rank factors (rank {r} of {fitted} fitted columns; pose difference on the training "
        f"latents at most {diff:.1e} standardized units), torch step, {batch} characters:"
    )
    hist = histories(batch)
    k = max(20, steps // batch)
    for precision in ("float64", "float32"):
        a = Controller(model, decoder, hist, precision=precision, backend="torch")
        b = Controller(model, plain, hist, precision=precision, backend="torch")
        # alternated, best of five each: this VM's speed drifts by more than the difference
        times = [(per_step(a.step, k), per_step(b.step, k)) for _ in range(5)]
        with_f, without = min(t[0] for t in times), min(t[1] for t in times)
        print(
            f"  decoder {precision}: {with_f * 1e3:.3f} ms with the factors, {without * 1e3:.3f} ms with W "
            f"({without / with_f:.2f}x; best of 5 alternated runs of {k} steps)"
        )


def products_alone(net: StreamingDYN, batch: int) -> list[tuple[str, float]]:
    """Seconds of each matrix product of one torch step for ``batch`` characters, timed alone at
    its shape on random inputs (in the decoder's dtype for the decoder's): what a step costs at
    the least, whatever is done about its elementwise work."""
    B, c, n, hh = batch, net.cfg, net.n, net.psi_width
    f32 = torch.float32

    def rand(*shape: int, dtype: torch.dtype = f32) -> torch.Tensor:
        return torch.randn(*shape, dtype=dtype, device=DEVICE)

    h, g = rand(2, B, hh), rand(2, B, 3 * hh)
    parts: list[tuple[str, Callable[[], object], int]] = [
        ("Psi, one time step (x n)", lambda: torch.baddbmm(g, h, net.w_hh), n)
    ]
    for layer, (w_ih, w_hh, b_ih, b_hh) in enumerate(net.phi):
        a, hb, wi, wh = (
            rand(B, w_ih.shape[1]),
            rand(B, w_hh.shape[1]),
            w_ih.T.contiguous(),
            w_hh.T.contiguous(),
        )
        parts.append(
            (f"Phi layer {layer}, input and hidden", lambda a=a, w=wi, b=b_ih: torch.addmm(b, a, w), 1)
        )
        parts.append(("", lambda a=hb, w=wh, b=b_hh: torch.addmm(b, a, w), 1))
    q, hid = rand(B, c.hidden), rand(B, net.w_o2.shape[0])
    parts += [
        ("Omega", lambda: torch.addmm(torch.addmm(net.b_o1, q, net.w_oa), q, net.w_oq), 1),
        ("", lambda: torch.addmm(net.b_o2, hid, net.w_o2), 1),
    ]
    dec = net.decoder
    if isinstance(dec, GPDecoder):
        points, weights, bias = dec.mean_terms()
        dt = weights.dtype
        aug, k = rand(B, points.shape[0], dtype=dt), rand(B, points.shape[1], dtype=dt)
        parts.append(("decoder: log kernel", lambda: torch.mm(aug, points), 1))
        factors = dec.rank_factors()
        if factors is None:
            parts.append(("decoder: k W", lambda: torch.addmm(bias, k, weights), 1))
        else:
            left, right = (t.to(dt) for t in factors)
            kl = rand(B, left.shape[1], dtype=dt)
            parts.append(("decoder: k L, then (k L) R", lambda: torch.mm(k, left), 1))
            parts.append(("", lambda: torch.mm(kl, right), 1))
    x, pose = rand(B, net.wx1.shape[0]), rand(B, net.wy1.shape[0])
    hx, join = rand(B, net.wja.shape[0]), rand(B, net.wout.shape[0])
    parts += [
        ("Theta and the projections", lambda: torch.addmm(net.bx1, x, net.wx1), 1),
        ("", lambda: torch.addmm(net.by1, pose, net.wy1), 1),
        ("", lambda: torch.addmm(torch.addmm(net.bj, hx, net.wja), hx, net.wjb), 1),
        ("", lambda: torch.addmm(net.bout, join, net.wout), 1),
    ]
    out: list[tuple[str, float]] = []
    for name, fn, times in parts:
        sec = min(per_step(fn, 20) for _ in range(3)) * times
        if name or not out:
            out.append((name, sec))
        else:
            out[-1] = (out[-1][0], out[-1][1] + sec)
    return out


def compiled(
    model: DYN, decoder: PoseDecoder, histories: Callable[[int], torch.Tensor], batches: list[int], steps: int
) -> None:
    """Controller(compile=True) against the plain controller, from the same histories."""
    for precision in ("float64", "float32"):
        for b in batches:
            plain = Controller(model, decoder, histories(b), precision=precision, backend="torch")
            fast = Controller(model, decoder, histories(b), precision=precision, compile=True)
            t0 = time.perf_counter()
            fast.step()
            took = time.perf_counter() - t0
            if fast._compiled is None:
                print("torch.compile failed (see the warning above): nothing to measure")
                return
            plain.step()
            err = max(float((fast.step().latent - plain.step().latent).abs().max()) for _ in range(30))
            t_plain = per_step(plain.step, max(20, steps // b))
            t_fast = per_step(fast.step, max(20, steps // b))
            print(
                f"compiled, decoder {precision}, {b:>5} characters: plain {t_plain * 1e3:.3f} ms, compiled "
                f"{t_fast * 1e3:.3f} ms ({b / t_fast:.0f} frames/s, {t_plain / t_fast:.2f}x), first step "
                f"(compiling) {took:.1f} s, largest latent difference over 30 steps {err:.1e}"
            )


def sparse(
    ctx: SynthesisContext,
    model: DYN,
    decoder: GPDecoder,
    histories: Callable[[int], torch.Tensor],
    sizes: list[int],
    batch: int,
    steps: int,
) -> None:
    """Sparse decoders for synthesis: pose error against the exact decoder, and step time."""
    f = ctx.latent.frames
    X = np.asarray(ctx.latent.X)
    Xt = torch.as_tensor(X, dtype=torch.float64, device=DEVICE)
    exact = decoder.decode_mean(Xt).cpu().numpy()
    ref_joints = _local_joints(ctx, exact)
    print("\nsparse decoders (pose mean on the training latents against the exact decoder's):")
    print(
        f"{'M':>6} {'rms (std units)':>16} {'max':>7} {'joint err cm':>13} {'max cm':>7} "
        f"{'ms/step B=1':>12} {f'ms/step B={batch}':>14}"
    )
    for M in sizes:
        if M >= len(X):
            continue
        dec = sparse_decoder(decoder, X, f.Y, M)
        y = dec.decode_mean(Xt).cpu().numpy()
        joints = np.linalg.norm(_local_joints(ctx, y) - ref_joints, axis=-1) * 100
        times = []
        for b in (1, batch):
            c = Controller(model, decoder_in(dec, "float32"), histories(b))
            times.append(per_step(c.step, max(20, steps // b)))
        err = y - exact
        print(
            f"{M:>6} {np.sqrt((err**2).mean()):>16.4f} {np.abs(err).max():>7.3f} {joints.mean():>13.2f} "
            f"{joints.max():>7.2f} {times[0] * 1e3:>12.3f} {times[1] * 1e3:>14.3f}"
        )


def _local_joints(ctx: SynthesisContext, poses: np.ndarray) -> np.ndarray:
    """Joint positions (N, J, 3) in metres of standardized poses, relative to the root, per trial."""
    f = ctx.latent.frames
    out = []
    for lo, hi in zip(f.bounds[:-1], f.bounds[1:], strict=True):
        p = f.decode(poses[lo:hi]).joint_positions()
        out.append(p - p[:, :1])
    return np.concatenate(out)


def long_run(ctx: SynthesisContext, frames: int) -> None:
    """One long synthesis per trial under default control: does it stay finite, on the manifold and
    walking, and at what speed (against the trial's own)?"""
    f = ctx.latent.frames
    starts = [Start(trial=n, phase=0.3) for n in f.names]
    t0 = time.perf_counter()
    s = synthesize(ctx, starts, [[] for _ in starts], SynthesisConfig(frames=frames))
    print(f"\n{frames} frames from each of {len(starts)} trials in {time.perf_counter() - t0:.1f} s")
    head = ("speed", "first 10 s", "last 10 s", "walking", "off", "finite")
    print(f"{'trial':<7} " + " ".join(f"{h:>{w}}" for h, w in zip(head, (6, 10, 10, 8, 5, 6), strict=True)))
    for b, name in enumerate(f.names):
        m = to_motion(ctx, s, b)
        first = m.slice(0, min(600, m.n_frames)).mean_forward_speed()
        last = m.slice(max(0, m.n_frames - 600), m.n_frames).mean_forward_speed()
        ok = bool(np.all(np.isfinite(s.latents[b])) and np.all(np.isfinite(s.poses[b])))
        print(
            f"{name:<7} {f.speeds[b]:>6.2f} {first:>10.2f} {last:>10.2f} {s.stable_frames[b]:>8d} "
            f"{int(s.off_manifold[b].sum()):>5d} {ok!s:>6}"
        )


if __name__ == "__main__":
    main()
