"""Numpy reference of the interactive renderer (:mod:`relight_app.render.renderer` mirrors it in GLSL).

Two relighting modes on full-size per-pixel maps (:class:`RenderMaps`):

* ``mode="ratio"`` -- the SHBMM ratio image of Eq. 16 with the fitted per-pixel SH basis ``b``
  (9 values a pixel): ``I (max(b . l_t, 0) + eps) / (max(b . l_s, 0) + eps)``, exactly as
  :func:`solver.decompose.relight`; with ``detail=False`` the SHBMM rendering ``b . l_t`` (Eq. 10).
* ``mode="eq22"`` -- Eq. 22 of Sec. 7.1, ``rho * sum_i h_i(n) l'_i``, optionally times the Gaussian
  ratio image ``I / G(I)`` (``detail=True``) that puts the photo's fine texture back.

Lighting: the target ``l_t`` (9,), (9, 1) or (9, 3) is turned into per-channel coefficients by
:func:`target_lighting` as in :func:`solver.decompose.relight`: one column lights every channel alike,
three columns on a gray photo use their luminance; the ratio mode then multiplies by the face's
``chroma``. Eq. 22 does not, because the albedo of :func:`solver.decompose.decompose` already carries
the face's colour (``albedo = rho * chroma``).

Compositing: ``original + m (face - original)`` clipped to [0, 1], with ``m`` the *effective* mask: the
feathered mask where the normal is finite and non-zero, 0 elsewhere (:func:`sanitize`). Where ``m`` is
0 the output is the photo exactly (never black or NaN). Non-finite inputs are replaced by 0 first.

Gaussian detail: a separable, normalised Gaussian (two 1-D passes, clamp-to-edge sampling) of
radius ``r`` and width ``sigma`` from :func:`detail_kernel`; ``ratio = clip((I + e) / (G + e), 0, 4)`` with
``e`` = :data:`DETAIL_EPS` = 15/255, the shadow threshold of Algorithms 1-2: in regions darker than the
threshold (cast shadows) the ratio tends to 1 instead of amplifying the sensor noise there.

All images are H x W x 3 float32 here: a gray photo is replicated into three equal channels (its
lighting too), so the output of :func:`render` is always H x W x 3.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .sh import sh_basis

__all__ = ["RenderMaps", "MODES", "VIEWS", "DETAIL_EPS", "DETAIL_MAX", "MAX_RADIUS", "LUMINANCE",
           "maps_from_decomposition", "sanitize", "target_lighting", "detail_kernel", "gaussian_kernel",
           "gaussian_blur", "gaussian_detail", "relight_eq22", "composite", "split_column",
           "sample_index", "display", "render"]

MODES = ("ratio", "eq22")
VIEWS = ("relit", "original", "split", "albedo", "normals", "shading", "mask")
#: Guard of the Gaussian ratio image ``(I + eps) / (G + eps)`` for dark pixels: the shadow threshold
#: (15 on the 0-255 scale) below which Eq. 20 gives pixels no weight.
DETAIL_EPS = 15.0 / 255.0
#: Upper clamp of the Gaussian ratio image.
DETAIL_MAX = 4.0
#: Largest Gaussian kernel radius (the GL shader's weight array has MAX_RADIUS + 1 entries).
MAX_RADIUS = 32
LUMINANCE = np.array([0.2126, 0.7152, 0.0722])


@dataclass
class RenderMaps:
    """Full-size maps a frame is rendered from (all float32, H x W x ...).

    image H x W x 3 (gray replicated), albedo H x W x 3, normals H x W x 3 camera space (0 outside the
    face), b H x W x 9 (SH basis values of the fitted model, 0 outside), mask H x W (feathered, in
    [0, 1]), source_lighting (9, 3) the photo's raw per-channel lighting, eps (3,) the ratio's guard,
    chroma (3,) the face's colour (multiplies a target lighting in the ratio mode), gray whether the
    photo has one channel, face_width the face's width in pixels (sizes the Gaussian of the detail),
    mode the relighting mode that matches the decomposition (``"ratio"`` for SHBMM, ``"eq22"`` for MRF:
    what :func:`solver.decompose.relight` computes; pass ``mode=maps.mode`` to render the same pixels).
    """

    image: np.ndarray
    albedo: np.ndarray
    normals: np.ndarray
    b: np.ndarray
    mask: np.ndarray
    source_lighting: np.ndarray
    eps: np.ndarray
    chroma: np.ndarray
    gray: bool = False
    face_width: float | None = None
    mode: str = "ratio"

    @property
    def shape(self) -> tuple[int, int]:
        return int(self.image.shape[0]), int(self.image.shape[1])


def _rgb(a) -> np.ndarray:
    a = np.asarray(a, dtype=np.float32)
    if a.ndim == 2:
        a = a[..., None]
    if a.shape[2] == 1:
        a = np.repeat(a, 3, axis=2)
    return np.ascontiguousarray(a[..., :3])


def _per_channel(v, n: int = 3) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64).reshape(-1)
    return np.repeat(v, n) if v.size == 1 else v


def maps_from_decomposition(d) -> RenderMaps:
    """The :class:`RenderMaps` of a :class:`solver.decompose.Decomposition`."""
    from .decompose import _shading_floor

    H, W = d.image.shape[:2]
    C = d.channels
    b = np.zeros((H * W, 9), dtype=np.float32)
    b[d.face_index] = d.shb
    cov = np.zeros(H * W, dtype=bool)
    cov[d.face_index] = True
    cov = cov.reshape(H, W)
    mask = np.where(cov, d.mask, 0.0).astype(np.float32)
    src = np.asarray(d.raw_lighting, dtype=np.float64)
    eps = _shading_floor(d.shading(), 0.02)[0]
    chroma = np.asarray(d.chroma, dtype=np.float64)
    if C == 1:
        src, eps, chroma = np.repeat(src, 3, axis=1), np.repeat(eps, 3), np.repeat(chroma, 3)
    cols = np.flatnonzero(cov.any(axis=0))
    fw = float(cols[-1] - cols[0] + 1) if cols.size else None
    return RenderMaps(image=_rgb(d.image), albedo=_rgb(d.albedo), normals=_rgb(d.normals),
                      b=b.reshape(H, W, 9), mask=mask, source_lighting=src, eps=eps, chroma=chroma,
                      gray=(C == 1), face_width=fw, mode="eq22" if d.method == "mrf" else "ratio")


def sanitize(maps: RenderMaps) -> RenderMaps:
    """Maps with non-finite values set to 0 and the mask set to 0 where the normal is unusable.

    The result's ``mask`` is the effective mask of the compositing (also what the GL renderer uploads).
    """
    def clean(a, n):
        a = np.asarray(a, dtype=np.float32)
        if a.ndim == 2:
            a = a[..., None]
        if a.shape[2] < n:
            a = np.repeat(a, n, axis=2) if a.shape[2] == 1 else a
        return np.ascontiguousarray(np.where(np.isfinite(a), a, 0.0).astype(np.float32))

    n_raw = np.asarray(maps.normals, dtype=np.float32)
    ok = np.all(np.isfinite(n_raw), axis=-1) & (np.sum(np.where(np.isfinite(n_raw), n_raw, 0) ** 2, -1) > 0)
    b_raw = np.asarray(maps.b, dtype=np.float32)
    ok &= np.all(np.isfinite(b_raw), axis=-1)
    m = np.asarray(maps.mask, dtype=np.float32)
    m = np.where(ok & np.isfinite(m), np.clip(m, 0.0, 1.0), 0.0).astype(np.float32)
    return replace(maps, image=clean(_rgb(maps.image), 3),
                   albedo=clean(_rgb(maps.albedo), 3), normals=clean(n_raw, 3), b=clean(b_raw, 9), mask=m,
                   source_lighting=np.asarray(maps.source_lighting, dtype=np.float64).reshape(9, -1),
                   eps=_per_channel(maps.eps), chroma=_per_channel(maps.chroma))


def target_lighting(maps: RenderMaps, lighting, mode: str = "ratio") -> np.ndarray:
    """Per-channel target coefficients (9, 3) as :func:`solver.decompose.relight` applies them."""
    L = np.asarray(lighting, dtype=np.float64)
    if L.ndim == 1:
        L = L[:, None]
    if L.ndim != 2 or L.shape[0] != 9 or L.shape[1] not in (1, 3) or not np.all(np.isfinite(L)):
        raise ValueError(f"lighting must be finite with shape (9,), (9, 1) or (9, 3), got {np.shape(lighting)}")
    if L.shape[1] == 3 and maps.gray:
        L = L @ LUMINANCE[:, None]
    if L.shape[1] == 1:
        L = np.repeat(L, 3, axis=1)
    if mode == "ratio":
        L = L * _per_channel(maps.chroma)[None, :]
    return L


def detail_kernel(face_width_px: float | None) -> tuple[float, int]:
    """``(sigma, radius)`` of the detail Gaussian for a face ``face_width_px`` pixels wide.

    The paper uses 11 x 11, sigma = 2 for a 640 x 480 photo, whose face is about 300 px wide; the
    kernel scales with the face: ``sigma = 2 * face_width / 300`` (at least 0.5), ``radius =
    ceil(2.5 sigma)`` (5 at sigma = 2, i.e. 11 x 11), at most :data:`MAX_RADIUS`. Unknown width: sigma 2.
    """
    if face_width_px is None or not np.isfinite(face_width_px) or face_width_px <= 0:
        sigma = 2.0
    else:
        sigma = max(0.5, 2.0 * float(face_width_px) / 300.0)
    radius = int(np.ceil(2.5 * sigma))
    if radius > MAX_RADIUS:
        radius = MAX_RADIUS
        sigma = radius / 2.5
    return float(sigma), radius


def gaussian_kernel(sigma: float, radius: int) -> np.ndarray:
    """Normalised 1-D Gaussian weights for offsets 0 ... radius (float32; symmetric kernel)."""
    k = np.arange(radius + 1, dtype=np.float64)
    w = np.exp(-0.5 * (k / sigma) ** 2)
    w /= w[0] + 2.0 * w[1:].sum()
    return w.astype(np.float32)


def gaussian_blur(image, sigma: float, radius: int) -> np.ndarray:
    """Separable Gaussian blur (rows then columns), clamp-to-edge; float32, input's shape."""
    a = np.asarray(image, dtype=np.float32)
    w = gaussian_kernel(sigma, radius)

    def one_pass(x, axis):
        n = x.shape[axis]
        idx = np.arange(n)
        out = w[0] * x
        for k in range(1, radius + 1):
            lo = np.take(x, np.clip(idx - k, 0, n - 1), axis=axis)
            hi = np.take(x, np.clip(idx + k, 0, n - 1), axis=axis)
            out = out + w[k] * (lo + hi)
        return out

    return one_pass(one_pass(a, 1), 0).astype(np.float32)


def gaussian_detail(image, sigma: float, radius: int) -> np.ndarray:
    """The ratio image ``I / G(I)`` of Sec. 7.1: ``clip((I + eps) / (G + eps), 0, DETAIL_MAX)``."""
    I = np.asarray(image, dtype=np.float32)
    G = gaussian_blur(I, sigma, radius)
    return np.clip((I + DETAIL_EPS) / (G + DETAIL_EPS), 0.0, DETAIL_MAX).astype(np.float32)


def relight_eq22(albedo, normals, lighting) -> np.ndarray:
    """Eq. 22: ``rho * sum_i h_i(n) l'_i`` per channel; lighting (9, C), albedo H x W x C."""
    L = np.asarray(lighting, dtype=np.float64)
    if L.ndim == 1:
        L = L[:, None]
    E = sh_basis(np.asarray(normals, dtype=np.float64)) @ L
    return (np.asarray(albedo, dtype=np.float64) * E).astype(np.float32)


def composite(original, face, mask) -> np.ndarray:
    """``original + mask (face - original)`` clipped to [0, 1]; the original where mask <= 0 or face is not finite."""
    o = np.asarray(original, dtype=np.float32)
    f = np.asarray(face, dtype=np.float32)
    m = np.asarray(mask, dtype=np.float32)
    if m.ndim == o.ndim - 1:
        m = m[..., None]
    use = (m > 0) & np.isfinite(f)
    blended = np.clip(o + m * (np.where(use, f, o) - o), 0.0, 1.0)
    return np.where(use, blended, o).astype(np.float32)


def split_column(split: float, width: int) -> int:
    """Columns ``< split_column`` show the original photo in the split view (the rest the relit one)."""
    return int(np.clip(np.floor(float(split) * width + 0.5), 0, width))


def sample_index(n_out: int, n_in: int) -> np.ndarray:
    """Nearest source index of each output pixel centre: ``((2 i + 1) n_in) // (2 n_out)`` (exact integers)."""
    i = np.arange(n_out, dtype=np.int64)
    return ((2 * i + 1) * n_in) // (2 * n_out)


def display(rgb, exposure: float = 0.0, gamma: float = 1.0) -> np.ndarray:
    """Display transfer: ``clip(v * 2**exposure, 0, 1) ** (1 / gamma)`` (identity at the defaults)."""
    v = np.asarray(rgb, dtype=np.float32)
    if exposure != 0.0:
        v = np.clip(v * np.float32(2.0 ** exposure), 0.0, 1.0)
    if gamma != 1.0:
        v = np.where(v > 0, np.power(np.maximum(v, 1e-30), 1.0 / gamma), 0.0)
    return v.astype(np.float32)


def _check(mode, view):
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    if view not in VIEWS:
        raise ValueError(f"view must be one of {VIEWS}, got {view!r}")


def render(maps: RenderMaps, lighting, *, mode: str = "ratio", detail: bool = True, view: str = "relit",
           split: float = 0.5, exposure: float = 0.0, gamma: float = 1.0, size=None,
           _detail_ratio=None) -> np.ndarray:
    """One frame, H x W x 3 float32 (or ``size = (width, height)``, nearest-sampled).

    ``view``: ``relit`` (the composited relighting), ``original`` (the photo), ``split`` (columns left of
    :func:`split_column` the photo, the rest relit), ``albedo``, ``normals`` (``n / 2 + 1/2``) and
    ``shading`` (``b . l_t`` in the ratio mode, ``E(n; l_t)`` in eq22), composited into the photo through
    the mask like the relit face, and ``mask`` (the effective mask, gray). ``exposure``/``gamma``:
    :func:`display`, for every view.
    """
    _check(mode, view)
    mp = sanitize(maps)
    I, m = mp.image, mp.mask
    L = target_lighting(mp, lighting, mode)
    if view == "original":
        out = I
    elif view == "mask":
        out = np.repeat(m[..., None], 3, axis=2)
    elif view == "albedo":
        out = composite(I, mp.albedo, m)
    elif view == "normals":
        out = composite(I, mp.normals * 0.5 + 0.5, m)
    else:
        if mode == "ratio":
            target = mp.b.astype(np.float32) @ L          # float64, as in solver.decompose.relight
            if view == "shading" or not detail:
                face = target
            else:
                source = mp.b @ mp.source_lighting
                eps = mp.eps[None, None, :]
                face = I * (np.maximum(target, 0.0) + eps) / (np.maximum(source, 0.0) + eps)
        else:
            E = sh_basis(mp.normals.astype(np.float64)) @ L
            if view == "shading":
                face = E
            else:
                face = mp.albedo * E
                if detail:
                    if _detail_ratio is None:
                        _detail_ratio = gaussian_detail(I, *detail_kernel(mp.face_width))
                    face = face * _detail_ratio
        relit = composite(I, face.astype(np.float32), m)
        if view == "split":
            s = split_column(split, I.shape[1] if size is None else int(size[0]))
            if size is None:
                out = relit.copy()
                out[:, :s] = I[:, :s]
            else:
                out = relit
        else:
            out = relit
    if size is not None:
        w, h = int(size[0]), int(size[1])
        rows, cols = sample_index(h, I.shape[0]), sample_index(w, I.shape[1])
        src = out
        out = src[rows][:, cols]
        if view == "split":
            s = split_column(split, w)
            out[:, :s] = I[rows][:, cols][:, :s]
    return display(out, exposure, gamma)
