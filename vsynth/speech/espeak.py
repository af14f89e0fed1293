"""eSpeak NG front end: text -> speech audio with timed phoneme events, and those events as phone segments.

eSpeak NG is loaded through the ``espeakng-loader`` wheel, which ships the shared
library and its voice data, so nothing has to be installed system-wide.  The library
keeps global state, so all calls go through one process-wide lock.
"""

from __future__ import annotations

import ctypes
import threading
from dataclasses import dataclass

import numpy as np

from vsynth.errors import VSynthError
from vsynth.io.labels import Segments
from vsynth.phone_maps import espeak_phoneme

__all__ = ["Utterance", "synthesize", "synthesize_fresh", "espeak_segments", "DEFAULT_VOICE"]

DEFAULT_VOICE = "en"  # eSpeak NG's British English (keeps the RP centring diphthongs, e.g. tour /tʊə/)

_AUDIO_OUTPUT_SYNCHRONOUS = 2
_INIT_PHONEME_EVENTS = 0x0001
_INIT_PHONEME_IPA = 0x0002
_POS_CHARACTER = 1
_CHARS_UTF8 = 1
_EVENT_LIST_TERMINATED = 0
_EVENT_PHONEME = 7
_EVENT_WORD = 1
_PARAM = {"rate": 1, "volume": 2, "pitch": 3, "range": 4}


class _Event(ctypes.Structure):
    _fields_ = [
        ("type", ctypes.c_int),
        ("unique_identifier", ctypes.c_uint),
        ("text_position", ctypes.c_int),
        ("length", ctypes.c_int),
        ("audio_position", ctypes.c_int),
        ("sample", ctypes.c_int),
        ("user_data", ctypes.c_void_p),
        ("id", ctypes.c_char * 8),
    ]


_CALLBACK = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(ctypes.c_short), ctypes.c_int, ctypes.POINTER(_Event))


@dataclass(frozen=True)
class Utterance:
    """What eSpeak NG said.

    Attributes
    ----------
    audio : np.ndarray [shape=(n,)], float32 in [-1, 1]
    sr : int
        Sample rate of ``audio`` in Hz.
    onsets : np.ndarray [shape=(p,)], int
        Sample index where each phoneme starts.
    names : tuple of str
        The IPA name eSpeak gave each phoneme (stress marks included, ``""`` for a pause).
    """

    audio: np.ndarray
    sr: int
    onsets: np.ndarray
    names: tuple[str, ...]
    words: tuple[tuple[int, int, int], ...] = ()  # (sample, 1-based text position, length) per word


class _Engine:
    def __init__(self) -> None:
        try:
            import espeakng_loader
        except ImportError as exc:  # pragma: no cover - listed dependency
            raise VSynthError("eSpeak NG is not available: install the 'espeakng-loader' package") from exc
        self.lib = ctypes.CDLL(espeakng_loader.get_library_path())
        self.lib.espeak_Initialize.restype = ctypes.c_int
        self.lib.espeak_Synth.argtypes = [
            ctypes.c_char_p, ctypes.c_size_t, ctypes.c_uint, ctypes.c_int, ctypes.c_uint,
            ctypes.c_uint, ctypes.c_void_p, ctypes.c_void_p,
        ]
        self.lib.espeak_SetVoiceByName.argtypes = [ctypes.c_char_p]
        sr = self.lib.espeak_Initialize(
            _AUDIO_OUTPUT_SYNCHRONOUS, 0, espeakng_loader.get_data_path().encode(),
            _INIT_PHONEME_EVENTS | _INIT_PHONEME_IPA,
        )
        if sr <= 0:
            raise VSynthError(f"eSpeak NG failed to initialise (returned {sr})")
        self.sr = int(sr)
        self._chunks: list[np.ndarray] = []
        self._events: list[tuple[int, str]] = []
        self._words: list[tuple[int, int, int]] = []
        self._cb = _CALLBACK(self._callback)  # keep a reference: ctypes does not
        self.lib.espeak_SetSynthCallback(self._cb)

    def _callback(self, wav, n, events) -> int:
        if n > 0:
            self._chunks.append(np.ctypeslib.as_array(wav, shape=(n,)).copy())
        i = 0
        while events[i].type != _EVENT_LIST_TERMINATED:
            ev = events[i]
            if ev.type == _EVENT_PHONEME:
                name = bytes(ev.id).split(b"\0")[0].decode("utf-8", "replace")
                self._events.append((int(ev.sample), name))
            elif ev.type == _EVENT_WORD:
                self._words.append((int(ev.sample), int(ev.text_position), int(ev.length)))
            i += 1
        return 0

    def say(self, text: str, voice: str, rate: int, pitch: int, pitch_range: int, seed: int = 0) -> Utterance:
        if self.lib.espeak_SetVoiceByName(voice.encode()) != 0:
            raise VSynthError(f"eSpeak NG has no voice named {voice!r}")
        for name, value in (("rate", rate), ("pitch", pitch), ("range", pitch_range), ("volume", 100)):
            self.lib.espeak_SetParameter(_PARAM[name], int(value), 0)
        self._chunks, self._events, self._words = [], [], []
        if hasattr(self.lib, "espeak_ng_SetRandSeed"):  # eSpeak NG's noise sources: make them repeatable
            self.lib.espeak_ng_SetRandSeed(ctypes.c_long(int(seed)))
        data = text.encode("utf-8")
        err = self.lib.espeak_Synth(data, len(data) + 1, 0, _POS_CHARACTER, 0, _CHARS_UTF8, None, None)
        self.lib.espeak_Synchronize()
        if err != 0 or not self._chunks:
            raise VSynthError(f"eSpeak NG could not synthesise {text!r} (error {err})")
        audio = np.concatenate(self._chunks).astype(np.float32) / 32768.0
        onsets = np.array([s for s, _ in self._events], dtype=np.int64)
        names = tuple(n for _, n in self._events)
        return Utterance(audio=audio, sr=self.sr, onsets=np.clip(onsets, 0, len(audio)), names=names,
                         words=tuple(self._words))


_engine: _Engine | None = None
_lock = threading.Lock()


def _get() -> _Engine:
    global _engine
    if _engine is None:
        _engine = _Engine()
    return _engine


def synthesize(text: str, *, voice: str = DEFAULT_VOICE, rate: int = 175, pitch: int = 50,
               pitch_range: int = 50, seed: int = 0) -> Utterance:
    """Speak ``text`` with eSpeak NG.

    Parameters
    ----------
    text : str
    voice : str
        eSpeak NG voice name (``en-gb-x-rp``, ``en``, ``en-us``, ...).
    rate : int
        Speaking rate in words per minute (80-450).
    pitch, pitch_range : int
        Base pitch and pitch range, 0-100.
    seed : int
        Seed of eSpeak NG's internal random noise, so the same call gives the same samples.

    Returns
    -------
    Utterance
    """
    if not 80 <= rate <= 450:
        raise VSynthError(f"rate={rate} words/min is outside the allowed range 80-450")
    with _lock:
        return _get().say(text, voice, rate, pitch, pitch_range, seed)


def synthesize_fresh(requests: list[dict]) -> list[Utterance]:
    """Synthesise several utterances in a fresh process, so the samples do not depend on history.

    eSpeak NG keeps internal state between utterances (e.g. its pitch-flutter phase), so the
    same call gives slightly different samples depending on what was said before in the process.
    Running each batch in a new interpreter (``python -m vsynth.speaker._espeak_worker``, fed
    JSON on stdin, answering with an ``.npz`` on stdout: no pickle) makes every batch reproducible.

    Parameters
    ----------
    requests : list of dict
        Keyword arguments of :func:`synthesize` (``text``, ``voice``, ``rate``, ...).
    """
    import io
    import json
    import subprocess
    import sys

    if not requests:
        return []
    timeout = 60.0 + 2.0 * len(requests)
    try:
        proc = subprocess.run([sys.executable, "-m", "vsynth.speech._espeak_worker"],
                              input=json.dumps(requests).encode(), capture_output=True, check=False, timeout=timeout)
    except subprocess.TimeoutExpired:
        raise VSynthError(f"eSpeak NG did not finish {len(requests)} utterance(s) within {timeout:.0f} s") from None
    if proc.returncode != 0:
        msg = proc.stderr.decode(errors="replace").strip().splitlines()
        raise VSynthError("eSpeak NG failed: " + (msg[-1] if msg else f"exit code {proc.returncode}"))
    z = np.load(io.BytesIO(proc.stdout), allow_pickle=False)
    meta = json.loads(str(z["meta"][()]))
    return [Utterance(audio=z[f"audio{i}"], sr=int(m["sr"]), onsets=z[f"onsets{i}"], names=tuple(m["names"]),
                      words=tuple(tuple(w) for w in m["words"])) for i, m in enumerate(meta)]


_STRESS = {"ˈ": 1, "ˌ": 2}  # eSpeak NG's primary and secondary stress marks


def espeak_segments(onsets: np.ndarray, names, n_samples: int, sr: int, *, min_duration: float = 0.01):
    """Turn eSpeak NG phoneme events into contiguous project-phone segments.

    Events sharing an onset (zero-length phones) split the time to the next distinct onset
    equally; pauses become ``sil``; a phoneme that maps to two project phones is split in half;
    segments shorter than ``min_duration`` are merged into a neighbour.

    Returns
    -------
    segments : Segments
    stress : np.ndarray [shape=(p,)], int
    """
    total = n_samples / sr
    items = []  # (time, label, stress)
    for onset, name in zip(onsets, names):
        st = 0
        base = name
        while base and base[0] in _STRESS:
            st = max(st, _STRESS[base[0]])
            base = base[1:]
        base = base.strip()
        labels = ["sil"] if base in ("", "_", "_:", "||", "|") else espeak_phoneme(base)
        items.append((onset / sr, labels, st))
    # distinct onsets: equal split among events sharing one
    times, labels, stresses = [], [], []
    i = 0
    onset_t = [t for t, _, _ in items]
    while i < len(items):
        j = i
        while j + 1 < len(items) and onset_t[j + 1] <= onset_t[i] + 1e-9:
            j += 1
        t0 = onset_t[i]
        t1 = onset_t[j + 1] if j + 1 < len(items) else total
        group = [(lab, st) for _, labs, st in items[i:j + 1] for lab in labs]
        for k, (lab, st) in enumerate(group):
            times.append(t0 + (t1 - t0) * k / len(group))
            labels.append(lab)
            stresses.append(st)
        i = j + 1
    if not times or times[0] > 1e-9:
        times.insert(0, 0.0)
        labels.insert(0, "sil")
        stresses.insert(0, 0)
    starts = np.array(times, float)
    ends = np.append(starts[1:], total)
    # merge consecutive silences and drop too-short pieces into the previous segment
    out_s, out_e, out_l, out_st = [], [], [], []
    for a, b, lab, st in zip(starts, ends, labels, stresses):
        if b - a <= 0:
            continue
        if out_l and (lab == "sil" and out_l[-1] == "sil"):
            out_e[-1] = b
            continue
        if out_l and b - a < min_duration:
            out_e[-1] = b
            continue
        if out_l and out_e[-1] - out_s[-1] < min_duration:  # previous too short: absorb it
            out_e.pop()
            s0 = out_s.pop()
            out_l.pop()
            out_st.pop()
            a = s0
        out_s.append(a)
        out_e.append(b)
        out_l.append(lab)
        out_st.append(st)
    return (Segments(starts=np.array(out_s), ends=np.array(out_e), labels=tuple(out_l)),
            np.array(out_st, dtype=np.int64))
