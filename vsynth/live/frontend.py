"""The model's acoustic front end made causal (:class:`CausalFrontEnd`): audio in chunks -> the same
normalised features as :func:`vsynth.stages.features.mfcc`, each frame as soon as its audio is in.

MFCC frame ``i`` is centred on sample ``i / fps``; it is computed (with the model's
:class:`~vsynth.stages.features.FeatureConfig`, the same resampling, mel spectrogram, DCT, lifter and c0
handling) once the audio has reached half an analysis window past its centre (12.5 ms for the 25 ms
window: the FFT frame is longer, 1024 samples at 24 kHz, but the window weights its samples past that by
zero, so they need not have arrived), from a snippet with enough
left context that the result does not depend on how the stream was chunked.  The two utterance-wide
steps of the offline front end - the log-mel floor 80 dB below the utterance's peak and the
per-utterance cepstral mean (variance) normalisation - use running estimates over the frames so far.

With the articulatory front end (:mod:`vsynth.stages.frontend`) the log-mel frames get the running
mean of each band subtracted instead, and frame ``i``'s features wait for the network's look-ahead
(frame ``i + lookahead``'s log-mel; 1 frame, 17 ms, for the default bundled weights, 3 frames for
the ``articulatory`` ones of models built before 2026-12-24).
"""

from __future__ import annotations

import warnings

import librosa
import numpy as np

from vsynth.stages.features import feature_rate
from vsynth.stages.frontend import TOP_DB, log_mel, stack

__all__ = ["CausalFrontEnd", "TOP_DB"]


def _log_mel(y: np.ndarray, *, sr: int, fps: float, config, n_mels: int) -> np.ndarray:
    """The log-mel spectrogram [shape=(n, n_mels)] of :func:`vsynth.stages.features.features` without
    its utterance-relative floor (dB, ref 1)."""
    return log_mel(y, sr=sr, fps=fps, window_s=config.window_s, n_mels=n_mels, fmin=config.fmin, fmax=config.fmax,
                   floor=False)


class CausalFrontEnd:
    """Streamed audio -> the model's normalised features, frame by frame (see module doc).

    Parameters
    ----------
    model : Model
        Its :class:`~vsynth.stages.features.FeatureConfig` and normaliser are used.
    sr : int
        Sample rate of the pushed audio.
    """

    def __init__(self, model, *, sr: int):
        self.model, self.sr, self.fps = model, int(sr), float(model.fps)
        fcfg = model.config.features
        self._fcfg = fcfg
        target = feature_rate(self.fps)
        win = int(round(fcfg.window_s * target))
        n_fft = int(2 ** np.ceil(np.log2(win)))
        self.half_fft_s = n_fft / 2 / target
        # the window (win samples, centred in the n_fft frame as librosa pads it) ends this far past the
        # frame's centre; the frame's samples after it are weighted by zero
        self.half_window_s = ((n_fft - win) // 2 + win - n_fft // 2) / target
        # left context: whole frames, a multiple that maps to whole input samples, past half an FFT window
        g = next(m for m in range(1, 1000) if abs(m * self.sr / self.fps - round(m * self.sr / self.fps)) < 1e-9)
        need = int(np.ceil(self.half_fft_s * self.fps)) + 2
        self._context = int(np.ceil(need / g) * g)
        self._g = g
        self.audio = np.zeros(0, np.float32)
        self._peak = -np.inf  # running maximum of the log-mel spectrogram (dB)
        d_raw = fcfg.n_mfcc - int(fcfg.drop_c0)
        # running cepstral statistics (sum, sum of squares, frames)
        self._sum, self._sumsq, self._n_stat = np.zeros(fcfg.n_features), np.zeros(fcfg.n_features), 0
        self._raw = np.zeros((0, d_raw), np.float32)  # last raw cepstra (for deltas)
        self.features = np.zeros((0, model.mfcc.shape[1]), np.float32)
        # articulatory front end: the running-mean-normalised log-mel frames so far and their band sums
        self._am = fcfg.acoustic_model() if fcfg.kind == "articulatory" else None
        self._n_mels = self._am.n_mels if self._am else fcfg.n_mels
        self._Z = np.zeros((0, self._n_mels), np.float32)
        self._band_sum = np.zeros(self._Z.shape[1])
        self._offsets = self._am.offsets_at(self.fps) if self._am else np.zeros(1, np.int64)
        self.lookahead = int(max(self._offsets.max(), 0))

    @property
    def lookahead_s(self) -> float:
        """How long after a frame's centre (beyond half an analysis window) its features wait: the front
        end's look-ahead."""
        return self.lookahead / self.fps

    @property
    def received_s(self) -> float:
        return len(self.audio) / self.sr

    def ready_s(self, frame: int) -> float:
        """How much audio had arrived when feature frame ``frame`` became computable (at most all of it)."""
        return min(self.due_s(frame), self.received_s)

    def due_s(self, frame: int) -> float:
        """The audio feature frame ``frame`` waits for (s), whatever has arrived."""
        return (frame + self.lookahead) / self.fps + self.half_fft_s

    def push(self, chunk: np.ndarray, *, final: bool = False) -> np.ndarray:
        """Add audio ``chunk``; returns the feature frames [shape=(n, d)] that became computable
        (``final``: the stream ended, every remaining frame)."""
        self.audio = np.concatenate([self.audio, np.asarray(chunk, np.float32).ravel()])
        if self._am is not None:
            return self._push_articulatory(final)
        n_have = len(self.features)
        S = self._raw_log_mel(n_have, final)
        if len(S):
            self.features = np.concatenate([self.features, self._normalise(S)])
        return self.features[n_have:]

    def _raw_log_mel(self, n_have: int, final: bool) -> np.ndarray:
        """The log-mel frames after the first ``n_have`` that the audio so far allows (not floored)."""
        dur = self.received_s
        # frame i is computable once the audio reaches i/fps + half an analysis window
        n_ready = int(np.floor((dur - self.half_window_s) * self.fps + 1e-9)) + 1 if not final else \
            int(round(dur * self.fps))
        n_ready = max(n_ready, 0)
        if n_ready <= n_have:
            return np.zeros((0, self._n_mels), np.float32)
        a = max((n_have - self._context) // self._g * self._g, 0)
        s0 = int(round(a * self.sr / self.fps))
        n = n_ready - a
        s1 = min(len(self.audio), int(round((n_ready + self._context) * self.sr / self.fps)))
        with warnings.catch_warnings():  # the first snippets are shorter than an FFT window
            warnings.simplefilter("ignore", UserWarning)
            S = _log_mel(self.audio[s0:s1], sr=self.sr, fps=self.fps, config=self._fcfg, n_mels=self._n_mels)
        if len(S) < n:
            S = np.concatenate([S, np.repeat(S[-1:], n - len(S), axis=0)])
        return S[n_have - a:n]

    def _floor(self, S: np.ndarray) -> np.ndarray:
        """Log-mel frames floored at ``TOP_DB`` below the running peak (updated per frame)."""
        out = np.empty_like(S)
        for i, row in enumerate(S):
            self._peak = max(self._peak, float(row.max()))
            out[i] = np.maximum(row, self._peak - TOP_DB)
        return out

    def _push_articulatory(self, final: bool) -> np.ndarray:
        """The articulatory front end's frames that became computable (see the module notes)."""
        S = self._floor(self._raw_log_mel(len(self._Z), final))
        if len(S):
            k0 = len(self._Z)
            csum = self._band_sum + np.cumsum(S, axis=0, dtype=np.float64)
            Z = S - csum / (k0 + np.arange(1, len(S) + 1))[:, None]
            self._band_sum = csum[-1]
            self._Z = np.concatenate([self._Z, Z.astype(np.float32)])
        n_have = len(self.features)
        n_ready = len(self._Z) if final else max(len(self._Z) - self.lookahead, 0)
        if n_ready <= n_have:
            return self.features[n_have:]
        lo = max(n_have + int(self._offsets.min()), 0)
        hi = min(n_ready + self.lookahead, len(self._Z))
        # every index the frames need lies in [lo, hi); the clamping at frame 0 and (final) at the last
        # frame is the offline one
        X = stack(self._Z[lo:hi], self._offsets)[n_have - lo:n_ready - lo]
        arts, post = self._am.predict_stacked(X)
        feats = self.model.normaliser(np.hstack([arts, post]))
        self.features = np.concatenate([self.features, feats])
        return self.features[n_have:]

    def _normalise(self, S: np.ndarray) -> np.ndarray:
        """Log-mel frames [shape=(n, n_mels)] -> the model's normalised features, causally.

        The offline front end (:func:`vsynth.stages.features.mfcc`) floors the log-mel spectrogram at
        ``TOP_DB`` below its maximum over the whole utterance and subtracts the utterance's cepstral
        mean (``cmvn``).  Neither is known while streaming, so frame ``i`` uses the maximum and the
        mean (and deviation) of frames ``0 .. i`` instead - a function of the frames alone, so the
        result does not depend on how the stream was chunked.  This is the only inherent difference
        from the offline features: with the whole utterance's peak and mean the streamed state path
        equals the offline one (measured on the small virtual-speaker model)."""
        cfg = self._fcfg
        out = self._floor(S)
        m = librosa.feature.mfcc(S=out.T, n_mfcc=cfg.n_mfcc, lifter=cfg.lifter).T
        if cfg.drop_c0:
            m = m[:, 1:]
        if cfg.deltas:  # deltas want 4 future frames the stream does not wait for: over what has arrived
            hist = np.concatenate([self._raw, m])
            self._raw = hist[-8:]
            w = min(9, len(hist) if len(hist) % 2 else len(hist) - 1)
            d = librosa.feature.delta(hist.T, width=w, mode="nearest").T if w >= 3 else np.zeros_like(hist)
            m = np.hstack([m, d[-len(m):]])
        m = m.astype(np.float64)
        if cfg.cmvn != "none":
            k0 = self._n_stat
            csum = self._sum + np.cumsum(m, axis=0)
            csq = self._sumsq + np.cumsum(m * m, axis=0)
            cnt = k0 + np.arange(1, len(m) + 1)[:, None]
            mean = csum / cnt
            out_m = m - mean
            if cfg.cmvn == "meanvar":
                var = np.maximum(csq / cnt - mean * mean, 0.0)
                out_m = out_m / np.maximum(np.sqrt(var), 1e-6)
            self._sum, self._sumsq, self._n_stat = csum[-1], csq[-1], k0 + len(m)
            m = out_m
        return self.model.normaliser(m.astype(np.float32))
