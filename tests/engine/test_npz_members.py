"""save_npz writes each array's memory straight into the archive: the members are numpy's own, byte for byte."""

from __future__ import annotations

import io
import zipfile

import numpy as np

from vsynth.io.npfiles import _savez, load_npz, save_npz


def test_members_equal_numpys_savez_for_every_kind_of_array():
    arrays = {"f32": np.arange(12, dtype=np.float32).reshape(3, 4), "text": np.array("héllo"),
              "empty": np.zeros((0, 3)), "strided": np.arange(10)[::2], "bool": np.array([True, False]),
              "dates": np.array(["2020-01-01"], dtype="datetime64[D]"), "fortran": np.asfortranarray(np.ones((3, 2))),
              "record": np.zeros(3, dtype=[("x", "<f4"), ("y", "<i8")]), "big": np.ones((50, 4320, 3), np.float32)}
    ours, theirs = io.BytesIO(), io.BytesIO()
    _savez(ours, arrays)
    np.savez(theirs, **arrays)
    a, b = zipfile.ZipFile(ours), zipfile.ZipFile(theirs)
    assert a.namelist() == b.namelist()
    assert [n for n in a.namelist() if a.read(n) != b.read(n)] == []


def test_save_npz_round_trip(tmp_path):
    meshes = np.random.default_rng(0).normal(size=(7, 5, 3)).astype(np.float32)
    save_npz(tmp_path / "r.npz", {"format": "t", "format_version": 1}, {"meshes": meshes})
    z, h = load_npz(tmp_path / "r.npz", fmt="t", version=1, what="test file")
    assert np.array_equal(z["meshes"], meshes) and h["format"] == "t"
