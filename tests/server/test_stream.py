"""The server as its clients see it: the stream, every command, and clients that misbehave
(disconnect mid-stream, flood, send garbage, stop reading) without harm to the others."""

from __future__ import annotations

import json
import socket
import time
import urllib.request
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect
from wire import hello, is_frame, of_type, until

from motionmanifold.mocap.bvh import read_bvh
from motionmanifold.server.protocol import decode_frame

Start = Callable[..., Any]


def frames(ws: ClientConnection, n: int) -> list[tuple[int, np.ndarray]]:
    return [until(ws, is_frame) for _ in range(n)]  # type: ignore[misc]


def send(ws: ClientConnection, **msg: object) -> None:
    ws.send(json.dumps(msg))


def test_a_session_streams_frames_and_obeys_commands(live: Start) -> None:
    srv = live()
    with connect(srv.ws) as ws:
        h = hello(ws)
        assert h["trials"] == [{"name": "07_04", "speed": pytest.approx(0.91, abs=0.02)}, h["trials"][1]]  # type: ignore[index]
        assert h["frame_bytes"] == {"header": 8, "per_character": 392} and len(h["parents"]) == 31  # type: ignore[arg-type]
        got = frames(ws, 30)
        numbers = [n for n, _ in got]
        assert numbers == sorted(numbers) and got[-1][1].shape == (1, 5 + 93)
        assert not np.allclose(got[0][1][0, 5:], got[-1][1][0, 5:])  # it moves
        _, hi = h["speed_range"]  # type: ignore[misc]
        send(ws, type="speed", character=0, value=round(hi - 0.1, 2))
        state = until(ws, of_type("state"))
        assert state["characters"][0]["commanded"] == pytest.approx(hi - 0.1, abs=0.01)  # type: ignore[index]
        _, rec = until(ws, lambda m: is_frame(m) and np.isfinite(m[1][0, 1]))  # type: ignore[index, misc]
        assert rec[0, 1] == pytest.approx(hi - 0.1, abs=0.01) and 0 <= rec[0, 3]
        send(ws, type="target", character=0, trial="07_04")
        assert until(ws, of_type("state"))["characters"][0]["following"] == "07_04"  # type: ignore[index]
        send(ws, type="add", trial="07_12")
        state = until(ws, of_type("state"))
        assert [c["id"] for c in state["characters"]] == [0, 1]  # type: ignore[index]
        _, rec = until(ws, lambda m: is_frame(m) and m[1].shape[0] == 2)  # type: ignore[index, misc]
        # the new one starts beside the first, 1.5 m to its right
        assert 0.5 < np.linalg.norm(rec[1, 5:8] - rec[0, 5:8]) < 3.0
        send(ws, type="remove", character=0)
        assert [c["id"] for c in until(ws, of_type("state"))["characters"]] == [1]  # type: ignore[index]
        send(ws, type="reset")
        assert [c["id"] for c in until(ws, of_type("state"))["characters"]] == [2]  # type: ignore[index]
        info = json.loads(urllib.request.urlopen(srv.url + "/api/info", timeout=10).read())
        assert info["sessions"] == 1 and info["characters"] == 1 and info["ticks"] > 30


def test_pause_freezes_the_scene_and_resume_goes_on_from_there(live: Start) -> None:
    srv = live()
    with connect(srv.ws) as ws:
        hello(ws)
        last = frames(ws, 10)[-1]
        send(ws, type="pause")
        while True:  # the frames sent before the pause took effect, then its state
            raw = ws.recv(timeout=10)
            if isinstance(raw, bytes):
                last = decode_frame(raw)
            elif json.loads(raw)["type"] == "state":
                assert json.loads(raw)["paused"] is True
                break
        with pytest.raises(TimeoutError):  # and nothing while paused
            ws.recv(timeout=0.5)
        send(ws, type="add")  # added while paused: joins on resume
        assert len(until(ws, of_type("state"))["characters"]) == 2  # type: ignore[index, arg-type]
        send(ws, type="resume")
        until(ws, of_type("state"))
        number, rec = until(ws, is_frame)  # type: ignore[misc]
        assert number == last[0] + 1
        # one frame's step from where it stopped, not a jump
        assert np.abs(rec[0, 5:8] - last[1][0, 5:8]).max() < 0.1


def test_bad_commands_get_errors_and_the_stream_goes_on(live: Start) -> None:
    srv = live(characters_max=2)
    with connect(srv.ws) as ws:
        hello(ws)
        for bad in [
            "{oops",
            '{"type": "speed", "character": 0, "value": 9}',
            '{"type": "speed", "character": 7, "value": 1.2}',
        ]:
            ws.send(bad)
            msg = until(ws, of_type("error"))
            assert "\n" not in msg["message"]  # type: ignore[index]
        ws.send(b"\x00binary")
        assert "binary" in until(ws, of_type("error"))["message"]  # type: ignore[index]
        ws.send(json.dumps({"type": "add", "pad": "x" * 3000}))
        assert "too long" in until(ws, of_type("error"))["message"]  # type: ignore[index]
        send(ws, type="add")
        until(ws, of_type("state"))
        send(ws, type="add")
        assert "most characters" in until(ws, of_type("error"))["message"]  # type: ignore[index]
        frames(ws, 5)


def test_a_flooding_client_is_cut_off_and_others_are_unaffected(live: Start) -> None:
    srv = live(commands_per_second=20, commands_burst=10, flood_strikes=50)
    with connect(srv.ws) as calm, connect(srv.ws) as flood:
        hello(calm), hello(flood)
        with pytest.raises(ConnectionClosed):
            for _ in range(2000):
                flood.send('{"type": "pause"}')
                time.sleep(0.001)
            flood.recv(timeout=10)
            while True:
                flood.recv(timeout=10)
        assert flood.close_code == 1008
        got = frames(calm, 60)
        # calm got (nearly) every frame: a frame is only dropped when the next is ready before it
        # was sent, which on a loaded machine happens now and then, never wholesale
        assert got[-1][0] - got[0][0] <= 65


def test_clients_that_vanish_or_stop_reading_leave_the_others_alone(live: Start) -> None:
    srv = live()
    port = int(srv.url.rsplit(":", 1)[1])

    def raw_client() -> socket.socket:
        """A WebSocket client by hand: it upgrades, then does only what the test makes it do."""
        sock = socket.create_connection(("127.0.0.1", port))
        sock.sendall(
            b"GET /ws HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            b"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n"
        )
        assert sock.recv(1024).startswith(b"HTTP/1.1 101")
        return sock

    with connect(srv.ws) as calm:
        hello(calm)
        raw_client().close()  # disconnects mid-stream, without a close handshake
        deaf = raw_client()  # never reads: its frames are dropped, not queued
        time.sleep(1.5)
        got = frames(calm, 60)
        assert got[-1][0] - got[0][0] <= 65  # as in the flood test
        sessions = json.loads(urllib.request.urlopen(srv.url + "/api/info", timeout=10).read())["sessions"]
        assert sessions == 2  # calm and deaf; the one that vanished is gone
        deaf.close()
        deadline = time.monotonic() + 10
        while json.loads(urllib.request.urlopen(srv.url + "/api/info", timeout=10).read())["sessions"] != 1:
            assert time.monotonic() < deadline
            time.sleep(0.05)


def test_sessions_are_capped_and_idle_ones_closed(live: Start) -> None:
    srv = live(sessions_max=1, idle_seconds=1.0)
    with connect(srv.ws) as first:
        hello(first)
        with connect(srv.ws) as second:
            msg = json.loads(second.recv(timeout=10))
            assert msg["type"] == "error" and "full" in msg["message"]
            with pytest.raises(ConnectionClosed):
                second.recv(timeout=10)
            assert second.close_code == 1013
        with pytest.raises(ConnectionClosed):
            while True:
                first.recv(timeout=10)
        assert first.close_code == 1000 and first.close_reason == "idle"


def test_save_bvh_downloads_what_was_shown(live: Start, tmp_path: Path) -> None:
    srv = live()
    with connect(srv.ws) as ws:
        token = hello(ws)["session"]
        shown = frames(ws, 40)
        url = f"{srv.url}/api/sessions/{token}/characters/0.bvh"
        data = urllib.request.urlopen(url, timeout=20).read()
        (tmp_path / "s.bvh").write_bytes(data)
        motion = read_bvh(tmp_path / "s.bvh")
        assert motion.n_frames >= 40
        # the last frame shown before the download is in the file, where the page drew it
        last = shown[-1][1][0, 5:].reshape(-1, 3)
        assert np.min(np.abs(motion.joint_positions()[:, 0] - last[0]).sum(axis=1)) < 1e-3
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(f"{srv.url}/api/sessions/nosuch/characters/0.bvh", timeout=10)
        assert e.value.code == 404


def test_record_saves_every_character_when_it_leaves(live: Start, tmp_path: Path) -> None:
    out = tmp_path / "out.bvh"
    srv = live(record=out)
    with connect(srv.ws) as ws:
        hello(ws)
        send(ws, type="add")
        # 30 frames that show the added character (one already on its way when the add was sent
        # does not: on a loaded machine the recording then held 29)
        for _ in range(30):
            until(ws, lambda m: is_frame(m) and len(m[1]) == 2)
        send(ws, type="remove", character=1)
        until(ws, of_type("state"))
    deadline = time.monotonic() + 10
    while not (tmp_path / "out_2.bvh").exists():
        assert time.monotonic() < deadline, sorted(p.name for p in tmp_path.iterdir())
        time.sleep(0.05)
    assert read_bvh(out).n_frames >= 30 and read_bvh(tmp_path / "out_2.bvh").n_frames >= 30
    # and the characters still shown when the server stops
    with connect(srv.ws) as ws:
        hello(ws)
        frames(ws, 20)
        srv.stop()
    assert read_bvh(tmp_path / "out_3.bvh").n_frames >= 20
