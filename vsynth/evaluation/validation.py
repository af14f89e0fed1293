"""Validation data carved from the *training* sentences, for choosing defaults.

The 22 held-out test sentences are never used here.  A multi-voice corpus holds some texts more
than once (``<id>-r2`` ...), so the split is by *text*: every ``every``-th training text is held
back with all its takes, a model is built on the rest, and each held-back text is synthesised
from its first take (a training voice) and, spoken again by a voice no training corpus holds, from
that voice's audio and timing (so its truth is exact too).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ValidationSplit", "mean_scores", "split_by_text", "spoken_takes", "takes_of"]


@dataclass
class ValidationSplit:
    """Indices into the corpus: ``train`` builds the model, ``validation`` (one take per held-back
    text) scores it; ``sets`` maps ``"same"`` (the corpus's own take) and ``"unseen"`` (the other
    voice) to lists of ``((audio, sr), segments, truth)``."""

    train: np.ndarray
    validation: np.ndarray
    sets: dict


def split_by_text(corpus, *, every: int = 6, unseen_voice: str | None = None, seed: int = 0) -> ValidationSplit:
    """Hold back every ``every``-th text of ``corpus`` (all its takes); see the module notes.

    Parameters
    ----------
    corpus : Corpus
    every : int
        Keep one text in ``every`` for validation (2 or more).
    unseen_voice : str, optional
        The voice of the second set (default :data:`vsynth.speaker.generate.UNSEEN_VOICE`);
        ``""`` for none.
    seed : int
    """
    from vsynth.errors import ParameterError
    from vsynth.speaker.generate import UNSEEN_VOICE

    if every < 2:
        raise ParameterError(f"every={every} must be at least 2")
    base = [s.id.split("-r")[0] for s in corpus.sentences]
    texts = list(dict.fromkeys(base))
    held = set(texts[every - 1::every])
    first = {b: i for i, b in reversed(list(enumerate(base)))}
    val = np.array(sorted(first[b] for b in held), np.int64)
    train = np.array([i for i, b in enumerate(base) if b not in held], np.int64)
    sets = {"same": takes_of(corpus, val)}
    voice = UNSEEN_VOICE if unseen_voice is None else unseen_voice
    if voice:
        sets["unseen"] = spoken_takes(corpus, val, voice=voice, stream=4242, seed=seed)
    return ValidationSplit(train=train, validation=val, sets=sets)


def spoken_takes(corpus, sentences, *, voice: str, stream: int, seed: int = 0) -> list:
    """The texts of ``corpus``'s ``sentences`` spoken again by ``voice``, each from its own seeded
    generator (``seed``, ``stream``, the sentence index), as ``((audio, sr), segments, truth)``."""
    from vsynth.speaker.generate import speak_many

    rngs = [np.random.default_rng(np.random.SeedSequence([seed, stream, int(i)])) for i in sentences]
    spoken = speak_many([corpus.sentences[int(i)].text for i in sentences], rngs=rngs, mix=(voice,))
    return [((sp.audio, sp.sr), sp.segments, sp.frames) for sp in spoken]


def takes_of(corpus, sentences) -> list:
    """``((audio, sr), segments, truth)`` of the corpus's ``sentences`` (indices), as in
    :attr:`ValidationSplit.sets`."""
    return [(corpus.audio(int(i)), corpus.segments[int(i)], np.asarray(corpus.sentence_frames(int(i))))
            for i in sentences]


def mean_scores(model, takes, *, keys, method: str = "hybrid", config=None, regions=None, fps=None) -> dict:
    """Mean over ``takes`` (``((audio, sr), segments, truth)``) of the metrics ``keys`` of
    ``method``'s prediction (:func:`vsynth.evaluation.baselines.predict`, ``config`` for the
    hybrid), scored against each take's truth with ``regions`` and ``fps`` (the model's by default)."""
    from vsynth.evaluation.baselines import predict
    from vsynth.evaluation.metrics import score

    regions = model.regions if regions is None else regions
    fps = model.fps if fps is None else fps
    rows = []
    for (y, sr), seg, truth in takes:
        p = predict(method, model, y, sr, seg, config=config, truth=truth)
        n = min(len(p), len(truth))
        rows.append(score(p[:n], truth[:n], regions=regions, fps=fps, segments=seg))
    return {k: float(np.nanmean([r[k] for r in rows])) for k in keys}
