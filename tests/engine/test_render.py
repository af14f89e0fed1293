"""Offscreen rendering and MP4 export: frame count, fps, size, codec and the audio track."""

from __future__ import annotations

import numpy as np
import pytest

from vsynth.animation.render import (
    MeshRenderer,
    frame_labels,
    playback_result,
    render_frames,
    render_video,
    render_video_job,
)
from vsynth.animation.video import probe_video
from vsynth.errors import Cancelled, VSynthError
from vsynth.jobs import run
from vsynth.speaker.generate import face_model, speak

N_FRAMES = 36
SIZE = (320, 240)


@pytest.fixture(scope="module")
def spoken():
    return speak("Put the big map on the wall.", rng=np.random.default_rng(5))


@pytest.fixture(scope="module")
def result(spoken):
    n = N_FRAMES
    start = int(np.argmax(spoken.articulation[:, 0])) - n // 2  # a stretch around the widest opening
    start = max(0, min(start, len(spoken.frames) - n))
    sr = spoken.sr
    from vsynth.io.labels import Segments

    seg = spoken.segments
    t0 = start / 60.0
    keep = seg.ends > t0
    segments = Segments(np.maximum(seg.starts[keep] - t0, 0), seg.ends[keep] - t0, np.array(seg.labels)[keep])
    audio = spoken.audio[int(round(t0 * sr)): int(round((start + n) / 60.0 * sr))]
    res = playback_result(spoken.frames[start:start + n], face_model().faces(), fps=60.0, audio=audio, sr=sr,
                          segments=segments)
    res.meta["jaw_deg"] = spoken.articulation[start:start + n, 0].tolist()
    return res


def test_frame_labels(result):
    labels = frame_labels(result.segments, result.n_frames, result.fps)
    assert len(labels) == result.n_frames
    seg = result.segments
    inside = [k for k in range(len(seg.labels)) if (seg.starts[k] + seg.ends[k]) / 2 * result.fps < result.n_frames]
    i = inside[len(inside) // 2]  # a segment whose centre lies in the clip (the segments run past its end)
    mid = int((seg.starts[i] + seg.ends[i]) / 2 * result.fps)
    assert labels[mid] == seg.labels[i]


def test_frames_show_the_mouth_opening(result):
    frames = list(render_frames(result, size=SIZE, labels=False))
    assert len(frames) == result.n_frames
    assert all(f.shape == (240, 320, 3) and f.dtype == np.uint8 for f in frames)
    jaw = np.array(result.meta["jaw_deg"])
    lo, hi = int(np.argmin(jaw)), int(np.argmax(jaw))
    diff = np.abs(frames[hi].astype(int) - frames[lo].astype(int)).sum(2)
    assert (diff > 30).mean() > 0.01  # the face changed visibly ...
    assert diff[:20].max() == 0 and diff[:, :20].max() == 0  # ... and the background did not
    face_px = (np.abs(frames[lo].astype(int) - frames[lo][0, 0].astype(int)).sum(2) > 30).mean()
    assert 0.2 < face_px < 0.9  # the camera frames the face


def test_side_by_side_with_labels_and_teeth(result):
    gen = render_frames(result, size=SIZE, side_by_side=True, labels=True, teeth=True)
    first = next(gen)
    gen.close()
    assert first.shape == (240, 640, 3)
    # real (truth) and synthetic are the same frames here: the two halves match below the captions
    assert np.abs(first[60:, :320].astype(int) - first[60:, 320:].astype(int)).mean() < 1.0
    plain = next(render_frames(result, size=SIZE, side_by_side=True, labels=False, teeth=True))
    assert np.abs(first[:30, :160].astype(int) - plain[:30, :160].astype(int)).max() > 100  # label burnt in


def test_side_by_side_needs_real_meshes(result):
    no_truth = playback_result(result.meshes, result.faces, fps=result.fps, audio=result.audio, sr=result.sr,
                               segments=result.segments)
    no_truth.truth = None
    with pytest.raises(VSynthError, match="ground truth"):
        next(render_frames(no_truth, size=SIZE, side_by_side=True))
    with pytest.raises(VSynthError, match="do not match"):
        next(render_frames(no_truth, size=SIZE, real=result.meshes[:, :100]))
    frames = render_frames(no_truth, size=SIZE, real=result.meshes[:5])  # shorter real: last frame holds
    assert next(frames).shape == (240, 640, 3)
    frames.close()


def test_projection_matches_the_render(result):
    face = face_model()
    v = result.meshes[0]
    with MeshRenderer(result.faces, len(v), size=SIZE, extent=v) as r:
        img = r.render([v])
        xy = r.project(v)
    bg = img[0, 0].astype(int)
    # the projected mesh vertices fall on the face, off-mesh corners on the background
    inside = (xy[:, 0] > 2) & (xy[:, 0] < SIZE[0] - 3) & (xy[:, 1] > 2) & (xy[:, 1] < SIZE[1] - 3)
    ring = face.ring[inside] > 3
    px = img[np.rint(xy[inside][ring, 1]).astype(int), np.rint(xy[inside][ring, 0]).astype(int)].astype(int)
    assert (np.abs(px - bg).sum(1) > 20).mean() > 0.95


def test_mp4_has_the_frames_fps_and_audio(result, tmp_path):
    out = render_video(result, tmp_path / "r.mp4", size=SIZE, labels=True)
    info = probe_video(out)
    assert info["n_frames"] == result.n_frames
    assert info["fps"] == pytest.approx(result.fps)
    assert info["seconds"] == pytest.approx(result.n_frames / result.fps, abs=1e-3)
    assert (info["width"], info["height"]) == SIZE
    assert info["video_codec"] == "h264" and info["pix_fmt"] == "yuv420p"
    assert info["has_audio"] and info["audio_codec"] == "aac" and info["audio_sr"] == result.sr
    assert info["audio_seconds"] == pytest.approx(len(result.audio) / result.sr, abs=0.025)
    assert [p.name for p in tmp_path.iterdir()] == ["r.mp4"]


def test_odd_sizes_become_even_and_silent_video_has_no_audio(result, tmp_path):
    short = playback_result(result.meshes[:6], result.faces, fps=30.0, audio=result.audio, sr=result.sr,
                            segments=result.segments)
    out = render_video(short, tmp_path / "odd.mp4", size=(161, 121), audio=False, labels=False)
    info = probe_video(out)
    assert (info["width"], info["height"]) == (162, 122)
    assert info["n_frames"] == 6 and info["fps"] == pytest.approx(30.0) and not info["has_audio"]


def test_cancel_removes_the_partial_file(result, tmp_path):
    job = render_video_job(result, tmp_path / "c.mp4", size=SIZE)
    for _ in range(3):
        next(job)
    job.close()
    assert list(tmp_path.iterdir()) == []
    calls = []
    with pytest.raises(Cancelled):
        run(render_video_job(result, tmp_path / "c.mp4", size=SIZE), calls.append, lambda: len(calls) >= 2)
    assert list(tmp_path.iterdir()) == []


def test_refuses_to_overwrite(result, tmp_path):
    (tmp_path / "x.mp4").write_bytes(b"keep")
    with pytest.raises(VSynthError, match="already exists"):
        render_video(result, tmp_path / "x.mp4", size=SIZE)
    assert (tmp_path / "x.mp4").read_bytes() == b"keep"
    with pytest.raises(VSynthError):
        render_video(result, tmp_path / "y.mp4", size=(4, 4))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.mp4"]


def test_cli_render(result, tmp_path, capsys):
    from vsynth.cli import main

    res = result.save(tmp_path / "r.npz")
    assert main(["render", str(res), "-o", str(tmp_path / "v.mp4"), "--size", "160x120", "--side-by-side",
                 "--labels", "-q"]) == 0
    info = probe_video(tmp_path / "v.mp4")
    assert (info["width"], info["height"], info["n_frames"]) == (320, 120, result.n_frames)
    assert main(["export", str(res), "-f", "mp4", "-o", str(tmp_path / "v.mp4"), "-q"]) == 2
    assert "already exists" in capsys.readouterr().err


def test_the_video_renderer_leaves_the_windows_made_after_it_as_they_were(monkeypatch):
    """The renderer draws into an off-screen EGL window, and only it: every window the process makes later
    (the studio's views embedded in Qt, which abort as EGL windows) is the kind it was before a video was
    rendered, and the variable that picks the kind is as it was."""
    import os
    import sys

    from vsynth.animation.render import MeshRenderer, pyvista

    monkeypatch.delenv("VTK_DEFAULT_OPENGL_WINDOW", raising=False)
    pv = pyvista()

    def kind() -> str:
        p = pv.Plotter(off_screen=True, window_size=(16, 16))
        try:
            return p.ren_win.GetClassName()
        finally:
            p.close()

    before = kind()
    with MeshRenderer(np.array([[0, 1, 2]]), 3, size=(64, 48)) as r:
        if sys.platform.startswith("linux"):
            assert r.plotter.ren_win.GetClassName() == "vtkEGLRenderWindow"
    assert "VTK_DEFAULT_OPENGL_WINDOW" not in os.environ
    assert kind() == before != "vtkEGLRenderWindow"
