"""Repeated-syllable stimuli (diadochokinesis, as speech science tests articulation) and their metrics.

:data:`STIMULI` are "pa pa pa", "ta ta ta", "pa ta ka", "ma ma ma", "sa sa sa", "ba da ga" and "wee woo",
six syllables each.  :func:`syllable_takes` has the virtual speaker say them in a voice, so their ground
truth is exact; :func:`syllable_scores` measures, on the predicted lip opening (the vertical gap of the
mid-lip landmarks):

* **contrast**: for each syllable nucleus, its opening (maximum over the central half of the vowel) minus
  the larger of its neighbouring consonants' openings (minimum over their central halves); a syllable
  *shows the contrast* when a method's contrast is at least ``CONTRAST_SHARE`` (60 %) of viseme
  interpolation's on the same syllable - the phones alone open every vowel and close every consonant, so
  a method that follows the audio must not flatten that;
* **closure**: whether the central inner-lip contour is closed (every central gap <= 1 mm) at the centre
  (+-1 frame) of every p, b and m;
* **spread / round** (beyond the issue's contrast, for "wee woo"): the vertical opening is not what "wee woo"
  alternates - viseme interpolation's vowels there open *less* than the /w/ beside them (its contrast is about
  -1.7 mm), so the contrast above asks only for a vowel no less open than its consonant.  What alternates is the
  lip width: spread /iy/, rounded /uw/.  For each spread nucleus next to a rounded one (the previous or next
  vowel), its width (the inner lip contour's extent across the face, maximum over the central half) minus the
  larger of the rounded neighbours' (minimum over theirs); shown when at least ``CONTRAST_SHARE`` of
  interpolation's, as above.
"""

from __future__ import annotations

import numpy as np

from vsynth.speaker.articulation import is_vowel

__all__ = ["STIMULI", "CONTRAST_SHARE", "SPREAD", "ROUNDED", "syllable_takes", "syllable_contrasts",
           "rounding_contrasts", "syllable_scores"]

STIMULI = {"pa pa pa": "pa pa pa pa pa pa.", "ta ta ta": "ta ta ta ta ta ta.", "pa ta ka": "pa ta ka pa ta ka.",
           "ma ma ma": "ma ma ma ma ma ma.", "sa sa sa": "sa sa sa sa sa sa.", "ba da ga": "ba da ga ba da ga.",
           "wee woo": "wee woo wee woo wee woo."}
CONTRAST_SHARE = 0.6

def _vowels_of_viseme(viseme: str) -> tuple[str, ...]:
    from vsynth.phones import VOWELS, phone_class

    return tuple(v for v in VOWELS if phone_class(v).viseme == viseme)


SPREAD = _vowels_of_viseme("spread")
"""Vowels said with spread lips (the phone table's viseme class ``spread``: ia, ih, iy)."""
ROUNDED = _vowels_of_viseme("rounded")
"""Vowels said with rounded lips (the phone table's ``rounded``: ao, oh, ow, oy, ua, uh, uw)."""


def syllable_takes(voice: str, *, seed: int = 0, stimuli=None):
    """Each stimulus said by ``voice`` (``engine:name``): ``{name: SpokenSentence}``."""
    from vsynth.speaker.generate import speak_many

    stimuli = dict(STIMULI if stimuli is None else stimuli)
    rngs = [np.random.default_rng(np.random.SeedSequence([seed, 4444, i])) for i in range(len(stimuli))]
    said = speak_many(list(stimuli.values()), rngs=rngs, mix=voice)
    return dict(zip(stimuli, said))


def _central(a: float, b: float, fps: float, n: int) -> slice:
    """The frames of the central half of ``[a, b)`` seconds (at least one)."""
    lo, hi = a + 0.25 * (b - a), b - 0.25 * (b - a)
    i0 = int(np.clip(np.ceil(lo * fps), 0, n - 1))
    return slice(i0, int(np.clip(max(np.floor(hi * fps) + 1, i0 + 1), 1, n)))


def _contrasts(curve: np.ndarray, segments, fps: float, pairs) -> np.ndarray:
    """For each ``(nucleus, neighbours)`` segment index pair: the curve's maximum over the nucleus's central half
    minus the largest of its neighbours' minima over theirs [shape=(s,)]."""
    n = len(curve)
    starts, ends = segments.starts, segments.ends

    def central(i):
        return curve[_central(starts[i], ends[i], fps, n)]
    return np.array([float(central(i).max()) - max(float(central(j).min()) for j in nb) for i, nb in pairs])


def syllable_contrasts(opening: np.ndarray, segments, *, fps: float) -> np.ndarray:
    """Each syllable nucleus's contrast (mm) [shape=(s,)] on the lip-opening curve ``opening``
    [shape=(L,)]: the vowel's opening minus its larger neighbouring consonant's (see the module notes).
    Vowels with no consonant on either side are left out."""
    labels = segments.labels
    pairs = [(i, [j for j in (i - 1, i + 1) if 0 <= j < len(labels) and labels[j] != "sil" and not is_vowel(labels[j])])
             for i, p in enumerate(labels) if is_vowel(p)]
    return _contrasts(opening, segments, fps, [(i, nb) for i, nb in pairs if nb])


def rounding_contrasts(width: np.ndarray, segments, *, fps: float) -> np.ndarray:
    """Each spread nucleus's spread / round contrast (mm) [shape=(s,)] on the lip-width curve ``width``
    [shape=(L,)]: its width minus its larger rounded neighbouring vowel's (see the module notes).  Spread vowels
    with no rounded vowel before or after them are left out."""
    labels = segments.labels
    vowels = [i for i, p in enumerate(labels) if is_vowel(p)]
    pairs = [(i, [vowels[j] for j in (k - 1, k + 1) if 0 <= j < len(vowels) and labels[vowels[j]] in ROUNDED])
             for k, i in enumerate(vowels) if labels[i] in SPREAD]
    return _contrasts(width, segments, fps, [(i, nb) for i, nb in pairs if nb])


def lip_width(vertices: np.ndarray, contour: np.ndarray) -> np.ndarray:
    """The inner lip contour's extent across the face (x, mm) in every frame [shape=(T,)]."""
    x = np.asarray(vertices, np.float64)[:, np.asarray(contour, np.int64), 0]
    return x.max(axis=1) - x.min(axis=1)


def syllable_scores(pred, interp, *, segments, regions: dict, fps: float, truth=None) -> dict:
    """Contrast and closure of predicted meshes ``pred`` [shape=(L, V, 3)] against viseme interpolation's
    ``interp`` on one stimulus: ``contrast_rate`` (share of syllables showing the contrast), the mean
    contrasts (mm) of the method, interpolation and ``truth`` (when given), and ``closure_rate`` /
    ``closures`` (p, b, m closed / counted)."""
    from vsynth.evaluation.metrics import opening, score

    up, lo = int(regions["landmark_upper_lip"][0]), int(regions["landmark_lower_lip"][0])
    n = min(len(pred), len(interp))
    cp = syllable_contrasts(opening(pred[:n], up, lo, vertical=True), segments, fps=fps)
    ci = syllable_contrasts(opening(interp[:n], up, lo, vertical=True), segments, fps=fps)
    shows = cp >= CONTRAST_SHARE * np.maximum(ci, 1e-6)
    out = {"syllables": int(len(cp)), "contrast_rate": float(shows.mean()) if len(cp) else np.nan,
           "contrast_mm": float(cp.mean()) if len(cp) else np.nan,
           "interp_contrast_mm": float(ci.mean()) if len(ci) else np.nan}
    if truth is not None:
        ct = syllable_contrasts(opening(truth[:n], up, lo, vertical=True), segments, fps=fps)
        out["truth_contrast_mm"] = float(ct.mean()) if len(ct) else np.nan
    if "inner_contour" in regions:
        contour = regions["inner_contour"]
        rp = rounding_contrasts(lip_width(pred[:n], contour), segments, fps=fps)
        ri = rounding_contrasts(lip_width(interp[:n], contour), segments, fps=fps)
        out.update({"rounding_syllables": int(len(rp)),
                    "rounding_rate": float((rp >= CONTRAST_SHARE * np.maximum(ri, 1e-6)).mean()) if len(rp)
                    else np.nan,
                    "rounding_mm": float(rp.mean()) if len(rp) else np.nan,
                    "interp_rounding_mm": float(ri.mean()) if len(ri) else np.nan})
        if truth is not None:
            rt = rounding_contrasts(lip_width(truth[:n], contour), segments, fps=fps)
            out["truth_rounding_mm"] = float(rt.mean()) if len(rt) else np.nan
    out["closures"] = int(sum(p in ("p", "b", "m") for p in segments.labels))
    ref = interp if truth is None else truth
    m = min(n, len(ref))
    out["closure_rate"] = score(pred[:m], ref[:m], regions=regions, fps=fps, segments=segments)["closure_rate"] \
        if out["closures"] else np.nan
    return out


TRAINING_VOICES = ("espeak:en", "flite:slt", "flite:rms")
HELD_OUT_VOICES = ("flite:awb", "festival:ked", "festival:kal")


def syllables_job(model, *, config=None, voices=TRAINING_VOICES + HELD_OUT_VOICES, seed: int = 0, stimuli=None):
    """Every stimulus in every voice through interpolation and the hybrid (a job returning one row per
    voice, stimulus and method, with :func:`syllable_scores`)."""
    from vsynth.evaluation.baselines import predict
    from vsynth.jobs import Progress

    rows = []
    for k, voice in enumerate(voices):
        takes = syllable_takes(voice, seed=seed, stimuli=stimuli)
        for name, sp in takes.items():
            interp = predict("interpolation", model, sp.audio, sp.sr, sp.segments)
            for m in ("interpolation", "hybrid"):
                pred = interp if m == "interpolation" else predict(m, model, sp.audio, sp.sr, sp.segments,
                                                                   config=config)
                rows.append({"voice": voice, "stimulus": name, "method": m, "phones": " ".join(sp.segments.labels),
                             **syllable_scores(pred, interp, segments=sp.segments, regions=model.regions,
                                               fps=model.fps, truth=sp.frames)})
        yield Progress("syllables", (k + 1) / len(voices), f"voice {voice}")
    return rows


def syllables_table(rows, *, method: str = "hybrid") -> str:
    """Per voice: the share of syllables showing the contrast (all stimuli), the p/b/m closed, the mean
    contrasts of the method, interpolation and the truth, and the spread / round alternation (where a stimulus
    has one: its share shown and mean contrasts)."""
    lines = ["| voice | syllables | showing the contrast | p/b/m closed | contrast (mm): hybrid / interpolation / "
             "truth | stimuli below 95 % | spread / round: shown; hybrid / interpolation / truth (mm) |",
             "|---|---|---|---|---|---|---|"]
    for voice in dict.fromkeys(r["voice"] for r in rows):
        rs = [r for r in rows if r["voice"] == voice and r["method"] == method]
        n = sum(r["syllables"] for r in rs)
        shown = sum(r["contrast_rate"] * r["syllables"] for r in rs if r["syllables"])
        nb = sum(r["closures"] for r in rs)
        closed = sum(r["closure_rate"] * r["closures"] for r in rs if r["closures"])
        weak = [f"{r['stimulus']} ({100 * r['contrast_rate']:.0f} %)" for r in rs if r["contrast_rate"] < 0.95]
        c = [float(np.nanmean([r[k] for r in rs])) for k in ("contrast_mm", "interp_contrast_mm", "truth_contrast_mm")]
        rr = [r for r in rs if r.get("rounding_syllables")]
        nr = sum(r["rounding_syllables"] for r in rr)
        if nr:
            sr = sum(r["rounding_rate"] * r["rounding_syllables"] for r in rr)
            m = [sum(r[k] * r["rounding_syllables"] for r in rr) / nr
                 for k in ("rounding_mm", "interp_rounding_mm", "truth_rounding_mm")]
            spread = f"{sr:.0f} / {nr}; {m[0]:.1f} / {m[1]:.1f} / {m[2]:.1f}"
        else:
            spread = "-"
        lines.append(f"| {voice} | {n} | {100 * shown / max(n, 1):.0f} % | {closed:.0f} / {nb} | "
                     f"{c[0]:.1f} / {c[1]:.1f} / {c[2]:.1f} | {', '.join(weak) or 'none'} | {spread} |")
    return "\n".join(lines) + "\n"
