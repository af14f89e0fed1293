"""The engine never imports Qt: checked in a fresh interpreter and by import-linter."""

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

QT = ("PySide6", "PyQt5", "PyQt6", "shiboken6", "pyqtgraph", "pyvistaqt", "superqt", "qtpy")


def test_importing_every_engine_module_loads_no_qt():
    code = f"""
import importlib, pkgutil, sys
import vsynth
names = [m.name for m in pkgutil.walk_packages(vsynth.__path__, 'vsynth.')]
for n in names:
    importlib.import_module(n)
bad = sorted(m for m in sys.modules if m.split('.')[0] in {QT!r})
print(len(names))
assert not bad, bad
"""
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert int(out.stdout.strip().splitlines()[-1]) >= 20  # really walked the package


def test_import_linter_contract_holds():
    exe = shutil.which("lint-imports") or str(Path(sys.executable).parent / "lint-imports")
    out = subprocess.run([exe], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "1 kept, 0 broken" in out.stdout
