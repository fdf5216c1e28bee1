"""The types that :mod:`.reproduce` makes and :mod:`.report` writes out. They live here, apart from
both, so that the report does not import the pipeline that calls it (nor the pipeline the report)."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..control.figures import FigureOptions
from ..dynamics.config import TrainConfig
from ..manifold.gplvm import GPLVMConfig
from .experiments import Stabilization, StabilizationConfig, Transition, TransitionConfig
from .speed import SpeedExperimentConfig, SpeedSummary


@dataclass(frozen=True)
class Profile:
    """The options of every stage of a reproduction (see :func:`.reproduce.profile`)."""

    name: str
    gplvm: GPLVMConfig
    train: TrainConfig  # the paper's recipe
    stabilization: StabilizationConfig
    transition: TransitionConfig
    figures: FigureOptions
    tracking: TrainConfig  # the tracking recipe (dynamics/tracking.py), beside the paper's
    speed: SpeedExperimentConfig = field(default_factory=SpeedExperimentConfig)  # the full DYN's
    # what the profile trains when the command line names no recipe (None: every recipe, variant)
    recipes: tuple[str, ...] | None = None
    variants: tuple[str, ...] | None = None

    def train_for(self, recipe: str) -> TrainConfig:
        return self.tracking if recipe == "tracking" else self.train


@dataclass(frozen=True, eq=False)
class VariantResult:
    """Both experiments and the quality measures of one trained variant."""

    variant: str
    stabilization: Stabilization
    transition: Transition
    foot_skating: float
    jerk: float
    npss: float
    variance: float
    speed_error: float
    val_loss: float
    speed_control: SpeedSummary | None = None  # the full DYN's (evaluation/speed.py)

    def scalars(self) -> dict[str, float]:
        s, t = self.stabilization, self.transition
        return {
            "diagonal_mass": Stabilization.diagonal_mass(s.ratios),
            "near_diagonal_mass": Stabilization.near_diagonal_mass(s.ratios),
            "transition_kept": float(t.kept),
            "transition_dropped": float(t.dropped),
            "frames_to_half_r_q": t.frames_to_half(),
            "final_r_q": t.final_r_q(),
            "area_r_q": t.area_r_q(),
            "foot_skating": self.foot_skating,
            "jerk": self.jerk,
            "npss": self.npss,
            "gp_variance": self.variance,
            "speed_error": self.speed_error,
            "val_loss": self.val_loss,
        }


__all__ = ["Profile", "VariantResult"]
