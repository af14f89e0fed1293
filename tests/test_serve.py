"""``vsynth serve`` with real WebSocket clients on loopback (the ``websockets`` library, as a client would).

Every wait is bounded (``asyncio.wait_for``) and every loop counts; no timing is asserted.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import json
import logging
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request

import numpy as np
import pytest

websockets = pytest.importorskip("websockets")

from vsynth.serve import OUTPUTS, SCHEMA, ServeConfig, Server  # noqa: E402
from vsynth.serve.protocol import validate_server_message  # noqa: E402

WAIT_S = 120.0  # the longest any single wait may take (a loaded 2-core machine)


class Running:
    """A :class:`Server` on its own event loop in a thread, on a free loopback port."""

    def __init__(self, models, **cfg):
        self.loop = asyncio.new_event_loop()
        self.server = Server(models, ServeConfig(port=0, **cfg))
        self.thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self.thread.start()
        self.port = self.call(self.server.start())
        self.url = f"ws://127.0.0.1:{self.port}/ws"

    def call(self, coro):
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(WAIT_S)

    def n_connections(self) -> int:
        return self.call(_count(self.server))

    def close(self):
        self.call(self.server.stop())
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(10)


async def _count(server):
    return len(server.connections)


@pytest.fixture
def serve(small_model):
    made = []

    def make(**cfg):
        made.append(Running({"small": small_model}, **cfg))
        return made[-1]

    yield make
    for r in made:
        r.close()


def _open(sr, **kw):
    return json.dumps({"type": "open", "model": "small", "sample_rate": int(sr), **kw})


async def _session(url, y, sr, *, chunk_s=0.02, pace=False, close_after_s=None, **open_kw):
    """Stream ``y``; returns (ready, frames, done or error, close code).  ``pace``: at the speed spoken."""
    async with websockets.connect(url, max_size=2 ** 24, compression=None, open_timeout=WAIT_S) as ws:
        await ws.send(_open(sr, **open_kw))
        ready = json.loads(await asyncio.wait_for(ws.recv(), WAIT_S))
        if ready["type"] == "error":
            await asyncio.wait_for(ws.wait_closed(), WAIT_S)
            return ready, [], ready, ws.close_code
        step = max(int(chunk_s * sr), 1)
        loop = asyncio.get_running_loop()
        t0 = loop.time()

        async def send():
            for i in range(0, len(y), step):
                if pace:
                    await asyncio.sleep(max(t0 + (i + step) / sr - loop.time(), 0.0))
                await ws.send(np.asarray(y[i:i + step], "<f4").tobytes())
                if close_after_s is not None and (i + step) / sr >= close_after_s:
                    ws.transport.abort()  # the client vanishes mid-stream
                    return
            await ws.send(json.dumps({"type": "end"}))

        sender = asyncio.create_task(send())
        frames, last = [], None
        for _ in range(100_000):
            try:
                raw = await asyncio.wait_for(ws.recv(), WAIT_S)
            except websockets.ConnectionClosed:
                break
            msg = raw if isinstance(raw, bytes) else json.loads(raw)
            if isinstance(msg, bytes) or msg["type"] == "frame":
                frames.append(msg)
            else:
                last = msg
        await asyncio.gather(sender, return_exceptions=True)
        return ready, frames, last, ws.close_code


def _lip_opening(model, positions):
    from vsynth.serve.outputs import lip_landmarks_of

    up, lo = lip_landmarks_of(model)
    V = model.meshes(positions)
    return V[:, up, 1] - V[:, lo, 1]


def test_a_session_streams_every_frame_with_its_phone_and_lip_opening(serve, small_model, small_corpus):
    from vsynth.live import LiveSynthesiser

    srv = serve()
    y, sr = small_corpus.audio(3)
    text = small_corpus.sentences[3].text
    ready, frames, done, code = asyncio.run(_session(srv.url, y, sr, transcript=text, realtime=False))
    for m in (ready, done, *frames[:5]):
        validate_server_message(m)  # the documented schema
    assert ready["type"] == "ready" and ready["phones"] == "transcript" and ready["fps"] == small_model.fps
    assert done["type"] == "done" and not done["cancelled"] and code == 1000
    n = int(round(len(y) / sr * small_model.fps))
    assert [f["index"] for f in frames] == list(range(n)) and done["frames"] == n == done["frames_sent"]
    assert all(f["shed"] == 0 for f in frames)  # not realtime: every frame at full quality
    # what the live synthesiser gives for the same audio, on every frame: the server batches the chunks that
    # arrived while it was busy, and without shedding the synthesiser takes each frame's phones (the transcript's
    # best partial path) as the audio reached that frame, whatever the batching
    ref = LiveSynthesiser(small_model, sr=sr, transcript=text)
    step = int(0.02 * sr)
    for i in range(0, len(y), step):
        ref.push(y[i:i + step], final=i + step >= len(y))
    want = _lip_opening(small_model, ref.positions)
    got = np.array([f["lip_opening_mm"] for f in frames])
    assert np.abs(got - want).max() < 0.01 and got.max() - got.min() > 3.0  # mm (sent to 3 decimals): the lips move
    assert {f["phone"] for f in frames} - {"sil"}  # the transcript's phones


def test_concurrent_sessions_each_get_their_own_stream_and_vertices_are_binary(serve, small_model, small_corpus):
    srv = serve()
    clips = [small_corpus.audio(i) for i in (1, 2, 4)]
    # transcripts, not recognition: recognition runs on its own thread, so its phones (and the lips) depend
    # on timing, and sessions 0 and 3 (the same audio) are compared below
    texts = [small_corpus.sentences[i].text for i in (1, 2, 4)]

    async def main():
        return await asyncio.gather(*[_session(srv.url, y[: int(1.5 * sr)], sr, realtime=False, transcript=text)
                                      for (y, sr), text in zip(clips, texts)],
                                    _session(srv.url, clips[0][0][: int(1.5 * clips[0][1])], clips[0][1],
                                             realtime=False, output="vertices", format="f32", transcript=texts[0]))

    results = asyncio.run(main())
    n = int(round(1.5 * small_model.fps))
    openings = []
    for _, frames, done, code in results[:3]:
        assert done["type"] == "done" and code == 1000 and len(frames) == n
        openings.append(np.array([f["lip_opening_mm"] for f in frames]))
    assert np.abs(openings[0] - openings[1]).mean() > 0.1  # different sentences, different lips
    ready, frames, done, code = results[3]
    assert ready["n_vertices"] == small_model.pca.mean_.size // 3 and len(frames) == n and done["type"] == "done"
    idx, t = np.frombuffer(frames[7][:4], "<u4")[0], np.frombuffer(frames[7][4:8], "<f4")[0]
    V = np.frombuffer(frames[7][8:], "<f4").reshape(-1, 3)
    assert idx == 7 and abs(t - 7.5 / small_model.fps) < 1e-4 and V.shape == (ready["n_vertices"], 3)
    # the binary frame's mid lips are the JSON session's lip opening for the same audio
    from vsynth.serve.outputs import lip_landmarks_of

    up, lo = lip_landmarks_of(small_model)
    assert abs((V[up, 1] - V[lo, 1]) - openings[0][7]) < 1e-2


def test_the_lip_opening_output_is_the_mid_lip_gap_of_the_mesh(small_model, small_corpus):
    from vsynth.live import LiveSynthesiser, PhoneStream
    from vsynth.serve.outputs import lip_landmarks_of

    y, sr = small_corpus.audio(6)
    frames = LiveSynthesiser(small_model, sr=sr, phones=PhoneStream(small_corpus.segments[6])).push(y, final=True)
    encode = OUTPUTS["lip_opening"].make(small_model)
    up, lo = lip_landmarks_of(small_model)
    got = np.array([encode(f)["lip_opening_mm"] for f in frames])
    want = np.array([f.vertices[up, 1] - f.vertices[lo, 1] for f in frames])
    np.testing.assert_allclose(got, want, atol=2e-3)
    assert got.min() < 1.0 < 5.0 < got.max()  # closes and opens (mm)


def test_the_arkit_output_streams_weights_that_pose_the_rig_to_the_mouth(serve, small_model, small_corpus):
    """output "arkit": every frame carries the rig's 28 lower-face weights in [0, 1]; posing the rig with them
    opens and closes its lips as the lip_opening session for the same audio says (mm)."""
    from vsynth.animation.arkit import rig_for_mesh
    from vsynth.serve.outputs import lip_landmarks_of

    srv = serve()
    y, sr = small_corpus.audio(6)
    y = y[: int(2.0 * sr)]
    text = small_corpus.sentences[6].text

    async def main():
        return await asyncio.gather(_session(srv.url, y, sr, realtime=False, transcript=text, output="arkit"),
                                    _session(srv.url, y, sr, realtime=False, transcript=text))

    (ready, frames, done, code), (_, lip_frames, _, _) = asyncio.run(main())
    for m in (ready, done, frames[0]):
        validate_server_message(m)
    assert ready["output"] == "arkit" and done["type"] == "done" and code == 1000
    assert len(frames) == len(lip_frames) == int(round(2.0 * small_model.fps))
    rig, _ = rig_for_mesh(small_model.pca.mean_.size // 3)
    assert all(list(f["arkit"]) == list(rig.names) for f in frames)
    W = np.array([[f["arkit"][n] for n in rig.names] for f in frames])
    assert W.min() >= 0.0 and W.max() <= 1.0 and np.ptp(W[:, rig.names.index("jawOpen")]) > 0.05
    posed = rig.pose(W)
    up, lo = lip_landmarks_of(small_model)
    opening = posed[:, up, 1] - posed[:, lo, 1]
    want = np.array([f["lip_opening_mm"] for f in lip_frames])
    assert want.max() - want.min() > 3.0
    assert np.abs(opening - want).mean() < 1.0 and np.corrcoef(opening, want)[0, 1] > 0.9


BAD = [
    ("text", "{not json", "bad_json"),
    ("text", json.dumps({"type": "hello"}), "bad_message"),
    ("text", json.dumps([1, 2]), "bad_message"),
    ("text", json.dumps({"type": "open", "model": "small"}), "bad_message"),  # no sample rate
    ("text", _open(16000, volume=11), "bad_message"),  # an unknown field
    ("text", _open(16000, output="emotions"), "bad_message"),
    ("text", json.dumps({"type": "open", "model": "nope", "sample_rate": 16000}), "unknown_model"),
    ("text", _open(1000), "bad_sample_rate"),
    ("text", _open(10 ** 12), "bad_sample_rate"),
    ("text", _open(16000, transcript=" ... "), "bad_transcript"),
    ("text", json.dumps({"type": "end"}), "not_open"),
    ("bytes", np.zeros(100, "<f4").tobytes(), "not_open"),
    ("audio", np.full(160, np.nan, "<f4").tobytes(), "bad_audio"),
    ("audio", b"\x00" * 7, "bad_audio"),
    ("audio", np.zeros(16000 * 3, "<f4").tobytes(), "chunk_too_large"),
    ("audio", _open(16000), "already_open"),
]


def test_malformed_input_is_an_error_on_that_session_and_the_server_carries_on(serve, small_corpus, caplog):
    srv = serve()
    caplog.set_level(logging.INFO, logger="vsynth.serve")

    async def one(kind, payload):
        async with websockets.connect(srv.url, compression=None, open_timeout=WAIT_S) as ws:
            if kind == "audio":  # inside an open session
                await ws.send(_open(16000))
                assert json.loads(await asyncio.wait_for(ws.recv(), WAIT_S))["type"] == "ready"
            await ws.send(payload)
            msg = json.loads(await asyncio.wait_for(ws.recv(), WAIT_S))
            await asyncio.wait_for(ws.wait_closed(), WAIT_S)
            return msg, ws.close_code

    async def main():
        return await asyncio.gather(*[one(k, p) for k, p, _ in BAD])

    for (msg, code), (_, _, want) in zip(asyncio.run(main()), BAD):
        validate_server_message(msg)
        assert (msg["type"], msg["code"], code) == ("error", want, 1008), (want, msg)
        assert len(msg["message"]) < 400
    y, sr = small_corpus.audio(0)
    _, frames, done, code = asyncio.run(_session(srv.url, y[:sr], sr, realtime=False))
    assert done["type"] == "done" and len(frames) > 0 and code == 1000  # still serving
    def lines():
        return [r.getMessage() for r in caplog.records if r.getMessage().startswith("session ")]

    for _ in range(int(WAIT_S / 0.05)):  # the server logs a session after its socket closed: wait (bounded)
        if len(lines()) > len(BAD):
            break
        time.sleep(0.05)
    lines = lines()
    assert len(lines) == len(BAD) + 1  # one line per session
    assert sum("end=error=" in line for line in lines) == len(BAD)


def test_a_slow_reader_is_dropped_and_the_other_sessions_carry_on(serve, small_corpus, caplog):
    srv = serve(max_pending_frames=20, max_pending_audio_s=1.0, send_timeout_s=3.0)
    caplog.set_level(logging.INFO, logger="vsynth.serve")
    y, sr = small_corpus.audio(5)

    async def never_reads():
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        sock.connect(("127.0.0.1", srv.port))
        ws = await websockets.connect(srv.url, sock=sock, max_queue=1, compression=None, max_size=2 ** 24,
                                      open_timeout=WAIT_S)
        await ws.send(_open(sr, output="vertices", realtime=False))
        step = int(0.1 * sr)
        for k in range(int(WAIT_S / 0.02)):  # until the server drops this client
            i = k * step % (len(y) - step)
            try:
                await ws.send(np.asarray(y[i:i + step], "<f4").tobytes())
            except websockets.ConnectionClosed:
                return True
            await asyncio.sleep(0.02)
        ws.transport.abort()
        return False

    async def main():
        slow = asyncio.create_task(never_reads())
        good = await _session(srv.url, y, sr, realtime=False)
        return good, await asyncio.wait_for(slow, WAIT_S)

    (ready, frames, done, code), dropped = asyncio.run(main())
    assert dropped
    assert done["type"] == "done" and len(frames) == done["frames"] > 0 and code == 1000

    def dropped_line():
        lines = [r.getMessage() for r in caplog.records if r.getMessage().startswith("session ")]
        return any("output=vertices" in line and "end=error=too_slow" in line for line in lines), lines

    for _ in range(int(WAIT_S / 0.05)):  # the server logs a session after its socket closed: wait (bounded)
        if dropped_line()[0]:
            break
        time.sleep(0.05)
    assert dropped_line()[0], dropped_line()[1]


class _FakeTransport:
    """What :class:`_FakeSocket` says about its socket: ``buffered`` bytes the client has not taken."""

    def __init__(self, sock):
        self.sock, self.buffered = sock, 0

    def get_write_buffer_size(self) -> int:
        return self.buffered

    def abort(self):
        self.sock.gone()


class _FakeSocket:
    """The server's side of one WebSocket, without a network, for one ``_Connection``.

    The client sends ``inbox`` (then nothing).  ``send`` takes each message after ``turns`` turns of the
    event loop (a busy loop: the socket takes it, but the server gets round to it late); with ``full`` it
    takes none and says the socket's buffer is full (a client that does not read), until aborted."""

    remote_address = ("127.0.0.1", 1)

    def __init__(self, inbox=(), *, turns=0, full=False):
        self.turns, self.full = turns, full
        self.sent, self.closed, self.aborted = [], None, False
        self.transport = _FakeTransport(self)
        self.transport.buffered = 1 << 20 if full else 0
        self._inbox: asyncio.Queue = asyncio.Queue()
        for m in inbox:
            self._inbox.put_nowait(m)
        self._gone = asyncio.get_running_loop().create_future()

    def gone(self):
        self.aborted = True
        if not self._gone.done():
            self._gone.set_result(None)

    def _check(self):
        if self._gone.done():
            raise websockets.ConnectionClosed(None, None)

    async def send(self, m):
        self._check()
        for _ in range(self.turns):
            await asyncio.sleep(0)
        if self.full:
            await self._gone
        self._check()
        self.sent.append(m)

    async def close(self, code, reason):
        self._check()
        self.closed = (code, reason)

    def __aiter__(self):
        return self

    async def __anext__(self):
        get = asyncio.ensure_future(self._inbox.get())
        try:
            await asyncio.wait([get, self._gone], return_when=asyncio.FIRST_COMPLETED)
        finally:
            if not get.done():
                get.cancel()
        if get.cancelled():
            raise websockets.ConnectionClosed(None, None)
        return get.result()


class _Inline(concurrent.futures.Executor):
    """The server's synthesis pool, on the event loop's thread: a push is done the turn after it is asked for."""

    def submit(self, fn, *args, **kwargs):
        f: concurrent.futures.Future = concurrent.futures.Future()
        f.set_result(fn(*args, **kwargs))
        return f


class _StubSession:
    """A session whose every push decides ``per_push`` frames at once."""

    fmt, sr, audio_s, cancelled = "f32", 16000, 0.0, False

    def __init__(self, per_push=0):
        self.per_push, self.n = per_push, 0

    def push(self, y, *, final, arrived_at):
        frames = [json.dumps({"type": "frame", "index": self.n + i}) for i in range(self.per_push)]
        self.n += self.per_push
        return frames

    def done(self):
        return json.dumps({"type": "done", "frames": self.n})

    def close(self):
        pass

    def summary(self):
        return "stub"


def _connection(ws, session, **cfg):
    """A ``_Connection`` on ``ws`` whose ``open`` made ``session``, on a server with ``ServeConfig(**cfg)``."""
    from types import SimpleNamespace

    from vsynth.serve.server import _Connection

    server = SimpleNamespace(config=ServeConfig(**cfg), pool=_Inline(), models={}, connections=set(),
                             sessions_started=0)
    conn = _Connection(server, ws, "s1")

    async def opened():
        conn.session = session
        return True

    conn._open = opened
    return conn


async def _turns_until(done, n=5000) -> bool:
    """Let the event loop turn until ``done()`` (at most ``n`` turns: a count, not a clock)."""
    for _ in range(n):
        if done():
            return True
        await asyncio.sleep(0)
    return done()


@pytest.mark.parametrize("turns", [0, 1])
def test_a_session_stopped_while_frames_go_out_ends_with_its_error_last(turns):
    """``shutdown`` (or any stop) while the sender is sending, at every turn of the first frames: the session
    ends, its last message is the ``error``, nothing follows it, and the frames before it are in order.  The
    sender once lost the cancellation in asyncio.wait_for (Python < 3.12) and waited for more frames for good:
    no error, no close (CI: a frame was the last message after SIGTERM)."""
    async def one(k):
        frames = [json.dumps({"type": "frame", "index": i}) for i in range(30)]
        ws = _FakeSocket(turns=turns)
        conn = _connection(ws, _StubSession())
        for f in frames:
            conn._out.put_nowait(f)
        run = asyncio.ensure_future(conn.run())
        for _ in range(k):
            await asyncio.sleep(0)
        conn.stop("shutdown", "shutdown", "the server is shutting down")
        ended = await _turns_until(run.done)
        run.cancel()
        return ended, ws

    async def main():
        return [await one(k) for k in range(3 * turns + 6)]

    for k, (ended, ws) in enumerate(asyncio.run(main())):
        assert ended, k
        *sent, last = ws.sent
        assert json.loads(last) == {"type": "error", "code": "shutdown", "message": "the server is shutting down"}, k
        assert sent == [json.dumps({"type": "frame", "index": i}) for i in range(len(sent))], k
        assert ws.closed == (1001, "shutdown") and not ws.aborted, k


def _stream(*, turns=0, full=False, **cfg):
    """A connection whose client sends ten audio chunks and ``end`` (a :class:`_FakeSocket` with ``turns`` and
    ``full``; pushes of 60 frames): returns how it ended and the socket."""
    async def main():
        inbox = [*(np.zeros(1600, "<f4").tobytes() for _ in range(10)), json.dumps({"type": "end"})]
        ws = _FakeSocket(inbox, turns=turns, full=full)
        conn = _connection(ws, _StubSession(60), **cfg)
        await asyncio.wait_for(conn.run(), WAIT_S)
        return conn.end, ws

    return asyncio.run(main())


def test_frames_a_busy_server_has_not_sent_yet_do_not_make_its_client_too_slow():
    """Pushes decide 60 frames at once and the sender takes three loop turns a frame (a loaded event loop), so
    frames of the last push still wait when the next one is done; the socket takes every frame, so the client
    is not to blame: no ``too_slow``, every frame then ``done``.  (It was dropped with 20 allowed, most likely
    how CI stopped the slow-reader test's good session.)"""
    end, ws = _stream(turns=3, max_pending_frames=20)
    assert end == ("done", None, None)
    frames = [json.loads(m) for m in ws.sent]
    assert frames[-1]["type"] == "done" and [f["index"] for f in frames[:-1]] == list(range(frames[-1]["frames"]))
    assert frames[-1]["frames"] > 20 and ws.closed == (1000, "done")


def test_frames_piling_up_behind_a_full_socket_make_its_client_too_slow():
    (reason, code, text), ws = _stream(full=True, max_pending_frames=20, send_timeout_s=WAIT_S, close_timeout_s=0.05)
    assert (reason, code) == ("error", "too_slow") and "frames were not read" in text
    assert ws.sent == [] and ws.aborted  # it could not be told: dropped


def test_a_client_that_disconnects_mid_stream_frees_its_session(serve, small_corpus, caplog):
    srv = serve()
    caplog.set_level(logging.INFO, logger="vsynth.serve")
    y, sr = small_corpus.audio(2)
    asyncio.run(_session(srv.url, y, sr, close_after_s=0.8, realtime=False))
    for _ in range(int(WAIT_S * 10)):
        if srv.n_connections() == 0:
            break
        threading.Event().wait(0.1)
    assert srv.n_connections() == 0
    lines = [r.getMessage() for r in caplog.records if r.getMessage().startswith("session ")]
    assert len(lines) == 1 and "end=disconnected" in lines[0]
    _, frames, done, _ = asyncio.run(_session(srv.url, y[:sr], sr, realtime=False))
    assert done["type"] == "done" and frames


def test_one_session_too_many_is_told_the_server_is_busy(serve, small_corpus):
    srv = serve(max_sessions=1)
    y, sr = small_corpus.audio(1)

    async def main():
        async with websockets.connect(srv.url, compression=None, open_timeout=WAIT_S) as first:
            await first.send(_open(sr, realtime=False))
            assert json.loads(await asyncio.wait_for(first.recv(), WAIT_S))["type"] == "ready"
            second = await _session(srv.url, y, sr)
            await first.send(np.asarray(y[:sr], "<f4").tobytes())
            await first.send(json.dumps({"type": "end"}))
            last = None
            for _ in range(10_000):
                try:
                    last = json.loads(await asyncio.wait_for(first.recv(), WAIT_S))
                except websockets.ConnectionClosed:
                    break
            return last, second

    last, (ready, _, _, code) = asyncio.run(main())
    assert last["type"] == "done"  # the first session was not disturbed
    assert ready["code"] == "busy" and code == 1013


def _get(url, headers=None):
    req = urllib.request.Request(url, headers=headers or {})
    try:
        with urllib.request.urlopen(req, timeout=WAIT_S) as r:
            return r.status, r.headers.get("Content-Type"), r.read()
    except urllib.error.HTTPError as e:
        return e.code, e.headers.get("Content-Type"), e.read()


def test_the_page_schema_and_lists_are_served_and_a_token_is_required_when_set(serve, small_corpus):
    srv = serve(token="s3cret")
    base = f"http://127.0.0.1:{srv.port}"
    assert _get(base + "/")[0] == 401
    status, ctype, body = _get(base + "/?token=s3cret")
    assert status == 200 and ctype.startswith("text/html") and b"<canvas" in body
    status, _, body = _get(base + "/schema.json", {"Authorization": "Bearer s3cret"})
    assert status == 200 and json.loads(body) == json.loads(json.dumps(SCHEMA))
    outputs = json.loads(_get(base + "/outputs?token=s3cret")[2])
    assert [o["name"] for o in outputs] == list(OUTPUTS)
    assert json.loads(_get(base + "/models?token=s3cret")[2])[0]["name"] == "small"
    assert _get(base + "/nothing?token=s3cret")[0] == 404
    # a page of another site may not open a session in the user's browser
    assert _get(base + "/models?token=s3cret", {"Origin": "http://evil.example"})[0] == 403

    async def ws_status(url):
        try:
            async with websockets.connect(url):
                return 101
        except websockets.InvalidStatus as exc:
            return exc.response.status_code

    assert asyncio.run(ws_status(srv.url)) == 401
    y, sr = small_corpus.audio(0)
    _, frames, done, _ = asyncio.run(_session(srv.url + "?token=s3cret", y[: sr // 2], sr, realtime=False))
    assert done["type"] == "done" and frames


def test_vsynth_serve_closes_open_sessions_on_sigterm_and_exits_0(small_model_path, small_corpus):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "vsynth.cli", "serve", str(small_model_path), "--port", "0"],
                            stderr=subprocess.PIPE, text=True, env=env)
    try:
        line = ""
        for _ in range(50):  # the first lines: the listening address
            line = proc.stderr.readline()
            if "listening on" in line or not line:
                break
        assert "listening on http://127.0.0.1:" in line, line
        port = int(line.split("127.0.0.1:")[1].split("/")[0])
        url = f"ws://127.0.0.1:{port}/ws"
        y, sr = small_corpus.audio(4)
        name = small_model_path.stem

        async def main():
            async def opened():
                ws = await websockets.connect(url, compression=None, open_timeout=WAIT_S)
                await ws.send(json.dumps({"type": "open", "model": name, "sample_rate": sr, "transcript": "hello"}))
                assert json.loads(await asyncio.wait_for(ws.recv(), WAIT_S))["type"] == "ready"
                await ws.send(np.asarray(y[: sr // 2], "<f4").tobytes())
                return ws

            socks = await asyncio.gather(opened(), opened())
            proc.send_signal(signal.SIGTERM)
            out = []
            for ws in socks:
                last = None
                for _ in range(10_000):
                    try:
                        last = json.loads(await asyncio.wait_for(ws.recv(), WAIT_S))
                    except websockets.ConnectionClosed:
                        break
                out.append((last, ws.close_code))
            return out

        for last, code in asyncio.run(main()):
            assert last["type"] == "error" and last["code"] == "shutdown" and code == 1001
        assert proc.wait(WAIT_S) == 0
        rest = proc.stderr.read()
        assert rest.count("end=error=shutdown") == 2 and "stopped (2 sessions closed" in rest
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)


def test_serving_off_loopback_needs_a_token(small_model_path, capsys, monkeypatch):
    from vsynth.cli import main

    monkeypatch.delenv("VSYNTH_SERVE_TOKEN", raising=False)
    assert main(["serve", str(small_model_path), "--host", "0.0.0.0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "access token" in err[0] and err[0].startswith("vsynth: error: --host 0.0.0.0")


def test_docs_serve_md_prints_the_schema_and_every_code_kind_and_step():
    from pathlib import Path

    from vsynth.live.shed import SHED_STEPS
    from vsynth.serve import ERRORS

    doc = (Path(__file__).resolve().parents[1] / "docs" / "serve.md").read_text()
    block = doc.split("```json\n", 1)[1].split("\n```", 1)[0]
    assert json.loads(block) == json.loads(json.dumps(SCHEMA))
    for name in [*ERRORS, *OUTPUTS, *(s.name for s in SHED_STEPS)]:
        assert f"| `{name}` |" in doc, name
