"""The ``vsynth serve`` protocol: the JSON messages (:data:`SCHEMA`), the error codes (:data:`ERRORS`) and
the audio and frame encodings.  docs/serve.md prints the schema from here.

A session is one WebSocket connection: the client sends ``open``, then audio as binary messages
(little-endian PCM, mono, ``f32`` or ``s16``, chunks of any size up to ``MAX_CHUNK_S`` seconds), then
``end`` (decide the rest) or ``cancel`` (stop now).  The server answers ``ready``, then one ``frame`` per
rendered output frame (binary for the ``vertices`` output), then ``done``.  Any error is one ``error``
message, after which the server closes the connection.
"""

from __future__ import annotations

import json
import struct

import numpy as np

from vsynth.errors import VSynthError

__all__ = ["ERRORS", "MAX_CHUNK_S", "MAX_MESSAGE_BYTES", "SAMPLE_RATES", "SCHEMA", "ProtocolError",
           "decode_audio", "message", "parse", "validate_server_message", "vertex_frame"]

MAX_CHUNK_S = 2.0
"""Longest audio chunk (s) one binary message may carry."""

SAMPLE_RATES = (8000, 96000)
"""The sample rates a session may open with (Hz, inclusive)."""

MAX_MESSAGE_BYTES = 4 * 1024 * 1024
"""Largest WebSocket message the server reads; a larger one closes the connection (code 1009)."""

FORMATS = {"f32": ("<f4", 4), "s16": ("<i2", 2)}

ERRORS = {
    "bad_json": "a text message is not JSON",
    "bad_message": "a message does not follow the schema",
    "not_open": "audio, end or cancel before open",
    "already_open": "a second open on the same connection",
    "unknown_model": "no model of that name is served",
    "bad_sample_rate": f"the sample rate is outside {SAMPLE_RATES[0]}-{SAMPLE_RATES[1]} Hz",
    "bad_transcript": "the transcript cannot be turned into phones",
    "bad_audio": "an audio message is not whole samples, or holds NaN or infinite values",
    "chunk_too_large": f"an audio message holds more than {MAX_CHUNK_S:g} s",
    "too_slow": "the client did not read its frames: its buffer is full",
    "session_too_long": "the session's audio reached the server's limit",
    "busy": "the server holds as many sessions as it may",
    "shutdown": "the server is shutting down",
    "internal": "the server failed (the message says how); other sessions are not affected",
}
"""Every ``error`` code and what it means."""

_OPEN = {
    "type": "object",
    "additionalProperties": False,
    "required": ["type", "model", "sample_rate"],
    "properties": {
        "type": {"const": "open"},
        "model": {"type": "string", "minLength": 1, "maxLength": 200,
                  "description": "a name from GET /models"},
        "sample_rate": {"type": "integer", "description": "Hz, of the audio to come"},
        "format": {"enum": list(FORMATS), "default": "f32",
                   "description": "little-endian PCM: 32-bit float in [-1, 1] or 16-bit integer"},
        "output": {"type": "string", "default": "lip_opening", "description": "a name from GET /outputs"},
        "transcript": {"type": "string", "minLength": 1, "maxLength": 2000,
                       "description": "what will be said; without it phones are recognised from the audio"},
        "lag_frames": {"type": "integer", "minimum": 0, "maximum": 12, "default": 2,
                       "description": "frames the Viterbi decision waits"},
        "realtime": {"type": "boolean", "default": True,
                     "description": "audio comes at the speed it is spoken: shed work to keep the latency "
                                    "bounded (false: a file sent as fast as it goes; every frame at full quality)"},
    },
}

SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "$id": "https://vsynth.invalid/serve/1",
    "title": "vsynth serve messages (protocol 1)",
    "oneOf": [{"$ref": "#/$defs/client"}, {"$ref": "#/$defs/server"}],
    "$defs": {
        "client": {"oneOf": [
            {"$ref": "#/$defs/open"},
            {"type": "object", "additionalProperties": False, "required": ["type"],
             "properties": {"type": {"enum": ["end", "cancel"]}}},
        ]},
        "open": _OPEN,
        "server": {"oneOf": [
            {"type": "object", "required": ["type", "session", "model", "output", "fps", "sample_rate"],
             "properties": {"type": {"const": "ready"}, "session": {"type": "string"},
                            "model": {"type": "string"}, "output": {"type": "string"},
                            "fps": {"type": "number"}, "sample_rate": {"type": "integer"},
                            "phones": {"enum": ["transcript", "recognised"]},
                            "algorithmic_latency_ms": {"type": "number"},
                            "n_vertices": {"type": "integer"}}},
            {"type": "object", "required": ["type", "index", "time_s", "shed"],
             "properties": {"type": {"const": "frame"}, "index": {"type": "integer", "minimum": 0},
                            "time_s": {"type": "number", "description": "the frame's centre in the audio"},
                            "phone": {"type": "string"},
                            "shed": {"type": "integer", "minimum": 0, "maximum": 3,
                                     "description": "the shed level it was decided at (0: full work)"}},
             "description": "plus the output's own fields"},
            {"type": "object", "required": ["type", "frames", "audio_s", "shed", "cancelled"],
             "properties": {"type": {"const": "done"}, "frames": {"type": "integer"},
                            "frames_sent": {"type": "integer"}, "audio_s": {"type": "number"},
                            "shed": {"type": "object", "additionalProperties": {"type": "integer"}},
                            "cancelled": {"type": "boolean"}}},
            {"type": "object", "required": ["type", "code", "message"],
             "properties": {"type": {"const": "error"}, "code": {"enum": list(ERRORS)},
                            "message": {"type": "string"}}},
        ]},
    },
}
"""The JSON schema of every text message, both ways (draft 2020-12)."""


class ProtocolError(VSynthError):
    """A client's mistake: ``code`` (a key of :data:`ERRORS`) and what was wrong."""

    def __init__(self, code: str, message: str):
        assert code in ERRORS, code
        self.code = code
        super().__init__(message)


def _validator(part: str):
    """A validator of ``$defs/part`` of :data:`SCHEMA` (made once)."""
    import jsonschema

    cache = _validator.__dict__.setdefault("cache", {})
    if part not in cache:
        cache[part] = jsonschema.Draft202012Validator({"$defs": SCHEMA["$defs"], "$ref": f"#/$defs/{part}"})
    return cache[part]


def validate_server_message(msg: dict) -> None:
    """Check a server message against :data:`SCHEMA` (tests and clients; raises ``jsonschema.ValidationError``)."""
    _validator("server").validate(msg)


def parse(text: str | bytes) -> dict:
    """A client's text message as a dict, checked against :data:`SCHEMA` (defaults filled in)."""
    try:
        msg = json.loads(text)
    except (ValueError, RecursionError):
        raise ProtocolError("bad_json", "the message is not JSON") from None
    if not isinstance(msg, dict) or msg.get("type") not in ("open", "end", "cancel"):
        kind = msg.get("type") if isinstance(msg, dict) else None
        raise ProtocolError("bad_message", f"unknown message type {str(kind)[:40]!r}: expected open, end or cancel")
    part = "open" if msg["type"] == "open" else "client"
    errors = sorted(_validator(part).iter_errors(msg), key=lambda e: list(e.path))
    if errors:
        e = errors[0]
        where = ".".join(str(p) for p in e.path) or "message"
        raise ProtocolError("bad_message", f"{msg['type']}: {where}: {e.message[:200]}")
    if msg["type"] == "open":
        for key, spec in _OPEN["properties"].items():
            if "default" in spec:
                msg.setdefault(key, spec["default"])
        lo, hi = SAMPLE_RATES
        if not lo <= msg["sample_rate"] <= hi:
            raise ProtocolError("bad_sample_rate", f"sample_rate={msg['sample_rate']} is outside the allowed range "
                                                   f"{lo}-{hi} Hz")
    return msg


def decode_audio(data: bytes, *, fmt: str, sr: int) -> np.ndarray:
    """A binary audio message as float32 samples [shape=(n,)], checked."""
    dtype, width = FORMATS[fmt]
    if len(data) % width:
        raise ProtocolError("bad_audio", f"an audio message of {len(data)} bytes is not whole {fmt} samples")
    n = len(data) // width
    if n > MAX_CHUNK_S * sr:
        raise ProtocolError("chunk_too_large", f"an audio message of {n} samples is more than {MAX_CHUNK_S:g} s at "
                                               f"{sr} Hz")
    y = np.frombuffer(data, dtype=dtype)
    if fmt == "s16":
        return y.astype(np.float32) / 32768.0
    if not np.isfinite(y).all():
        raise ProtocolError("bad_audio", "the audio holds NaN or infinite samples")
    return np.clip(y, -1.0, 1.0).astype(np.float32)


def message(kind: str, **fields) -> str:
    """A server message as JSON text."""
    return json.dumps({"type": kind, **fields}, separators=(",", ":"), allow_nan=False)


_VERTEX_HEADER = struct.Struct("<If")


def vertex_frame(index: int, time_s: float, vertices: np.ndarray) -> bytes:
    """The ``vertices`` output's binary frame: uint32 index, float32 time (s), then V x 3 float32, all
    little-endian."""
    return _VERTEX_HEADER.pack(int(index), float(time_s)) + np.ascontiguousarray(vertices, "<f4").tobytes()
