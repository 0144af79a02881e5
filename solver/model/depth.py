"""Depth from a normal field by a masked least-squares Poisson solve (scipy.sparse).

For camera-space normals (x right, y up, z toward the viewer) the surface ``z(col, row)`` has
``dz/dcol = -n_x / n_z`` and ``dz/drow = +n_y / n_z`` (rows grow downward). Each pair of neighbouring
pixels inside the mask contributes one equation ``z_b - z_a = mean gradient``; the least-squares
solution is unique up to a constant, fixed here by zero mean over the mask (Horn & Brooks 1986;
cf. Frankot & Chellappa 1988, which needs no mask but wraps around the borders).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.ndimage import label


def depth_from_normals(normals, mask, *, max_slope: float = 8.0) -> np.ndarray:
    """Integrate a normal map to depth over a mask, in pixel units.

    The masked least-squares Poisson solve of the module docstring: one equation per pair of 4-neighbouring
    pixels inside the mask, with ``dz/dcol = -n_x / n_z`` and ``dz/drow = +n_y / n_z``. Gradients are
    clipped to ``max_slope`` (where the normal turns away from the camera). Only the largest 4-connected
    component of the mask matters in practice; every component is solved with its own zero mean.

    Parameters
    ----------
    normals : array_like, shape (H, W, 3)
        Camera-space normals (x right, y up, z toward the viewer); ``n_z`` is floored at 1e-3.
    mask : array_like, shape (H, W) bool
        Pixels to integrate over.
    max_slope : float, optional
        Largest absolute depth gradient, pixels per pixel (default 8).

    Returns
    -------
    numpy.ndarray, shape (H, W) float64
        Depth toward the viewer in pixel units: zero-mean over each component of the mask, 0 outside it
        (all zeros for an empty mask).

    References
    ----------
    Horn & Brooks, "The variational approach to shape from shading", CVGIP 33, 1986; cf. Frankot &
    Chellappa, "A method for enforcing integrability in shape from shading algorithms", IEEE PAMI 10(4),
    1988. The sparse solve is :func:`scipy.sparse.linalg.spsolve`.
    """
    n = np.asarray(normals, dtype=np.float64)
    mask = np.asarray(mask, dtype=bool)
    H, W = mask.shape
    nz = np.maximum(n[..., 2], 1e-3)
    p = np.clip(-n[..., 0] / nz, -max_slope, max_slope)   # dz/dcol
    q = np.clip(n[..., 1] / nz, -max_slope, max_slope)    # dz/drow
    idx = -np.ones((H, W), dtype=np.int64)
    idx[mask] = np.arange(mask.sum())
    N = int(mask.sum())
    if N == 0:
        return np.zeros((H, W))
    rows, cols, vals, rhs = [], [], [], []
    e = 0
    # one equation per horizontal (dz/dcol = p) and vertical (dz/drow = q) pair inside the mask
    for g_map, a_sl, b_sl in ((p, np.s_[:, :-1], np.s_[:, 1:]), (q, np.s_[:-1, :], np.s_[1:, :])):
        pair = mask[a_sl] & mask[b_sl]
        ia, ib = idx[a_sl][pair], idx[b_sl][pair]
        m = ia.size
        rows += [np.arange(e, e + m)] * 2
        cols += [ib, ia]
        vals += [np.ones(m), -np.ones(m)]
        rhs.append(0.5 * (g_map[a_sl][pair] + g_map[b_sl][pair]))
        e += m
    A = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(e, N))
    b = np.concatenate(rhs)
    # A tiny Tikhonov term makes the normal equations definite (each component's constant); the
    # zero-mean shift afterwards removes its only effect.
    AtA = (A.T @ A + 1e-8 * sp.identity(N)).tocsc()
    z = spla.spsolve(AtA, A.T @ b)
    lab, k = label(mask)
    out = np.zeros((H, W))
    out[mask] = z
    for c in range(1, k + 1):
        sel = lab == c
        out[sel] -= out[sel].mean()
    return out
