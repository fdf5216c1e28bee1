"""A real server on a free loopback port, in a thread, for the tests to talk to."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
import uvicorn

import motionmanifold as mm
from motionmanifold.server.app import bind, create_app
from motionmanifold.server.options import ServerOptions


@dataclass
class Live:
    url: str  # http://127.0.0.1:PORT
    ws: str  # ws://127.0.0.1:PORT/ws
    server: uvicorn.Server
    thread: threading.Thread

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=15)
        assert not self.thread.is_alive()


@pytest.fixture
def fake_web(tmp_path: Path) -> Path:
    """A page folder with what the server checks for (the real page is tested in test_page.py)."""
    web = tmp_path / "web"
    (web / "node_modules/three/build").mkdir(parents=True)
    (web / "index.html").write_text("<!doctype html><title>motionmanifold</title>")
    (web / "node_modules/three/build/three.module.js").write_text("export const REVISION = '0';")
    return web


@pytest.fixture(scope="module")
def served_run(trained_run: Path) -> mm.Run:
    return mm.load(trained_run)


@pytest.fixture
def live(served_run: mm.Run, fake_web: Path) -> Iterator[Callable[..., Live]]:
    """live(web, run, **options) starts a server of that page (default: a fake one) and run (default:
    the tiny trained one) with those ServerOptions; all stop at the test's end."""
    started: list[tuple[uvicorn.Server, threading.Thread]] = []

    def start(web: Path | None = None, run: mm.Run | None = None, **options: object) -> Live:
        opts = ServerOptions(port=0, **options)  # type: ignore[arg-type]
        sock = bind("127.0.0.1", 0)
        port = sock.getsockname()[1]
        config = uvicorn.Config(
            create_app(run or served_run, opts, web or fake_web), log_level="warning", ws_max_size=16 * 1024
        )
        server = uvicorn.Server(config)
        thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
        thread.start()
        deadline = time.monotonic() + 20
        while not server.started:
            assert time.monotonic() < deadline, "the server did not start"
            time.sleep(0.02)
        started.append((server, thread))
        return Live(f"http://127.0.0.1:{port}", f"ws://127.0.0.1:{port}/ws", server, thread)

    yield start
    for server, thread in started:
        server.should_exit = True
        thread.join(timeout=15)
        assert not thread.is_alive()
