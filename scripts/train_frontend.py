"""Train the speaker-independent acoustic front end (vsynth.stages.frontend) on the virtual speaker.

    flock -s /tmp/vsynth-heavy.lock nice -n 5 python scripts/train_frontend.py [--utterances 1500] [--epochs 30]

The bundled default ``articulatory_g4.npz`` (one frame of look-ahead, offsets -12 ... +1; the default since
2026-12-24 evening) is this recipe on generator-4 articulation with ``--utterances 3000 --voices more --hidden 256,256
--live-share 0.5`` and seed 0 (the validation winner: docs/evaluation.md); ``articulatory_1f.npz`` (the default
before) and ``articulatory.npz`` (``OFFSETS``: three frames, the default until 2026-12-24) are it on generator-3
articulation with ``--utterances 700`` and seed 0.
``--data`` keeps the generated utterances, so several networks train from the same speech;
utterance ``i`` depends only on the data seed and ``i``, so a cache of 700 is extended to 1500 by generating the
other 800, and ``--utterances 700`` reads the first 700 of a cache of 1500.  The cache records its seed, voices and
``GENERATOR_VERSION`` (the articulators are the truth of that generator) and is refused for any other.
``--voices`` changes the training mix, ``--seed`` the initial weights and batch order (``--data-seed`` the speech).

The virtual speaker says *training* texts (never the 22 held-out test sentences) in many voices: eSpeak NG
accents and variants with their pitch and rate drawn, flite's ``slt`` and ``rms`` (statistical-parametric
voices trained on recordings of real people) and Festival's ``kal`` diphone voice (concatenated recordings of
a real person).  Two voices are kept out for testing, a synthetic one (``flite:awb``) and a diphone one
(``festival:ked``); the real recordings in ``resources/real_voices/`` are never used.  Every utterance is
speed-perturbed (0.9-1.1: vocal-tract length and rate together; the phone times are scaled with it, so the
truth stays exact), articulated from its own phone timing and prosody, and passed through a random
recording chain (``vsynth.speaker.channel.augment``: room, microphone colouring, band-limiting, noise).

The network (numpy, Adam, seeded; no deep-learning framework needed) maps the stacked, mean-normalised
log-mel input to the eight articulators (standardised, squared error) and the eleven viseme classes
(softmax, cross-entropy).  It is written to ``--out`` (default resources/frontend/articulatory_1f.npz) with its
provenance, and the script prints the held-out voices' frame accuracy and articulator correlations.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from vsynth.io.audio import resample  # noqa: E402
from vsynth.phones import PHONES, load_phone_table  # noqa: E402
from vsynth.speaker.articulation import PARAMETERS, articulate, is_vowel  # noqa: E402
from vsynth.speaker.channel import augment  # noqa: E402
from vsynth.speaker.generate import CORPUS_SR, FPS, GENERATOR_VERSION, load_sentences, speak_audio  # noqa: E402
from vsynth.speaker.prosody import articulation_gain, syllable_prosody  # noqa: E402
from vsynth.speech.voices import draw_voice  # noqa: E402
from vsynth.stages.frontend import AcousticModel, log_mel, stack  # noqa: E402

TRAIN_VOICES = ("espeak:en", "espeak:en-us", "espeak:en-gb-x-rp", "espeak:en-gb-x-gbclan", "espeak:en+f3",
                "espeak:en+m3", "espeak:en-us+f2", "flite:slt", "flite:rms", "festival:kal")
HELD_OUT_VOICES = ("flite:awb", "festival:ked")
MORE_VOICES = TRAIN_VOICES + ("espeak:en-gb-x-gbcwmd", "espeak:en+f1", "espeak:en+f4", "espeak:en+m1", "espeak:en+m4",
                              "espeak:en+klatt4", "espeak:en-us+m7") + ("flite:slt", "flite:rms", "festival:kal") * 2
"""``--voices more``: seven more eSpeak NG accents and variants, and the three voices built from recordings of real
people drawn three times as often (9 of 23 draws; 3 of 10 in the default mix).  eSpeak NG's ``en-gb-scotland``,
``en-us-nyc`` and ``en-029`` are left out: they speak phonemes the phone table does not map (``ʲ``, ``əɪ``, ``oə``:
11, 20 and 60 of the 137 training texts fail)."""
VOICE_MIXES = {"default": TRAIN_VOICES, "more": MORE_VOICES}
OFFSETS = (-12, -9, -6, -4, -2, -1, 0, 1, 2, 3)  # frames at 60 fps: 200 ms of history, 50 ms of look-ahead
OFFSETS_1F = (-12, -9, -6, -4, -2, -1, 0, 1)  # the default since 2026-12-24: 17 ms of look-ahead
CLASSES = ("bilabial", "labiodental", "dental", "alveolar", "rounded", "postalveolar", "velar", "spread", "open",
           "mid", "silence")


def _class_of() -> dict:
    tab = load_phone_table()
    return {p: CLASSES.index(tab.viseme(p)) for p in PHONES}


def utterance(audio, segments, stress, rng, *, perturb: bool = True, channel: bool = True):
    """One training example: (log-mel [T, 40], articulators [T, 8], classes [T]) of one spoken sentence."""
    sr = CORPUS_SR
    alpha = float(rng.uniform(0.9, 1.1)) if perturb else 1.0
    y = resample(audio, orig_sr=sr, target_sr=int(round(sr / alpha))) if alpha != 1.0 else audio
    seg = type(segments)(starts=segments.starts / alpha, ends=segments.ends / alpha, labels=segments.labels)
    n = int(round(len(y) / sr * FPS))
    gain = articulation_gain(syllable_prosody(y, sr, seg, is_vowel))
    art = articulate(seg.labels, seg.starts, seg.ends, stress, n_frames=n, fps=FPS, rng=rng, gain=gain).values
    if channel:
        y, _ = augment(y, sr, rng)
    db = log_mel(y, sr=sr, fps=FPS)[:n]
    if len(db) < n:
        db = np.concatenate([db, np.repeat(db[-1:], n - len(db), 0)])
    cls = _class_of()
    t = np.arange(n) / FPS
    idx = np.clip(np.searchsorted(seg.ends, t, side="right"), 0, len(seg.labels) - 1)
    labels = np.array([cls[seg.labels[i]] for i in idx], np.int64)
    return db.astype(np.float32), art.astype(np.float32), labels


def make_set(texts, voices, n, seed, *, perturb=True, channel=True, batch=40, start=0):
    """Utterances ``start`` .. ``n - 1`` of ``texts`` in the mix ``voices``: lists of per-utterance arrays.

    Utterance ``i`` depends only on ``(seed, i)`` and the mix (its text is the ``i``-th draw of the seed's
    generator, its voice and everything else come from its own generator) and on the utterances before it in
    its batch of ``batch``: one eSpeak NG process speaks a batch, and it carries state from one sentence to the
    next (the same sentence alone or after two others: phone ends up to 4 ms apart).  So batches always start
    at multiples of ``batch``, the first ``m`` utterances of a larger set are the set of ``m``, and a cache can
    be extended (``start``: the batch it falls in is spoken again from its first utterance)."""
    out = []
    rng0 = np.random.default_rng(seed)
    chosen_all = [texts[int(rng0.integers(len(texts)))] for _ in range(n)]
    for b0 in range(start - start % batch, n, batch):
        m = min(batch, n - b0)
        rngs = [np.random.default_rng(np.random.SeedSequence([seed, b0 + k])) for k in range(m)]
        chosen = chosen_all[b0:b0 + m]
        vs = [draw_voice(r, voices) for r in rngs]
        said = speak_audio(chosen, rngs=rngs, voices=vs, mix=voices)
        for k, ((audio, seg, stress, _v), r) in enumerate(zip(said, rngs)):
            if b0 + k >= start:
                out.append(utterance(audio, seg, stress, r, perturb=perturb, channel=channel))
        print(f"  {b0 + m}/{n} utterances", flush=True)
    return out


def running_mean(db: np.ndarray) -> np.ndarray:
    """Each band's mean over frames ``0 .. i`` at frame ``i``: what live mode subtracts
    (:class:`vsynth.live.frontend.CausalFrontEnd`), where the utterance's mean is not known yet."""
    return np.cumsum(db, axis=0, dtype=np.float64) / np.arange(1, len(db) + 1)[:, None]


def inputs(sets, offsets=OFFSETS, *, live_share: float = 0.0, seed: int = 0):
    """Stacked inputs, articulators and classes of ``sets``; a ``live_share`` of the utterances (drawn with
    ``seed``) has the running mean subtracted instead of the utterance mean, so the network also learns the
    input live mode gives it."""
    live = np.random.default_rng(np.random.SeedSequence([seed, 7])).random(len(sets)) < live_share
    X = np.concatenate([stack(db - (running_mean(db) if k else db.mean(0)), offsets)
                        for (db, _, _), k in zip(sets, live)]).astype(np.float32)
    A = np.concatenate([a for _, a, _ in sets]).astype(np.float32)
    C = np.concatenate([c for _, _, c in sets])
    return X, A, C


def train(X, A, C, *, hidden=(256, 256), epochs=30, batch=256, lr=1e-3, seed=0, decay=1e-5):
    """Adam on squared error (standardised articulators) + cross-entropy (classes); returns the layers."""
    rng = np.random.default_rng(seed)
    sizes = [X.shape[1], *hidden, A.shape[1] + len(CLASSES)]
    Ws = [(rng.normal(size=(a, b)) * np.sqrt(2.0 / a)).astype(np.float32) for a, b in zip(sizes[:-1], sizes[1:])]
    bs = [np.zeros(b, np.float32) for b in sizes[1:]]
    params = Ws + bs
    m1 = [np.zeros_like(p) for p in params]
    m2 = [np.zeros_like(p) for p in params]
    step, na = 0, A.shape[1]
    for ep in range(epochs):
        order = rng.permutation(len(X))
        rate = lr * 0.5 * (1 + np.cos(np.pi * ep / epochs))
        tot = 0.0
        for s in range(0, len(X), batch):
            i = order[s:s + batch]
            hs = [X[i]]
            for k, (W, b) in enumerate(zip(Ws, bs)):
                z = hs[-1] @ W + b
                hs.append(np.maximum(z, 0) if k < len(Ws) - 1 else z)
            out = hs[-1]
            logits = out[:, na:]
            p = np.exp(logits - logits.max(1, keepdims=True))
            p /= p.sum(1, keepdims=True)
            g = np.empty_like(out)
            g[:, :na] = (out[:, :na] - A[i]) * (2.0 / na)
            p[np.arange(len(i)), C[i]] -= 1.0
            g[:, na:] = p
            g /= len(i)
            tot += float(((out[:, :na] - A[i]) ** 2).mean()) * len(i)
            grads_W, grads_b = [None] * len(Ws), [None] * len(Ws)
            for k in range(len(Ws) - 1, -1, -1):
                grads_W[k] = hs[k].T @ g + decay * Ws[k]
                grads_b[k] = g.sum(0)
                if k:
                    g = (g @ Ws[k].T) * (hs[k] > 0)
            step += 1
            for j, (prm, gr) in enumerate(zip(params, grads_W + grads_b)):
                m1[j] = 0.9 * m1[j] + 0.1 * gr
                m2[j] = 0.999 * m2[j] + 0.001 * gr * gr
                prm -= rate * (m1[j] / (1 - 0.9 ** step)) / (np.sqrt(m2[j] / (1 - 0.999 ** step)) + 1e-8)
        print(f"  epoch {ep + 1}/{epochs}: articulator MSE {tot / len(X):.3f}", flush=True)
    return Ws, bs


def scores(model, sets):
    """Frame accuracy of the classes and per-articulator correlation on ``sets``."""
    acc, arts, preds = [], [], []
    for db, a, c in sets:
        pa, pc = model.predict(db, fps=FPS)
        acc.append(pc.argmax(1) == c)
        arts.append(a)
        preds.append(pa)
    A, P = np.concatenate(arts), np.concatenate(preds)
    r = [float(np.corrcoef(A[:, j], P[:, j])[0, 1]) for j in range(A.shape[1])]
    return {"class_accuracy": float(np.concatenate(acc).mean()), "articulator_r": dict(zip(PARAMETERS, r))}


def scores_frames(model, X, A, C, a_mean, a_std):
    """:func:`scores` from stacked training inputs (the articulators unstandardised)."""
    pa, pc = model.predict_stacked(X)
    A = (A - a_mean) / a_std
    r = [float(np.corrcoef(A[:, j], pa[:, j])[0, 1]) for j in range(A.shape[1])]
    return {"class_accuracy": float((pc.argmax(1) == C).mean()), "articulator_r": dict(zip(PARAMETERS, r))}


def _save_sets(path, sets, about: dict | None = None) -> None:
    """Utterances (log-mel, articulators, classes) as three concatenated arrays and their lengths; ``about``
    (the seed, the voices, the generator version) as a JSON string beside them."""
    np.savez(path, D=np.concatenate([s[0] for s in sets]), A=np.concatenate([s[1] for s in sets]),
             C=np.concatenate([s[2] for s in sets]), lengths=np.array([len(s[0]) for s in sets]),
             about=np.array(json.dumps(about or {})))


def _load_sets(path, with_about: bool = False):
    with np.load(path) as z:
        cuts = np.cumsum(z["lengths"])[:-1]
        sets = list(zip(*(np.split(z[k], cuts) for k in ("D", "A", "C"))))
        about = json.loads(str(z["about"])) if "about" in z.files else {}
    return (sets, about) if with_about else sets


def _voices(text: str) -> tuple:
    """The training mix from ``--voices`` (names separated by commas; a name given twice is drawn twice as
    often); the held-out voices are refused."""
    voices = VOICE_MIXES.get(text) or tuple(v.strip() for v in text.split(",") if v.strip())
    held = sorted(set(voices) & set(HELD_OUT_VOICES))
    if not voices or held:
        raise SystemExit(f"--voices {text!r} must name training voices, not the held-out {', '.join(held) or 'none'}")
    return voices


def _cached_set(path, texts, voices, n, seed) -> list:
    """The first ``n`` utterances of ``(seed, voices)``: read from the cache ``path`` when it has them,
    extended (and rewritten) when it has fewer, generated when there is none."""
    about = {"seed": seed, "voices": list(voices), "generator": GENERATOR_VERSION}
    have = []
    if path and Path(path).exists():
        have, cached = _load_sets(path, with_about=True)
        if cached != about:  # a cache written before 2026-12-24 evening records nothing: its truth may be stale
            raise SystemExit(f"--data {path} holds utterances of {cached or 'unrecorded seed, voices and generator'}, "
                             f"not of {about}: give another file")
        print(f"read {len(have)} utterances from {path}")
    if len(have) < n:
        have = have + make_set(texts, voices, n, seed, start=len(have))
        if path:
            _save_sets(path, have, about)
    return have[:n]


def _offsets(text: str) -> tuple:
    try:
        offsets = tuple(int(v) for v in text.split(","))
    except ValueError:
        raise SystemExit(f"--offsets {text!r} must be whole frames separated by commas, e.g. -12,-6,0,1") from None
    if not offsets or max(offsets) < 0 or min(offsets) > 0:
        raise SystemExit(f"--offsets {text!r} must include frames at or before 0 and at or after 0")
    return offsets


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--utterances", type=int, default=1500)
    ap.add_argument("--epochs", type=int, default=10)
    ap.add_argument("--hidden", default="128,128")
    ap.add_argument("--batch", type=int, default=512)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--offsets", default=",".join(map(str, OFFSETS_1F)),
                    help="frame offsets of the stacked input at 60 fps (the largest is the look-ahead)")
    ap.add_argument("--data", help="cache of the generated utterances, training and held-out (.npz, unstacked log-mel: "
                                   "any --offsets can train from it): read when it exists, else written")
    ap.add_argument("--voices", default="default",
                    help="the training mix: 'default', 'more' (MORE_VOICES) or voice names separated by commas (a "
                         "name given twice is drawn twice as often; never a held-out voice)")
    ap.add_argument("--live-share", type=float, default=0.0,
                    help="share of the utterances normalised with the running band mean, as live mode does")
    ap.add_argument("--seed", type=int, default=0, help="the training seed (initial weights, batch order)")
    ap.add_argument("--data-seed", type=int, help="the seed of the generated speech (default: --seed)")
    ap.add_argument("--out", default=str(ROOT / "resources" / "frontend" / "articulatory_1f.npz"))
    ap.add_argument("--score", nargs="+", metavar="WEIGHTS",
                    help="train nothing: print these networks' held-out-voice scores on this generator's truth")
    a = ap.parse_args(argv)
    offsets = _offsets(a.offsets)
    voices = _voices(a.voices)
    a.data_seed = a.seed if a.data_seed is None else a.data_seed
    t0 = time.time()
    texts = [s.text for s in load_sentences("train")]
    print(f"training set: {a.utterances} utterances of {len(texts)} training texts in {len(set(voices))} voices, "
          f"offsets {offsets}, generator {GENERATOR_VERSION}")
    held_path = Path(a.data).with_suffix(".held.npz") if a.data else None
    if a.score:
        from vsynth.stages.frontend import load_acoustic_model

        held = _cached_set(held_path, texts, HELD_OUT_VOICES, 60, a.data_seed + 1)
        print(json.dumps({w: scores(load_acoustic_model(str(Path(w).resolve())), held) for w in a.score}, indent=1))
        return 0
    sets = _cached_set(a.data, texts, voices, a.utterances, a.data_seed)
    X, A, C = inputs(sets, offsets, live_share=a.live_share, seed=a.data_seed)
    lengths = np.array([len(s[0]) for s in sets])
    a_mean, a_std = A.mean(0), np.maximum(A.std(0), 1e-6)
    x_mean, x_std = X.mean(0), np.maximum(X.std(0), 1e-3)
    Xn = (X - x_mean) / x_std
    hours = len(X) / FPS / 3600
    print(f"{len(X)} frames ({hours:.2f} h, {len(lengths)} utterances); training", flush=True)
    Ws, bs = train(Xn, (A - a_mean) / a_std, C, hidden=tuple(int(h) for h in a.hidden.split(",")), epochs=a.epochs,
                   seed=a.seed, batch=a.batch, lr=a.lr)
    # the outputs are the standardised articulators (their mean and sd are in the provenance) and the logits
    model = AcousticModel(weights=tuple(Ws), biases=tuple(bs), input_mean=x_mean.astype(np.float32),
                          input_std=x_std.astype(np.float32), offsets=np.array(offsets, np.int64), fps=FPS, n_mels=40,
                          articulators=PARAMETERS, classes=CLASSES, meta={})
    print("held-out voices (training texts, channel-augmented):", flush=True)
    held = _cached_set(held_path, texts, HELD_OUT_VOICES, 60, a.data_seed + 1)
    held_scores = scores(model, held)
    train_scores = scores_frames(model, X[:lengths[:60].sum()], A[:lengths[:60].sum()], C[:lengths[:60].sum()],
                                 a_mean, a_std)
    print(json.dumps({"held_out": held_scores, "training": train_scores}, indent=1))
    meta = {"trained_by": "scripts/train_frontend.py", "utterances": a.utterances, "hours": round(hours, 3),
            "seed": a.seed, "data_seed": a.data_seed, "generator": GENERATOR_VERSION, "epochs": a.epochs,
            "hidden": a.hidden, "offsets": list(offsets), "live_share": a.live_share,
            "train_voices": sorted(set(voices)),
            "voice_mix": list(voices),
            "held_out_voices": list(HELD_OUT_VOICES), "texts": "resources/sentences.tsv split=train",
            "articulator_mean": a_mean.tolist(), "articulator_std": a_std.tolist(),
            "held_out_scores": held_scores, "training_scores": train_scores,
            "licence": "CC0 (trained on synthetic data generated by vsynth)",
            "seconds": round(time.time() - t0, 1)}
    model = dataclasses.replace(model, meta=meta)  # not __dict__: it holds the float64 weights cache
    model.save(a.out)
    print(f"wrote {a.out} in {time.time() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
