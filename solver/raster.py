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


@dataclass
class Raster:
    coverage: np.ndarray      # (H, W) bool
    depth: np.ndarray         # (H, W) float32, -inf where not covered
    attributes: np.ndarray    # (H, W, A) float32, 0 where not covered
    triangle: np.ndarray      # (H, W) int32, -1 where not covered


class CanonicalSampler:
    """Bilinear sampling of per-texel values at texel coordinates (mask-aware).

    ``uv`` (n, 2) texel ``(col, row)`` coordinates of the model's frame (e.g. the rasterized attributes of
    photo pixels); each sample is the weighted mean of the (up to) four neighbouring texels that lie in the
    mask. Calling it on per-texel values (N, ...) gives (n, ...); :meth:`matrix` is the same map as a
    sparse (n, N) matrix.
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

    def __call__(self, values):
        """values (N, ...) -> (n, ...)"""
        v = np.asarray(values)
        out = np.zeros((self.rows.shape[0],) + v.shape[1:], dtype=np.float64)
        for k in range(4):
            wk = self.w[:, k].reshape((-1,) + (1,) * (v.ndim - 1))
            out += wk * v[self.rows[:, k]]
        return out

    def matrix(self, n_pixels: int):
        """The sampling as a scipy.sparse CSR matrix (n, n_pixels): ``S @ values == self(values)``."""
        from scipy.sparse import csr_matrix

        n = self.rows.shape[0]
        return csr_matrix((self.w.ravel(), (np.repeat(np.arange(n), 4), self.rows.ravel())),
                          shape=(n, n_pixels))


def rasterize(xy, depth, triangles, shape, attributes=None, *, chunk: int = 4_000_000) -> Raster:
    """Rasterize triangles into an image of ``shape = (H, W)``.

    Parameters
    ----------
    xy : (N, 2) vertex positions in photo pixel coordinates (x, y)
    depth : (N,) vertex depth toward the viewer (larger is closer)
    triangles : (T, 3) vertex indices
    attributes : (N, A) per-vertex values to interpolate (optional)
    """
    xy = np.asarray(xy, dtype=np.float64)
    depth = np.asarray(depth, dtype=np.float64)
    tri = np.asarray(triangles, dtype=np.int64)
    H, W = int(shape[0]), int(shape[1])
    A = 0 if attributes is None else np.asarray(attributes).shape[1]
    attr = None if attributes is None else np.asarray(attributes, dtype=np.float64)
    best_depth = np.full(H * W, -np.inf)
    best_tri = -np.ones(H * W, dtype=np.int64)
    best_bary = np.zeros((H * W, 3))

    P = xy[tri]                                                   # (T, 3, 2)
    x0 = np.clip(np.ceil(P[..., 0].min(1) - 1e-9), 0, W)
    x1 = np.clip(np.floor(P[..., 0].max(1) + 1e-9), -1, W - 1)
    y0 = np.clip(np.ceil(P[..., 1].min(1) - 1e-9), 0, H)
    y1 = np.clip(np.floor(P[..., 1].max(1) + 1e-9), -1, H - 1)
    bw = np.maximum(x1 - x0 + 1, 0).astype(np.int64)
    bh = np.maximum(y1 - y0 + 1, 0).astype(np.int64)
    M = np.stack([P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]], axis=-1)   # (T, 2, 2)
    det = np.linalg.det(M)
    good = (np.abs(det) > 1e-12) & (bw > 0) & (bh > 0)
    Minv = np.zeros_like(M)
    Minv[good] = np.linalg.inv(M[good])
    counts = np.where(good, bw * bh, 0)
    order = np.nonzero(counts)[0]
    # process triangles in chunks of at most `chunk` candidate pixels
    cum = np.cumsum(counts[order])
    start = 0
    while start < order.size:
        base = cum[start - 1] if start > 0 else 0
        stop = int(np.searchsorted(cum, base + chunk, side="right"))
        stop = max(stop, start + 1)
        ids = order[start:stop]
        c = counts[ids]
        t = np.repeat(ids, c)
        k = np.arange(c.sum()) - np.repeat(np.cumsum(c) - c, c)
        px = x0[t] + k % bw[t]
        py = y0[t] + k // bw[t]
        d = np.stack([px - P[t, 0, 0], py - P[t, 0, 1]], axis=1)
        uv = np.einsum("nij,nj->ni", Minv[t], d)
        bary = np.column_stack([1.0 - uv.sum(1), uv])
        inside = (bary >= -1e-7).all(1)
        t, bary = t[inside], bary[inside]
        pix = (py[inside] * W + px[inside]).astype(np.int64)
        z = (bary * depth[tri[t]]).sum(1)
        # keep the closest candidate per pixel, then merge with what earlier chunks found
        o = np.lexsort((-z, pix))
        pix, z, t, bary = pix[o], z[o], t[o], bary[o]
        first = np.ones(pix.size, dtype=bool)
        first[1:] = pix[1:] != pix[:-1]
        pix, z, t, bary = pix[first], z[first], t[first], bary[first]
        better = z > best_depth[pix]
        pix, z, t, bary = pix[better], z[better], t[better], bary[better]
        best_depth[pix], best_tri[pix], best_bary[pix] = z, t, bary
        start = stop
    cov = best_tri >= 0
    out_attr = np.zeros((H * W, A), dtype=np.float32)
    if A and cov.any():
        vi = tri[best_tri[cov]]                                    # (n, 3)
        out_attr[cov] = np.einsum("nk,nka->na", best_bary[cov], attr[vi]).astype(np.float32)
    return Raster(cov.reshape(H, W), best_depth.reshape(H, W).astype(np.float32),
                  out_attr.reshape(H, W, A), best_tri.reshape(H, W).astype(np.int32))
