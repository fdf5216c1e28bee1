"""The WebSocket protocol as pure functions: every kind of bad message is refused with one line,
frames round-trip, and the rate limit is a token bucket."""

from __future__ import annotations

import json

import numpy as np
import pytest

from motionmanifold.server.protocol import (
    HEADER_BYTES,
    AddMessage,
    ProtocolError,
    RateLimit,
    RemoveMessage,
    SceneMessage,
    SpeedMessage,
    TargetMessage,
    character_bytes,
    decode_frame,
    encode_frame,
    parse_message,
    records,
)

TRIALS = ("07_04", "07_12")
RANGE = (0.9, 1.9)


def parse(msg: object) -> object:
    return parse_message(msg if isinstance(msg, (str, bytes)) else json.dumps(msg), 1024, TRIALS, RANGE)


def test_good_messages_parse() -> None:
    assert parse({"type": "speed", "character": 2, "value": 1.25}) == SpeedMessage(2, 1.25)
    assert parse({"type": "speed", "character": 0, "value": 1}) == SpeedMessage(0, 1.0)
    assert parse({"type": "target", "character": 1, "trial": "07_12"}) == TargetMessage(1, "07_12")
    assert parse({"type": "target", "character": 1, "trial": None}) == TargetMessage(1, None)
    assert parse({"type": "add"}) == AddMessage(None)
    assert parse({"type": "add", "trial": "07_04"}) == AddMessage("07_04")
    assert parse({"type": "remove", "character": 3}) == RemoveMessage(3)
    for action in ("pause", "resume", "reset"):
        assert parse({"type": action}) == SceneMessage(action)


@pytest.mark.parametrize(
    ("msg", "error"),
    [
        ("{not json", "malformed JSON"),
        ("[1, 2]", "JSON object"),
        (b"\x00\x01", "binary"),
        ({"type": "fly"}, "unknown message type"),
        ({"value": 1.2}, "unknown message type"),
        ({"type": "speed", "character": 0, "value": 5.0}, r"outside the trials' speeds 0\.90-1\.90"),
        ({"type": "speed", "character": 0, "value": "fast"}, "numeric 'value'"),
        ({"type": "speed", "character": 0, "value": True}, "numeric 'value'"),
        ({"type": "speed", "character": 0}, "numeric 'value'"),
        ('{"type": "speed", "character": 0, "value": NaN}', "numeric 'value'"),
        ({"type": "speed", "character": -1, "value": 1.2}, "'character'"),
        ({"type": "speed", "character": "0", "value": 1.2}, "'character'"),
        ({"type": "target", "character": 0, "trial": "07_99"}, "no trial"),
        ({"type": "target", "character": 0}, "needs 'trial'"),
        ({"type": "add", "trial": 7}, "no trial"),
        ({"type": "remove"}, "'character'"),
        ({"type": "add", "pad": "x" * 2000}, "too long"),
    ],
)
def test_bad_messages_are_refused_in_one_line(msg: object, error: str) -> None:
    with pytest.raises(ProtocolError, match=error) as e:
        parse(msg)
    assert "\n" not in str(e.value) and len(str(e.value)) < 200


def test_frames_round_trip_and_cost_what_the_docs_say() -> None:
    rng = np.random.default_rng(0)
    joints = rng.normal(size=(3, 31, 3))
    rec = records([0, 4, 7], np.array([1.2, np.nan, 1.5]), np.ones(3), np.full(3, 0.01), np.zeros(3), joints)
    data = encode_frame(12, rec)
    assert len(data) == HEADER_BYTES + 3 * character_bytes(31) == 8 + 3 * 392
    number, back = decode_frame(data)
    assert number == 12 and back.shape == (3, 5 + 93)
    np.testing.assert_array_equal(back[:, 0], [0, 4, 7])
    assert np.isnan(back[1, 1]) and back[0, 1] == np.float32(1.2)
    np.testing.assert_allclose(back[:, 5:].reshape(3, 31, 3), joints, rtol=1e-6)
    with pytest.raises(ProtocolError):
        decode_frame(data[:-4])


def test_the_rate_limit_allows_a_burst_then_the_rate() -> None:
    limit = RateLimit(rate=10, burst=5)
    assert [limit.take(0.0) for _ in range(7)] == [True] * 5 + [False] * 2
    assert limit.take(0.1) and not limit.take(0.1)  # one token back after 0.1 s
    assert sum(limit.take(1.0 + k / 100) for k in range(100)) <= 5 + 10 + 1
