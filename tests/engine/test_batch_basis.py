"""The rows of a batch share the model's shape basis: one ``basis-DIGEST.npy`` in the folder of results, named
by every row's file; a row whose basis file is missing or holds another basis is refused in one line."""

from __future__ import annotations

import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

from vsynth.errors import VSynthError
from vsynth.jobs import run


@pytest.fixture(scope="module")
def batch_folder(tmp_path_factory):
    from test_batch import make_batch_folder

    return make_batch_folder(tmp_path_factory.mktemp("batch") / "in", n=2)


@pytest.fixture(scope="module")
def batch_out(small_model, batch_folder, tmp_path_factory):
    from vsynth.synthesis.batch import batch_job

    out = tmp_path_factory.mktemp("batch-out") / "out"
    run(batch_job(small_model, batch_folder, out))
    return out


def _members(path: Path) -> list[str]:
    with zipfile.ZipFile(path) as z:
        return [n.removesuffix(".npy") for n in z.namelist()]


def _one_line(exc) -> str:
    text = str(exc.value)
    assert "\n" not in text
    return text


def test_the_batch_folder_stores_the_basis_once_and_the_rows_load_it(small_model, batch_folder, batch_out):
    from vsynth.synthesis import Result
    from vsynth.synthesis.batch import batch_job
    from vsynth.synthesis.result import basis_digest

    bases = sorted(batch_out.glob("basis-*.npy"))
    assert [p.name for p in bases] == [f"basis-{basis_digest(small_model.pca.components_)}.npy"]
    assert np.array_equal(np.load(bases[0]), small_model.pca.components_)
    for row in ("s0", "s1"):
        assert "basis" not in _members(batch_out / f"{row}.npz") and "meshes" in _members(batch_out / f"{row}.npz")
        r = Result.load(batch_out / f"{row}.npz")
        assert np.array_equal(r.basis, small_model.pca.components_) and r.basis.dtype == \
            small_model.pca.components_.dtype
        assert np.array_equal(r.basis_mean, small_model.pca.mean_)
    run(batch_job(small_model, batch_folder, batch_out, force=True))  # a re-run keeps the one file
    assert sorted(batch_out.glob("basis-*.npy")) == bases


def test_a_row_moved_away_from_its_basis_is_refused_in_one_line(batch_out, tmp_path):
    from vsynth.synthesis import Result

    shutil.copy(batch_out / "s0.npz", tmp_path / "s0.npz")
    with pytest.raises(VSynthError) as e:
        Result.load(tmp_path / "s0.npz")
    line = _one_line(e)
    assert "basis-" in line and "missing" in line and str(tmp_path / "s0.npz") in line


def test_a_row_beside_another_basis_is_refused_in_one_line(small_model, batch_out, tmp_path):
    from vsynth.synthesis import Result

    name = next(batch_out.glob("basis-*.npy")).name
    shutil.copy(batch_out / "s1.npz", tmp_path / "s1.npz")
    other = small_model.pca.components_.copy()
    other[0, 0] += 1.0
    np.save(tmp_path / name, other)  # the right name, another basis
    with pytest.raises(VSynthError) as e:
        Result.load(tmp_path / "s1.npz")
    line = _one_line(e)
    assert name in line and "another basis" in line and str(tmp_path / "s1.npz") in line
    (tmp_path / name).write_bytes(b"not an array")
    with pytest.raises(VSynthError) as e:
        Result.load(tmp_path / "s1.npz")
    assert name in _one_line(e) and "cannot be read" in str(e.value)


def test_a_result_saved_alone_holds_its_basis_in_the_first_format(small_model, batch_out, tmp_path):
    """``vsynth synth`` results (and files written before batches shared the basis) are version 1, whole."""
    import json

    from vsynth.synthesis import Result

    r = Result.load(batch_out / "s0.npz")
    alone = r.save(tmp_path / "alone.npz")
    assert "basis" in _members(alone)
    with np.load(alone) as z:
        assert json.loads(str(z["header"][()]))["format_version"] == 1
    q = Result.load(alone)
    assert np.array_equal(q.basis, small_model.pca.components_) and np.array_equal(q.meshes, r.meshes)
    with np.load(batch_out / "s0.npz") as z:
        assert json.loads(str(z["header"][()]))["format_version"] == 2


def test_a_row_is_never_saved_against_a_basis_it_does_not_hold(small_model, batch_out, tmp_path):
    from vsynth.synthesis import Result
    from vsynth.synthesis.result import share_basis

    r = Result.load(batch_out / "s0.npz")
    other = share_basis(tmp_path, r.basis[::-1].copy())
    with pytest.raises(VSynthError, match="not the one shared"):
        r.save(tmp_path / "row.npz", basis=other)
    (tmp_path / "elsewhere").mkdir()
    shared = share_basis(tmp_path / "elsewhere", r.basis)
    with pytest.raises(VSynthError, match="not in the result's folder"):
        r.save(tmp_path / "row.npz", basis=shared)
    assert not (tmp_path / "row.npz").exists()
