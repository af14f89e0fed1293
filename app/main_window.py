"""The main window: docks, menus, drag-and-drop, settings, status bar; wires views to the session.

Every engine call (generate, load, build, synthesise, import, export) runs as a job in a worker
thread through :class:`app.workers.JobRunner`; this module only decides *what* to run and puts
results into the :class:`app.session.Session`, which the views listen to.
"""

from __future__ import annotations

import importlib.util
import json
import logging
import os
from pathlib import Path

import numpy as np
from PySide6.QtCore import QSettings, Qt, QTimer, Signal
from PySide6.QtGui import QAction, QKeySequence
from PySide6.QtWidgets import (
    QComboBox,
    QDockWidget,
    QFileDialog,
    QLabel,
    QMainWindow,
    QMessageBox,
    QPlainTextEdit,
    QToolBar,
    QWidget,
)

from . import APPLICATION, ORGANISATION
from .playback import AudioOutput, Clock
from .session import Session
from .workers import JobRunner, as_job

__all__ = ["MainWindow", "build_config_for", "classify_path", "make_settings"]

log = logging.getLogger("vsynth.app")

AUDIO_SUFFIXES = (".wav", ".flac", ".ogg", ".mp3", ".aiff", ".aif", ".m4a")
LABEL_SUFFIXES = (".textgrid", ".lab", ".phn", ".csv", ".tsv", ".json")
TEXT_SUFFIXES = (".txt",)
MAX_RECENT = 10
SETTINGS_ENV = "VSYNTH_STUDIO_SETTINGS"


def make_settings() -> QSettings:
    """The app's QSettings: ``$VSYNTH_STUDIO_SETTINGS/vsynth-studio.ini`` when set (tests), else the
    user scope of organisation ``vsynth``, application ``vsynth-studio``."""
    d = os.environ.get(SETTINGS_ENV)
    if d:
        Path(d).mkdir(parents=True, exist_ok=True)
        return QSettings(str(Path(d) / f"{APPLICATION}.ini"), QSettings.IniFormat)
    return QSettings(QSettings.IniFormat, QSettings.UserScope, ORGANISATION, APPLICATION)


def classify_path(path) -> str:
    """``corpus``, ``model``, ``result``, ``audio``, ``labels``, ``text`` or ``unknown``."""
    p = Path(path)
    if p.is_dir():
        return "corpus" if (p / "manifest.json").exists() else "unknown"
    suf = p.suffix.lower()
    if suf == ".npz":
        try:
            with np.load(p, allow_pickle=False) as z:
                fmt = json.loads(str(z["header"][()])).get("format")
        except Exception:
            return "unknown"
        return {"vsynth-model": "model", "vsynth-result": "result"}.get(fmt, "unknown")
    if p.name == "manifest.json":
        return "corpus"
    if suf in AUDIO_SUFFIXES:
        return "audio"
    if suf in LABEL_SUFFIXES:
        return "labels"
    if suf in TEXT_SUFFIXES:
        return "text"
    return "unknown"


def build_config_for(corpus):
    """The build settings the app uses for ``corpus``: the paper's (200 states, 100 components) for a
    paper-scale corpus, proportionally fewer states for small ones (about 68 frames per state)."""
    from vsynth.model import BuildConfig

    if corpus.n_frames >= 13_600:
        return BuildConfig()
    n_states = int(np.clip(round(corpus.n_frames / 68, -1), 20, 200))
    return BuildConfig(n_states=n_states, n_components=min(40, corpus.n_frames - 1))


def _load_corpus(path):
    from vsynth.corpus import load_corpus

    corpus = load_corpus(path)
    return corpus, corpus.mean_shape()


class MainWindow(QMainWindow):
    """vsynth-studio's main window.

    Parameters
    ----------
    audio : bool
        Play sound (False: always silent, e.g. tests).
    auto_build : bool
        Build (or fetch the cached) model whenever a corpus is opened without one.
    """

    loaded = Signal(str)  # "corpus", "model", "result"

    def __init__(self, *, audio: bool = True, auto_build: bool = True, settings: QSettings | None = None):
        super().__init__()
        self.setObjectName("MainWindow")
        self.settings = settings or make_settings()
        self.auto_build = auto_build
        self.session = Session()
        self.messages: list[str] = []  # every status message (tests read it)
        self.errors: list[str] = []  # every error shown
        self._boxes: list[QMessageBox] = []
        self.audio = AudioOutput(notify=self.status_message, enabled=audio)
        self.clock = Clock(self.session, self.audio, self)
        self.jobs = JobRunner(self, self.show_error, self.statusBar())
        self.setAcceptDrops(True)
        self.resize(1500, 950)
        self._make_views()
        self._make_actions()
        self._make_menus()
        self._make_toolbar()
        self._status_label = QLabel()
        self.statusBar().addWidget(self._status_label, 1)
        # tall enough for a job's progress bar from the start: adding one must not resize the window's
        # contents (which would re-render every 3D view at once)
        from .workers import _StatusProgress

        probe = _StatusProgress("probe")
        self.statusBar().setFixedHeight(max(probe.sizeHint().height(), self._status_label.sizeHint().height()) + 6)
        probe.deleteLater()
        s = self.session
        for ev in (s.events.corpus, s.events.model, s.events.result, s.events.utterance):
            ev.connect(self._update_status)
        s.events.corpus.connect(self._on_corpus)
        s.events.model.connect(self._on_model)
        s.events.result.connect(self._on_result)
        s.events.previous.connect(lambda _p: (self._update_actions(), self._update_info()))
        s.events.utterance.connect(self._on_utterance)
        self._restore_settings()
        self._update_status()
        self._update_actions()
        self._update_title()

    # ------------------------------------------------------------------ construction
    def _dock(self, widget: QWidget, title: str, name: str, area) -> QDockWidget:
        d = QDockWidget(title, self)
        d.setObjectName(name)
        d.setWidget(widget)
        d.setFeatures(QDockWidget.DockWidgetMovable | QDockWidget.DockWidgetFloatable | QDockWidget.DockWidgetClosable)
        self.addDockWidget(area, d)
        return d

    def _make_views(self) -> None:
        from .views.manifold import ManifoldView
        from .views.mesh import MeshView
        from .views.states import StatesView
        from .views.timeline import TimelineView
        from .views.units import UnitsView

        s = self.session
        self.mesh_view = MeshView(s, self.clock, self)
        self.setCentralWidget(self.mesh_view)
        self.timeline = TimelineView(s, self)
        self.manifold = ManifoldView(s, self)
        self.units = UnitsView(s, self)
        self.units.resynthesise_requested.connect(self.resynthesise)
        self.states = StatesView(s, self)
        self.info = QPlainTextEdit(self)
        self.info.setReadOnly(True)
        self.info.setObjectName("info")
        f = self.info.font()
        f.setFamily("monospace")
        f.setStyleHint(f.StyleHint.Monospace)
        self.info.setFont(f)
        self.info.setPlainText("Nothing loaded yet.\n\nFile ▸ Open corpus…, or drop a corpus folder, model, result, "
                               "or audio + labels here.")
        self.docks = {
            "manifold": self._dock(self.manifold, "Manifold", "dock_manifold", Qt.LeftDockWidgetArea),
            "timeline": self._dock(self.timeline, "Timeline", "dock_timeline", Qt.BottomDockWidgetArea),
            "units": self._dock(self.units, "Unit selection", "dock_units", Qt.RightDockWidgetArea),
            "states": self._dock(self.states, "States / Viterbi", "dock_states", Qt.RightDockWidgetArea),
            "info": self._dock(self.info, "Summary", "dock_info", Qt.RightDockWidgetArea),
        }
        self.tabifyDockWidget(self.docks["units"], self.docks["states"])
        self.tabifyDockWidget(self.docks["states"], self.docks["info"])
        self.docks["info"].raise_()
        self.resizeDocks([self.docks["manifold"], self.docks["units"]], [430, 520], Qt.Horizontal)
        self.resizeDocks([self.docks["timeline"]], [300], Qt.Vertical)

    def _action(self, text: str, slot, shortcut=None, tip: str = "", checkable: bool = False) -> QAction:
        a = QAction(text, self)
        if shortcut:
            a.setShortcut(QKeySequence(shortcut))
            a.setShortcutContext(Qt.WindowShortcut)
        if tip:
            a.setStatusTip(tip)
            a.setToolTip(tip)
        a.setCheckable(checkable)
        a.triggered.connect(slot)
        self.addAction(a)
        return a

    def _make_actions(self) -> None:
        A = self._action
        self.act = {
            "open_corpus": A("Open &corpus…", self.ask_open_corpus, "Ctrl+O", "Open a vsynth corpus folder"),
            "open_model": A("Open &model…", self.ask_open_model, "Ctrl+M", "Open a built model (.npz)"),
            "open_result": A("Open &result…", self.ask_open_result, "Ctrl+R", "Open a saved synthesis result (.npz)"),
            "open_audio": A("Open &audio + labels…", self.ask_synthesise, None, "Synthesise from audio and phones"),
            "demo": A("Open the &virtual speaker", lambda: self.open_demo(), None,
                      "The built-in virtual speaker (generated once, then cached)"),
            "save_result": A("&Save result…", self.ask_save_result, "Ctrl+S", "Save the synthesis result (.npz)"),
            "import": A("&Import capture…", self.ask_import, None, "Import a capture as a vsynth corpus"),
            "export": A("&Export result…", self.ask_export, "Ctrl+E", "Export the result (OBJ, glTF, MP4, ...)"),
            "quit": A("&Quit", self.close, "Ctrl+Q"),
            "build": A("&Build model", lambda: self.start_build(force=True), "Ctrl+Shift+B",
                       "Build (or fetch the cached) model of the corpus"),
            "synthesise": A("&Synthesise…", self.ask_synthesise, "Ctrl+Shift+S",
                            "Synthesise from audio + text or labels, a corpus sentence or the microphone"),
            "synth_sentence": A("Synthesise this &sentence", self.synthesise_current_sentence, "Ctrl+T",
                                "Synthesise the corpus sentence on the timeline and compare with the recording"),
            "synth_heldout": A("Synthesise a &held-out sentence…", self.ask_synthesise_heldout, None,
                               "Let the virtual speaker say a held-out sentence (with its true motion) and synthesise it"),
            "compare": A("&Compare with previous result", self.session.swap_results, "Ctrl+B",
                         "Toggle between this result and the one before the last re-synthesis"),
            "show_result": A("Show the &result", lambda: self.session.show_result(), "Ctrl+1"),
            "evaluate": A("&Evaluate…", self.ask_evaluate, None, "Evaluate the model (held-out sentences)"),
            "play": A("&Play / pause", self.clock.toggle, "Space"),
            "step_back": A("Step back one frame", lambda: self.clock.step(-1), "Left"),
            "step_fwd": A("Step forward one frame", lambda: self.clock.step(1), "Right"),
            "home": A("Go to start", lambda: self.session.seek(0.0), "Home"),
            "prev_sentence": A("Previous sentence", lambda: self._step_sentence(-1), "PgUp"),
            "next_sentence": A("Next sentence", lambda: self._step_sentence(1), "PgDown"),
            "loop": A("&Loop", lambda on: self.mesh_view.transport.loop_box.setChecked(on), "L", checkable=True),
            "about": A("&About vsynth-studio", self.about),
            "shortcuts": A("&Keyboard shortcuts", self.show_shortcuts, "F1"),
        }
        self.act["evaluate"].setVisible(importlib.util.find_spec("vsynth.evaluation.evaluate") is not None)
        self.act["import"].setVisible(importlib.util.find_spec("vsynth.corpus.importers") is not None)
        self.act["export"].setVisible(importlib.util.find_spec("vsynth.animation.export") is not None)

    def _make_menus(self) -> None:
        mb = self.menuBar()
        f = mb.addMenu("&File")
        for k in ("open_corpus", "open_model", "open_result", "open_audio", "demo"):
            f.addAction(self.act[k])
        self.recent_menu = f.addMenu("Open &recent")
        f.addSeparator()
        for k in ("save_result", "export", "import"):
            f.addAction(self.act[k])
        f.addSeparator()
        f.addAction(self.act["quit"])
        m = mb.addMenu("&Synthesis")
        for k in ("build", "synthesise", "synth_sentence", "synth_heldout", "show_result", "compare", "evaluate"):
            m.addAction(self.act[k])
        p = mb.addMenu("&Playback")
        for k in ("play", "step_back", "step_fwd", "home", "loop", "prev_sentence", "next_sentence"):
            p.addAction(self.act[k])
        v = mb.addMenu("&View")
        for d in self.docks.values():
            v.addAction(d.toggleViewAction())
        h = mb.addMenu("&Help")
        h.addAction(self.act["shortcuts"])
        h.addAction(self.act["about"])
        self._rebuild_recent_menu()

    def _make_toolbar(self) -> None:
        tb = QToolBar("Utterance", self)
        tb.setObjectName("toolbar_utterance")
        self.addToolBar(Qt.TopToolBarArea, tb)
        tb.addWidget(QLabel(" Play: "))
        self.utterance_box = QComboBox()
        self.utterance_box.setMinimumContentsLength(48)
        self.utterance_box.setSizeAdjustPolicy(QComboBox.AdjustToMinimumContentsLengthWithIcon)
        self.utterance_box.setToolTip("The corpus sentence (or synthesis result) on the timeline (PgUp/PgDown)")
        self.utterance_box.activated.connect(self._utterance_chosen)
        tb.addWidget(self.utterance_box)
        tb.addSeparator()
        for k in ("synth_sentence", "synthesise", "compare"):
            tb.addAction(self.act[k])
        self.toolbar = tb

    # ------------------------------------------------------------------ messages
    def status_message(self, text: str, timeout_ms: int = 8000) -> None:
        self.messages.append(text)
        self.statusBar().showMessage(text, timeout_ms)

    def show_error(self, title: str, message: str) -> None:
        """One-line error dialog (non-blocking: the event loop and workers keep running)."""
        self.errors.append(message)
        log.warning("%s: %s", title, message)
        box = QMessageBox(QMessageBox.Warning, title, message, QMessageBox.Ok, self)
        box.setObjectName("error_box")
        box.setWindowModality(Qt.WindowModal)
        box.finished.connect(lambda _r, b=box: self._boxes.remove(b) if b in self._boxes else None)
        self._boxes.append(box)
        box.open()

    def close_error_boxes(self) -> None:
        for b in list(self._boxes):
            b.done(0)

    def _update_title(self) -> None:
        c = self.session.corpus
        self.setWindowTitle(f"{c.name} — vsynth-studio" if c is not None else "vsynth-studio")

    def _update_status(self, *_a) -> None:
        s = self.session
        parts = []
        if s.corpus is not None:
            c = s.corpus
            parts.append(f"corpus: {c.name} ({c.n_sentences} sentences, {c.n_frames} frames, {c.duration / 60:.1f} min)")
        if s.model is not None:
            parts.append(f"model: {s.model.states.n_states} states, {s.model.manifold.n_dims} dims")
        elif self.jobs.is_running("build"):
            parts.append("model: building…")
        if s.result is not None:
            r = s.result
            parts.append(f"result: {r.duration:.2f} s, {len(r.trace.selections)} phones"
                         + (", with truth" if r.truth is not None else ""))
        u = s.utterance
        if u is not None:
            parts.append(f"playing: {'result' if u.kind == 'result' else 'sentence ' + str(u.title.split(':')[0][9:])}")
        self._status_label.setText("   ·   ".join(parts) if parts else "nothing loaded")

    def _update_actions(self) -> None:
        s = self.session
        has_model, has_result = s.model is not None, s.result is not None
        self.act["save_result"].setEnabled(has_result)
        self.act["export"].setEnabled(has_result)
        self.act["synthesise"].setEnabled(has_model)
        self.act["open_audio"].setEnabled(has_model)
        self.act["synth_sentence"].setEnabled(has_model and s.corpus is not None)
        self.act["synth_heldout"].setEnabled(has_model)
        self.act["compare"].setEnabled(s.previous is not None)
        self.act["show_result"].setEnabled(has_result)
        self.act["build"].setEnabled(s.corpus is not None)
        self.act["evaluate"].setEnabled(has_model)

    def _update_info(self) -> None:
        from vsynth.report import corpus_summary

        s = self.session
        parts = []
        if s.corpus is not None:
            parts.append(corpus_summary(s.corpus, pca=False))
        if s.model is not None:
            parts.append(s.model.summary())
        elif s.corpus is not None:
            parts.append("model: " + ("building in the background…" if self.jobs.is_running("build") else "none"))
        if s.result is not None:
            from .quantities import scores_line
            from .session import result_quantities

            regions = s.model.regions if s.model is not None else None
            lines = [s.result.summary(), "vs truth    " + scores_line(result_quantities(s.result, regions)["scores"])]
            if s.previous is not None:
                lines.append("previous    " + scores_line(result_quantities(s.previous, regions)["scores"])
                             + "   (Ctrl+B compares)")
            parts.append("\n".join(lines))
        self.info.setPlainText(("\n\n" + "─" * 60 + "\n\n").join(parts) if parts else "Nothing loaded yet.")

    # ------------------------------------------------------------------ session reactions
    def _on_corpus(self, _c) -> None:
        self._update_title()
        self._fill_utterance_box()
        self._update_actions()
        self._update_info()

    def _on_model(self, _m) -> None:
        self._update_actions()
        self._update_info()

    def _on_result(self, _r) -> None:
        self._fill_utterance_box()
        self._update_actions()
        self._update_info()

    def _on_utterance(self, u) -> None:
        if u is None or (u.kind != "result" and u.sentence is None):
            return
        idx = 0 if u.kind == "result" else (u.sentence + (1 if self.session.result is not None else 0))
        self.utterance_box.blockSignals(True)
        self.utterance_box.setCurrentIndex(idx)
        self.utterance_box.blockSignals(False)

    def _fill_utterance_box(self) -> None:
        s = self.session
        box = self.utterance_box
        box.blockSignals(True)
        box.clear()
        if s.result is not None:
            text = s.result.meta.get("text") or s.result.meta.get("sentence_id") or "synthesis"
            box.addItem(f"▶ result: {text}", ("result", -1))
        if s.corpus is not None:
            for i, sen in enumerate(s.corpus.sentences):
                box.addItem(f"{sen.id}  {sen.text}", ("sentence", i))
        box.blockSignals(False)
        self._on_utterance(s.utterance)

    def _utterance_chosen(self, index: int) -> None:
        kind, i = self.utterance_box.itemData(index)
        if kind == "result":
            self.session.show_result()
        else:
            self.session.show_sentence(i)

    def _step_sentence(self, d: int) -> None:
        s = self.session
        if s.corpus is None:
            return
        u = s.utterance
        i = (u.sentence if u is not None and u.sentence is not None else -1) + d
        s.show_sentence(max(0, min(i, s.corpus.n_sentences - 1)))

    # ------------------------------------------------------------------ settings / recent
    def _restore_settings(self) -> None:
        st = self.settings
        geo = st.value("window/geometry")
        if geo is not None:
            self.restoreGeometry(geo)
        state = st.value("window/state")
        if state is not None:
            self.restoreState(state)
        speed = st.value("playback/speed")
        if speed is not None:
            box = self.mesh_view.transport.speed_box
            i = box.findData(float(speed))
            if i >= 0:
                box.setCurrentIndex(i)
        loop = st.value("playback/loop")
        if loop is not None:
            self.mesh_view.transport.loop_box.setChecked(str(loop).lower() in ("true", "1"))
        mode = st.value("manifold/colour")
        if mode:
            self.manifold.set_colour_mode(str(mode))

    def save_settings(self) -> None:
        st = self.settings
        st.setValue("window/geometry", self.saveGeometry())
        st.setValue("window/state", self.saveState())
        st.setValue("playback/speed", self.clock.speed)
        st.setValue("playback/loop", self.clock.loop)
        st.setValue("manifold/colour", self.manifold.colour_mode)
        st.sync()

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

    def warm_up(self) -> None:
        """Load the audio front end and numba kernels in the background (see :func:`app.workers.warm_up`)."""
        from .workers import warm_up

        self.jobs.run(warm_up(), name="warm-up", title="Warming up", ui=False,
                      on_error=lambda e: log.warning("warm-up failed: %s", e))

    # ------------------------------------------------------------------ opening things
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

        self.jobs.run(cached_build_job(corpus, cfg), name="build", title="Building the model", on_result=done,
                      dialog=False, on_cancel=lambda: (self.status_message("model build cancelled"),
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
            s.result = None
            s.previous = None
            s.model = model
            s.paths = {**s.paths, "model": str(path)}
            self.add_recent("model", path)
            self.loaded.emit("model")
            if s.corpus is None:
                cpath = Path(model.meta.get("corpus", {}).get("path", ""))
                if cpath.is_dir() and (cpath / "manifest.json").exists():
                    self.open_corpus(cpath, build=False, then=then)
                    return
                self.status_message("model opened without its corpus: no recordings to play")
            else:
                s.refresh_utterance()
            if then is not None:
                then()

        self.jobs.run(as_job(load_model, path, corpus=corpus, message=f"reading {path.name}"), name="load_model",
                      title=f"Opening model {path.name}", on_result=done, dialog=True)

    def open_result(self, path) -> None:
        from vsynth.result import Result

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

    # ------------------------------------------------------------------ synthesis
    def _need_model(self) -> bool:
        if self.session.model is None:
            self.show_error("Synthesis", "no model yet: open a corpus and let the model build, or open a model")
            return False
        return True

    def synthesise(self, audio, sr, segments=None, *, text=None, truth=None, meta=None, n_units: int = 3,
                   labels_path=None) -> None:
        """Synthesise in the background; phones from ``segments``, a label file or ``text`` (forced alignment)."""
        if not self._need_model():
            return
        model = self.session.model

        def job():
            from vsynth.synthesis import SynthesisConfig, synthesis_job, target_segments

            yield from ()
            seg = segments
            if seg is None and labels_path is not None:
                from vsynth.labels import read_labels

                seg = target_segments(read_labels(labels_path), len(audio) / sr, path=labels_path)
            elif seg is None and text:
                from vsynth.align import align_text
                from vsynth.jobs import Progress

                yield Progress("align", 0.02, "forced alignment of the transcript")
                seg = align_text(audio, sr, text)
            elif seg is None:
                from vsynth.align import recognise_phones

                seg = recognise_phones(audio, sr)
            return (yield from synthesis_job(model, audio, sr, seg, config=SynthesisConfig(n_units=n_units),
                                             truth=truth, meta=meta))

        def done(result):
            self.session.show_result(result)
            self.status_message("synthesis done: " + result.summary().splitlines()[0])
            self.loaded.emit("result")

        self.jobs.run(job(), name="synthesise", title="Synthesising", on_result=done, dialog=True)

    def synthesise_sentence(self, i: int, n_units: int = 3) -> None:
        """Synthesise corpus sentence ``i`` from its audio and phones; truth = its recorded frames."""
        s = self.session
        if s.corpus is None or not self._need_model():
            return
        corpus = s.corpus
        sen = corpus.sentences[i]

        def job():
            from vsynth.synthesis import SynthesisConfig, synthesis_job

            y, sr = corpus.audio(i)
            truth = np.asarray(corpus.sentence_frames(i), np.float32)
            return (yield from synthesis_job(s.model, y, sr, corpus.segments[i], config=SynthesisConfig(n_units=n_units),
                                             truth=truth, meta={"sentence_id": sen.id, "text": sen.text,
                                                                "sentence": int(i)}))

        def done(result):
            self.session.show_result(result)
            self.status_message(f"synthesised sentence {sen.id}")
            self.loaded.emit("result")

        self.jobs.run(job(), name="synthesise", title=f"Synthesising sentence {sen.id}", on_result=done, dialog=True)

    def synthesise_current_sentence(self) -> None:
        u = self.session.utterance
        if u is not None and u.kind == "sentence":
            self.synthesise_sentence(u.sentence)
        elif self.session.corpus is not None:
            self.synthesise_sentence(0)

    def synthesise_heldout(self, index: int, n_units: int = 3) -> None:
        """The virtual speaker says held-out sentence ``index``; synthesise it and keep its true motion."""
        if not self._need_model():
            return
        model = self.session.model

        def job():
            from vsynth.jobs import Progress
            from vsynth.speaker.generate import load_sentences, speak
            from vsynth.synthesis import SynthesisConfig, synthesis_job

            texts = load_sentences("heldout")
            st = texts[index % len(texts)]
            yield Progress("speak", 0.02, f"the virtual speaker says: {st.text}")
            spoken = speak(st.text, rng=np.random.default_rng([7, index]), fps=model.fps)
            truth = spoken.frames if spoken.frames.shape[1] == model.n_vertices else None
            return (yield from synthesis_job(model, spoken.audio, spoken.sr, spoken.segments,
                                             config=SynthesisConfig(n_units=n_units), truth=truth,
                                             meta={"text": st.text, "heldout": st.id}))

        def done(result):
            self.session.show_result(result)
            self.status_message("synthesised held-out sentence" + ("" if result.truth is not None else
                                                                 " (no truth: the model is not of the virtual speaker)"))
            self.loaded.emit("result")

        self.jobs.run(job(), name="synthesise", title="Synthesising a held-out sentence", on_result=done, dialog=True)

    def resynthesise(self, segment: int, unit: int) -> None:
        """Force ``unit`` for target ``segment`` of the current result and re-synthesise (the old one is kept)."""
        s = self.session
        if s.result is None or not self._need_model():
            return
        from vsynth.synthesis import resynthesis_job

        result = s.result

        def done(new):
            self.session.show_result(new, keep_previous=True)
            self.session.select_phone(segment, seek=False)
            self.status_message(f"re-synthesised with unit {unit} for phone {segment} "
                                "(Ctrl+B compares with the previous result)")
            self.loaded.emit("result")

        self.jobs.run(resynthesis_job(s.model, result, segment=segment, unit=unit), name="synthesise",
                      title="Re-synthesising", on_result=done, dialog=True)

    def _synth_from_files(self, audio_path, labels_path=None, text_path=None) -> None:
        if labels_path is None and text_path is None:
            self.ask_synthesise(audio_path=audio_path)
            return
        if not self._need_model():
            return
        from vsynth.audio import load_audio

        def job():
            from vsynth.jobs import Progress

            yield Progress("audio", 0.0, f"reading {Path(audio_path).name}")
            y, sr = load_audio(audio_path, min_duration=0.1)
            text = Path(text_path).read_text(encoding="utf-8").strip() if text_path is not None else None
            return y, sr, text

        def done(value):
            y, sr, text = value
            meta = {"audio": str(audio_path)}
            if labels_path is not None:
                meta["phones"] = str(labels_path)
            if text:
                meta["text"] = text
            self.synthesise(y, sr, labels_path=labels_path, text=text, meta=meta)

        self.jobs.run(job(), name="read_audio", title="Reading audio", on_result=done, dialog=False)

    # ------------------------------------------------------------------ dialogs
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
            self.open_paths([p])

    def ask_open_model(self) -> None:
        p = self._ask_path("Open model", "vsynth model (*.npz)")
        if p:
            self.open_paths([p])

    def ask_open_result(self) -> None:
        p = self._ask_path("Open result", "vsynth result (*.npz)")
        if p:
            self.open_paths([p])

    def ask_save_result(self) -> None:
        r = self.session.result
        if r is None:
            return
        p = self._ask_path("Save result", "vsynth result (*.npz)", save=True)
        if not p:
            return
        self.save_result(p)

    def save_result(self, path) -> None:
        r = self.session.result
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_name(path.name + ".npz")
        self.jobs.run(as_job(r.save, path, message=f"writing {path.name}"), name="save_result",
                      title="Saving result", dialog=False,
                      on_result=lambda p: (self.status_message(f"saved {p}"), self.add_recent("result", p)))

    def ask_synthesise(self, *_a, audio_path=None) -> None:
        if not self._need_model():
            return
        from .dialogs import SynthesisDialog

        dlg = SynthesisDialog(self.session, self.audio, self, audio_path=audio_path)
        dlg.accepted.connect(lambda: self._run_synthesis_dialog(dlg))
        dlg.open()
        self._synth_dialog = dlg

    def _run_synthesis_dialog(self, dlg) -> None:
        spec = dlg.spec()
        if spec["source"] == "sentence":
            self.synthesise_sentence(spec["sentence"], n_units=spec["n_units"])
        elif spec["source"] == "heldout":
            self.synthesise_heldout(spec["heldout"], n_units=spec["n_units"])
        elif spec["source"] == "recording":
            self.synthesise(spec["audio"], spec["sr"], text=spec.get("text"), labels_path=spec.get("labels"),
                            meta={"audio": "microphone", "text": spec.get("text") or ""}, n_units=spec["n_units"])
        else:
            def job():
                from vsynth.audio import load_audio

                yield from ()
                return load_audio(spec["audio_path"], min_duration=0.1)

            def done(v):
                y, sr = v
                meta = {"audio": str(spec["audio_path"])}
                if spec.get("text"):
                    meta["text"] = spec["text"]
                if spec.get("labels"):
                    meta["phones"] = str(spec["labels"])
                self.synthesise(y, sr, text=spec.get("text"), labels_path=spec.get("labels"), meta=meta,
                                n_units=spec["n_units"])

            self.jobs.run(job(), name="read_audio", title="Reading audio", on_result=done, dialog=False)

    def ask_synthesise_heldout(self) -> None:
        from PySide6.QtWidgets import QInputDialog

        from vsynth.speaker.generate import load_sentences

        texts = load_sentences("heldout")
        items = [f"{t.id}  {t.text}" for t in texts]
        item, ok = QInputDialog.getItem(self, "Held-out sentence", "The virtual speaker says:", items, 0, False)
        if ok and item:
            self.synthesise_heldout(items.index(item))

    def ask_import(self) -> None:
        from .dialogs import ImportDialog

        dlg = ImportDialog(self)
        dlg.accepted.connect(lambda: self.import_corpus(**dlg.spec()))
        dlg.open()
        self._import_dialog = dlg

    def import_corpus(self, kind, source, output, **options) -> None:
        def job():
            from vsynth.corpus.importers import import_corpus

            yield from ()
            return (yield from import_corpus(kind, source, output, **options))

        self.jobs.run(job(), name="import", title=f"Importing {Path(source).name}", dialog=True,
                      on_result=lambda p: self.open_corpus(p),
                      on_cancel=lambda: self.status_message("import cancelled; nothing was written"))

    def ask_export(self) -> None:
        if self.session.result is None:
            return
        from .dialogs import ExportDialog

        dlg = ExportDialog(self)
        dlg.accepted.connect(lambda: self.export_result(**dlg.spec()))
        dlg.open()
        self._export_dialog = dlg

    def export_result(self, fmt, out, **options) -> None:
        s = self.session
        result, model = s.result, s.model

        def job():
            from vsynth.animation.export import export_job

            yield from ()
            kw = dict(options)
            if fmt == "mp4" and kw.pop("side_by_side", False) and result.truth is not None:
                kw.update(side_by_side=True, real=result.truth)
            return (yield from export_job(result, fmt, out, model=model, **kw))

        self.jobs.run(job(), name="export", title=f"Exporting {fmt}", dialog=True,
                      on_result=lambda p: self.status_message(f"exported {p}"),
                      on_cancel=lambda: self.status_message("export cancelled; nothing was written"))

    def ask_evaluate(self) -> None:
        from PySide6.QtWidgets import QInputDialog

        if not self._need_model():
            return
        n, ok = QInputDialog.getInt(self, "Evaluate", "Held-out sentences (virtual speaker) or folds (imported "
                                    "corpus):", 5, 1, 200)
        if ok:
            self.evaluate(n)

    def evaluate(self, n: int = 5, methods=None) -> None:
        """Objective evaluation against the baselines (vsynth.evaluation.evaluate) in the background; the table goes
        to the Summary panel.  Virtual speaker: ``n`` held-out sentences; imported corpus: ``n``-fold CV."""
        if not self._need_model():
            return
        try:
            from vsynth.evaluation.evaluate import evaluate_job
        except ImportError:
            self.show_error("Evaluate", "evaluation is not available in this vsynth")
            return
        s = self.session
        model, corpus = s.model, s.corpus
        virtual = corpus is None or (corpus.manifest.get("provenance") or {}).get("generator") == \
            "vsynth virtual speaker"
        kw = {"n_sentences": n} if virtual else {"folds": max(2, n), "corpus": corpus}
        if methods is not None:
            kw["methods"] = tuple(methods)

        def job():
            yield from ()
            return (yield from evaluate_job(model, **kw))

        def done(ev):
            self.evaluation = ev
            head = (f"evaluation on {ev.meta.get('sentences', n)} held-out sentences" if virtual
                    else f"{max(2, n)}-fold cross-validation")
            self.info.setPlainText(f"{head} (mean ± sd; position: 0 % = viseme interpolation, 100 % = the "
                                   f"second-take ceiling)\n\n{ev.table()}")
            self.docks["info"].raise_()
            self.status_message("evaluation done")

        self.jobs.run(job(), name="evaluate", title="Evaluating", dialog=True, on_result=done)

    def about(self) -> None:
        import vsynth

        QMessageBox.about(self, "About vsynth-studio",
                          f"vsynth-studio {vsynth.__version__}\n\nVisual speech synthesis: unit selection and a state "
                          "model on the speech manifold.\nSee docs/app.md.")

    def show_shortcuts(self) -> None:
        lines = [f"{a.shortcut().toString():>14}   {a.text().replace('&', '')}"
                 for a in self.act.values() if not a.shortcut().isEmpty()]
        box = QMessageBox(QMessageBox.Information, "Keyboard shortcuts", "\n".join(lines), QMessageBox.Ok, self)
        f = box.font()
        f.setFamily("monospace")
        box.setFont(f)
        box.open()
        self._boxes.append(box)

    # ------------------------------------------------------------------ drag and drop
    def dragEnterEvent(self, ev) -> None:
        if ev.mimeData().hasUrls():
            ev.acceptProposedAction()

    def dropEvent(self, ev) -> None:
        paths = [u.toLocalFile() for u in ev.mimeData().urls() if u.isLocalFile()]
        if paths:
            ev.acceptProposedAction()
            QTimer.singleShot(0, lambda: self.open_paths(paths))

    # ------------------------------------------------------------------ shutdown
    def shutdown(self) -> None:
        """Stop playback and workers, close every 3D view (idempotent)."""
        if getattr(self, "_shut", False):
            return
        self._shut = True
        self.clock.pause()
        self.audio.stop()
        if not self.jobs.close(20000):
            log.warning("jobs still running at shutdown: %s", ", ".join(
                f"{w.name} ({w.last_progress})" for w in self.jobs.active))
        self.close_error_boxes()
        for view in (self.mesh_view, self.manifold, self.states):
            try:
                view.close_plotters()
            except Exception:
                log.exception("closing a 3D view failed")

    def closeEvent(self, ev) -> None:
        try:
            self.save_settings()
        except Exception:
            log.exception("saving settings failed")
        self.shutdown()
        super().closeEvent(ev)


