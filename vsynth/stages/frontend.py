"""A speaker-independent acoustic front end: audio -> articulatory and visual-phonetic quantities.

The paper ranks units and fills ``S^d`` with MFCC distances between the target and the corpus, which
compares whoever speaks the target with whoever spoke the corpus.  This front end maps the audio of
*any* voice to quantities that mean the same whoever speaks: the eight articulators of the virtual
speaker (jaw, lip opening, closure, rounding, spreading, labiodental tuck, upper-lip raise, tongue
tip; standardised) and the posterior of each visual phone class (viseme: bilabial, open, rounded, ...).
A small multilayer perceptron does it, trained on hours of the virtual speaker in many voices, with
channel augmentation (``scripts/train_frontend.py``; the weights are a resource,
``resources/frontend/articulatory_g4.npz`` by default, plain arrays with their provenance in ``resources/README.md``).
Inference is numpy only.

Input: the log-mel spectrogram at the mesh frame rate (the same analysis as the MFCC front end: 25 ms
window, 40 bands, floored 80 dB below the utterance's peak), each band's mean over the utterance
subtracted (so level and a fixed channel colouring cancel), stacked over the frame offsets the model
was trained with (a few frames of look-ahead only, so live mode can compute it causally:
:class:`vsynth.live.frontend.CausalFrontEnd`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vsynth.errors import ModelError, ParameterError
from vsynth.io.audio import resample
from vsynth.threads import one_blas_thread

__all__ = ["AcousticModel", "load_acoustic_model", "log_mel", "power_spectrogram", "stack", "feature_rate", "BUNDLED",
           "BUILT_WITH", "DEFAULT_FRONTEND", "DEFAULT_RESOURCE", "TOP_DB"]

TOP_DB = 80.0
"""The log-mel floor below the utterance's peak (librosa's ``power_to_db`` default, as the MFCCs use)."""
BUNDLED = {"articulatory_1f": "frontend/articulatory_1f.npz", "articulatory": "frontend/articulatory.npz",
           "articulatory_g4": "frontend/articulatory_g4.npz"}
"""The bundled front ends by name: ``articulatory_g4`` (the default since 2026-12-24 evening: one frame, 17 ms, of
look-ahead, trained on generator-4 articulation: 3000 utterances in the 17 voices of ``--voices more``, 256-256,
half of them normalised with live mode's running mean), ``articulatory_1f`` (one frame of look-ahead; the default
before) and ``articulatory`` (three frames, 50 ms: the default before that, and what ``""`` names - a model built
then recorded ``frontend=""`` and keeps its front end), both trained on generator-3 articulation (700 utterances,
128-128).  All by ``scripts/train_frontend.py``, seed 0; provenance in ``resources/README.md``, validation in
``docs/evaluation.md``."""
BUILT_WITH = {"articulatory_1f": "43f176d013d37540", "articulatory": "64ecaf55b485d03b", "": "64ecaf55b485d03b"}
"""The digest of the weights a model was built with when it recorded none (models built before 2026-12-24
evening).  ``load_model`` refuses a model whose front end has been retrained since (its corpus features would not
match the target's)."""
DEFAULT_FRONTEND = "articulatory_g4"
DEFAULT_RESOURCE = BUNDLED[DEFAULT_FRONTEND]


def feature_rate(fps: float, *, preferred: tuple[int, ...] = (16000, 24000, 48000, 22050, 44100)) -> int:
    """The audio rate MFCCs are computed at: the first preferred rate divisible by ``fps``."""
    for sr in preferred:
        if abs(sr / fps - round(sr / fps)) < 1e-9:
            return sr
    sr = int(round(fps)) * int(np.ceil(16000 / round(fps)))
    if abs(sr / fps - round(sr / fps)) > 1e-9:
        raise ParameterError(f"fps={fps} must be a whole number of frames per second for MFCC framing")
    return sr


@functools.lru_cache(maxsize=16)
def _mel_basis(sr: int, n_fft: int, n_mels: int, fmin: float, fmax: float) -> np.ndarray:
    """``librosa.filters.mel(sr=sr, n_fft=n_fft, n_mels=n_mels, fmin=fmin, fmax=fmax)`` [shape=(n_mels, 1 +
    n_fft // 2)], float32, to the bit (read-only: it is shared).

    librosa's arithmetic (Slaney's mel scale and area normalisation) without importing ``librosa.filters``:
    that import loads librosa's numba ufuncs, 1.4-1.8 s in a fresh process, which every Dask worker's first row
    and every ``vsynth synth`` paid for this 40 x 257 table (``tests/engine/test_frontend.py`` holds it to
    librosa's bits)."""
    fftfreqs = np.fft.rfftfreq(n=n_fft, d=1.0 / sr)
    mel_f = _mel_to_hz(np.linspace(_hz_to_mel(fmin), _hz_to_mel(fmax), n_mels + 2))
    fdiff = np.diff(mel_f)
    ramps = np.subtract.outer(mel_f, fftfreqs)
    weights = np.zeros((n_mels, 1 + n_fft // 2), dtype=np.float32)
    for i in range(n_mels):
        weights[i] = np.maximum(0, np.minimum(-ramps[i] / fdiff[i], ramps[i + 2] / fdiff[i + 1]))
    weights *= (2.0 / (mel_f[2:n_mels + 2] - mel_f[:n_mels]))[:, np.newaxis]
    weights.setflags(write=False)
    return weights


# Slaney's mel scale, as librosa has it: linear below 1 kHz (200 / 3 Hz a mel), logarithmic above
_F_SP, _MIN_LOG_HZ, _LOGSTEP = 200.0 / 3, 1000.0, np.log(6.4) / 27.0
_MIN_LOG_MEL = _MIN_LOG_HZ / _F_SP


def _hz_to_mel(f: float) -> float:
    """``librosa.hz_to_mel(f)`` of a scalar (Slaney)."""
    return _MIN_LOG_MEL + np.log(f / _MIN_LOG_HZ) / _LOGSTEP if f >= _MIN_LOG_HZ else f / _F_SP


def _mel_to_hz(mels: np.ndarray) -> np.ndarray:
    """``librosa.mel_to_hz(mels)`` of an array (Slaney)."""
    freqs = _F_SP * mels
    log_t = mels >= _MIN_LOG_MEL
    freqs[log_t] = _MIN_LOG_HZ * np.exp(_LOGSTEP * (mels[log_t] - _MIN_LOG_MEL))
    return freqs


def power_spectrogram(y: np.ndarray, *, n_fft: int, hop: int, win: int) -> np.ndarray:
    """``np.abs(librosa.stft(y, n_fft=n_fft, hop_length=hop, win_length=win, center=True)) ** 2`` for float32
    ``y`` [shape=(1 + n_fft // 2, n)], float32, to the bit, without librosa's per-call work.

    The same arithmetic: frame ``i`` is ``y`` padded with ``n_fft // 2`` zeros either side, samples
    ``i * hop ..``; the float64 window times the float32 samples in float64, a float64 real FFT down each
    column (the layout librosa transforms, so pocketfft takes the same vectorised path), rounded to complex64,
    its magnitude squared in float32."""
    import scipy.fft

    y = np.asarray(y, np.float32)
    window = _analysis_window(n_fft, win)
    half = n_fft // 2
    yp = np.zeros(len(y) + 2 * half, np.float32)
    yp[half:half + len(y)] = y
    n = 1 + (len(yp) - n_fft) // hop
    frames = np.lib.stride_tricks.as_strided(yp, (n_fft, n), (yp.itemsize, hop * yp.itemsize), writeable=False)
    X = scipy.fft.rfft(window * frames, axis=0).astype(np.complex64)
    return np.abs(X) ** 2.0


@functools.lru_cache(maxsize=16)
def _analysis_window(n_fft: int, win: int) -> np.ndarray:
    """librosa's ``hann`` STFT window, ``win`` samples centred in ``n_fft``, float64, as a column (read-only).

    ``librosa.util.pad_center(librosa.filters.get_window("hann", win, fftbins=True), size=n_fft)``, to the bit,
    by scipy's arithmetic for the periodic Hann window (``scipy.signal.windows.general_cosine``) without its
    import (0.7 s) or librosa's (see :func:`_mel_basis`)."""
    if win <= 1:
        w = np.ones(win)
    else:
        fac = np.linspace(-np.pi, np.pi, win + 1, dtype=np.float64)
        w = np.zeros(win + 1, dtype=np.float64)
        for k, a in enumerate((0.5, 0.5)):
            w += np.float64(a) * np.cos(k * fac)
        w = w[:-1]
    lpad = (n_fft - win) // 2
    window = np.pad(w, (lpad, n_fft - win - lpad))[:, None]
    window.setflags(write=False)
    return window


def log_mel(y: np.ndarray, *, sr: int, fps: float, window_s: float = 0.025, n_mels: int = 40, fmin: float = 60.0,
            fmax: float = 7600.0, floor: bool = True) -> np.ndarray:
    """The log-mel spectrogram [shape=(n, n_mels)] in dB (ref 1), frame ``i`` centred on ``i / fps``.

    ``floor``: clip at :data:`TOP_DB` below the utterance's peak (live mode floors with a running peak).
    """
    target = feature_rate(fps)
    y = resample(y, orig_sr=sr, target_sr=target)
    hop = int(round(target / fps))
    win = int(round(window_s * target))
    n_fft = int(2 ** np.ceil(np.log2(win)))
    # librosa.feature.melspectrogram's computation (see power_spectrogram), the filterbank built once per setting
    S = power_spectrogram(y, n_fft=n_fft, hop=hop, win=win)
    S = _mel_basis(target, n_fft, n_mels, fmin, min(fmax, target / 2)) @ S  # the BLAS call of librosa's einsum
    db = 10.0 * np.log10(np.maximum(1e-10, S.T))  # librosa.power_to_db(S, top_db=None): amin 1e-10, ref 1
    if floor:
        db = np.maximum(db, db.max() - TOP_DB)
    return db.astype(np.float32)


def stack(Z: np.ndarray, offsets) -> np.ndarray:
    """Frames [shape=(n, d)] stacked at ``offsets`` (edges repeated) -> [shape=(n, len(offsets) * d)]."""
    n = len(Z)
    idx = np.clip(np.arange(n)[:, None] + np.asarray(offsets)[None, :], 0, max(n - 1, 0))
    return Z[idx].reshape(n, -1)


@dataclass(frozen=True)
class AcousticModel:
    """The front end's perceptron (see the module notes).

    Attributes
    ----------
    weights, biases : tuple of np.ndarray
        Layer ``k`` maps ``h`` to ``relu(h @ weights[k] + biases[k])`` (the last layer is linear).
    input_mean, input_std : np.ndarray [shape=(len(offsets) * n_mels,)]
    offsets : np.ndarray [shape=(w,)], int
        Frame offsets of the stacked input (the largest is the look-ahead in frames at ``fps``).
    fps : float
        The frame rate it was trained at (offsets are converted for another rate).
    articulators : tuple of str
        Names of the first outputs (standardised articulator values).
    classes : tuple of str
        Names of the remaining outputs (viseme classes; their softmax is the posterior).
    meta : dict
        Provenance: training voices, held-out voices, hours, seed, validation figures.
    digest : str
        A hash of the weights file (model caches are keyed by it).
    """

    weights: tuple
    biases: tuple
    input_mean: np.ndarray
    input_std: np.ndarray
    offsets: np.ndarray
    fps: float
    n_mels: int
    articulators: tuple
    classes: tuple
    meta: dict
    digest: str = ""

    @property
    def _w64(self) -> tuple:
        w = self.__dict__.get("_weights64")
        if w is None:
            w = tuple(np.asarray(W, np.float64) for W in self.weights)
            object.__setattr__(self, "_weights64", w)
        return w

    @property
    def n_outputs(self) -> int:
        return len(self.articulators) + len(self.classes)

    def offsets_at(self, fps: float) -> np.ndarray:
        """The input offsets in frames at ``fps``."""
        return np.round(self.offsets * (fps / self.fps)).astype(np.int64)

    @property
    def lookahead_s(self) -> float:
        return float(max(self.offsets.max(), 0)) / self.fps

    @property
    def _folded32(self) -> tuple:
        """The layers in float32 with the input standardisation folded into the first:
        ``((x - mean) / std) @ W0 + b0 = x @ (W0 / std) + (b0 - (mean / std) @ W0)`` (formed in float64)."""
        f = self.__dict__.get("_f32")
        if f is None:
            W0, std = np.asarray(self.weights[0], np.float64), np.asarray(self.input_std, np.float64)
            b0 = np.asarray(self.biases[0], np.float64) - (np.asarray(self.input_mean, np.float64) / std) @ W0
            f = (tuple(np.ascontiguousarray(W, np.float32) for W in ((W0 / std[:, None]), *self.weights[1:])),
                 tuple(np.asarray(b, np.float32) for b in (b0, *self.biases[1:])))
            object.__setattr__(self, "_f32", f)
        return f

    def predict(self, db: np.ndarray, *, fps: float, mean: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Articulators [shape=(n, a)] and class posteriors [shape=(n, c)] of log-mel frames ``db``
        [shape=(n, n_mels)]; ``mean`` replaces the utterance mean per band (live mode's running mean).

        A whole utterance at once (model building, synthesis): in float32, with the standardisation folded
        into the first layer, 2.2 x faster than :meth:`predict_stacked`'s float64 and within 1e-5 of it
        (``tests/engine/test_frontend.py``), so row results may depend on the rows around them by float32
        rounding; live mode, which needs them not to, calls :meth:`predict_stacked`."""
        Z = db - (db.mean(axis=0) if mean is None else mean)
        return self._forward(stack(np.asarray(Z, np.float32), self.offsets_at(fps)), *self._folded32)

    def _forward(self, h: np.ndarray, weights, biases) -> tuple[np.ndarray, np.ndarray]:
        """The layers (ReLU between them) on inputs ``h`` [shape=(n, n_inputs)], on one BLAS thread, then
        articulators and class posteriors (softmax), float32."""
        with one_blas_thread():
            for k, (W, b) in enumerate(zip(weights, biases)):
                h = h @ W
                h += b
                if k < len(weights) - 1:
                    np.maximum(h, 0.0, out=h)
        a = len(self.articulators)
        logits = h[:, a:]
        p = np.exp(logits - logits.max(axis=1, keepdims=True))
        return h[:, :a].astype(np.float32), (p / p.sum(axis=1, keepdims=True)).astype(np.float32)

    def predict_stacked(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`predict` from already normalised and stacked inputs [shape=(n, len(offsets) * n_mels)].

        In float64 (:meth:`predict` is float32): a row's result then does not depend (to float32 precision) on
        how many rows come with it, so live mode's features do not depend on the chunking.  On one BLAS thread:
        these products are small, and threads only contend for the cores (3.7 x faster under load,
        ``docs/benchmarks.md``)."""
        return self._forward((np.asarray(X, np.float64) - self.input_mean) / self.input_std, self._w64, self.biases)

    def save(self, path) -> None:
        """Write the weights (plain float32 arrays) and the provenance (a JSON header) to ``path``."""
        from vsynth.io.npfiles import save_npz

        arrays = {f"W{k}": W for k, W in enumerate(self.weights)} | {f"b{k}": b for k, b in enumerate(self.biases)}
        header = {**self.meta, "fps": self.fps, "n_mels": self.n_mels, "articulators": list(self.articulators),
                  "classes": list(self.classes), "n_layers": len(self.weights)}
        save_npz(path, header, {"input_mean": self.input_mean, "input_std": self.input_std, "offsets": self.offsets,
                                **{k: np.asarray(v, np.float32) for k, v in arrays.items()}})


def _check(name: str, a: np.ndarray, shape: tuple, path) -> np.ndarray:
    if a.dtype.kind != "f" or a.shape != shape or not np.isfinite(a).all():
        raise ModelError(f"front-end array {name} has shape {a.shape} and dtype {a.dtype} (want finite floats of "
                         f"shape {shape})", path=path)
    return a.astype(np.float32)


def load_acoustic_model(path: str | None = None) -> AcousticModel:
    """The front end's weights, every array checked: ``path`` a weights file or the name of a bundled one
    (:data:`BUNDLED`; ``""`` is ``articulatory``, as models built before 2026-12-24 recorded it), default
    :data:`DEFAULT_FRONTEND`.  Loaded once per file."""
    from vsynth.resources import resource_path

    name = DEFAULT_FRONTEND if path is None else (path or "articulatory")
    return _load(str(resource_path(BUNDLED[name])) if name in BUNDLED else str(name))


@functools.lru_cache(maxsize=4)
def _load(path: str) -> AcousticModel:
    import hashlib
    import io

    from vsynth.io.read import loads_json, read_bytes

    p = Path(path)
    try:
        raw = read_bytes(p, kind="model", error=ModelError, what="front-end weights")
        digest = hashlib.blake2b(raw, digest_size=8).hexdigest()
        with np.load(io.BytesIO(raw), allow_pickle=False) as z:
            d = {k: z[k] for k in z.files}
        meta = loads_json(str(d.pop("header")), path=str(p), error=ModelError, what="front-end header")
        n_layers, n_mels = int(meta.pop("n_layers")), int(meta.pop("n_mels"))
        arts, classes, fps = tuple(meta.pop("articulators")), tuple(meta.pop("classes")), float(meta.pop("fps"))
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise ModelError(f"cannot read the acoustic front end ({exc})", path=str(p)) from None
    offsets = np.asarray(d["offsets"])
    if offsets.dtype.kind not in "iu" or offsets.ndim != 1 or not len(offsets) or np.abs(offsets).max() > 100:
        raise ModelError("front-end offsets must be a short list of whole frames", path=str(p))
    n_in = len(offsets) * n_mels
    weights, biases, width = [], [], n_in
    for k in range(n_layers):
        W = d.get(f"W{k}")
        if W is None or W.ndim != 2:
            raise ModelError(f"front-end layer {k} is missing", path=str(p))
        out = len(arts) + len(classes) if k == n_layers - 1 else W.shape[1]
        weights.append(_check(f"W{k}", W, (width, out), p))
        biases.append(_check(f"b{k}", d.get(f"b{k}", np.zeros(0)), (out,), p))
        width = out
    std = _check("input_std", d["input_std"], (n_in,), p)
    if (std <= 0).any():
        raise ModelError("front-end input_std must be positive", path=str(p))
    return AcousticModel(weights=tuple(weights), biases=tuple(biases),
                         input_mean=_check("input_mean", d["input_mean"], (n_in,), p), input_std=std,
                         offsets=offsets.astype(np.int64), fps=fps, n_mels=n_mels, articulators=arts,
                         classes=classes, meta=meta, digest=digest)
