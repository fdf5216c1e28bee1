"""What synthesis needs besides the network: the latent space, its decoder and the control tracks
(every training trial, and any motion file added as a target), each row's latent, Psi input
projections and gait phase, and the trials' speeds for speed control."""

from __future__ import annotations

from functools import cached_property
from itertools import pairwise

import numpy as np
import torch
from numpy.typing import NDArray

from ..dynamics.data import FrameTables, history_index
from ..dynamics.latent import LatentSpace, decoder_in
from ..dynamics.network import DYN
from ..dynamics.run import TrainedDynamics
from ..dynamics.streaming import StreamingDYN
from ..dynamics.tracking import TrackTable
from ..dynamics.train import median_step
from ..errors import MotionManifoldError
from ..features.body import BodyKinematics
from ..features.pose import FORWARD, LATERAL, YAW_RATE
from .gate import group_rate_limits, joint_move_limit
from .phase import GaitPhases
from .schedule import Start, start_row
from .speed import SpeedMap
from .styles import TrialStyle, speed_trials, trial_styles
from .targets import FileTarget

Array = NDArray[np.float64]


def trial_headings(turned: Array, bounds: tuple[int, ...]) -> Array:
    """(N,) each row's heading (radians) from its trial's first row, from each frame's heading
    change ``turned`` (N,) (yaw rate / fps). Velocities describe how a frame was reached: a
    trial's first row turns nothing."""
    out = np.zeros(len(turned))
    for lo, hi in pairwise(bounds):
        out[lo + 1 : hi] = np.cumsum(turned[lo + 1 : hi])
    return out


class SynthesisContext:
    """What synthesis needs besides the network: the latent space, its decoder, and the control
    tracks: every training trial, and any target file added with :meth:`add_target` after them,
    with their rows' latents (``track_X``) and Psi input projections (target control looks them
    up instead of re-embedding) and gait phases."""

    def __init__(
        self, model: DYN, latent: LatentSpace, phases: GaitPhases | None = None, recipe: str = "paper"
    ) -> None:
        self.model = model.eval()
        self.latent = latent
        self.recipe = recipe
        self.phases = GaitPhases.from_frames(latent.frames) if phases is None else phases
        self.device = next(model.parameters()).device
        tables = FrameTables.build(latent, self.device)
        self.X = tables.X
        self.net = StreamingDYN(model, latent.decoder)
        with torch.inference_mode():
            self.projected = self.net.embed(tables.X, tables.FX_in)[1]
            far = torch.full((1, latent.dim), 1e3, dtype=torch.float64, device=self.device)
            self.prior_variance = float(latent.decoder.decode_variance(far)[0])
        # the variance kernel's lengthscales (d,), the metric in which control/confidence.py finds a
        # state's nearest training latent; None for a decoder without them (PCA's)
        ls = getattr(latent.decoder, "var_log_lengthscales", None)
        self.kernel_scale = None if ls is None else ls.detach().exp().to(self.device, torch.float64)
        self.data_step = median_step(latent)
        self.track_names: list[str] = list(latent.frames.names)
        self.track_speeds: list[float] = [float(v) for v in latent.frames.speeds]  # m/s, as track_names
        self.track_X = self.X
        self.tracks = TrackTable.build(latent.frames.bounds, self.n, self.device)
        self._decoded_projections: dict[str, torch.Tensor] = {}  # by precision: see decoded_projections

    @cached_property
    def styles(self) -> tuple[TrialStyle, ...]:
        """What each training trial does: walks straight, veers, turns or stops (see .styles)."""
        return trial_styles(self.latent.frames)

    @cached_property
    def body_columns(self) -> NDArray[np.bool_]:
        """(D,) which pose-feature columns are the body's: all but the root's velocities and yaw
        rate, which move the root (the control's business). What the gates (.gate) and the
        driver's inertia act on."""
        out = np.ones(self.latent.frames.layout.dim, dtype=bool)
        out[[FORWARD, LATERAL, YAW_RATE]] = False
        return out

    @cached_property
    def gate_groups(self) -> tuple[slice, ...]:
        """The pose-feature column groups the pose gate bounds: those of the body's columns."""
        return tuple(g for g in self.latent.frames.layout.groups() if self.body_columns[g].all())

    @cached_property
    def gate_limits(self) -> Array:
        """(G,) each of :attr:`gate_groups`' frame-to-frame change at the gate's quantile over the
        training trials (standardized units): the gate's limits at factor 1."""
        f = self.latent.frames
        return group_rate_limits(f.Y, f.bounds, self.gate_groups)

    @cached_property
    def body(self) -> BodyKinematics:
        """The joints' positions of pose rows, relative to the root (the joint gate's measure)."""
        f = self.latent.frames
        return BodyKinematics(f.layout, f.skeleton, f.stats, self.device)

    @cached_property
    def joint_limit(self) -> float:
        """The training frames' largest joint move a frame at the gate's quantile (m): the joint
        gate's limit at factor 1."""
        f = self.latent.frames
        return joint_move_limit(self.body, f.Y, f.bounds)

    @cached_property
    def speeds(self) -> SpeedMap:
        """The straight training trials' speeds, for speed control (which blends their tracks, not
        those of turning or stopping trials or of added target files): each trial's mean forward
        root velocity, what the governor measures. With fewer than two straight trials of
        different speeds, every training trial's."""
        f = self.latent.frames
        chosen = speed_trials(self.styles, f.speeds)
        return SpeedMap.of([f.speeds[k] for k in chosen], chosen)

    @cached_property
    def decoded_turns(self) -> Array:
        """Each training trial's heading change (degrees, + left) as the GP mean decodes it along
        the trial's latents: what following the trial's rows turns (the real turn may differ,
        e.g. 16_18's 86 degrees decode to 68 on subject 16's d = 3 manifold)."""
        f = self.latent.frames
        with torch.inference_mode():
            y = self.latent.decoder.decode_mean(torch.as_tensor(self.latent.X, device=self.device))
        yaw = f.stats.unstandardize(y.cpu().numpy())[:, YAW_RATE]
        last = np.asarray(f.bounds[1:]) - 1  # each trial's heading change is its last row's heading
        return np.asarray(np.degrees(trial_headings(yaw / f.fps, f.bounds)[last]), dtype=np.float64)

    @cached_property
    def row_headings(self) -> Array:
        """(N,) the recorded heading (radians, + left) of every training row from its trial's first
        row, the yaw rate integrated: rows r to s of a trial turn by ``row_headings[s] -
        row_headings[r]`` (what HeadingConfig.data_yaw makes a followed turn turn)."""
        f = self.latent.frames
        return trial_headings(f.stats.unstandardize(f.Y)[:, YAW_RATE] / f.fps, f.bounds)

    def decoded_projections(self, rows: torch.Tensor, precision: str = "float64") -> torch.Tensor:
        """Psi input projections (..., 2, 4H') of control-track rows (...,) with each row's pose
        decoded from its latent by the decoder at ``precision`` (a controller's: see
        dynamics.latent.decoder_in): what that controller's network makes of a control window of
        those latent states (StreamingDYN.embed_window), unlike :attr:`projected`, which embeds the
        data's own poses. Made once per precision for every track row and looked up: speed
        control's nearest-trial window is rows of one trial, and decoding it anew cost one
        character 0.6 ms a step."""
        table = self._decoded_projections.get(precision)
        made = 0 if table is None else len(table)
        if made < len(self.track_X):  # the first call, or target files added since
            net = (
                self.net
                if precision == "float64"
                else StreamingDYN(self.model, decoder_in(self.latent.decoder, precision))
            )
            with torch.inference_mode():
                more = net.embed_window(self.track_X[made:])
            table = more if table is None else torch.cat([table, more])
            self._decoded_projections[precision] = table
        assert table is not None
        return table[rows]

    def track_index(self, name: str) -> int:
        if name not in self.track_names:
            raise MotionManifoldError(f"no control track {name!r} (trials: {', '.join(self.track_names)})")
        return self.track_names.index(name)

    def add_target(self, target: FileTarget) -> None:
        """Make a target file's projected path a control track named ``target.name``."""
        if target.name in self.track_names:
            return
        if target.phase is None and self.recipe == "paper":
            raise MotionManifoldError(
                f"--control target {target.name}: fewer than two right-foot touch-downs, so no gait phase "
                "to align the paper recipe's track to"
            )
        x = torch.as_tensor(target.latents, dtype=torch.float32, device=self.device)
        with torch.inference_mode():
            self.projected = torch.cat([self.projected, self.net.embed_window(x)])
        self.track_X = torch.cat([self.track_X, x])
        bounds = (*self.phases.bounds, self.phases.bounds[-1] + len(x))
        phase = target.phase if target.phase is not None else np.zeros(len(x))
        self.phases = GaitPhases(
            np.concatenate([self.phases.phase, phase]), bounds, np.append(self.phases.periods, target.period)
        )
        self.tracks = TrackTable.build(bounds, self.n, self.device)
        self.track_names.append(target.name)
        self.track_speeds.append(float(target.speed))

    @classmethod
    def for_trained(cls, trained: TrainedDynamics, phases: GaitPhases | None = None) -> SynthesisContext:
        """The context of a finished training, with its recipe's track rule."""
        return cls(trained.model, trained.latent, phases, trained.recipe)

    @property
    def n(self) -> int:
        return self.model.cfg.n_control

    def start_row(self, start: Start) -> int:
        f = self.latent.frames
        return start_row(f.names, f.bounds, start)

    def history(self, start: Start) -> torch.Tensor:
        """The n states up to the start (clamped at the trial's first frame), or a point repeated."""
        if start.point is not None:
            return torch.as_tensor(start.point, dtype=torch.float32).expand(self.n, -1).to(self.device)
        row = self.start_row(start)
        k = self.latent.frames.index(start.trial or "")
        return self.X[torch.as_tensor(history_index(self.latent.frames.bounds[k], row, self.n))]

    def current_phase(self, x: torch.Tensor) -> Array:
        """Gait phase of the training frame nearest to each latent state (B, d)."""
        nearest = torch.cdist(x.float(), self.X).argmin(dim=1).cpu().numpy()  # training rows only
        return np.asarray(self.phases.phase[nearest], dtype=np.float64)
