"""The virtual speaker's lower face: a registered surface mesh driven by articulator values.

The surface is a polar grid around the mouth: ``n_angles`` columns (angle theta, 0 at the
right mouth corner, pi/2 the middle of the upper lip, 3 pi/2 the middle of the lower lip) by
``n_rings`` rings (s = 0 the inner lip contour, s ~ 0.15 the outer lip contour, s = 1 the
boundary under the nose, over the cheeks and under the chin).  The mouth is the hole inside
ring 0.  Units are millimetres; x to the speaker's left, y up, z out of the face.

Deformation is nonlinear: the lower face rotates with the jaw about a hinge axis behind and
above the mouth (the temporomandibular joint), the lips are pushed, rounded, spread, tucked and
raised by smooth displacement fields, and bilabial closure brings the two inner contours into
contact (they never pass through each other).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["FaceModel"]

LIP_BODY = 0.45  # radial extent (in s) of the lip bodies' opening/closing movement
N_RESIDUAL = 60  # idiosyncratic low-variance deformation modes (asymmetries, cheek bulges, lip curl)
_HINGE = np.array([0.0, 18.0, -88.0])  # jaw hinge axis (parallel to x) through this point, mm


def _smooth_upper(theta):
    return 0.5 * (1.0 + np.tanh(np.sin(theta) / 0.18))


@dataclass
class FaceModel:
    """Geometry and deformation of the lower-face mesh.

    Parameters
    ----------
    n_angles, n_rings : int
        Grid size; vertices = ``n_angles * n_rings`` (default 96 x 45 = 4,320).
    mouth_width : float
        Half the mouth width at rest, mm.
    """

    n_angles: int = 96
    n_rings: int = 45
    mouth_width: float = 25.0

    def __post_init__(self):
        th = np.linspace(0.0, 2 * np.pi, self.n_angles, endpoint=False)
        s = np.linspace(0.0, 1.0, self.n_rings) ** 1.5
        # vertex order: ring-major (all angles of ring 0, then ring 1, ...)
        self.theta = np.tile(th, self.n_rings)
        self.s = np.repeat(s, self.n_angles)
        self.ring = np.repeat(np.arange(self.n_rings), self.n_angles)
        self.column = np.tile(np.arange(self.n_angles), self.n_rings)
        self.upper = _smooth_upper(self.theta)  # 1 on the upper lip side, 0 on the lower
        self.lower = 1.0 - self.upper
        self.rest = self._rest()
        sn = np.abs(np.sin(self.theta))
        self.w_lip = np.exp(-(self.s / 0.16) ** 2)           # lip tissue, falls off by s ~ 0.3
        self.w_body = np.exp(-(self.s / LIP_BODY) ** 2)      # the lip bodies move as a whole when lips open/close
        self.w_width = np.exp(-(self.s / 0.25) ** 2)
        self.w_bulge = np.exp(-(self.s / 0.22) ** 2)
        self.profile = sn ** 0.8                               # vertical opening across the mouth
        x = self.rest[:, 0]
        lateral = 1.0 / (1.0 + np.exp((np.abs(x) - 52.0) / 6.0))  # cheeks follow the jaw less
        self.w_jaw = np.clip(self.lower * (0.5 + 0.5 * lateral) + 0.15 * self.upper * self.w_lip * (1 - sn), 0, 1)
        self.residual_basis = self._residual_basis(N_RESIDUAL)
        # the column on the other side of the mouth: upper theta <-> lower 2 pi - theta
        self.mirror = (self.n_angles - np.arange(self.n_angles)) % self.n_angles

    # ------------------------------------------------------------------ geometry
    @property
    def n_vertices(self) -> int:
        return self.n_angles * self.n_rings

    def _rest(self) -> np.ndarray:
        th, s = self.theta, self.s
        w0 = self.mouth_width
        up = np.sin(th) > 0
        ry = np.where(up, 34.0, 72.0)
        x = (w0 + s * (68.0 - w0)) * np.cos(th)
        y = 0.25 * np.sin(th) + s * ry * np.sin(th) * (0.6 + 0.4 * np.abs(np.sin(th)))
        z = (-x ** 2 / (2 * 95.0)
             + 9.0 * np.exp(-((s - 0.06) / 0.12) ** 2) * (1 - 0.6 * np.abs(np.cos(th)) ** 6)
             + np.where(up, 0.0, 6.0 * np.exp(-((s - 0.62) / 0.14) ** 2))
             - np.where(up, 0.0, 28.0 * np.clip((s - 0.78) / 0.22, 0, 1) ** 2)
             - np.where(up, 6.0 * s ** 2, 0.0))
        return np.stack([x, y, z], axis=1)

    def faces(self) -> np.ndarray:
        """Triangles [shape=(2 * n_angles * (n_rings - 1), 3)], int32, outward-facing."""
        a, r = self.n_angles, self.n_rings
        j = np.arange(a)
        jn = (j + 1) % a
        tris = []
        for k in range(r - 1):
            v00, v01 = k * a + j, k * a + jn
            v10, v11 = (k + 1) * a + j, (k + 1) * a + jn
            tris.append(np.stack([v00, v10, v11], 1))
            tris.append(np.stack([v00, v11, v01], 1))
        return np.concatenate(tris).astype(np.int32)

    def regions(self) -> dict[str, np.ndarray]:
        """Vertex index sets: ``lip`` (inner to outer lip contour), ``upper``, ``lower`` face."""
        lip = np.flatnonzero(self.s <= 0.16)
        up = np.flatnonzero((self.s > 0.16) & (self.upper >= 0.5))
        lo = np.flatnonzero((self.s > 0.16) & (self.upper < 0.5))
        a = self.n_angles
        chin = (self.n_rings * 2 // 3) * a + 3 * a // 4
        return {"lip": lip, "upper": up, "lower": lo, "inner_contour": np.flatnonzero(self.ring == 0),
                # single landmark vertices: the lip-opening and jaw-opening metrics use them
                "landmark_upper_lip": np.array([a // 4]), "landmark_lower_lip": np.array([3 * a // 4]),
                "landmark_chin": np.array([chin]), "landmark_nose": np.array([(self.n_rings - 1) * a + a // 4])}

    def _residual_basis(self, k: int) -> np.ndarray:
        """Smooth unit-RMS displacement fields [shape=(k, V, 3)] from a fixed seed: the speaker's
        small idiosyncratic motions that the seven articulators do not describe."""
        rng = np.random.default_rng(20261213)
        out = np.empty((k, self.n_vertices, 3))
        for i in range(k):
            m = rng.integers(0, 4)
            s0, w = rng.uniform(0.0, 0.8), rng.uniform(0.12, 0.35)
            field = np.cos(m * self.theta + rng.uniform(0, 2 * np.pi)) * np.exp(-((self.s - s0) / w) ** 2)
            direction = rng.normal(size=3)
            direction /= np.linalg.norm(direction)
            out[i] = field[:, None] * direction[None, :]
            out[i] /= np.sqrt((out[i] ** 2).sum(1).mean())
        return out

    # --------------------------------------------------------------- deformation
    def deform(self, values: np.ndarray, residual: np.ndarray | None = None) -> np.ndarray:
        """Vertices for articulator values.

        Parameters
        ----------
        values : np.ndarray [shape=(T, 7)]
            ``jaw`` (deg), ``lip_open`` (mm), ``closure``, ``round``, ``spread``, ``tuck``, ``raise``.

        residual : np.ndarray [shape=(T, N_RESIDUAL)], optional
            Weights (mm) of the idiosyncratic residual modes, applied to the rest shape.

        Returns
        -------
        np.ndarray [shape=(T, V, 3)], float32
        """
        values = np.atleast_2d(np.asarray(values, dtype=np.float64))
        jaw, lip_open, closure, rnd, spread, tuck, rse = (values[:, i:i + 1] for i in range(7))
        p = np.broadcast_to(self.rest, (len(values),) + self.rest.shape).copy()
        if residual is not None:
            r = np.asarray(residual, dtype=np.float64)
            p += np.tensordot(r, self.residual_basis[: r.shape[1]], axes=1)
        x, y, z = p[..., 0], p[..., 1], p[..., 2]
        # rounding narrows and protrudes, spreading widens and retracts
        scale = 1.0 + (0.14 * spread - 0.25 * rnd) * self.w_width
        x *= scale
        z += (9.0 * rnd - 2.0 * spread) * self.w_bulge
        # the mouth becomes rounder when rounded: lateral parts open more
        prof = self.profile ** (1.0 - 0.5 * np.clip(rnd, 0, 1))
        aperture = np.maximum(lip_open, 0.0)
        y += (0.4 * aperture * prof * self.upper - 0.6 * aperture * prof * self.lower) * self.w_body
        # upper lip raise, labiodental tuck of the lower lip under the upper teeth
        y += 3.0 * rse * self.upper * np.exp(-(self.s / 0.3) ** 2)
        z += 1.0 * rse * self.upper * self.w_lip
        y += 6.5 * tuck * self.lower * self.w_lip * prof
        z -= 6.0 * tuck * self.lower * self.w_lip
        # jaw: rotation about the hinge axis, weighted over the lower face
        ang = np.deg2rad(jaw) * self.w_jaw
        c, s = np.cos(ang), np.sin(ang)
        dy, dz = y - _HINGE[1], z - _HINGE[2]
        y[:] = _HINGE[1] + c * dy - s * dz   # opening (positive angle) moves the chin down
        z[:] = _HINGE[2] + s * dy + c * dz   # ... and slightly back
        # lip contact: closure brings the inner contours together, and they never cross
        a = self.n_angles
        yu = y[:, :a]                       # ring 0, all columns
        gap = yu - yu[:, self.mirror]       # upper minus its lower partner (positive = open), per column
        upper_col = self.upper[:a] >= 0.5
        gap = np.where(upper_col, gap, -gap)  # same value stored at both partners
        c_eff = np.clip(closure, 0.0, 1.0)
        shut = c_eff * np.maximum(gap, 0.0) + np.maximum(-gap, 0.0)   # how much to close, mm
        share = np.where(upper_col, -0.45, 0.55)                       # upper moves down, lower up
        move = (shut * share)[:, self.column] * self.w_body * (np.abs(np.sin(self.theta)) ** 0.3)
        y += move
        return p.astype(np.float32)

    def lip_gap(self, vertices: np.ndarray) -> np.ndarray:
        """Vertical distance between the mid upper and mid lower inner lip contour, mm [shape=(T,)]."""
        a = self.n_angles
        return vertices[..., a // 4, 1] - vertices[..., 3 * a // 4, 1]
