"""The virtual speaker: a deterministic generator of a paper-scale visual speech corpus.

For every sentence: eSpeak NG speaks it (British English, with a speaking rate and pitch drawn
per sentence) and reports when each phoneme starts; the phonemes are mapped to the project phone
set; the articulatory model turns the timed phones into articulator trajectories at the mesh
rate; the face model turns those into registered lower-face meshes; a little measurement noise
is added.  The same seed gives the same corpus, byte for byte.
"""

from __future__ import annotations

import itertools
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vsynth.corpus.format import load_corpus
from vsynth.corpus.writer import CorpusWriter
from vsynth.errors import CorpusError, ParameterError
from vsynth.io.labels import Segments
from vsynth.io.paths import cache_dir
from vsynth.jobs import Progress
from vsynth.resources import resource_path
from vsynth.speaker.articulation import PARAMETERS, articulate, is_vowel
from vsynth.speaker.face import FaceModel
from vsynth.speaker.prosody import articulation_gain, syllable_prosody
from vsynth.speech.voices import (
    CORPUS_SR,
    DEFAULT_VOICES,
    HELD_OUT_VOICES,
    UNSEEN_VOICE,
    parse_voices,
    speak_audio,
)

__all__ = ["GENERATOR_VERSION", "DEFAULT_VOICES", "UNSEEN_VOICE", "CORPUS_SR", "parse_voices", "speak_many",
           "speak_audio", "articulate_speech",
           "SpokenSentence", "load_sentences", "speak", "rearticulate", "generate_corpus", "demo_corpus",
           "DEFAULT_MINUTES"]

GENERATOR_VERSION = 4  # 2: eSpeak NG + flite voices, audio at CORPUS_SR; 3: real-face mesh, inner mouth, measured
#                        kinematics, audio-driven articulation; 4: vowels reached on fast CV syllables (articulation)
FPS = 60.0
DEFAULT_MINUTES = 8.0
CHUNK = 32  # sentences per eSpeak NG batch (part of what a seed means: a batch's voices share one eSpeak run)
ARTICULATE = 8  # sentences per meshes task of a corpus (a worker writes their frames itself)
NOISE_MM = 0.03  # measurement noise, standard deviation per coordinate


@dataclass(frozen=True)
class SentenceText:
    id: str
    split: str
    text: str


@dataclass(frozen=True)
class SpokenSentence:
    """One sentence as the virtual speaker said it.

    Attributes
    ----------
    audio : np.ndarray [shape=(n,)], float32; sr : int
    segments : Segments
        Project phones, covering the audio.
    stress : np.ndarray [shape=(p,)], int
    articulation : np.ndarray [shape=(T, 8)]
        Articulator values (``PARAMETERS``) at each frame.
    frames : np.ndarray [shape=(T, V, 3)], float32
        Meshes, with measurement noise.
    voice : dict
        eSpeak NG voice, rate (words/min), pitch and range used.
    """

    text: str
    audio: np.ndarray
    sr: int
    segments: Segments
    stress: np.ndarray
    articulation: np.ndarray
    frames: np.ndarray
    voice: dict


def load_sentences(split: str | None = None) -> list[SentenceText]:
    """The bundled sentences (``resources/sentences.tsv``), optionally one split ('train'/'heldout')."""
    out = []
    for line in resource_path("sentences.tsv").read_text(encoding="utf-8").splitlines():
        if not line or line.startswith("#") or line.startswith("id\t"):
            continue
        sid, sp, text = line.split("\t", 2)
        if split is None or sp == split:
            out.append(SentenceText(sid, sp, text))
    return out


_FACE: FaceModel | None = None


def face_model() -> FaceModel:
    global _FACE
    if _FACE is None:
        _FACE = FaceModel()
    return _FACE


def speak(text: str, *, rng: np.random.Generator, voice: dict | None = None, fps: float = FPS,
          variation: float = 1.0, noise_mm: float = NOISE_MM, voices=DEFAULT_VOICES) -> SpokenSentence:
    """Say ``text`` with the virtual speaker.

    Parameters
    ----------
    text : str
    rng : numpy.random.Generator
        Draws the voice (when ``voice`` is None), the articulatory variation and the noise.
    voice : dict, optional
        One voice with its settings (``{"engine": "espeak", "voice", "rate", "pitch", "range"}`` or
        ``{"engine": "flite", "voice", "duration_stretch", "f0_mean_hz", "f0_stddev_hz"}``); drawn
        from ``rng`` and ``voices`` when None.
    voices : sequence of str
        The mix to draw from (``espeak:en``, ``flite:slt``, ...).
    """
    return speak_many([text], rngs=[rng], voices=[voice], fps=fps, variation=variation, noise_mm=noise_mm,
                      mix=voices)[0]


def speak_many(texts, *, rngs, voices=None, fps: float = FPS, variation: float = 1.0,
               noise_mm: float = NOISE_MM, mix=DEFAULT_VOICES) -> list[SpokenSentence]:
    """Say several sentences, each with its own voice (given, or drawn from ``mix`` with its rng).

    The audio comes from :func:`speak_audio`; the articulation follows each voice's own phone timing.
    """
    out = []
    for text, rng, said in zip(texts, rngs, speak_audio(texts, rngs=rngs, voices=voices, mix=mix)):
        audio, segments, stress, voice = said
        n_frames = int(round(len(audio) / CORPUS_SR * fps))
        out.append(_articulate(text, audio, CORPUS_SR, segments, stress, n_frames, fps, rng, variation,
                               noise_mm, voice))
    return out


def articulate_speech(text: str, audio: np.ndarray, sr: int, segments: Segments, *, rng: np.random.Generator,
                      stress: np.ndarray | None = None, fps: float = FPS, variation: float = 1.0,
                      noise_mm: float = NOISE_MM, voice: dict | None = None) -> SpokenSentence:
    """The virtual speaker articulating *given* speech: any recording with its phone timing (labels or a
    forced alignment) - its motion follows that timing and that audio's prosody, exactly as for its own
    voices.  ``stress`` defaults to 1 on full vowels and 0 elsewhere (as flite's phones give it)."""
    if stress is None:
        stress = np.array([1 if is_vowel(p) and p != "ax" else 0 for p in segments.labels], np.int64)
    n_frames = int(round(len(audio) / sr * fps))
    return _articulate(text, np.asarray(audio, np.float32), sr, segments, stress, n_frames, fps, rng, variation,
                       noise_mm, voice or {"engine": "recording"})


def _articulate(text, audio, sr, segments, stress, n_frames, fps, rng, variation, noise_mm, voice, coupling=1.0):
    gain = articulation_gain(syllable_prosody(audio, sr, segments, is_vowel), coupling=coupling)
    art = articulate(segments.labels, segments.starts, segments.ends, stress, n_frames=n_frames, fps=fps,
                     rng=rng, variation=variation, gain=gain)
    frames = face_model().deform(art.values, residual_motion(len(art.values), fps, rng, variation))
    if noise_mm > 0:
        add_noise(frames, rng, noise_mm)
    return SpokenSentence(text, audio, sr, segments, stress, art.values.astype(np.float32), frames, voice)


NOISE_BLOCK = 16  # frames of measurement noise drawn at a time


def add_noise(frames: np.ndarray, rng: np.random.Generator, noise_mm: float) -> None:
    """``frames += rng.normal(0, noise_mm, frames.shape).astype(np.float32)``, in place, with the same numbers:
    drawn ``NOISE_BLOCK`` frames at a time, which consumes the generator's stream in the same order, so the
    float64 draws of a block stay in the cache (a whole sentence's are 17 MB, written and read back)."""
    for a in range(0, len(frames), NOISE_BLOCK):
        block = frames[a:a + NOISE_BLOCK]
        block += rng.normal(0.0, noise_mm, block.shape).astype(np.float32)


RESIDUAL_MM = 0.25  # RMS (mm) of the largest idiosyncratic mode
RESIDUAL_DECAY = 0.95  # ... each further mode is this much smaller


def residual_motion(n_frames: int, fps: float, rng: np.random.Generator, variation: float = 1.0) -> np.ndarray:
    """Weights [shape=(n_frames, N_RESIDUAL)] of the residual modes: smooth random processes
    (white noise through a 2nd-order Butterworth low-pass, 1.5-5 Hz, unit variance), amplitudes
    falling off geometrically by ``RESIDUAL_DECAY`` a mode.  Smooth like tissue: their velocity
    is small and continuous, not white."""
    from scipy.signal import butter, lfilter

    from vsynth.speaker.face import N_RESIDUAL

    cutoff = np.geomspace(5.0, 1.5, N_RESIDUAL)
    amp = RESIDUAL_MM * variation * RESIDUAL_DECAY ** np.arange(N_RESIDUAL)
    warm = int(fps)  # let the filters settle
    noise = rng.normal(size=(n_frames + warm, N_RESIDUAL))
    out = np.empty_like(noise)
    impulse = np.zeros(4 * int(fps))
    impulse[0] = 1.0
    for k in range(N_RESIDUAL):
        b, a = butter(2, cutoff[k], fs=fps)
        gain = np.sqrt((lfilter(b, a, impulse) ** 2).sum())
        out[:, k] = lfilter(b, a, noise[:, k]) / gain
    return (out[warm:] * amp).astype(np.float32)


def rearticulate(spoken: SpokenSentence, *, rng: np.random.Generator, fps: float = FPS,
                 variation: float = 1.0, noise_mm: float = NOISE_MM, coupling: float = 1.0) -> SpokenSentence:
    """A second take: the same audio and phone timing, articulated again with fresh variation.

    ``coupling`` scales how strongly the audio's syllable energy, F0 and rate drive the
    articulation (:mod:`vsynth.speaker.prosody`); 0 draws the variation independently of the audio.
    """
    n_frames = len(spoken.frames)
    return _articulate(spoken.text, spoken.audio, spoken.sr, spoken.segments, spoken.stress, n_frames, fps, rng,
                       variation, noise_mm, spoken.voice, coupling)


def _sentence_rng(seed: int, index: int, repetition: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(index), int(repetition)]))


def generate_corpus(path, *, seed: int = 0, n_sentences: int | None = None, minutes: float | None = None,
                    split: str = "train", force: bool = False, fps: float = FPS, voices=DEFAULT_VOICES,
                    runner=None, chunk: int = CHUNK):
    """Generate a virtual-speaker corpus at ``path`` (a job: yields Progress, returns the path).

    Parameters
    ----------
    path : path-like
    seed : int
    n_sentences : int, optional
        Use only the first ``n_sentences`` sentences of the split (small corpora for tests).
    minutes : float, optional
        Keep going, sentences recurring with a fresh voice and variation, until this much
        speech exists.  Default: every sentence of the split once, then more until
        ``DEFAULT_MINUTES`` minutes when neither option is given.
    split : str
        ``train`` (default) or ``heldout``.
    voices : str or sequence of str
        The voice mix (``espeak:en,flite:slt,...``); each sentence gets one, drawn with its seed.
        ``UNSEEN_VOICE`` is refused for a training corpus.
    runner : vsynth.cluster.Runner, optional
        Where the sentences are spoken (``chunk`` at a time, one task each) and their meshes made (the
        workers write the frames into the temporary folder beside ``path``, which must be on storage they
        share: on a LocalCluster, any local folder); in-process when None.  The corpus is the same, byte for
        byte, for any runner.
    chunk : int
        Sentences per eSpeak NG batch (they share one eSpeak run, so this is part of the corpus's recipe).
    """
    if not 1 <= chunk <= 4096:
        raise ParameterError(f"chunk={chunk} is outside the allowed range 1-4096")
    _check_seed(seed)
    voices = parse_voices(voices)
    held = [v for v in HELD_OUT_VOICES if v in voices]
    if split == "train" and held:
        raise ParameterError(f"{held[0]} is an unseen evaluation voice and is kept out of every training "
                             "corpus; choose other voices")
    texts = load_sentences(split)
    minutes = _minutes(n_sentences, minutes, len(texts))
    face = face_model()
    target_s = None if minutes is None else minutes * 60.0
    provenance = {"generator": "vsynth virtual speaker", "generator_version": GENERATOR_VERSION, "seed": seed,
                  "split": split, "tts": "eSpeak NG (espeakng-loader) and flite", "voices": list(voices),
                  "audio_sr": CORPUS_SR, "parameters": list(PARAMETERS)}
    speaker = {"name": "virtual speaker", "accent": "mixed: " + ", ".join(voices), "sentences": {}}
    writer = CorpusWriter(path, fps=fps, n_vertices=face.n_vertices, faces=face.faces(), speaker=speaker,
                          provenance=provenance, name=f"virtual speaker (seed {seed})",
                          licence="Synthetic data generated by vsynth; CC0.", force=force)
    try:
        done_s, count = yield from _speak_into(writer, texts, seed=seed, fps=fps, voices=voices, split=split,
                                               speaker=speaker, target_s=target_s, limit=n_sentences,
                                               runner=runner, chunk=chunk)
        rest = face.deform(np.array([[0.0, 0.0, 0.0, 0.1, 0.1, 0.0, 0.0], [12.0, 0.0, 0.0, 0.1, 0.1, 0.0, 0.0]]))
        writer.set_jaw_extremes(rest[0], rest[1])
        writer.set_regions(face.regions())
        yield Progress("write", 0.98, "writing the corpus")
        out = writer.close()
    except BaseException:
        writer.abort()
        raise
    yield Progress("done", 1.0, f"{count} sentences, {done_s / 60:.1f} min")
    return out


def _minutes(n_sentences: int | None, minutes: float | None, n_texts: int) -> float | None:
    """Check the amount asked for; the minutes of speech to reach (infinite: ``n_sentences`` decides)."""
    if n_sentences is not None:
        if not 1 <= n_sentences <= n_texts * 1000:
            raise ParameterError(f"n_sentences={n_sentences} must be at least 1")
        if minutes is None and n_sentences > n_texts:
            minutes = float("inf")
    if minutes is not None and not minutes > 0:
        raise ParameterError(f"minutes={minutes} must be positive")
    if n_sentences is None and minutes is None:
        minutes = DEFAULT_MINUTES
    return minutes


def _speak_into(writer: CorpusWriter, texts: list[SentenceText], *, seed: int, fps: float, voices, split: str,
                speaker: dict, target_s: float | None, limit: int | None, runner=None, chunk: int = CHUNK):
    """Speak sentences into ``writer``, ``chunk`` at a time, until ``target_s`` seconds and ``limit`` sentences
    (a job: yields Progress, returns the seconds and the number of sentences written).

    Two kinds of task of ``runner`` (:class:`vsynth.cluster.Runner`; in-process when None): a chunk's speech
    (:func:`speak_chunk_audio`: one eSpeak NG batch; small results, in order), which fixes every sentence's
    length, so this process records its labels, applies the stopping rule and reserves its rows in
    ``frames.npy``; then the meshes of ``ARTICULATE`` sentences at a time (:func:`articulate_into`), which
    the task writes into the corpus's temporary folder itself, with their audio files, and returns only their
    articulation and a digest.  The corpus is byte-identical however many workers speak it."""
    from vsynth.cluster import Runner

    runner = runner or Runner()
    done_s, count = 0.0, 0  # reserved (spoken)
    made_s, made = 0.0, 0  # frames written
    plan = _plan(len(texts), limit)
    chunks = iter(lambda: list(itertools.islice(plan, chunk)), [])
    strings = [t.text for t in texts]
    target = writer.frame_target()
    pending = deque()  # (future, sentence texts), in reservation order
    backlog = 2 * runner.n_workers

    def enough() -> bool:
        return target_s is not None and done_s >= target_s and (limit is None or count >= limit)

    def fraction() -> float:
        if target_s and np.isfinite(target_s):
            return 0.97 * min(made_s / target_s, 1.0)
        return 0.97 * made / max(limit or 1, 1)

    def collect(keep: int):
        """Fill the sentences of the finished tasks at the head of the queue (waiting while more than
        ``keep`` tasks are queued)."""
        nonlocal made_s, made
        while pending and (len(pending) > keep or pending[0][0].done()):
            future, said = pending.popleft()
            for (articulation, digest), text in zip(future.result(), said):
                writer.fill_sentence(digest, extras={"articulation": articulation})
                made_s += len(articulation) / fps
                made += 1
                yield Progress("speak", fraction(), f"sentence {made}: {text}")

    def submit(group):
        pending.append((runner.submit(articulate_into, group, target, fps=fps), [g[2] for g in group]))

    said = runner.imap(speak_chunk_audio, chunks, strings, seed=seed, voices=voices)
    try:
        while not enough():
            yield Progress("speak", fraction(), f"speaking sentences {count + 1}-{count + chunk}")
            batch = next(said, None)
            if batch is None:
                break
            group = []
            for (idx, rep), audio, segments, stress, voice, state in batch:
                if enough():
                    break
                st = texts[idx]
                sid = st.id if rep == 0 else f"{st.id}-r{rep + 1}"
                n_frames = int(round(len(audio) / CORPUS_SR * fps))
                # the meshes task writes the audio file with the frames (audio=None here)
                start = writer.reserve_sentence(sid, st.text, n_frames, None, CORPUS_SR, segments, split=split)
                speaker["sentences"][sid] = voice
                group.append((start, sid, st.text, audio, segments, stress, voice, state, n_frames))
                done_s += n_frames / fps
                count += 1
                if len(group) == ARTICULATE:
                    submit(group)
                    group = []
            if group:
                submit(group)
            yield from collect(backlog)
        said.close()  # cancels the chunks spoken ahead that are no longer needed
        yield from collect(0)
    finally:
        said.close()
        runner.cancel([f for f, _ in pending])
    return done_s, count


def speak_chunk_audio(chunk, texts, *, seed: int, voices):
    """One task: the speech of the sentences ``chunk`` (``(index, repetition)`` pairs into ``texts``) in one
    batch; returns ``[((index, repetition), audio, segments, stress, voice, rng_state), ...]``, the state of
    each sentence's generator after its voice was drawn (the articulation goes on from there)."""
    from vsynth.threads import one_blas_thread

    rngs = [_sentence_rng(seed, idx, rep) for idx, rep in chunk]
    with one_blas_thread():
        said = speak_audio([texts[idx] for idx, _ in chunk], rngs=rngs, mix=voices)
    return [(key, audio, segments, stress, voice, rng.bit_generator.state)
            for key, rng, (audio, segments, stress, voice) in zip(chunk, rngs, said)]


def articulate_into(group, target, *, fps: float):
    """One task: the meshes of the sentences of ``group`` (``(first row, sentence id, text, audio, segments, stress,
    voice, rng_state, n_frames)`` each), written into the corpus being made with their audio files (``target``, a
    :class:`vsynth.corpus.writer.FrameTarget`: its temporary folder must be on storage this worker sees);
    returns ``[(articulation, frames digest), ...]``.

    BLAS runs on one thread, as on every Dask worker: a threaded product can round differently, and the
    corpus must not depend on where it was made (sentences, not matrix products, are the parallel unit).
    A retried task writes the same rows again."""
    from vsynth.threads import one_blas_thread

    out = []
    with one_blas_thread():
        for start, sid, text, audio, segments, stress, voice, state, n_frames in group:
            rng = np.random.Generator(getattr(np.random, state["bit_generator"])())
            rng.bit_generator.state = state  # a fresh generator: a retry starts from the same state
            spoken = _articulate(text, audio, CORPUS_SR, segments, stress, n_frames, fps, rng, 1.0, NOISE_MM, voice)
            digest = target.write(start, spoken.frames, where=f"sentence {sid}",
                                  audio=(f"audio/{sid}.wav", audio, CORPUS_SR))
            out.append((spoken.articulation, digest))
            del spoken
    return out


def _plan(n_texts: int, limit: int | None):
    """(sentence index, repetition) pairs to speak, in order: every sentence once, then again
    (with fresh voices and variation) for as long as the caller keeps asking."""
    k = 0
    while limit is None or k < limit:
        yield k % n_texts, k // n_texts
        k += 1


def _check_seed(seed) -> None:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2 ** 32:
        raise ParameterError(f"seed={seed!r} must be a whole number in 0-{2 ** 32 - 1}")


def demo_corpus_path(*, seed: int = 0, n_sentences: int | None = None, minutes: float | None = None,
                     voices=DEFAULT_VOICES) -> Path:
    _check_seed(seed)
    key = f"speaker-g{GENERATOR_VERSION}-seed{seed}"
    voices = parse_voices(voices)
    if voices != DEFAULT_VOICES:
        key += "-v" + "+".join(v.replace(":", "_") for v in voices)
    if n_sentences is not None:
        key += f"-n{n_sentences}"
    if minutes is not None:
        key += f"-m{minutes:g}"
    return cache_dir() / key


def demo_corpus(*, seed: int = 0, n_sentences: int | None = None, minutes: float | None = None, refresh: bool = False,
                voices=DEFAULT_VOICES, runner=None):
    """The cached virtual-speaker corpus for these settings, generating it if needed (a job).

    ``voices`` is the voice mix and ``runner`` where it is spoken (see :func:`generate_corpus`)."""
    from vsynth.io.files import file_lock

    path = demo_corpus_path(seed=seed, n_sentences=n_sentences, minutes=minutes, voices=voices)
    # one lock per cache key: a second process waits, then finds the first one's corpus
    with file_lock(path.with_name(f".{path.name}.lock")):
        if path.exists() and not refresh:
            try:
                load_corpus(path, check_values=False)
                yield Progress("cached", 1.0, f"using cached corpus {path}")
                return path
            except CorpusError:
                pass  # damaged cache: regenerate
        return (yield from generate_corpus(path, seed=seed, n_sentences=n_sentences, minutes=minutes, force=True,
                                           voices=voices, runner=runner))
