"""motionmanifold: controllable human motion synthesis on a GPLVM motion manifold.

Pipeline, one package per stage (data flows one way):
``mocap`` (skeletons, motions, file formats, kinematics) -> ``features`` (pose frames Y)
-> manifold -> dynamics -> control -> outputs.

The public Python API (:mod:`motionmanifold.api`): ``load``, ``Run``, ``Crowd``, ``Frame`` and
``MotionManifoldError``, imported on first use (so that ``import motionmanifold`` and the command
line do not load PyTorch until they need it).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

__version__ = "0.1.0"
__all__ = ["Crowd", "Frame", "MotionManifoldError", "Run", "load"]

if TYPE_CHECKING:
    from .api import Crowd, Frame, Run, load
    from .errors import MotionManifoldError


def __getattr__(name: str) -> object:
    if name == "MotionManifoldError":
        from .errors import MotionManifoldError

        return MotionManifoldError
    if name in ("Crowd", "Frame", "Recording", "Run", "SpeedConfig", "load"):
        from . import api

        return getattr(api, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
