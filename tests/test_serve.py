"""``vsynth serve`` with real WebSocket clients on loopback (the ``websockets`` library, as a client would).

Every wait is bounded (``asyncio.wait_for``) and every loop counts; no timing is asserted.
"""

from __future__ import annotations

import asyncio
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
    lines = [r.getMessage() for r in caplog.records if r.getMessage().startswith("session ")]
    assert any("output=vertices" in line and "end=error=too_slow" in line for line in lines), lines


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
