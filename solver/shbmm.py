"""The spherical harmonic basis morphable model fit: Algorithm 1 of the paper (Sec. 4.2, Eq. 10-11).

Per face pixel ``i`` the SH basis vector is ``b_i = b_mean_i + B_i gamma`` (9 values, Eq. 9) and the
image ``I_ic = b_i . l_c`` for each colour channel ``c`` (Eq. 8, 10). Starting from ``gamma = 0`` the fit
alternates (steps 3-6):

3. lighting ``l`` (9 x C) by linear least squares given ``gamma``;
4. the residual ``dI = I - b^T l``;
5. the update ``d gamma`` by linear least squares of ``(B d gamma)^T l = dI``;
6. ``gamma += d gamma``;

until the update or the change of the residual is small (step 7). Pixels darker than 15 or brighter
than 240 on the 0-255 scale (per channel) are left out, as in the paper. Step 5 carries a Gaussian prior
``prior * sum (gamma_k / std_k)^2`` (the MAP form of Eq. 11; ``prior=0`` is the paper's plain least
squares), which keeps the 27-dimensional update well posed on small or partly shadowed faces.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import RelightError
from .lighting import SATURATION_LEVEL, SHADOW_LEVEL

#: Aliases of the thresholds for callers that import them from here.
LOW, HIGH = SHADOW_LEVEL, SATURATION_LEVEL


@dataclass
class ShbmmResult:
    """What :func:`shbmm_fit` returns.

    Attributes
    ----------
    gamma : numpy.ndarray, shape (K,)
        SH basis parameters (Eq. 9).
    lighting : numpy.ndarray, shape (9, C)
        Lighting coefficients (step 3 of the last iteration).
    iterations : int
        Iterations run.
    converged : bool
        Whether a stopping rule of step 7 was met (else ``max_iter`` was reached).
    history : list of float
        RMS residual after each step 4 (and after the final lighting solve).
    """

    gamma: np.ndarray          # (K,)
    lighting: np.ndarray       # (9, C)
    iterations: int
    converged: bool
    history: list = field(default_factory=list)   # RMS residual after each step 4


def fit_weights(image_values, low: float = SHADOW_LEVEL, high: float = SATURATION_LEVEL) -> np.ndarray:
    """Per-pixel, per-channel weights: 1 inside ``[low, high]``, 0 for shadowed or saturated samples.

    Parameters
    ----------
    image_values : array_like
        Samples in [0, 1], any shape, e.g. (n, C).
    low, high : float, optional
        The thresholds, 15/255 and 240/255 by default (the paper's 15 and 240).

    Returns
    -------
    numpy.ndarray
        float64 0 / 1 weights, the shape of ``image_values``.
    """
    v = np.asarray(image_values)
    return ((v >= low) & (v <= high)).astype(np.float64)


def _lighting_lstsq(b, I, w):
    """Step 3: ``l_c = argmin sum_i w_ic (b_i . l_c - I_ic)^2`` for each channel (9 x C)."""
    C = I.shape[1]
    L = np.zeros((9, C))
    for c in range(C):
        sw = np.sqrt(w[:, c])
        L[:, c], *_ = np.linalg.lstsq(b * sw[:, None], I[:, c] * sw, rcond=None)
    return L


def shbmm_fit(I, b_mean, B, *, weights=None, std=None, prior: float = 1e-3, max_iter: int = 30,
              tol_gamma: float = 1e-3, tol_residual: float = 1e-3) -> ShbmmResult:
    """Algorithm 1: SH basis parameters ``gamma`` and lighting ``l`` (9, C) of one face.

    Parameters
    ----------
    I : array_like, shape (n, C) or (n,)
        Image values of the face pixels in [0, 1].
    b_mean : array_like, shape (n, 9)
        Mean SH basis values at those pixels (already rotated into camera space).
    B : array_like, shape (n, 9, K)
        SH basis components at those pixels.
    weights : array_like, shape (n, C), optional
        Sample weights (default: :func:`fit_weights` of ``I``).
    std : array_like, shape (K,), optional
        Standard deviations of gamma (the model's PCA ``shb.std``), for the prior (default 1).
    prior : float, optional
        Weight of the prior in step 5 (0: none, the paper's plain least squares).
    max_iter : int, optional
        Most iterations.
    tol_gamma : float, optional
        Stop when ``||d gamma / std|| / sqrt(K)`` falls below this (``xi_gamma``).
    tol_residual : float, optional
        Or when the RMS residual falls by less than this fraction in one step (``xi_I``, relative: the
        residual of a real photo never reaches zero).

    Returns
    -------
    ShbmmResult
        gamma (K,), lighting (9, C), iterations, convergence and the residual history.

    Raises
    ------
    solver.errors.RelightError
        When fewer than 20 samples have weight (the face almost entirely in shadow or saturated).

    References
    ----------
    Wang et al. 2009, Sec. 4.2, Algorithm 1, Eq. 7-11.
    """
    I = np.asarray(I, dtype=np.float64)
    if I.ndim == 1:
        I = I[:, None]
    b_mean = np.asarray(b_mean, dtype=np.float64)
    B = np.asarray(B, dtype=np.float64)
    n, C = I.shape
    K = B.shape[2]
    w = fit_weights(I) if weights is None else np.asarray(weights, dtype=np.float64).reshape(n, C)
    if w.sum() < 20:
        raise RelightError("too few usable face pixels for the SHBMM fit: the face is almost entirely "
                           "in shadow or saturated")
    std = np.ones(K) if std is None else np.maximum(np.asarray(std, dtype=np.float64), 1e-12)
    gamma = np.zeros(K)
    history = []
    converged = False
    it = 0
    prev = np.inf
    for it in range(1, max_iter + 1):
        b = b_mean + B @ gamma                                   # (n, 9)
        L = _lighting_lstsq(b, I, w)                             # step 3
        dI = I - b @ L                                           # step 4
        rms = float(np.sqrt((w * dI ** 2).sum() / w.sum()))
        history.append(rms)
        if prev - rms < tol_residual * prev:
            converged = True
            break
        prev = rms
        G = np.einsum("ijk,jc->ick", B, L)                       # (n, C, K): d(b_i . l_c)/d gamma_k
        sw = np.sqrt(w)
        Gw = (G * sw[..., None]).reshape(n * C, K)
        rw = (dI * sw).reshape(n * C)
        P = prior * np.diag(1.0 / std ** 2)
        dg = np.linalg.solve(Gw.T @ Gw + P, Gw.T @ rw - P @ gamma)   # step 5 (with the prior)
        gamma = gamma + dg                                       # step 6
        if np.linalg.norm(dg / std) / np.sqrt(K) < tol_gamma:    # step 7
            b = b_mean + B @ gamma
            L = _lighting_lstsq(b, I, w)
            history.append(float(np.sqrt((w * (I - b @ L) ** 2).sum() / w.sum())))
            converged = True
            break
    return ShbmmResult(gamma, L, it, converged, history)
