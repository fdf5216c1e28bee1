"""DYN rearranged for synthesis one frame at a time: the same function as :class:`.network.DYN`,
with its weights regrouped so that a step runs few and large operations.

A streaming step makes X_{t+1} from X_t and decodes its pose, then embeds the new state for the
steps after it. What changes against the network's own forward pass (the numbers do not, up to
float32 rounding; ``tests/dynamics/test_streaming.py``):

- **Theta folded into what reads it.** Every f_m is Linear-ReLU-Linear, and a Linear feeds the
  next Linear directly where f_x and f_y feed f_join and where f_join's output feeds Psi's input
  projections: those pairs are one matrix. So a new state's embedding *and* its Psi input
  projections (both directions) come from one matmul, and Psi never sees the embedding itself.
- **Psi on cached input projections.** The input projections W_ih e + b_ih of a state do not
  depend on the window it sits in, so a character keeps those of its n latest states; a step runs
  only the recurrence, both directions stacked into one batched matmul per time step (the
  equations of PyTorch's GRU, gates r, z, n). This is the only Psi the controller runs, at every
  batch size.
- **Phi as two GRU cells** (``torch.gru_cell``), one per layer, instead of a sequence call.

Everything here is float32 on the model's device except the decoder, which computes in its own
precision (the GP in float64 by default) and hands float32 poses back.
"""

from __future__ import annotations

import math

import torch

from ..manifold.decoder import GPDecoder
from .latent import PoseDecoder
from .network import DYN


def _fold(
    first: torch.nn.Linear, second: torch.Tensor, second_bias: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """``second`` (out, mid) applied after ``first`` (mid, in) with no nonlinearity between: one
    (in, out) matrix, transposed for addmm, and its bias."""
    w = (second.double() @ first.weight.double()).T
    b = second.double() @ first.bias.double() + second_bias.double()
    return w.float().contiguous(), b.float()


def _layers(f_m: torch.nn.Sequential) -> tuple[torch.nn.Linear, torch.nn.Linear]:
    """The two Linear layers of an f_m (network.mlp: Linear, ReLU, Dropout, Linear)."""
    first, last = f_m[0], f_m[-1]
    assert isinstance(first, torch.nn.Linear) and isinstance(last, torch.nn.Linear)
    return first, last


class StreamingDYN:
    """The weights of a trained DYN, regrouped for one step at a time (see the module doc).

    Shapes: B characters, n control states, d latent dims, D pose dims, H Phi/attention width,
    H' = H / 2 Psi's width per direction. Psi input projections are kept time-major, (n, B, 2, 4H')."""

    def __init__(self, model: DYN, decoder: PoseDecoder) -> None:
        model = model.eval()
        self.cfg = model.cfg
        self.decoder = decoder
        self.attend = model.attend
        self.predict_delta = model.cfg.predict_delta
        th = model.theta
        with torch.no_grad():
            fx1, fx2 = _layers(th.f_x)
            fy1, fy2 = _layers(th.f_y)
            fj1, fj2 = _layers(th.f_join)
            E = fj1.in_features // 2
            self.wx1, self.bx1 = fx1.weight.T.contiguous(), fx1.bias.clone()
            self.wy1, self.by1 = fy1.weight.T.contiguous(), fy1.bias.clone()
            # f_join's first layer after f_x's and f_y's second: join = relu(hx A + hy B + c)
            wa, ba = _fold(fx2, fj1.weight[:, :E], torch.zeros_like(fj1.bias))
            wb, bb = _fold(fy2, fj1.weight[:, E:], fj1.bias)
            self.wja, self.wjb, self.bj = wa, wb, ba + bb
            # f_join's second layer, and Psi's input projections of its output, in one matrix:
            # relu(join) @ [W_e | per direction: W_e W_ir,z^T, 0, W_e W_in^T], biases
            # [b_e | b_ir,z + b_hr,z, b_hn, b_in]: each direction's block C = (r, z inputs with both
            # biases, b_hn) is what the recurrence's one matmul per step adds h W_hh to, N its n input
            g = model.psi
            hh = g.hidden_size
            blocks_w: list[torch.Tensor] = [fj2.weight.T]
            blocks_b: list[torch.Tensor] = [fj2.bias]
            for suffix in ("", "_reverse"):
                w, b = _fold(
                    fj2, g.get_parameter(f"weight_ih_l0{suffix}"), g.get_parameter(f"bias_ih_l0{suffix}")
                )
                b_hh = g.get_parameter(f"bias_hh_l0{suffix}")
                blocks_w += [w[:, : 2 * hh], torch.zeros_like(w[:, :hh]), w[:, 2 * hh :]]
                blocks_b += [b[: 2 * hh] + b_hh[: 2 * hh], b_hh[2 * hh :], b[2 * hh :]]
            self.wout = torch.cat(blocks_w, dim=1).contiguous()  # (mlp_hidden, E + 8H')
            self.bout = torch.cat(blocks_b)
            self.embed_dim, self.psi_width = E, hh
            self.w_hh = (
                torch.stack([g.get_parameter("weight_hh_l0"), g.get_parameter("weight_hh_l0_reverse")])
                .transpose(1, 2)
                .contiguous()
            )  # (2, H', 3H')
            p = model.phi
            self.phi = [
                tuple(
                    p.get_parameter(f"{k}_l{layer}").clone()
                    for k in ("weight_ih", "weight_hh", "bias_ih", "bias_hh")
                )
                for layer in range(p.num_layers)
            ]
            self.w_init, self.b_init = model.init_hidden.weight.T.contiguous(), model.init_hidden.bias.clone()
            o1, o2 = _layers(model.omega)
            H = model.cfg.hidden
            self.w_oa, self.w_oq = o1.weight[:, :H].T.contiguous(), o1.weight[:, H:].T.contiguous()
            self.b_o1 = o1.bias.clone()
            self.w_o2, self.b_o2 = o2.weight.T.contiguous(), o2.bias.clone()
            self.scale = 1.0 / math.sqrt(H) if model.cfg.attention_scale else 1.0

    @property
    def n(self) -> int:
        return self.cfg.n_control

    def decode(self, x: torch.Tensor) -> torch.Tensor:
        """F(x) (..., d) -> float32 standardized poses (..., D), in the decoder's precision."""
        return self.decoder.decode_mean(x).to(torch.float32)

    def decode_batch(self, x: torch.Tensor) -> torch.Tensor:
        """:meth:`decode` for the batched step, through W's rank factors where the decoder has
        them (GPDecoder.decode_mean_factored: the same pose to float64 rounding, 27% fewer
        multiply-adds for subject 07). Only there: a history or a relocated state is decoded by
        :meth:`decode`, as is every decode outside this step."""
        if isinstance(self.decoder, GPDecoder):
            return self.decoder.decode_mean_factored(x).to(torch.float32)
        return self.decode(x)

    def embed(self, x: torch.Tensor, pose: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Theta of states x (M, d) with poses (M, D) -> (embedding (M, E), Psi input projections
        (M, 2, 4H'): per direction the recurrence's block C (3H') and the n-gate input N (H'))."""
        hx = torch.relu(torch.addmm(self.bx1, x, self.wx1))
        hy = torch.relu(torch.addmm(self.by1, pose, self.wy1))
        join = torch.relu(torch.addmm(torch.addmm(self.bj, hx, self.wja), hy, self.wjb))
        out = torch.addmm(self.bout, join, self.wout)
        E = self.embed_dim
        return out[:, :E], out[:, E:].reshape(-1, 2, 4 * self.psi_width)

    def embed_window(self, states: torch.Tensor) -> torch.Tensor:
        """Psi input projections of latent states (..., d) -> (..., 2, 4H') (poses decoded here)."""
        flat = states.reshape(-1, states.shape[-1]).to(torch.float32)
        return self.embed(flat, self.decode(flat))[1].reshape(*states.shape[:-1], 2, -1)

    def keys(self, window: torch.Tensor) -> torch.Tensor:
        """Psi's recurrence over a window of input projections (n, B, 2, 4H'), oldest first ->
        its outputs (n, 2, B, H'): [t, 0] the forward direction's at position t, [t, 1] the
        reverse direction's at position n - 1 - t (its t-th step). :meth:`positions` lays them out
        as DYN's keys; the attention reads them as they are, which spares two copies a step."""
        hh = self.psi_width
        n = window.shape[0]
        h = window.new_zeros(2, window.shape[1], hh)
        outs = []
        for t in range(n):
            # the stacked recurrence's step t: forward reads state t, reverse state n - 1 - t
            both = torch.stack([window[t, :, 0], window[n - 1 - t, :, 1]])  # (2, B, 4H')
            g = torch.baddbmm(both[..., : 3 * hh], h, self.w_hh)
            rz = torch.sigmoid(g[..., : 2 * hh])
            cand = torch.tanh(torch.addcmul(both[..., 3 * hh :], rz[..., :hh], g[..., 2 * hh :]))
            h = torch.lerp(cand, h, rz[..., hh:])
            outs.append(h)
        return torch.stack(outs)

    @staticmethod
    def positions(outs: torch.Tensor) -> torch.Tensor:
        """:meth:`keys`' outputs as DYN's keys = values (B, n, H), position-major."""
        return torch.cat([outs[:, 0], outs[:, 1].flip(0)], dim=-1).transpose(0, 1)

    def initial_state(self, outs: torch.Tensor) -> torch.Tensor:
        """Phi's h_0 (layers, B, H) from Psi's outputs (see :meth:`keys`), as DYN.initial_state:
        the mean over positions does not care in which order the reverse outputs come."""
        mean = outs.mean(dim=0)  # (2, B, H')
        h0 = torch.tanh(torch.addmm(self.b_init, torch.cat([mean[0], mean[1]], dim=-1), self.w_init))
        # stacked as advance() stacks its result: the same strides (a compiled step guards on them)
        return torch.stack(h0.chunk(len(self.phi), dim=-1))

    def advance(
        self, x: torch.Tensor, e_x: torch.Tensor, h: torch.Tensor, keys: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Phi and Omega: state x (B, d), its embedding (B, E), Phi's state (layers, B, H) and
        Psi's outputs (n, 2, B, H') -> (X_{t+1} (B, d), Phi's next state)."""
        inp, hs = e_x, []
        for layer, (w_ih, w_hh, b_ih, b_hh) in enumerate(self.phi):
            inp = torch.gru_cell(inp, h[layer], w_ih, w_hh, b_ih, b_hh)
            hs.append(inp)
        q = inp
        hh = self.psi_width
        if self.attend:
            # q . key_p = q_fwd . outs[p, 0] + q_rev . outs[n - 1 - p, 1]
            s = (keys * torch.stack([q[:, :hh], q[:, hh:]])).sum(-1)  # (n, 2, B)
            w = torch.softmax((s[:, 0] + s[:, 1].flip(0)) * self.scale, dim=0)  # (n, B) by position
            parts = (torch.stack([w, w.flip(0)], dim=1).unsqueeze(-1) * keys).sum(0)  # (2, B, H')
        else:
            parts = keys.mean(dim=0)
        q_atn = torch.cat([parts[0], parts[1]], dim=-1)
        hid = torch.relu(torch.addmm(torch.addmm(self.b_o1, q_atn, self.w_oa), q, self.w_oq))
        out = torch.addmm(self.b_o2, hid, self.w_o2)
        return (x + out if self.predict_delta else out), torch.stack(hs)
