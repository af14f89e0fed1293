"""The phonetic prior and the weight of the acoustic evidence against it (beyond the paper).

The hybrid chooses states from the audio.  When the audio is weak or mismatched evidence - a voice or a
microphone unlike anything the front end has heard, silence, a mumbled syllable - that choice can be worse
than what the phones and their timing alone say.  Two pieces make the state path lean on the phones then:

* :func:`phonetic_prior` - the shape the phones alone predict at every frame: each phone's mean shape at
  its centre frames in the corpus, placed at the target phone centres and interpolated with a
  shape-preserving cubic (viseme interpolation, the original work's baseline;
  :func:`vsynth.evaluation.baselines.viseme_interpolation` is this, as meshes);
* :func:`confidence` - per frame, the probability that the acoustic evidence agrees with the phones: the
  front end's posterior of the labelled phone's visual class (viseme), smoothed over the window of eq. 2.
  Silence is the exception: a silent stretch says nothing about the mouth, so there the confidence is the
  posterior that the frame is *not* silent - silence rests at the prior's rest pose (the corpus's mean shape at
  its silences) unless the audio says otherwise (a breath, a lip smack, a label that is off).
  Models whose front end gives no posteriors (the paper's MFCCs) have no confidence and no prior term.

:class:`Evidence` weighs them in ``S^d`` as a product of experts whose exponents are the confidence:
``S = c * S_acoustic / median(S_acoustic) + (1 - c) * w * D_prior / median(D_prior)``, where ``D_prior`` is
each state mean's squared distance (mm² in shape space) to the prior shape of the frame and ``w`` is
``SynthesisConfig.prior_weight`` (0: the paper's ``S^d``).  Both terms are scale-free, so ``w`` means the
same for every model and front end.  A state without relevant examples at a frame gets the row's worst
acoustic cost (plus one median where the phones are not silent, so trusted audio prefers the states its units
support) instead of infinity, so at low confidence the prior may pick any state the transitions allow.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vsynth.io.labels import Segments
from vsynth.phones import fallback_phone
from vsynth.stages.features import class_posteriors
from vsynth.stages.viterbi import gaussian_window

__all__ = ["phone_means", "phonetic_prior", "confidence", "Evidence", "evidence"]


def phone_means(model) -> dict[str, np.ndarray]:
    """Each corpus phone's mean shape coefficients at its units' centre frames (cached on the model)."""
    cache = model.__dict__.setdefault("_prior_cache", {})
    if "means" not in cache:
        u = model.units
        cache["means"] = {p: model.positions[u.centre[u.of_phone(p)]].mean(0) for p in u.counts()}
    return cache["means"]


def phonetic_prior(model, segments: Segments, n_frames: int) -> np.ndarray:
    """Shape coefficients [shape=(n_frames, k)] the phones alone predict (PCHIP through phone centres)."""
    from scipy.interpolate import PchipInterpolator

    means = phone_means(model)
    keys = [p if p in means else fallback_phone(p, means) for p in segments.labels]
    t = segments.centres * model.fps
    Z = np.stack([means[k] for k in keys])
    if len(t) == 1:
        return np.repeat(Z, n_frames, axis=0).astype(np.float32)
    f = PchipInterpolator(t, Z, axis=0, extrapolate=False)
    return f(np.clip(np.arange(n_frames), t[0], t[-1])).astype(np.float32)


def _frame_classes(segments: Segments, n_frames: int, fps: float, classes) -> np.ndarray:
    from vsynth.stages.units import visemes

    t = np.arange(n_frames) / fps
    idx = np.clip(np.searchsorted(segments.ends, t, side="right"), 0, len(segments.labels) - 1)
    vis = visemes(segments.labels)
    lookup = {c: i for i, c in enumerate(classes)}
    return np.array([lookup.get(str(v), -1) for v in vis], np.int64)[idx]


def confidence(model, feats: np.ndarray, segments: Segments, *, window: int = 5, sigma: float = 1.0):
    """Per-frame confidence [shape=(L,)] in [0, 1] that the audio agrees with the phones (see the
    module notes), or None when the model's front end gives no class posteriors."""
    got = _posteriors_and_classes(model, feats, segments)
    return None if got is None else _confidence(*got, window, sigma)


def _posteriors_and_classes(model, feats: np.ndarray, segments: Segments):
    """The front end's class posteriors [shape=(L, c)], its classes, and each frame's class by the phones
    [shape=(L,)] (-1: none); None when the front end gives no posteriors."""
    cfg = model.config.features
    post = class_posteriors(feats * model.normaliser.std + model.normaliser.mean, cfg)
    if post is None:
        return None
    classes = cfg.acoustic_model().classes
    return post, classes, _frame_classes(segments, len(feats), model.fps, classes)


def _confidence(post: np.ndarray, classes, cls: np.ndarray, window: int, sigma: float) -> np.ndarray:
    """:func:`confidence` from :func:`_posteriors_and_classes`."""
    c = np.where(cls >= 0, post[np.arange(len(post)), np.maximum(cls, 0)], 0.0)
    if "silence" in classes:  # at a silence, the evidence is that the frame is not silent
        sil = classes.index("silence")
        c = np.where(cls == sil, 1.0 - post[:, sil], c)
    w = gaussian_window(window, sigma)
    c = np.convolve(np.pad(c, len(w) // 2, mode="edge"), w / w.sum(), mode="valid")
    return np.clip(c, 0.0, 1.0).astype(np.float32)


@dataclass(frozen=True)
class Evidence:
    """The confidence [shape=(L,)] and the prior distances [shape=(L, N)] of one utterance, and the
    prior's weight; :meth:`weigh` combines them with the acoustic ``S^d``.  ``silence`` [shape=(L,)], bool:
    the frames the phones say are silent (see :meth:`weigh`)."""

    confidence: np.ndarray
    prior_distances: np.ndarray
    weight: float
    silence: np.ndarray | None = None

    def weigh(self, Sd: np.ndarray) -> np.ndarray:
        """``S^d`` [shape=(L, N)] with the prior term (a new array; see the module notes).

        A state without relevant examples costs the row's worst acoustic cost plus one (median), so where the
        audio is trusted it comes after every state the ranked units support.  At a silent frame it costs the
        row's worst: which units were ranked for a silence says nothing about the mouth either, and with the
        margin the relevance alone (times a confidence of a few per cent) outweighed the prior's preference
        between states near the rest pose, so the prior did not decide the silence it is meant to decide."""
        finite = np.isfinite(Sd)
        if not finite.any():
            return Sd
        S = Sd / max(float(np.median(Sd[finite])), 1e-12)
        worst = np.where(finite, S, -np.inf).max(axis=1, keepdims=True)
        margin = 1.0 if self.silence is None else np.where(self.silence, 0.0, 1.0)[:, None]
        worst = np.where(np.isfinite(worst), worst, 1.0) + margin
        S = np.where(finite, S, worst)
        c = self.confidence[:, None]
        return (c * S + (1.0 - c) * self.weight * self.prior_distances).astype(np.float32)


def evidence(model, feats: np.ndarray, segments: Segments, *, config) -> Evidence | None:
    """The :class:`Evidence` of an utterance, or None when ``config.prior_weight`` is 0 or the front end
    gives no confidence."""
    if config.prior_weight <= 0:
        return None
    got = _posteriors_and_classes(model, feats, segments)  # once, for the confidence and the silences
    if got is None:
        return None
    post, classes, cls = got
    c = _confidence(post, classes, cls, config.window, config.window_sigma)
    silence = cls == classes.index("silence") if "silence" in classes else None
    k = model.positions.shape[1]
    prior = phonetic_prior(model, segments, len(feats))
    mu = np.asarray(model.states.means_[:, :k], np.float32)
    D = (prior ** 2).sum(1)[:, None] - 2.0 * prior @ mu.T + (mu ** 2).sum(1)[None, :]
    D = np.maximum(D, 0.0)
    D /= max(float(np.median(D)), 1e-12)
    return Evidence(confidence=c, prior_distances=D.astype(np.float32), weight=float(config.prior_weight),
                    silence=silence)
