"""The synthesis actions: a corpus sentence, a held-out sentence, audio with phones from a label
file, a transcript (forced alignment) or recognition, a unit swap.  Every synthesis runs as a job;
the result shown before is kept to compare (Ctrl+B)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["SynthesisMixin"]


def _config_key(config) -> str:
    import json

    return json.dumps(config.to_dict(), sort_keys=True, default=str)


class SynthesisMixin:
    """Synthesis actions of :class:`app.main_window.MainWindow`."""

    def _need_model(self) -> bool:
        if self.session.model is None:
            self.show_error("Synthesis", "no model yet: open a corpus and let the model build, or open a model")
            return False
        return True

    def _run_synthesis(self, job, *, title: str, message, then=None, key=None, explain=None) -> None:
        """Run synthesis ``job``; its result is shown with the one before kept to compare (Ctrl+B),
        the unit-selection panel comes to the front and the status says what happened
        (``message(result) -> str``), also when cancelled.

        ``key`` names the request (what, from which inputs, with which settings): a request whose
        synthesis is running, or whose result is the one shown, is not run again (synthesis is
        deterministic), so a double click never pushes out the result kept to compare.
        ``explain(result)`` runs in the worker after the job; ``then(result, explained)``."""
        if key is not None:
            if any(getattr(w, "request", None) == key for w in self.jobs.active):
                self.status_message("already synthesising this; the repeated request is ignored")
                return
            if self.session.result is not None and self._key_of(self.session.result) == key:
                self.status_message("this synthesis is already the one shown (same inputs and settings)")
                return

        def done(value):
            result, explained = value
            kept = self.session.result is not None
            if key is not None:
                self._remember_key(result, key)
            self.session.show_result(result, keep_previous=True)
            if then is not None:
                then(result, explained)
            else:
                self.units.show_swap_report("")
            self.docks["units"].raise_()
            self.status_message(message(result) + ("; the previous result is kept (Ctrl+B compares)" if kept else ""))
            self.loaded.emit("result")

        regions = self.session.model.regions if self.session.model is not None else None

        def with_quantities():
            """The job, then (still in the worker) the numbers and tracks the views show."""
            from .session import result_quantities

            result = yield from job
            result_quantities(result, regions)
            return result, (explain(result) if explain is not None else None)

        worker = self.jobs.run(with_quantities(), name="synthesise", title=title, on_result=done, dialog=True,
                               on_cancel=lambda: self.status_message("synthesis cancelled; nothing changed"))
        worker.request = key

    def _remember_key(self, result, key) -> None:
        import weakref

        keys = {k: v for k, v in getattr(self, "_result_keys", {}).items() if v[0]() is not None}
        keys[id(result)] = (weakref.ref(result), key)
        self._result_keys = keys

    def _key_of(self, result):
        """The request that made ``result`` (None: not made by this window, e.g. opened from a file)."""
        hit = getattr(self, "_result_keys", {}).get(id(result))
        return hit[1] if hit is not None and hit[0]() is result else None

    def _config(self, config=None):
        """The synthesis settings: ``config`` if given, else the session's (set by the synthesis dialog)."""
        return config or self.session.synthesis_config

    def synthesise(self, audio, sr, segments=None, *, text=None, truth=None, meta=None, config=None,
                   labels_path=None) -> None:
        """Synthesise in the background; phones from ``segments``, a label file, ``text`` (forced alignment)
        or, with none of them, recognition - chosen by :func:`vsynth.synthesis.phones.phones_for`."""
        if not self._need_model():
            return
        from vsynth.synthesis import PHONE_SOURCES, file_job

        job = file_job(self.session.model, audio, sr, segments=segments, labels=labels_path, text=text,
                       config=self._config(config), truth=truth, meta=meta)

        def message(result):
            if result.phone_source["kind"] == "recognised":
                return "warning: phones were " + PHONE_SOURCES["recognised"]
            return "synthesis done: " + result.summary().splitlines()[0]

        key = None if meta is None or meta.get("audio") in (None, "microphone") else (
            "file", str(meta.get("audio")), str(labels_path), text, _config_key(self._config(config)))
        self._run_synthesis(job, title="Synthesising", message=message, key=key)

    def synthesise_sentence(self, i: int, config=None) -> None:
        """Synthesise corpus sentence ``i`` from its audio and phones; truth = its recorded frames."""
        s = self.session
        if s.corpus is None or not self._need_model():
            return
        corpus = s.corpus
        sen = corpus.sentences[i]
        config = self._config(config)

        def job():
            from vsynth.synthesis import synthesis_job

            y, sr = corpus.audio(i)
            truth = np.asarray(corpus.sentence_frames(i), np.float32)
            return (yield from synthesis_job(s.model, y, sr, corpus.segments[i], config=config, truth=truth,
                                             meta={"sentence_id": sen.id, "text": sen.text, "sentence": int(i)}))

        self._run_synthesis(job(), title=f"Synthesising sentence {sen.id}",
                            message=lambda _r: f"synthesised sentence {sen.id}",
                            key=("sentence", corpus.fingerprint, int(i), _config_key(config)))

    def synthesise_current_sentence(self) -> None:
        u = self.session.utterance
        if u is not None and u.kind == "sentence":
            self.synthesise_sentence(u.sentence)
        elif self.session.corpus is not None:
            self.synthesise_sentence(0)

    def synthesise_heldout(self, index: int, config=None) -> None:
        """The virtual speaker says held-out sentence ``index``; synthesise it and keep its true motion."""
        if not self._need_model():
            return
        model = self.session.model
        config = self._config(config)

        def job():
            from vsynth.jobs import Progress
            from vsynth.speaker.generate import load_sentences, speak
            from vsynth.synthesis import synthesis_job

            texts = load_sentences("heldout")
            st = texts[index % len(texts)]
            yield Progress("speak", 0.02, f"the virtual speaker says: {st.text}")
            spoken = speak(st.text, rng=np.random.default_rng([7, index]), fps=model.fps)
            truth = spoken.frames if spoken.frames.shape[1] == model.n_vertices else None
            return (yield from synthesis_job(model, spoken.audio, spoken.sr, spoken.segments,
                                             config=config, truth=truth,
                                             meta={"text": st.text, "heldout": st.id}))

        self._run_synthesis(job(), title="Synthesising a held-out sentence",
                            message=lambda r: "synthesised held-out sentence" + (
                                "" if r.truth is not None else " (no truth: the model is not of the virtual speaker)"),
                            key=("heldout", int(index), _config_key(config)))

    def resynthesise(self, segment: int, unit: int) -> None:
        """Force ``unit`` for target ``segment`` of the current result and re-synthesise (the old one is
        kept); the unit panel then reports what changed, and the two results are shown side by side."""
        s = self.session
        if s.result is None or not self._need_model():
            return
        from vsynth.synthesis import resynthesis_job
        from vsynth.synthesis.compare import result_change

        before = s.result
        sel = before.trace.selections[segment]
        hits = np.flatnonzero(np.asarray(sel.candidates) == unit)
        rank = int(hits[0]) + 1 if len(hits) else 0
        regions = s.model.regions if s.model is not None else None

        def report(result, change):
            from .quantities import swap_report
            from .session import result_quantities

            text = swap_report(change, fps=result.fps, segment=segment, unit=unit, phone=sel.phone, rank=rank,
                               n_candidates=len(sel.candidates),
                               before_scores=result_quantities(before, regions)["scores"],
                               after_scores=result_quantities(result, regions)["scores"])
            self.session.select_phone(segment, seek=False)
            self.units.show_swap_report(text, result)
            self.session.comparing = not change.identical  # the faces A / B, when there is a difference to see
            self.last_swap_report = text

        self._run_synthesis(resynthesis_job(s.model, before, segment=segment, unit=unit), title="Re-synthesising",
                            message=lambda r: f"re-synthesised with unit {unit} for phone {segment}",
                            then=report, key=("swap", id(before), int(segment), int(unit)),
                            explain=lambda r: result_change(before, r))

    def _synth_from_files(self, audio_path, labels_path=None, text_path=None) -> None:
        if labels_path is None and text_path is None:
            self.ask_synthesise(audio_path=audio_path)
            return
        if not self._need_model():
            return
        from vsynth.io.audio import load_audio

        def job():
            from vsynth.jobs import Progress

            yield Progress("audio", 0.0, f"reading {Path(audio_path).name}")
            y, sr = load_audio(audio_path, min_duration=0.1)
            text = Path(text_path).read_text(encoding="utf-8").strip() if text_path is not None else None
            return y, sr, text

        def done(value):
            y, sr, text = value
            meta = {"audio": str(audio_path), **({"text": text} if text else {})}
            self.synthesise(y, sr, labels_path=labels_path, text=text, meta=meta)

        self.jobs.run(job(), name="read_audio", title="Reading audio", on_result=done, dialog=False)

    def ask_synthesise(self, *_a, audio_path=None) -> None:
        if not self._need_model():
            return
        from .dialogs import SynthesisDialog

        dlg = SynthesisDialog(self.session, self.audio, self, audio_path=audio_path,
                              microphone=self.devices.microphone(), remembered=self.remembered)
        dlg.accepted.connect(lambda: self._run_synthesis_dialog(dlg))
        dlg.open()
        self._synth_dialog = dlg

    def _run_synthesis_dialog(self, dlg) -> None:
        spec = dlg.spec()
        config = spec["config"]
        self.session.synthesis_config = config  # the dialog's settings are the session's from now on
        if spec["source"] == "sentence":
            self.synthesise_sentence(spec["sentence"], config=config)
        elif spec["source"] == "heldout":
            self.synthesise_heldout(spec["heldout"], config=config)
        elif spec["source"] == "recording":
            self.synthesise(spec["audio"], spec["sr"], text=spec.get("text"), labels_path=spec.get("labels"),
                            meta={"audio": "microphone", "text": spec.get("text") or ""}, config=config)
        else:
            def job():
                from vsynth.io.audio import load_audio

                yield from ()
                return load_audio(spec["audio_path"], min_duration=0.1)

            def done(v):
                y, sr = v
                meta = {"audio": str(spec["audio_path"]), **({"text": spec["text"]} if spec.get("text") else {})}
                self.synthesise(y, sr, text=spec.get("text"), labels_path=spec.get("labels"), meta=meta,
                                config=config)

            self.jobs.run(job(), name="read_audio", title="Reading audio", on_result=done, dialog=False)

    def ask_synthesise_heldout(self) -> None:
        from PySide6.QtWidgets import QInputDialog

        from vsynth.speaker.generate import load_sentences

        texts = load_sentences("heldout")
        items = [f"{t.id}  {t.text}" for t in texts]
        item, ok = QInputDialog.getItem(self, "Held-out sentence", "The virtual speaker says:", items, 0, False)
        if ok and item:
            self.synthesise_heldout(items.index(item))

    # ---- live mode (app.live_mode)
    def start_live(self, audio, sr, *, segments=None, transcript=None, speed: float = 1.0, lag_frames: int = 2,
                   source=None):
        """Stream ``audio`` at ``speed`` x real time (or an audio ``source``, e.g. the microphone) through
        the live synthesiser into the synthetic face; phones from ``segments``, a ``transcript`` or
        recognition."""
        if not self._need_model():
            return None
        from vsynth.errors import VSynthError

        from .live_mode import LiveController, StreamSource

        self.stop_live()
        self.clock.pause()
        self.live = LiveController(self.session.model, self.mesh_view, notify=self.status_message,
                                   lag_frames=lag_frames, parent=self)
        self.live.finished.connect(lambda: self.act["live_stop"].setEnabled(False))
        self.live.finished.connect(self._keep_live_result)
        src = source if source is not None else StreamSource(audio, sr, speed=speed)
        try:
            self.live.start(src, segments=segments, transcript=transcript)
        except VSynthError as e:
            getattr(src, "stop", lambda: None)()  # e.g. close the microphone again
            self.show_error("Live", str(e))
            return None
        self.act["live_stop"].setEnabled(True)
        return self.live

    def _keep_live_result(self) -> None:
        """The finished live run becomes the session's result (Show the result plays it back; the Viterbi
        debugger marks where work was shed)."""
        live = getattr(self, "live", None)
        r = live.result() if live is not None and not live.error else None
        if r is not None:
            self.session.result = r

    def stop_live(self) -> None:
        live = getattr(self, "live", None)
        if live is not None and live.running and getattr(live.source, "stop", None) is not None:
            live.finish()  # a microphone: stop recording, what arrived is still shown, then the status line
        elif live is not None and live.running:
            live.stop()
            self.status_message("live synthesis stopped")
        self.act["live_stop"].setEnabled(False)

    def ask_live(self) -> None:
        if not self._need_model():
            return
        from vsynth.io.kinds import AUDIO_SUFFIXES, LABEL_SUFFIXES, name_filter

        audio = self._ask_path("Live: audio file", name_filter("audio", AUDIO_SUFFIXES))
        if not audio:
            return
        labels = self._ask_path("Live: phones (optional; Cancel = a transcript or recognition)",
                                name_filter("labels", LABEL_SUFFIXES))
        text = None if labels else self._ask_live_transcript()
        if text is False:
            return
        from vsynth.errors import VSynthError
        from vsynth.io.audio import load_audio
        from vsynth.synthesis import phones_for

        try:
            y, sr = load_audio(audio, min_duration=0.1)
            seg = phones_for(y, sr, labels=labels).segments if labels else None
        except VSynthError as e:
            self.show_error("Live", str(e))
            return
        self.start_live(y, sr, segments=seg, transcript=text)

    live_microphone_factory = None
    """Callable ``(sr) -> source`` for "Live from the microphone" (default :class:`app.live_mode.MicrophoneSource`)."""

    def _ask_live_transcript(self):
        """The sentence the user will say (empty: recognise phones); False if cancelled."""
        from PySide6.QtWidgets import QInputDialog

        text, ok = QInputDialog.getText(self, "Live: transcript",
                                        "What will be said (optional; empty = recognise the phones):")
        return text.strip() if ok else False

    def ask_live_microphone(self) -> None:
        if not self._need_model():
            return
        if self.live_microphone_factory is None:  # the default input: is there one? (probed once, app.devices)
            ok, why = self.devices.microphone()
            if not ok:
                self._update_actions()
                self.show_error("Live from the microphone", why)
                return
        text = self._ask_live_transcript()
        if text is False:
            return
        from .live_mode import MicrophoneSource

        factory = self.live_microphone_factory or MicrophoneSource
        try:
            source = factory(16000)
        except Exception as e:  # noqa: BLE001 - no device, no PortAudio, a busy device: one line, no traceback
            msg = (str(e).strip().splitlines() or [type(e).__name__])[0]
            self.show_error("Live", f"the microphone could not be opened: {msg}")
            return
        return self.start_live(None, source.sr, transcript=text or None, source=source)
