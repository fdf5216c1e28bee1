"""A streaming controller: Algorithm 1 one frame at a time, for one character or a batch of them.

Each character carries its n most recent latent states, their Theta embeddings (computed once,
when a state is made; the embedding of a state never changes), Phi's hidden state and its current
latent state. A step takes a :class:`ControlContext` (target control) or none (default control:
the character's own n most recent states, Algorithm 1 line 4), predicts X_{t+1} with DYN and
decodes the pose F(X_{t+1}) (line 9).

DYN was trained on windows of T frames, its GRU state never older than T steps; ``reset_every``
re-derives the hidden state from the current control context every so many steps, so that a long
synthesis keeps the GRU in the regime it was trained in (0 = never).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ..dynamics.latent import PoseDecoder, decoder_in
from ..dynamics.network import DYN
from ..errors import MotionManifoldError


@dataclass(frozen=True, eq=False)
class ControlContext:
    """Control states X^c (B, n, d), their Theta embeddings (B, n, E) and Psi's input projections
    of those (B, n, 2, 3H/2)."""

    states: torch.Tensor
    embedded: torch.Tensor
    projected: torch.Tensor


@dataclass(frozen=True, eq=False)
class Frame:
    """One synthesized frame of B characters: latent X (B, d) and standardized pose F(X) (B, D)."""

    latent: torch.Tensor
    pose: torch.Tensor


# from this many characters on, Psi runs on cached input projections (fewer flops, more small ops)
CACHED_PSI_BATCH = 32


class Controller:
    def __init__(
        self,
        model: DYN,
        decoder: PoseDecoder,
        history: torch.Tensor,
        reset_every: int = 0,
        precision: str = "float64",
    ) -> None:
        """``history``: the n most recent latent states (B, n, d) of B characters, or (n, d) of one.
        ``precision``: of the decoder F; "float32" decodes with a float32 copy of it (faster,
        poses within ~0.002 standardized units of float64's)."""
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
        self.model = model.eval()
        self.decoder = decoder_in(decoder, precision)
        self.reset_every = reset_every
        self.device = next(model.parameters()).device
        with torch.inference_mode():
            states = history.to(self.device, torch.float32)
            poses = self.decode(states)
            self._states = states
            self._embedded = model.theta(states, poses)
            self._projected = model.psi_inputs(self._embedded)
        self.x = states[:, -1]
        self.pose = poses[:, -1]
        self._h: torch.Tensor | None = None
        self.steps = 0

    @property
    def batch(self) -> int:
        return int(self._states.shape[0])

    def decode(self, x: torch.Tensor) -> torch.Tensor:
        # the decoder computes in its own precision (it casts x), the network in float32
        return self.decoder.decode_mean(x).to(torch.float32)

    def embed(self, states: torch.Tensor) -> ControlContext:
        """A control context from latent states (B, n, d), (n, d) (shared by all) or (d,) (repeated)."""
        n = self.model.cfg.n_control
        s = states.to(self.device, torch.float32)
        if s.ndim == 1:
            s = s.expand(n, -1)
        if s.ndim == 2:
            s = s.expand(self.batch, -1, -1)
        if s.shape[1:] != (n, self._states.shape[-1]) or s.shape[0] != self.batch:
            raise MotionManifoldError(f"control states must be (B, {n}, d), got {tuple(states.shape)}")
        with torch.inference_mode():
            e = self.model.theta(s, self.decode(s))
            return ControlContext(s, e, self.model.psi_inputs(e))

    def step(self, target: ControlContext | None = None, mask: torch.Tensor | None = None) -> Frame:
        """One frame for every character. With ``mask`` (B,) bool, only the masked characters take
        ``target``; the others stay under default control."""
        m = self.model
        with torch.inference_mode():
            e_c, p_c = self._embedded, self._projected
            if target is not None:
                if mask is None:
                    e_c, p_c = target.embedded, target.projected
                else:
                    e_c = torch.where(mask[:, None, None], target.embedded, e_c)
                    p_c = torch.where(mask[:, None, None, None], target.projected, p_c)
            if self.batch >= CACHED_PSI_BATCH:
                keys = m.control_keys_from_inputs(p_c)
            else:
                keys = m.control_keys(e_c)
            if self._h is None or (self.reset_every and self.steps % self.reset_every == 0):
                self._h = m.initial_state(keys)
            # Theta of the current state is the newest entry of the own history
            q, self._h = m.phi(self._embedded[:, -1:], self._h)
            x = m.head(q[:, 0], keys, self.x)
            pose = self.decode(x)
            e = m.theta(x, pose)
            self._states = torch.cat([self._states[:, 1:], x[:, None]], dim=1)
            self._embedded = torch.cat([self._embedded[:, 1:], e[:, None]], dim=1)
            self._projected = torch.cat([self._projected[:, 1:], m.psi_inputs(e)[:, None]], dim=1)
        self.x, self.pose = x, pose
        self.steps += 1
        return Frame(x, pose)
