"""The video importer: a round trip through a synthetic talking-face video of a real portrait,
face-lost and multi-face errors, subtitle cuts, the CLI, and a model built from the import."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

pytest.importorskip("mediapipe", reason="the vsynth[video] extra (in the test extra) is needed")

from vsynth.corpus import load_corpus  # noqa: E402
from vsynth.corpus.importers import import_corpus  # noqa: E402
from vsynth.errors import CorpusError, ParameterError  # noqa: E402
from vsynth.jobs import run  # noqa: E402

FPS = 25.0
SIZE = 176


def _opening(corpus, i: int, n: int) -> np.ndarray:
    """The virtual speaker's jaw opening in sentence ``i``, resampled to ``n`` video frames, in 0..1."""
    from vsynth.animation.jaw import jaw_opening

    F = corpus.sentence_frames(i)
    ap = jaw_opening(np.asarray(F), corpus.regions)
    t = np.arange(len(F)) / corpus.fps
    ap = np.interp(np.arange(n) / FPS, t, ap)
    return (ap - ap.min()) / (ap.max() - ap.min())


def _video(folder, corpus, i, name=None, **kw):
    """A talking video of the portrait for sentence ``i`` of ``corpus`` (its audio muxed in) and its text."""
    from vsynth.animation.portrait import talking_video

    audio, sr = corpus.audio(i)
    n = int(round(len(audio) / sr * FPS))
    op = _opening(corpus, i, n)
    name = name or corpus.sentences[i].id
    folder.mkdir(parents=True, exist_ok=True)
    talking_video(folder / f"{name}.mp4", op, fps=FPS, size=SIZE, audio=audio, sr=sr, **kw)
    return op, corpus.sentences[i].text


@pytest.fixture(scope="module")
def capture(small_corpus, tmp_path_factory):
    """Three videos with their transcripts (texts.csv): phones come from the forced aligner."""
    folder = tmp_path_factory.mktemp("video") / "capture"
    ops, rows = {}, ["id,text"]
    for i in range(3):
        op, text = _video(folder, small_corpus, i)
        ops[small_corpus.sentences[i].id] = op
        rows.append(f'{small_corpus.sentences[i].id},"{text}"')
    (folder / "texts.csv").write_text("\n".join(rows) + "\n")
    return folder, ops


@pytest.fixture(scope="module")
def imported(capture, tmp_path_factory):
    folder, _ = capture
    return load_corpus(run(import_corpus("video", folder, tmp_path_factory.mktemp("out") / "corpus")))


def test_round_trip_follows_the_opening_and_removes_head_motion(imported, capture):
    _, ops = capture
    c = imported
    assert c.n_sentences == 3 and c.fps == FPS and c.n_vertices == 210 and len(c.faces) > 300
    r = c.regions
    for key in ("lip", "landmark_upper_lip", "landmark_lower_lip", "chin", "landmark_chin", "nose", "landmark_nose",
                "upper", "lower"):
        assert len(r[key]), key
    for i, s in enumerate(c.sentences):
        F = c.sentence_frames(i)
        up, lo = F[:, r["landmark_upper_lip"][0]], F[:, r["landmark_lower_lip"][0]]
        ap = np.linalg.norm(up - lo, axis=1)
        op = ops[s.id]
        n = min(len(ap), len(op))
        assert abs(len(ap) - len(op)) <= 2
        assert np.corrcoef(ap[:n], op[:n])[0, 1] >= 0.95, s.id
    # the head turns by 4 degrees and moves by 3 % of the frame; after normalisation the upper lip (which the
    # warp leaves in place: its true motion here is 0) moves far less than the lower lip.  What is left is
    # FaceMesh's own coupling of the lips (0.18 with a still head) and the head's leak.  Generator 4: 0.203
    # (0.269 with one tracking pass and the unweighted pose fit, 0.234 with the weighted fit alone)
    assert _lip_motion_ratio(c) < 0.25
    # millimetres: the mouth is some 40-60 mm wide for a 63 mm inter-pupillary distance
    corners = c.frames[:, r["mouth_corners"]].mean(0)
    assert 35 < np.linalg.norm(corners[0] - corners[1]) < 75
    # phones from the transcript through the forced aligner; jaw extremes from the data
    assert len(c.segments[0]) > 5 and {"sil"} < set(c.segments[0].labels)
    closed, opened = c.jaw_extremes()
    chin, nose = r["landmark_chin"][0], r["landmark_nose"][0]
    assert np.linalg.norm(opened[chin] - opened[nose]) > np.linalg.norm(closed[chin] - closed[nose]) + 2
    m = c.manifest
    assert m["provenance"]["importer"] == "video" and m["provenance"]["face_lost"] == []
    assert "Savitzky-Golay" in m["provenance"]["options"]["filter"]


def _lip_motion_ratio(corpus) -> float:
    """RMS motion of the upper lip's landmark over the lower lip's, about their means."""
    r = corpus.regions
    ups, lows = [], []
    for i in range(corpus.n_sentences):
        F = corpus.sentence_frames(i)
        up, lo = F[:, r["landmark_upper_lip"][0]], F[:, r["landmark_lower_lip"][0]]
        ups.append(up - up.mean(0))
        lows.append(lo - lo.mean(0))
    return float(np.sqrt((np.concatenate(ups) ** 2).sum(1).mean() / (np.concatenate(lows) ** 2).sum(1).mean()))


def test_weighted_pose_fit_trusts_the_steadier_coordinates():
    """The head-pose fit weighs each landmark coordinate by its inverse variance: with the depth (z) of half the
    points ten times noisier than the rest, the weighted fit finds the head's rotation closer than Umeyama's
    fit, and with equal weights it is Umeyama's fit."""
    from scipy.spatial.transform import Rotation

    from vsynth.corpus.importers.facemesh import similarity_fit, weighted_similarity_fit

    rng = np.random.default_rng(3)
    ref = rng.normal(size=(40, 3)) * [30.0, 40.0, 15.0]
    R0 = Rotation.from_rotvec(rng.normal(size=(200, 3)) * 0.05).as_matrix()
    s0, t0 = rng.uniform(0.8, 1.2, 200), rng.normal(size=(200, 3)) * 5
    pts = np.einsum("tji,tkj->tki", R0, (ref - t0[:, None]) / s0[:, None, None])  # ref = s0 R0 pts + t0
    sd = np.full((40, 3), 0.3)
    sd[::2, 2] = 3.0
    noisy = pts + rng.normal(size=pts.shape) * sd
    plain, weighted = similarity_fit(noisy, ref), weighted_similarity_fit(noisy, ref, 1.0 / sd ** 2)

    def angle_error(R):
        return np.degrees(Rotation.from_matrix(np.einsum("tji,tjk->tik", R0, R)).magnitude()).mean()

    assert angle_error(weighted[1]) < 0.6 * angle_error(plain[1])
    assert np.abs(weighted[0] - s0).mean() < np.abs(plain[0] - s0).mean()
    same = weighted_similarity_fit(noisy, ref, np.ones((40, 3)))
    for a, b in zip(same, plain):
        assert np.allclose(a, b, atol=1e-9)


def test_steadying_keeps_the_face_still_in_the_picture():
    """The first tracking pass: similarities that take each frame's landmarks onto their mean position (frames
    without a face interpolated), and the warp that moves the picture the same way."""
    from vsynth.corpus.importers.steady import image_similarities, steady_frame

    rng = np.random.default_rng(5)
    mean = rng.uniform(40, 120, size=(12, 2))
    T = 30
    ang, scale = 0.08 * np.sin(np.arange(T) / 4), 1 + 0.05 * np.cos(np.arange(T) / 5)
    shift = rng.normal(size=(T, 2)) * 4
    rot = np.stack([np.stack([np.cos(ang), -np.sin(ang)], -1), np.stack([np.sin(ang), np.cos(ang)], -1)], -2)
    pts = scale[:, None, None] * np.einsum("tij,kj->tki", rot, mean - mean.mean(0)) + mean.mean(0) + shift[:, None]
    pts[7:9] = np.nan  # the face lost for two frames
    sims = image_similarities(pts, 25.0, smooth_s=0)
    a, b, t = sims[:, 0], sims[:, 1], sims[:, 2:]
    steadied = np.einsum("tij,tkj->tki", np.stack([np.stack([a, -b], -1), np.stack([b, a], -1)], -2), pts) + t[:, None]
    ok = np.isfinite(pts).all(axis=(1, 2))
    assert np.abs(steadied[ok] - steadied[ok].mean(0)).max() < 1e-9  # every frame's face at one place
    assert np.ptp(pts[ok], axis=0).max() > 10  # which it was not
    assert np.all(np.isfinite(sims)) and np.allclose(sims[7:9], [(2 * sims[6] + sims[9]) / 3,
                                                                   (sims[6] + 2 * sims[9]) / 3], atol=1e-12)
    assert np.array_equal(image_similarities(np.full((4, 12, 2), np.nan), 25.0), np.tile([1.0, 0, 0, 0], (4, 1)))
    # the warp: a bright dot at (x, y) = (30, 50) lands where the similarity sends it
    img = np.zeros((100, 120, 3), np.uint8)
    img[49:52, 29:32] = 255
    sim = np.array([0.95 * np.cos(0.1), 0.95 * np.sin(0.1), 6.0, -3.0])
    out = steady_frame(img, sim)[..., 0].astype(float)
    ys, xs = np.mgrid[:100, :120]
    centre = np.array([(out * xs).sum(), (out * ys).sum()]) / out.sum()
    want = np.array([[sim[0], -sim[1]], [sim[1], sim[0]]]) @ [30.0, 50.0] + sim[2:]
    assert np.linalg.norm(centre - want) < 0.5


def test_twice_the_head_motion_stays_out_of_the_lips(small_corpus, tmp_path):
    """Turns of 8 degrees and shifts of 6 %: the steadied video and the weighted pose fit keep the upper lip
    under 0.25 x the lower lip's motion, issue 25's bar (generator 4: 0.230; 0.300 with one tracking pass and
    the unweighted fit, 0.259 with the weighted fit alone)."""
    folder = tmp_path / "capture"
    rows = ["id,text"]
    for i in range(3):
        _, text = _video(folder, small_corpus, i, head_motion=2.0)
        rows.append(f'{small_corpus.sentences[i].id},"{text}"')
    (folder / "texts.csv").write_text("\n".join(rows) + "\n")
    c = load_corpus(run(import_corpus("video", folder, tmp_path / "corpus")))
    assert _lip_motion_ratio(c) < 0.25


def test_a_model_builds_and_synthesis_runs(imported, tmp_path):
    from vsynth.animation.jaw import JawModel
    from vsynth.model import build
    from vsynth.synthesis import synthesise

    model = build(imported, n_states=24, n_components=12, n_dims=6)
    audio, sr = imported.audio(1)
    res = synthesise(model, audio, sr, imported.segments[1])
    assert res.meshes.shape[1:] == (210, 3) and np.isfinite(res.meshes).all()
    assert abs(res.n_frames - imported.sentences[1].n_frames) <= 2
    jaw = JawModel.from_corpus(imported)
    alpha = jaw.fit(res.meshes)
    assert np.ptp(alpha) > 0.2  # the synthetic jaw opens and closes
    # photo mode: the portrait's FaceMesh points are this mesh's vertices
    from itertools import islice

    from vsynth.animation.photo import photo_frames

    a, b = sorted((int(np.argmin(alpha)), int(np.argmax(alpha))))
    frames = list(islice(photo_frames(res, model=model), a, b + 1, b - a))
    assert frames[0].shape == (480, 480, 3)
    assert np.abs(frames[-1][250:400].astype(int) - frames[0][250:400]).mean() > 1.0  # the mouth and jaw moved
    assert np.array_equal(frames[-1][:120], frames[0][:120])  # the forehead did not


def test_face_lost_gaps_and_several_faces(small_corpus, tmp_path):
    audio, sr = small_corpus.audio(3)
    n = int(round(len(audio) / sr * FPS))
    hide = np.zeros(n, bool)
    hide[12:14] = True  # 0.08 s: interpolated
    hide[30:45] = True  # 0.6 s: too long
    _video(tmp_path / "lost", small_corpus, 3, name="lost", hide=hide)
    seg = small_corpus.segments[3]
    (tmp_path / "lost" / "lost.lab").write_text("".join(f"{a} {b} {x}\n" for a, b, x in zip(seg.starts, seg.ends,
                                                                                          seg.labels)))
    (tmp_path / "lost" / "two.lab").write_text((tmp_path / "lost" / "lost.lab").read_text())
    with pytest.raises(CorpusError) as err:
        run(import_corpus("video", tmp_path / "lost" / "lost.mp4", tmp_path / "o1"))
    msg = str(err.value)
    assert "lost.mp4" in msg and "frames 30-44" in msg and "longer than 0.25 s" in msg and "12-13" not in msg
    assert not (tmp_path / "o1").exists()
    c = load_corpus(run(import_corpus("video", tmp_path / "lost" / "lost.mp4", tmp_path / "o2", max_gap_s=1.0)))
    lost = c.manifest["provenance"]["face_lost"]
    assert [g["frames"] for g in lost] == [[12, 13], [30, 44]]

    two = np.zeros(n, bool)
    two[5:10] = True
    _video(tmp_path / "two", small_corpus, 3, name="two", second_face=two)
    with pytest.raises(CorpusError, match=r"several faces in frames 5-9 "):
        run(import_corpus("video", tmp_path / "two", tmp_path / "o3", labels=tmp_path / "lost"))


def test_subtitles_or_pauses_cut_a_long_video(small_corpus, tmp_path):
    """Two sentences back to back in one video, cut by a WebVTT file (phones from the cue texts), or
    at the pause between them."""
    from vsynth.animation.portrait import talking_video

    a0, sr = small_corpus.audio(0)
    a1, _ = small_corpus.audio(1)
    gap = np.zeros(int(0.4 * sr), np.float32)
    audio = np.concatenate([a0, gap, a1])
    n0, n1 = (int(round(len(a) / sr * FPS)) for a in (a0, a1))
    ng = int(round(len(gap) / sr * FPS))
    op = np.concatenate([_opening(small_corpus, 0, n0), np.zeros(ng), _opening(small_corpus, 1, n1)])
    talking_video(tmp_path / "talk.mp4", op, fps=FPS, size=SIZE, audio=audio, sr=sr, head_motion=0.5)
    d0 = len(a0) / sr
    d1 = d0 + 0.4 + len(a1) / sr
    (tmp_path / "talk.vtt").write_text(
        f"WEBVTT\n\n1\n00:00:00.000 --> 00:00:{d0:06.3f}\n{small_corpus.sentences[0].text}\n\n"
        f"2\n00:00:{d0 + 0.4:06.3f} --> 00:00:{d1:06.3f}\n<v Eileen>{small_corpus.sentences[1].text}\n")
    c = load_corpus(run(import_corpus("video", tmp_path / "talk.mp4", tmp_path / "out")))
    assert [s.id for s in c.sentences] == ["talk_001", "talk_002"]
    assert c.sentences[1].text == small_corpus.sentences[1].text
    assert abs(c.sentences[0].n_frames - n0) <= 2 and abs(c.sentences[1].n_frames - n1) <= 2
    r = c.regions
    F = c.sentence_frames(1)
    ap = np.linalg.norm(F[:, r["landmark_upper_lip"][0]] - F[:, r["landmark_lower_lip"][0]], axis=1)
    m = min(len(ap), n1)
    assert np.corrcoef(ap[:m], op[n0 + ng:n0 + ng + m])[0, 1] >= 0.9
    # without subtitles, a text of two lines cuts the video at its longest pause
    (tmp_path / "talk.vtt").unlink()
    (tmp_path / "talk.txt").write_text(f"{small_corpus.sentences[0].text}\n{small_corpus.sentences[1].text}\n")
    c = load_corpus(run(import_corpus("video", tmp_path / "talk.mp4", tmp_path / "out2")))
    assert [s.text for s in c.sentences] == [small_corpus.sentences[0].text, small_corpus.sentences[1].text]
    assert abs(c.sentences[0].n_frames / FPS - (d0 + 0.2)) < 0.4
    (tmp_path / "talk.txt").write_text("one\ntwo\nthree\nfour\nfive\nsix\nseven\neight\nnine\nten\n")
    with pytest.raises(CorpusError, match="10 sentences but the audio has only"):
        run(import_corpus("video", tmp_path / "talk.mp4", tmp_path / "out3"))


def test_cli_and_bad_input(capture, tmp_path, capsys, monkeypatch):
    from vsynth.cli import main

    folder, _ = capture
    one = folder / next(iter(capture[1]))
    assert main(["corpus", "import", "video", str(one.with_suffix(".mp4")), "-o", str(tmp_path / "c"),
                 "--ipd", "60", "--smooth", "0", "-q"]) == 0
    c = load_corpus(tmp_path / "c")
    assert c.n_sentences == 1 and c.manifest["provenance"]["options"]["ipd_mm"] == 60
    capsys.readouterr()
    (tmp_path / "notes.txt").write_text("not a video")
    assert main(["corpus", "import", "video", str(tmp_path / "notes.txt"), "-o", str(tmp_path / "d"), "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "notes.txt" in err[0] and "not a video file" in err[0]
    with pytest.raises(SystemExit) as exit_:  # a video option on another kind: argparse rejects it
        main(["corpus", "import", "ema", str(folder), "-o", str(tmp_path / "e"), "--ipd", "60"])
    assert exit_.value.code == 2 and "--ipd" in capsys.readouterr().err
    with pytest.raises(ParameterError, match="--ipd applies to the video importer"):
        import_corpus("ema", folder, tmp_path / "e", ipd_mm=60)
    with pytest.raises(ParameterError, match="--ipd"):
        import_corpus("video", folder, tmp_path / "f", ipd_mm=-3)
    # without mediapipe the command names the extra to install
    monkeypatch.setitem(sys.modules, "mediapipe.python.solutions", None)
    monkeypatch.setitem(sys.modules, "mediapipe.python", None)
    assert main(["corpus", "import", "video", str(folder), "-o", str(tmp_path / "g")]) == 2
    assert "pip install 'vsynth[video]'" in capsys.readouterr().err


def test_texts_beside_and_manifest_is_json(imported):
    m = json.loads((imported.path / "manifest.json").read_text())
    assert m["speaker"]["facemesh_landmarks"][:3] == [0, 1, 2] and m["speaker"]["units"].startswith("mm")


def test_a_face_too_small(tmp_path):
    from vsynth.animation.portrait import talking_video

    sr = 16000
    audio = (0.05 * np.random.default_rng(0).normal(size=int(1.2 * sr))).astype(np.float32)
    talking_video(tmp_path / "far.mp4", np.linspace(0, 1, 30), fps=FPS, size=40, audio=audio, sr=sr, head_motion=0)
    (tmp_path / "far.lab").write_text("0 1.2 sil\n")
    with pytest.raises(CorpusError, match=r"far.mp4: the face is too small in frames 0-29 .*at least 12 px"):
        run(import_corpus("video", tmp_path / "far.mp4", tmp_path / "out"))
    assert not (tmp_path / "out").exists()


def test_closing_the_job_cancels_and_leaves_nothing(capture, tmp_path):
    folder, _ = capture
    job = import_corpus("video", folder, tmp_path / "out")
    for p in job:
        if p.fraction > 0.2:  # the first sentence is written, the second being tracked
            break
    job.close()
    assert not (tmp_path / "out").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out")]
