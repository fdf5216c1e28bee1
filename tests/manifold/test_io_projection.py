from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from motionmanifold.errors import MotionManifoldError
from motionmanifold.features.frames import PoseFrames
from motionmanifold.manifold import io as io_module
from motionmanifold.manifold.gplvm import GPLVMConfig, fit_gplvm
from motionmanifold.manifold.io import Manifold, load_manifold, save_manifold
from motionmanifold.manifold.projection import project
from motionmanifold.mocap.dataset import MocapDataset


@pytest.fixture(scope="module")
def small(dataset60: MocapDataset) -> Manifold:
    """A quick manifold of two real trials (every other frame), enough to test the plumbing."""
    ds = MocapDataset(dataset60.root, (dataset60["07_04"], dataset60["07_12"]), dataset60.hashes)
    frames = PoseFrames.from_dataset(ds)
    model = fit_gplvm(
        frames.Y, GPLVMConfig(max_iters=40, warm_start_stride=2, warm_start_iters=40), segments=frames.bounds
    )
    return Manifold(model, frames)


def test_save_load_round_trip(small: Manifold, tmp_path: Path) -> None:
    path = tmp_path / "m.npz"
    save_manifold(small, path)
    back = load_manifold(path)
    assert back.frames.names == small.frames.names
    np.testing.assert_array_equal(back.X, small.X)
    np.testing.assert_array_equal(back.frames.stats.std, small.frames.stats.std)
    assert back.model.config == small.model.config
    assert back.data_hash() == small.data_hash()
    x = torch.randn(5, 3, dtype=torch.float64)
    torch.testing.assert_close(back.decoder.decode_mean(x), small.decoder.decode_mean(x), rtol=0, atol=1e-12)
    torch.testing.assert_close(
        back.decoder.decode_variance(x), small.decoder.decode_variance(x), rtol=0, atol=1e-12
    )
    # the file is self-contained: it decodes a trial back to motion on the right skeleton
    m = back.frames.decode_trial("07_12")
    assert m.n_frames == 122 and m.skeleton.names == small.frames.skeleton.names


def test_load_refuses_foreign_or_corrupt_files(small: Manifold, tmp_path: Path) -> None:
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(MotionManifoldError, match="not a readable manifold"):
        load_manifold(bad)
    path = tmp_path / "m.npz"
    save_manifold(small, path)
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays["meta_json"]))
    meta["format"] = "motionmanifold.manifold/0"
    arrays["meta_json"] = np.array(json.dumps(meta))
    np.savez(tmp_path / "old.npz", **arrays)
    with pytest.raises(MotionManifoldError, match="format"):
        load_manifold(tmp_path / "old.npz")
    arrays["meta_json"] = np.array(json.dumps({**meta, "format": "motionmanifold.manifold/1"}))
    arrays["frames_Y"] = arrays["frames_Y"] + 1e-3
    np.savez(tmp_path / "tampered.npz", **arrays)
    with pytest.raises(MotionManifoldError, match="hash"):
        load_manifold(tmp_path / "tampered.npz")


def test_a_file_from_before_the_acceleration_prior_reads_as_fitted_without_it(
    small: Manifold, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "m.npz"
    save_manifold(
        Manifold(
            replace(small.model, config=replace(small.model.config, temporal_acceleration=5.0)), small.frames
        ),
        path,
    )
    assert load_manifold(path).model.config.temporal_acceleration == 5.0
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays["meta_json"]))
    del meta["config"]["temporal_acceleration"]
    arrays["meta_json"] = np.array(json.dumps(meta))
    np.savez(tmp_path / "older.npz", **arrays)
    # read as 0 (fitted without it), not as whatever the default of the day is
    seen: list[dict[str, object]] = []

    def spy(**kwargs: object) -> GPLVMConfig:
        seen.append(kwargs)
        return GPLVMConfig(**kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(io_module, "GPLVMConfig", spy)
    assert load_manifold(tmp_path / "older.npz").model.config.temporal_acceleration == 0.0
    assert seen and seen[-1]["temporal_acceleration"] == 0.0


def test_projection_recovers_training_latents(small: Manifold) -> None:
    dec = small.decoder
    X = torch.as_tensor(small.X)
    Y = torch.as_tensor(small.frames.Y)
    idx = torch.arange(0, Y.shape[0], 17)
    x_star, nll = project(dec, Y[idx], X, Y)
    assert torch.isfinite(nll).all()
    # the projected point decodes to the pose at least as well as the training latent it started from
    err_star = (dec.decode_mean(x_star) - Y[idx]).pow(2).sum(-1)
    err_train = (dec.decode_mean(X[idx]) - Y[idx]).pow(2).sum(-1)
    assert bool((err_star <= err_train * 1.05 + 1e-9).all())


def test_projection_of_an_unseen_pose(small: Manifold, dataset60: MocapDataset) -> None:
    from motionmanifold.features.pose import encode

    # poses of a trial that is not in the manifold: the optimum beats its nearest-neighbour start
    feats, _ = encode(dataset60["07_10"], small.frames.layout)
    y = torch.as_tensor(small.frames.stats.standardize(feats[40:45]))
    X, Y = torch.as_tensor(small.X), torch.as_tensor(small.frames.Y)
    _x0, nll0 = project(small.decoder, y, X, Y, iters=0)
    x_star, nll = project(small.decoder, y, X, Y)
    assert bool((nll <= nll0 + 1e-9).all()) and float((nll0 - nll).sum()) > 0
    assert float(small.decoder.decode_variance(x_star).max()) < float(small.decoder.log_variance.exp())
    rel = (small.decoder.decode_mean(x_star) - y).pow(2).mean() / y.pow(2).mean()
    assert float(rel) < 0.5


def test_projection_refuses_bad_shapes(small: Manifold) -> None:
    X = torch.as_tensor(small.X)
    Y = torch.as_tensor(small.frames.Y)
    with pytest.raises(MotionManifoldError, match="project"):
        project(small.decoder, Y[:2, :-1], X, Y)
    bad = Y[:2].clone()
    bad[0, 0] = float("nan")
    with pytest.raises(MotionManifoldError, match="NaN"):
        project(small.decoder, bad, X, Y)
