"""Typed options of the dynamics stage: one object for the network, one for training."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from ..errors import MotionManifoldError

VARIANTS = ("full", "no-attention", "no-gplvm")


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

    def __post_init__(self) -> None:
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
