"""The side variants of the face-aware warp's backward spline (:mod:`engine.warping.face_warp`): one thin-plate
spline per side of every seam, all on one shared set of kernel centres, so that one kernel block evaluates them all
(displacements and their analytic Jacobians).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from engine.warping.rbf import get_kernel, squared_distances


#: Points per chunk of exact evaluations.
EVAL_CHUNK = 2048


@dataclass(frozen=True)
class _Variants:
    """The side variants of the backward spline for one target, on one shared set of kernel centres.

    ``weights`` (n, 2V) and ``affine`` (3, 2V) hold variant v in columns 2v, 2v+1; a centre a variant leaves out
    has zero weight there. Displacements are in px; the kernels are evaluated in the normalised frame
    ``u = (p − offset) / norm``."""

    kernel: str
    centres: np.ndarray  # (n, 2) px: anchors, then the landmarks used by any variant
    weights: np.ndarray
    affine: np.ndarray
    offset: np.ndarray
    norm: float
    scale: float  # kernel scale in px (Gaussian σ / Wendland support)

    @property
    def n_variants(self) -> int:
        """Number of variants (1 + number of seams)."""
        return self.weights.shape[1] // 2

    def displacements(self, points: np.ndarray, dtype=np.float64, chunk: int = EVAL_CHUNK) -> np.ndarray:
        """(m, V, 2) every variant's displacement at ``points`` (m, 2)."""
        k = get_kernel(self.kernel)
        c = (self.centres - self.offset) / self.norm
        h = self.scale / self.norm
        w = self.weights.astype(dtype)
        a = self.affine.astype(dtype)
        out = np.empty((len(points), w.shape[1]), dtype=dtype)
        for start in range(0, len(points), chunk):
            u = (np.asarray(points[start:start + chunk], dtype=np.float64) - self.offset) / self.norm
            block = k.phi(squared_distances(u, c, dtype), h) @ w
            block += u.astype(dtype) @ a[:2]
            block += a[2]
            out[start:start + chunk] = block
        out *= self.norm
        return out.reshape(len(points), -1, 2)

    def jacobians(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """((m, V, 2) displacements, (m, V, 2, 2) their Jacobians ∂d_a/∂p_j) at ``points``, analytic."""
        k = get_kernel(self.kernel)
        c = (self.centres - self.offset) / self.norm
        u = (np.asarray(points, dtype=np.float64) - self.offset) / self.norm
        h = self.scale / self.norm
        r2 = squared_distances(u, c, np.float32)
        if self.kernel == "tps":  # φ = ½ r² log r², φ'/r = log r² + 1: one logarithm for both
            np.maximum(r2, 1e-30, out=r2)
            lg = np.log(r2)
            phi, g = 0.5 * r2 * lg, lg + 1.0
        else:
            phi, g = k.phi(r2.copy(), h), k.dphi(r2, h)
        w = self.weights.astype(np.float32)
        disp = (phi @ w).astype(np.float64) + u @ self.affine[:2] + self.affine[2]
        prod = (g @ np.hstack([w, c[:, :1] * w, c[:, 1:] * w]).astype(np.float32)).astype(np.float64)
        nv2 = w.shape[1]
        gw, gxw, gyw = prod[:, :nv2], prod[:, nv2:2 * nv2], prod[:, 2 * nv2:]
        jx = u[:, :1] * gw - gxw + self.affine[0]  # ∂d/∂x for every column
        jy = u[:, 1:] * gw - gyw + self.affine[1]
        m = len(u)
        jac = np.stack([jx.reshape(m, -1, 2), jy.reshape(m, -1, 2)], axis=-1)  # (m, V, 2 comps, 2 dirs)
        return (disp * self.norm).reshape(m, -1, 2), jac
