"""Audio features at the mesh frame rate (method §4, step 1).

One function, :func:`features`, is used by model building, synthesis, evaluation and the app, with
the :class:`FeatureConfig` stored in the model, so all of them see the same front end.  Two kinds:
``articulatory`` (the default: the speaker-independent front end of :mod:`vsynth.stages.frontend`,
articulators and viseme posteriors predicted from the audio by a network trained on many voices) and
``mfcc`` (the paper's, :func:`mfcc`).  Besides plain MFCCs the latter offers what makes them survive
a new voice and a new microphone better:
per-utterance cepstral mean (and variance) normalisation, dropping c0 (the level), liftering
and deltas (the choice is measured in ``docs/evaluation.md``, section "Front end").  Audio is
resampled to a rate divisible by the frame rate, so the hop is a whole number of samples and
MFCC frame ``i`` is centred on mesh frame ``i`` (time ``i / fps``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from vsynth.errors import ParameterError
from vsynth.io.audio import resample
from vsynth.stages.frontend import feature_rate, load_acoustic_model, log_mel

__all__ = ["FeatureConfig", "CMVN_MODES", "KINDS", "cmvn", "feature_rate", "features", "mfcc", "Normaliser",
           "class_posteriors"]


CMVN_MODES = ("none", "mean", "meanvar")
KINDS = ("articulatory", "mfcc")

LEGACY = {"cmvn": "none", "drop_c0": False, "lifter": 0, "kind": "mfcc", "frontend": ""}
"""Values of options a model saved before they existed was built with."""


@dataclass(frozen=True)
class FeatureConfig:
    """Front end settings (stored in the model).

    Attributes
    ----------
    kind : {'articulatory', 'mfcc'}
        ``articulatory``: the speaker-independent front end (:mod:`vsynth.stages.frontend`); the
        MFCC options below then do not apply.  ``mfcc``: the paper's MFCCs.
    frontend : str
        The articulatory front end: a bundled one by name (:data:`vsynth.stages.frontend.BUNDLED`:
        ``articulatory_g4``, the default, with one frame of look-ahead, trained on generator-4 articulation;
        ``articulatory_1f``, the default before, the same look-ahead on generator 3; ``articulatory``, or ``""`` as
        models built before 2026-12-24 recorded it, with three) or a weights file (``.npz``).
    n_mfcc : int
        Cepstral coefficients computed (13 by default, c0 included).
    deltas : bool
        Append first-order deltas.
    n_mels : int
    window_s : float
        Analysis window in seconds (25 ms).
    fmin, fmax : float
        Mel filterbank range in Hz.
    cmvn : {'none', 'mean', 'meanvar'}
        Per-utterance cepstral normalisation: subtract each coefficient's mean over the
        utterance (``mean``), and also divide by its standard deviation (``meanvar``).
    drop_c0 : bool
        Leave out c0 (the log energy: level, microphone gain and distance).
    lifter : int
        Sinusoidal liftering of the cepstrum (librosa's ``lifter``); 0 is none.
    """

    n_mfcc: int = 13
    deltas: bool = False
    n_mels: int = 40
    window_s: float = 0.025
    fmin: float = 60.0
    fmax: float = 7600.0
    cmvn: str = "mean"
    drop_c0: bool = False
    lifter: int = 0
    kind: str = "articulatory"
    frontend: str = "articulatory_g4"

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ParameterError(f"kind={self.kind!r} must be one of {', '.join(KINDS)}")
        from vsynth.checks.validate import bounded_float, bounded_int

        for name in ("deltas", "drop_c0"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ParameterError(f"{name}={getattr(self, name)!r} must be true or false")
        bounded_int(self.n_mfcc, "n_mfcc", lo=1, hi=40)
        bounded_int(self.n_mels, "n_mels", lo=max(int(self.n_mfcc), 1), hi=256)  # at least one band per coefficient
        bounded_int(self.lifter, "lifter", lo=0, hi=100)
        bounded_float(self.window_s, "window_s", lo=0.005, hi=0.1)
        bounded_float(self.fmin, "fmin", lo=0.0, hi=7999.0)  # below half the lowest feature rate (16 kHz)
        bounded_float(self.fmax, "fmax", lo=float(self.fmin), hi=1e6, lo_open=True)
        if not 1 <= self.n_mfcc <= 40:
            raise ParameterError(f"n_mfcc={self.n_mfcc} is outside the allowed range 1-40")
        if self.drop_c0 and self.n_mfcc < 2:
            raise ParameterError("drop_c0 needs n_mfcc of at least 2")
        if not 0.005 <= self.window_s <= 0.1:
            raise ParameterError(f"window_s={self.window_s} is outside the allowed range 0.005-0.1 s")
        if self.cmvn not in CMVN_MODES:
            raise ParameterError(f"cmvn={self.cmvn!r} must be one of {', '.join(CMVN_MODES)}")
        if not 0 <= self.lifter <= 100:
            raise ParameterError(f"lifter={self.lifter} is outside the allowed range 0-100")

    @property
    def n_features(self) -> int:
        if self.kind == "articulatory":
            return self.acoustic_model().n_outputs
        return (self.n_mfcc - int(self.drop_c0)) * (2 if self.deltas else 1)

    def acoustic_model(self):
        """The articulatory front end's :class:`~vsynth.stages.frontend.AcousticModel` (loaded once)."""
        return load_acoustic_model(self.frontend)

    @classmethod
    def paper(cls, **params) -> FeatureConfig:
        """The paper's MFCC front end with plain MFCCs; ``params`` override fields."""
        return cls(**{"kind": "mfcc", **params})

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> FeatureConfig:
        """The config saved in a model; options it predates take their :data:`LEGACY` values."""
        return cls(**{**LEGACY, **dict(d)})


def features(y: np.ndarray, *, sr: int, fps: float, n_frames: int | None = None,
             config: FeatureConfig = FeatureConfig()) -> np.ndarray:
    """The front end's features at the mesh frame rate [shape=(n_frames, config.n_features)], float32.

    ``articulatory``: the predicted articulators (standardised) then the viseme posteriors
    (:func:`class_posteriors` reads them back); ``mfcc``: :func:`mfcc`.
    """
    if config.kind == "mfcc":
        return mfcc(y, sr=sr, fps=fps, n_frames=n_frames, config=config)
    am = config.acoustic_model()
    db = log_mel(y, sr=sr, fps=fps, window_s=config.window_s, n_mels=am.n_mels, fmin=config.fmin, fmax=config.fmax)
    arts, post = am.predict(db, fps=fps)
    return _fit_frames(np.hstack([arts, post]).astype(np.float32), n_frames)


def class_posteriors(feats: np.ndarray, config: FeatureConfig) -> np.ndarray | None:
    """The viseme posteriors [shape=(n, c)] inside raw :func:`features` (None for MFCCs)."""
    if config.kind != "articulatory":
        return None
    am = config.acoustic_model()
    return np.clip(feats[:, len(am.articulators):], 0.0, 1.0)


def _fit_frames(m: np.ndarray, n_frames: int | None) -> np.ndarray:
    """``m`` cut, or padded by repeating its last frame, to ``n_frames``."""
    if n_frames is None:
        return m
    if len(m) >= n_frames:
        return m[:n_frames]
    return np.concatenate([m, np.repeat(m[-1:], n_frames - len(m), axis=0)])


def mfcc(y: np.ndarray, *, sr: int, fps: float, n_frames: int | None = None,
         config: FeatureConfig = FeatureConfig(kind="mfcc")) -> np.ndarray:
    """MFCCs at the mesh frame rate.

    Parameters
    ----------
    y : np.ndarray [shape=(n,)]
        Mono audio.
    sr : int
        Its sample rate in Hz (resampled internally to :func:`feature_rate`).
    fps : float
        Mesh frame rate; one MFCC frame per mesh frame.
    n_frames : int, optional
        Pad (edge) or trim to exactly this many frames.
    config : FeatureConfig

    Returns
    -------
    np.ndarray [shape=(n_frames, config.n_features)], float32
    """
    import librosa

    target = feature_rate(fps)
    y = resample(y, orig_sr=sr, target_sr=target)
    hop = int(round(target / fps))
    win = int(round(config.window_s * target))
    n_fft = int(2 ** np.ceil(np.log2(win)))
    m = librosa.feature.mfcc(y=y, sr=target, n_mfcc=config.n_mfcc, n_fft=n_fft, hop_length=hop, win_length=win,
                             n_mels=config.n_mels, fmin=config.fmin, fmax=min(config.fmax, target / 2), center=True,
                             lifter=config.lifter)
    if config.drop_c0:
        m = m[1:]
    if config.deltas:
        n = m.shape[1]
        width = min(9, n if n % 2 else n - 1)
        d = librosa.feature.delta(m, width=width, mode="nearest") if width >= 3 else np.zeros_like(m)
        m = np.vstack([m, d])
    m = m.T
    if config.cmvn != "none":
        m = cmvn(m, variance=config.cmvn == "meanvar")
    return _fit_frames(m.astype(np.float32), n_frames)


def cmvn(features: np.ndarray, *, variance: bool = True) -> np.ndarray:
    """Per-utterance cepstral mean (and variance) normalisation of ``features`` [shape=(T, d)]."""
    out = features - features.mean(axis=0)
    if variance:
        out = out / np.maximum(features.std(axis=0), 1e-6)
    return out


@dataclass
class Normaliser:
    """Per-coefficient mean / standard deviation normalisation fitted on the corpus."""

    mean: np.ndarray
    std: np.ndarray

    @classmethod
    def fit(cls, features: np.ndarray) -> Normaliser:
        mean = features.mean(axis=0)
        std = features.std(axis=0)
        return cls(mean.astype(np.float32), np.maximum(std, 1e-6).astype(np.float32))

    def __call__(self, features: np.ndarray) -> np.ndarray:
        return ((features - self.mean) / self.std).astype(np.float32)
