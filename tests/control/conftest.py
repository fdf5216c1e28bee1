"""Fixtures of the control tests (the trained run they step is in tests/conftest.py)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import torch

from motionmanifold.control.controller import Controller


@pytest.fixture
def spy() -> Iterator[list[tuple[torch.Tensor, torch.Tensor]]]:
    """Every controller step's (target states or empty, the state the step starts from)."""
    seen: list[tuple[torch.Tensor, torch.Tensor]] = []
    original = Controller.step

    def step(self: Controller, target=None, mask=None, pull=None):  # type: ignore[no-untyped-def]
        seen.append((target.states.clone() if target is not None else torch.empty(0), self.x.clone()))
        return original(self, target, mask, pull)

    Controller.step = step  # type: ignore[method-assign]
    try:
        yield seen
    finally:
        Controller.step = original  # type: ignore[method-assign]
