"""Turn, heading and stop over the WebSocket: the hello says whether the run can do them, the
server applies them to the one character named (on a subject-16 run that turns and stops), and a
run that cannot (subject 07) refuses them with an ``error`` while the session goes on."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from websockets.sync.client import ClientConnection, connect
from wire import hello, is_frame, of_type, until

import motionmanifold as mm
from motionmanifold.server.protocol import VERSION

Start = Callable[..., Any]
HEADING = 4  # a frame record's heading (radians, unwrapped: the integral of the yaw rate)


def frames(ws: ClientConnection, n: int) -> list[np.ndarray]:
    """The next n frames' records (C, 5 + 3J)."""
    return [until(ws, is_frame)[1] for _ in range(n)]


def send(ws: ClientConnection, **msg: object) -> None:
    ws.send(json.dumps(msg))


def wrapped(degrees: float) -> float:
    return (degrees + 180.0) % 360.0 - 180.0


@pytest.fixture(scope="module")
def steering_run(stopping_run: Path) -> mm.Run:
    """Subject 16: a straight walk, a 90-degree turn and a slow walk that stops."""
    return mm.load(stopping_run)


def test_the_hello_says_whether_the_run_turns_and_stops(live: Start, steering_run: mm.Run) -> None:
    assert steering_run.can_turn and steering_run.can_stop
    with connect(live().ws) as ws:  # the tiny subject-07 run: straight walks only
        h = hello(ws)
        assert h["version"] == VERSION and h["turns"] is False and h["stops"] is False
    with connect(live(run=steering_run).ws) as ws:
        h = hello(ws)
        assert h["version"] == VERSION and h["turns"] is True and h["stops"] is True


def test_turn_heading_and_stop_steer_the_character_named(live: Start, steering_run: mm.Run) -> None:
    srv = live(run=steering_run)
    with connect(srv.ws) as ws:
        hello(ws)
        send(ws, type="add")  # the state of the first character's start comes first
        state = until(ws, lambda m: of_type("state")(m) and len(m["characters"]) == 2)
        assert [c["id"] for c in state["characters"]] == [0, 1]
        # both walk at a speed (they start in the middling trial, here the turn); on data that
        # turns, a speed command keeps the heading the character has then: that is its goal
        lo, hi = steering_run.speed_range
        v = round((lo + hi) / 2, 2)
        send(ws, type="speed", character=0, value=v)
        send(ws, type="speed", character=1, value=v)
        state = until(ws, lambda m: of_type("state")(m) and m["characters"][1]["commanded"] is not None)
        assert [c["following"] for c in state["characters"]] == [f"speed={v:g}"] * 2
        goals = [c["heading"] for c in state["characters"]]
        assert all(isinstance(g, float) for g in goals)
        before = frames(ws, 20)[-1]
        assert before.shape[0] == 2
        start = math.degrees(float(before[0, HEADING]))

        # a 90-degree turn to the left: character 0's goal is 90 degrees left of its heading now
        send(ws, type="turn", character=0, degrees=90)
        state = until(ws, of_type("state"))
        c0, c1 = state["characters"]
        assert c0["following"].endswith("turn=90") and not c1["following"].endswith("turn=90")
        assert c0["heading"] == pytest.approx(wrapped(start + 90), abs=5)
        assert c1["heading"] == goals[1]  # untouched
        # it turns left (the heading grows) within 3 s, and the other character walks on
        recs = frames(ws, 180)
        turned = [math.degrees(float(r[0, HEADING])) - start for r in recs]
        other = [math.degrees(float(r[1, HEADING] - before[1, HEADING])) for r in recs]
        assert max(turned) > 45, f"character 0 turned at most {max(turned):.0f} degrees"
        assert max(np.abs(other)) < max(turned) - 20

        # an absolute heading, at a given speed: the state says both
        send(ws, type="heading", character=1, degrees=-45, speed=v)
        c1 = until(ws, of_type("state"))["characters"][1]
        assert c1["following"] == f"speed={v:g},heading=-45"
        assert c1["heading"] == pytest.approx(-45) and c1["commanded"] == pytest.approx(v)
        rec = until(ws, lambda m: is_frame(m) and m[1][1, 1] == pytest.approx(v, abs=1e-4))[1]
        assert rec[1, 1] == pytest.approx(v, abs=1e-4)

        # stop: commanded 0 m/s, no heading to keep, and the walked speed falls
        send(ws, type="stop", character=0)
        c0, c1 = until(ws, of_type("state"))["characters"]
        assert c0["following"] == "stop" and c0["commanded"] == 0.0 and c0["heading"] is None
        assert c1["following"] == f"speed={v:g},heading=-45"  # untouched
        recs = frames(ws, 240)
        assert all(r[0, 1] == 0.0 for r in recs)
        measured = [float(r[0, 2]) for r in recs if np.isfinite(r[0, 2])]
        assert measured and min(measured) < 0.5 * max(measured)

        # a stopped character turns only when told at what speed it walks on
        send(ws, type="turn", character=0, degrees=-90)
        error = until(ws, of_type("error"))["message"]
        assert "stopped" in error and "'speed'" in error and "\n" not in error
        send(ws, type="turn", character=0, degrees=-90, speed=v)
        c0 = until(ws, of_type("state"))["characters"][0]
        assert c0["following"] == f"speed={v:g},turn=-90" and c0["commanded"] == pytest.approx(v)

        # a character that is not there, and a turn too far: errors, and the stream goes on
        send(ws, type="turn", character=7, degrees=90)
        assert "no character 7" in until(ws, of_type("error"))["message"]
        send(ws, type="turn", character=0, degrees=400)
        assert "full turn" in until(ws, of_type("error"))["message"]
        assert frames(ws, 5)[-1].shape[0] == 2


def test_a_run_without_turns_or_stops_refuses_them_and_goes_on(live: Start) -> None:
    srv = live()  # the tiny subject-07 run
    with connect(srv.ws) as ws:
        hello(ws)
        frames(ws, 5)
        for msg, words in [
            ({"type": "turn", "character": 0, "degrees": 90}, "no training trial turns"),
            ({"type": "heading", "character": 0, "degrees": -45, "speed": 1.2}, "no training trial turns"),
            ({"type": "stop", "character": 0}, "no training trial stops"),
        ]:
            send(ws, **msg)
            error = until(ws, of_type("error"))["message"]
            assert words in error and "\n" not in error
        # nothing changed, and the session still obeys
        send(ws, type="speed", character=0, value=1.2)
        c0 = until(ws, of_type("state"))["characters"][0]
        assert c0["commanded"] == pytest.approx(1.2) and c0["heading"] is None
        assert "turn" not in c0["following"] and "stop" not in c0["following"]
        assert frames(ws, 5)[-1].shape[0] == 1
