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
        members = _members(batch_out / f"{row}.npz")
        assert "basis" not in members and "meshes" not in members and "positions" in members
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
    """``vsynth synth`` results (and files written before batches shared the basis) are version 1, whole;
    a batch row is version 3 (shared basis, positions only)."""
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
        assert json.loads(str(z["header"][()]))["format_version"] == 3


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


def _format_version(path: Path) -> int:
    import json

    with np.load(path) as z:
        return json.loads(str(z["header"][()]))["format_version"]


def test_a_positions_only_row_loads_with_the_meshes_synthesis_gives(small_model, batch_folder, batch_out):
    """A batch row stores no meshes (version 3): loaded, its meshes are the ones a synthesis of the same input
    computes (``vsynth synth``: meshes in the file), to the bit, and a 9-10x smaller file."""
    from vsynth.synthesis import Result
    from vsynth.synthesis.job import file_job

    for row in ("s0", "s1"):
        saved = Result.load(batch_out / f"{row}.npz")
        assert _format_version(batch_out / f"{row}.npz") == 3 and saved.meshes_derived
        alone = run(file_job(small_model, str(batch_folder / f"{row}.wav"), labels=str(batch_folder / f"{row}.lab")))
        assert not alone.meshes_derived and saved.n_frames == alone.n_frames
        assert saved.meshes.dtype == alone.meshes.dtype == np.float32
        assert np.array_equal(saved.meshes, alone.meshes)
        assert np.array_equal(saved.trace.positions, alone.trace.positions)


def test_a_row_with_its_meshes_from_before_still_loads(small_model, batch_out, tmp_path):
    """A row of a batch before this version (version 2: shared basis, meshes stored) and a result saved alone
    (version 1) load with the same meshes as the positions-only row."""
    import shutil

    from vsynth.synthesis import Result
    from vsynth.synthesis.result import share_basis

    r = Result.load(batch_out / "s0.npz")
    old = Result.load(batch_out / "s0.npz")
    old.meshes = old.meshes.copy()  # meshes set, not derived: written as they are
    shared = share_basis(tmp_path, old.basis)
    old.save(tmp_path / "v2.npz", basis=shared)
    assert _format_version(tmp_path / "v2.npz") == 2 and "meshes" in _members(tmp_path / "v2.npz")
    v2 = Result.load(tmp_path / "v2.npz")
    assert not v2.meshes_derived and np.array_equal(v2.meshes, r.meshes)
    old.save(tmp_path / "v1.npz")
    assert _format_version(tmp_path / "v1.npz") == 1 and np.array_equal(Result.load(tmp_path / "v1.npz").meshes,
                                                                         r.meshes)
    shutil.copy(batch_out / "s0.npz", tmp_path / "v3.npz")  # beside the same basis file
    assert np.array_equal(Result.load(tmp_path / "v3.npz").meshes, r.meshes)


def test_a_positions_only_row_without_its_basis_is_refused_in_one_line(batch_out, tmp_path):
    from vsynth.synthesis import Result

    shutil.copy(batch_out / "s1.npz", tmp_path / "s1.npz")
    assert _format_version(tmp_path / "s1.npz") == 3
    with pytest.raises(VSynthError) as e:
        Result.load(tmp_path / "s1.npz")
    line = _one_line(e)
    assert "basis-" in line and "missing" in line and str(tmp_path / "s1.npz") in line
