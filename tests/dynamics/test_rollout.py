from __future__ import annotations

import torch

from motionmanifold.dynamics.config import NetworkConfig
from motionmanifold.dynamics.latent import LinearDecoder
from motionmanifold.dynamics.network import DYN
from motionmanifold.dynamics.rollout import autoregress, stability
from motionmanifold.manifold.decoder import GPDecoder
from motionmanifold.manifold.kernels import RBFParams

D64 = torch.float64


def circle_decoder() -> GPDecoder:
    t = torch.linspace(0, 2 * torch.pi, 40, dtype=D64)[:-1]
    X = torch.stack([torch.cos(t), torch.sin(t)], dim=1)
    Y = torch.stack([torch.cos(t), torch.sin(t), torch.cos(2 * t)], dim=1)
    p = RBFParams(
        torch.tensor(0.0, dtype=D64), torch.full((2,), -1.0, dtype=D64), torch.tensor(-6.0, dtype=D64)
    )
    return GPDecoder.from_training(X, Y, p)


def test_autoregress_shapes_and_default_control() -> None:
    torch.manual_seed(0)
    dec = circle_decoder()
    model = DYN(2, 3, NetworkConfig(hidden=8, embed=8, mlp_hidden=8, n_control=4))
    hist = torch.randn(5, 4, 2, dtype=D64) * 0.1
    path = autoregress(model, dec, hist, 30)
    assert path.shape == (5, 30, 2) and bool(torch.isfinite(path).all())
    # deterministic (eval mode, no dropout) and causal: a longer rollout starts the same way
    torch.testing.assert_close(autoregress(model, dec, hist, 10), path[:, :10])


def test_stability_flags_frozen_and_off_manifold_paths() -> None:
    dec = circle_decoder()
    t = torch.arange(300, dtype=D64) * 0.05
    walking = torch.stack([torch.cos(t), torch.sin(t)], dim=1)
    frozen = walking.clone()
    frozen[100:] = frozen[100]
    away = walking.clone()
    # from frame 200 on a circle of radius 5, far from every training point (high variance) but
    # still moving (5x the data's step), so only the variance rule can flag it
    away[200:] *= 5.0
    paths = torch.stack([walking, frozen, away])
    var = dec.decode_variance(paths).numpy()
    assert var[2, 199] < 0.5 < var[2, 200]  # the input really crosses the limit at frame 200
    # a data step a little below the path's (chords of 0.05 rad, 0.04999): no window sits on the limit
    st = stability(paths, var, data_step=0.045, max_variance=0.5)
    assert st.stable_frames[0] == 300
    # frozen from step 100 on: the 60-step window starting at j holds 100 - j moving steps, and the
    # first whose mean is below 0.1 x 0.045 is j = 95 (5 x 0.05 / 60 = 0.0042; j = 94: 0.0050)
    assert st.stable_frames[1] == 95
    assert st.stable_frames[2] == 200
    assert st.step_ratio[0] > 0.9 and st.step_ratio[1] == 0.0
    assert st.variance[2] > st.variance[0]
    lin = LinearDecoder(torch.eye(2, 3, dtype=D64).numpy(), torch.zeros(3, dtype=D64).numpy())
    assert (
        stability(walking[None], lin.decode_variance(walking[None]).numpy(), 0.05, 0.5).stable_frames[0]
        == 300
    )
