"""Model building (method steps 2-5): features, shape PCA, state matrix, manifold, states, units."""

import json

import numpy as np
import pytest

from vsynth.errors import Cancelled, ModelError, ParameterError
from vsynth.model import build, load_model
from vsynth.stages.features import FeatureConfig, feature_rate, mfcc
from vsynth.stages.manifold import Manifold, velocities
from vsynth.stages.pca import ShapePCA
from vsynth.stages.units import unit_spans


def test_mfcc_frames_align_with_mesh_frames():
    assert feature_rate(60) % 60 == 0 and feature_rate(50) % 50 == 0 and feature_rate(25) % 25 == 0
    sr = 22050
    t = np.arange(sr * 2) / sr
    y = np.where(t < 1.0, 0.0, np.sin(2 * np.pi * 440 * t)).astype(np.float32) + 1e-3 * np.sin(t)
    m = mfcc(y, sr=sr, fps=60, n_frames=120)
    assert m.shape == (120, 13)
    energy = m[:, 0]
    # the tone starts at 1.0 s = mesh frame 60: c0 jumps there (within a frame)
    jump = int(np.argmax(np.diff(energy)))
    assert abs(jump + 1 - 60) <= 1
    assert mfcc(y, sr=sr, fps=60, config=FeatureConfig(deltas=True)).shape[1] == 26


def test_velocities_do_not_cross_sentences():
    x = np.arange(10, dtype=np.float32)[:, None] ** 2
    v = velocities(x, np.array([0, 4, 10]))
    assert v[5, 0] == 25 - 16 and v[3, 0] == 9 - 4
    assert v[4, 0] == v[5, 0] and v[0, 0] == v[1, 0]  # first frame of a sentence: forward difference


def test_state_matrix_is_scaled_into_unit_range(small_model):
    M = small_model.scaling.transform(small_model.positions, small_model.velocities)
    k = small_model.positions.shape[1]
    assert np.abs(M).max() <= 1.0 + 1e-5
    assert np.isclose(np.abs(M[:, :k]).max(), 1.0, atol=1e-4) and np.isclose(np.abs(M[:, k:]).max(), 1.0, atol=1e-4)
    assert small_model.scaling.gamma_ > 0 and small_model.scaling.beta_ > 0


def test_em_pca_finds_the_same_subspace_as_randomized(small_corpus):
    X = np.asarray(small_corpus.frames[:1500])
    a = ShapePCA(8, solver="em", max_iter=200, tol=1e-7).fit(X)
    b = ShapePCA(8, solver="randomized").fit(X)
    c = ShapePCA(8, solver="full").fit(X)
    s = np.linalg.svd(a.components_ @ b.components_.T, compute_uv=False)
    assert s.min() > 0.99                          # principal angles ~ 0
    assert np.allclose(a.explained_variance_ratio_, c.explained_variance_ratio_, rtol=0.02)
    assert np.all(np.diff(a.explained_variance_ratio_) <= 1e-9) and a.n_iter_ > 1
    with pytest.raises(ParameterError, match="solver='qr'"):
        ShapePCA(5, solver="qr").fit(X)
    with pytest.raises(ParameterError, match="n_components=0"):
        ShapePCA(0).fit(X)


def test_default_power_iterations_capture_what_a_converged_solver_does(small_corpus):
    """The shape PCA's and the manifold's default power iterations (two each: the build's largest products) give
    the variance, and the manifold coordinates, of the solver run to convergence (eight)."""
    X = np.asarray(small_corpus.frames).reshape(small_corpus.n_frames, -1)
    default, converged = ShapePCA(40).fit(X), ShapePCA(40, power_iterations=8).fit(X)
    captured = default.explained_variance_.sum() / converged.explained_variance_.sum()
    assert captured > 1 - 1e-5, captured
    assert np.allclose(default.explained_variance_[:10], converged.explained_variance_[:10], rtol=1e-4)
    M = small_corpus.frames[:, :20, :].reshape(small_corpus.n_frames, -1)[:3000].astype(np.float32)
    M = np.hstack([M, np.diff(M, axis=0, prepend=M[:1])])
    a, b = Manifold(10, mode="exact").fit(M), Manifold(10, mode="exact", power_iterations=8).fit(M)
    spread = np.abs(b.Y_ - b.Y_.mean(0)).mean(0)
    assert np.all(np.abs(a.Y_ - b.Y_).mean(0) < 0.01 * spread), np.abs(a.Y_ - b.Y_).mean(0) / spread


def test_pca_scree_and_reconstruction(small_model, small_corpus):
    evr = small_model.pca.explained_variance_ratio_
    assert np.all(np.diff(evr) <= 1e-9) and 0.9 < evr.sum() <= 1.0
    f = np.asarray(small_corpus.frames[100:110])
    rec = small_model.meshes(small_model.positions[100:110])
    assert np.sqrt(((rec - f) ** 2).sum(-1)).mean() < 0.25  # mm, 40 components


def test_manifold_separates_opening_from_closing(small_model):
    """The paper's plane of symmetry: opening and closing states lie on either side of a plane in
    the leading manifold dimensions.  Opening/closing = sign of the velocity of mouth opening,
    the first shape component (which the speaker tests show is jaw opening).

    The paper finds the plane in the first 3 dimensions.  With the real-face speaker (generator 3)
    the first three are PC1's position, its arch (a quadratic function of it, as in any PCA of a
    distance matrix) and PC2's position (rounding, 29-33 % of the shape variance); the velocity of
    PC1 is the 4th dimension.  Measured on the first 3 / 4 dimensions: 0.64 / 0.98 on this
    24-sentence corpus, 0.69 / 0.99 on the default 155-sentence one.  So the plane is checked in
    the first 4."""
    from sklearn.linear_model import LogisticRegression

    Y = small_model.manifold.Y_[:, :4]
    v = small_model.velocities[:, 0]
    moving = np.abs(v) > np.percentile(np.abs(v), 10)
    clf = LogisticRegression().fit(Y[moving], v[moving] > 0)
    assert clf.score(Y[moving], v[moving] > 0) >= 0.9
    evr = small_model.manifold.explained_variance_ratio_
    assert evr[:3].sum() > 0.6 and evr.sum() > evr[:3].sum()


def test_exact_and_landmark_manifolds_agree(small_model):
    from scipy.spatial import procrustes

    M = small_model.scaling.transform(small_model.positions, small_model.velocities)
    n = 4000
    exact = Manifold(3, mode="exact").fit(M[:n])
    land = Manifold(3, mode="landmark", n_landmarks=600).fit(M[:n])
    a, b, _ = procrustes(exact.Y_, land.Y_)
    corr = [np.corrcoef(a[:, i], b[:, i])[0, 1] for i in range(3)]
    assert min(corr) >= 0.95, corr
    assert land.landmark_states_.shape[0] == 600          # memory O(n m)


def test_states_transitions_and_gaussians(small_model):
    st = small_model.states
    N = st.n_states
    assert st.labels_.shape == (small_model.n_frames,) and st.counts_.sum() == small_model.n_frames
    assert st.transitions_.shape == (N, N) and st.transitions_[np.arange(N), np.arange(N)].all()
    off = small_model.offsets
    lab = st.labels_
    # every observed within-sentence step is allowed, and a step seen only across a boundary is not
    for i in range(1, len(lab)):
        if i not in set(off.tolist()):
            assert st.transitions_[lab[i - 1], lab[i]]
    T = st.transition_costs()
    assert set(np.unique(T)) <= {0.0, np.inf}
    k2 = small_model.positions.shape[1] * 2
    assert st.covariances_.shape == (N, k2, k2)
    assert np.all(np.linalg.eigvalsh(st.covariances_[:5].astype(np.float64)) > 0)   # positive definite
    j = int(np.argmax(st.counts_))
    Z = np.hstack([small_model.positions, small_model.velocities])[lab == j]
    assert np.allclose(st.means_[j], Z.mean(0), atol=1e-3)
    rep = st.report()
    assert {"sparse_states", "unreachable_states", "dead_end_states"} <= set(rep)


def test_units_span_centre_to_centre(small_model, small_corpus):
    first, stop = unit_spans(np.array([0.0, 0.1, 0.3]), np.array([0.1, 0.3, 0.4]), fps=100, n_frames=40)
    assert list(first) == [0, 5, 20] and list(stop) == [21, 36, 40]
    u = small_model.units
    assert len(u) == sum(len(s) for s in small_corpus.segments)
    s0 = small_corpus.segments[0]
    i = 3  # a middle phone of sentence 0
    c_prev = (s0.starts[i - 1] + s0.ends[i - 1]) / 2 * 60
    c_next = (s0.starts[i + 1] + s0.ends[i + 1]) / 2 * 60
    assert u.phone[i] == s0.labels[i] and u.sentence[i] == 0
    assert u.start[i] == int(np.floor(c_prev)) and u.stop[i] == int(np.ceil(c_next)) + 1
    assert u.start[0] == 0                                  # first unit from the sentence edge
    assert set(u.counts()) <= set(small_model.phones)


def test_save_load_round_trip_and_version_checks(small_model, small_corpus, tmp_path):
    p = small_model.save(tmp_path / "m.npz")
    m = load_model(p, corpus=small_corpus)
    assert np.array_equal(m.states.transitions_, small_model.states.transitions_)
    assert np.allclose(m.manifold.Y_, small_model.manifold.Y_)
    assert m.config == small_model.config and m.meta["corpus"]["fingerprint"] == small_corpus.fingerprint
    # another format version
    z = dict(np.load(p, allow_pickle=False))
    h = json.loads(str(z["header"][()]))
    h["format_version"] = 999
    z["header"] = np.array(json.dumps(h))
    np.savez(tmp_path / "old.npz", **z)
    with pytest.raises(ModelError, match="format version 999"):
        load_model(tmp_path / "old.npz")
    # another corpus
    class Other:
        fingerprint, name = "0" * 32, "other"
    with pytest.raises(ModelError, match="another corpus"):
        load_model(p, corpus=Other())
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ModelError, match="not a vsynth model"):
        load_model(tmp_path / "junk.npz")
    with pytest.raises(ModelError, match="no such model"):
        load_model(tmp_path / "missing.npz")


def test_build_reports_progress_and_can_be_cancelled(small_corpus):
    steps = []
    with pytest.raises(Cancelled):
        build(small_corpus, n_states=20, n_components=10, progress=lambda p: steps.append(p.step),
              cancelled=lambda: "pca" in steps)
    assert steps[0] == "features" and "pca" in steps and "states" not in steps
    with pytest.raises(ParameterError, match="n_states=999999"):
        build(small_corpus, n_states=999999)
    with pytest.raises(ParameterError, match="unknown build parameter"):
        build(small_corpus, n_sates=3)


def test_cli_build_writes_a_model_and_refuses_to_overwrite(small_corpus_path, tmp_path, capsys):
    from vsynth.cli import main

    out = tmp_path / "m.npz"
    assert main(["build", str(small_corpus_path), "-o", str(out), "--states", "20", "--components", "10", "-q"]) == 0
    text = capsys.readouterr().out
    assert "manifold" in text and "units per phone" in text and out.exists()
    assert load_model(out).states.n_states == 20
    assert main(["build", str(small_corpus_path), "-o", str(out), "-q"]) == 2
    assert "already exists" in capsys.readouterr().err


def test_fast_manifold_transform_matches_the_exact_one(small_model):
    from scipy.stats import pearsonr

    M = small_model.scaling.transform(small_model.positions[::7], small_model.velocities[::7])
    exact = small_model.manifold.transform(M)
    fast = small_model.manifold.transform_fast(M)
    assert np.allclose(exact, small_model.manifold.Y_[::7], atol=1e-2 * np.abs(exact).max())
    for i in range(3):
        assert pearsonr(exact[:, i], fast[:, i])[0] > 0.99


def test_fast_map_fitted_on_some_states_places_the_others(small_model, monkeypatch):
    """The exact mode's out-of-sample map is fitted on an evenly spread share of the states (FAST_ROWS) and must
    place the states it never saw as well as those it was fitted on."""
    from vsynth.stages.manifold import Manifold

    man = small_model.manifold
    M = small_model.scaling.transform(small_model.positions, small_model.velocities)
    rows = len(M) // 3
    monkeypatch.setattr(Manifold, "FAST_ROWS", rows)
    monkeypatch.setattr(Manifold, "FAST_LANDMARKS", 200)
    refit = Manifold(man.n_dims, mode="exact", random_state=man.random_state)
    refit.Y_ = man.Y_
    refit._fit_fast(M)
    assert refit.fast_states_.shape == (200, M.shape[1]) and refit.fast_W_.shape == (200, man.n_dims)
    fitted = np.zeros(len(M), bool)
    fitted[np.linspace(0, len(M) - 1, rows).round().astype(int)] = True
    fast = refit.transform_fast(M)
    spread = np.abs(man.Y_[:, :3] - man.Y_[:, :3].mean(0)).mean()
    for part in (fitted, ~fitted):
        error = np.abs(fast[part, :3] - man.Y_[part, :3]).mean()
        assert error < 0.1 * spread, (part.sum(), error, spread)
