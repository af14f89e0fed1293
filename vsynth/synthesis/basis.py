"""The shape basis that the rows of a batch share (result formats 2 and 3, :mod:`vsynth.synthesis.result`).

The basis (``k x 3V`` float32, a third of a row's bytes) is written once into the results' folder as
``basis-DIGEST.npy`` (:func:`share_basis`), named by its BLAKE2b-128 digest (:func:`basis_digest`); each row's
header names that file and digest, and :func:`shared_basis_of` reads it back, refusing in one line a file that is
missing or holds another basis.  :func:`meshes_of` is the product a positions-only row's meshes are.
"""

from __future__ import annotations

import hashlib
import re
import weakref
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vsynth.errors import VSynthError

__all__ = ["SharedBasis", "share_basis", "basis_digest", "meshes_of", "shared_basis_of", "digest_of", "basis_extent",
           "vertex_bound"]

_BASIS_NAME = re.compile(r"^basis-[0-9a-f]{32}\.npy$")


def basis_digest(basis: np.ndarray) -> str:
    """BLAKE2b-128 (hex) of a shape basis: its dtype, shape and values (C order)."""
    a = np.ascontiguousarray(basis)
    h = hashlib.blake2b(digest_size=16)
    h.update(f"{a.dtype.str}{a.shape}".encode())
    h.update(memoryview(a.reshape(-1).view(np.uint8)))
    return h.hexdigest()


_DIGESTS: dict[int, tuple] = {}  # id(array) -> (weak reference, digest): a worker hashes its model's basis once


def digest_of(basis: np.ndarray) -> str:
    """:func:`basis_digest`, remembered for the array object (a model's basis, never changed in place)."""
    hit = _DIGESTS.get(id(basis))
    if hit is not None and hit[0]() is basis:
        return hit[1]
    digest = basis_digest(basis)
    key = id(basis)
    try:
        ref = weakref.ref(basis, lambda _r: _DIGESTS.pop(key, None))
    except TypeError:  # not a weak-referenceable array: hashed every time
        return digest
    _DIGESTS[id(basis)] = (ref, digest)
    return digest


@dataclass(frozen=True)
class SharedBasis:
    """A shape basis written once into a folder of results (:func:`share_basis`): ``name`` is its file there
    (``basis-DIGEST.npy``), ``digest`` its :func:`basis_digest`.  Small and picklable: batch tasks get it."""

    name: str
    digest: str


def share_basis(folder, basis: np.ndarray) -> SharedBasis:
    """Write ``basis`` into ``folder`` as ``basis-DIGEST.npy`` (atomically; kept when a file of that name
    already holds it) for the results saved there with ``Result.save(..., basis=...)``."""
    from vsynth.checks.validate import check_finite
    from vsynth.io.files import atomic_save_npy

    target_dir = Path(folder)
    if basis.ndim != 2:
        raise VSynthError(f"a shape basis has 2 dimensions (k x 3V); got shape {basis.shape}", path=target_dir)
    check_finite("basis", basis, path=target_dir)  # once here, for every row saved against it
    digest = digest_of(basis)
    shared = SharedBasis(f"basis-{digest}.npy", digest)
    target = target_dir / shared.name
    try:
        if target.is_file() and basis_digest(_read_basis(target)) == digest:
            return shared
    except VSynthError:
        pass  # damaged: written again
    atomic_save_npy(target, np.ascontiguousarray(basis))
    return shared


def _read_basis(path: Path, row: Path | None = None) -> np.ndarray:
    """The array of a shared basis file (errors name ``row``, the result that needs it, when given)."""
    from vsynth.io.read import load_npy

    try:
        return load_npy(path, kind="npy", what="a shared shape basis")
    except VSynthError as exc:
        if row is None:
            raise
        raise VSynthError(f"its shape basis file {path.name} cannot be read ({exc.message})", path=row) from None


def meshes_of(positions: np.ndarray, basis: np.ndarray, mean: np.ndarray) -> np.ndarray:
    """Shape coefficients [shape=(L, k)] -> meshes [shape=(L, V, 3)], float32: what a model's
    ``meshes(positions)`` computes (:meth:`vsynth.stages.pca.ShapePCA.inverse_transform`, the same product
    ``positions @ basis[:k] + mean``), on one BLAS thread as synthesis does, so the same bits on the same BLAS."""
    from vsynth.stages.pca import ShapePCA
    from vsynth.threads import one_blas_thread

    pca = ShapePCA(n_components=basis.shape[0])
    pca.components_, pca.mean_ = basis, mean
    with one_blas_thread():
        return pca.inverse_transform(positions).reshape(len(positions), -1, 3)


def basis_extent(basis: np.ndarray, mean: np.ndarray) -> tuple[float, float]:
    """``(max|mean|, max|basis|)``: what :func:`vertex_bound` needs of a shape basis (a model keeps it)."""
    with np.errstate(all="ignore"):
        return float(np.abs(mean).max(initial=0.0)), float(np.abs(basis).max(initial=0.0))


def vertex_bound(positions: np.ndarray, extent: tuple[float, float]) -> float:
    """A bound on every coordinate of ``positions @ basis + mean`` [shape=(L, k)] without computing it:
    ``max|mean| + k max|z| max|basis|`` (``extent`` from :func:`basis_extent`; finite positions)."""
    mean, basis = extent
    return mean + positions.shape[1] * float(np.abs(positions).max(initial=0.0)) * basis


def shared_basis_of(h: dict, z, path: Path) -> np.ndarray:
    """The shape basis a result of format 2 or 3 names in its header ``h`` (``z`` its open npz), read from
    beside ``path`` and checked against the digest the row recorded; one line when it is missing or another."""
    ref = h.get("basis_file")
    name = ref.get("name") if isinstance(ref, dict) else None
    digest = ref.get("digest") if isinstance(ref, dict) else None
    if "basis" in z.files or not isinstance(name, str) or not _BASIS_NAME.match(name) or not isinstance(digest, str):
        raise VSynthError("the result header's 'basis_file' is malformed (a row of a batch names its shared "
                          "basis-DIGEST.npy)", path=path)
    target = path.parent / name
    if not target.is_file():
        raise VSynthError(f"its shape basis file {name} is missing from {path.parent} (the rows of a batch share "
                          "the model's basis in their folder: keep that file beside them)", path=path)
    basis = _read_basis(target, path)
    if basis_digest(basis) != digest:
        raise VSynthError(f"its shape basis file {name} holds another basis than the one this row was made with "
                          f"(digest {basis_digest(basis)[:12]}..., expected {digest[:12]}...)", path=path)
    return basis
