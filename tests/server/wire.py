"""What the WebSocket tests share: reading the hello, and waiting for a message of a kind."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from typing import Any

from websockets.sync.client import ClientConnection

from motionmanifold.server.protocol import decode_frame


def hello(ws: ClientConnection) -> dict[str, Any]:
    msg = json.loads(ws.recv(timeout=20))
    assert msg["type"] == "hello"
    return msg  # type: ignore[no-any-return]


def until(ws: ClientConnection, want: Callable[[Any], bool], timeout: float = 20.0) -> Any:
    """The first message (a dict for text, (number, records) for a frame) that ``want`` accepts."""
    deadline = time.monotonic() + timeout
    while True:
        left = deadline - time.monotonic()
        assert left > 0, "timed out waiting for a message"
        raw = ws.recv(timeout=left)
        msg = json.loads(raw) if isinstance(raw, str) else decode_frame(raw)
        if want(msg):
            return msg


def is_frame(msg: object) -> bool:
    return isinstance(msg, tuple)


def of_type(kind: str) -> Callable[[object], bool]:
    return lambda m: isinstance(m, dict) and m.get("type") == kind
