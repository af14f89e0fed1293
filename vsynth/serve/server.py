"""The ``vsynth serve`` process: a WebSocket server (the ``websockets`` library, asyncio) streaming live
synthesis to any number of clients, and the browser page served from the same port.

* ``GET /`` the page (microphone -> lip opening and phone, drawn live), ``GET /models``, ``GET /outputs``,
  ``GET /schema.json``; the WebSocket at ``/ws`` (protocol: :mod:`vsynth.serve.protocol`, docs/serve.md).
* Every model is loaded once and shared read-only; every session has its own synthesiser, and its pushes
  run one at a time on a pool of worker threads, so the event loop only moves bytes.
* **Backpressure.**  A session's frames wait in a queue for the client to read them; a client whose socket
  is full while more than ``max_pending_frames`` pile up is sent ``too_slow`` and dropped, the others carry on.  Audio
  a session has not synthesised yet waits up to ``max_pending_audio_s`` before the server stops reading
  that socket (TCP then slows the client down).
* **Bad input** of any kind is one ``error`` message on that session and a close; nothing a client sends
  reaches the synthesiser unchecked, and nothing it does stops the server.  One log line per session.
* With a ``token`` every request needs it (``Authorization: Bearer TOKEN`` or ``?token=TOKEN``); browsers'
  cross-origin WebSocket requests are refused either way.
"""

from __future__ import annotations

import asyncio
import functools
import hmac
import itertools
import json
import logging
import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from http import HTTPStatus
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

import numpy as np

from vsynth.serve.outputs import OUTPUTS
from vsynth.serve.protocol import MAX_MESSAGE_BYTES, SCHEMA, ProtocolError, decode_audio, message, parse
from vsynth.serve.session import Session

__all__ = ["LOOPBACK", "ServeConfig", "Server"]

log = logging.getLogger("vsynth.serve")

LOOPBACK = ("127.0.0.1", "::1", "localhost")
"""Hosts that may be bound without an access token."""

_PAGE = Path(__file__).resolve().parent / "page"
_FILES = {"/": ("index.html", "text/html; charset=utf-8"), "/app.js": ("app.js", "text/javascript; charset=utf-8"),
          "/worklet.js": ("worklet.js", "text/javascript; charset=utf-8")}
_CLOSE_CODES = {"shutdown": 1001, "internal": 1011, "busy": 1013}


@dataclass(frozen=True)
class ServeConfig:
    """How the server runs (``vsynth serve`` options).

    Parameters
    ----------
    host, port : str, int
    token : str, optional
        Access token every request must carry (required off loopback).
    max_sessions : int
        Sessions at once; one more gets ``busy``.
    max_session_s : float
        Audio one session may stream (s); more gets ``session_too_long``.
    max_pending_frames : int
        Frames a session may leave unread, its socket full, before it is dropped (``too_slow``).
    send_timeout_s : float
        Longest a frame may wait for the client to take it before the client is dropped (``too_slow``).
    max_pending_audio_s : float
        Audio a session may have waiting for synthesis before its socket is no longer read.
    open_timeout_s : float
        Time a new connection has to send ``open``.
    close_timeout_s : float
        Time the client has to take a session's last message and answer the close before it is dropped.
    workers : int, optional
        Synthesis threads (default: the number of CPUs).
    """

    host: str = "127.0.0.1"
    port: int = 8765
    token: str | None = None
    max_sessions: int = 16
    max_session_s: float = 600.0
    max_pending_frames: int = 600
    send_timeout_s: float = 10.0
    max_pending_audio_s: float = 10.0
    open_timeout_s: float = 10.0
    close_timeout_s: float = 5.0
    workers: int | None = None


class Server:
    """``vsynth serve`` (see module doc): ``await start()``, then ``await stop()``.

    Parameters
    ----------
    models : dict
        Name -> loaded :class:`~vsynth.model.Model`.
    config : ServeConfig
    """

    def __init__(self, models: dict, config: ServeConfig | None = None):
        self.models, self.config = dict(models), config or ServeConfig()
        self.pool = ThreadPoolExecutor(max_workers=self.config.workers or os.cpu_count() or 2,
                                       thread_name_prefix="vsynth-serve")
        self.connections: set[_Connection] = set()
        self.sessions_started = 0
        self._ids = itertools.count(1)
        self._ws_server = None
        self.port: int | None = None

    # ---- life -----------------------------------------------------------------------------------
    async def start(self) -> int:
        """Warm every model up, bind, and return the port."""
        from websockets.asyncio.server import serve

        loop = asyncio.get_running_loop()
        for model in self.models.values():
            await loop.run_in_executor(self.pool, _warm_up, model)
        self._ws_server = await serve(self._handle, self.config.host, self.config.port, process_request=self._http,
                                      compression=None, max_size=MAX_MESSAGE_BYTES, max_queue=64,
                                      ping_interval=20, ping_timeout=20,
                                      close_timeout=self.config.close_timeout_s)
        self.port = int(next(iter(self._ws_server.sockets)).getsockname()[1])
        log.info("listening on http://%s:%d/ (WebSocket /ws), models: %s", _host_url(self.config.host), self.port,
                 ", ".join(self.models))
        return self.port

    async def stop(self, timeout_s: float = 5.0) -> None:
        """Close every session (``error`` ``shutdown``, close code 1001), then the server."""
        conns = list(self.connections)
        for c in conns:
            c.stop("shutdown", "shutdown", "the server is shutting down")
        if conns:
            await asyncio.wait([asyncio.ensure_future(c.finished.wait()) for c in conns], timeout=timeout_s)
        if self._ws_server is not None:
            self._ws_server.close()
            try:
                await asyncio.wait_for(self._ws_server.wait_closed(), timeout_s)
            except asyncio.TimeoutError:
                pass
        self.pool.shutdown(wait=False, cancel_futures=True)
        log.info("stopped (%d sessions closed, %d served)", len(conns), self.sessions_started)

    # ---- HTTP -----------------------------------------------------------------------------------
    def _http(self, connection, request):
        url = urlsplit(request.path)
        if self.config.token and not _authorised(request, url, self.config.token):
            return _response(HTTPStatus.UNAUTHORIZED, b"an access token is needed: ?token=... or "
                             b"Authorization: Bearer ...\n", "text/plain; charset=utf-8")
        origin = request.headers.get("Origin")
        if origin is not None and origin not in _own_origins(request):
            return _response(HTTPStatus.FORBIDDEN, b"cross-origin requests are refused\n", "text/plain; charset=utf-8")
        if url.path == "/ws":
            return None  # the WebSocket handshake goes on
        if url.path in _FILES:
            name, ctype = _FILES[url.path]
            return _response(HTTPStatus.OK, (_PAGE / name).read_bytes(), ctype)
        if url.path == "/models":
            return _json([{"name": k, "fps": float(m.fps), "n_vertices": int(m.pca.mean_.size // 3)}
                          for k, m in self.models.items()])
        if url.path == "/outputs":
            return _json([{"name": k.name, "summary": k.summary, "binary": k.binary, "fields": k.fields}
                          for k in OUTPUTS.values()])
        if url.path == "/schema.json":
            return _json(SCHEMA)
        return _response(HTTPStatus.NOT_FOUND, b"not found\n", "text/plain; charset=utf-8")

    # ---- WebSocket ------------------------------------------------------------------------------
    async def _handle(self, ws) -> None:
        conn = _Connection(self, ws, f"s{next(self._ids)}")
        self.connections.add(conn)
        try:
            await conn.run()
        finally:
            self.connections.discard(conn)
            conn.finished.set()


def _warm_up(model) -> None:
    """Compile and cache what the first session would otherwise wait for."""
    from vsynth.live import LiveSynthesiser

    LiveSynthesiser(model, sr=16000, keep_trace=False).push(np.zeros(8000, np.float32), final=True)


def _host_url(host: str) -> str:
    return f"[{host}]" if ":" in host else host


def _authorised(request, url, token: str) -> bool:
    given = parse_qs(url.query).get("token", [""])[0]
    auth = request.headers.get("Authorization", "")
    if auth.startswith("Bearer "):
        given = auth[len("Bearer "):]
    return hmac.compare_digest(given.encode(), token.encode())


def _own_origins(request) -> set[str]:
    host = request.headers.get("Host", "")
    return {f"http://{host}", f"https://{host}"}


def _response(status: HTTPStatus, body: bytes, ctype: str):
    from websockets.datastructures import Headers
    from websockets.http11 import Response

    headers = Headers([("Content-Type", ctype), ("Content-Length", str(len(body))), ("Cache-Control", "no-store"),
                       ("X-Content-Type-Options", "nosniff")])
    return Response(status.value, status.phrase, headers, body)


def _json(obj):
    return _response(HTTPStatus.OK, json.dumps(obj, indent=1).encode(), "application/json")


class _Connection:
    """One WebSocket: a reader, a synthesis worker and a sender, until ``done``, an error or a disconnect."""

    def __init__(self, server: Server, ws, sid: str):
        self.server, self.ws, self.sid, self.cfg = server, ws, sid, server.config
        self.session: Session | None = None
        self.finished = asyncio.Event()
        self._over = asyncio.Event()
        self.end: tuple[str, str | None, str | None] | None = None  # (reason, error code, message)
        self._audio: asyncio.Queue = asyncio.Queue()
        self._queued_audio_s = 0.0
        self._room = asyncio.Event()
        self._room.set()
        self._out: asyncio.Queue = asyncio.Queue()
        self._t0 = time.perf_counter()

    def stop(self, reason: str, code: str | None = None, text: str | None = None) -> None:
        if self.end is None:
            self.end = (reason, code, text)
        self._over.set()

    async def run(self) -> None:
        tasks = []
        try:
            if await self._open():
                tasks = [asyncio.create_task(f()) for f in (self._read, self._work, self._send)]
            await self._over.wait()
        finally:
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
            await self._close()
            if self.session is not None:
                self.session.close()
            self._log()

    async def _open(self) -> bool:
        """Read ``open`` and make the session; False (and an error) when that failed."""
        from websockets.exceptions import ConnectionClosed

        try:
            data = await asyncio.wait_for(self.ws.recv(), self.cfg.open_timeout_s)
            if isinstance(data, bytes):
                raise ProtocolError("not_open", "audio before open")
            msg = parse(data)
            if msg["type"] != "open":
                raise ProtocolError("not_open", f"{msg['type']} before open")
            model = self.server.models.get(msg["model"])
            if model is None:
                raise ProtocolError("unknown_model", f"open: model {msg['model'][:60]!r} is not served (served: "
                                                     f"{', '.join(self.server.models)})")
            if sum(c.session is not None for c in self.server.connections) >= self.cfg.max_sessions:
                raise ProtocolError("busy", f"the server holds {self.cfg.max_sessions} sessions, its limit")
            loop = asyncio.get_running_loop()  # eSpeak NG may run for a transcript: off the event loop
            self.session = await loop.run_in_executor(self.server.pool, Session, self.sid, msg["model"], model, msg)
            self.server.sessions_started += 1
            await self.ws.send(self.session.ready())
            return True
        except ProtocolError as exc:
            self.stop("error", exc.code, str(exc))
        except asyncio.TimeoutError:
            self.stop("error", "not_open", f"no open within {self.cfg.open_timeout_s:g} s")
        except ConnectionClosed:
            self.stop("disconnected")
        return False

    async def _read(self) -> None:
        from websockets.exceptions import ConnectionClosed

        s = self.session
        try:
            async for data in self.ws:
                now = time.perf_counter()
                if isinstance(data, str):
                    msg = parse(data)
                    if msg["type"] == "open":
                        raise ProtocolError("already_open", "this connection's session is open already")
                    self._audio.put_nowait((msg["type"], now))
                    return  # end or cancel: nothing more is read
                y = decode_audio(data, fmt=s.fmt, sr=s.sr)
                self._queued_audio_s += len(y) / s.sr
                if s.audio_s + self._queued_audio_s > self.cfg.max_session_s:
                    raise ProtocolError("session_too_long", f"the session reached {self.cfg.max_session_s:g} s of "
                                                            "audio, the server's limit: open a new one")
                self._audio.put_nowait((y, now))
                if self._queued_audio_s > self.cfg.max_pending_audio_s:
                    self._room.clear()
                    await self._room.wait()  # TCP backpressure until the synthesis catches up
            self.stop("disconnected")
        except ProtocolError as exc:
            self.stop("error", exc.code, str(exc))
        except ConnectionClosed:
            self.stop("disconnected")

    async def _work(self) -> None:
        loop, s = asyncio.get_running_loop(), self.session
        try:
            while True:
                items = [await self._audio.get()]
                while not self._audio.empty():
                    items.append(self._audio.get_nowait())
                control = [x for x, _ in items if isinstance(x, str)]
                if "cancel" in control:
                    s.cancelled = True
                    return self._finish()
                chunks = [x for x, _ in items if not isinstance(x, str)]
                y = np.concatenate(chunks) if chunks else np.zeros(0, np.float32)
                self._queued_audio_s = max(self._queued_audio_s - len(y) / s.sr, 0.0)
                self._room.set()
                final = "end" in control
                push = functools.partial(s.push, y, final=final, arrived_at=items[0][1])
                msgs = await loop.run_in_executor(self.server.pool, push)
                if self._out.qsize() > self.cfg.max_pending_frames and self._socket_full():
                    raise ProtocolError("too_slow", f"{self._out.qsize()} frames were not read: the client is "
                                                    "dropped")
                for m in msgs:
                    self._out.put_nowait(m)
                if final:
                    return self._finish()
        except ProtocolError as exc:
            self.stop("error", exc.code, str(exc))
        except Exception as exc:  # a bug or a failure of this session only: the others carry on
            log.exception("session %s failed", self.sid)
            self.stop("error", "internal", f"synthesis failed: {type(exc).__name__}: {exc}"[:300])

    def _socket_full(self) -> bool:
        """The client has not taken what was sent: bytes wait in the transport's buffer because the socket's
        is full.  Frames queued while it has room are the server's lag, not the client's (a loaded event
        loop that has not given the sender its turns yet): they are not held against the client."""
        transport = getattr(self.ws, "transport", None)
        return transport is not None and transport.get_write_buffer_size() > 0

    def _finish(self) -> None:
        self._out.put_nowait(self.session.done())
        self._out.put_nowait(None)

    async def _send(self) -> None:
        """Send the frames in order.  ``send_timeout_s`` is a timer that stops the session, not
        ``asyncio.wait_for``: before Python 3.12 wait_for runs the send as a task of its own, and when
        :meth:`run` cancels this task in the turn that send finishes (every send the socket takes at once),
        wait_for returns the send's result and the cancellation is lost (CPython gh-86296).  This loop then
        went on, sent what was queued and waited on the empty queue for good, so :meth:`run` never got past
        its gather: the client got neither the ``error`` nor the close (a session dropped as ``too_slow``
        hung; one stopped by ``shutdown`` was closed by the library after ``Server.stop``'s timeout, with
        a frame as its last message).  Awaited here, in this task, the send takes the cancellation itself."""
        from websockets.exceptions import ConnectionClosed

        loop = asyncio.get_running_loop()
        try:
            while True:
                m = await self._out.get()
                if m is None:
                    return self.stop("done")
                timer = loop.call_later(self.cfg.send_timeout_s, self._send_timed_out)
                try:
                    await self.ws.send(m)
                finally:
                    timer.cancel()
        except ConnectionClosed:
            self.stop("disconnected")

    def _send_timed_out(self) -> None:
        self.stop("error", "too_slow", f"a frame waited {self.cfg.send_timeout_s:g} s for the client to read it: "
                                       "the client is dropped")

    async def _close(self) -> None:
        """The ``error`` (if any), then the closing handshake, both within ``close_timeout_s``; a client that has
        not taken them by then (its socket full, or no answer to the close) cannot be told: the connection is
        dropped.  A timer, not ``asyncio.wait_for`` (see :meth:`_send`); the abort ends whichever is waiting."""
        reason, code, text = self.end or ("disconnected", None, None)
        if reason == "disconnected":
            return
        timer = asyncio.get_running_loop().call_later(self.cfg.close_timeout_s, self._drop)
        try:
            if code is not None:
                await self.ws.send(message("error", code=code, message=text))
            await self.ws.close(_CLOSE_CODES.get(code, 1008 if code else 1000), (code or "done"))
        except Exception:  # ConnectionClosed after the abort, or the client went
            self._drop()
        finally:
            timer.cancel()

    def _drop(self) -> None:
        transport = getattr(self.ws, "transport", None)
        if transport is not None:
            transport.abort()

    def _log(self) -> None:
        reason, code, _ = self.end or ("disconnected", None, None)
        peer = self.ws.remote_address
        who = f"{peer[0]}:{peer[1]}" if peer else "?"
        what = self.session.summary() if self.session is not None else "no session"
        end = f"error={code}" if code else reason
        log.info("session %s from %s %s %.1fs end=%s", self.sid, who, what, time.perf_counter() - self._t0, end)
