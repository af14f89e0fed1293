"""Import talking-face video: MediaPipe FaceMesh landmarks of the lower face (see docs/importing.md).

SRC is a video file or a folder of them (``.mp4 .mov .m4v .mkv .avi .webm``).  Each video is one
sentence, unless a subtitle file beside it (``<stem>.srt`` or ``<stem>.vtt``) cuts it into one
sentence per cue (ids ``<stem>_001``...; the cue text is the sentence text), or a ``<stem>.txt``
of several lines (one sentence per line) cuts it at its longest pauses (:func:`silence_cuts`).  The audio is a WAV
(or FLAC...) beside the video, else the video's own audio track.  Phones come from a label file per
sentence (``<id>.lab``, TextGrid... beside the video or in ``--labels``), else from the sentence
text (``texts.csv``/``sentences.txt`` in the folder, ``<stem>.txt`` beside the video, or the cue)
through the forced aligner :func:`vsynth.align.align_text`.

Per frame (decoded with PyAV, streamed: one sentence in memory at a time):

1. **Landmarks.**  FaceMesh in tracking mode, 478 points (:class:`.facemesh.FaceTracker`), in two passes:
   the first steadies the video (each frame turned, scaled and shifted in the image plane so the face
   keeps still, :mod:`.steady`), the second tracks the steadied frames.
2. **Checks.**  A frame with several faces, or a face whose pupils are less than
   :data:`MIN_IPD_PX` pixels apart, is an error naming the frame ranges.  Frames without a face
   are filled by linear interpolation when the gap lasts at most ``max_gap_s`` (default 0.25 s;
   the gaps are listed in the manifest under ``provenance.face_lost``); longer gaps are an error.
3. **Head pose.**  A similarity Procrustes fit (Umeyama) of stable landmarks to the corpus reference
   removes head motion and distance to the camera.  The stable set is chosen on the first sentence:
   the upper-face landmarks that vary least once the head is removed (see ``_Pose``), never the
   lower face, whose articulation would leak into the head pose.  Each coordinate of each stable landmark
   weighs by the inverse of its variance over the first sentence (the tracker holds some points, and some
   axes, steadier than others; :func:`.facemesh.weighted_similarity_fit`).  The reference is the mean face of
   the first sentence, turned upright and frontal (x between the inner eye corners, y up, z towards the
   camera, origin the nose tip).
4. **Scale.**  Millimetres: the reference's inter-pupillary distance is ``ipd_mm`` (default 63).
5. **Jitter.**  A Savitzky-Golay filter (polynomial order 2, window ``smooth_s`` seconds, default
   0.2 s = 5 frames at 25 fps, rounded to an odd frame count >= 5; 0 turns it off) along time.
   Its effect on lip-aperture peaks is measured in ``benchmarks/bench_import.py``.
6. **Rate.**  Linear interpolation at ``i / fps`` (default: the video's frame rate), as many
   frames as the sentence's audio lasts.

The corpus keeps :data:`.facemesh.LOWER_FACE` (210 points: nose base, cheeks, lips, jaw line,
chin) with triangles from MediaPipe's tesselation; regions ``lip`` (the lip contours and the
points between them), ``landmark_upper_lip``/``landmark_lower_lip`` (inner-lip midpoints, whose
distance is the lip aperture), ``chin``, ``landmark_chin``, ``nose``, ``landmark_nose``,
``upper``/``lower`` (above/below the mouth corners).  Jaw extremes are the means of the 5 frames
with the smallest and largest chin-to-nose distance.
"""

from __future__ import annotations

import heapq
import tempfile
from pathlib import Path

import numpy as np

from vsynth.corpus.importers import facemesh as fmesh
from vsynth.corpus.importers import steady
from vsynth.corpus.importers.common import (
    SentenceData,
    frame_tolerance_s,
    natural_key,
    positive_fps,
    provenance,
    read_texts,
    sentence_segments,
    stream_corpus,
)
from vsynth.corpus.importers.regions import inside_polygon
from vsynth.corpus.importers.videoio import (
    SUBTITLE_SUFFIXES,
    Cue,
    decode_frames,
    extract_audio,
    frame_ranges,
    read_audio,
    read_cues,
    runs,
    silence_cuts,
    text_lines,
)
from vsynth.errors import CorpusError, ParameterError
from vsynth.io.kinds import AUDIO_SUFFIXES, LABEL_SUFFIXES, find_by_stem
from vsynth.jobs import Progress

__all__ = ["MIN_IPD_PX", "VIDEO_SUFFIXES", "import_video"]

from vsynth.io.kinds import VIDEO_SUFFIXES  # noqa: E402  (re-exported)

MIN_IPD_PX = 12.0
"""Smallest accepted distance between the pupils, in pixels (a face about 30 px wide)."""
N_EXTREME = 5
STABLE_SHARE = 0.35
MIN_STABLE = 24
WEIGHT_ROUNDS = 3


def _savgol(x: np.ndarray, rate: float, smooth_s: float) -> np.ndarray:
    if smooth_s <= 0:
        return x
    from scipy.signal import savgol_filter

    win = max(5, int(round(smooth_s * rate)) // 2 * 2 + 1)
    if win > len(x):
        win = len(x) if len(x) % 2 else len(x) - 1
    if win < 5:
        return x
    return savgol_filter(x, win, 2, axis=0, mode="interp")


class _Pose:
    """Corpus reference face and the per-frame normalisation onto it.

    The rigid fit uses landmarks that articulation does not move, chosen from the data: starting from
    :data:`.facemesh.STABLE`, of the landmarks above the upper lip (nose, cheekbones, eyes, brows,
    forehead) those that move least over the first sentence once the head is removed, counting twice
    what of their motion follows the mouth's opening (:data:`STABLE_SHARE` of them, at least
    :data:`MIN_STABLE`), become the set, three times over.  Blinking lids, raised brows, the tracker's
    noisier points and those it drags along with the jaw drop out; the many that are left average its
    jitter out of the head pose, and the nose, near the mouth, holds its pitch.  The fit then weighs each
    of their coordinates by the inverse of its variance about the reference (:data:`WEIGHT_ROUNDS` rounds of
    fit and variance): the maximum-likelihood pose when the tracker's errors are independent.
    """

    def __init__(self, faces: np.ndarray, ipd_mm: float):
        stable = list(fmesh.STABLE)
        ref = faces[0]
        # candidates: every landmark above the upper lip (nose, cheekbones, eyes, brows, forehead)
        up_dir = ref[fmesh.FOREHEAD] - ref[fmesh.CHIN_TIP]
        up_dir /= np.linalg.norm(up_dir)
        lip_top = (ref[list(fmesh.LIP_OUTER)] @ up_dir).max()
        height = (ref[fmesh.FOREHEAD] - ref[fmesh.CHIN_TIP]) @ up_dir
        candidates = np.flatnonzero(ref[:468] @ up_dir > lip_top + 0.04 * height)
        for _ in range(3):
            for _ in range(2):
                s, R, t = fmesh.similarity_fit(faces[:, stable], ref[stable])
                X = s[:, None, None] * np.einsum("tij,tkj->tki", R, faces) + t[:, None]
                ref = X.mean(0)
            # how much each landmark moves with the articulation (the lower lip's drop below the nose)
            # beyond its jitter: regression on the opening, in pixels of motion per frame
            opening = X[:, 14, 1] - X[:, 1, 1]
            o = (opening - opening.mean()) / max(opening.std(), 1e-9)
            D = X[:, candidates] - ref[candidates]
            coupled = np.linalg.norm(np.einsum("t,tkd->kd", o, D) / len(o), axis=1)
            spread = np.sqrt((D ** 2).sum(2).mean(0)) + 2.0 * coupled
            keep = max(MIN_STABLE, int(STABLE_SHARE * len(candidates)))
            stable = sorted(candidates[np.argsort(spread)[:keep]].tolist())
        self.stable = stable
        # the tracker's error differs from landmark to landmark and from axis to axis (depth is inferred
        # otherwise than the image position): each coordinate weighs by the inverse of its variance about the
        # reference once the head is removed, so the pose follows the coordinates the tracker holds steadiest
        self.weights = np.ones((len(stable), 3))
        for _ in range(WEIGHT_ROUNDS):
            X = _apply(fmesh.weighted_similarity_fit(faces[:, stable], ref[stable], self.weights), faces)
            ref = X.mean(0)
            var = ((X[:, stable] - ref[stable]) ** 2).mean(0)
            self.weights = 1.0 / np.maximum(var, 1e-6 * var.mean())
            self.weights /= self.weights.mean()
        self.ref_stable = ref[stable]
        self.F, self.origin = fmesh.frontal_frame(ref)
        ipd = float(np.linalg.norm(ref[fmesh.PUPILS[0]] - ref[fmesh.PUPILS[1]]))
        self.mm = ipd_mm / ipd
        self.ref_ipd_px = ipd

    def normalise(self, faces: np.ndarray) -> np.ndarray:
        """[T, 478, 3] pixels -> [T, 478, 3] mm in the frontal reference frame."""
        X = _apply(fmesh.weighted_similarity_fit(faces[:, self.stable], self.ref_stable, self.weights), faces)
        return (X - self.origin) @ self.F.T * self.mm


def _apply(pose, faces: np.ndarray) -> np.ndarray:
    """Per-frame similarity transforms (scale, R, t) applied to points [T, n, 3]."""
    s, R, t = pose
    return s[:, None, None] * np.einsum("tij,tkj->tki", R, faces) + t[:, None]


def _regions(mean: np.ndarray) -> dict[str, np.ndarray]:
    pos = {v: i for i, v in enumerate(fmesh.LOWER_FACE)}

    def sub(ids):
        return np.array(sorted(pos[i] for i in ids if i in pos), np.int64)

    outer = sub(fmesh.LIP_OUTER)
    contour = [pos[i] for i in fmesh.LIP_OUTER]
    inside = np.flatnonzero(inside_polygon(mean[:, :2], mean[contour, :2]))
    lip = np.union1d(np.union1d(outer, sub(fmesh.LIP_INNER)), inside)
    corner_y = mean[[pos[i] for i in fmesh.MOUTH_CORNERS], 1].mean()
    lower = np.flatnonzero(mean[:, 1] < corner_y)
    upper = np.flatnonzero(mean[:, 1] >= corner_y)
    return {"lip": lip, "landmark_upper_lip": sub([fmesh.UPPER_LIP_MID]),
            "landmark_lower_lip": sub([fmesh.LOWER_LIP_MID]), "chin": sub(fmesh.CHIN),
            "landmark_chin": sub([fmesh.CHIN_TIP]), "nose": sub(fmesh.NOSE), "landmark_nose": sub([fmesh.NOSE_TIP]),
            "upper": upper, "lower": lower, "mouth_corners": sub(fmesh.MOUTH_CORNERS)}


def _discover(src: Path) -> list[Path]:
    if src.is_file():
        if src.suffix.lower() not in VIDEO_SUFFIXES:
            raise CorpusError(f"not a video file (expected {', '.join(VIDEO_SUFFIXES)})", path=src)
        return [src]
    vids = [p for p in src.iterdir() if p.is_file() and not p.name.startswith(".")
            and p.suffix.lower() in VIDEO_SUFFIXES]
    if not vids:
        raise CorpusError(f"no video files found (expected {', '.join(VIDEO_SUFFIXES)})", path=src)
    return sorted(vids, key=lambda p: natural_key(p.name))


def import_video(source, output, *, fps=None, labels=None, ipd_mm=63.0, max_gap_s=0.25, smooth_s=0.2,
                 licence=None, force=False, lip_index=None, **_ignored):
    """Import talking-face video (checks now, returns the job: a generator yielding Progress,
    returning the corpus path).  See the module docstring for the method.

    Parameters
    ----------
    source : path-like
        A video file or a folder of videos.
    output : path-like
    fps : float, optional
        Output frame rate (default: the first video's rate).
    labels : path-like, optional
        Folder of phone label files named by sentence id.
    ipd_mm : float
        The speaker's inter-pupillary distance in millimetres (sets the metric scale).
    max_gap_s : float
        Longest run of frames without a face that is interpolated, in seconds.
    smooth_s : float
        Savitzky-Golay window in seconds (0: no smoothing).
    licence : str, optional
    force : bool
    """
    if lip_index is not None:
        raise ParameterError("--lip-index does not apply to video: its regions come from the FaceMesh landmarks")
    fmesh.require_mediapipe()
    import av  # noqa: F401  (PyAV is part of the same extra)

    src = Path(source)
    fps = None if fps is None else positive_fps(fps)
    ipd_mm, max_gap_s, smooth_s = _check_numbers(ipd_mm, max_gap_s, smooth_s)
    labels_dir = None if labels is None else Path(labels)
    if labels_dir is not None and not labels_dir.is_dir():
        raise CorpusError("the --labels folder does not exist", path=labels_dir)
    videos = _discover(src)
    folder = src if src.is_dir() else src.parent
    texts = read_texts(folder)
    plan = _plan(videos)
    total = sum(len(s) for _, s in plan)
    opts = {"fps": fps, "labels": labels, "ipd_mm": ipd_mm, "max_gap_s": max_gap_s, "smooth_s": smooth_s,
            "filter": f"Savitzky-Golay, order 2, {smooth_s:g} s" if smooth_s > 0 else "none"}
    prov = provenance("video", src, opts)
    prov["face_lost"] = []
    speaker = {"name": (src if src.is_dir() else src.parent).resolve().name,
               "capture": "talking-face video, MediaPipe FaceMesh 478-point landmarks (lower-face subset)",
               "units": "mm (inter-pupillary distance)", "facemesh_landmarks": list(fmesh.LOWER_FACE)}
    run = _VideoSentences(plan, total, fps=fps, labels_dir=labels_dir, folder=folder, texts=texts, ipd_mm=ipd_mm,
                          max_gap_s=max_gap_s, smooth_s=smooth_s, prov=prov, speaker=speaker)

    def job():
        with tempfile.TemporaryDirectory(prefix="vsynth-video-") as tmp:
            yield Progress("import", 0.0, f"tracking faces in {len(videos)} video(s)")
            return (yield from stream_corpus(
                output, run.sentences(Path(tmp)), total=total, fps=lambda: run.state["fps"], provenance=prov,
                licence=licence, speaker=speaker, name=speaker["name"], force=force,
                faces=fmesh.lower_face_triangles(), regions=_regions, on_sentence=run.extremes,
                before_close=run.jaw, where=src))

    return job()


def _check_numbers(ipd_mm, max_gap_s, smooth_s) -> tuple[float, float, float]:
    """``ipd_mm`` positive, ``max_gap_s`` and ``smooth_s`` non-negative, all finite; as floats."""
    for name, value in (("--ipd", ipd_mm), ("--max-gap", max_gap_s), ("--smooth", smooth_s)):
        try:
            ok = float(value) >= 0 and np.isfinite(float(value)) and (name != "--ipd" or float(value) > 0)
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise ParameterError(f"{name}={value!r} must be a {'positive' if name == '--ipd' else 'non-negative'} "
                                 f"number ({'mm' if name == '--ipd' else 'seconds'})")
    return float(ipd_mm), float(max_gap_s), float(smooth_s)


def _plan(videos: list[Path]) -> list[tuple[Path, list[tuple[str, Cue | None]]]]:
    """Per video, its sentences: (id, cue or None); cues at -1 s ("silence") are found in the audio later."""
    plan = []
    for v in videos:
        sub = find_by_stem(v.stem, [v.parent], SUBTITLE_SUFFIXES)
        lines = text_lines(v) if sub is None else []
        if sub is not None:
            cues = read_cues(sub)
            plan.append((v, [(f"{v.stem}_{k + 1:03d}", c) for k, c in enumerate(cues)]))
        elif len(lines) > 1:
            plan.append((v, [(f"{v.stem}_{k + 1:03d}", Cue(-1.0, -1.0, t)) for k, t in enumerate(lines)]))
        else:
            plan.append((v, [(v.stem, None)]))
    return plan


class _VideoSentences:
    """The sentences of a video import, tracked frame by frame, and what the import gathers on the way:
    the reference pose and output rate (``state``), the face-lost gaps (in the provenance) and the most
    closed and most open frames (the jaw extremes)."""

    def __init__(self, plan, total: int, *, fps: float | None, labels_dir: Path | None, folder: Path, texts: dict,
                 ipd_mm: float, max_gap_s: float, smooth_s: float, prov: dict, speaker: dict):
        self.plan, self.total, self.fps, self.labels_dir, self.folder = plan, total, fps, labels_dir, folder
        self.texts, self.ipd_mm, self.max_gap_s, self.smooth_s = texts, ipd_mm, max_gap_s, smooth_s
        self.prov, self.speaker = prov, speaker
        self.state: dict = {}
        self.subset = list(fmesh.LOWER_FACE)
        pos = {v: i for i, v in enumerate(self.subset)}
        self.chin, self.nose = pos[fmesh.CHIN_TIP], pos[fmesh.NOSE_TIP]
        self.closed: list = []  # heaps of (+-opening, counter, frame): the most closed and most open frames
        self.opened: list = []

    def sentences(self, tmp: Path):
        """Decode and track each video, yielding each sentence (and progress within long videos)."""
        for video, items in self.plan:
            audio_path = find_by_stem(video.stem, [video.parent], AUDIO_SUFFIXES)
            if audio_path is None:
                audio_path = tmp / f"{video.stem}.wav"
                extract_audio(video, audio_path)
            if items[0][1] is not None and items[0][1].start < 0:
                cuts = silence_cuts(audio_path, len(items))
                items = [(sid, Cue(a, b, c.text)) for (sid, c), a, b in zip(items, cuts[:-1], cuts[1:])]
            sims = yield from self.steadying(video, items)
            frames = decode_frames(video)
            rate = fps_video = next(frames)
            k = 0
            recs: list = []
            with fmesh.FaceTracker() as tracker:
                for num, t, rgb in frames:
                    if rate is None:
                        rate = fps_video = 25.0
                    if num < len(sims):
                        rgb = steady.steady_frame(rgb, sims[num])
                    while k < len(items) and items[k][1] is not None and t >= items[k][1].end:
                        yield self.finish(video, items[k][0], items[k][1], recs, rate, audio_path)
                        recs, k = [], k + 1
                    if k >= len(items):
                        break
                    lm = tracker.process(rgb)
                    if num % 100 == 0:  # progress (and a chance to cancel) within long videos
                        yield Progress("import", 0.97 * self.state.get("done", 0) / max(self.total, 1),
                                       f"{video.name}: frame {num} ({t:.0f} s)")
                    cue = items[k][1]
                    if cue is None or t >= cue.start:
                        recs.append((num, t, lm))
                while k < len(items):
                    yield self.finish(video, items[k][0], items[k][1], recs, fps_video or 25.0, audio_path)
                    recs, k = [], k + 1
            if audio_path.parent == tmp:
                audio_path.unlink()

    def steadying(self, video: Path, items: list):
        """The first tracking pass (:mod:`.steady`): the image similarities that steady each frame of
        ``video`` (up to its last cue's end), yielding progress on the way."""
        end = items[-1][1].end if items[-1][1] is not None and items[-1][1].end >= 0 else np.inf
        frames = decode_frames(video)
        rate = next(frames) or 25.0
        step = steady.first_pass_step(rate)
        pts = []
        with fmesh.FaceTracker() as tracker:
            for num, t, rgb in frames:
                if t >= end:
                    break
                pts.append(steady.stable_points(tracker.process(rgb)) if num % step == 0 else steady.UNSEEN)
                if num % 100 == 0:
                    yield Progress("import", 0.97 * self.state.get("done", 0) / max(self.total, 1),
                                   f"{video.name}: steadying, frame {num} ({t:.0f} s)")
        frames.close()
        return steady.image_similarities(np.array(pts).reshape(-1, len(fmesh.STABLE), 2), rate)

    def finish(self, video: Path, sid: str, cue: Cue | None, recs: list, rate: float,
               audio_path: Path) -> SentenceData:
        """One sentence from its tracked frames ``recs``: checked, gaps filled, normalised, resampled."""
        nums, t, ft, faces, lost = _tracked_faces(video, sid, cue, recs)
        self.prov["face_lost"].extend(_fill_lost(video, sid, nums, t, ft, faces, lost, self.max_gap_s))
        if "pose" not in self.state:
            self.state["pose"] = _Pose(faces[~lost], self.ipd_mm)
            self.speaker["reference_ipd_px"] = round(self.state["pose"].ref_ipd_px, 2)
        norm = self.state["pose"].normalise(faces)
        pts = norm[:, self.subset]
        pts = _savgol(pts.reshape(len(pts), -1), rate, self.smooth_s).reshape(pts.shape)
        audio, sr, t0 = _sentence_audio(video, sid, cue, audio_path, t, rate)
        out_fps = self.state.setdefault("fps", self.fps or rate)
        n_out = max(2, int(round(len(audio) / sr * out_fps)))
        frames = _resample(pts, t - t0, n_out, out_fps)
        lab = (find_by_stem(sid, [self.labels_dir], LABEL_SUFFIXES) if self.labels_dir is not None else
               find_by_stem(sid, [video.parent, self.folder / "lab", self.folder / "labels"], LABEL_SUFFIXES))
        text, split = self.sentence_text(sid, video.stem, cue)
        segs = sentence_segments(sid, audio, sr, label_path=lab, text=text, where=video)
        return SentenceData(sid, text, frames, audio, sr, segs, split, str(video))

    def sentence_text(self, sid: str, stem: str, cue: Cue | None) -> tuple[str, str]:
        """(text, split) of a sentence: from texts.csv, else the cue, else ``<stem>.txt``."""
        info = self.texts.get(sid, {})
        if info.get("text"):
            return info["text"], info.get("split", "train")
        if cue is not None and cue.text:
            return cue.text, info.get("split", "train")
        txt = find_by_stem(stem, [self.folder], (".txt",)) if cue is None else None
        if txt is None:
            return "", info.get("split", "train")
        from vsynth.io.read import read_text

        return read_text(txt, kind="text", error=CorpusError, what="a transcript").strip(), info.get("split", "train")

    def extremes(self, sent, frames, first: int, count: int) -> None:
        """Keep the :data:`N_EXTREME` most closed and most open frames so far (chin to nose)."""
        self.state["done"] = count
        opening = np.linalg.norm(frames[:, self.chin] - frames[:, self.nose], axis=1)
        for f in np.argsort(opening)[:N_EXTREME]:
            heapq.heappush(self.closed, (-float(opening[f]), first + int(f), frames[f]))
            if len(self.closed) > N_EXTREME:
                heapq.heappop(self.closed)
        for f in np.argsort(opening)[-N_EXTREME:]:
            heapq.heappush(self.opened, (float(opening[f]), first + int(f), frames[f]))
            if len(self.opened) > N_EXTREME:
                heapq.heappop(self.opened)

    def jaw(self, writer) -> None:
        """Write the jaw extremes: the means of the most closed and the most open frames."""
        writer.set_jaw_extremes(np.mean([c[2] for c in self.closed], 0), np.mean([o[2] for o in self.opened], 0))


def _tracked_faces(video: Path, sid: str, cue: Cue | None, recs: list):
    """(frame numbers, times, time of each frame number, faces [n, 478, 3] px, face lost) of tracked frames,
    refusing none, several faces, no face at all or a face too small."""
    if not recs:
        raise CorpusError(f"sentence {sid!r}: no video frames" + (f" between {cue.start:.2f} and {cue.end:.2f} s"
                                                                   if cue else ""), path=video)
    nums = np.array([r[0] for r in recs])
    t = np.array([r[1] for r in recs])
    nfaces = np.array([len(r[2]) for r in recs])
    ft = np.zeros(nums.max() + 1)
    ft[nums] = t
    multi = nums[nfaces > 1]
    if len(multi):
        raise CorpusError(f"several faces in {frame_ranges(multi, ft)} (counting from 0): crop the video to one "
                          "speaker", path=video)
    lost = nfaces == 0
    if lost.all():
        raise CorpusError(f"sentence {sid!r}: no face found in any frame", path=video)
    faces = np.full((len(recs), 478, 3), np.nan)
    for k, r in enumerate(recs):
        if len(r[2]):
            faces[k] = r[2][0]
    ipd = np.linalg.norm(faces[:, fmesh.PUPILS[0]] - faces[:, fmesh.PUPILS[1]], axis=1)
    small = ~lost & (ipd < MIN_IPD_PX)
    if small.any():
        raise CorpusError(f"the face is too small in {frame_ranges(nums[small], ft)}: the pupils are "
                          f"{np.nanmin(ipd[small]):.1f} px apart, at least {MIN_IPD_PX:g} px are needed "
                          "(film closer or at a higher resolution)", path=video)
    return nums, t, ft, faces, lost


def _fill_lost(video: Path, sid: str, nums, t, ft, faces: np.ndarray, lost, max_gap_s: float) -> list[dict]:
    """Interpolate the faces of frames where it was lost (in place), refusing gaps longer than ``max_gap_s``;
    returns the gaps filled, for the provenance."""
    gaps = runs(lost)
    long = [(a, b) for a, b in gaps if (t[min(b + 1, len(t) - 1)] - t[max(a - 1, 0)]) > max_gap_s + 1e-9]
    if long:
        rng = np.concatenate([np.arange(a, b + 1) for a, b in long])
        raise CorpusError(f"the face is lost for longer than {max_gap_s:g} s in {frame_ranges(nums[rng], ft)}: "
                          "cut these stretches out or raise --max-gap", path=video)
    filled = []
    if gaps:
        ok = ~lost
        flat = faces.reshape(len(faces), -1)
        for j in range(flat.shape[1]):
            flat[lost, j] = np.interp(t[lost], t[ok], flat[ok, j])
        for a, b in gaps:
            filled.append({"sentence": sid, "video": video.name, "frames": [int(nums[a]), int(nums[b])],
                           "seconds": [round(float(t[a]), 3), round(float(t[b]), 3)]})
    return filled


def _sentence_audio(video: Path, sid: str, cue: Cue | None, audio_path: Path, t: np.ndarray, rate: float):
    """(audio, rate, start in s) of a sentence: the whole file, or the cue's stretch; it must match the video."""
    t0, t1 = (0.0, None) if cue is None else (cue.start, cue.end)
    audio, sr = read_audio(audio_path, None if cue is None else t0, t1)
    audio_s = len(audio) / sr
    video_s = (t[-1] - t[0]) + 1.0 / rate if cue is None else audio_s
    if cue is None and abs(video_s - audio_s) > max(frame_tolerance_s(rate), 0.1):
        raise CorpusError(f"sentence {sid!r}: the video lasts {video_s:.3f} s but its audio "
                          f"({audio_path.name}) {audio_s:.3f} s", path=video)
    if cue is not None and t[-1] + 1.0 / rate < t0 + audio_s - 0.1:
        raise CorpusError(f"sentence {sid!r}: the video ends at {t[-1] + 1.0 / rate:.2f} s, before its cue "
                          f"({t0:.2f}-{t0 + audio_s:.2f} s)", path=video)
    return audio, sr, t0


def _resample(pts: np.ndarray, rel: np.ndarray, n_out: int, out_fps: float) -> np.ndarray:
    """Points [n, v, 3] at times ``rel`` (s), linearly interpolated at ``i / out_fps`` for ``n_out`` frames."""
    flat = pts.reshape(len(pts), -1)
    tq = np.arange(n_out) / out_fps
    frames = np.empty((n_out, flat.shape[1]), np.float32)
    for j in range(flat.shape[1]):
        frames[:, j] = np.interp(tq, rel, flat[:, j])
    return frames.reshape(n_out, pts.shape[1], 3)
