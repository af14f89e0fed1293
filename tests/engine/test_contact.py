"""Lip contact: contour pairs, the contact term of MLPG, the trace, the closure metrics, the levers."""

import numpy as np
import pytest

from vsynth.errors import ParameterError
from vsynth.evaluation.metrics import contour_closure_rate, false_closure_rate, labiodental_rate
from vsynth.io.labels import Segments
from vsynth.stages.contact import (
    BILABIAL,
    CLOSURE_MM,
    LABIODENTAL,
    ContactModel,
    contact_frames,
    contour_pairs,
    pair_gaps,
)
from vsynth.stages.mlpg import Contact, StatePrecisions, mlpg
from vsynth.synthesis import SynthesisConfig, synthesise


def _bilabial_sentence(corpus):
    """Index of a training sentence with at least two bilabials and one labiodental."""
    for i, seg in enumerate(corpus.segments):
        labs = list(seg.labels)
        if sum(lab in ("p", "b", "m") for lab in labs) >= 2 and any(lab in ("f", "v") for lab in labs):
            return i
    pytest.fail("no sentence with bilabials and labiodentals in the corpus")


def test_contour_pairs_split_the_inner_lip_into_upper_and_lower(small_corpus):
    ref = np.asarray(small_corpus.sentence_frames(0)).mean(0)
    pairs = contour_pairs(ref, small_corpus.regions["inner_contour"])
    assert len(pairs) >= 5
    assert (ref[pairs[:, 0], 1] > ref[pairs[:, 1], 1]).all()                 # upper above lower
    assert np.abs(ref[pairs[:, 0], 0] - ref[pairs[:, 1], 0]).max() < 2.0      # partners across the mouth
    assert contour_pairs(ref, np.array([0, 1])).shape == (0, 2)               # too few vertices: none


def test_contour_pairs_do_not_depend_on_the_corners_height_or_the_index_order():
    # a lens-shaped mouth whose upper inner lip sits below the corners (as in a mean shape, where
    # the upper lip comes down in every closure), listed in contour order and then scrambled
    th = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    up = np.sin(th) > 0
    y = np.where(up, 1.5, 3.0) * np.sin(th) - np.where(np.abs(np.cos(th)) < 0.99, 2.0, 0.0)
    ref = np.stack([24 * np.cos(th), y, np.zeros_like(th)], 1)
    inner = np.arange(64)
    pairs = contour_pairs(ref, inner)
    assert len(pairs) >= 10 and up[pairs[:, 0]].all() and (~up[pairs[:, 1]]).all()
    assert np.abs(ref[pairs[:, 0], 0] - ref[pairs[:, 1], 0]).max() < 2.0
    scrambled = np.random.default_rng(0).permutation(inner)
    assert {tuple(p) for p in contour_pairs(ref, scrambled).tolist()} == {tuple(p) for p in pairs.tolist()}


def test_contact_frames_mark_the_central_part_of_p_b_m_and_f_v():
    seg = Segments(starts=np.array([0.0, 0.1, 0.3, 0.5]), ends=np.array([0.1, 0.3, 0.5, 0.6]),
                   labels=("aa", "m", "f", "iy"))
    k = contact_frames(seg, fps=100, n_frames=60, fraction=0.5)
    assert set(np.flatnonzero(k == BILABIAL)) == set(range(15, 26))
    assert set(np.flatnonzero(k == LABIODENTAL)) == set(range(35, 46))
    assert (k[:15] == 0).all() and (k[46:] == 0).all()
    # fraction 0 still marks the centre frame
    assert set(np.flatnonzero(contact_frames(seg, fps=100, n_frames=60, fraction=0.0))) == {20, 40}


def test_mlpg_contact_drives_the_constrained_rows_to_their_targets(rng):
    N, k = 6, 8
    means = rng.normal(size=(N, 2 * k))
    A = rng.normal(size=(N, 2 * k, 2 * k))
    cov = A @ A.transpose(0, 2, 1) / (2 * k) + 0.1 * np.eye(2 * k)
    states = np.repeat(rng.integers(0, N, 8), 5)
    rows = rng.normal(size=(3, k))
    offset = rng.normal(size=3)
    frames = np.array([10, 11, 12, 30])
    targets = np.tile([0.5, -1.0, 2.0], (4, 1))
    for coupled in (k, 4):   # the full joint solve, and the contact projected onto 4 coupled dimensions
        prec = StatePrecisions(means, cov, coupled)
        free = mlpg(states, prec)
        stiff = Contact(frames=frames, rows=rows, offset=offset, targets=targets, weights=np.full((4, 3), 1e8))
        c = mlpg(states, prec, contact=stiff)
        value = c[frames].astype(np.float64) @ rows.T + offset
        assert np.abs(value - targets).max() < 1e-2, coupled
        assert np.abs(free[frames] @ rows.T + offset - targets).max() > 0.1
        # zero weight: the unconstrained solution; frames far from the constraints barely move
        zero = Contact(frames=frames, rows=rows, offset=offset, targets=targets, weights=np.zeros((4, 3)))
        assert np.allclose(mlpg(states, prec, contact=zero), free, atol=1e-5)


def test_synthesis_closes_the_lips_at_bilabials_and_records_where(small_model, small_corpus, tmp_path):
    i = _bilabial_sentence(small_corpus)
    y, sr = small_corpus.audio(i)
    seg = small_corpus.segments[i]
    on = synthesise(small_model, y, sr, seg, exclude_sentences=(i,))
    off = synthesise(small_model, y, sr, seg, exclude_sentences=(i,), contact=False)
    kinds = on.trace.contact
    assert kinds.dtype == np.int8 and kinds.shape == (on.n_frames,)
    assert (kinds == BILABIAL).any() and (kinds == LABIODENTAL).any()
    assert (off.trace.contact == 0).all()
    pairs = ContactModel.from_model(small_model).pairs
    g_on, g_off = pair_gaps(on.meshes, pairs), pair_gaps(off.meshes, pairs)
    bil = kinds == BILABIAL
    assert g_on[bil].max(1).mean() <= CLOSURE_MM            # closed where the contact term acted
    assert g_on[bil].max(1).mean() < g_off[bil].max(1).mean()
    # away from contact frames the trajectory stays that of the paper's MLPG (within a few mm)
    far = np.ones(on.n_frames, bool)
    for f in np.flatnonzero(kinds):
        far[max(f - 15, 0):f + 16] = False
    if far.any():
        assert np.abs(on.meshes[far] - off.meshes[far]).max() < 3.0
    # saved and loaded with the result
    from vsynth.synthesis.result import Result

    back = Result.load(on.save(tmp_path / "r.npz"))
    assert back.trace.contact.dtype == np.int8 and np.array_equal(back.trace.contact, kinds)


def test_contact_options_are_checked():
    with pytest.raises(ParameterError, match="contact_sd_mm"):
        SynthesisConfig(contact_sd_mm=0.0)
    with pytest.raises(ParameterError, match="contact_fraction"):
        SynthesisConfig(contact_fraction=1.5)
    assert SynthesisConfig().contact and not SynthesisConfig.paper().contact


def test_closure_metrics_on_known_gaps():
    seg = Segments(starts=np.array([0, 2, 6]) / 60, ends=np.array([2, 4, 9]) / 60, labels=("aa", "p", "f"))
    gaps = np.full((10, 3), 5.0)
    gaps[3] = [0.2, 0.9, 0.4]         # p's centre: every pair closed
    assert contour_closure_rate(gaps, seg, fps=60) == 1.0
    gaps[3, 1] = 1.5                  # one pair of the contour still open: not closed
    assert contour_closure_rate(gaps, seg, fps=60) == 0.0
    truth = np.full((10, 3), 5.0)
    truth[3] = 0.1
    pred = truth.copy()
    pred[[0, 8]] = 0.5                # closed at 2 of the 9 truly open frames
    assert np.isclose(false_closure_rate(pred, truth), 2 / 9)
    depth = np.zeros((10, 3))
    assert labiodental_rate(depth, seg, fps=60) == 0.0
    depth[7] = -6.0                   # tucked 6 mm behind the upper lip at f's centre
    assert labiodental_rate(depth, seg, fps=60) == 1.0
    no_fv = Segments(starts=np.array([0, 2]) / 60, ends=np.array([2, 4]) / 60, labels=("aa", "p"))
    assert np.isnan(labiodental_rate(depth, no_fv, fps=60))


def test_truth_scores_full_closure_and_no_false_closures(small_corpus):
    from vsynth.evaluation.metrics import score

    i = _bilabial_sentence(small_corpus)
    f = np.asarray(small_corpus.sentence_frames(i))
    s = score(f, f, regions=small_corpus.regions, fps=60, segments=small_corpus.segments[i])
    assert s["closure_rate"] >= 0.9 and s["false_closure_rate"] == 0.0 and s["labiodental_rate"] >= 0.9


@pytest.fixture(scope="module")
def paper_model(small_corpus):
    """The small model in the paper's configuration (states on the manifold only), with beta halved."""
    from vsynth.model import BuildConfig, build

    return build(small_corpus, BuildConfig.paper(n_states=120, n_components=40, n_dims=10, velocity_scale=0.5))


@pytest.fixture(scope="module")
def gap_model(small_corpus):
    """The small model with the lip-gap features in its clustering space."""
    from vsynth.model import BuildConfig, build

    return build(small_corpus, BuildConfig(n_states=120, n_components=40, n_dims=10, cluster_space="manifold+gap"))


def test_levers_are_recorded_and_states_follow_their_space(paper_model, gap_model, small_model, small_corpus,
                                                            tmp_path):
    from vsynth.evaluation.baselines import true_states
    from vsynth.model import load_model

    c = paper_model.config
    assert (c.cluster_space, c.velocity_scale, c.shrinkage) == ("manifold", 0.5, 20.0)
    assert small_model.config.cluster_space == "manifold"               # the validated default (the paper's)
    assert gap_model.config.cluster_space == "manifold+gap"
    assert np.isclose(paper_model.scaling.beta_, 0.5 * small_model.scaling.beta_)
    small_model = gap_model
    # the gap model's centroids live in Y plus two gap features, the paper's in Y
    Y = small_model.manifold.Y_.shape[1]
    assert small_model.states.centroids_.shape[1] == Y + 2 and paper_model.states.centroids_.shape[1] == Y
    back = load_model(paper_model.save(tmp_path / "paper.npz"))
    assert back.config == c
    # the true state of a training frame, recomputed from its vertices, is (nearly always) its k-means label
    for m in (small_model, back):
        a, b = int(small_corpus.offsets[2]), int(small_corpus.offsets[3])
        agree = np.mean(true_states(m, np.asarray(small_corpus.frames[a:b])) == m.states.labels_[a:b])
        assert agree >= 0.9, agree

    # states separate closed from open lips better with the gap features: fewer states are half closed
    def mixed(m):
        pairs = ContactModel.from_model(m).pairs
        shut = pair_gaps(np.asarray(small_corpus.frames), pairs).max(1) <= CLOSURE_MM
        share = np.bincount(m.states.labels_, weights=shut, minlength=m.states.n_states) / np.maximum(
            m.states.counts_, 1)
        return int(((share > 0.1) & (share < 0.9)).sum())
    assert mixed(small_model) < mixed(paper_model)


def test_build_levers_are_checked_and_old_models_mean_the_paper(small_corpus):
    from vsynth.model import BuildConfig, build

    with pytest.raises(ParameterError, match="cluster_space"):
        build(small_corpus, n_states=20, n_components=10, cluster_space="bogus")
    with pytest.raises(ParameterError, match="velocity_scale"):
        BuildConfig(velocity_scale=0.0)
    old = BuildConfig().to_dict()
    for key in ("cluster_space", "gap_weight", "velocity_scale"):
        old.pop(key)
    cfg = BuildConfig.from_dict(old)
    assert (cfg.cluster_space, cfg.velocity_scale) == (BuildConfig.PAPER["cluster_space"], 1.0)
    assert BuildConfig.paper().cluster_space == "manifold" and BuildConfig.paper().n_states == 200


def test_oracle_path_beats_the_hybrid_on_a_training_sentence(small_model, small_corpus):
    from vsynth.evaluation.baselines import oracle_path
    from vsynth.evaluation.metrics import score

    i = _bilabial_sentence(small_corpus)
    y, sr = small_corpus.audio(i)
    truth = np.asarray(small_corpus.sentence_frames(i))
    seg = small_corpus.segments[i]
    o = oracle_path(small_model, y, sr, seg, truth=truth)
    h = synthesise(small_model, y, sr, seg, exclude_sentences=(i,)).meshes
    n = min(len(o), len(h), len(truth))
    so = score(o[:n], truth[:n], regions=small_corpus.regions, fps=60, segments=seg)
    sh = score(h[:n], truth[:n], regions=small_corpus.regions, fps=60, segments=seg)
    assert so["lve_mm2"] < sh["lve_mm2"]


def test_cli_paper_and_no_contact_flags(small_model_path, small_corpus, tmp_path, capsys):
    import soundfile as sf

    from vsynth.cli import main, make_parser
    from vsynth.io.labels import write_labels
    from vsynth.synthesis.result import Result

    i = _bilabial_sentence(small_corpus)
    y, sr = small_corpus.audio(i)
    sf.write(tmp_path / "s.wav", y, sr)
    write_labels(tmp_path / "s.lab", small_corpus.segments[i], format="lab")
    runs = {"default": [], "paper": ["--paper"], "off": ["--no-contact"]}
    for name, extra in runs.items():
        out = tmp_path / f"{name}.npz"
        assert main(["synth", str(small_model_path), str(tmp_path / "s.wav"), "--phones", str(tmp_path / "s.lab"),
                     "-o", str(out), "-q", *extra]) == 0, capsys.readouterr().err
        r = Result.load(out)
        assert r.meta["config"]["contact"] == (name == "default")
        assert (r.trace.contact > 0).any() == (name == "default")
    # build: --paper gives the paper's levers, explicit levers override them
    a = make_parser().parse_args(["build", "demo", "-o", "x.npz", "--paper", "--cluster-space", "state"])
    assert a.paper and a.cluster_space == "state" and a.states is None
    with pytest.raises(SystemExit) as e:
        make_parser().parse_args(["build", "demo", "-o", "x.npz", "--cluster-space", "bogus"])
    assert e.value.code == 2


def test_closure_guard_keeps_the_lips_open_away_from_closing_phones(small_model, small_corpus, tmp_path):
    from vsynth.synthesis.result import Result

    cm = ContactModel.from_model(small_model)
    assert {"p", "b", "m"} <= set(cm.closing_phones)     # learnt from the corpus's own closures
    k = small_model.positions.shape[1]
    closed = cm.closed(small_model.states.means_[:, :k])
    assert closed.any() and not closed.all()
    shut_off, shut_on, n_guarded = 0, 0, 0
    for i in range(4):
        y, sr = small_corpus.audio(i)
        seg = small_corpus.segments[i]
        off = synthesise(small_model, y, sr, seg, exclude_sentences=(i,), closure_guard=False)
        on = synthesise(small_model, y, sr, seg, exclude_sentences=(i,), closure_guard=True)
        g = on.trace.guarded
        assert g.dtype == bool and g.shape == (on.n_frames,) and not off.trace.guarded.any()
        expect = cm.open_frames(on.segments, fps=small_model.fps, n_frames=on.n_frames, margin=3)
        assert np.array_equal(g, expect)
        # on guarded frames the path is in an open state wherever the row had one
        Sd = on.trace.Sd
        has_open = np.isfinite(Sd[:, ~closed]).any(1)
        assert not closed[on.trace.state_path[g & has_open]].any()
        # what the user sees: fewer closed-lip frames where the speech is open
        gap_off = pair_gaps(off.meshes, cm.pairs).max(1)
        gap_on = pair_gaps(on.meshes, cm.pairs).max(1)
        shut_off += int((gap_off[g] <= CLOSURE_MM).sum())
        shut_on += int((gap_on[g] <= CLOSURE_MM).sum())
        n_guarded += int(g.sum())
    assert n_guarded > 0
    # fewer, and few (MLPG still smooths near-closed states): 13 -> 9 of 524 guarded frames with the one-frame
    # front end, 8 -> 1 with the three-frame one; on the validation split the false-closure rates of the two
    # are the same within noise (docs/benchmarks.md, "Issue 26 on 2026-12-24 afternoon")
    assert shut_on < shut_off and shut_on <= 0.02 * n_guarded
    back = Result.load(on.save(tmp_path / "g.npz"))
    assert np.array_equal(back.trace.guarded, on.trace.guarded)
