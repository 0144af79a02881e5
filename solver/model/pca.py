"""Principal component analysis of exemplar vectors (Eq. 1, 9, 17, 19), deterministic."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class PCA:
    """A PCA block: ``x ~ mean + coeffs @ components``.

    Attributes
    ----------
    mean : numpy.ndarray, shape (D,)
        The exemplars' mean.
    components : numpy.ndarray, shape (K, D)
        Orthonormal rows.
    std : numpy.ndarray, shape (K,)
        The exemplars' standard deviation of each coefficient.
    explained : numpy.ndarray, shape (K,)
        Fraction of the total variance per component.
    """

    mean: np.ndarray          # (D,)
    components: np.ndarray    # (K, D), orthonormal rows
    std: np.ndarray           # (K,)
    explained: np.ndarray     # (K,) fraction of the total variance per component

    def project(self, x) -> np.ndarray:
        """Coefficients of vectors: ``(x - mean) @ components.T``.

        Parameters
        ----------
        x : array_like, shape (..., D)

        Returns
        -------
        numpy.ndarray, shape (..., K)
        """
        return (np.asarray(x, dtype=np.float64) - self.mean) @ self.components.T

    def reconstruct(self, coeffs) -> np.ndarray:
        """Vectors of coefficients: ``mean + coeffs @ components``.

        Parameters
        ----------
        coeffs : array_like, shape (..., K)

        Returns
        -------
        numpy.ndarray, shape (..., D)
        """
        return self.mean + np.asarray(coeffs, dtype=np.float64) @ self.components


def pca(X, n_components: int | None = None) -> PCA:
    """PCA of the rows of ``X``, with at most M - 1 components (the paper's m - 1).

    The sign of each component is fixed (its largest-magnitude entry is positive), so the same data
    always gives the same model.

    Parameters
    ----------
    X : array_like, shape (M, D)
        M exemplars.
    n_components : int, optional
        At most this many components (default M - 1).

    Returns
    -------
    PCA

    Raises
    ------
    ValueError
        For fewer than two exemplars.

    References
    ----------
    Wang et al. 2009, Eq. 1, 9, 17, 19.
    """
    X = np.asarray(X, dtype=np.float64)
    M = X.shape[0]
    if M < 2:
        raise ValueError("PCA needs at least two exemplars")
    mean = X.mean(axis=0)
    U, S, Vt = np.linalg.svd(X - mean, full_matrices=False)
    K = min(M - 1, Vt.shape[0]) if n_components is None else min(n_components, M - 1, Vt.shape[0])
    Vt, S = Vt[:K], S[:K]
    flip = np.sign(Vt[np.arange(K), np.abs(Vt).argmax(axis=1)])
    flip[flip == 0] = 1.0
    Vt = Vt * flip[:, None]
    total = float(((X - mean) ** 2).sum())
    explained = S ** 2 / total if total > 0 else np.zeros_like(S)
    return PCA(mean, Vt, S / np.sqrt(M - 1), explained)
