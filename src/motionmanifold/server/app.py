"""The web application: the page (``web/``), three.js (installed by npm into ``web/node_modules``),
a JSON status, each character's recording as BVH, and the WebSocket stream (see :mod:`.protocol`).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import socket
import tempfile
import time
from collections.abc import AsyncIterator
from pathlib import Path

import numpy as np
import uvicorn
from fastapi import FastAPI, WebSocket, WebSocketDisconnect
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles

from .. import api as mm
from .options import ServerOptions
from .protocol import HEADER_BYTES, VERSION, ProtocolError, RateLimit, character_bytes, dumps, parse_message
from .stage import Session, Stage

SEND_TIMEOUT = 10.0  # s a client may take to accept one message before it is dropped
THREE = Path("node_modules", "three", "build", "three.module.js")
# the repository's web/ beside src/ (an editable install); MOTIONMANIFOLD_WEB or --web elsewhere
DEFAULT_WEB = Path(__file__).resolve().parents[3] / "web"


def find_web(web: Path | None = None) -> Path:
    """The page's folder, checked to hold the page and an installed three.js."""
    folder = web or Path(os.environ.get("MOTIONMANIFOLD_WEB", DEFAULT_WEB))
    if not (folder / "index.html").is_file():
        raise mm.MotionManifoldError(f"{folder}: no index.html (give the page's folder with --web)")
    if not (folder / THREE).is_file():
        raise mm.MotionManifoldError(
            f"{folder / THREE}: three.js is not installed; run `npm ci --prefix {folder}` (make does)"
        )
    return folder


def create_app(run: mm.Run, options: ServerOptions, web: Path) -> FastAPI:
    state: dict[str, Stage] = {}

    @contextlib.asynccontextmanager
    async def lifespan(_: FastAPI) -> AsyncIterator[None]:
        stage = Stage(run, options, asyncio.get_running_loop())
        state["stage"] = stage
        stage.start()
        try:
            yield
        finally:
            stage.stop()

    app = FastAPI(title="motionmanifold", lifespan=lifespan, docs_url=None, redoc_url=None)
    app.mount("/static", StaticFiles(directory=web), name="static")
    app.mount("/vendor/three", StaticFiles(directory=web / THREE.parent), name="three")

    @app.get("/", include_in_schema=False)
    async def index() -> FileResponse:
        return FileResponse(web / "index.html")

    @app.get("/api/info")
    async def info() -> JSONResponse:
        stage = state["stage"]
        ms = np.asarray(stage.stats.step_ms or [0.0])
        return JSONResponse(
            {
                "trials": stage.trial_speeds,
                "speed_range": list(stage.speed_range),
                "fps": stage.fps,
                "sessions": len(stage.sessions),
                "characters": len(stage.rows),
                "ticks": stage.stats.ticks,
                "late_ticks": stage.stats.late,
                "tick_ms_median": float(np.median(ms)),
                "tick_ms_p99": float(np.percentile(ms, 99)),
            }
        )

    @app.get("/api/sessions/{token}/characters/{character}.bvh")
    async def recording(token: str, character: int) -> Response:
        rec = state["stage"].recording(token, character)
        if rec is None:
            return JSONResponse({"error": "no such session or character, or nothing recorded"}, 404)
        data = await asyncio.to_thread(_bvh_bytes, rec)
        name = f"motionmanifold-{character}.bvh"
        return Response(
            data, media_type="text/plain", headers={"Content-Disposition": f"attachment; filename={name}"}
        )

    @app.websocket("/ws")
    async def stream(ws: WebSocket) -> None:
        await ws.accept()
        stage = state["stage"]
        session = stage.open_session()
        if session is None:
            await ws.send_text(
                dumps("error", message=f"the server is full ({options.sessions_max} sessions)")
            )
            await ws.close(code=1013)
            return
        await ws.send_text(_hello(stage, session))
        pump = asyncio.create_task(_pump(ws, session))
        try:
            await _receive(ws, stage, session, options)
        finally:
            stage.close_session(session)
            pump.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await pump
            with contextlib.suppress(Exception):
                await ws.close()

    return app


def _hello(stage: Stage, session: Session) -> str:
    lo, hi = stage.speed_range
    return dumps(
        "hello",
        version=VERSION,
        session=session.token,
        fps=stage.fps,
        joint_names=list(stage.joint_names),
        parents=stage.parents,
        trials=[{"name": t, "speed": round(v, 3)} for t, v in stage.trial_speeds.items()],
        # to the slider's 0.01 m/s steps, inwards: its ends are speeds the server accepts, and its
        # steps land on round values (a step counts from the slider's minimum)
        speed_range=[math.ceil(lo * 100) / 100, math.floor(hi * 100) / 100],
        characters_max=stage.options.characters_max,
        turns=stage.turns,  # turn and heading commands can be followed (the data has turning trials)
        stops=stage.stops,  # stop commands can be followed (the data has stopping trials)
        prior_variance=stage.run.prior_variance,
        frame_bytes={"header": HEADER_BYTES, "per_character": character_bytes(len(stage.joint_names))},
    )


async def _receive(ws: WebSocket, stage: Stage, session: Session, options: ServerOptions) -> None:
    """Read, check and pass on the client's commands until it leaves, floods or idles."""
    limit = RateLimit(options.commands_per_second, options.commands_burst)
    strikes = 0
    while True:
        try:
            msg = await asyncio.wait_for(ws.receive(), timeout=options.idle_seconds)
        except TimeoutError:
            await _close(ws, 1000, "idle")
            return
        except (WebSocketDisconnect, RuntimeError):
            return
        if msg["type"] == "websocket.disconnect":
            return
        if not limit.take(time.monotonic()):
            strikes += 1
            if strikes >= options.flood_strikes:
                await _close(ws, 1008, "too many messages")
                return
            if strikes % 20 == 1:  # say so, but do not answer a flood with a flood
                session.outbox.put_text(
                    dumps("error", message=f"too many messages (at most {options.commands_per_second:g}/s)")
                )
            continue
        text = msg.get("text")
        try:
            message = parse_message(
                text if text is not None else (msg.get("bytes") or b""),
                options.message_bytes_max,
                stage.trials,
                stage.speed_range,
            )
        except ProtocolError as e:
            session.outbox.put_text(dumps("error", message=str(e)))
            continue
        stage.command(session, message)


async def _pump(ws: WebSocket, session: Session) -> None:
    """Send the session's outbox as it fills; a client that stops reading is dropped."""
    outbox = session.outbox
    try:
        while True:
            await outbox.ready.wait()
            if outbox.overflow:
                await _close(ws, 1008, "not reading")
                return
            texts, frame = outbox.take()
            for text in texts:
                await asyncio.wait_for(ws.send_text(text), SEND_TIMEOUT)
            if frame is not None:
                await asyncio.wait_for(ws.send_bytes(frame), SEND_TIMEOUT)
    except (TimeoutError, WebSocketDisconnect, RuntimeError, OSError):
        await _close(ws, 1011, "send failed")


async def _close(ws: WebSocket, code: int, reason: str) -> None:
    with contextlib.suppress(Exception):
        await asyncio.wait_for(ws.close(code=code, reason=reason), 2.0)


def _bvh_bytes(rec: mm.Recording) -> bytes:
    with tempfile.TemporaryDirectory() as tmp:
        return rec.write_bvh(Path(tmp) / "recording.bvh").read_bytes()


def bind(host: str, port: int) -> socket.socket:
    """The listening socket, or a one-line error (a port in use, an unknown host)."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except OSError as e:
        raise mm.MotionManifoldError(f"--host {host}: {e.strerror or e}") from None
    family, _, _, _, address = infos[0]
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind(address)
    except OSError as e:
        sock.close()
        raise mm.MotionManifoldError(
            f"--port {port}: cannot listen on {host}:{port} ({e.strerror or e})"
        ) from None
    sock.listen(128)
    return sock


def serve(run_dir: Path, options: ServerOptions, web: Path | None = None, echo: bool = True) -> None:
    """Load the run, check the page, listen, print the URL and serve until interrupted."""
    folder = find_web(web)
    if options.record is not None and not options.record.parent.is_dir():
        raise mm.MotionManifoldError(
            f"--record {options.record}: folder {options.record.parent} does not exist"
        )
    if options.record is not None and options.record.suffix.lower() != ".bvh":
        raise mm.MotionManifoldError(f"--record {options.record}: name a .bvh file")
    run = mm.load(run_dir, recipe=options.recipe, device=options.device)
    sock = bind(options.host, options.port)
    host, port = sock.getsockname()[:2]
    app = create_app(run, options, folder)
    config = uvicorn.Config(
        app,
        log_level="warning",
        access_log=False,
        ws_max_size=16 * options.message_bytes_max,  # far bigger messages close the socket
        ws_ping_interval=20.0,  # a client that vanished without closing is noticed and dropped
        ws_ping_timeout=20.0,
        timeout_graceful_shutdown=3,
    )
    if echo:
        shown = f"[{host}]" if ":" in host else host
        print(f"motionmanifold: serving {run_dir} at http://{shown}:{port}/ (Ctrl-C to stop)", flush=True)
    uvicorn.Server(config).run(sockets=[sock])
