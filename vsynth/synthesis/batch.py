"""Batch synthesis: many utterances through one model, in-process or on a Dask cluster.

:func:`read_batch` reads the list (a CSV with an ``audio`` column and optional ``id``, ``labels`` and
``text`` columns, paths relative to the CSV; or a folder of audio files, each with a label file or a
``.txt`` transcript of the same name beside it, or neither: phones recognised).  :func:`batch_job` sends the
model to the workers once, synthesises every row that has no result yet (so a re-run resumes), writes each
result atomically as ``OUT/ID.npz`` and ``OUT/summary.csv`` (timings and errors, one row per utterance).
One bad row is an error in the summary, never the end of the batch.  The model's shape basis is written once,
as ``OUT/basis-DIGEST.npy`` (:func:`vsynth.synthesis.result.share_basis`), and each row's file names it rather
than holding a copy; a row stores its shape coefficients, not the meshes they give through that basis (which
:meth:`~vsynth.synthesis.result.Result.load` computes when they are used).
"""

from __future__ import annotations

import csv
import io
import os
import socket
import time
from dataclasses import dataclass
from pathlib import Path

from vsynth.errors import ParameterError, VSynthError
from vsynth.io.files import atomic_write_text, check_output_path, stale_temporaries
from vsynth.io.kinds import AUDIO_SUFFIXES, LABEL_SUFFIXES, TEXT_SUFFIXES, by_stem, pick_suffix
from vsynth.io.read import read_text
from vsynth.jobs import Progress

__all__ = ["BatchRow", "read_batch", "synthesise_row", "synthesise_rows", "batch_job", "SUMMARY", "SUMMARY_COLUMNS"]

SUMMARY = "summary.csv"
SUMMARY_COLUMNS = ("id", "status", "audio", "phones", "audio_s", "synthesis_s", "realtime_x", "frames", "output",
                   "worker", "error")
_MAX_ROWS = 1_000_000


@dataclass(frozen=True)
class BatchRow:
    """One utterance of a batch: its ``id`` (the output's name), audio, and label file or transcript."""

    id: str
    audio: str
    labels: str | None = None
    text: str | None = None


def read_batch(source) -> list[BatchRow]:
    """The rows of a batch list (CSV) or folder; one :class:`~vsynth.errors.ParameterError` line naming the
    file (and row) for anything wrong."""
    source = Path(source)
    if source.is_dir():
        rows = _folder_rows(source)
    elif source.is_file():
        rows = _csv_rows(source)
    else:
        raise ParameterError("no such batch list or folder", path=source)
    if not rows:
        raise ParameterError("the batch has no utterances (a CSV row per utterance, or audio files in the folder)",
                             path=source)
    seen = {}
    for i, r in enumerate(rows):
        if r.id in seen:
            raise ParameterError(f"id {r.id!r} appears twice (rows {seen[r.id] + 1} and {i + 1}); ids name the "
                                 "outputs, so they must differ", path=source)
        seen[r.id] = i
    return rows


def _folder_rows(folder: Path) -> list[BatchRow]:
    """The audio files of ``folder``, each with the label file (or else transcript) of its stem, as
    :func:`~vsynth.io.kinds.find_by_stem` finds them, from one listing of the folder (not one per file)."""
    entries = sorted(folder.iterdir())
    index = by_stem(entries)
    rows = []
    for p in entries:
        if p.suffix.lower() in AUDIO_SUFFIXES and p.is_file():
            labels = pick_suffix(index[p.stem], LABEL_SUFFIXES)
            text = None
            if labels is None:
                t = pick_suffix(index[p.stem], TEXT_SUFFIXES)
                text = read_text(t, kind="text", error=ParameterError).strip() or None if t else None
            rows.append(BatchRow(p.stem, str(p.resolve()), str(labels.resolve()) if labels else None, text))
    return rows


def _csv_rows(path: Path) -> list[BatchRow]:
    text = read_text(path, kind="csv", error=ParameterError, what="batch list")
    reader = csv.DictReader(io.StringIO(text))
    cols = [c.strip().lower() for c in reader.fieldnames or []]
    if "audio" not in cols:
        raise ParameterError(f"has no 'audio' column (columns: {', '.join(cols) or 'none'}); a batch list has "
                             "audio and optional id, labels, text", path=path)
    reader.fieldnames = cols
    rows, base = [], path.resolve().parent
    for n, rec in enumerate(reader, 2):
        if n > _MAX_ROWS:
            raise ParameterError(f"has more than {_MAX_ROWS} rows", path=path)
        get = {k: (v or "").strip() for k, v in rec.items() if k}
        if not get.get("audio"):
            raise ParameterError(f"row {n}: the audio column is empty", path=path)
        audio = base / get["audio"]
        labels = get.get("labels") or get.get("phones")
        rows.append(BatchRow(get.get("id") or audio.stem, str(audio), str(base / labels) if labels else None,
                             get.get("text") or None))
    for r in rows:
        if not r.id or any(c in r.id for c in "/\\\0") or r.id in (".", ".."):
            raise ParameterError(f"id {r.id!r} cannot name a file", path=path)
    return rows


def synthesise_row(row: BatchRow, model, config, out_dir: str, basis=None) -> dict:
    """One task: synthesise ``row`` and write ``out_dir/ID.npz`` atomically; returns its summary row (an error
    is reported in it, not raised).  ``basis`` (:class:`~vsynth.synthesis.result.SharedBasis` in ``out_dir``):
    the row names that file instead of holding the model's basis, and holds the positions without the meshes
    (result format 3: they are the positions through that basis), which are then not computed here."""
    from vsynth.jobs import run
    from vsynth.synthesis.job import file_job
    from vsynth.threads import one_blas_thread

    out = Path(out_dir) / f"{row.id}.npz"
    rec = {"id": row.id, "audio": row.audio, "phones": "labels" if row.labels else "text" if row.text else
           "recognised", "output": str(out), "worker": f"{socket.gethostname()}:{os.getpid()}"}
    t = time.perf_counter()
    try:
        with one_blas_thread():
            # rows sharing the basis store positions only: the meshes are not computed here (Result.load does)
            result = run(file_job(model, row.audio, labels=row.labels, text=row.text, config=config,
                                  meshes=basis is None))
        result.save(out, force=True, basis=basis)
    except Exception as exc:  # one bad row is a line in the summary, never the end of the batch
        msg = str(exc) if isinstance(exc, VSynthError) else f"{type(exc).__name__}: {exc}"
        return {**rec, "status": "error", "error": " ".join(msg.split())[:500], "output": "",
                "synthesis_s": round(time.perf_counter() - t, 4)}
    seconds = time.perf_counter() - t
    return {**rec, "status": "ok", "audio_s": round(result.duration, 3), "synthesis_s": round(seconds, 4),
            "realtime_x": round(result.duration / max(seconds, 1e-9), 1), "frames": result.n_frames, "error": ""}


def synthesise_rows(rows: list[BatchRow], model, config, out_dir: str, basis=None) -> list[dict]:
    """One task: :func:`synthesise_row` for each of a few rows (fewer, longer tasks: the scheduler's work per
    task is then shared by the rows)."""
    return [synthesise_row(row, model, config, out_dir, basis) for row in rows]


ROWS_PER_TASK = 4  # at most; fewer when the batch is small, so that every worker gets at least 8 tasks


def rows_per_task(n_rows: int, n_workers: int) -> int:
    return max(1, min(ROWS_PER_TASK, n_rows // (8 * max(n_workers, 1))))


def _previous_summary(out_dir: Path) -> dict[str, dict]:
    p = out_dir / SUMMARY
    if not p.is_file():
        return {}
    try:
        return {r["id"]: r for r in csv.DictReader(io.StringIO(read_text(p, kind="csv")))}
    except (VSynthError, csv.Error, KeyError):  # an unreadable summary only means nothing is skipped
        return {}


def batch_job(model, source, out_dir, *, config=None, runner=None, force: bool = False):
    """Synthesise every row of ``source`` (see :func:`read_batch`) into ``out_dir`` (a job: yields Progress,
    returns the summary rows, in the order of the list).

    Rows whose ``ID.npz`` exists are skipped (``force``: done again), so an interrupted batch resumes; every
    output is written under a temporary name and renamed, so none is ever half-written.  ``runner``
    (:class:`vsynth.cluster.Runner`) says where the rows run; the model is sent to each worker once.  The
    model's shape basis is written once into ``out_dir`` (``basis-DIGEST.npy``), before any row names it.
    """
    from vsynth.cluster import Runner
    from vsynth.synthesis.config import SynthesisConfig
    from vsynth.synthesis.result import share_basis

    runner = runner or Runner()
    config = config or SynthesisConfig()
    rows = read_batch(source)
    out_dir = check_output_path(out_dir, directory=True)
    if out_dir.exists() and not out_dir.is_dir():
        raise ParameterError("is not a folder (--out names the folder of results)", path=out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    before = _previous_summary(out_dir)
    todo = [r for r in rows if force or not (out_dir / f"{r.id}.npz").is_file()]
    yield Progress("batch", 0.0, f"{len(todo)} of {len(rows)} utterances to synthesise ({len(rows) - len(todo)} done "
                   "before)")
    basis = share_basis(out_dir, model.pca.components_) if todo else None
    ref = runner.put(model)
    k = rows_per_task(len(todo), runner.n_workers)
    groups = [todo[i:i + k] for i in range(0, len(todo), k)]
    fresh = yield from runner.map(synthesise_rows, groups, ref, config, str(out_dir), basis, message="utterances",
                                  step="batch", sizes=[len(g) for g in groups])
    fresh = {r["id"]: r for group in fresh for r in group}
    _remove_stale_temporaries(out_dir, todo)
    summary = []
    for r in rows:  # a row not run now has its result from before (its timings too, if the summary had them)
        rec = fresh.get(r.id) or {**before.get(r.id, {}), "id": r.id, "status": "done before", "error": "",
                                  "output": str(out_dir / f"{r.id}.npz")}
        summary.append({c: rec.get(c, "") for c in SUMMARY_COLUMNS})
    write_summary(out_dir / SUMMARY, summary)
    yield Progress("done", 1.0, f"{sum(r['status'] == 'ok' for r in summary)} synthesised")
    return summary


def _remove_stale_temporaries(out_dir: Path, rows: list[BatchRow]) -> None:
    """A worker killed while writing a row left its temporary file; every writer has ended now."""
    for p in stale_temporaries(out_dir, [f"{r.id}.npz" for r in rows]):
        p.unlink(missing_ok=True)


def write_summary(path: Path, rows: list[dict]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=SUMMARY_COLUMNS, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    atomic_write_text(path, buf.getvalue())
