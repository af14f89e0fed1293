"""The main window: wires the views to the session, reports status and errors, shuts down cleanly.

Every engine call (generate, load, build, synthesise, import, export) runs as a job in a worker
thread through :class:`app.workers.JobRunner`; the window only decides *what* to run and puts
results into the :class:`app.session.Session`, which the views listen to.  The actions live in
one mixin per concern: :mod:`app.window_layout` (docks, menus, settings), :mod:`app.window_open`
(opening things, recent files), :mod:`app.window_synthesis` (synthesis actions) and
:mod:`app.window_io` (save, import, export, evaluate).
"""

from __future__ import annotations

import logging

from PySide6.QtCore import QSettings, Qt, Signal
from PySide6.QtWidgets import QLabel, QMainWindow, QMessageBox

from vsynth.io.kinds import classify_path

from .devices import Devices
from .playback import AudioOutput, Clock
from .remembered import Remembered
from .session import Session
from .window_io import IOMixin
from .window_layout import SETTINGS_ENV, LayoutMixin, make_settings
from .window_open import OpeningMixin, build_config_for
from .window_synthesis import SynthesisMixin
from .workers import JobRunner

__all__ = ["MainWindow", "SETTINGS_ENV", "build_config_for", "classify_path", "make_settings"]

log = logging.getLogger("vsynth.app")


class MainWindow(LayoutMixin, OpeningMixin, SynthesisMixin, IOMixin, QMainWindow):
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
        self.remembered = Remembered(self.settings)  # the dialogs' last audio, transcript, export format
        self.auto_build = auto_build
        self.session = Session()
        self.messages: list[str] = []  # every status message (tests read it)
        self.errors: list[str] = []  # every error shown
        self._boxes: list[QMessageBox] = []
        self.audio = AudioOutput(notify=self.status_message, enabled=audio)
        self.devices = Devices()  # the microphone, probed once when first needed (app.devices)
        self.clock = Clock(self.session, self.audio, self)
        self.jobs = JobRunner(self, self.show_error, self.statusBar(), notify=self.status_message)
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
        from .workers import StatusProgress

        probe = StatusProgress("probe")
        self.statusBar().setFixedHeight(max(probe.sizeHint().height(), self._status_label.sizeHint().height()) + 6)
        probe.deleteLater()
        s = self.session
        for ev in (s.events.corpus, s.events.model, s.events.result, s.events.utterance):
            ev.connect(self._update_status)
        s.events.corpus.connect(self._on_corpus)
        s.events.model.connect(self._on_model)
        s.events.result.connect(self._on_result)
        s.events.previous.connect(self._on_previous)
        s.events.comparing.connect(lambda on: self.act["compare"].setChecked(bool(on)))
        s.events.utterance.connect(self._on_utterance)
        s.events.utterance.connect(self._end_live_view)
        self._restore_settings()
        from .window_fit import DockFit

        self.dock_fit = DockFit(self)  # below the side-by-side layout's size the docks tab (app.window_fit)
        self._update_status()
        self._update_actions()
        self._update_title()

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
            parts.append(f"corpus: {c.name} ({c.n_sentences} sentences, {c.n_frames} frames, "
                         f"{c.duration / 60:.1f} min)")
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
        """Enable the actions that can act now; each disabled one keeps the reason, which the status bar
        shows while the pointer is on it (app.why_disabled)."""
        from .devices import NO_CAMERA_SUPPORT
        from .why_disabled import set_enabled

        s = self.session
        has_model, has_result = s.model is not None, s.result is not None
        no_model = ("the model is still building (see the status bar)" if self.jobs.is_running("build") else
                    "no model yet: open a corpus and let the model build, or open a model")
        no_result = "no synthesis result yet: synthesise something first (Synthesis menu)"
        for k in ("save_result", "export", "retarget", "show_result"):
            set_enabled(self.act[k], has_result, no_result)
        for k in ("synthesise", "open_audio", "synth_heldout", "evaluate", "live"):
            set_enabled(self.act[k], has_model, no_model)
        set_enabled(self.act["synth_sentence"], has_model and s.corpus is not None,
                    no_model if not has_model else "no corpus open: the model alone has no recorded sentences")
        set_enabled(self.act["compare"], s.previous is not None,
                    "nothing to compare yet: a second synthesis (or Use this unit) keeps the first as A")
        set_enabled(self.act["build"], s.corpus is not None, "no corpus open: File > Open corpus…")
        mic_ok, mic_why = (True, "") if self.live_microphone_factory is not None else self.devices.microphone_known()
        set_enabled(self.act["live_mic"], has_model and mic_ok, no_model if not has_model else mic_why)
        set_enabled(self.act["record"], self.camera_factory is not None or self.devices.camera_support(),
                    NO_CAMERA_SUPPORT)
        live = getattr(self, "live", None)
        set_enabled(self.act["live_stop"], live is not None and live.running, "no live synthesis is running")

    def _update_info(self) -> None:
        """The Summary tab's text, written on a later turn of the event loop (a corpus summary and
        a result's scores take 10-20 ms: not in the callback that opened them)."""
        from .views._defer import post

        post(("info", id(self)), self._write_info, self)

    def _write_info(self) -> None:
        from vsynth.model.report import corpus_summary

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
        self.info.setPlainText(("\n\n" + "─" * 40 + "\n\n").join(parts) if parts else "Nothing loaded yet.")

    # ------------------------------------------------------------------ session reactions
    def _on_corpus(self, _c) -> None:
        self._update_title()
        self._fill_utterance_box()
        self._update_actions()
        self._update_info()

    def _on_model(self, _m) -> None:
        self._update_actions()
        self._update_info()

    def _on_previous(self, previous) -> None:
        if previous is None:
            self.session.comparing = False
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
        self.utterance_box.setToolTip(self.utterance_box.currentText())
        self.utterance_box.blockSignals(False)

    def _end_live_view(self, _u) -> None:
        """Something else is shown: a live run stops and its captions go (app.shown)."""
        s = self.session
        if s.live is None:
            return
        live = getattr(self, "live", None)
        if live is not None and live.running:
            live.stop()
            self.act["live_stop"].setEnabled(False)
        s.live = None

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
        # the drop-down shows whole sentences even though the box itself stays narrow
        view = box.view()
        view.setTextElideMode(Qt.ElideNone)
        scr = self.screen().availableGeometry().width() if self.screen() is not None else 1600
        fm = view.fontMetrics()
        widest = max((fm.horizontalAdvance(box.itemText(i)) for i in range(box.count())), default=0)
        view.setMinimumWidth(min(widest + 32, int(0.9 * scr)))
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

    def warm_up(self) -> None:
        """Load the audio front end and numba kernels in the background (see :func:`app.warm_up.warm_up`),
        and draw a stand-in face once (:meth:`app.views.mesh.MeshPair.warm_up`) on a later turn."""
        from .views._defer import post
        from .warm_up import warm_up

        pair = self.mesh_view.pair
        post(("warm-up", id(pair)), pair.warm_up, pair)

        self.jobs.run(warm_up(), name="warm-up", title="Warming up", ui=False,
                      on_error=lambda e: log.warning("warm-up failed: %s", e))

    # ------------------------------------------------------------------ shutdown
    def shutdown(self) -> None:
        """Stop playback and workers, close every 3D view (idempotent)."""
        if getattr(self, "_shut", False):
            return
        self._shut = True
        self.closed_ = True  # its deferred steps (the Summary text) are dropped
        self.clock.pause()
        self.stop_live()
        self.audio.stop()
        if not self.jobs.close(20000):
            log.warning("jobs still running at shutdown: %s", ", ".join(
                f"{w.name} ({w.last_progress})" for w in self.jobs.active))
        self.close_error_boxes()
        for view in (self.timeline, self.units):
            view.closed_ = True  # their deferred steps are dropped (app.views._defer)
        self.timeline.arkit.close()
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


