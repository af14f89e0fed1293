"""Load, check and resample speech audio.

Everything that reads audio goes through :func:`load_audio`, so every caller gets the same
clear :class:`~vsynth.errors.AudioError` for a missing, empty, corrupt, non-finite or silent file.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from vsynth.errors import AudioError

__all__ = ["load_audio", "check_audio", "resample", "write_wav", "SILENCE_PEAK", "MAX_PEAK"]

SILENCE_PEAK = 1e-4  # peak amplitude below which a signal counts as silent
MAX_PEAK = 1e4  # peak amplitude above which a signal is refused (full scale is 1; 80 dB headroom)
MAX_SAMPLE_RATE = 1_000_000


def check_audio(y: np.ndarray, sr: int, *, path=None, min_duration: float = 0.05) -> np.ndarray:
    """Validate a mono signal and return it as float32.

    Raises
    ------
    AudioError
        If the sample rate is not a positive whole number, or the signal is empty, shorter than
        ``min_duration`` seconds, non-finite, silent, or so loud its energy overflows float32.
    """
    y = np.asarray(y)
    ok = isinstance(sr, (int, float, np.integer, np.floating)) and not isinstance(sr, bool)
    if not (ok and np.isfinite(sr) and float(sr).is_integer() and 1 <= sr <= MAX_SAMPLE_RATE):
        raise AudioError(f"sample rate {sr!r} is not a whole number of Hz in 1-{MAX_SAMPLE_RATE}", path=path)
    if y.dtype.kind not in "fiub":
        raise AudioError(f"expected real-valued samples, got dtype {y.dtype}", path=path)
    if y.ndim != 1:
        raise AudioError(f"expected mono audio of shape (n,), got shape {y.shape}", path=path)
    if y.size == 0:
        raise AudioError("the audio is empty (0 samples)", path=path)
    if not np.all(np.isfinite(y)):
        bad = int(np.flatnonzero(~np.isfinite(y))[0])
        raise AudioError(f"the audio holds non-finite samples (first at {bad / sr:.3f} s)", path=path)
    if y.size / sr < min_duration:
        raise AudioError(f"the audio is too short ({y.size / sr * 1000:.0f} ms; at least "
                         f"{min_duration * 1000:.0f} ms needed)", path=path)
    peak = float(np.max(np.abs(y)))
    if peak < SILENCE_PEAK:
        raise AudioError(f"the audio is silent (peak {peak:.1e})", path=path)
    y = y.astype(np.float32, copy=False)
    # finite energy after scaling: a float file scaled by 1e19 has finite samples whose squares
    # overflow float32 in the features
    if peak > MAX_PEAK or not np.isfinite(np.sum(np.square(y, dtype=np.float32), dtype=np.float32)):
        raise AudioError(f"the audio's amplitude (peak {peak:.3g}) is far outside -1..1; its energy is not "
                         "finite in 32-bit floats", path=path)
    return y


def resample(y: np.ndarray, *, orig_sr: int, target_sr: int) -> np.ndarray:
    """Resample with librosa's default high-quality resampler (soxr), float32.

    A finite mono signal goes to ``soxr.resample`` directly, with librosa's arithmetic and length
    (``ceil(n * target_sr / orig_sr)`` samples, cut or padded with zeros): the same bits as
    ``librosa.resample`` without its per-call checks (synthesis resamples every target)."""
    y = np.asarray(y, dtype=np.float32)
    if orig_sr == target_sr:
        return y
    if y.ndim == 1 and len(y) and np.isfinite(y).all():
        import soxr

        n = int(np.ceil(len(y) * (float(target_sr) / orig_sr)))
        out = np.asarray(soxr.resample(y, orig_sr, target_sr, quality="soxr_hq"), np.float32)
        if len(out) != n:
            out = out[:n] if len(out) > n else np.concatenate([out, np.zeros(n - len(out), np.float32)])
        return out
    import librosa

    return librosa.resample(y, orig_sr=orig_sr, target_sr=target_sr).astype(np.float32)


def load_audio(path: str | os.PathLike, *, sr: int | None = None, min_duration: float = 0.05) -> tuple[np.ndarray, int]:
    """Read an audio file (wav, flac, ogg, mp3, ...) as mono float32.

    Parameters
    ----------
    path : str or os.PathLike
    sr : int, optional
        Resample to this rate in Hz; ``None`` keeps the file's rate.
    min_duration : float
        Shortest acceptable duration in seconds.

    Returns
    -------
    y : np.ndarray [shape=(n,)], float32
    sr : int
    """
    from vsynth.io.read import open_regular

    path = Path(path)
    if not os.path.lexists(path):
        raise AudioError("the audio file does not exist", path=path)
    with open_regular(path, kind="audio", error=AudioError, what="an audio file") as f:
        size = os.fstat(f.fileno()).st_size
        if size == 0:
            raise AudioError("the audio file is empty (0 bytes)", path=path)
        # float32 samples are at most 4 x a plain PCM file; far more is a declared or compressed bomb
        y, file_sr = _decode(f, path, budget=min(100 * size, 4 * size + 1024 ** 3))
    y = y.mean(axis=1) if y.shape[1] > 1 else y[:, 0]
    y = check_audio(y, int(file_sr), path=path, min_duration=min_duration)
    if sr is not None and sr != file_sr:
        y = resample(y, orig_sr=int(file_sr), target_sr=int(sr))
        file_sr = sr
    return y, int(file_sr)


def _decode(f, path: Path, *, budget: int) -> tuple[np.ndarray, int]:
    """Samples [n, channels] and rate of an open audio file: libsndfile, else audioread (mp3, m4a...),
    their warnings folded into the one error; the declared size is checked before decoding."""
    import warnings

    import soundfile as sf

    from vsynth.checks.validate import LIMITS
    from vsynth.io.read import quiet_native_stderr

    with quiet_native_stderr():
        return _decode_quietly(f, path, budget=budget, sf=sf, warnings=warnings, limits=LIMITS)


def _decode_quietly(f, path: Path, *, budget: int, sf, warnings, limits) -> tuple[np.ndarray, int]:
    try:
        info = sf.info(f)
    except Exception as exc:  # soundfile raises LibsndfileError / RuntimeError / TypeError
        first = exc
    else:
        if not 1 <= info.channels <= limits["channels"][1]:
            raise AudioError(f"{info.channels} channels; at most {limits['channels'][1]} are read", path=path)
        if info.frames * info.channels * 4 > budget:
            raise AudioError(f"declares {info.frames} frames of {info.channels} channels, more than the file's "
                             f"size can hold", path=path)
        try:
            f.seek(0)
            return sf.read(f, dtype="float32", always_2d=True)
        except Exception as exc:
            first = exc
    with warnings.catch_warnings(record=True) as caught:  # librosa warns (audioread fallback) before failing
        warnings.simplefilter("always")
        try:  # mp3 and other formats libsndfile may not read: fall back to librosa/audioread
            import librosa

            y, file_sr = librosa.load(str(path), sr=None, mono=False)
            y = np.atleast_2d(y).T
        except Exception as exc:
            second = f"; {type(exc).__name__}" + (f": {str(exc)[:120]}" if str(exc) else "")
            why = getattr(first, "error_string", None) or str(first)
            raise AudioError(f"cannot read the audio ({why[:200]}{second})", path=path) from None
    del caught
    if y.size * 4 > budget:
        raise AudioError("decodes to more samples than the file's size can hold", path=path)
    return y, file_sr


def write_wav(path: str | os.PathLike, y: np.ndarray, sr: int) -> None:
    """Write 16-bit PCM wav atomically (temp file in the same directory, then rename)."""
    import io

    import soundfile as sf

    from vsynth.io.files import atomic_file

    buf = io.BytesIO()  # encoded in memory, so a full disk is a real OSError (not libsndfile's "System error")
    sf.write(buf, np.asarray(y, dtype=np.float32), int(sr), subtype="PCM_16", format="WAV")
    with atomic_file(path) as tmp:
        tmp.write_bytes(buf.getvalue())
