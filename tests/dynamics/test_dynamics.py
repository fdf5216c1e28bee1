from __future__ import annotations

import csv
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from motionmanifold.dynamics.config import NetworkConfig, TrainConfig
from motionmanifold.dynamics.data import FrameTables, history_index, make_windows
from motionmanifold.dynamics.latent import LatentSpace, LinearDecoder
from motionmanifold.dynamics.network import DYN
from motionmanifold.dynamics.rollout import autoregress
from motionmanifold.dynamics.run import TrainOptions, dynamics_dir, train_run
from motionmanifold.dynamics.train import CHECKPOINT, MODEL, _rollout, load_checkpoint, train, window_loss
from motionmanifold.errors import MotionManifoldError
from motionmanifold.manifold.io import Manifold, save_manifold

SMALL = NetworkConfig(hidden=16, embed=16, mlp_hidden=16, n_control=4)
QUICK = TrainConfig(epochs=3, window=8, batch_size=16, lr=3e-3)


@pytest.fixture(scope="module")
def latent(manifold: Manifold) -> LatentSpace:
    return LatentSpace.from_manifold(manifold)


@pytest.fixture
def run_dir(manifold: Manifold, tmp_path: Path) -> Path:
    run = tmp_path / "run"
    run.mkdir()
    save_manifold(manifold, run / "manifold.npz")
    return run


def test_windows_stay_in_their_trial_and_hold_out_the_end() -> None:
    bounds = (0, 50, 90)
    tr, va = make_windows(bounds, window=8, n_control=4, validation_fraction=0.2)
    for w in (tr, va):
        last_target = w.inputs[:, -1] + 1
        first = w.inputs[:, 0]
        same_trial = (first < 50) == (last_target < 50)
        assert bool(same_trial.all())
        assert bool((w.controls[:, :, -1] == w.inputs).all())  # the history ends at the current state
    # trial 1: frames 0-49, validation from frame 40; windows train on 0..40 only
    assert int(tr.inputs[tr.inputs[:, 0] < 50].max() + 1) <= 40
    assert bool(((va.inputs[:, 0] >= 39) & (va.inputs[:, 0] < 50) | (va.inputs[:, 0] >= 81)).all())
    np.testing.assert_array_equal(history_index(50, 52, 4), [50, 50, 51, 52])


def test_step_matches_the_teacher_forced_window(latent: LatentSpace) -> None:
    torch.manual_seed(0)
    model = DYN(latent.dim, latent.pose_dim, SMALL).eval()
    tables = FrameTables.build(latent, torch.device("cpu"))
    tr, _ = make_windows(latent.frames.bounds, 8, SMALL.n_control, 0.2)
    inp, ctl = tr.inputs[:3], tr.controls[:3]
    with torch.no_grad():
        full = model(tables.X[inp], tables.FX_in[inp], tables.X[ctl], tables.FX_in[ctl])
        h = None
        steps = []
        for i in range(8):
            x, h = model.step(
                tables.X[inp[:, i]], tables.FX_in[inp[:, i]], tables.X[ctl[:, i]], tables.FX_in[ctl[:, i]], h
            )
            steps.append(x)
    assert full.shape == (3, 8, latent.dim)
    # every step, not only the first: step 0 matches even when the GRU state is dropped between
    # steps, the later ones only if step carries it as the window's forward pass does
    torch.testing.assert_close(torch.stack(steps, 1), full)


def test_attention_weights_and_the_equal_weight_ablation() -> None:
    q = torch.tensor([[1.0, 0.0]])
    keys = torch.tensor([[[10.0, 0.0], [0.0, 1.0], [-1.0, 0.0]]])
    full = DYN(3, 5, NetworkConfig(hidden=2, embed=4, mlp_hidden=4, attention_scale=False))
    ablated = DYN(3, 5, NetworkConfig(hidden=2, embed=4, mlp_hidden=4, variant="no-attention"))
    torch.testing.assert_close(full.attention(q, keys), torch.tensor([[10.0, 0.0]]), atol=1e-3, rtol=0)
    torch.testing.assert_close(ablated.attention(q, keys), keys.mean(dim=1))


def test_loss_is_eq_11(latent: LatentSpace) -> None:
    model = DYN(latent.dim, latent.pose_dim, SMALL).eval()
    tables = FrameTables.build(latent, torch.device("cpu"))
    tr, _ = make_windows(latent.frames.bounds, 8, SMALL.n_control, 0.2)
    inp, ctl = tr.inputs[:4], tr.controls[:4]
    with torch.no_grad():
        loss, lat, pose = window_loss(model, latent.decoder, tables, inp, ctl, 0.1)
        pred = model(tables.X[inp], tables.FX_in[inp], tables.X[ctl], tables.FX_in[ctl])
        y = latent.decoder.decode_mean(pred.double()).float()
    assert float(lat) == pytest.approx(float(((pred - tables.X[inp + 1]) ** 2).sum(-1).mean()), rel=1e-5)
    assert float(pose) == pytest.approx(float(((y - tables.Y[inp + 1]) ** 2).sum(-1).mean()), rel=1e-5)
    assert float(loss) == pytest.approx(float(lat) + 0.1 * float(pose), rel=1e-6)


def test_training_learns_and_is_deterministic(latent: LatentSpace, tmp_path: Path) -> None:
    m1, log1 = train(latent, SMALL, QUICK, tmp_path / "a")
    m2, log2 = train(latent, SMALL, QUICK, tmp_path / "b")
    assert log1[-1].train_loss < log1[0].train_loss
    # a falling loss alone says little: the model must beat the stay-put predictor x_{t+1} = x_t on
    # the held-out windows (eq. 11 with the same pose weight); 3 epochs give 0.233 against 0.293
    tables = FrameTables.build(latent, torch.device("cpu"))
    _, va = make_windows(latent.frames.bounds, QUICK.window, SMALL.n_control, QUICK.validation_fraction)
    with torch.no_grad():
        still = tables.X[va.inputs]
        pose = latent.decoder.decode_mean(still.double()).float()
        stay_put = ((still - tables.X[va.inputs + 1]) ** 2).sum(-1).mean() + QUICK.pose_weight * (
            (pose - tables.Y[va.inputs + 1]) ** 2
        ).sum(-1).mean()
    assert log1[-1].val_loss < 0.9 * float(stay_put)
    assert np.isfinite(log1[-1].val_loss) and log1[-1].lr < log1[0].lr  # lr decays each epoch
    for (k, a), b in zip(m1.state_dict().items(), m2.state_dict().values(), strict=True):
        assert torch.equal(a, b), k
    assert [e.train_loss for e in log1] == [e.train_loss for e in log2]


def test_resume_ends_with_the_same_weights(latent: LatentSpace, tmp_path: Path) -> None:
    whole, _ = train(latent, SMALL, QUICK, tmp_path / "whole")

    class Killed(Exception):
        pass

    def kill_after_two(e: object) -> None:
        if e.epoch == 2:
            raise Killed

    with pytest.raises(Killed):
        train(latent, SMALL, QUICK, tmp_path / "cut", progress=kill_after_two)
    assert load_checkpoint(tmp_path / "cut" / CHECKPOINT)["epoch"] == 2
    resumed, log = train(latent, SMALL, QUICK, tmp_path / "cut", resume=True)
    assert [e.epoch for e in log] == [1, 2, 3]
    for (k, a), b in zip(whole.state_dict().items(), resumed.state_dict().values(), strict=True):
        assert torch.equal(a, b), k


def test_rollout_loss_feeds_back_the_models_own_predictions(latent: LatentSpace) -> None:
    """With ``rollout=k`` a window's first T - k steps are teacher-forced and its last k are the
    model's own rollout, the same as synthesis under default control (dynamics/rollout.py)."""
    torch.manual_seed(0)
    model = DYN(latent.dim, latent.pose_dim, SMALL).eval()
    tables = FrameTables.build(latent, torch.device("cpu"))
    tr, _ = make_windows(latent.frames.bounds, 8, SMALL.n_control, 0.2)
    inp, ctl = tr.inputs[:3], tr.controls[:3]
    rows, where = torch.unique(ctl, return_inverse=True)
    X, FX = tables.X_in[rows], tables.FX_in[rows]
    with torch.no_grad():
        forced = model(tables.X[inp], tables.FX_in[inp], tables.X[ctl], tables.FX_in[ctl])
        part = _rollout(model, latent.decoder, X, FX, where, 4)
        whole = _rollout(model, latent.decoder, X, FX, where, 8)
        synthesis = autoregress(model, latent.decoder, tables.X[ctl[:, 0]].double(), 8)
        losses = [float(window_loss(model, latent.decoder, tables, inp, ctl, 0.1, k)[0]) for k in (0, 4)]
    torch.testing.assert_close(part[:, :4], forced[:, :4])
    assert float((part[:, 4:] - forced[:, 4:]).abs().amin(dim=(0, 2)).min()) > 1e-3  # fed back
    torch.testing.assert_close(whole, synthesis, atol=1e-5, rtol=1e-5)
    assert losses[1] != pytest.approx(losses[0], rel=1e-3)  # window_loss uses the rollout


def test_rollout_training_runs(latent: LatentSpace, tmp_path: Path) -> None:
    cfg = TrainConfig(epochs=1, window=8, batch_size=16, lr=3e-3, rollout=4)
    rolled, log = train(latent, SMALL, cfg, tmp_path / "r")
    assert np.isfinite(log[0].train_loss)
    # the option reaches the training loop: from the same seed, teacher forcing trains another model
    # and logs another (lower: its inputs are the data) training loss
    forced, log0 = train(latent, SMALL, replace(cfg, rollout=0), tmp_path / "t")
    assert log[0].train_loss > 1.5 * log0[0].train_loss
    assert any(
        not torch.equal(a, b)
        for a, b in zip(rolled.state_dict().values(), forced.state_dict().values(), strict=True)
    )


def test_no_gplvm_latent_is_pca_with_a_linear_decoder(manifold: Manifold) -> None:
    lat = LatentSpace.from_manifold(manifold, "pca")
    assert isinstance(lat.decoder, LinearDecoder) and lat.X.shape == manifold.X.shape
    Y = lat.decoder.decode_mean(torch.as_tensor(lat.X)).numpy()
    resid = ((Y - manifold.frames.Y) ** 2).sum() / (manifold.frames.Y**2).sum()
    assert 0 < resid < 1  # a rank-d approximation, better than nothing


def test_train_run_outputs_and_refusals(run_dir: Path) -> None:
    opts = TrainOptions(run=run_dir, network=SMALL, train=TrainConfig(epochs=2, window=8, batch_size=16))
    out = train_run(opts)
    assert out == dynamics_dir(run_dir, "full")
    for name in (MODEL, CHECKPOINT, "losses.csv", "losses.png", "config.json"):
        assert (out / name).is_file(), name
    rows = list(csv.DictReader((out / "losses.csv").open()))
    assert [int(r["epoch"]) for r in rows] == [1, 2] and all(float(r["val_loss"]) > 0 for r in rows)
    with pytest.raises(MotionManifoldError, match="--force"):
        train_run(opts)
    train_run(TrainOptions(run=run_dir, network=SMALL, train=opts.train, force=True))
    with pytest.raises(MotionManifoldError, match=r"no manifold\.npz"):
        train_run(TrainOptions(run=run_dir / "nope", network=SMALL))


def test_train_cli_bad_input(run_dir: Path) -> None:
    def cli(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-m", "motionmanifold", "train", *args],
            capture_output=True,
            text=True,
            timeout=120,
        )

    r = cli(str(run_dir), "--variant", "bogus")
    assert r.returncode == 2 and "variant" in r.stderr and "Traceback" not in r.stderr
    r = cli(str(run_dir / "missing"))
    assert r.returncode == 2 and "fit" in r.stderr
    r = cli(str(run_dir), "--recipe", "bogus")
    assert r.returncode == 2 and "--recipe" in r.stderr and "Traceback" not in r.stderr
    r = cli(str(run_dir), "--recipe", "paper", "--track-align", "trail")
    assert r.returncode == 2 and "--track-align is an option of --recipe tracking" in r.stderr
    r = cli(str(run_dir), "--track-align", "phase")
    assert (
        r.returncode == 2
        and "align must be nearest, trail or trail-default" in r.stderr
        and "Traceback" not in r.stderr
    )
    for recipe in ("paper", "tracking"):
        folder = dynamics_dir(run_dir, "full", recipe)
        folder.mkdir()
        (folder / CHECKPOINT).write_bytes(b"half written")
        r = cli(str(run_dir), "--recipe", recipe, "--resume", "--epochs", "1")
        assert r.returncode == 2 and "checkpoint" in r.stderr and "Traceback" not in r.stderr
        assert str(folder) in r.stderr
