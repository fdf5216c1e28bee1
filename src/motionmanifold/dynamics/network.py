"""DYN(X_t, X_t^c) -> X_{t+1} (paper eqs. 5-10 and Fig. 2).

- Theta (eq. 5): f_m(concat(f_m(X), f_m(F(X)))), one unit for X_t and for the control states;
- Phi (eq. 6): a 2-layer GRU over Theta(X_t), its initial hidden state made from Psi (Cho et al.);
- Psi: a bidirectional GRU over Theta of the n control states;
- Omega (eqs. 7-10): q = Phi_{t+1}, K = V = Psi_{t+1}, q_atn = sum_i softmax(q . k_i) v_i, then
  f_m(concat(q_atn, q)) -> X_{t+1} (or the step X_{t+1} - X_t). The no-attention ablation replaces
  q_atn by the mean of V (equal weights), the rest unchanged.

The network is float32; the decoder F it reads poses from is float64 and stays outside it.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from .config import NetworkConfig


def mlp(n_in: int, hidden: int, n_out: int, dropout: float) -> nn.Sequential:
    """f_m: a two-layer perceptron."""
    return nn.Sequential(nn.Linear(n_in, hidden), nn.ReLU(), nn.Dropout(dropout), nn.Linear(hidden, n_out))


class Embedding(nn.Module):
    """Theta (eq. 5)."""

    def __init__(self, latent_dim: int, pose_dim: int, cfg: NetworkConfig) -> None:
        super().__init__()
        e, h, p = cfg.embed, cfg.mlp_hidden, cfg.dropout
        self.f_x = mlp(latent_dim, h, e, p)
        self.f_y = mlp(pose_dim, h, e, p)
        self.f_join = mlp(2 * e, h, e, p)

    def forward(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        out: torch.Tensor = self.f_join(torch.cat([self.f_x(x), self.f_y(y)], dim=-1))
        return out


class DYN(nn.Module):
    def __init__(self, latent_dim: int, pose_dim: int, cfg: NetworkConfig) -> None:
        super().__init__()
        self.cfg = cfg
        h = cfg.hidden
        self.theta = Embedding(latent_dim, pose_dim, cfg)
        self.phi = nn.GRU(cfg.embed, h, num_layers=2, batch_first=True, dropout=cfg.dropout)
        self.psi = nn.GRU(cfg.embed, h // 2, batch_first=True, bidirectional=True)
        self.init_hidden = nn.Linear(h, 2 * h)
        self.omega = mlp(2 * h, cfg.mlp_hidden, latent_dim, cfg.dropout)
        self.attend = cfg.variant != "no-attention"

    def control_context(self, ctrl_x: torch.Tensor, ctrl_y: torch.Tensor) -> torch.Tensor:
        """Psi: (..., n, d) and (..., n, D) -> keys = values (..., n, hidden)."""
        return self.control_keys(self.theta(ctrl_x, ctrl_y))

    def control_keys(self, e: torch.Tensor) -> torch.Tensor:
        """Psi over embedded control states (..., n, E) -> (..., n, hidden)."""
        out: torch.Tensor = self.psi(e.reshape(-1, *e.shape[-2:]))[0]
        return out.reshape(*e.shape[:-2], *out.shape[-2:])

    def initial_state(self, keys: torch.Tensor) -> torch.Tensor:
        """h_0 of Phi's two layers from the control context (B, n, H) -> (2, B, H)."""
        h0 = torch.tanh(self.init_hidden(keys.mean(dim=-2)))
        return h0.reshape(h0.shape[0], 2, -1).transpose(0, 1).contiguous()

    def attention(self, q: torch.Tensor, keys: torch.Tensor) -> torch.Tensor:
        """Omega's q_atn (eq. 7) for q (..., H) over keys = values (..., n, H)."""
        if not self.attend:
            return keys.mean(dim=-2)
        scores = (keys @ q.unsqueeze(-1)).squeeze(-1)
        if self.cfg.attention_scale:
            scores = scores / math.sqrt(q.shape[-1])
        w = torch.softmax(scores, dim=-1)
        return (w.unsqueeze(-1) * keys).sum(dim=-2)

    def head(self, q: torch.Tensor, keys: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        out: torch.Tensor = self.omega(torch.cat([self.attention(q, keys), q], dim=-1))
        return x + out if self.cfg.predict_delta else out

    def forward(
        self, x: torch.Tensor, y: torch.Tensor, ctrl_x: torch.Tensor, ctrl_y: torch.Tensor
    ) -> torch.Tensor:
        """Teacher-forced window: x (B, T, d), y = F(x) (B, T, D), control states (B, T, n, d) and
        their poses (B, T, n, D) -> predictions of X_{t+1} (B, T, d)."""
        return self.forward_embedded(x, self.theta(x, y), self.theta(ctrl_x, ctrl_y))

    def forward_embedded(self, x: torch.Tensor, e_x: torch.Tensor, e_c: torch.Tensor) -> torch.Tensor:
        """:meth:`forward` with Theta already applied: e_x (B, T, E), e_c (B, T, n, E). Training
        embeds each frame of a batch once, as the control histories of a window overlap."""
        keys = self.control_keys(e_c)
        q, _ = self.phi(e_x, self.initial_state(keys[:, 0]))
        return self.head(q, keys, x)

    def step(
        self,
        x: torch.Tensor,
        y: torch.Tensor,
        ctrl_x: torch.Tensor,
        ctrl_y: torch.Tensor,
        h: torch.Tensor | None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """One step of Algorithm 1: x (B, d), y (B, D), control (B, n, d)/(B, n, D), hidden state
        (2, B, H) or None at the start -> (X_{t+1} (B, d), new hidden state)."""
        keys = self.control_context(ctrl_x, ctrl_y)
        if h is None:
            h = self.initial_state(keys)
        q, h = self.phi(self.theta(x, y).unsqueeze(1), h)
        return self.head(q.squeeze(1), keys, x), h
