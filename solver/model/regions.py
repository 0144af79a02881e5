"""Per-region albedo PCA and neighbour coherence statistics (Eq. 17-18).

The face is divided into a regular grid of square regions; each region ``q`` gets its own albedo
eigenvectors ``t_k^q`` from the exemplars restricted to its pixels (Eq. 17), and each pair of
4-neighbouring regions ``(i, j)`` the standard deviation ``sigma_k^ij`` of ``beta_k^i - beta_k^j`` over
the exemplars (Eq. 18). Eigenvectors of different regions are computed independently, so their signs are
arbitrary; each ``t_k^q`` is oriented so that the exemplars' region coefficients correlate positively
with their whole-face coefficients of component k, which makes neighbouring coefficients comparable.
"""

from __future__ import annotations

import numpy as np

from .pca import pca
from .uv import unique_pairs


def grid_labels(mask, region_size: int):
    """Label each mask pixel (row-major) with its grid cell.

    Parameters
    ----------
    mask : array_like of bool, shape (H, W)
        The model's texel mask (N texels).
    region_size : int
        Cell side in texels.

    Returns
    -------
    labels : numpy.ndarray, shape (N,)
        Cell index of each texel, row-major cells.
    cells : numpy.ndarray, shape (Q, 2)
        (row, column) of each cell in the grid.
    """
    mask = np.asarray(mask, dtype=bool)
    r, c = np.nonzero(mask)
    cells, labels = unique_pairs(r // region_size, c // region_size)      # row-major cells
    return labels.reshape(-1).astype(np.int64), cells


def grid_pairs(cells) -> np.ndarray:
    """The 4-neighbour pairs of grid cells.

    Parameters
    ----------
    cells : array_like, shape (Q, 2)
        (row, column) of each cell.

    Returns
    -------
    numpy.ndarray, shape (P, 2)
        Pairs ``(i, j)`` of cell indices, ``i < j`` in grid order.
    """
    index = {tuple(rc): i for i, rc in enumerate(np.asarray(cells).tolist())}
    pairs = []
    for i, (rr, cc) in enumerate(np.asarray(cells).tolist()):
        for dr, dc in ((0, 1), (1, 0)):
            j = index.get((rr + dr, cc + dc))
            if j is not None:
                pairs.append((i, j))
    return np.array(pairs, dtype=np.int64).reshape(-1, 2)


def region_statistics(exemplar_albedo, labels, pairs, *, min_sigma: float = 1e-6):
    """Region eigenvectors and coherence deviations for any labelling of the model's pixels.

    Parameters
    ----------
    exemplar_albedo : array_like, shape (M, N)
        Albedo of the M exemplars on the model's N pixels.
    labels : array_like of int, shape (N,)
        Region index of every pixel, 0 .. Q-1.
    pairs : array_like of int, shape (P, 2)
        Neighbouring region pairs.
    min_sigma : float, optional
        Floor of the deviations.

    Returns
    -------
    components : numpy.ndarray, shape (M - 1, N)
        Row k restricted to region q's pixels is ``t_k^q`` (unit norm there; zero rows where a region has
        fewer pixels than components).
    sigma : numpy.ndarray, shape (P, M - 1)
        ``sigma_k^ij`` of Eq. 18.
    coeffs : numpy.ndarray, shape (M, Q, M - 1)
        The exemplars' region coefficients ``beta_k^q``.

    References
    ----------
    Wang et al. 2009, Sec. 5.1, Eq. 17-18.
    """
    X = np.asarray(exemplar_albedo, dtype=np.float64)
    M, N = X.shape
    K = M - 1
    labels = np.asarray(labels)
    Q = int(labels.max()) + 1
    whole = pca(X)
    whole_coeffs = whole.project(X)                    # (M, K)
    comps = np.zeros((K, N))
    coeffs = np.zeros((M, Q, K))
    for q in range(Q):
        sel = labels == q
        p = pca(X[:, sel])
        k = p.components.shape[0]
        b = p.project(X[:, sel])                       # (M, k)
        sign = np.sign((b * whole_coeffs[:, :k]).sum(axis=0))
        sign[sign == 0] = 1.0
        comps[:k, sel] = p.components * sign[:, None]
        coeffs[:, q, :k] = b * sign
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    diff = coeffs[:, pairs[:, 0], :] - coeffs[:, pairs[:, 1], :]    # (M, P, K)
    sigma = np.maximum(diff.std(axis=0, ddof=1), min_sigma) if M > 1 else np.ones((len(pairs), K))
    return comps, sigma, coeffs
