"""One decided output frame of live mode (:class:`LiveFrame`), its mesh computed when first asked for."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vsynth.threads import one_blas_thread

__all__ = ["LiveFrame"]


@dataclass
class LiveFrame:
    """One decided output frame.

    Attributes
    ----------
    index : int
        Frame number (time ``index / fps``).
    state : int
    position : np.ndarray [shape=(k,)]
        Shape PCA coefficients.
    phone : str
        The phone its state distances used (``sil`` when none was known yet).
    ready_at : float
        The synthesiser's clock when it was decided.
    shed : int
        The shed level it was decided at (0: full work; :mod:`vsynth.live.shed`).
    skipped : bool
        Not to be rendered (shed level >= 1 and not the newest frame of its push).
    vertices : np.ndarray [shape=(V, 3)]
        Its mesh (computed when first asked for).
    """

    index: int
    state: int
    position: np.ndarray
    phone: str = "sil"
    ready_at: float = 0.0
    shed: int = 0
    skipped: bool = False
    pca: object = field(default=None, repr=False, compare=False)

    @property
    def vertices(self) -> np.ndarray:
        if "_vertices" not in self.__dict__:
            k = len(self.position)
            with one_blas_thread():  # a tiny product: BLAS threads would only contend on a small machine
                self.__dict__["_vertices"] = (self.position @ self.pca.components_[:k] + self.pca.mean_).reshape(-1, 3)
        return self.__dict__["_vertices"]
