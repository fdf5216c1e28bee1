"""What the control tests spy on (imported by name, as tests/server/wire.py is)."""

from __future__ import annotations

import pytest
import torch


def pull_gains(driver: object, monkeypatch: pytest.MonkeyPatch) -> list[torch.Tensor]:
    """Every step's pull gains (B,) of this driver's controller, from now on (each step must pull)."""
    seen: list[torch.Tensor] = []
    controller = driver.controller  # type: ignore[attr-defined]
    inner = controller.step

    def step(target: object = None, mask: object = None, pull: object = None) -> object:
        assert pull is not None
        seen.append(pull[1].clone())  # type: ignore[index]
        return inner(target, mask, pull)

    monkeypatch.setattr(controller, "step", step)
    return seen
