"""What the face pair draws a topology with, computed once per topology and kept (no Qt).

A new mesh topology (the first corpus opened, another corpus) needs per-vertex colours (the
virtual speaker's face model is made on first use: ~60 ms), the placeholder's outline edges
(~17 ms) and the normals' incidence matrix.  Computed in the GUI thread, they held the event loop
for ~100 ms when a corpus was opened; :func:`face_look` memoises them, and the worker that reads a
corpus (or a model) calls it first, so the view's own call is a lookup.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from app.view_data import outline_edges
from vsynth.animation.colours import SKIN, VertexNormals, vertex_colors

__all__ = ["FaceLook", "face_colours", "face_look", "topology_key"]

_KEEP = 4  # topologies remembered (a corpus and a model of another corpus, and some)
_LOOKS: dict = {}
_LOCK = threading.Lock()


@dataclass(frozen=True)
class FaceLook:
    """``normals``: the smooth vertex normals of the topology (None for point data); ``colours``
    [shape=(V, 3)], uint8, the export's colours; ``edges`` [shape=(m, 2)], the placeholder's outline."""

    normals: VertexNormals | None
    colours: np.ndarray
    edges: np.ndarray


def face_colours(n_vertices: int, regions: dict | None) -> np.ndarray:
    """The export's colours per vertex [shape=(V, 3)], uint8 (skin without regions)."""
    rgb = vertex_colors(n_vertices, regions) if regions else np.tile(SKIN, (n_vertices, 1))
    return (np.clip(rgb, 0, 1) * 255).astype(np.uint8)


def topology_key(n_vertices: int, faces) -> tuple:
    """Equal for meshes of the same topology (vertex count and triangles)."""
    faces = np.ascontiguousarray(faces)
    return n_vertices, faces.shape, hash(faces.tobytes())


def _regions_key(regions: dict | None) -> tuple:
    if not regions:
        return ()
    return tuple(sorted((str(k), hash(np.ascontiguousarray(np.asarray(v, np.int64)).tobytes()))
                        for k, v in regions.items()))


def face_look(n_vertices: int, faces, regions: dict | None = None) -> FaceLook:
    """The :class:`FaceLook` of meshes of ``n_vertices`` with triangles ``faces`` and ``regions``
    (computed on the first call for them, from any thread; then remembered)."""
    faces = np.asarray(faces) if faces is not None else np.zeros((0, 3), np.int64)
    key = (topology_key(n_vertices, faces), _regions_key(regions))
    with _LOCK:
        look = _LOOKS.get(key)
    if look is not None:
        return look
    points_only = faces.size == 0
    look = FaceLook(normals=None if points_only else VertexNormals(faces, n_vertices),
                    colours=face_colours(n_vertices, regions),
                    edges=outline_edges(faces, regions) if not points_only else np.zeros((0, 2), np.int64))
    with _LOCK:
        _LOOKS[key] = look
        while len(_LOOKS) > _KEEP:
            _LOOKS.pop(next(iter(_LOOKS)))
    return look
