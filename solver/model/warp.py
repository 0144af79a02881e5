"""Landmark registration: the similarity (Procrustes) alignment of two point sets.

Points are ``(x, y)`` pixel coordinates (x = column, y = row, origin at the centre of the top-left
pixel), or any 2D coordinates.
"""

from __future__ import annotations

import numpy as np


def similarity_fit(src, dst):
    """Least-squares similarity ``dst ~ s R src + t`` of two point sets (Umeyama 1991).

    The closed form by one SVD. The one similarity fit of the package (the starts of
    :func:`solver.fit.fit_face` and of the model builder's scan fit). It equals
    ``skimage.transform.SimilarityTransform.from_estimate`` to ~1e-15 (tested), but is kept in this
    arithmetic: the pose fit stops at its tolerance, so a start that differs in the last bits moves the pose
    by ~1e-4 degrees, and the MRF's discrete weights can turn that into visible changes (20/255 on one test
    photo when skimage's estimate was used).

    Parameters
    ----------
    src : array_like, shape (P, 2)
        Points to map, (x, y).
    dst : array_like, shape (P, 2)
        Their targets, (x, y), in the same order.

    Returns
    -------
    s : float
        Scale.
    R : numpy.ndarray, shape (2, 2)
        Rotation (determinant +1), float64.
    t : numpy.ndarray, shape (2,)
        Translation, float64.

    References
    ----------
    Umeyama, "Least-squares estimation of transformation parameters between two point patterns",
    IEEE PAMI 13(4), 1991.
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
    """Apply the similarity ``s R p + t`` of :func:`similarity_fit` to points.

    Parameters
    ----------
    points : array_like, shape (P, 2)
        Points (x, y).
    s : float
        Scale.
    R : numpy.ndarray, shape (2, 2)
        Rotation.
    t : array_like, shape (2,)
        Translation.

    Returns
    -------
    numpy.ndarray, shape (P, 2)
        The mapped points, float64.
    """
    return s * np.asarray(points, dtype=np.float64) @ R.T + t
