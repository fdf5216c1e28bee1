"""The streaming step is DYN's own function, regrouped: every piece against the network's, and
the whole on the ``meta`` device (where a tensor left on the CPU fails) as a GPU would run it."""

from __future__ import annotations

import shutil
from copy import deepcopy

import pytest
import torch

from motionmanifold.control.controller import Controller
from motionmanifold.dynamics.config import NetworkConfig
from motionmanifold.dynamics.data import FrameTables
from motionmanifold.dynamics.fused import FUSED_BATCH
from motionmanifold.dynamics.latent import LatentSpace, LinearDecoder
from motionmanifold.dynamics.network import DYN
from motionmanifold.dynamics.streaming import StreamingDYN
from motionmanifold.manifold.io import Manifold

D_LATENT, D_POSE = 3, 7


def psi_inputs(model: DYN, e: torch.Tensor) -> torch.Tensor:
    """Psi's input projections W_ih e + b_ih of both directions, from nn.GRU's own weights."""
    g = model.psi
    return torch.stack(
        [e @ g.weight_ih_l0.T + g.bias_ih_l0, e @ g.weight_ih_l0_reverse.T + g.bias_ih_l0_reverse], dim=-2
    )


def as_psi_inputs(model: DYN, gi: torch.Tensor) -> torch.Tensor:
    """The streaming layout (..., 2, 4H') (r, z inputs + b_hr,z; b_hn; n input) back to W_ih e + b_ih."""
    g, hh = model.psi, model.psi.hidden_size
    b_hh = torch.stack([g.bias_hh_l0, g.bias_hh_l0_reverse])  # (2, 3H')
    torch.testing.assert_close(
        gi[..., 2 * hh : 3 * hh], b_hh[:, 2 * hh :].expand_as(gi[..., 2 * hh : 3 * hh])
    )
    return torch.cat([gi[..., : 2 * hh] - b_hh[:, : 2 * hh], gi[..., 3 * hh :]], dim=-1)


def decoder() -> LinearDecoder:
    g = torch.Generator().manual_seed(1)
    return LinearDecoder(
        torch.randn(D_LATENT, D_POSE, generator=g).numpy(), torch.randn(D_POSE, generator=g).numpy()
    )


@pytest.mark.parametrize(
    "cfg",
    [
        NetworkConfig(hidden=16, embed=12, mlp_hidden=20, n_control=5),
        NetworkConfig(
            hidden=8, embed=8, mlp_hidden=8, n_control=3, variant="no-attention", predict_delta=False
        ),
        NetworkConfig(hidden=8, embed=8, mlp_hidden=8, n_control=1, attention_scale=False),
    ],
)
def test_each_piece_equals_the_network(cfg: NetworkConfig) -> None:
    torch.manual_seed(0)
    model = DYN(D_LATENT, D_POSE, cfg).eval()
    for p in model.parameters():  # away from the initialisation's symmetric small weights
        p.data.add_(0.3 * torch.randn_like(p))
    dec = decoder()
    net = StreamingDYN(model, dec)
    B, n = 6, cfg.n_control
    x = torch.randn(B, n, D_LATENT)
    y = dec.decode_mean(x).float()
    with torch.no_grad():
        e_ref = model.theta(x, y)
        e, gi = net.embed(x.reshape(-1, D_LATENT), y.reshape(-1, D_POSE))
        torch.testing.assert_close(e.reshape(B, n, -1), e_ref, atol=1e-5, rtol=1e-5)
        want = psi_inputs(model, e_ref)
        torch.testing.assert_close(as_psi_inputs(model, gi.reshape(B, n, 2, -1)), want, atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(as_psi_inputs(model, net.embed_window(x)), want, atol=1e-5, rtol=1e-5)
        # Psi's recurrence on the projections is nn.GRU's (both directions, every position)
        keys_ref = model.control_keys(e_ref)  # (B, n, H)
        keys = net.keys(gi.reshape(B, n, 2, -1).transpose(0, 1))  # (n, 2, B, H')
        torch.testing.assert_close(net.positions(keys), keys_ref, atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(
            net.initial_state(keys), model.initial_state(keys_ref), atol=1e-5, rtol=1e-5
        )
        # Phi and Omega: one step of the network from the same state and control
        h = torch.randn(2, B, cfg.hidden)
        x_t, y_t = x[:, -1], y[:, -1]
        want, h_want = model.step(x_t, y_t, x, y, h)
        got, h_got = net.advance(x_t, e.reshape(B, n, -1)[:, -1], h, keys)
        torch.testing.assert_close(got, want, atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(h_got, h_want, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("batch", [1, 3, FUSED_BATCH, FUSED_BATCH + 1, 40])
def test_the_controller_is_the_network_stepped_at_every_batch_size(batch: int) -> None:
    """The controller's frames are DYN.step's (nn.GRU) under default control and under a target,
    for batches on both sides of where it switches from the fused step to torch's."""
    torch.manual_seed(2)
    cfg = NetworkConfig(hidden=16, embed=16, mlp_hidden=16, n_control=4)
    model = DYN(D_LATENT, D_POSE, cfg).eval()
    dec = decoder()
    hist = torch.randn(batch, cfg.n_control, D_LATENT)
    target_states = torch.randn(batch, cfg.n_control, D_LATENT)
    c = Controller(model, dec, hist)
    target = c.embed(target_states)
    cx, cy = hist.clone(), dec.decode_mean(hist).float()
    x, y, h = cx[:, -1], cy[:, -1], None
    ty = dec.decode_mean(target_states).float()
    with torch.no_grad():
        for k in range(12):
            under_target = k >= 6
            frame = c.step(target if under_target else None)
            if under_target:
                x, h = model.step(x, y, target_states, ty, h)
            else:
                x, h = model.step(x, y, cx, cy, h)
            y = dec.decode_mean(x).float()
            cx = torch.cat([cx[:, 1:], x[:, None]], dim=1)
            cy = torch.cat([cy[:, 1:], y[:, None]], dim=1)
            torch.testing.assert_close(frame.latent, x, atol=1e-5, rtol=1e-5)
            torch.testing.assert_close(frame.pose, y, atol=1e-5, rtol=1e-5)


def test_the_step_and_the_frame_tables_stay_on_the_models_device(manifold: Manifold) -> None:
    """On ``meta`` every operation mixing a meta tensor with a CPU one fails, as on a GPU: the
    PCA decoder follows the manifold's device, the frame tables decode there, and a controller
    made from CPU histories steps there."""
    meta = torch.device("meta")
    m = deepcopy(manifold)
    m.model.decoder.to(meta)
    latent = LatentSpace.from_manifold(m, "pca")
    assert isinstance(latent.decoder, LinearDecoder) and latent.decoder.W.device == meta
    tables = FrameTables.build(latent, meta)
    assert {t.device for t in (tables.X, tables.Y, tables.X_in, tables.FX_in)} == {meta}
    gp = LatentSpace.from_manifold(m, "gplvm")
    assert FrameTables.build(gp, meta).FX_in.device == meta
    cfg = NetworkConfig(hidden=8, embed=8, mlp_hidden=8, n_control=3)
    model = DYN(latent.dim, latent.pose_dim, cfg).to(meta)
    c = Controller(model, latent.decoder, torch.zeros(2, cfg.n_control, latent.dim))
    frame = c.step(c.embed(torch.zeros(cfg.n_control, latent.dim)))
    frame = c.step()
    assert frame.latent.device == meta and frame.pose.shape == (2, latent.pose_dim)


def _compile_toolchain() -> str | None:
    """Why torch.compile cannot build C++ here (no compiler, no Python headers), or None."""
    if not (shutil.which("g++") or shutil.which("clang++")):
        return "no C++ compiler (g++ or clang++)"
    try:
        torch.compile(lambda x: x * 2.0 + 1.0, options={"cpp_wrapper": True})(torch.ones(3))
    except Exception as e:  # the toolchain, not the code under test
        return f"torch.compile cannot build here: {str(e).splitlines()[0][:200]}"
    return None


def test_a_compiled_step_is_the_plain_step_and_compiles_once() -> None:
    """``compile=True`` gives the plain step's frames, under default and target control alike,
    from one compiled graph (a stride or dispatch-key change between steps would recompile)."""
    from torch._dynamo.utils import counters

    missing = _compile_toolchain()
    if missing:
        pytest.skip(missing)

    torch.manual_seed(4)
    cfg = NetworkConfig(hidden=16, embed=16, mlp_hidden=16, n_control=4)
    model = DYN(D_LATENT, D_POSE, cfg).eval()
    dec = decoder()
    hist = torch.randn(1, cfg.n_control, D_LATENT)
    plain, fast = Controller(model, dec, hist), Controller(model, dec, hist, compile=True)
    target = torch.randn(cfg.n_control, D_LATENT)
    t_plain, t_fast = plain.embed(target), fast.embed(target)
    graphs = counters["stats"]["unique_graphs"]
    for k in range(14):
        a = plain.step(t_plain if 5 <= k < 9 else None)
        b = fast.step(t_fast if 5 <= k < 9 else None)
        torch.testing.assert_close(b.latent, a.latent, atol=1e-5, rtol=1e-5)
    assert fast._compiled is not None, "torch.compile failed (is a C++ compiler installed?)"
    assert counters["stats"]["unique_graphs"] - graphs == 1


def test_a_step_that_fails_to_compile_falls_back_with_a_warning(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    def broken(fn: object, **kwargs: object) -> object:
        def call(*args: object) -> object:
            raise RuntimeError("no C++ compiler\nsecond line")

        return call

    monkeypatch.setattr(torch, "compile", broken)
    cfg = NetworkConfig(hidden=8, embed=8, mlp_hidden=8, n_control=2)
    model = DYN(D_LATENT, D_POSE, cfg).eval()
    hist = torch.randn(2, cfg.n_control, D_LATENT)
    plain, fast = Controller(model, decoder(), hist), Controller(model, decoder(), hist, compile=True)
    for _ in range(3):
        torch.testing.assert_close(fast.step().latent, plain.step().latent)
    assert fast._compiled is None
    assert [r.getMessage() for r in caplog.records] == [
        "controller: torch.compile failed (no C++ compiler); stepping without it"
    ]
