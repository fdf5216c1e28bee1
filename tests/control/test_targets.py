"""Control by a motion file the model never saw: projection into the manifold, the track it makes,
and the refusal of files that cannot be one."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from motionmanifold.control.context import SynthesisContext
from motionmanifold.control.run import add_file_targets
from motionmanifold.control.schedule import ControlSegment, Start, parse_control
from motionmanifold.control.synthesis import SynthesisConfig, synthesize
from motionmanifold.control.targets import load_file_target
from motionmanifold.dynamics.latent import LatentSpace
from motionmanifold.dynamics.run import TrainedDynamics
from motionmanifold.errors import MotionManifoldError
from motionmanifold.features.pose import encode
from motionmanifold.mocap.bvh import write_bvh
from motionmanifold.mocap.dataset import MocapDataset


@pytest.fixture
def ctx(trained: TrainedDynamics) -> SynthesisContext:
    return SynthesisContext(trained.model, trained.latent, recipe="tracking")


def test_parse_file_targets() -> None:
    s = parse_control("300:walks/07_08.amc")
    assert s.trial == "walks/07_08.amc" and s.count is None and s.point is None
    assert parse_control("3:a+b.bvh").trial == "a+b.bvh"  # a "+" in a file name is not a count
    assert parse_control("3:1,2.BVH").trial == "1,2.BVH"


def test_an_unseen_trial_becomes_a_track_near_its_own_poses(
    ctx: SynthesisContext, data_dir: Path, dataset60: MocapDataset
) -> None:
    """07_08 is not in the test manifold (07_04 and 07_12): projected, its latents decode to poses
    close to its own, and a synthesis controlled by it follows its rows."""
    f = ctx.latent.frames
    path = data_dir / "07_08.amc"
    t = load_file_target(path, f, ctx.latent.decoder, ctx.latent.X, ctx.n, "07_08.amc")
    motion = dataset60["07_08"]
    assert t.latents.shape == (motion.n_frames, ctx.latent.dim) and np.all(np.isfinite(t.latents))
    assert t.speed == pytest.approx(motion.mean_forward_speed())
    assert t.phase is not None and 0.0 <= t.phase.min() and t.phase.max() < 1.0 and 30 < t.period < 120
    assert t.warning is None  # 1.35 m/s, between the two trials
    # the projection decodes nearer to 07_08's own poses than its start guess does, the latent of the
    # nearest training pose
    y = f.stats.standardize(encode(motion, f.layout)[0])
    cols = ctx.latent.decoder.columns.numpy()  # type: ignore[attr-defined]
    dec = ctx.latent.decoder.decode_mean(torch.as_tensor(t.latents)).detach().numpy()
    nearest = np.argmin(((y[:, None, cols] - f.Y[None, :, cols]) ** 2).sum(-1), axis=1)
    start = ctx.latent.decoder.decode_mean(torch.as_tensor(ctx.latent.X[nearest])).detach().numpy()
    assert np.mean((dec - y)[:, cols] ** 2) < np.mean((start - y)[:, cols] ** 2)
    warnings = add_file_targets(ctx, (ControlSegment(10, None, trial=str(path)),))
    assert warnings == [] and ctx.track_names[-1] == str(path)
    seg = ControlSegment(10, None, trial=str(path))
    s = synthesize(ctx, [Start(trial="07_04", phase=0.2)], [[seg]], SynthesisConfig(frames=40))
    assert set(s.control[0, 10:]) == {str(path)} and np.all(np.isfinite(s.latents))
    # its rows sit after the training rows, in the track table
    N = len(f.Y)
    assert ctx.track_X.shape[0] == N + len(t.latents) and ctx.tracks.allowed.shape == (
        len(f.names) + 1,
        N + len(t.latents),
    )


def test_bad_target_files(ctx: SynthesisContext, dataset60: MocapDataset, tmp_path: Path) -> None:
    f = ctx.latent.frames

    def load(p: Path) -> object:
        return load_file_target(p, f, ctx.latent.decoder, ctx.latent.X, ctx.n)

    with pytest.raises(MotionManifoldError, match="no such file"):
        load(tmp_path / "missing.bvh")
    empty = tmp_path / "empty.bvh"
    empty.write_text("")
    with pytest.raises(MotionManifoldError, match="empty\\.bvh"):
        load(empty)
    short = tmp_path / "short.bvh"
    write_bvh(dataset60["07_08"].slice(0, ctx.n), short)
    with pytest.raises(MotionManifoldError, match="needs at least"):
        load(short)
    other = tmp_path / "other.bvh"
    write_bvh(dataset60["07_08"].slice(0, 40), other)
    other.write_text(other.read_text().replace("lhumerus", "lupperarm"))
    with pytest.raises(MotionManifoldError, match="skeleton is not the manifold's"):
        load(other)
    # a fast target: the brisk 07_12 sped up 1.5x lies beyond the data's range -> a warning
    fast = tmp_path / "fast.bvh"
    m = dataset60["07_12"]
    write_bvh(replace(m.resample(m.fps / 1.5), fps=m.fps), fast)
    t = load_file_target(fast, f, ctx.latent.decoder, ctx.latent.X, ctx.n)
    assert t.warning is not None and "outside the training trials'" in t.warning


def test_file_targets_need_a_gplvm_manifold(trained: TrainedDynamics, data_dir: Path) -> None:
    pca = LatentSpace("pca", trained.latent.X, trained.latent.frames, trained.latent.decoder)
    ctx = SynthesisContext(trained.model, pca, recipe="tracking")
    with pytest.raises(MotionManifoldError, match="no projection"):
        add_file_targets(ctx, (ControlSegment(10, 5, trial=str(data_dir / "07_08.amc")),))
