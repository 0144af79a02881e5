"""Rasterizing the posed face mesh into the photo (numpy reference; the GL one is in the render layer).

The posed mesh is the face model's ICT mesh (:func:`solver.decompose.rasterize_face`). :func:`rasterize`
draws triangles given by projected vertex positions (photo pixel coordinates, pixel centres at integers)
with a depth test
(the largest depth toward the viewer wins) and interpolates per-vertex attributes barycentrically,
e.g. the texel coordinates, which then index every model map (:class:`CanonicalSampler`).

Coverage rule: a pixel centre is covered when all three barycentric coordinates are >= -1e-7 (a
centre on a shared edge may be covered by both triangles; the depth test picks one).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix


@dataclass
class Raster:
    """What :func:`rasterize` returns: per-pixel coverage, depth, attributes and triangle.

    Attributes
    ----------
    coverage : numpy.ndarray, shape (H, W), bool
        Pixel centres inside a triangle.
    depth : numpy.ndarray, shape (H, W), float32
        Depth toward the viewer of the visible triangle; -inf where not covered.
    attributes : numpy.ndarray, shape (H, W, A), float32
        Barycentric interpolation of the per-vertex attributes; 0 where not covered.
    triangle : numpy.ndarray, shape (H, W), int32
        Index of the visible triangle; -1 where not covered.
    """

    coverage: np.ndarray      # (H, W) bool
    depth: np.ndarray         # (H, W) float32, -inf where not covered
    attributes: np.ndarray    # (H, W, A) float32, 0 where not covered
    triangle: np.ndarray      # (H, W) int32, -1 where not covered


class CanonicalSampler:
    """Bilinear sampling of per-texel values at texel coordinates (mask-aware).

    Each sample is the weighted mean of the (up to) four neighbouring texels that lie in the model's
    mask. Calling the sampler on per-texel values (N, ...) gives (n, ...); :meth:`matrix` is the same map
    as a sparse (n, N) matrix.

    Parameters
    ----------
    model : solver.model.face_model.FaceModel
        The face model (its ``mask`` of N texels and ``n_pixels``).
    uv : numpy.ndarray, shape (n, 2)
        Texel ``(col, row)`` coordinates in the model's frame, e.g. the rasterized attributes of photo
        pixels.
    """

    def __init__(self, model, uv):
        Hc, Wc = model.mask.shape
        idx = -np.ones((Hc + 1, Wc + 1), dtype=np.int64)
        idx[:Hc, :Wc][model.mask] = np.arange(model.n_pixels)
        x, y = uv[:, 0], uv[:, 1]
        x0 = np.clip(np.floor(x).astype(np.int64), 0, Wc - 1)
        y0 = np.clip(np.floor(y).astype(np.int64), 0, Hc - 1)
        fx, fy = np.clip(x - x0, 0, 1), np.clip(y - y0, 0, 1)
        corners = [(y0, x0, (1 - fx) * (1 - fy)), (y0, x0 + 1, fx * (1 - fy)),
                   (y0 + 1, x0, (1 - fx) * fy), (y0 + 1, x0 + 1, fx * fy)]
        self.rows = np.stack([idx[r, c] for r, c, _ in corners], axis=1)          # (n, 4)
        w = np.stack([wt for _, _, wt in corners], axis=1) * (self.rows >= 0)
        self.w = w / np.maximum(w.sum(1, keepdims=True), 1e-12)
        self.rows = np.maximum(self.rows, 0)
        self.n_pixels = int(model.n_pixels)
        self._S = self._csr(self.rows, self.w, self.n_pixels)

    @staticmethod
    def _csr(rows, w, n_pixels):
        # four entries a row, built directly (no COO sort); a sparse product is ~5x faster than four
        # gathers for (N, 9) values

        n = rows.shape[0]
        return csr_matrix((w.ravel(), rows.ravel(), np.arange(0, 4 * n + 1, 4)), shape=(n, n_pixels))

    def __call__(self, values):
        """Sample per-texel ``values``.

        Parameters
        ----------
        values : array_like, shape (N, ...)
            One row per model texel.

        Returns
        -------
        numpy.ndarray, shape (n, ...)
            One row per sample point, float64.
        """
        v = np.asarray(values, dtype=np.float64)
        out = self._S @ v.reshape(v.shape[0], -1)
        return np.asarray(out).reshape((self.rows.shape[0],) + v.shape[1:])

    def nearest(self) -> np.ndarray:
        """The texel of each point's largest weight (on a tie, the lowest texel index).

        Returns
        -------
        numpy.ndarray, shape (n,), int64
        """
        order = np.lexsort((self.rows, -self.w), axis=-1)
        return self.rows[np.arange(self.rows.shape[0]), order[:, 0]]

    def subset(self, index) -> "CanonicalSampler":
        """The sampler of the points ``uv[index]``.

        Parameters
        ----------
        index : array_like of int or bool
            Which sample points to keep.

        Returns
        -------
        CanonicalSampler
        """
        sub = object.__new__(CanonicalSampler)
        sub.rows, sub.w, sub.n_pixels = self.rows[index], self.w[index], self.n_pixels
        sub._S = self._csr(sub.rows, sub.w, sub.n_pixels)
        return sub

    def matrix(self, n_pixels: int):
        """The sampling as a sparse matrix: ``S @ values == self(values)``.

        Parameters
        ----------
        n_pixels : int
            Number of columns (texels).

        Returns
        -------
        scipy.sparse.csr_matrix, shape (n, n_pixels)
        """
        if n_pixels == self.n_pixels:
            return self._S
        return self._csr(self.rows, self.w, n_pixels)


def _runs(counts):
    """``(owner, offset)`` of runs of the given lengths: run ``i`` gives ``counts[i]`` entries, each with
    ``owner`` i and ``offset`` 0 .. counts[i] - 1."""
    owner = np.repeat(np.arange(counts.size), counts)
    offset = np.arange(owner.size) - np.repeat(np.cumsum(counts) - counts, counts)
    return owner, offset


def rasterize(xy, depth, triangles, shape, attributes=None, *, chunk: int = 100_000) -> Raster:
    """Rasterize triangles into an image of ``shape = (H, W)``.

    Parameters
    ----------
    xy : array_like, shape (N, 2)
        Vertex positions in photo pixel coordinates (x, y).
    depth : array_like, shape (N,)
        Vertex depth toward the viewer (larger is closer).
    triangles : array_like of int, shape (T, 3)
        Vertex indices.
    shape : tuple of int
        (H, W) of the image.
    attributes : array_like, shape (N, A), optional
        Per-vertex values to interpolate.
    chunk : int, optional
        At most about this many candidate pixels are held at once (memory; about 100,000 keeps them in
        the CPU caches, the fastest here).

    Returns
    -------
    Raster
        Coverage, depth, interpolated attributes (A = 0 without ``attributes``) and triangle index.

    Notes
    -----
    Vectorized scanline rasterization (numpy has no rasterizer; OpenCV's fills polygons but interpolates
    no attributes and has no depth test): every row a triangle spans gives the run of pixels between its
    edges (widened by a pixel on each side), each candidate pixel centre is kept by the exact barycentric
    test of the coverage rule, the depth test keeps the closest per pixel (``np.maximum.at``; on a tie,
    a shared edge, the lowest triangle index), and the attributes are interpolated once per covered pixel.
    """
    xy = np.asarray(xy, dtype=np.float64)
    depth = np.asarray(depth, dtype=np.float64)
    tri = np.asarray(triangles, dtype=np.int64)
    H, W = int(shape[0]), int(shape[1])
    A = 0 if attributes is None else np.asarray(attributes).shape[1]
    attr = None if attributes is None else np.asarray(attributes, dtype=np.float64)
    best_depth = np.full(H * W, -np.inf)
    best_tri = np.full(H * W, np.iinfo(np.int64).max, dtype=np.int64)

    P = xy[tri]                                                   # (T, 3, 2)
    # extents over the three corners pairwise (a reduction over an axis of length 3 is ~10x slower)
    X, Y = P[..., 0], P[..., 1]
    xmin = np.minimum(np.minimum(X[:, 0], X[:, 1]), X[:, 2])
    xmax = np.maximum(np.maximum(X[:, 0], X[:, 1]), X[:, 2])
    y0 = np.clip(np.ceil(np.minimum(np.minimum(Y[:, 0], Y[:, 1]), Y[:, 2]) - 1e-9), 0, H)
    y1 = np.clip(np.floor(np.maximum(np.maximum(Y[:, 0], Y[:, 1]), Y[:, 2]) + 1e-9), -1, H - 1)
    bh = np.maximum(y1 - y0 + 1, 0).astype(np.int64)
    M = np.stack([P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]], axis=-1)   # (T, 2, 2)
    det = M[:, 0, 0] * M[:, 1, 1] - M[:, 0, 1] * M[:, 1, 0]
    good = (np.abs(det) > 1e-12) & (bh > 0) & (xmax >= -1e-9) & (xmin <= W - 1 + 1e-9)
    # the inverse of each 2 x 2 edge matrix in closed form (np.linalg.inv of a stack of them is ~7x slower)
    Minv = np.zeros_like(M)
    inv_det = 1.0 / det[good]
    Minv[good, 0, 0] = M[good, 1, 1] * inv_det
    Minv[good, 0, 1] = -M[good, 0, 1] * inv_det
    Minv[good, 1, 0] = -M[good, 1, 0] * inv_det
    Minv[good, 1, 1] = M[good, 0, 0] * inv_det
    ids = np.flatnonzero(good)
    # chunks of triangles of at most about `chunk` candidates (rows x (bounding width + 2))
    cum = np.cumsum(bh[ids] * (np.clip(xmax[ids] - xmin[ids], 0, W) + 3).astype(np.int64))
    start = 0
    while start < ids.size:
        base = cum[start - 1] if start > 0 else 0
        stop = max(int(np.searchsorted(cum, base + chunk, side="right")), start + 1)
        part = ids[start:stop]
        start = stop
        # one run per triangle row: between the row's crossings of the triangle's edges
        o, r = _runs(bh[part])
        t = part[o]
        y = y0[t] + r
        xa, ya = P[t, :, 0], P[t, :, 1]
        xb, yb = np.roll(xa, -1, axis=1), np.roll(ya, -1, axis=1)
        dy = yb - ya
        with np.errstate(divide="ignore", invalid="ignore"):
            f = (y[:, None] - ya) / dy
        hit = (dy != 0) & (f >= -1e-6) & (f <= 1 + 1e-6)
        xs = xa + np.clip(f, 0.0, 1.0) * (xb - xa)
        lo = np.where(hit, xs, np.inf).min(1)
        hi = np.where(hit, xs, -np.inf).max(1)
        lo = np.where(np.isfinite(lo), lo, xmin[t])
        hi = np.where(np.isfinite(hi), hi, xmax[t])
        sx0 = np.clip(np.ceil(lo) - 1, 0, W).astype(np.int64)
        sx1 = np.clip(np.floor(hi) + 1, -1, W - 1).astype(np.int64)
        o, k = _runs(np.maximum(sx1 - sx0 + 1, 0))
        t, px, py = t[o], (sx0[o] + k).astype(np.float64), y[o]
        dx, dyy = px - P[t, 0, 0], py - P[t, 0, 1]
        Mi = Minv[t]
        u = Mi[:, 0, 0] * dx + Mi[:, 0, 1] * dyy
        v = Mi[:, 1, 0] * dx + Mi[:, 1, 1] * dyy
        w0 = 1.0 - (u + v)
        inside = (w0 >= -1e-7) & (u >= -1e-7) & (v >= -1e-7)
        t, u, v, w0 = t[inside], u[inside], v[inside], w0[inside]
        pix = (py[inside] * W + px[inside]).astype(np.int64)
        zt = depth[tri[t]]
        z = w0 * zt[:, 0] + u * zt[:, 1] + v * zt[:, 2]
        before = best_depth[pix]
        np.maximum.at(best_depth, pix, z)
        best_tri[pix[best_depth[pix] > before]] = np.iinfo(np.int64).max   # an earlier chunk's, now hidden
        win = z >= best_depth[pix]                                          # the closest (or tied) candidates
        np.minimum.at(best_tri, pix[win], t[win])
    cov = np.isfinite(best_depth)
    best_tri[~cov] = -1
    out_attr = np.zeros((H * W, A), dtype=np.float32)
    ci = np.flatnonzero(cov)
    if A and ci.size:
        tt = best_tri[ci]
        cy, cx = np.divmod(ci, W)
        dx, dyy = cx - P[tt, 0, 0], cy - P[tt, 0, 1]
        Mi = Minv[tt]
        u = Mi[:, 0, 0] * dx + Mi[:, 0, 1] * dyy
        v = Mi[:, 1, 0] * dx + Mi[:, 1, 1] * dyy
        bary = np.stack([1.0 - (u + v), u, v], axis=1)
        out_attr[ci] = np.einsum("nk,nka->na", bary, attr[tri[tt]]).astype(np.float32)
    return Raster(cov.reshape(H, W), best_depth.reshape(H, W).astype(np.float32),
                  out_attr.reshape(H, W, A), best_tri.reshape(H, W).astype(np.int32))
