"""The dialogs only collect choices; the window runs them (synthesis dialog end to end)."""

from __future__ import annotations

from pathlib import Path

from _apphelpers import wait_jobs


def test_synthesis_dialog_corpus_sentence_runs(loaded, qtbot):
    from app.dialogs import SynthesisDialog

    w = loaded
    w.session.show_sentence(4)
    dlg = SynthesisDialog(w.session, w.audio, w)
    qtbot.addWidget(dlg)
    assert dlg.r_sentence.isChecked() and dlg.sentence_box.currentIndex() == 4
    assert not dlg.r_mic.isEnabled() or w.audio.input_available()
    dlg.levers.controls["n_units"].setValue(5)
    spec = dlg.spec()
    assert spec["source"] == "sentence" and spec["sentence"] == 4 and spec["config"].n_units == 5
    w._run_synthesis_dialog(dlg)
    qtbot.waitUntil(lambda: w.session.result is not None, timeout=60_000)
    wait_jobs(qtbot, w)
    r = w.session.result
    assert r.meta["sentence_id"] == w.session.corpus.sentences[4].id and r.meta["config"]["n_units"] == 5
    assert r.truth is not None


def test_synthesis_dialog_file_validation(loaded, qtbot, tmp_path, monkeypatch):
    from PySide6.QtWidgets import QMessageBox

    from app.dialogs import SynthesisDialog

    warned = []
    monkeypatch.setattr(QMessageBox, "warning", lambda *a, **k: warned.append(a[2]))
    dlg = SynthesisDialog(loaded.session, loaded.audio, loaded, audio_path=tmp_path / "missing.wav")
    qtbot.addWidget(dlg)
    assert dlg.r_file.isChecked()
    dlg._accept()
    assert warned and "no such file" in warned[-1] and dlg.result() == 0
    dlg.text_edit.setText("hello there")
    spec = dlg.spec()
    assert spec["source"] == "file" and spec["text"] == "hello there" and spec["labels"] is None


def test_import_and_export_dialog_specs(window, qtbot, tmp_path):
    from app.dialogs import ExportDialog, ImportDialog

    imp = ImportDialog(window)
    qtbot.addWidget(imp)
    imp.source.setText(str(tmp_path))
    imp.output.setText(str(tmp_path / "out"))
    imp.fps.setValue(30)
    imp.trust.setChecked(True)
    imp.licence.setText("CC-BY")
    s = imp.spec()
    assert s["kind"] in ("meshes", "vocaset", "ema") and s["fps"] == 30
    assert s["trust_pickle"] and s["licence"] == "CC-BY"
    assert Path(s["output"]).name == "out"
    exp = ExportDialog(window)
    qtbot.addWidget(exp)
    exp.fmt.setCurrentText("mp4")
    exp.out.setText(str(tmp_path / "a.mp4"))
    exp.side.setChecked(True)
    assert exp.spec() == {"fmt": "mp4", "out": str(tmp_path / "a.mp4"), "force": False, "side_by_side": True}


def test_no_audio_device_in_the_status_bar(make_window, small_corpus, qtbot, monkeypatch):
    import sounddevice as sd

    from app.playback import NO_AUDIO_MESSAGE

    def fail(*a, **k):
        raise sd.PortAudioError("Error querying device -1")

    monkeypatch.setattr(sd, "play", fail)
    w = make_window(audio=True)
    w.session.corpus = small_corpus
    w.session.show_sentence(0)
    w.act["play"].trigger()
    qtbot.wait(80)
    w.act["play"].trigger()
    w.act["play"].trigger()
    qtbot.wait(50)
    w.act["play"].trigger()
    assert w.messages.count(NO_AUDIO_MESSAGE) == 1
    assert w.session.time > 0.05


def test_synthesis_dialog_has_a_control_for_every_lever(loaded, qtbot):
    """The dialog's settings are generated from the config's fields; clicking one changes the config."""
    from PySide6.QtCore import Qt

    from app.dialogs import SynthesisDialog
    from vsynth.synthesis.config import SynthesisConfig, levers

    dlg = SynthesisDialog(loaded.session, loaded.audio, loaded)
    qtbot.addWidget(dlg)
    dlg.show()
    shown = {lv.name for lv in levers() if lv.dialog}
    assert set(dlg.levers.controls) == shown and len(shown) >= 12
    # every lever on a 1280 x 800 screen at once (title bar and panel left over), none cut off
    hint = dlg.sizeHint()
    assert hint.width() <= 1280 and hint.height() <= 740, hint
    assert all(c.isVisible() and c.height() >= c.minimumSizeHint().height() for c in dlg.levers.controls.values())
    assert dlg.spec()["config"] == loaded.session.synthesis_config == SynthesisConfig()
    from PySide6.QtWidgets import QStyle, QStyleOptionButton

    box = dlg.levers.controls["closure_guard"]
    opt = QStyleOptionButton()
    box.initStyleOption(opt)
    indicator = box.style().subElementRect(QStyle.SE_CheckBoxIndicator, opt, box)  # where a user clicks
    qtbot.mouseClick(box, Qt.LeftButton, pos=indicator.center())
    assert dlg.spec()["config"].closure_guard is False
    from PySide6.QtWidgets import QPushButton

    paper = next(b for b in dlg.findChildren(QPushButton) if b.text() == "The paper's")
    qtbot.mouseClick(paper, Qt.LeftButton)
    assert dlg.spec()["config"] == SynthesisConfig.paper()
