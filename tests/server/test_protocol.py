"""The WebSocket protocol as pure functions: every kind of bad message is refused with one line,
frames round-trip, and the rate limit is a token bucket."""

from __future__ import annotations

import json

import numpy as np
import pytest

from motionmanifold.server.protocol import (
    HEADER_BYTES,
    TYPES,
    AddMessage,
    HeadingMessage,
    ProtocolError,
    RateLimit,
    RemoveMessage,
    SceneMessage,
    SpeedMessage,
    StopMessage,
    TargetMessage,
    TurnMessage,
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


def test_turn_heading_and_stop_parse() -> None:
    assert parse({"type": "turn", "character": 0, "degrees": 90}) == TurnMessage(0, 90.0, None)
    assert parse({"type": "turn", "character": 1, "degrees": -45.5}) == TurnMessage(1, -45.5, None)
    assert parse({"type": "turn", "character": 0, "degrees": 360}) == TurnMessage(0, 360.0, None)
    assert parse({"type": "turn", "character": 0, "degrees": -360}) == TurnMessage(0, -360.0, None)
    assert parse({"type": "turn", "character": 0, "degrees": 0}) == TurnMessage(0, 0.0, None)
    turn = parse({"type": "turn", "character": 2, "degrees": 90, "speed": 1.5})
    assert turn == TurnMessage(2, 90.0, 1.5) and isinstance(turn.degrees, float)  # type: ignore[attr-defined]
    assert parse({"type": "turn", "character": 2, "degrees": 90, "speed": None}) == TurnMessage(2, 90.0, None)
    assert parse({"type": "turn", "character": 0, "degrees": 10, "speed": 1}) == TurnMessage(0, 10.0, 1.0)
    # an absolute heading may be any finite angle (720 is 0 again): only a turn is capped
    assert parse({"type": "heading", "character": 0, "degrees": -45}) == HeadingMessage(0, -45.0, None)
    assert parse({"type": "heading", "character": 0, "degrees": 720}) == HeadingMessage(0, 720.0, None)
    assert parse({"type": "heading", "character": 3, "degrees": 180, "speed": 0.9}) == HeadingMessage(
        3, 180.0, 0.9
    )
    assert parse({"type": "stop", "character": 4}) == StopMessage(4)
    # fields a message does not use are ignored, as for the other messages
    assert parse({"type": "stop", "character": 4, "degrees": "x", "speed": 99}) == StopMessage(4)
    for kind in ("turn", "heading", "stop"):
        assert kind in TYPES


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
        # turn: an angle in degrees, at most one full turn, and an optional speed in the range
        ({"type": "turn", "character": 0}, "turn needs a numeric 'degrees'"),
        ({"type": "turn", "character": 0, "degrees": None}, "turn needs a numeric 'degrees'"),
        ({"type": "turn", "character": 0, "degrees": "left"}, "turn needs a numeric 'degrees'"),
        ({"type": "turn", "character": 0, "degrees": True}, "turn needs a numeric 'degrees'"),
        ({"type": "turn", "character": 0, "degrees": [90]}, "turn needs a numeric 'degrees'"),
        ('{"type": "turn", "character": 0, "degrees": NaN}', "turn needs a numeric 'degrees'"),
        ('{"type": "turn", "character": 0, "degrees": Infinity}', "turn needs a numeric 'degrees'"),
        ('{"type": "turn", "character": 0, "degrees": 1e999}', "turn needs a numeric 'degrees'"),
        ('{"type": "turn", "character": 0, "degrees": 1' + "0" * 400 + "}", "turn needs a numeric"),
        ({"type": "turn", "character": 0, "degrees": 360.5}, "more than one full turn"),
        ({"type": "turn", "character": 0, "degrees": -720}, "more than one full turn"),
        ({"type": "turn", "character": 0, "degrees": 90, "speed": 5.0}, r"turn 'speed' 5 m/s is outside"),
        ({"type": "turn", "character": 0, "degrees": 90, "speed": 0.5}, r"outside the trials' speeds 0\.90"),
        ({"type": "turn", "character": 0, "degrees": 90, "speed": "fast"}, "turn 'speed' must be a number"),
        ({"type": "turn", "character": 0, "degrees": 90, "speed": False}, "turn 'speed' must be a number"),
        ('{"type": "turn", "character": 0, "degrees": 90, "speed": NaN}', "turn 'speed' must be a number"),
        ({"type": "turn", "degrees": 90}, "'character'"),
        ({"type": "turn", "character": -1, "degrees": 90}, "'character'"),
        ({"type": "turn", "character": 1.5, "degrees": 90}, "'character'"),
        # heading: a finite angle in degrees and an optional speed in the range
        ({"type": "heading", "character": 0}, "heading needs a numeric 'degrees'"),
        ({"type": "heading", "character": 0, "degrees": "north"}, "heading needs a numeric 'degrees'"),
        ({"type": "heading", "character": 0, "degrees": False}, "heading needs a numeric 'degrees'"),
        ('{"type": "heading", "character": 0, "degrees": -Infinity}', "heading needs a numeric 'degrees'"),
        (
            {"type": "heading", "character": 0, "degrees": 0, "speed": 2.5},
            r"heading 'speed' 2\.5 m/s is outside",
        ),
        ({"type": "heading", "character": 0, "degrees": 0, "speed": {}}, "heading 'speed' must be a number"),
        ({"type": "heading", "character": "0", "degrees": 0}, "'character'"),
        # stop: a character
        ({"type": "stop"}, "'character'"),
        ({"type": "stop", "character": None}, "'character'"),
        ({"type": "stop", "character": True}, "'character'"),
        ({"type": "stop", "character": 2**31}, "'character'"),
        ({"type": "Stop", "character": 0}, "unknown message type"),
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
