"""The virtual speaker's voices: the mix, one voice drawn per sentence, and flite's side of speaking.

A voice is ``engine:name``: ``espeak:en`` (eSpeak NG; any of its voices, e.g. ``espeak:en-us``),
``flite:slt`` / ``flite:rms`` / ``flite:awb`` / ``flite:kal16`` (flite, see :mod:`vsynth.speech.flite`)
or ``festival:kal`` / ``festival:ked`` (Festival's diphone voices, :mod:`vsynth.speech.festival`).
Each sentence gets one voice from the mix, drawn with the sentence's own generator, and its rate and
pitch are drawn too.
"""

from __future__ import annotations

import numpy as np

from vsynth.cluster import subprocess_slots
from vsynth.errors import ParameterError
from vsynth.io.audio import resample
from vsynth.speech import espeak, festival, flite
from vsynth.speech.espeak import espeak_segments

__all__ = ["DEFAULT_VOICES", "UNSEEN_VOICE", "CORPUS_SR", "parse_voices", "draw_voice", "say_flite",
           "say_festival", "ENGINES",
           "HELD_OUT_VOICES", "speak_audio", "FLITE_AT_ONCE"]

DEFAULT_VOICES = ("espeak:en", "flite:slt", "flite:rms")
"""The default mix: each training sentence is spoken by one of these, drawn with the sentence's seed.
(flite's diphone voice ``kal16`` is left out: its ``-psdur`` times run up to 4 % past its audio,
so motion articulated from them would not match the speech.)"""
UNSEEN_VOICE = "flite:awb"
"""Kept out of every training corpus: the voice of the unseen-voice evaluation (a Scottish male)."""
HELD_OUT_VOICES = (UNSEEN_VOICE, "festival:ked")
"""Kept out of every training corpus and of the acoustic front end's training: a synthetic voice and a diphone
voice (concatenated recordings of a real person), for the held-out-voice evaluations."""
CORPUS_SR = 22050  # every corpus sentence's audio is resampled to this rate
_FLITE_F0_HZ = {"slt": 170.0, "rms": 100.0, "awb": 115.0, "kal16": 105.0, "kal": 105.0, "ked": 105.0}
ENGINES = ("espeak", "flite", "festival")


def parse_voices(spec) -> tuple[str, ...]:
    """A voice mix from ``"espeak:en,flite:slt,..."`` (or a sequence of such names), checked.

    Raises
    ------
    ParameterError
        An engine other than ``espeak`` / ``flite``, an empty name, or an unknown flite voice.
    """
    items = [v.strip() for v in (spec.split(",") if isinstance(spec, str) else spec) if v.strip()]
    if not items:
        raise ParameterError("the voice mix is empty; give e.g. espeak:en,flite:slt")
    out = []
    for v in items:
        engine, sep, name = v.partition(":")
        if engine not in ENGINES or not sep or not name:
            raise ParameterError(f"voice {v!r} must be espeak:NAME, flite:NAME or festival:NAME "
                                 "(e.g. espeak:en, flite:slt, festival:kal)")
        if engine == "flite" and name not in flite.installed_voices():
            raise ParameterError(f"flite has no voice {name!r}; it has: {', '.join(flite.installed_voices())}")
        if engine == "festival":
            if name not in festival.VOICES:
                raise ParameterError(f"Festival voice {name!r} is not one of {', '.join(festival.VOICES)}")
            festival.festival_binary()  # one line naming the apt packages when Festival is missing
        out.append(f"{engine}:{name}")
    return tuple(out)


def draw_voice(rng: np.random.Generator, voice) -> dict:
    """One sentence's voice: drawn from the mix ``voice`` (a name or a tuple of names), with its
    rate and pitch drawn too."""
    mix = (voice,) if isinstance(voice, str) else tuple(voice)
    name = mix[int(rng.integers(len(mix)))] if len(mix) > 1 else mix[0]
    engine, _, v = name.partition(":") if ":" in name else ("espeak", "", name)
    if engine in ("flite", "festival"):
        f0 = _FLITE_F0_HZ.get(v, 120.0)
        return {"engine": engine, "voice": v, "duration_stretch": round(float(rng.uniform(0.85, 1.2)), 3),
                "f0_mean_hz": round(float(f0 * rng.uniform(0.88, 1.12)), 1),
                "f0_stddev_hz": round(float(f0 * rng.uniform(0.08, 0.2)), 1)}
    return {"engine": "espeak", "voice": v, "rate": int(rng.integers(120, 201)), "pitch": int(rng.integers(30, 71)),
            "range": int(rng.integers(35, 76))}


def say_flite(text: str, voice: dict):
    """``text`` in a flite voice: audio at ``CORPUS_SR``, project-phone segments and stress."""
    return _say(flite.synthesize, text, voice)


def say_festival(text: str, voice: dict):
    """``text`` in a Festival voice (as :func:`say_flite`)."""
    return _say(festival.synthesize, text, voice)


def _say(synthesize, text: str, voice: dict):
    utt = synthesize(text, voice=voice["voice"], duration_stretch=voice.get("duration_stretch", 1.0),
                     f0_mean_hz=voice.get("f0_mean_hz"), f0_stddev_hz=voice.get("f0_stddev_hz"))
    audio = resample(utt.audio, orig_sr=utt.sr, target_sr=CORPUS_SR).astype(np.float32)
    segments, stress = flite.flite_segments(utt.phones, utt.ends_s, len(audio) / CORPUS_SR)
    return audio, segments, stress


FLITE_AT_ONCE = 4  # flite / Festival processes at once for the sentences of a batch, in a process of its own
_SAY = {"flite": say_flite, "festival": say_festival}


def speak_audio(texts, *, rngs, voices=None, mix=DEFAULT_VOICES) -> list[tuple]:
    """The speech of several sentences without their motion: ``(audio, segments, stress, voice)`` each,
    audio at ``CORPUS_SR``, each voice given or drawn from ``mix`` with the sentence's rng.

    eSpeak NG runs once, in a fresh process, for all its sentences of the batch (see
    :func:`~vsynth.speech.espeak.synthesize_fresh`); flite and Festival run once per sentence,
    ``FLITE_AT_ONCE`` processes at a time, or one at a time inside a Dask worker's task
    (:func:`vsynth.cluster.subprocess_slots`: a worker uses the cores it has threads, no more).  The order in
    which they run does not change what they say.
    """
    mix = parse_voices(mix)
    voices = list(voices) if voices is not None else [None] * len(texts)
    voices = [dict(v) if v else draw_voice(r, mix) for v, r in zip(voices, rngs)]
    for v in voices:
        v.setdefault("engine", "espeak")
    idx_e = [i for i, v in enumerate(voices) if v["engine"] == "espeak"]
    utts = espeak.synthesize_fresh([{"text": texts[i], "voice": voices[i]["voice"], "rate": voices[i]["rate"],
                                     "pitch": voices[i]["pitch"], "pitch_range": voices[i]["range"]} for i in idx_e])
    said = {}
    for i, utt in zip(idx_e, utts):
        segments, stress = espeak_segments(utt.onsets, utt.names, len(utt.audio), utt.sr)
        audio = utt.audio if utt.sr == CORPUS_SR else resample(utt.audio, orig_sr=utt.sr, target_sr=CORPUS_SR)
        said[i] = (np.asarray(audio, np.float32), segments, stress)
    idx_f = [i for i, v in enumerate(voices) if v["engine"] in _SAY]
    if idx_f:
        from concurrent.futures import ThreadPoolExecutor

        # each call is its own process; one at a time in a Dask worker's task, on the task's own core
        with ThreadPoolExecutor(max_workers=min(subprocess_slots(FLITE_AT_ONCE), len(idx_f))) as pool:
            for i, r in zip(idx_f, pool.map(lambda i: _SAY[voices[i]["engine"]](texts[i], voices[i]), idx_f)):
                said[i] = r
    return [(*said[i], voices[i]) for i in range(len(texts))]
