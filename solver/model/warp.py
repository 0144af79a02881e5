"""Landmark registration: similarity (Procrustes) alignment and piecewise-affine warps.

Points are ``(x, y)`` pixel coordinates (x = column, y = row, origin at the centre of the top-left
pixel). A :class:`PiecewiseAffine` warp triangulates the source points (Delaunay) and maps every point
inside a source triangle by that triangle's affine map to the destination points: a dense
correspondence between two faces from their landmarks (e.g. Cootes & Taylor's AAM warps).
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import map_coordinates
from scipy.spatial import Delaunay


def similarity_fit(src, dst):
    """Least-squares similarity ``dst ~ s R src + t`` of two (P, 2) point sets (Umeyama 1991, the
    closed form by one SVD). Returns (s, R (2x2), t (2,)).

    The one similarity fit of the package (the model builder's registration and the start of
    :func:`solver.fit.fit_pose`). It equals ``skimage.transform.SimilarityTransform.from_estimate`` to
    ~1e-15 (tested), but is kept in this arithmetic: the pose fit stops at its tolerance, so a start
    that differs in the last bits moves the pose by ~1e-4 degrees, and the MRF's discrete weights can
    turn that into visible changes (20/255 on one test photo when skimage's estimate was used).
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    ms, md = src.mean(0), dst.mean(0)
    a, b = src - ms, dst - md
    U, S, Vt = np.linalg.svd(b.T @ a)
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.diag([1.0, d])
    R = U @ D @ Vt
    s = float((S * np.diag(D)).sum() / (a ** 2).sum())
    t = md - s * R @ ms
    return s, R, t


def apply_similarity(points, s, R, t):
    return s * np.asarray(points, dtype=np.float64) @ R.T + t


def generalized_procrustes(shapes, *, iterations: int = 20, tol: float = 1e-9):
    """Align (M, P, 2) shapes to their common mean by similarities; returns (mean, aligned).

    The mean is expressed in the frame of the first shape's scale and position at the start, then
    re-fitted to the average of the raw shapes so it lives in the same pixel frame as the inputs.
    """
    X = np.asarray(shapes, dtype=np.float64)
    mean = X.mean(axis=0)
    for _ in range(iterations):
        aligned = np.stack([apply_similarity(x, *similarity_fit(x, mean)) for x in X])
        new = aligned.mean(axis=0)
        new = apply_similarity(new, *similarity_fit(new, X.mean(axis=0)))
        done = np.abs(new - mean).max() < tol
        mean = new
        if done:
            break
    aligned = np.stack([apply_similarity(x, *similarity_fit(x, mean)) for x in X])
    return mean, aligned


class PiecewiseAffine:
    """Piecewise-affine map from ``src`` points to ``dst`` points over a triangulation of ``src``."""

    def __init__(self, src, dst, triangles=None):
        self.src = np.asarray(src, dtype=np.float64)
        self.dst = np.asarray(dst, dtype=np.float64)
        if self.src.shape != self.dst.shape or self.src.shape[1] != 2:
            raise ValueError("src and dst must both be (P, 2)")
        if triangles is None:
            triangles = Delaunay(self.src).simplices
        self.triangles = np.asarray(triangles, dtype=np.int64)
        self._tri = _Triangulation(self.src, self.triangles)

    def __call__(self, points):
        """Map (..., 2) points; returns (mapped (..., 2), inside (...) bool). Outside points get NaN."""
        pts = np.asarray(points, dtype=np.float64)
        shape = pts.shape[:-1]
        flat = pts.reshape(-1, 2)
        simplex, bary = self._tri.locate(flat)
        inside = simplex >= 0
        out = np.full(flat.shape, np.nan)
        if inside.any():
            tri = self.triangles[simplex[inside]]          # (n, 3)
            out[inside] = np.einsum("nk,nkd->nd", bary[inside], self.dst[tri])
        return out.reshape(shape + (2,)), inside.reshape(shape)


class _Triangulation:
    """Point location in an arbitrary triangle list (brute force over triangles, vectorised)."""

    def __init__(self, points, triangles):
        self.points = points
        self.triangles = triangles
        A = points[triangles]                               # (T, 3, 2)
        self.origin = A[:, 0]
        M = np.stack([A[:, 1] - A[:, 0], A[:, 2] - A[:, 0]], axis=-1)   # (T, 2, 2)
        # Degenerate (zero-area) triangles, e.g. the inner lips of a closed mouth, contain no point.
        self.degenerate = np.abs(np.linalg.det(M)) < 1e-9
        M[self.degenerate] = np.eye(2)
        self.inv = np.linalg.inv(M)

    def locate(self, pts):
        n = pts.shape[0]
        simplex = -np.ones(n, dtype=np.int64)
        bary = np.zeros((n, 3))
        chunk = 4096
        for s in range(0, n, chunk):
            p = pts[s:s + chunk]
            d = p[:, None, :] - self.origin[None]                       # (c, T, 2)
            uv = np.einsum("tij,ctj->cti", self.inv, d)                  # (c, T, 2)
            b = np.concatenate([1.0 - uv.sum(-1, keepdims=True), uv], axis=-1)   # (c, T, 3)
            ok = (b >= -1e-9).all(-1) & ~self.degenerate[None, :]
            has = ok.any(1)
            first = np.argmax(ok, axis=1)
            simplex[s:s + chunk][has] = first[has]
            rows = np.nonzero(has)[0]
            bary[s + rows] = b[rows, first[has]]
        return simplex, bary


def sample(image, xy, *, order: int = 1, cval: float = np.nan):
    """Bilinear (order 1) samples of an (H, W) or (H, W, C) image at (..., 2) points ``(x, y)``."""
    img = np.asarray(image)
    xy = np.asarray(xy, dtype=np.float64)
    coords = [xy[..., 1].ravel(), xy[..., 0].ravel()]
    if img.ndim == 2:
        v = map_coordinates(img.astype(np.float64), coords, order=order, mode="constant", cval=cval)
        return v.reshape(xy.shape[:-1])
    chans = [map_coordinates(img[..., c].astype(np.float64), coords, order=order, mode="constant",
                             cval=cval) for c in range(img.shape[-1])]
    return np.stack(chans, axis=-1).reshape(xy.shape[:-1] + (img.shape[-1],))
