"""Spherical-harmonic (SH) irradiance in the paper's convention (Wang et al. 2009, Eq. 4-5).

The nine basis functions ``h1 ... h9`` of Eq. 5 are the real spherical harmonics of bands 0-2 multiplied
by the Lambertian (clamped-cosine) kernel coefficients of Ramamoorthi & Hanrahan (2001) and Basri &
Jacobs (2003), ``A0 = pi, A1 = 2 pi / 3, A2 = pi / 4`` -- except ``h1``, which the paper writes as the
bare ``Y00 = 1 / sqrt(4 pi)`` without its ``A0 = pi``::

    h_i(n) = K_i * Y_i(n),   K = (1, 2pi/3, 2pi/3, 2pi/3, pi/4, pi/4, pi/4, pi/4, pi/4)

with ``Y`` in the paper's order ``Y00, Y10 (z), Y1-1 (y), Y11 (x), Y20, Y2-1 (yz), Y21 (xz), Y2-2 (xy),
Y22 (x^2 - y^2)``. The irradiance is ``E(n) = sum_i h_i(n) l_i`` (Eq. 4). If ``L_i`` are the SH
coefficients of the incident *radiance*, the lighting coefficients in this convention are therefore
``l_1 = pi * L_1`` and ``l_i = L_i`` for ``i >= 2`` (:data:`RADIANCE_TO_LIGHTING`). That pi is the
constant the paper's h1 leaves to ``l``; :func:`lighting_from_direction` puts it there.

Normals are camera-space unit vectors ``(x right, y up, z toward the viewer)`` of shape ``(..., 3)``;
SH coefficients have shape ``(9,)`` or ``(9, C)`` (one column per colour channel).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "SH_KERNEL",
    "RADIANCE_TO_LIGHTING",
    "CLAMPED_COSINE_MAX_ERROR",
    "real_sh",
    "sh_basis",
    "sh_basis_jacobian",
    "irradiance",
    "lighting_from_direction",
    "ambient_lighting",
    "rotate_lighting",
    "sh_rotation",
]

_PI = np.pi
# Normalisation constants of the real spherical harmonics, bands 0-2.
_Y0 = 1.0 / np.sqrt(4.0 * _PI)
_Y1 = np.sqrt(3.0 / (4.0 * _PI))
_Y2_0 = 0.5 * np.sqrt(5.0 / (4.0 * _PI))
_Y2_1 = np.sqrt(15.0 / (4.0 * _PI))  # = 3 sqrt(5 / (12 pi)), the paper's form
_Y2_2 = 0.5 * np.sqrt(15.0 / (4.0 * _PI))

#: Factors ``K_i`` with ``h_i = K_i Y_i`` (Eq. 5): band kernels, except the paper's bare h1.
SH_KERNEL = np.array([1.0] + [2.0 * _PI / 3.0] * 3 + [_PI / 4.0] * 5)
#: ``l = RADIANCE_TO_LIGHTING * L`` converts radiance SH coefficients to the paper's lighting ``l``.
RADIANCE_TO_LIGHTING = np.array([_PI] + [1.0] * 8)
#: Largest absolute error of the 9-term approximation of ``max(n . w, 0)``: ``3/32`` at ``n . w = 0``.
#: The band-limited kernel is ``1/4 + t/2 + (5/16) P2(t)`` = ``3/32 + t/2 + 15 t^2 / 32`` for
#: ``t = n . w``; its error is ``3/32`` at ``t = 0``, ``1/16`` at ``t = +-1`` and ``-0.0396`` at
#: ``t = 8/15``, so ``3/32`` bounds it everywhere (tight).
CLAMPED_COSINE_MAX_ERROR = 3.0 / 32.0


def _as_normals(normals) -> np.ndarray:
    n = np.asarray(normals, dtype=np.float64)
    if n.shape[-1:] != (3,):
        raise ValueError(f"normals must have shape (..., 3), got {n.shape}")
    return n


def _as_coeffs(coeffs) -> tuple[np.ndarray, bool]:
    """Return coefficients as (9, C) float64 and whether the input was 1-D."""
    c = np.asarray(coeffs, dtype=np.float64)
    if c.ndim == 1 and c.shape[0] == 9:
        return c[:, None], True
    if c.ndim == 2 and c.shape[0] == 9:
        return c, False
    raise ValueError(f"SH coefficients must have shape (9,) or (9, C), got {c.shape}")


def _sh_rows(n) -> np.ndarray:
    """The real SH of bands 0-2 of normals ``n`` (..., 3) as nine rows (9, ...), in the paper's order.
    Each function is written into a contiguous row (the (..., 9) layout's strided columns are ~2.5x
    slower to fill); :func:`real_sh` and :func:`sh_basis` return the transposed view."""
    x, y, z = n[..., 0], n[..., 1], n[..., 2]
    out = np.empty((9,) + n.shape[:-1], dtype=np.float64)
    out[0] = _Y0
    out[1] = _Y1 * z
    out[2] = _Y1 * y
    out[3] = _Y1 * x
    out[4] = _Y2_0 * (3.0 * z * z - 1.0)
    out[5] = _Y2_1 * y * z
    out[6] = _Y2_1 * x * z
    out[7] = _Y2_1 * x * y
    out[8] = _Y2_2 * (x * x - y * y)
    return out


def real_sh(normals) -> np.ndarray:
    """Real spherical harmonics ``Y`` of bands 0-2 in the paper's order.

    Parameters
    ----------
    normals : array_like, shape (..., 3)
        Camera-space directions (x right, y up, z toward the viewer); not normalised here.

    Returns
    -------
    numpy.ndarray, shape (..., 9)
        ``Y00, Y10 (z), Y1-1 (y), Y11 (x), Y20, Y2-1, Y21, Y2-2, Y22``, float64: a view of a contiguous
        (9, ...) array.

    Raises
    ------
    ValueError
        If the last axis of ``normals`` is not 3.
    """
    return np.moveaxis(_sh_rows(_as_normals(normals)), 0, -1)


def sh_basis(normals, dtype=np.float64) -> np.ndarray:
    """The nine SH irradiance basis functions ``h1 ... h9`` of Eq. 5.

    ``h_i = K_i Y_i`` with ``K =`` :data:`SH_KERNEL`. The functions are evaluated as written in Eq. 5 for
    any input vector; callers normalise.

    Parameters
    ----------
    normals : array_like, shape (..., 3)
        Unit camera-space normals, e.g. an H x W x 3 normal map.
    dtype : numpy dtype, optional
        Type of the result (default float64).

    Returns
    -------
    numpy.ndarray, shape (..., 9)
        ``h1 ... h9`` per normal: a view of a contiguous (9, ...) array (not C-contiguous in its last
        axis).

    Raises
    ------
    ValueError
        If the last axis of ``normals`` is not 3.

    References
    ----------
    Wang et al. 2009, Eq. 4-5; Ramamoorthi & Hanrahan 2001; Basri & Jacobs 2003.
    """
    rows = _sh_rows(_as_normals(normals))
    rows *= SH_KERNEL.reshape((9,) + (1,) * (rows.ndim - 1))
    return np.moveaxis(rows, 0, -1).astype(dtype, copy=False)


def sh_basis_jacobian(normals) -> np.ndarray:
    """Derivatives ``d h_i / d n_c`` of Eq. 5 with respect to the normal.

    These are the partial derivatives the paper's Appendix chains with ``d n / d lambda`` (Eq. 25). The
    Appendix as printed swaps some components (its ``dh2`` uses ``n_x`` and ``dh4`` ``n_z``, and the
    ``dh6``/``dh8`` expressions are exchanged); the derivatives here follow Eq. 5 itself and are checked
    against finite differences in the tests.

    Parameters
    ----------
    normals : array_like, shape (..., 3)
        Camera-space normals.

    Returns
    -------
    numpy.ndarray, shape (..., 9, 3)
        ``J[..., i, c] = d h_i / d n_c``, float64.

    Raises
    ------
    ValueError
        If the last axis of ``normals`` is not 3.

    References
    ----------
    Wang et al. 2009, Appendix (Eq. 25).
    """
    n = _as_normals(normals)
    x, y, z = n[..., 0], n[..., 1], n[..., 2]
    J = np.zeros(n.shape[:-1] + (9, 3), dtype=np.float64)
    k1 = SH_KERNEL[1] * _Y1
    k20 = SH_KERNEL[4] * _Y2_0
    k21 = SH_KERNEL[5] * _Y2_1
    k22 = SH_KERNEL[8] * _Y2_2
    J[..., 1, 2] = k1
    J[..., 2, 1] = k1
    J[..., 3, 0] = k1
    J[..., 4, 2] = 6.0 * k20 * z
    J[..., 5, 1] = k21 * z
    J[..., 5, 2] = k21 * y
    J[..., 6, 0] = k21 * z
    J[..., 6, 2] = k21 * x
    J[..., 7, 0] = k21 * y
    J[..., 7, 1] = k21 * x
    J[..., 8, 0] = 2.0 * k22 * x
    J[..., 8, 1] = -2.0 * k22 * y
    return J


def irradiance(normals, coeffs) -> np.ndarray:
    """Irradiance ``E(n) = sum_i h_i(n) l_i`` (Eq. 4).

    Parameters
    ----------
    normals : array_like, shape (..., 3)
        Unit camera-space normals.
    coeffs : array_like, shape (9,) or (9, C)
        Lighting coefficients in the paper's order, one column per colour channel.

    Returns
    -------
    numpy.ndarray, shape (...) or (..., C)
        ``normals.shape[:-1]`` for coefficients (9,), ``normals.shape[:-1] + (C,)`` for (9, C).

    Raises
    ------
    ValueError
        If ``normals`` is not (..., 3) or ``coeffs`` not (9,) or (9, C).

    References
    ----------
    Wang et al. 2009, Eq. 4.
    """
    c, flat = _as_coeffs(coeffs)
    E = sh_basis(normals) @ c
    return E[..., 0] if flat else E


def _channels(value, name: str) -> np.ndarray:
    v = np.atleast_1d(np.asarray(value, dtype=np.float64))
    if v.ndim != 1 or v.size == 0:
        raise ValueError(f"{name} must be a number or a sequence of per-channel numbers")
    return v


def lighting_from_direction(direction, color=(1.0, 1.0, 1.0), intensity: float = 1.0,
                            ambient=0.0) -> np.ndarray:
    """Lighting coefficients of a distant directional light plus a uniform ambient term.

    Their irradiance approximates ``intensity * color * max(n . w, 0) + ambient`` with ``w`` the unit
    vector toward the light, to within ``intensity * color *`` :data:`CLAMPED_COSINE_MAX_ERROR` (the
    9-term truncation; the ambient term is exact).

    Parameters
    ----------
    direction : array_like, shape (3,)
        Toward the light, camera space (x right, y up, z toward the viewer); normalised here.
    color : float or sequence of float, optional
        Per-channel colour of the light (default white, three channels).
    intensity : float, optional
        Irradiance of the light on a surface facing it.
    ambient : float or sequence of float, optional
        Uniform irradiance added, per channel.

    Returns
    -------
    numpy.ndarray, shape (9, C)
        C is the longer of ``color`` and ``ambient``.

    Raises
    ------
    ValueError
        For a direction that is not three finite numbers or is zero, or ``color`` and ``ambient`` of
        different channel counts.
    """
    w = np.asarray(direction, dtype=np.float64).reshape(-1)
    if w.shape != (3,) or not np.all(np.isfinite(w)):
        raise ValueError("direction must be three finite numbers (x, y, z)")
    norm = np.linalg.norm(w)
    if norm == 0.0:
        raise ValueError("direction must not be the zero vector")
    w = w / norm
    col = _channels(color, "color")
    amb = _channels(ambient, "ambient")
    C = max(col.size, amb.size)
    if col.size not in (1, C) or amb.size not in (1, C):
        raise ValueError("color and ambient must have the same number of channels")
    col = np.broadcast_to(col, (C,))
    amb = np.broadcast_to(amb, (C,))
    # A directional light has radiance SH coefficients L = Y(w); convert to the paper's l.
    l_dir = RADIANCE_TO_LIGHTING * real_sh(w)
    out = l_dir[:, None] * (float(intensity) * col)[None, :]
    out = out + ambient_lighting(amb)
    return out


def ambient_lighting(ambient) -> np.ndarray:
    """Coefficients of a uniform irradiance ``ambient`` (only ``l_1 = ambient / h_1`` is set).

    Parameters
    ----------
    ambient : float or sequence of float
        Irradiance per channel.

    Returns
    -------
    numpy.ndarray, shape (9, C)
        C = the number of values in ``ambient``.
    """
    amb = _channels(ambient, "ambient")
    out = np.zeros((9, amb.size), dtype=np.float64)
    out[0] = amb / _Y0
    return out


# Fixed, well-spread directions used to fit the per-band rotation matrices (any >= 5 generic ones work).
_FIT_DIRS = np.array([[np.cos(p) * np.sin(t), np.sin(p) * np.sin(t), np.cos(t)]
                      for t in np.linspace(0.3, 2.8, 5) for p in np.linspace(0.0, 5.5, 5)])


def sh_rotation(R) -> np.ndarray:
    """The 9 x 9 block-diagonal matrix ``D`` with ``H(R n) = D H(n)`` for every normal ``n``.

    ``D`` acts on the basis values of a rotated surface (e.g. the SH basis images ``b = rho H(n)`` of a
    posed model: ``b(R n) = D b(n)``) and, on lighting, turns the environment: ``D @ l`` lights ``n``
    as ``l`` lights ``R^T n`` (:func:`rotate_lighting`). Each band (0, 1, 2) is rotated on its own --
    band 0 is invariant and a band's span is closed under rotation, so the per-band matrices (fitted
    exactly on fixed sample directions) are exact, and orthogonal.

    Parameters
    ----------
    R : array_like, shape (3, 3)
        A rotation matrix (orthogonal, determinant +1).

    Returns
    -------
    numpy.ndarray, shape (9, 9)
        Block-diagonal (1, 3 and 5 rows per band), orthogonal.

    Raises
    ------
    ValueError
        If ``R`` is not a 3 x 3 rotation.
    """
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise ValueError("R must be a 3 x 3 rotation matrix")
    H = sh_basis(_FIT_DIRS)             # H(n_k)
    Hr = sh_basis(_FIT_DIRS @ R.T)      # H(R n_k)
    D = np.zeros((9, 9))
    D[0, 0] = 1.0
    for band in (slice(1, 4), slice(4, 9)):
        # Hr_b = H_b @ X  =>  H_b(R n) = X^T H_b(n)
        X, *_ = np.linalg.lstsq(H[:, band], Hr[:, band], rcond=None)
        D[band, band] = X.T
    return D


def rotate_lighting(coeffs, R) -> np.ndarray:
    """Rotate lighting coefficients by the 3 x 3 rotation ``R``: the environment turned by ``R``.

    The result ``l'`` satisfies ``E(n; l') = E(R^T n; l)`` for every normal ``n``: light arriving from
    ``w`` now arrives from ``R w``. Exact (see :func:`sh_rotation`).

    Parameters
    ----------
    coeffs : array_like, shape (9,) or (9, C)
        Lighting coefficients.
    R : array_like, shape (3, 3)
        Rotation matrix.

    Returns
    -------
    numpy.ndarray, shape (9,) or (9, C)
        The shape of ``coeffs``.

    Raises
    ------
    ValueError
        For coefficients of another shape, or an ``R`` that is not a rotation.
    """
    c, flat = _as_coeffs(coeffs)
    out = sh_rotation(R) @ c
    return out[:, 0] if flat else out
