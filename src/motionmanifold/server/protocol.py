"""What crosses the WebSocket, as pure functions (testable without a server).

Client -> server: JSON text, one command per message, at most ``message_bytes_max`` bytes:
``{"type": "speed", "character": ID, "value": M_PER_S}``, ``{"type": "target", "character": ID,
"trial": NAME | null}``, ``{"type": "turn", "character": ID, "degrees": D, "speed": M_PER_S?}``
(turn by D degrees from the heading now, + = left, |D| <= 360, then walk straight on),
``{"type": "heading", "character": ID, "degrees": D, "speed": M_PER_S?}`` (walk towards the
absolute heading D: 0 is the start direction +z, + = counter-clockwise seen from above),
``{"type": "stop", "character": ID}`` (come to a stop and stand), ``{"type": "pause"}``,
``{"type": "resume"}``, ``{"type": "reset"}``, ``{"type": "add", "trial": NAME?}``,
``{"type": "remove", "character": ID}``. A turn's or heading's ``speed`` (absent or null: the speed
commanded now) is checked as the speed message's ``value``. Turns and headings need training
trials that turn, stops trials that stop (CMU subject 16); the hello says whether the run has them
(``turns``, ``stops``), and the server refuses them with an ``error`` where it has not.

Server -> client: JSON text ``hello`` (first: skeleton, trials, speed range, limits, and
``turns`` / ``stops``: whether the run can turn / stop), ``state`` (after any change: per character
what it follows, its commanded speed and its commanded heading in degrees, null where none) and
``error`` (a refused command; the session goes on), and one binary frame per step, little-endian:
uint32 frame number, uint16 characters C, uint16 joints J, then per character float32 [id,
commanded speed (NaN: none), measured speed, GP variance, heading, J x (x, y, z) joint positions in
metres]. A frame is HEADER_BYTES + C * character_bytes(J) bytes: 400 bytes for one character of the
CMU skeleton (J = 31), 24 kB/s at 60 Hz; it carries what the page draws and reads out, nothing it
can derive (footprints, the speed plot).
"""

from __future__ import annotations

import json
import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TypeGuard

import numpy as np
from numpy.typing import NDArray

VERSION = 2  # 2: turn, heading and stop; hello's turns and stops; state's heading
HEADER = struct.Struct("<IHH")
HEADER_BYTES = HEADER.size
SCALARS = 5  # id, commanded, measured, variance, heading


def character_bytes(joints: int) -> int:
    return 4 * (SCALARS + 3 * joints)


class ProtocolError(ValueError):
    """A client's message that is refused (the message says why, in one line)."""


@dataclass(frozen=True)
class SpeedMessage:
    character: int
    value: float


@dataclass(frozen=True)
class TargetMessage:
    character: int
    trial: str | None


@dataclass(frozen=True)
class TurnMessage:
    character: int
    degrees: float  # relative, + = left
    speed: float | None  # m/s; None: the speed commanded now


@dataclass(frozen=True)
class HeadingMessage:
    character: int
    degrees: float  # absolute, 0 = +z, + = counter-clockwise seen from above
    speed: float | None


@dataclass(frozen=True)
class StopMessage:
    character: int


@dataclass(frozen=True)
class AddMessage:
    trial: str | None


@dataclass(frozen=True)
class RemoveMessage:
    character: int


@dataclass(frozen=True)
class SceneMessage:
    action: str  # pause, resume, reset


Message = (
    SpeedMessage
    | TargetMessage
    | TurnMessage
    | HeadingMessage
    | StopMessage
    | AddMessage
    | RemoveMessage
    | SceneMessage
)
TYPES = ("speed", "target", "turn", "heading", "stop", "add", "remove", "pause", "resume", "reset")
TURN_MAX = 360.0  # degrees: at most one full turn


def parse_message(
    text: str | bytes, limit: int, trials: Sequence[str], speed_range: tuple[float, float]
) -> Message:
    """One client message, checked: its size, JSON, type and fields (a speed inside the range, a
    known trial, a finite angle). Which characters exist, and whether the run can turn or stop, is
    the session's to check."""
    if isinstance(text, bytes):
        raise ProtocolError("binary messages are not accepted; send JSON text")
    if len(text.encode("utf-8", "surrogatepass")) > limit:
        raise ProtocolError(f"message too long (over {limit} bytes)")
    try:
        msg = json.loads(text)
    except ValueError:
        raise ProtocolError("malformed JSON") from None
    if not isinstance(msg, dict):
        raise ProtocolError("a message must be a JSON object with a 'type'")
    kind = msg.get("type")
    if kind not in TYPES:
        raise ProtocolError(f"unknown message type {_short(kind)} (one of {', '.join(TYPES)})")
    if kind in ("pause", "resume", "reset"):
        return SceneMessage(kind)
    if kind == "add":
        return AddMessage(_trial(msg.get("trial"), trials))
    character = _character(msg.get("character"))
    if kind == "remove":
        return RemoveMessage(character)
    if kind == "stop":
        return StopMessage(character)
    if kind == "target":
        if "trial" not in msg:
            raise ProtocolError("target needs 'trial' (a trial name, or null for default control)")
        return TargetMessage(character, _trial(msg["trial"], trials))
    if kind in ("turn", "heading"):
        degrees = msg.get("degrees")
        if not _is_number(degrees):
            what = "relative, + = left" if kind == "turn" else "absolute, 0 = +z, + = counter-clockwise"
            raise ProtocolError(f"{kind} needs a numeric 'degrees' ({what}), got {_short(degrees)}")
        if kind == "turn" and abs(degrees) > TURN_MAX:
            raise ProtocolError(f"turn 'degrees' {degrees:g} is more than one full turn (|degrees| <= 360)")
        speed = msg.get("speed")
        if speed is not None:
            speed = _speed(speed, f"{kind} 'speed' must be a number", f"{kind} 'speed'", speed_range)
        cls = TurnMessage if kind == "turn" else HeadingMessage
        return cls(character, float(degrees), speed)
    value = _speed(msg.get("value"), "speed needs a numeric 'value'", "speed", speed_range)
    return SpeedMessage(character, value)


def _is_number(value: object) -> TypeGuard[int | float]:
    """A finite JSON number (not a boolean; not an integer too large for a float)."""
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


def _speed(value: object, need: str, name: str, speed_range: tuple[float, float]) -> float:
    """A speed in m/s inside the trials' range; ``need`` and ``name`` start the refusals."""
    if not _is_number(value):
        raise ProtocolError(f"{need} in m/s, got {_short(value)}")
    lo, hi = speed_range
    v = float(value)
    if not lo <= v <= hi:
        raise ProtocolError(f"{name} {v:g} m/s is outside the trials' speeds {lo:.2f}-{hi:.2f} m/s")
    return v


def _character(value: object) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value < 2**31:
        raise ProtocolError(f"'character' must be a character id (an integer >= 0), got {_short(value)}")
    return value


def _trial(value: object, trials: Sequence[str]) -> str | None:
    if value is None:
        return None
    if not isinstance(value, str) or value not in trials:
        raise ProtocolError(f"no trial {_short(value)} (trials: {', '.join(trials)})")
    return value


def _short(value: object) -> str:
    text = (
        json.dumps(value) if isinstance(value, (str, int, float, bool, type(None))) else type(value).__name__
    )
    return text if len(text) <= 40 else text[:37] + "..."


def encode_frame(number: int, records: NDArray[np.float32]) -> bytes:
    """A binary frame from per-character records (C, SCALARS + 3J) float32."""
    c, width = records.shape
    joints = (width - SCALARS) // 3
    head = HEADER.pack(number % 2**32, c, joints)
    return head + np.ascontiguousarray(records, dtype="<f4").tobytes()


def decode_frame(data: bytes) -> tuple[int, NDArray[np.float32]]:
    """The inverse of :func:`encode_frame` (for tests and the load benchmark)."""
    number, c, joints = HEADER.unpack_from(data)
    records = np.frombuffer(data, dtype="<f4", offset=HEADER_BYTES)
    if records.size != c * (SCALARS + 3 * joints):
        raise ProtocolError(f"frame of {len(data)} bytes does not hold {c} characters of {joints} joints")
    return number, records.reshape(c, SCALARS + 3 * joints)


def records(
    ids: Sequence[int],
    commanded: NDArray[np.float64],
    measured: NDArray[np.float64],
    variance: NDArray[np.float64],
    heading: NDArray[np.float64],
    joints: NDArray[np.float64],
) -> NDArray[np.float32]:
    """Per-character frame records (C, SCALARS + 3J) from the frame's arrays (C,) and (C, J, 3)."""
    c = len(ids)
    out = np.empty((c, SCALARS + 3 * joints.shape[1]), dtype=np.float32)
    out[:, 0], out[:, 1], out[:, 2], out[:, 3], out[:, 4] = ids, commanded, measured, variance, heading
    out[:, SCALARS:] = joints.reshape(c, -1)
    return out


def dumps(kind: str, **fields: object) -> str:
    return json.dumps({"type": kind, **fields}, separators=(",", ":"), allow_nan=False)


class RateLimit:
    """A token bucket: ``rate`` messages a second sustained, ``burst`` at once."""

    def __init__(self, rate: float, burst: int) -> None:
        self.rate, self.burst = rate, float(burst)
        self.tokens, self.when = float(burst), -math.inf

    def take(self, now: float) -> bool:
        """Whether a message at time ``now`` (s, monotonic) is allowed (and counted)."""
        if self.when > -math.inf:
            self.tokens = min(self.burst, self.tokens + (now - self.when) * self.rate)
        self.when = now
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False
