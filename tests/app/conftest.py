"""App-level fixtures: a temporary settings scope, windows that always close their 3D views, and
one synthesis result of the small corpus.

The corpus and model come from the session fixtures in tests/conftest.py (24 sentences, 60
states).  Everything runs under Xvfb (pytest-xvfb, configured in pyproject.toml).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

# ``tests/app`` (a folder without __init__.py on sys.path via pytest's rootdir insertion) would
# otherwise be picked up as a namespace package named ``app`` before an editable install's finder
# gets asked; put the project root first so ``import app`` is always the real package.
_ROOT = str(Path(__file__).resolve().parents[2])
if sys.path[:1] != [_ROOT]:
    sys.path.insert(0, _ROOT)
for _name in [m for m in sys.modules if m == "app" or m.startswith("app.")]:
    if getattr(sys.modules[_name], "__file__", None) is None:
        del sys.modules[_name]


@pytest.fixture(autouse=True)
def _app_settings(tmp_path_factory, monkeypatch):
    """QSettings go to a fresh temporary ini file for every test, never the user's."""
    d = tmp_path_factory.mktemp("settings")
    monkeypatch.setenv("VSYNTH_STUDIO_SETTINGS", str(d))
    return d


@pytest.fixture(autouse=True)
def _close_plotters():
    yield
    import pyvista

    pyvista.close_all()


@pytest.fixture(scope="session")
def small_result(small_model, small_corpus):
    """Synthesis of corpus sentence 3 (truth = its recording)."""
    from vsynth.synthesis import synthesise

    y, sr = small_corpus.audio(3)
    return synthesise(small_model, y, sr, small_corpus.segments[3], truth=np.asarray(small_corpus.sentence_frames(3)),
                      meta={"sentence_id": small_corpus.sentences[3].id, "text": small_corpus.sentences[3].text})


@pytest.fixture
def make_window(qtbot):
    """Factory of main windows (silent, no automatic build unless asked); all closed at teardown."""
    from app.main_window import MainWindow

    made = []

    def make(**kw):
        kw.setdefault("audio", False)
        kw.setdefault("auto_build", False)
        w = MainWindow(**kw)
        w.resize(1400, 900)
        w.show()
        qtbot.waitExposed(w)
        made.append(w)
        return w

    yield make
    for w in made:
        w.close()
        w.deleteLater()
    qtbot.wait(10)


@pytest.fixture
def window(make_window):
    return make_window()


@pytest.fixture
def loaded(window, small_corpus, small_model, qtbot):
    """A window with the small corpus and model in its session (no workers), sentence 0 shown."""
    s = window.session
    s.mean_shape = small_corpus.mean_shape()
    s.corpus = small_corpus
    s.model = small_model
    s.show_sentence(0)
    from _apphelpers import settle

    settle(qtbot, window)
    return window
