"""Robust Lambertian photometric stereo (Woodham 1980) for building the face model.

Per pixel, ``I_k = rho * max(n . w_k, 0)`` for the single-light photos ``k``. Samples darker than
``low`` (cast or attached shadow) or brighter than ``high`` (saturation) are left out, the paper's 15
and 240 on the 0-255 scale (Sec. 4.2, 6.2). The remaining cast shadows and specular spots are
down-weighted by iteratively reweighted least squares with Tukey's biweight on the residuals, and
samples the current normal predicts to be in attached shadow (``n . w <= 0``) are dropped.
:func:`aligned_photometric_stereo` first registers the photo stack (the subject moves between captures).
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import shift as nd_shift

from ..lighting import SATURATION_LEVEL, SHADOW_LEVEL

#: The paper's thresholds (solver.lighting), under the names the model builder uses.
LOW, HIGH = SHADOW_LEVEL, SATURATION_LEVEL


def _solve3(M: np.ndarray, r: np.ndarray, ok: np.ndarray) -> np.ndarray:
    g = np.zeros(r.shape, dtype=np.float64)
    if ok.any():
        g[ok] = np.linalg.solve(M[ok], r[ok][..., None])[..., 0]
    return g


def photometric_stereo(images, lights, *, low: float = LOW, high: float = HIGH, iterations: int = 6,
                       min_samples: int = 6):
    """Albedo and unit normals from K photos under known distant lights.

    Per pixel, ``I_k = rho * max(n . w_k, 0)`` is solved for ``g = rho n`` by weighted least squares (the
    3 x 3 normal equations of every pixel at once). Samples outside ``[low, high]`` (shadow, saturation)
    are left out. Each IRLS iteration keeps only the samples the current normal predicts to be lit and
    weights them by Tukey's biweight (c = 4.685) of the residual over a robust per-pixel scale (1.4826 x the
    median absolute residual of the lit samples, at least 2/255). A pixel is solved when it has at least 3
    weighted samples and its system is not singular (determinant > 1e-6).

    Parameters
    ----------
    images : array_like, shape (K, H, W) float
        The photos, in [0, 1].
    lights : array_like, shape (K, 3) float
        Unit vectors toward the lights (camera space).
    low, high : float, optional
        Samples outside ``[low, high]`` are left out (default :data:`LOW` = 15/255 and :data:`HIGH` = 240/255,
        the paper's 15 and 240).
    iterations : int, optional
        IRLS iterations after the initial least-squares solve (default 6).
    min_samples : int, optional
        Pixels with fewer usable samples are reported invalid (default 6).

    Returns
    -------
    albedo : numpy.ndarray, shape (H, W) float32
        ``rho`` (zero where invalid).
    normals : numpy.ndarray, shape (H, W, 3) float32
        Unit normals, camera space (zero where invalid).
    valid : numpy.ndarray, shape (H, W) bool
        Pixels solved, with ``rho > 1e-4`` and at least ``min_samples`` used samples.
    used : numpy.ndarray, shape (H, W) int
        Samples with non-zero final weight.

    References
    ----------
    Woodham, "Photometric method for determining surface orientation from multiple images", Optical
    Engineering 19(1), 1980; Wang et al. 2009, Sec. 4.2, 6.2 (the thresholds).
    """
    I = np.asarray(images, dtype=np.float64)
    Lw = np.asarray(lights, dtype=np.float64)
    K, H, W = I.shape
    X = I.reshape(K, -1)                               # (K, P)
    w = ((X >= low) & (X <= high)).astype(np.float64)  # (K, P) sample weights
    LL = np.einsum("ki,kj->kij", Lw, Lw).reshape(K, 9)  # (K, 9): the 3 x 3 outer products

    def solve(weights):
        # the normal equations of every pixel: sum_k w_k l_k l_k^T and sum_k w_k I_k l_k, as matrix
        # products (np.einsum of the same sums is ~3x slower)
        M = (weights.T @ LL).reshape(-1, 3, 3)
        r = (weights * X).T @ Lw
        cnt = (weights > 0).sum(axis=0)
        ok = (cnt >= 3) & (np.linalg.det(M) > 1e-6)
        return _solve3(M, r, ok), ok

    base = w.copy()
    g, ok = solve(base)
    for _ in range(iterations):
        pred = Lw @ g.T                                    # (K, P)
        res = X - pred
        # keep only samples the current normal says are lit
        lit = base * (pred > 1e-3)
        # robust scale per pixel from the median absolute residual of the lit samples
        absr = np.where(lit > 0, np.abs(res), np.nan)
        mad = _nanmedian_columns(absr)
        sigma = np.maximum(1.4826 * np.nan_to_num(mad, nan=1.0), 2.0 / 255.0)
        u = res / (4.685 * sigma)
        tukey = np.where(np.abs(u) < 1.0, (1.0 - u * u) ** 2, 0.0)
        weights = lit * tukey
        g_new, ok_new = solve(weights)
        g = np.where(ok_new[:, None], g_new, g)
        ok = ok | ok_new
        final_weights = weights
    if iterations == 0:
        final_weights = base
    rho = np.linalg.norm(g, axis=1)
    used = (final_weights > 0).sum(axis=0)
    valid = ok & (rho > 1e-4) & (used >= min_samples)
    n = np.where(valid[:, None], g / np.maximum(rho, 1e-12)[:, None], 0.0)
    rho = np.where(valid, rho, 0.0)
    return (rho.reshape(H, W).astype(np.float32), n.reshape(H, W, 3).astype(np.float32),
            valid.reshape(H, W), used.reshape(H, W))


def _nanmedian_columns(a) -> np.ndarray:
    """``np.nanmedian(a, axis=0)`` of a (K, P) array, NaN for a column of NaNs (without the warning): the
    same values, ~9x faster for the photo stacks here (numpy takes masked arrays below 600 rows)."""
    s = np.sort(a.T, axis=1)                           # NaNs sort last
    n = np.count_nonzero(~np.isnan(s), axis=1)
    rows = np.arange(s.shape[0])
    out = (s[rows, np.maximum((n - 1) // 2, 0)] + s[rows, np.maximum(n // 2, 0)]) / 2.0
    out[n == 0] = np.nan
    return out


def render_lambertian(albedo, normals, light) -> np.ndarray:
    """``rho * max(n . w, 0)``: the photometric-stereo model rendered under one light.

    Parameters
    ----------
    albedo : array_like, shape (H, W)
        ``rho``.
    normals : array_like, shape (H, W, 3)
        Unit normals, camera space.
    light : array_like, shape (3,)
        Unit vector toward the light, camera space.

    Returns
    -------
    numpy.ndarray, shape (H, W)
        The rendered image, float.
    """
    return albedo * np.maximum(np.asarray(normals) @ np.asarray(light, dtype=np.float64), 0.0)


def _shifted(image, d):
    """``out(x, y) = image(x + dx, y + dy)`` (bilinear, edges replicated)."""
    return nd_shift(image, (-d[1], -d[0]), order=1, mode="nearest")


def _translation_lk(photo, render, d0, weight, *, iterations: int = 6):
    """Translation ``d`` that best aligns ``photo(x + d)`` with ``render`` over ``weight`` (Lucas-Kanade)."""
    d = np.array(d0, dtype=np.float64)
    for _ in range(iterations):
        w = _shifted(photo, d)
        gy, gx = np.gradient(w)
        m = weight & (w > LOW) & (w < HIGH)
        if m.sum() < 500:
            return np.asarray(d0, dtype=np.float64), False
        A = np.stack([gx[m], gy[m]], axis=1)
        H = A.T @ A
        if np.linalg.cond(H) > 1e4:
            return np.asarray(d0, dtype=np.float64), False
        step = np.linalg.solve(H, A.T @ (render - w)[m])
        d = d + step
        if np.abs(step).max() < 0.01:
            break
    return d, True


def aligned_photometric_stereo(images, lights, *, rounds: int = 2, max_shift: float = 8.0,
                               border: float = 0.12, **kwargs):
    """Photometric stereo on a photo stack registered to itself.

    The subject moves a few pixels between the captures of a Yale B session (up to ~5 px measured),
    which blurs the normals and albedo. Each round renders every photo from the current albedo and
    normals, finds the photo's translation to its rendering by Lucas-Kanade on the lit, unsaturated
    pixels away from the border (same lighting on both sides, so the shading does not bias it),
    re-centres the shifts on their median and solves photometric stereo again on the shifted stack.
    Shifts beyond ``max_shift`` pixels or with too few lit pixels are not trusted (kept at the last
    good value). The rounds solve photometric stereo with at most 3 IRLS iterations; the final solve on
    the registered stack uses ``kwargs`` as given. Shifted photos are resampled bilinearly, edges
    replicated (:func:`scipy.ndimage.shift`).

    Parameters
    ----------
    images : array_like, shape (K, H, W) float
        The photos, in [0, 1].
    lights : array_like, shape (K, 3) float
        Unit vectors toward the lights (camera space).
    rounds : int, optional
        Registration rounds (default 2).
    max_shift : float, optional
        Largest trusted shift, pixels, in either axis (default 8).
    border : float, optional
        Fraction of the height and width on each side left out of the registration (default 0.12).
    **kwargs
        Passed to :func:`photometric_stereo` (``low``, ``high``, ``iterations``, ``min_samples``).

    Returns
    -------
    albedo : numpy.ndarray, shape (H, W) float32
        As :func:`photometric_stereo` returns it, on the registered stack.
    normals : numpy.ndarray, shape (H, W, 3) float32
        Unit normals, camera space (zero where invalid).
    valid : numpy.ndarray, shape (H, W) bool
        Pixels solved.
    used : numpy.ndarray, shape (H, W) int
        Samples with non-zero final weight.
    aligned_images : numpy.ndarray, shape (K, H, W) float32
        The registered photos, ``aligned(x, y) = image(x + dx, y + dy)``.
    shifts : numpy.ndarray, shape (K, 2) float64
        Each photo's translation (dx, dy), pixels, with median zero.

    References
    ----------
    Lucas & Kanade, "An iterative image registration technique with an application to stereo vision",
    IJCAI 1981.
    """
    I = np.asarray(images, dtype=np.float32)
    K, H, W = I.shape
    weight = np.zeros((H, W), dtype=bool)
    bh, bw = int(border * H), int(border * W)
    weight[bh:H - bh, bw:W - bw] = True
    shifts = np.zeros((K, 2))
    cur = I
    fast = dict(kwargs, iterations=min(3, kwargs.get("iterations", 6)))
    for _ in range(rounds):
        rho, n, valid, _ = photometric_stereo(cur, lights, **fast)
        for k in range(K):
            r = render_lambertian(rho, n, lights[k])
            d, ok = _translation_lk(I[k], r, shifts[k], weight & (r > LOW))
            if ok and np.abs(d).max() <= max_shift:
                shifts[k] = d
        shifts -= np.median(shifts, axis=0)
        cur = np.stack([_shifted(I[k], shifts[k]) for k in range(K)]).astype(np.float32)
    rho, n, valid, used = photometric_stereo(cur, lights, **kwargs)
    return rho, n, valid, used, cur, shifts
