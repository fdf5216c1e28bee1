"""Typed options of the dynamics stage: one object for the network, one for training."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from ..errors import MotionManifoldError

VARIANTS = ("full", "no-attention", "no-gplvm")
# how DYN is trained: "paper" is eq. 11 with the window's own history as control (Section 2.2);
# "tracking" trains it to follow a control track (see dynamics/tracking.py)
RECIPES = ("paper", "tracking")
# TrackingConfig.align's values; tracking.PAIR_MODES says which samples each aligns by the pair
TRACK_ALIGNS = ("nearest", "trail", "trail-default")


@dataclass(frozen=True)
class NetworkConfig:
    """What the paper leaves open. ``n_control`` is n, the number of control states X_t^c."""

    variant: str = "full"  # full | no-attention | no-gplvm
    hidden: int = 128  # GRU and attention width
    embed: int = 128  # output width of the embedding unit Theta
    mlp_hidden: int = 128  # hidden width of every MLP f_m
    n_control: int = 10
    dropout: float = 0.1
    predict_delta: bool = True  # head predicts X_{t+1} - X_t (True) or X_{t+1} itself
    attention_scale: bool = True  # divide q.k by sqrt(hidden), a constant reparameterisation of eq. 7

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise MotionManifoldError(f"--variant must be one of {', '.join(VARIANTS)}, got {self.variant!r}")
        if self.hidden < 2 or self.hidden % 2:
            raise MotionManifoldError(f"hidden width must be an even number >= 2, got {self.hidden}")
        if self.n_control < 1:
            raise MotionManifoldError(f"n_control must be >= 1, got {self.n_control}")
        if not 0.0 <= self.dropout < 1.0:
            raise MotionManifoldError(f"dropout must be in [0, 1), got {self.dropout}")


@dataclass(frozen=True)
class TrackingConfig:
    """Options of the tracking recipe (dynamics/tracking.py has the why of each)."""

    warmup: int = 5  # teacher-forced steps in the start trial before the rollout
    horizon: int = 40  # rollout steps per sample
    settle: int = 30  # frames over which a pseudo-transition's position terms ramp in
    step_weight: float = 1.0  # weight of the step term against the latent term
    # weight of a pose step term (the pose change against the track's, in median pose steps). Off:
    # at 1.0 the poses jumped less (largest change 0.23 m against 0.31) but held control settled
    # less often (75% against 80% within 90 frames) and stride + cadence matched less (19% against
    # 31%); benchmarks/bench_steering.py
    pose_step_weight: float = 0.0
    transition_share: float = 0.4  # samples controlled by another trial's track
    default_share: float = 0.3  # samples under default control (own history); the rest hold
    # beyond the recipe as first built: samples controlled by a blend of p's track and the track of
    # a trial next to p in speed, with a random weight (what speed control feeds, control/speed.py);
    # taken from the hold share. 0 draws no extra random numbers (earlier trainings reproduce)
    blend_share: float = 0.0
    # beyond the recipe as first built: how a rollout step's track row is found. "nearest": the
    # row nearest the state (the rule above); "trail": the row whose pair (X[r - lag], X[r]) is
    # nearest the state now and ``trail`` seconds ago, synthesis's SpeedConfig track_align
    # "trail" (the default there), so that training and synthesis align alike. Not the default:
    # on subject 07 the own gait under default control kept stride and cadence for 9 and 10 of 12
    # trials (0 and 1), but the paper's transition kept 130 of 400 (146) and on subject 16 walk ->
    # run took 2.93 s to settle (0.88; aim 2); one training each (README, "The aligned pair").
    # "trail-default": the pair for the default-control samples only, the nearest row for the others
    # (tracking.PAIR_MODES)
    align: str = "nearest"
    trail: float = 0.1
    samples_per_epoch: int = 2048
    grad_clip: float = 1.0  # max gradient norm (rollouts through many steps can spike)

    def __post_init__(self) -> None:
        if self.warmup < 1 or self.horizon < 1 or self.settle < 0:
            raise MotionManifoldError("tracking: warmup and horizon must be >= 1 and settle >= 0")
        shares = (self.transition_share, self.default_share, self.blend_share)
        if min(shares) < 0.0 or sum(shares) > 1.0:
            raise MotionManifoldError(
                "tracking: transition, default and blend shares must be >= 0 and sum to <= 1"
            )
        if self.step_weight < 0 or self.pose_step_weight < 0:
            raise MotionManifoldError("tracking: step weights must be >= 0")
        if self.samples_per_epoch < 1 or self.grad_clip <= 0:
            raise MotionManifoldError("tracking: samples per epoch must be >= 1 and grad_clip > 0")
        if self.align not in TRACK_ALIGNS or not self.trail > 0:
            raise MotionManifoldError(
                f"tracking: align must be {', '.join(TRACK_ALIGNS[:-1])} or {TRACK_ALIGNS[-1]} "
                f"(trail > 0 s), got {self.align!r}, {self.trail}"
            )


@dataclass(frozen=True)
class TrainConfig:
    """The paper's schedule by default: Adam, lr 1e-4 x 0.95 per epoch, batch 32, 200 epochs,
    windows of T = 20 frames at stride 1, loss eq. 11 with lambda = 0.1."""

    epochs: int = 200
    batch_size: int = 32
    lr: float = 1e-4
    lr_decay: float = 0.95
    window: int = 20
    pose_weight: float = 0.1  # lambda of eq. 11
    validation_fraction: float = 0.2  # the last part of every trial is held out
    rollout: int = 0  # > 0: feed the model its own predictions for this many steps of each window
    # Gaussian noise on the input and control latents, per dimension this fraction of the data's
    # median latent step, drawn once per frame and epoch; the targets stay clean, so DYN learns to
    # step back onto the path. Off by default: on the smoothed manifold it did not lengthen stable
    # synthesis (benchmarks/bench_dynamics_options.py)
    input_noise: float = 0.0
    decoder_precision: str = "float32"  # of the decoder copy the loss runs through (see latent.decoder_in)
    seed: int = 0
    device: str = "cpu"
    recipe: str = "paper"
    tracking: TrackingConfig = field(default_factory=TrackingConfig)  # read by the tracking recipe only

    def __post_init__(self) -> None:
        if self.recipe not in RECIPES:
            raise MotionManifoldError(f"--recipe must be one of {', '.join(RECIPES)}, got {self.recipe!r}")
        if self.epochs < 1:
            raise MotionManifoldError(f"--epochs must be >= 1, got {self.epochs}")
        if self.batch_size < 1 or self.window < 2:
            raise MotionManifoldError("batch size must be >= 1 and the window >= 2 frames")
        if not 0.0 <= self.validation_fraction < 1.0:
            raise MotionManifoldError(
                f"validation fraction must be in [0, 1), got {self.validation_fraction}"
            )
        if self.decoder_precision not in ("float32", "float64"):
            raise MotionManifoldError(
                f"decoder precision must be float32 or float64, got {self.decoder_precision!r}"
            )
        if not 0.0 <= self.input_noise <= 100.0:
            raise MotionManifoldError(f"input noise must be in [0, 100], got {self.input_noise}")
        if not 0 <= self.rollout <= self.window:
            raise MotionManifoldError(
                f"rollout must be between 0 and the window ({self.window}), got {self.rollout}"
            )

    def as_dict(self) -> dict[str, object]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, object]) -> TrainConfig:
        """The inverse of :meth:`as_dict` (a checkpoint of before the recipes is the paper's)."""
        d = dict(d)
        tracking = d.pop("tracking", None)
        sub = TrackingConfig(**tracking) if isinstance(tracking, dict) else TrackingConfig()
        return cls(**d, tracking=sub)  # type: ignore[arg-type]


def recipe_config(recipe: str, **overrides: object) -> TrainConfig:
    """The training options of a recipe: the paper's schedule for "paper"; for "tracking" a
    higher learning rate (Adam 5e-4, x0.95 per epoch: the paper's 1e-4 x 0.95 is below 1e-5 after 45
    epochs; 1e-3 x 0.97 swung the held-out figures from epoch to epoch), batches of 64 rollout
    samples and 40 epochs, measured in benchmarks/bench_steering.py."""
    if recipe == "tracking":
        base: dict[str, object] = {
            "recipe": recipe,
            "lr": 5e-4,
            "lr_decay": 0.95,
            "batch_size": 64,
            "epochs": 40,
        }
    else:
        base = {"recipe": recipe}
    base.update(overrides)
    return TrainConfig(**base)  # type: ignore[arg-type]
