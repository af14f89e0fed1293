"""The speaker-independent acoustic front end: its weights file, its features, its causal twin, its trainer."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from vsynth.errors import ModelError
from vsynth.stages.features import FeatureConfig, class_posteriors, features
from vsynth.stages.frontend import AcousticModel, load_acoustic_model, log_mel, stack

ROOT = Path(__file__).resolve().parents[2]


def _speech():
    from vsynth.speaker.generate import speak_audio

    (audio, seg, _, _), = speak_audio(["Maybe the baby sees a map."], rngs=[np.random.default_rng(3)],
                                      mix=("flite:awb",))
    return audio, 22050, seg


def test_bundled_weights_load_with_their_provenance():
    am = load_acoustic_model()
    assert am.articulators[:2] == ("jaw", "lip_open") and "bilabial" in am.classes and "silence" in am.classes
    assert am.n_outputs == FeatureConfig().n_features == 19
    assert "flite:awb" in am.meta["held_out_voices"] and "festival:ked" in am.meta["held_out_voices"]
    assert "flite:awb" not in am.meta["train_voices"] and am.meta["hours"] > 0.3
    assert 0 < am.lookahead_s <= 0.02 and len(am.digest) == 16  # one frame: what live mode waits for
    assert am.meta["offsets"] == [-12, -9, -6, -4, -2, -1, 0, 1]


def test_models_keep_the_front_end_they_were_built_with():
    from vsynth.stages.features import LEGACY

    new, old = FeatureConfig(), FeatureConfig.from_dict({**FeatureConfig().to_dict(), "frontend": ""})
    assert new.frontend == "articulatory_g4" and FeatureConfig.from_dict(new.to_dict()) == new
    assert new.acoustic_model().offsets.max() == 1  # 17 ms of look-ahead
    # a model built before 2026-12-24 recorded frontend="" (the 3-frame network): it keeps it
    assert old.acoustic_model().offsets.max() == 3 and LEGACY["frontend"] == ""
    assert old.acoustic_model() is load_acoustic_model("articulatory") is not new.acoustic_model()
    assert old.acoustic_model().digest != new.acoustic_model().digest
    y, sr, _ = _speech()
    assert not np.allclose(features(y, sr=sr, fps=60, config=old), features(y, sr=sr, fps=60, config=new))


def test_features_mean_the_same_at_any_level_and_are_posteriors():
    y, sr, seg = _speech()
    cfg = FeatureConfig()
    f = features(y, sr=sr, fps=60, config=cfg)
    assert f.shape == (round(len(y) / sr * 60) + 1, 19) and f.dtype == np.float32
    p = class_posteriors(f, cfg)
    np.testing.assert_allclose(p.sum(1), 1.0, atol=1e-5)
    quiet = features(0.03 * y, sr=sr, fps=60, config=cfg)
    assert np.abs(quiet - f).max() < 1e-3  # level and fixed gain cancel (the floor is relative to the peak)
    # the front end hears the bilabials of an unheard voice: at the centre of b and m, "bilabial" is likelier
    # than at the vowels' centres
    bil = cfg.acoustic_model().classes.index("bilabial")

    def centre(labs):
        return [int(round(0.5 * (a + b) * 60)) for a, b, lab in zip(seg.starts, seg.ends, seg.labels) if lab in labs]

    assert p[centre({"b", "m", "p"}), bil].mean() > 2 * p[centre({"ey", "iy", "ae"}), bil].mean()


def test_paper_front_end_is_one_flag_away():
    from vsynth.model.config import BuildConfig

    assert BuildConfig.paper().features.kind == "mfcc" and BuildConfig().features.kind == "articulatory"
    assert FeatureConfig.from_dict({"n_mfcc": 13}).kind == "mfcc"  # models saved before the option
    with pytest.raises(Exception, match="kind='lpc'"):
        FeatureConfig(kind="lpc")


def test_weights_file_round_trips_and_hostile_files_are_refused(tmp_path):
    am = load_acoustic_model()
    p = tmp_path / "fe.npz"
    am.save(p)
    back = load_acoustic_model(str(p))
    db = np.random.default_rng(0).normal(-40, 10, (50, am.n_mels)).astype(np.float32)
    for a, b in zip(am.predict(db, fps=60), back.predict(db, fps=60)):
        np.testing.assert_array_equal(a, b)
    with np.load(p) as z:
        d = {k: z[k] for k in z.files}
    for name, value in (("W1", d["W1"][:-1]), ("b0", np.full_like(d["b0"], np.nan)), ("input_std", -d["input_std"]),
                        ("offsets", np.array([0.5, 1.0]))):
        bad = tmp_path / f"bad_{name}.npz"
        np.savez(bad, **{**d, name: value})
        with pytest.raises(ModelError, match=str(bad.name)):
            load_acoustic_model(str(bad))
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ModelError, match="cannot read the acoustic front end"):
        load_acoustic_model(str(tmp_path / "junk.npz"))


def test_stack_clamps_at_the_edges():
    Z = np.arange(5.0)[:, None]
    np.testing.assert_array_equal(stack(Z, [-2, 0, 1]), [[0, 0, 1], [0, 1, 2], [0, 2, 3], [1, 3, 4], [2, 4, 4]])


def test_causal_front_end_is_chunking_independent_and_follows_the_offline_one(small_model):
    from vsynth.live.frontend import CausalFrontEnd

    y, sr, _ = _speech()
    L = round(len(y) / sr * 60)  # the frames synthesis asks for
    offline = small_model.normaliser(features(y, sr=sr, fps=60, n_frames=L, config=small_model.config.features))
    outs = []
    for chunk in (160, 2205, 9000):
        fe = CausalFrontEnd(small_model, sr=sr)
        parts = [fe.push(y[i:i + chunk]) for i in range(0, len(y), chunk)] + [fe.push(y[:0], final=True)]
        outs.append(np.concatenate(parts))
        assert fe.lookahead == 1
    assert all(len(o) == len(offline) for o in outs)
    assert np.abs(outs[0] - outs[1]).max() < 1e-3 and np.abs(outs[0] - outs[2]).max() < 1e-3
    # running band means instead of the utterance's: close, not equal (most after the first half second)
    late = slice(30, None)
    assert np.corrcoef(outs[0][late].ravel(), offline[late].ravel())[0, 1] > 0.8


def test_the_trainer_learns_a_toy_mapping():
    spec = importlib.util.spec_from_file_location("train_frontend", ROOT / "scripts" / "train_frontend.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["train_frontend"] = mod
    spec.loader.exec_module(mod)
    rng = np.random.default_rng(0)
    X = rng.normal(size=(2000, 6)).astype(np.float32)
    A = (X[:, :2] @ np.array([[1.0, 0.5], [-0.5, 1.0]])).astype(np.float32)
    C = (X[:, 2] > 0).astype(np.int64) + 2 * (X[:, 3] > 0)
    Ws, bs = mod.train(X, A, C, hidden=(32,), epochs=15, batch=64, lr=3e-3, seed=1)
    am = AcousticModel(weights=tuple(Ws), biases=tuple(bs), input_mean=np.zeros(6, np.float32),
                       input_std=np.ones(6, np.float32), offsets=np.zeros(1, np.int64), fps=60.0, n_mels=6,
                       articulators=("a", "b"), classes=mod.CLASSES, meta={})
    pa, pc = am.predict_stacked(X)
    assert np.mean((pa - A) ** 2) < 0.05 * np.mean(A ** 2)
    assert (pc.argmax(1) == C).mean() > 0.9


def test_the_trainer_keeps_its_utterances_for_any_offsets(tmp_path):
    spec = importlib.util.spec_from_file_location("train_frontend", ROOT / "scripts" / "train_frontend.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["train_frontend"] = mod
    spec.loader.exec_module(mod)
    rng = np.random.default_rng(0)
    sets = [(rng.normal(size=(n, 40)).astype(np.float32), rng.normal(size=(n, 8)).astype(np.float32),
             rng.integers(0, 11, n)) for n in (7, 12, 3)]
    mod._save_sets(tmp_path / "set.npz", sets)
    back = mod._load_sets(tmp_path / "set.npz")
    assert len(back) == 3 and all(np.array_equal(x, y) for s, t in zip(sets, back) for x, y in zip(s, t))
    for offsets in (mod.OFFSETS, mod.OFFSETS_1F):  # one cache, either network's stacked input
        X, A, C = mod.inputs(back, offsets)
        assert X.shape == (22, 40 * len(offsets)) and len(A) == len(C) == 22
    assert mod._offsets("-12,-1,0,1") == (-12, -1, 0, 1)
    with pytest.raises(SystemExit, match="must be whole frames"):
        mod._offsets("-1,0,one")


def test_a_live_frame_waits_for_half_the_analysis_window_not_half_the_fft(small_model):
    from vsynth.live.frontend import CausalFrontEnd

    y, sr, _ = _speech()
    fe = CausalFrontEnd(small_model, sr=sr)
    # 25 ms window in a 1024-sample FFT frame at 24 kHz: the samples past 12.5 ms are weighted by zero
    assert fe.half_window_s == pytest.approx(0.0125) and fe.half_fft_s == pytest.approx(512 / 24000)
    i = 40  # frame 40 (0.667 s) is out once the audio reaches its centre + 12.5 ms + the look-ahead
    end = int(np.ceil((i / 60 + fe.half_window_s + fe.lookahead_s) * sr))
    fe.push(y[:end - 2])
    assert len(fe.features) == i
    fe.push(y[end - 2:end])
    assert len(fe.features) == i + 1
    whole = CausalFrontEnd(small_model, sr=sr)
    whole.push(y)
    assert np.abs(whole.features[:i + 1] - fe.features).max() < 1e-3  # as if it had waited longer


def test_log_mel_frame_i_is_centred_on_i_over_fps():
    sr, fps = 16000, 60
    y = np.zeros(sr, np.float32)
    y[8000:8100] = 1.0  # a click at 0.5 s
    db = log_mel(y, sr=sr, fps=fps)
    assert abs(int(np.argmax(db.sum(1))) - 30) <= 1


def _librosa_log_mel(y, *, sr, fps, floor=True):
    """The log-mel spectrogram as librosa's own functions compute it (what the front end was trained on)."""
    import librosa

    from vsynth.stages.frontend import feature_rate

    target = feature_rate(fps)
    y = librosa.resample(np.asarray(y, np.float32), orig_sr=sr, target_sr=target).astype(np.float32)
    hop, win = int(round(target / fps)), int(round(0.025 * target))
    n_fft = int(2 ** np.ceil(np.log2(win)))
    S = np.abs(librosa.stft(y, n_fft=n_fft, hop_length=hop, win_length=win, center=True)) ** 2.0
    basis = librosa.filters.mel(sr=target, n_fft=n_fft, n_mels=40, fmin=60.0, fmax=7600.0)
    db = librosa.power_to_db(np.einsum("...ft,mf->...mt", S, basis, optimize=True), top_db=None).T
    return (np.maximum(db, db.max() - 80.0) if floor else db).astype(np.float32)


def test_log_mel_is_librosas_to_the_bit():
    """The front end's own STFT, mel product and resampling call (no librosa per-call work) give librosa's
    bits: speech, noise, snippets shorter than an FFT frame (live mode's first pushes), other rates."""
    import warnings

    from vsynth.io.audio import resample

    y, sr, _ = _speech()
    rng = np.random.default_rng(0)
    cases = [(y, sr, 60), (y[:3000], sr, 60), (y, sr, 25), (y, 44100, 30)]
    cases += [((rng.normal(size=n) * 0.1).astype(np.float32), r, 60) for n, r in ((37, 22050), (900, 16000),
                                                                                (24000, 24000), (50001, 48000))]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # librosa: n_fft too large for the shortest snippets
        for sig, rate, fps in cases:
            for floor in (True, False):
                want = _librosa_log_mel(sig, sr=rate, fps=fps, floor=floor)
                got = log_mel(sig, sr=rate, fps=fps, floor=floor)
                assert got.shape == want.shape and np.array_equal(got, want), (len(sig), rate, fps, floor)
    import librosa

    for n, a, b in ((1, 22050, 24000), (441, 44100, 24000), (57697, 22050, 24000), (1000, 24000, 16000)):
        sig = (rng.normal(size=n) * 0.1).astype(np.float32)
        want = librosa.resample(sig, orig_sr=a, target_sr=b).astype(np.float32)
        assert np.array_equal(resample(sig, orig_sr=a, target_sr=b), want)


def test_the_mel_filterbank_and_window_are_librosas_to_the_bit():
    """The front end builds its mel filterbank and Hann window itself (librosa's and scipy's arithmetic):
    the same bits as librosa's own for the default setting and others (rates, FFT sizes, bands, windows)."""
    import warnings

    import librosa

    from vsynth.stages.frontend import _analysis_window, _mel_basis

    for sr, n_fft, n_mels, fmin, fmax in ((16000, 512, 40, 60.0, 7600.0), (16000, 512, 40, 0.0, 8000.0),
                                          (24000, 1024, 80, 60.0, 7600.0), (22050, 2048, 128, 0.0, 11025.0),
                                          (8000, 256, 26, 300.0, 3400.0), (16000, 400, 64, 20.0, 900.0)):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # librosa: empty filters in the narrow-band cases
            want = librosa.filters.mel(sr=sr, n_fft=n_fft, n_mels=n_mels, fmin=fmin, fmax=fmax)
        got = _mel_basis(sr, n_fft, n_mels, fmin, fmax)
        assert got.dtype == want.dtype and np.array_equal(got, want), (sr, n_fft, n_mels, fmin, fmax)
    for n_fft, win in ((512, 400), (512, 512), (1024, 600), (2048, 1103), (1024, 401), (16, 1)):
        want = librosa.util.pad_center(librosa.filters.get_window("hann", win, fftbins=True), size=n_fft)[:, None]
        got = _analysis_window(n_fft, win)
        assert got.dtype == want.dtype and np.array_equal(got, want), (n_fft, win)


def test_a_fresh_process_computes_log_mel_without_librosa_or_scipy_signal():
    """A new process (a Dask worker's first row, a ``vsynth synth``) gets its log-mel features without
    importing librosa's filters (their numba ufuncs take 1.4-1.8 s to load) or scipy.signal."""
    import subprocess

    code = ("import sys, numpy as np; from vsynth.stages.frontend import log_mel; "
            "db = log_mel(np.random.default_rng(0).normal(size=22050).astype(np.float32) * 0.1, sr=22050, fps=60); "
            "assert db.shape[1] == 40 and np.isfinite(db).all(); "
            "print(sorted(m for m in ('librosa.filters', 'librosa.util.utils', 'scipy.signal') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         cwd=Path(__file__).resolve().parents[2])
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "[]"


def test_whole_utterance_inference_in_float32_is_within_1e_5_of_float64():
    """predict (float32, standardisation folded into the first layer) against predict_stacked (float64) on
    the same frames, both bundled one-frame networks; the posteriors still sum to 1."""
    y, sr, _ = _speech()
    db = log_mel(y, sr=sr, fps=60)
    for name in ("articulatory_1f", "articulatory_g4"):
        am = load_acoustic_model(name)
        arts, post = am.predict(db, fps=60)
        X = stack(db - db.mean(axis=0), am.offsets_at(60))
        want_a, want_p = am.predict_stacked(X)
        assert arts.dtype == post.dtype == np.float32
        assert np.abs(arts - want_a).max() < 1e-5 and np.abs(post - want_p).max() < 1e-5, name
        assert np.allclose(post.sum(1), 1.0, atol=1e-5)


def test_the_trainer_extends_its_cache_with_the_same_utterances(tmp_path):
    """Utterance i depends only on (seed, i): a cache of 2 extended to 3 is the set of 3 generated at once,
    and a cache of other speech (another seed, or one that does not say whose it is) is refused."""
    spec = importlib.util.spec_from_file_location("train_frontend", ROOT / "scripts" / "train_frontend.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["train_frontend"] = mod
    spec.loader.exec_module(mod)
    texts = ["Maybe the baby sees a map.", "Wash the dishes, then go."]
    voices = ("espeak:en", "espeak:en+f3")
    cache = tmp_path / "set.npz"
    two = mod._cached_set(cache, texts, voices, 2, 5)
    three = mod._cached_set(cache, texts, voices, 3, 5)
    once = mod.make_set(texts, voices, 3, 5)
    assert len(two) == 2 and len(three) == 3 and len(mod._load_sets(cache)) == 3
    for got, want in zip(three, once):
        for x, y in zip(got, want):
            np.testing.assert_array_equal(x, y)
    assert all(np.array_equal(x, y) for s, t in zip(two, three) for x, y in zip(s, t))
    with pytest.raises(SystemExit, match="give another file"):
        mod._cached_set(cache, texts, voices, 3, 6)
    mod._save_sets(tmp_path / "old.npz", once)
    np.savez(tmp_path / "old.npz", **{k: v for k, v in np.load(tmp_path / "old.npz").items() if k != "about"})
    with pytest.raises(SystemExit, match="unrecorded seed"):
        mod._cached_set(tmp_path / "old.npz", texts, voices, 3, 5)
    with pytest.raises(SystemExit, match="not the held-out flite:awb"):
        mod._voices("espeak:en,flite:awb")


def test_a_model_built_with_other_weights_of_its_front_end_is_refused(small_model, tmp_path, monkeypatch):
    """The corpus features in a model file are the front end's output when it was built: after the weights are
    retrained, loading it says to rebuild instead of mixing two networks' features."""
    import copy

    from vsynth.model import load_model
    from vsynth.stages import frontend

    now = small_model.config.features.acoustic_model().digest
    assert small_model.meta["frontend_digest"] == now
    load_model(small_model.save(tmp_path / "ok.npz"))
    stale = copy.copy(small_model)
    stale.meta = {**small_model.meta, "frontend_digest": "0123456789abcdef"}
    with pytest.raises(ModelError, match="built with other weights of the front end 'articulatory_g4'.*rebuild it"):
        load_model(stale.save(tmp_path / "stale.npz"))
    old = copy.copy(small_model)  # built before models recorded the digest: BUILT_WITH says which weights
    old.meta = {k: v for k, v in small_model.meta.items() if k != "frontend_digest"}
    path = old.save(tmp_path / "old.npz")
    monkeypatch.setitem(frontend.BUILT_WITH, "articulatory_g4", now)
    load_model(path)
    monkeypatch.setitem(frontend.BUILT_WITH, "articulatory_g4", "0123456789abcdef")
    with pytest.raises(ModelError, match="rebuild it with 'vsynth build'"):
        load_model(path)


def test_the_default_network_is_the_generator_4_one_and_the_one_before_stays_bundled():
    am = load_acoustic_model()
    assert am is load_acoustic_model("articulatory_g4") and am.digest == "66f642023486bd67"
    assert am.meta["generator"] == 4 and am.meta["utterances"] == 3000 and am.meta["live_share"] == 0.5
    assert [W.shape[1] for W in am.weights] == [256, 256, 19] and am.meta["offsets"] == [-12, -9, -6, -4, -2, -1, 0, 1]
    assert len(am.meta["train_voices"]) == 17  # --voices more
    assert "flite:awb" not in am.meta["train_voices"] and "festival:ked" not in am.meta["train_voices"]
    before = load_acoustic_model("articulatory_1f")  # models built with the default before keep it
    assert before.digest == "43f176d013d37540" and before.meta["utterances"] == 700 and before is not am
