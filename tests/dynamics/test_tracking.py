"""The tracking recipe's mechanics: the track rule, the rollout samples, the loss, training."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from motionmanifold.dynamics.config import (
    TRACK_ALIGNS,
    NetworkConfig,
    TrackingConfig,
    TrainConfig,
    recipe_config,
)
from motionmanifold.dynamics.data import FrameTables, history_index
from motionmanifold.dynamics.latent import LatentSpace, decoder_in
from motionmanifold.dynamics.network import DYN
from motionmanifold.dynamics.run import TrainOptions, dynamics_dir, load_trained, train_run
from motionmanifold.dynamics.tracking import (
    BLEND,
    DEFAULT,
    HOLD,
    PAIR_MODES,
    TRANSITION,
    Samples,
    TrackTable,
    draw_samples,
    pair_lag,
    rollout_loss,
)
from motionmanifold.dynamics.train import median_pose_step, median_step, train
from motionmanifold.errors import MotionManifoldError
from motionmanifold.manifold.io import Manifold, save_manifold

SMALL = NetworkConfig(hidden=16, embed=16, mlp_hidden=16, n_control=4)
QUICK = TrackingConfig(warmup=2, horizon=6, settle=3, samples_per_epoch=64)
CPU = torch.device("cpu")


@pytest.fixture(scope="module")
def latent(manifold: Manifold) -> LatentSpace:
    return LatentSpace.from_manifold(manifold)


def test_track_table_rows_and_alignment() -> None:
    bounds = (0, 10, 30)
    t = TrackTable.build(bounds, 3, CPU, validation_fraction=0.2)
    allowed = t.allowed.numpy()
    # trial 0: rows 0..6 (the last 2 held out, and row 7 has its successor in the held-out part only)
    assert np.flatnonzero(allowed[0]).tolist() == list(range(7))
    assert np.flatnonzero(allowed[1]).tolist() == list(range(10, 25))
    assert t.history[11].tolist() == history_index(10, 11, 3).tolist() == [10, 10, 11]
    assert t.trial_of.tolist() == [0] * 10 + [1] * 20
    full = TrackTable.build(bounds, 3, CPU)
    # without a held-out part every row but a trial's last may end a window
    assert np.flatnonzero(full.allowed.numpy()[0]).tolist() == list(range(9))
    X = torch.arange(30, dtype=torch.float32)[:, None].repeat(1, 2)
    x = torch.tensor([[3.2, 3.2], [29.0, 29.0], [12.6, 12.6], [29.0, 29.0]])
    rows = full.align(x, torch.tensor([0, 0, 1, 1]), X)
    # nearest within the trial asked for, never a trial's last row (it has no successor)
    assert rows.tolist() == [3, 8, 13, 28]


def test_track_alignment_with_a_past_state_takes_the_row_going_the_same_way() -> None:
    """A trial that walks out along a line and back passes each point twice: the nearest row
    alone takes the first pass, the pair (state lag frames ago, state now) the pass that runs the
    character's way."""
    t = TrackTable.build((0, 20), 3, CPU)
    there = [float(r) for r in range(10)] + [float(19 - r) for r in range(10, 20)]  # 0..9, then 9..0
    X = torch.tensor([[p, 0.0] for p in there])
    x = torch.tensor([[3.1, 0.0], [3.1, 0.0]])
    trials = torch.tensor([0, 0])
    assert t.align(x, trials, X).tolist() == [3, 3]  # a tie, the first pass
    for lag in (1, 2):
        past = torch.tensor([[3.1 - lag, 0.0], [3.1 + lag, 0.0]])  # coming from 0, coming from 9
        assert t.align(x, trials, X, past, lag).tolist() == [3, 16]
    # K trials at once, rows (K, B): both trials are the one here
    both = t.align(x, torch.stack([trials, trials]), X, torch.tensor([[2.1, 0.0], [4.1, 0.0]]), 1)
    assert both.tolist() == [[3, 16], [3, 16]]
    with pytest.raises(ValueError, match=r"a lag of 3 frames needs 0\.\.2"):
        t.align(x, trials, X, past, 3)  # windows of 3 states reach 2 frames back


def test_samples_start_in_the_right_part_and_mix_modes() -> None:
    bounds = (0, 100, 250, 400)
    g = torch.Generator().manual_seed(0)
    cfg = TrackingConfig(transition_share=0.5, default_share=0.25)
    s = draw_samples(bounds, 4000, 5, 10, cfg, g, 0.2)
    p = np.searchsorted(np.asarray(bounds), s.start.numpy(), side="right") - 1
    lo, hi = np.asarray(bounds[:-1])[p], np.asarray(bounds[1:])[p]
    cut = hi - np.round(0.2 * (hi - lo))
    assert np.all(s.start.numpy() >= lo + 9) and np.all(s.start.numpy() + 5 < cut)
    mode = s.mode.numpy()
    assert abs(np.mean(mode == TRANSITION) - 0.5) < 0.03 and abs(np.mean(mode == DEFAULT) - 0.25) < 0.03
    track = s.track.numpy()
    assert np.all(track[mode == TRANSITION] != p[mode == TRANSITION])
    assert np.all(track[mode != TRANSITION] == p[mode != TRANSITION])
    assert set(track[mode == TRANSITION]) == {0, 1, 2}
    v = draw_samples(bounds, 500, 5, 10, cfg, g, 0.2, held_out=True)
    pv = np.searchsorted(np.asarray(bounds), v.start.numpy(), side="right") - 1
    lo, hi = np.asarray(bounds[:-1])[pv], np.asarray(bounds[1:])[pv]
    assert np.all(v.start.numpy() >= hi - np.round(0.2 * (hi - lo)) - 1)
    assert np.all(v.start.numpy() + 5 < hi)


def test_blend_samples_take_hold_samples_and_leave_the_rest_of_the_draw_alone() -> None:
    bounds = (0, 100, 250, 400, 520)
    cfg = TrackingConfig(transition_share=0.3, default_share=0.2)
    blended = replace(cfg, blend_share=0.25)
    a = draw_samples(bounds, 4000, 5, 10, cfg, torch.Generator().manual_seed(3), 0.2)
    b = draw_samples(bounds, 4000, 5, 10, blended, torch.Generator().manual_seed(3), 0.2)
    # the extra draws come after the others: starts, tracks and the other modes are unchanged
    assert torch.equal(a.start, b.start) and torch.equal(a.track, b.track)
    mode = b.mode.numpy()
    assert np.array_equal(mode[mode != BLEND], a.mode.numpy()[mode != BLEND])
    assert np.all(a.mode.numpy()[mode == BLEND] == HOLD)
    assert abs(np.mean(mode == BLEND) - 0.25) < 0.03
    p = b.track.numpy()[mode == BLEND]
    second = b.second.numpy()[mode == BLEND]
    assert np.all(np.abs(second - p) == 1) and set(second) == {0, 1, 2, 3}  # a neighbour in speed
    w = b.weight.numpy()
    assert np.all((w[mode == BLEND] > 0) & (w[mode == BLEND] < 1)) and np.all(w[mode != BLEND] == 0)
    assert np.array_equal(a.second.numpy(), a.track.numpy()) and not a.weight.any()
    with pytest.raises(MotionManifoldError, match="blend shares"):
        TrackingConfig(transition_share=0.5, default_share=0.3, blend_share=0.3)


def test_a_blend_sample_is_trained_toward_the_blend_of_the_two_tracks(latent: LatentSpace) -> None:
    """Under a blended control the loss is lower for the network that steps to the blend of the
    two tracks' successors than for one that follows the start trial's track alone."""
    dec = decoder_in(latent.decoder, "float64")
    tables = FrameTables.build(latent, CPU)
    table = TrackTable.build(latent.frames.bounds, SMALL.n_control, CPU, 0.2)
    g = torch.Generator().manual_seed(4)
    cfg = replace(QUICK, transition_share=0.0, default_share=0.0, blend_share=1.0)
    s = draw_samples(latent.frames.bounds, 64, cfg.warmup, SMALL.n_control, cfg, g, 0.2)
    assert bool((s.mode == BLEND).all())
    s = replace(s, weight=torch.full_like(s.weight, 0.5))

    class Follower(DYN):
        blend = False

        def head(self, q: torch.Tensor, keys: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
            one = tables.X[table.align(x, s.track, tables.X) + 1]
            if not self.blend:
                return one
            return torch.lerp(one, tables.X[table.align(x, s.second, tables.X) + 1], 0.5)

    torch.manual_seed(0)
    alone = Follower(latent.dim, latent.pose_dim, SMALL).eval()
    both = Follower(latent.dim, latent.pose_dim, SMALL).eval()
    both.blend = True
    args = (tables, table, s, cfg, 0.1, median_step(latent), median_pose_step(latent))
    with torch.no_grad():
        loss_alone, loss_both = rollout_loss(alone, dec, *args), rollout_loss(both, dec, *args)
    assert float(loss_both[1]) < 0.5 * float(loss_alone[1])


def _on_track_holds(latent: LatentSpace, table: TrackTable, count: int) -> Samples:
    """Hold samples (of ``count`` drawn) whose whole rollout stays inside their trial's training
    part, each following its own trial's track."""
    g = torch.Generator().manual_seed(1)
    s = draw_samples(latent.frames.bounds, count, QUICK.warmup, SMALL.n_control, QUICK, g, 0.2)
    hi = torch.as_tensor(latent.frames.bounds[1:])[table.trial_of[s.start]]
    lo = torch.as_tensor(latent.frames.bounds[:-1])[table.trial_of[s.start]]
    cut = hi - torch.round(0.2 * (hi - lo)).long()
    keep = s.start + QUICK.warmup + QUICK.horizon + 1 < cut
    assert int(keep.sum()) >= 32
    start = s.start[keep]
    return replace(s, start=start, mode=torch.full_like(start, HOLD), track=table.trial_of[start])


def test_rollout_loss_rewards_following_the_track(latent: LatentSpace) -> None:
    """With every step of the rollout replaced by the track's successor the latent and step terms
    vanish; the untrained network's rollouts cost much more. Both through the same loss code."""
    torch.manual_seed(0)
    model = DYN(latent.dim, latent.pose_dim, SMALL).eval()
    dec = decoder_in(latent.decoder, "float64")
    tables = FrameTables.build(latent, CPU)
    table = TrackTable.build(latent.frames.bounds, SMALL.n_control, CPU, 0.2)
    # samples whose whole rollout stays on track rows (inside the training part): there the
    # oracle's nearest row is the frame itself, and its successor the true next frame
    s = _on_track_holds(latent, table, 256)
    args = (tables, table, s, QUICK, 0.1, median_step(latent), median_pose_step(latent))
    with torch.no_grad():
        untrained = rollout_loss(model, dec, *args)

    class Oracle(DYN):
        """Outputs the successor of the nearest track row: what the recipe asks DYN to learn."""

        def head(self, q: torch.Tensor, keys: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
            rows = table.align(x, table.trial_of[s.start], tables.X)
            return tables.X[rows + 1]

    oracle = Oracle(latent.dim, latent.pose_dim, SMALL).eval()
    with torch.no_grad():
        perfect = rollout_loss(oracle, dec, *args)
    # the teacher-forced warm-up targets are the true successors, which the oracle also outputs, and
    # so is every rollout step; its pose term is what is left of the GP's reconstruction error
    assert float(perfect[1]) < 1e-6
    assert float(perfect[2]) < 0.2 * float(untrained[2])
    assert float(untrained[0]) > 10 * float(perfect[0]) + 1.0
    # the pose step term: the oracle's poses move as the data's (up to the reconstruction error),
    # the untrained network's do not
    stepped = replace(QUICK, pose_step_weight=1.0)
    args_p = (tables, table, s, stepped, 0.1, median_step(latent), median_pose_step(latent))
    with torch.no_grad():
        untrained_p, perfect_p = rollout_loss(model, dec, *args_p), rollout_loss(oracle, dec, *args_p)
    added_untrained = float(untrained_p[0] - untrained[0])
    added_perfect = float(perfect_p[0] - perfect[0])
    assert 0.0 <= added_perfect < 0.2 * added_untrained


def test_rollout_aligns_by_the_pair_of_states_when_asked(latent: LatentSpace) -> None:
    """With a lag (TrackingConfig.align "trail") every rollout step's track row is found by the
    state now and the input state ``lag`` frames before it (the teacher-forced frames first, then
    the rollout's own states), as synthesis's pair alignment does; without one by the state alone."""
    tables = FrameTables.build(latent, CPU)
    base = TrackTable.build(latent.frames.bounds, SMALL.n_control, CPU, 0.2)
    calls: list[tuple[torch.Tensor, torch.Tensor | None, int]] = []

    class Recording(TrackTable):
        def align(self, x, trials, X, past=None, lag=0):  # type: ignore[no-untyped-def]
            calls.append((x.clone(), None if past is None else past.clone(), lag))
            return super().align(x, trials, X, past, lag)

    table = Recording(base.allowed, base.history, base.trial_of)
    s = _on_track_holds(latent, table, 128)
    start = s.start

    class Oracle(DYN):
        """Steps along the data, so that the state lag frames ago is known: X[start + i - lag]."""

        def head(self, q: torch.Tensor, keys: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
            return tables.X[base.align(x, table.trial_of[start], tables.X) + 1]

    oracle = Oracle(latent.dim, latent.pose_dim, SMALL).eval()
    args = (tables, table, s, QUICK, 0.1, median_step(latent), median_pose_step(latent))
    lag = 2
    with torch.no_grad():
        rollout_loss(oracle, decoder_in(latent.decoder, "float64"), *args, lag=lag)
    assert len(calls) == QUICK.horizon
    for k, (x, past, used) in enumerate(calls):
        i = QUICK.warmup + k  # the step's input is frame start + i
        assert used == lag and past is not None
        assert torch.allclose(x, tables.X[start + i])
        assert torch.allclose(past, tables.X_in[start + i - lag])
    calls.clear()
    with torch.no_grad():
        rollout_loss(oracle, decoder_in(latent.decoder, "float64"), *args)
    assert all(past is None and used == 0 for _, past, used in calls)
    # align "trail-default": the default-control samples by the pair, the others by the state alone
    calls.clear()
    mode = torch.where(torch.arange(len(start)) % 2 == 1, DEFAULT, HOLD)
    mixed = Samples(start, s.track, mode, s.second, s.weight)
    own = torch.nonzero(mode == DEFAULT).squeeze(1)
    others = torch.nonzero(mode != DEFAULT).squeeze(1)
    args_m = (tables, table, mixed, QUICK, 0.1, median_step(latent), median_pose_step(latent))
    with torch.no_grad():
        rollout_loss(
            oracle,
            decoder_in(latent.decoder, "float64"),
            *args_m,
            lag=lag,
            pair_modes=PAIR_MODES["trail-default"],
        )
    # each sample aligned once a step: the paired subset, then the rest
    assert len(calls) == 2 * QUICK.horizon
    for k in range(QUICK.horizon):
        i = QUICK.warmup + k
        (x_own, past_own, used), (x_rest, past_rest, _) = calls[2 * k], calls[2 * k + 1]
        assert past_rest is None and torch.allclose(x_rest, tables.X[start[others] + i])
        assert used == lag and past_own is not None
        assert torch.allclose(x_own, tables.X[start[own] + i])
        assert torch.allclose(past_own, tables.X_in[start[own] + i - lag])
    # every align value of TrackingConfig has its paired modes, and no other
    assert tuple(PAIR_MODES) == TRACK_ALIGNS
    # the lag training and synthesis share: trail seconds in frames, within 1 .. n - 1
    assert pair_lag(0.1, 60.0, 10) == 6 and pair_lag(0.1, 60.0, 4) == 3 and pair_lag(0.001, 60.0, 10) == 1


def test_tracking_training_learns_and_resumes_exactly(latent: LatentSpace, tmp_path: Path) -> None:
    cfg = recipe_config("tracking", epochs=4, batch_size=16, lr=3e-3, tracking=QUICK, validation_fraction=0.2)
    _, log = train(latent, SMALL, cfg, tmp_path / "a")
    assert all(np.isfinite(e.val_rollout) for e in log)
    # trained to follow the track: the held-out rollout loss falls
    assert log[-1].val_rollout < 0.9 * log[0].val_rollout
    # resumed after epoch 1 (four epochs in all): the same weights as uninterrupted
    train(latent, SMALL, replace(cfg, epochs=1), tmp_path / "b")
    m_b, _ = train(latent, SMALL, cfg, tmp_path / "b", resume=True)
    m_a = torch.load(tmp_path / "a" / "model.pt", weights_only=True)["model"]
    for k, v in m_b.state_dict().items():
        assert torch.equal(v, m_a[k]), k


def test_tracking_training_by_the_pair_of_states(latent: LatentSpace, tmp_path: Path) -> None:
    """align "trail" trains (its held-out rollout loss falls too) and differs from "nearest";
    "trail-default" (the pair for the default-control samples only) differs from both."""
    pair = replace(QUICK, align="trail")
    cfg = recipe_config("tracking", epochs=8, batch_size=16, lr=3e-3, tracking=pair, validation_fraction=0.2)
    _, log = train(latent, SMALL, cfg, tmp_path / "pair")
    assert all(np.isfinite(e.val_rollout) for e in log)
    assert log[-1].val_rollout < 0.9 * log[0].val_rollout
    _, near = train(latent, SMALL, replace(cfg, epochs=1, tracking=QUICK), tmp_path / "nearest")
    assert log[0].train_loss != near[0].train_loss
    own = replace(QUICK, align="trail-default")
    _, mixed = train(latent, SMALL, replace(cfg, epochs=1, tracking=own), tmp_path / "mixed")
    assert np.isfinite(mixed[0].val_rollout)
    assert mixed[0].train_loss not in (log[0].train_loss, near[0].train_loss)


def test_recipes_live_side_by_side(manifold: Manifold, tmp_path: Path) -> None:
    save_manifold(manifold, tmp_path / "manifold.npz")
    quick = {"epochs": 1, "batch_size": 32, "window": 8}
    train_run(TrainOptions(run=tmp_path, network=SMALL, train=recipe_config("paper", **quick)))
    train_run(
        TrainOptions(run=tmp_path, network=SMALL, train=recipe_config("tracking", tracking=QUICK, **quick))
    )
    assert dynamics_dir(tmp_path, "full").name == "dynamics-full"
    assert dynamics_dir(tmp_path, "full", "tracking").name == "dynamics-full-tracking"
    assert load_trained(tmp_path).recipe == "paper"
    assert load_trained(tmp_path, recipe="tracking").recipe == "tracking"
    with pytest.raises(MotionManifoldError, match="--recipe tracking"):
        load_trained(tmp_path, variant="no-attention", recipe="tracking")


def test_bad_recipe_options() -> None:
    with pytest.raises(MotionManifoldError, match="--recipe"):
        TrainConfig(recipe="magic")
    with pytest.raises(MotionManifoldError, match="sum to <= 1"):
        TrackingConfig(transition_share=0.8, default_share=0.5)
    with pytest.raises(MotionManifoldError, match="horizon"):
        TrackingConfig(horizon=0)
    with pytest.raises(MotionManifoldError, match="align must be nearest, trail or trail-default"):
        TrackingConfig(align="phase")
    with pytest.raises(MotionManifoldError, match="trail > 0"):
        TrackingConfig(align="trail", trail=0.0)
    # a checkpoint's options read back, tracking sub-options included
    cfg = recipe_config("tracking", tracking=QUICK)
    assert TrainConfig.from_dict(cfg.as_dict()) == cfg
    old = TrainConfig().as_dict()
    del old["recipe"], old["tracking"]
    assert TrainConfig.from_dict(old) == TrainConfig()
