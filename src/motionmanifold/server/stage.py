"""Every session's characters, stepped as one batch on the server's own clock.

One :class:`motionmanifold.api.Crowd` holds the characters of all sessions that are not paused;
the stage thread steps it once per tick (1 / fps s, whatever the clients do), so 50 characters
cost one batched step instead of 50 (benchmarks/bench_serve.py). A paused session's characters
are split off into a crowd of their own, which keeps their state, and joined again on resume.

Threads: everything that touches a crowd runs in the stage thread. The event loop hands it work
with :meth:`Stage.submit` (run at the start of the next tick, so a command takes effect on the next
frame) and gets frames and messages back through each session's :class:`Outbox`, one
``call_soon_threadsafe`` per tick. Nothing a client does blocks the clock: a slow client only
misses frames (its outbox keeps the latest one).
"""

from __future__ import annotations

import asyncio
import logging
import math
import queue
import secrets
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from .. import api as mm
from .options import ServerOptions
from .protocol import (
    AddMessage,
    HeadingMessage,
    Message,
    RemoveMessage,
    SceneMessage,
    SpeedMessage,
    StopMessage,
    TargetMessage,
    TurnMessage,
    dumps,
    encode_frame,
    records,
)

log = logging.getLogger(__name__)
VARIANCE_EVERY = 15  # ticks


class Outbox:
    """What waits to be sent to one client: text messages in order (bounded) and the latest frame
    only (a frame not sent before the next one is dropped). Used from the event loop only."""

    TEXTS_MAX = 64

    def __init__(self) -> None:
        self.texts: list[str] = []
        self.frame: bytes | None = None
        self.dropped = 0  # frames replaced before they were sent
        self.overflow = False  # more texts waited than TEXTS_MAX: the client does not read
        self.ready = asyncio.Event()

    def put_text(self, text: str) -> None:
        if len(self.texts) >= self.TEXTS_MAX:
            self.overflow = True
        else:
            self.texts.append(text)
        self.ready.set()

    def put_frame(self, data: bytes) -> None:
        if self.frame is not None:
            self.dropped += 1
        self.frame = data
        self.ready.set()

    def take(self) -> tuple[list[str], bytes | None]:
        texts, frame = self.texts, self.frame
        self.texts, self.frame = [], None
        self.ready.clear()
        return texts, frame


@dataclass(eq=False)
class Session:
    """One client's scene. ``ids`` are the characters' ids (stable, never reused in a session);
    the rest is the stage thread's."""

    token: str
    outbox: Outbox
    ids: list[int] = field(default_factory=list)
    next_id: int = 0
    paused: bool = False
    parked: mm.Crowd | None = None  # the characters while paused
    recordings: dict[int, mm.Recording] = field(default_factory=dict)
    frames: int = 0  # frames sent
    closed: bool = False


@dataclass
class TickStats:
    """The clock's health: how long steps take and how late ticks start."""

    ticks: int = 0
    late: int = 0  # ticks started more than one period late
    step_ms: list[float] = field(default_factory=list)  # the last ~10 s

    def add(self, ms: float, late: bool) -> None:
        self.ticks += 1
        self.late += late
        self.step_ms.append(ms)
        if len(self.step_ms) > 600:
            del self.step_ms[:100]


class Stage:
    def __init__(self, run: mm.Run, options: ServerOptions, loop: asyncio.AbstractEventLoop) -> None:
        self.run, self.options, self.loop = run, options, loop
        self.fps = run.fps
        speeds = run.trial_speeds
        self.trials = run.trials
        self.first_trial = self.trials[len(self.trials) // 2]  # a middling speed
        self.speed_range = run.speed_range
        self.joint_names = run.skeleton.names
        self.parents = [int(p) for p in run.skeleton.parents]
        self.trial_speeds = speeds
        # whether turn / heading and stop commands can be followed (the hello says so)
        self.turns, self.stops = run.can_turn, run.can_stop
        self.crowd: mm.Crowd | None = None
        self.rows: list[tuple[Session, int]] = []  # crowd row -> (session, character id)
        self.sessions: dict[str, Session] = {}  # the loop's view: open sessions by token
        self.lock = threading.Lock()  # held while the stage thread ticks
        self.stats = TickStats()
        self._work: queue.SimpleQueue[Callable[[], None]] = queue.SimpleQueue()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._clock, name="stage", daemon=True)
        self._speed = mm.SpeedConfig(blend=options.blend)
        self._out: list[tuple[Session, str | bytes]] = []  # what this tick sends
        self._recorded = 0  # --record files written
        self._variance = np.zeros(0)  # every row's GP variance, refreshed every VARIANCE_EVERY ticks
        self._variance_pool = ThreadPoolExecutor(1, thread_name_prefix="variance")
        self._variance_job: tuple[int, Future[np.ndarray]] | None = None
        self._rows_version = 0  # changes whenever rows change
        self._record_frames = round(
            (options.record_seconds_with_file if options.record else options.record_seconds) * self.fps
        )

    # ---- the loop's side -------------------------------------------------------------------

    def start(self) -> None:
        torch.set_num_threads(self.options.threads)
        self.run.warm_up(self.options.precision)  # compile now, not in the first client's tick
        self._thread.start()

    def stop(self) -> None:
        """Stop the clock, then save every character still shown (with --record)."""
        self._stop.set()
        self._thread.join(timeout=10)
        self._variance_pool.shutdown(wait=True)
        with self.lock:
            self._out = []  # nobody to receive what is sent now
            self._drain()  # the work the clock did not get to: sessions closed as the server stopped
            for session in list(self.sessions.values()):
                self._leave(session, list(session.ids))

    def open_session(self) -> Session | None:
        """A new session with one character (made at the next tick), or None when full."""
        if len(self.sessions) >= self.options.sessions_max:
            return None
        session = Session(secrets.token_hex(8), Outbox())
        self.sessions[session.token] = session
        self.submit(lambda: self._add(session, AddMessage(None)))
        return session

    def close_session(self, session: Session) -> None:
        if self.sessions.pop(session.token, None) is None:
            return
        session.closed = True
        self.submit(lambda: self._leave(session, list(session.ids)))

    def command(self, session: Session, message: Message) -> None:
        """Apply a checked client message at the next tick (errors go back to the session)."""
        self.submit(lambda: self._command(session, message))

    def submit(self, work: Callable[[], None]) -> None:
        self._work.put(work)

    def recording(self, token: str, character: int) -> mm.Recording | None:
        """A copy of a character's recording (to write while the stage goes on), if there is one."""
        with self.lock:
            session = self.sessions.get(token)
            rec = None if session is None else session.recordings.get(character)
            return None if rec is None or len(rec) == 0 else rec.copy()

    # ---- the stage thread ------------------------------------------------------------------

    def _clock(self) -> None:
        period = 1.0 / self.fps
        next_tick = time.perf_counter()
        while not self._stop.is_set():
            now = time.perf_counter()
            if now < next_tick:
                time.sleep(next_tick - now)
            late = time.perf_counter() - next_tick > period
            if late:  # far behind (a hiccup of the machine): start again from now, do not race
                next_tick = time.perf_counter()
            next_tick += period
            t0 = time.perf_counter()
            with self.lock:
                try:
                    self._tick()
                except Exception:  # a bug must not stop the clock for every client
                    log.exception("stage: a tick failed")
            self.stats.add((time.perf_counter() - t0) * 1e3, late)

    def _tick(self) -> None:
        out: list[tuple[Session, str | bytes]] = []
        self._out = out
        self._drain()
        crowd = self.crowd
        if crowd is not None and crowd.batch:
            frame = crowd.step()
            self._refresh_variance(frame)
            recs = records(
                [c for _, c in self.rows],
                frame.commanded,
                frame.speed,
                self._variance,
                frame.heading,
                frame.joints,
            )
            groups: dict[Session, list[int]] = {}
            for row, (session, character) in enumerate(self.rows):
                groups.setdefault(session, []).append(row)
                session.recordings[character].add(frame, row)
            for session, rows in groups.items():
                session.frames += 1
                out.append((session, encode_frame(session.frames, recs[rows])))
        if out:
            self.loop.call_soon_threadsafe(_deliver, out)

    def _drain(self) -> None:
        """Run the work handed over since the last tick, in order."""
        while True:
            try:
                work = self._work.get_nowait()
            except queue.Empty:
                return
            work()

    def _refresh_variance(self, frame: mm.Frame) -> None:
        """The readout's GP variance, at 4 Hz and off the clock: its float64 triangular solve
        against every training frame reads the whole Cholesky factor (38 MB for the 2,179 frames
        of subject 07) whatever the batch, as long as half a 50-character step; a worker thread
        computes it (torch lets go of the GIL meanwhile) and the frames carry the latest result."""
        job = self._variance_job
        if job is not None and job[1].done():
            version, future = job
            self._variance_job = None
            if version == self._rows_version:  # still the same characters in the same rows
                self._variance = future.result()
        if len(self._variance) != frame.batch:  # new rows (rare): now, on the clock
            self._variance = frame.variance
        if self._variance_job is None and self.stats.ticks % VARIANCE_EVERY == 0:
            self._variance_job = (self._rows_version, self._variance_pool.submit(lambda: frame.variance))

    def _send(self, session: Session, kind: str, **fields: object) -> None:
        self._out.append((session, dumps(kind, **fields)))

    def _error(self, session: Session, message: str) -> None:
        self._send(session, "error", message=message)

    def _rows_changed(self) -> None:
        """The cached variances are of other characters now; a job under way is too."""
        self._rows_version += 1
        self._variance = np.zeros(0)
        self._variance_job = None

    def _rows_of(self, session: Session) -> list[int]:
        return [row for row, (s, _) in enumerate(self.rows) if s is session]

    def _locate(self, session: Session, character: int) -> tuple[mm.Crowd, int]:
        """The crowd that holds a character of the session, and its row there."""
        if character not in session.ids:
            raise mm.MotionManifoldError(f"no character {character} in this scene")
        if session.paused:
            assert session.parked is not None
            return session.parked, session.ids.index(character)
        assert self.crowd is not None
        return self.crowd, self.rows.index((session, character))

    def _command(self, session: Session, message: Message) -> None:
        if session.closed:
            return
        try:
            if isinstance(message, SpeedMessage):
                crowd, row = self._locate(session, message.character)
                crowd.set_speed(message.value, characters=row)
            elif isinstance(message, TargetMessage):
                crowd, row = self._locate(session, message.character)
                crowd.set_target(message.trial, characters=row)
            elif isinstance(message, TurnMessage | HeadingMessage):
                crowd, row = self._locate(session, message.character)
                self._steer(crowd, row, message)
            elif isinstance(message, StopMessage):
                crowd, row = self._locate(session, message.character)
                crowd.stop(characters=row)
            elif isinstance(message, AddMessage):
                self._add(session, message)
                return  # _add sends the state
            elif isinstance(message, RemoveMessage):
                self._locate(session, message.character)
                self._leave(session, [message.character])
            elif message.action == "reset":
                self._leave(session, list(session.ids))
                self._add(session, AddMessage(None))
                return
            else:
                self._pause(session, message)
        except mm.MotionManifoldError as e:
            self._error(session, str(e))
            return
        self._state(session)

    def _steer(self, crowd: mm.Crowd, row: int, message: TurnMessage | HeadingMessage) -> None:
        """A turn or heading command (without a speed: the speed commanded now)."""
        if isinstance(message, TurnMessage):
            crowd.set_turn(message.degrees, speed=message.speed, characters=row)
        else:
            crowd.set_heading(message.degrees, speed=message.speed, characters=row)

    def _pause(self, session: Session, message: SceneMessage) -> None:
        if message.action == "pause" and not session.paused:
            if session.ids:
                assert self.crowd is not None
                rows = self._rows_of(session)
                session.parked = self.crowd.split(rows)
                self.rows = [r for r in self.rows if r[0] is not session]
                self._rows_changed()
            session.paused = True
        elif message.action == "resume" and session.paused:
            if session.parked is not None and session.parked.batch:
                self._join(session, session.parked)
            session.parked, session.paused = None, False

    def _join(self, session: Session, crowd: mm.Crowd, ids: list[int] | None = None) -> None:
        """A session's characters (``ids``, default: all of its own) into the stepped batch."""
        if self.crowd is None:
            self.crowd = crowd
        else:
            self.crowd.join(crowd)
        self.rows += [(session, c) for c in (session.ids if ids is None else ids)]
        self._rows_changed()

    def _add(self, session: Session, message: AddMessage) -> None:
        if session.closed:
            return
        opts = self.options
        if len(session.ids) >= opts.characters_max:
            self._error(session, f"this scene has the most characters allowed ({opts.characters_max})")
            return
        # list(): the event loop may open a session meanwhile (a copy of a dict is atomic)
        parked = sum(s.parked.batch for s in list(self.sessions.values()) if s.parked is not None)
        if len(self.rows) + parked >= opts.characters_total_max:
            self._error(session, f"the server runs the most characters it can ({opts.characters_total_max})")
            return
        position, heading = self._beside(session)
        new = self.run.controller(
            [f"{message.trial or self.first_trial}@0"],
            default="hold",
            speed=self._speed,
            precision=opts.precision,
            positions=[position],
            headings=[heading],
            confine=opts.confine,
        )
        character = session.next_id
        session.next_id += 1
        session.ids.append(character)
        if not session.paused:
            self._join(session, new, [character])
        elif session.parked is None:
            session.parked = new
        else:
            session.parked.join(new)
        session.recordings[character] = mm.Recording(
            self.run, self._record_frames, f"{session.token}-{character}"
        )
        self._state(session)

    def _beside(self, session: Session) -> tuple[tuple[float, float], float]:
        """Where a new character starts: to the right of the session's last one, facing as it does
        (the first at the origin, facing +z)."""
        if not session.ids:
            return (0.0, 0.0), 0.0
        crowd, row = self._locate(session, session.ids[-1])
        root, heading = crowd.frame.root[row], float(crowd.frame.heading[row])
        s = self.options.spacing
        # the right of a character facing heading (yaw about +y, 0 facing +z) is (-cos, sin)
        return (float(root[0] - s * math.cos(heading)), float(root[2] + s * math.sin(heading))), heading

    def _leave(self, session: Session, characters: list[int]) -> None:
        """Take characters out of the scene (saving each with --record)."""
        if not characters:
            return
        if session.paused and session.parked is not None:
            rows = [session.ids.index(c) for c in characters]
            session.parked.remove(rows)
        elif self.crowd is not None:
            rows = [self.rows.index((session, c)) for c in characters]
            self.crowd.remove(rows)
            gone = set(rows)
            self.rows = [r for i, r in enumerate(self.rows) if i not in gone]
            self._rows_changed()
        for c in characters:
            session.ids.remove(c)
            rec = session.recordings.pop(c, None)
            if rec is not None and self.options.record is not None and len(rec):
                self._save(rec)

    def _save(self, rec: mm.Recording) -> None:
        path = _numbered(self.options.record, self._recorded)  # type: ignore[arg-type]
        self._recorded += 1
        try:
            rec.write_bvh(path)
            log.warning("recorded %d frames to %s", len(rec), path)
        except (mm.MotionManifoldError, OSError) as e:
            log.error("--record: could not write %s: %s", path, e)

    def _state(self, session: Session) -> None:
        if session.paused:
            crowd, rows = session.parked, list(range(len(session.ids)))
        else:
            crowd, rows = self.crowd, [self.rows.index((session, c)) for c in session.ids]
        labels = crowd.commands() if crowd is not None else []
        commanded = crowd.commanded() if crowd is not None else np.zeros(0)
        goals = crowd.commanded_headings() if crowd is not None else np.zeros(0)
        chars = [
            {
                "id": c,
                "following": labels[r],
                "commanded": float(commanded[r]) if np.isfinite(commanded[r]) else None,
                "heading": round(float(goals[r]), 3) if np.isfinite(goals[r]) else None,
            }
            for c, r in zip(session.ids, rows, strict=True)
        ]
        self._send(session, "state", paused=session.paused, characters=chars)


def _deliver(out: list[tuple[Session, str | bytes]]) -> None:
    """In the event loop: one tick's frames and messages into the sessions' outboxes."""
    for session, item in out:
        if session.closed:
            continue
        if isinstance(item, bytes):
            session.outbox.put_frame(item)
        else:
            session.outbox.put_text(item)


def _numbered(path: Path, k: int) -> Path:
    """--record's k-th file: out.bvh, then out_2.bvh, out_3.bvh, ..."""
    return path if k == 0 else path.with_name(f"{path.stem}_{k + 1}{path.suffix}")
