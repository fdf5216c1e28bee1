"""A streaming controller: Algorithm 1 one frame at a time, for one character or a batch of them.

Each character carries Psi's input projections of its n most recent latent states (computed once,
when a state is made: they depend on the state alone), the Theta embedding of its current state,
Phi's hidden state and its current latent state; the step is that of dynamics/streaming.py, the
same at every batch size. On a CPU, batches of up to ``FUSED_BATCH`` characters take the
compiled step of dynamics/fused.py instead (the same function; ~10x faster for one character), unless
``backend="torch"``. A step takes a :class:`ControlContext` (target control) or none
(default control: the character's own n most recent states, Algorithm 1 line 4), predicts X_{t+1}
with DYN and decodes the pose F(X_{t+1}) (line 9).

DYN was trained on windows of T frames, its GRU state never older than T steps; ``reset_every``
re-derives the hidden state from the current control context every so many steps, so that a long
synthesis keeps the GRU in the regime it was trained in (0 = never).
"""

from __future__ import annotations

import copy
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch

from ..dynamics.fused import FUSED_BATCH, SMALL_BATCH, FusedStep
from ..dynamics.latent import PoseDecoder, decoder_in
from ..dynamics.network import DYN
from ..dynamics.streaming import StreamingDYN
from ..errors import MotionManifoldError

log = logging.getLogger(__name__)

BACKENDS = ("auto", "torch", "fused")


@dataclass(frozen=True, eq=False)
class ControlContext:
    """Control states X^c (B, n, d) and Psi's input projections of their Theta embeddings
    (B, n, 2, 2H) (see dynamics/streaming.py)."""

    states: torch.Tensor
    projected: torch.Tensor


@dataclass(frozen=True, eq=False)
class Frame:
    """One synthesized frame of B characters: latent X (B, d) and standardized pose F(X) (B, D)."""

    latent: torch.Tensor
    pose: torch.Tensor


class Controller:
    def __init__(
        self,
        model: DYN,
        decoder: PoseDecoder,
        history: torch.Tensor,
        reset_every: int = 0,
        precision: str = "float64",
        compile: bool = False,
        backend: str = "auto",
    ) -> None:
        """``history``: the n most recent latent states (B, n, d) of B characters, or (n, d) of one.
        ``precision``: of the decoder F; "float32" decodes with a float32 copy of it (faster,
        poses within ~0.002 standardized units of float64's). ``compile``: run the step through
        ``torch.compile`` (about twice as fast for one character on a CPU; needs a C++ compiler
        and ~15 s to compile per batch size; falls back to the plain step, with a warning, where
        compiling fails; benchmarks/bench_controller.py). ``backend``: "auto" steps batches of up to
        FUSED_BATCH characters with the fused step on a CPU (dynamics/fused.py) and the rest with
        torch; "torch" always with torch; "fused" requires the fused step (an error where it cannot
        run) and uses it at every batch size."""
        if history.ndim == 2:
            history = history.unsqueeze(0)
        n = model.cfg.n_control
        if history.ndim != 3 or history.shape[1] != n:
            raise MotionManifoldError(
                f"history must be (B, {n}, d) latent states, got shape {tuple(history.shape)}"
            )
        if not bool(torch.isfinite(history).all()):
            raise MotionManifoldError("history holds NaN or infinite latent states")
        if reset_every < 0:
            raise MotionManifoldError(f"reset_every must be >= 0, got {reset_every}")
        if precision not in ("float32", "float64"):
            raise MotionManifoldError(f"precision must be float32 or float64, got {precision!r}")
        if backend not in BACKENDS:
            raise MotionManifoldError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
        if backend == "fused" and compile:
            raise MotionManifoldError("backend 'fused' and compile=True exclude each other")
        self.device = next(model.parameters()).device
        self._source = (id(model), id(decoder), precision)  # what a batch may be extended with
        self.net = StreamingDYN(model, decoder_in(decoder, precision))
        self.reset_every = reset_every
        with torch.inference_mode():
            states = history.to(self.device, torch.float32).clone()  # an inference tensor, as steps make
            B, _, d = states.shape
            flat = states.reshape(B * n, d)
            poses = self.net.decode(flat)
            gi = self.net.embed(flat, poses)[1]
            # the own history's Psi input projections, time-major, each written twice (at slot k
            # and k + n) so that the n latest are always one contiguous view (see _window)
            window = gi.reshape(B, n, *gi.shape[1:]).transpose(0, 1)
            self._ring = torch.cat([window, window]).contiguous()
            self._count = n
            self.x = states[:, -1].clone(memory_format=torch.contiguous_format)
            self.pose = poses.reshape(B, n, -1)[:, -1]
            # Theta of the current state, Phi's input, made as every step makes it (same strides:
            # a compiled step would recompile for others)
            self._e = self.net.embed(self.x, self.pose)[0]
        self._h: torch.Tensor | None = None
        self.steps = 0
        self._compiled: Callable[..., tuple[torch.Tensor, ...]] | None = None
        if compile:
            self._compiled = torch.compile(self._advance, dynamic=False, options={"cpp_wrapper": True})
        self._fused: FusedStep | None = None
        self._fused_batch = 0
        if backend != "torch" and not compile:
            try:
                self._fused = FusedStep(self.net)
                self._fused_batch = FUSED_BATCH if backend == "auto" else 2**62
            except MotionManifoldError as e:
                if backend == "fused":
                    raise
                if self.device.type == "cpu":
                    log.info("controller: stepping with torch (%s)", e)

    @property
    def precision(self) -> str:
        """The decoder's: "float64" or "float32" (a float32 copy of it)."""
        return self._source[2]

    @property
    def backend(self) -> str:
        """What the next step runs: "fused" or "torch"."""
        return "fused" if self._fused is not None and self.batch <= self._fused_batch else "torch"

    @property
    def batch(self) -> int:
        return int(self.x.shape[0])

    def take(self, index: Sequence[int]) -> Controller:
        """A controller of these characters (in this order), their state copied, sharing the
        network: with :meth:`extend`, what lets a batch gain and lose characters between steps."""
        idx = torch.as_tensor(list(index), dtype=torch.long, device=self.device)
        out = copy.copy(self)
        with torch.inference_mode():
            out._ring = self._ring[:, idx].contiguous()
            out.x, out.pose, out._e = self.x[idx], self.pose[idx], self._e[idx]
            out._h = None if self._h is None else self._h[:, idx].contiguous()
        return out

    def extend(self, other: Controller) -> None:
        """Append ``other``'s characters (copied) to this batch; both must step the same network."""
        if other._source != self._source:
            raise MotionManifoldError("extend: the controllers step different networks or decoders")
        n = self.net.n
        with torch.inference_mode():
            # other's n latest projections, oldest first, placed so that this ring's window
            # (which starts at slot count % n) reads them oldest first too
            theirs = torch.roll(other._window(), shifts=self._count % n, dims=0)
            self._ring = torch.cat([self._ring, torch.cat([theirs, theirs])], dim=1)
            if self._h is not None or other._h is not None:
                self._h = torch.cat([self._state(), other._state()], dim=1)
            self.x = torch.cat([self.x, other.x])
            self.pose = torch.cat([self.pose, other.pose])
            self._e = torch.cat([self._e, other._e])

    def relocate(self, index: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """Move the current state of characters ``index`` (k,) to ``x`` (k, d) after a step, as if
        the step had made it: their pose is decoded again, and Theta's embedding (the next step's
        input) and the own-history projection of the step just taken are remade. Phi's state is
        kept: it read the states before this one. Returns the new poses (k, D)."""
        if self.steps == 0:
            raise MotionManifoldError("relocate moves the state a step made; no step has been taken")
        net = self.net
        with torch.inference_mode():
            xs = x.to(self.device, torch.float32)
            pose = net.decode(xs)
            e, gi = net.embed(xs, pose)
            slot = (self._count - 1) % net.n
            self.x[index], self.pose[index], self._e[index] = xs, pose, e
            self._ring[slot, index] = gi
            self._ring[slot + net.n, index] = gi
        return pose

    def _state(self) -> torch.Tensor:
        """Phi's hidden state, made from the current window before the first step (as step does)."""
        if self._h is None:
            self._h = self.net.initial_state(self.net.keys(self._window()))
        return self._h

    def embed(self, states: torch.Tensor) -> ControlContext:
        """A control context from latent states (B, n, d), (n, d) (shared by all) or (d,) (repeated)."""
        n = self.net.n
        s = states.to(self.device, torch.float32)
        if s.ndim == 1:
            s = s.expand(n, -1)
        if s.ndim == 2:
            s = s.expand(self.batch, -1, -1)
        if s.shape[1:] != (n, self.x.shape[-1]) or s.shape[0] != self.batch:
            raise MotionManifoldError(f"control states must be (B, {n}, d), got {tuple(states.shape)}")
        with torch.inference_mode():
            return ControlContext(s, self.project(s))

    def project(self, states: torch.Tensor) -> torch.Tensor:
        """Psi input projections (..., 2, 4H') of control states (..., d) (StreamingDYN.embed_window),
        with the fused step where this batch takes it and the states are few (one character's
        window: beyond SMALL_BATCH states its products call BLAS, whose threads then compete with
        torch's: a batch of 16 under speed commands took 31.6 ms a step instead of 11)."""
        rows = states.numel() // max(states.shape[-1], 1)
        if self.backend != "fused" or rows > SMALL_BATCH:
            return self.net.embed_window(states)
        assert self._fused is not None
        flat = states.reshape(-1, states.shape[-1]).to(torch.float32)
        out = torch.from_numpy(self._fused.project(flat.numpy()))
        return out.reshape(*states.shape[:-1], *out.shape[1:])

    def _window(self) -> torch.Tensor:
        """Psi input projections of the n latest own states, oldest first (n, B, 2, 2H)."""
        start = self._count % self.net.n
        return self._ring[start : start + self.net.n]

    def step(
        self,
        target: ControlContext | None = None,
        mask: torch.Tensor | None = None,
        pull: tuple[torch.Tensor, torch.Tensor] | None = None,
    ) -> Frame:
        """One frame for every character. With ``mask`` (B,) bool, only the masked characters take
        ``target``; the others stay under default control. ``pull`` = (goals (B, d), gains (B,)):
        each new state moves that fraction of the way to its goal before it is decoded (0: DYN's
        own prediction; see SynthesisConfig.track_gain)."""
        net = self.net
        with torch.inference_mode():
            goal = gain = None
            if pull is not None:
                goal = pull[0].to(self.device, torch.float32).contiguous()
                gain = pull[1].to(self.device, torch.float32).reshape(-1, 1)
            window = self._window()
            if target is not None:
                theirs = target.projected.transpose(0, 1)
                window = theirs if mask is None else torch.where(mask[None, :, None, None], theirs, window)
            if self._h is None or (self.reset_every and self.steps % self.reset_every == 0):
                self._h = net.initial_state(net.keys(window))
            x, self._h, pose, self._e, gi = self._run(window, goal, gain)
            slot = self._count % net.n
            self._ring[slot] = gi
            self._ring[slot + net.n] = gi
            self._count += 1
        self.x, self.pose = x, pose
        self.steps += 1
        return Frame(x, pose)

    def _advance(
        self,
        x: torch.Tensor,
        e: torch.Tensor,
        h: torch.Tensor,
        window: torch.Tensor,
        goal: torch.Tensor | None,
        gain: torch.Tensor | None,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """The step proper, a pure function (what ``compile`` compiles): state, its embedding,
        Phi's state, the control window and the pull (or None) -> X_{t+1}, Phi's state, pose,
        embedding, projections."""
        net = self.net
        x, h = net.advance(x, e, h, net.keys(window))
        if goal is not None and gain is not None:
            x = torch.lerp(x, goal, gain)
        pose = net.decode_batch(x)
        e, gi = net.embed(x, pose)
        return x, h, pose, e, gi

    def _run(
        self, window: torch.Tensor, goal: torch.Tensor | None, gain: torch.Tensor | None
    ) -> tuple[torch.Tensor, ...]:
        assert self._h is not None
        if self.backend == "fused":
            assert self._fused is not None
            out = self._fused.step(
                self.x.numpy(),
                self._e.numpy(),
                self._h.numpy(),
                window.numpy(),
                None if goal is None else goal.numpy(),
                None if gain is None else gain.numpy(),
            )
            return tuple(torch.from_numpy(a) for a in out)
        if self._compiled is not None:
            try:
                # contiguous: a target's window is a transposed view, and other strides recompile
                return self._compiled(self.x, self._e, self._h, window.contiguous(), goal, gain)
            except Exception as e:  # no C++ compiler, an unsupported operator, ...
                log.warning(
                    "controller: torch.compile failed (%s); stepping without it", str(e).splitlines()[0]
                )
                self._compiled = None
        return self._advance(self.x, self._e, self._h, window, goal, gain)
