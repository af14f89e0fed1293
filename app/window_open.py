"""Opening things: corpus folders, models, results, audio with labels; the virtual speaker; the
background model build; drag-and-drop; the recent-files menu."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from PySide6.QtCore import Qt, QTimer
from PySide6.QtWidgets import QFileDialog, QMessageBox

from vsynth.io.kinds import classify_path

from .workers import as_job

__all__ = ["KIND_NAMES", "OpeningMixin", "build_config_for"]

MAX_RECENT = 10
KIND_NAMES = {"corpus": "a corpus folder", "model": "a model", "result": "a synthesis result",
              "audio": "an audio file", "labels": "a label file", "text": "a transcript"}


def build_config_for(corpus):
    """The build settings the app uses for ``corpus``: the paper's (200 states, 100 components) for a
    paper-scale corpus, proportionally fewer states for small ones (about 68 frames per state)."""
    from vsynth.model import BuildConfig

    if corpus.n_frames >= 13_600:
        return BuildConfig()
    n_states = int(np.clip(round(corpus.n_frames / 68, -1), 20, 200))
    return BuildConfig(n_states=n_states, n_components=min(40, corpus.n_frames - 1))


def _load_corpus(path):
    """The corpus, its mean face and, still in the worker, what the face pair draws its topology with."""
    from vsynth.corpus import load_corpus

    from .face_look import face_look

    corpus = load_corpus(path)
    face_look(corpus.n_vertices, corpus.faces, getattr(corpus, "regions", None))
    return corpus, corpus.mean_shape()


def _with_view_data(job):
    """Run ``job`` (returning a model), then, still in the worker, what the manifold view and the face
    pair draw from."""
    from .face_look import face_look
    from .views.manifold_colours import prepared

    model = yield from job
    prepared(model, (0, 1, 2))
    face_look(model.n_vertices, model.faces, model.regions)
    return model


class OpeningMixin:
    """Opening, building and recent files of :class:`app.main_window.MainWindow`."""

    def recent_files(self) -> list[tuple[str, str]]:
        raw = self.settings.value("recent/files") or "[]"
        try:
            items = json.loads(raw) if isinstance(raw, str) else []
        except json.JSONDecodeError:
            items = []
        return [(str(k), str(p)) for k, p in items if isinstance(p, str)]

    def add_recent(self, kind: str, path) -> None:
        path = str(Path(path).resolve())
        items = [(k, p) for k, p in self.recent_files() if p != path]
        items.insert(0, (kind, path))
        self.settings.setValue("recent/files", json.dumps(items[:MAX_RECENT]))
        self.settings.sync()
        self._rebuild_recent_menu()

    def _rebuild_recent_menu(self) -> None:
        m = self.recent_menu
        m.clear()
        items = self.recent_files()
        if not items:
            a = m.addAction("(none)")
            a.setEnabled(False)
            return
        for kind, path in items:
            a = m.addAction(f"{kind}: {path}")
            a.triggered.connect(lambda _c=False, p=path: self.open_paths([p]))
        m.addSeparator()
        clear = m.addAction("Clear list")
        clear.triggered.connect(lambda: (self.settings.setValue("recent/files", "[]"), self._rebuild_recent_menu()))

    def open_paths(self, paths) -> None:
        """Open what ``paths`` are (corpus folders, models, results, audio with labels or text)."""
        kinds: dict[str, list[Path]] = {}
        for p in paths:
            p = Path(p)
            if not p.exists():
                self.show_error("Open", f"{p}: no such file or folder")
                continue
            k = classify_path(p)
            if p.name == "manifest.json":
                p = p.parent
            kinds.setdefault(k, []).append(p)
        for bad in kinds.get("damaged", []):
            self.show_error("Open", f"{bad}: cannot read this .npz (truncated or damaged); rebuild or copy it again")
        if "unknown" in kinds:
            self.show_error("Open", f"{kinds['unknown'][0]}: not a vsynth corpus folder, model, result, audio or "
                                    "label file")
        after_model = []
        if "result" in kinds:
            after_model.append(lambda: self.open_result(kinds["result"][0]))
        if "audio" in kinds:
            audio = kinds["audio"][0]
            labels = kinds.get("labels", [None])[0]
            text = kinds.get("text", [None])[0]
            after_model.append(lambda: self._synth_from_files(audio, labels, text))
        elif "labels" in kinds:
            self.show_error("Open", f"{kinds['labels'][0]}: a label file needs its audio (drop both together)")

        def then():
            for f in after_model:
                f()

        if "corpus" in kinds:
            model = kinds.get("model", [None])[0]
            self.open_corpus(kinds["corpus"][0], model=model, then=then)
        elif "model" in kinds:
            self.open_model(kinds["model"][0], then=then)
        else:
            then()

    def open_demo(self, n_sentences: int | None = None, *, seed: int = 0) -> None:
        """Open the virtual speaker: generated with a progress dialog the first time, then cached."""
        from vsynth.speaker.generate import demo_corpus

        what = "the virtual speaker" + (f" ({n_sentences} sentences)" if n_sentences else " (8 minutes)")
        self.status_message(f"preparing {what}…")
        self.jobs.run(demo_corpus(seed=seed, n_sentences=n_sentences), name="generate",
                      title=f"Generating {what}", on_result=lambda p: self.open_corpus(p, build=True), dialog=True)

    def open_corpus(self, path, *, build: bool | None = None, model=None, then=None) -> None:
        path = Path(path)

        def done(value):
            corpus, mean = value
            s = self.session
            self.clock.pause()
            keep_model = s.model is not None and s.model.corpus_fingerprint == corpus.fingerprint
            if not keep_model:
                self.jobs.cancel("build")
                s.result = None
                s.previous = None
                s.utterance = None
                s.model = None
            s.selected_state = s.selected_phone = s.selected_frame = -1
            s.mean_shape = mean
            s.corpus = corpus
            s.paths = {**s.paths, "corpus": str(path)}
            s.show_sentence(0)
            self.add_recent("corpus", path)
            self.status_message(f"opened corpus {corpus.name}")
            self.loaded.emit("corpus")
            if model is not None:
                self.open_model(model, then=then)
                return
            if (self.auto_build if build is None else build) and s.model is None:
                self.start_build()
            if then is not None:
                then()

        self.jobs.run(as_job(_load_corpus, path, message=f"reading {path.name}"), name="load_corpus",
                      title=f"Opening corpus {path.name}", on_result=done, dialog=True)

    def start_build(self, *, force: bool = False) -> None:
        """Build the corpus's model in the background (a cached one is reused)."""
        from vsynth.model import cached_build_job

        s = self.session
        if s.corpus is None or self.jobs.is_running("build"):
            return
        if s.model is not None and s.model.corpus_fingerprint == s.corpus.fingerprint and not force:
            return
        corpus = s.corpus
        cfg = build_config_for(corpus)

        def done(model):
            if self.session.corpus is not corpus:
                return  # another corpus was opened meanwhile
            self.session.model = model
            self.session.paths = {**self.session.paths, "model": model.meta.get("path", "")}
            self.session.refresh_utterance()
            self.status_message(f"model ready: {model.states.n_states} states")
            self.loaded.emit("model")

        job = cached_build_job(corpus, cfg, cluster=True)  # on $VSYNTH_CLUSTER's Dask cluster when it names one
        self.jobs.run(_with_view_data(job), name="build", title="Building the model",
                      on_result=done, dialog=False, on_cancel=lambda: (self.status_message("model build cancelled"),
                                                       self._update_status(), self._update_info()))
        self._update_status()
        self._update_info()

    def open_model(self, path, *, then=None) -> None:
        from vsynth.model import load_model

        path = Path(path)
        corpus = self.session.corpus

        def done(model):
            s = self.session
            self.jobs.cancel("build")
            s.comparing = False
            s.result = None
            s.previous = None
            if s.utterance is not None and s.utterance.kind == "result":
                s.utterance = None  # the results are dropped: nothing of theirs stays on screen
            s.model = model
            s.paths = {k: v for k, v in s.paths.items() if k != "result"} | {"model": str(path)}
            self.add_recent("model", path)
            self.loaded.emit("model")
            if s.corpus is None:
                cpath = Path(model.meta.get("corpus", {}).get("path", ""))
                if cpath.is_dir() and (cpath / "manifest.json").exists():
                    self.open_corpus(cpath, build=False, then=then)
                    return
                self.status_message("model opened without its corpus: no recordings to play")
            elif s.utterance is None:
                s.show_sentence(0)
            else:
                s.refresh_utterance()
            if then is not None:
                then()

        self.jobs.run(_with_view_data(as_job(load_model, path, corpus=corpus, message=f"reading {path.name}")),
                      name="load_model",
                      title=f"Opening model {path.name}", on_result=done, dialog=True)

    def open_result(self, path) -> None:
        from vsynth.synthesis.result import Result

        path = Path(path)

        def done(result):
            s = self.session
            if s.model is not None and result.meta.get("model_fingerprint") not in (None, s.model.corpus_fingerprint):
                self.show_error("Open result", f"{path}: this result was synthesised with a model of another corpus; "
                                               "unit and state panels may not match")
            s.paths = {**s.paths, "result": str(path)}
            s.show_result(result)
            self.add_recent("result", path)
            self.loaded.emit("result")

        self.jobs.run(as_job(Result.load, path, message=f"reading {path.name}"), name="load_result",
                      title=f"Opening result {path.name}", on_result=done, dialog=True)

    def _ask_path(self, title: str, filt: str, *, directory: bool = False, save: bool = False, key: str = "last_dir"):
        start = str(self.settings.value(f"dialogs/{key}") or Path.home())
        if directory:
            p = QFileDialog.getExistingDirectory(self, title, start)
        elif save:
            p, _ = QFileDialog.getSaveFileName(self, title, start, filt)
        else:
            p, _ = QFileDialog.getOpenFileName(self, title, start, filt)
        if p:
            self.settings.setValue(f"dialogs/{key}", str(Path(p).parent))
        return p or None

    def ask_open_corpus(self) -> None:
        p = self._ask_path("Open corpus folder", "", directory=True)
        if p:
            self.open_expecting("corpus", p)

    def ask_open_model(self) -> None:
        p = self._ask_path("Open model", "vsynth model (*.npz)")
        if p:
            self.open_expecting("model", p)

    def ask_open_result(self) -> None:
        p = self._ask_path("Open result", "vsynth result (*.npz)")
        if p:
            self.open_expecting("result", p)

    def open_expecting(self, expected: str, path) -> None:
        """Open ``path``, chosen as a ``expected`` (corpus, model, result); a file of another kind is
        named as what it is, with an offer to open it as that."""
        path = Path(path)
        kind = classify_path(path) if path.exists() else "missing"
        if kind == expected or kind in ("missing", "damaged", "unknown"):
            self.open_paths([path])  # (says what is wrong with a missing, damaged or unknown file)
            return
        what, wanted = KIND_NAMES.get(kind, kind), KIND_NAMES[expected]
        box = QMessageBox(QMessageBox.Question, f"Open {expected}",
                          f"{path.name} is {what}, not {wanted}. Open it as {what}?", QMessageBox.NoButton, self)
        box.setObjectName("wrong_kind_box")
        yes = box.addButton(f"Open as {kind}", QMessageBox.AcceptRole)
        box.addButton(QMessageBox.Cancel)
        box.setDefaultButton(yes)
        box.setWindowModality(Qt.WindowModal)

        def finished(_r):
            if box in self._boxes:
                self._boxes.remove(box)
            if box.clickedButton() is yes:
                self.open_paths([path])
            else:
                self.status_message(f"not opened: {path.name} is {what}")

        box.finished.connect(finished)
        self._boxes.append(box)
        box.open()

    def dragEnterEvent(self, ev) -> None:
        if ev.mimeData().hasUrls():
            ev.acceptProposedAction()

    def dropEvent(self, ev) -> None:
        paths = [u.toLocalFile() for u in ev.mimeData().urls() if u.isLocalFile()]
        if paths:
            ev.acceptProposedAction()
            QTimer.singleShot(0, lambda: self.open_paths(paths))
