"""What synthesis precomputes once per model (:func:`prepare`), shared by offline and live synthesis."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vsynth.errors import ModelError
from vsynth.stages.contact import ContactModel
from vsynth.stages.mlpg import StatePrecisions
from vsynth.stages.ranking import candidate_frames
from vsynth.stages.viterbi import predecessors, windowed

__all__ = ["Prepared", "prepare", "articulated_means"]


@dataclass(frozen=True)
class Prepared:
    """Per-model precomputations for one window and MLPG coupling.

    Attributes
    ----------
    V : np.ndarray [shape=(n_frames, window * d)]
        The corpus's Gaussian-windowed features (eq. 2's example windows).
    preds : tuple
        The transition matrix's predecessor lists (CSR) for the accumulation.
    prec : StatePrecisions
        The states' MLPG precisions.
    mfcc64 : np.ndarray [shape=(n_frames, d)], float64
        The corpus features as the DTW kernels want them.
    mfcc_sq : np.ndarray [shape=(n_frames,)], float64
        Their squared norms (the DTW's local distances are one matrix product).
    contact : ContactModel
        The lip-contact model learnt from the corpus.
    closed_states : np.ndarray [shape=(N,)], bool
        States whose mean has the central inner-lip contour closed.
    model : Model
        The model these belong to (:meth:`candidates` reads its units).
    """

    V: np.ndarray
    preds: tuple
    prec: StatePrecisions
    mfcc64: np.ndarray
    mfcc_sq: np.ndarray
    contact: ContactModel
    closed_states: np.ndarray
    model: object = field(repr=False, compare=False)

    def candidates(self, phone: str) -> tuple[np.ndarray, tuple]:
        """Every unit of ``phone`` [shape=(c,)] and their frames for the DTW
        (:func:`vsynth.stages.ranking.candidate_frames`), gathered once per model and phone."""
        cache = self.model.__dict__.setdefault("_synthesis_cache", {}).setdefault("candidates", {})
        if phone not in cache:
            units = self.model.units
            cand = units.of_phone(phone)
            cache[phone] = (cand, candidate_frames(self.mfcc64, units.start[cand], units.stop[cand],
                                                   squared_norms=self.mfcc_sq))
        return cache[phone]


    def transition_weights(self, config) -> np.ndarray:
        """How the state posteriors weigh each step for ``config`` [shape=(N, N)], float64, once per model and
        smoothing: the transition probabilities (:func:`vsynth.stages.states.transition_probabilities` of the
        corpus's state labels), or for ``transitions='binary'`` ``T`` itself (1 for every allowed step)."""
        c = self.model.__dict__.setdefault("_synthesis_cache", {}).setdefault("transitions", {})
        st = self.model.states
        if config.transitions == "binary":
            if "binary" not in c:
                c["binary"] = np.asarray(st.transitions_, np.float64)
            return c["binary"]
        a = float(config.transition_smoothing)
        if a not in c:
            from vsynth.stages.states import transition_probabilities

            c[a] = transition_probabilities(st.labels_, self.model.offsets, st.transitions_, smoothing=a)
        return c[a]

    def phones_available(self) -> frozenset:
        """The phones the model has units of, once per model (a phone it lacks stands in by
        :func:`vsynth.phones.fallback_phone`, which remembers its answers)."""
        c = self.model.__dict__.setdefault("_synthesis_cache", {})
        if "phones_available" not in c:
            c["phones_available"] = frozenset(np.unique(self.model.units.phone).tolist())
        return c["phones_available"]

    def context_codes(self, distance: int) -> tuple[tuple[np.ndarray, ...], dict]:
        """Each unit's neighbour phones ``distance`` away, left and right, and their visual classes
        (:meth:`~vsynth.stages.units.UnitDatabase.neighbours`, ``neighbour_visemes``) as integer codes
        [shape=(u,)] each, and the code of each name (one vocabulary for the four), once per model: the context
        cost compares codes, not strings."""
        c = self.model.__dict__.setdefault("_synthesis_cache", {}).setdefault("context_codes", {})
        if distance not in c:
            units = self.model.units
            arrays = (*units.neighbours(distance), *units.neighbour_visemes(distance))
            names, inv = np.unique(np.concatenate([np.asarray(a, str) for a in arrays]), return_inverse=True)
            codes = np.split(inv.reshape(-1).astype(np.int64), np.cumsum([len(a) for a in arrays])[:-1])
            c[distance] = (tuple(codes), {str(n): k for k, n in enumerate(names)})
        return c[distance]


def articulated_means(model, gain: float) -> np.ndarray:
    """The state means MLPG targets [shape=(N, 2k)]: each position's deviation from the rest pose (the corpus's
    mean shape at its silences, the phonetic prior's rest; the corpus mean when it has none) and each velocity
    times ``gain`` (1: the state means themselves).

    Clustering shrinks the means towards the centre of the shape space and MLPG smooths them further: on the
    validation split even the true state sequence opens the lips with 0.85 of the truth's standard deviation, the
    hybrid with 0.69-0.78 (``scripts/choose_posterior.py``, docs/evaluation.md).  A gain above 1 articulates away
    from rest, so a closed mouth at rest stays where it is and open vowels open further."""
    means = np.asarray(model.states.means_)
    if gain == 1.0:
        return means
    from vsynth.synthesis.prior import phone_means

    k = model.positions.shape[1]
    rest = phone_means(model).get("sil")
    rest = np.asarray(model.positions, np.float64).mean(0) if rest is None else np.asarray(rest, np.float64)
    out = np.array(means, np.float64)
    out[:, :k] = rest + gain * (out[:, :k] - rest)
    out[:, k:] *= gain
    return out.astype(means.dtype)


def prepare(model, config) -> Prepared:
    """The precomputations for ``model`` and ``config`` (cached on the model: computed once)."""
    c = model.__dict__.setdefault("_synthesis_cache", {})
    key = ("win", config.window, config.window_sigma)
    if key not in c:
        c[key] = windowed(model.mfcc, model.offsets, width=config.window, sigma=config.window_sigma)
    if "preds" not in c:
        c["preds"] = predecessors(model.states.transitions_)
    if "mfcc64" not in c:
        c["mfcc64"] = np.ascontiguousarray(model.mfcc, np.float64)  # DTW kernels work in float64
        c["mfcc_sq"] = np.einsum("ij,ij->i", c["mfcc64"], c["mfcc64"])
    pkey = ("prec", config.coupled_dims, config.articulation_gain)
    if pkey not in c:
        try:
            c[pkey] = StatePrecisions(articulated_means(model, config.articulation_gain), model.states.covariances_,
                                      config.coupled_dims)
        except np.linalg.LinAlgError as exc:
            raise ModelError(f"the model's state covariances are singular ({exc})",
                             path=model.meta.get("path")) from None
    if "contact" not in c:
        c["contact"] = ContactModel.from_model(model)
        k = model.positions.shape[1]
        c["closed_states"] = c["contact"].closed(model.states.means_[:, :k])
    return Prepared(V=c[key], preds=c["preds"], prec=c[pkey], mfcc64=c["mfcc64"], mfcc_sq=c["mfcc_sq"],
                    contact=c["contact"], closed_states=c["closed_states"], model=model)
