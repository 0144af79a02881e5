"""Synthetic faces with known ground truth, and the damage the MRF refinement is meant to survive.

:func:`render_face` poses the face model into a photo and renders it with the image model of the MRF
energy (Eq. 20, 22): at every covered pixel ``(u, v)``

    I(u, v) = clip( rho(u, v) * sum_i h_i(n(u, v)) l_i , 0, 1 )

with ``h_i`` the SH basis of Eq. 5 (:func:`solver.sh.sh_basis`), ``rho`` an albedo on the model's
texels (a row of ``model.exemplar_albedo``, i.e. one real Yale B subject, or any per-texel array) on the
skin and a flat albedo on the other parts, ``n`` the normals of the model's normal PCA (Eq. 19, ``mean +
lambda . components``, normalised per pixel) rotated by the pose into camera space on the skin and the
posed mesh's normals elsewhere, and ``l`` a known lighting (9, C). The model's ICT mesh (identity and
expression weights) is posed by a weak-perspective :class:`solver.fit.Pose` and rasterized exactly as
:func:`solver.decompose.decompose` does; albedo and normals are sampled bilinearly at each photo pixel's
texel coordinates (the normals renormalised), and the formula is evaluated on those per-pixel values, so
the returned maps ARE the truth of the image: ``image == clip(albedo * sh_basis(normals) @ lighting)`` on
the coverage, ``background`` elsewhere. The 68 landmarks are what a perfect detector marks
(:func:`solver.fit.rendered_landmarks`).

Damage (each takes an image and its landmarks, returns ``(damaged image, mask)``; the input is not
modified). ``mask`` (H x W bool) is the damaged area proper, where the damage is complete; the soft
edges of a shadow or highlight lie OUTSIDE the mask (use ``damaged != image`` for every changed pixel):

* :func:`cast_shadow` -- a smooth-edged region multiplied by ``factor`` (default 0.04, so every pixel
  of the mask is below 15/255, the paper's shadow threshold); the strip beside the nose of a side
  light (``region="nose"``) or an elliptical blob;
* :func:`saturate` -- an elliptical patch with ``boost`` added and the result clipped to 1 (a specular
  highlight or an over-exposed cheek, Fig. 11; every pixel of the mask is 1, above 240/255);
* :func:`occlude` -- a rectangle painted with a flat or textured value not explained by the face
  model. The default is a mid-gray texture (values kept inside [20, 235] / 255), so the 15 / 240
  thresholds of Algorithm 2's segmentation do NOT flag it; ``value=0, texture=0`` is a black
  occluder, which they do.

:func:`evaluate` scores a decomposition against the truth inside and outside a damaged area (albedo
RMSE after the one least-squares gain per channel that the albedo / lighting scale ambiguity leaves
free, normal angular error, lighting error).

Everything here is numpy only; sizes default to fractions of the inter-ocular distance (outer eye
corners, landmarks 36 and 45), so the damage scales with the face.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import binary_erosion, generate_binary_structure

from .decompose import face_region
from .errors import RelightError
from .fit import Pose, rendered_landmarks
from .landmarks import as_landmarks
from .lighting import SATURATION_LEVEL, SHADOW_LEVEL, as_lighting  # the paper's 15/255 and 240/255
from .model import load_model
from .raster import CanonicalSampler
from .sh import lighting_from_direction, sh_basis

__all__ = ["SyntheticFace", "render_face", "default_pose", "default_lighting", "cast_shadow", "saturate",
           "occlude", "albedo_scale", "evaluate", "SHADOW_LEVEL", "SATURATION_LEVEL"]



@dataclass
class SyntheticFace:
    """A rendered face and its ground truth, all in the photo's pixel frame.

    Made by :func:`render_face`: ``image == clip(albedo * sh_basis(normals) @ lighting, 0, 1)`` on the
    coverage.

    Attributes
    ----------
    image : (H, W) or (H, W, C) float32
        The rendered photo in [0, 1] (one channel: H x W).
    albedo : same shape as image, float32
        rho, 0 outside the face.
    normals : (H, W, 3) float32
        Camera-space unit normals (0 outside).
    coverage : (H, W) bool
        The pixels the posed face covers.
    landmarks : (68, 2) float
        What a perfect detector marks (:func:`solver.fit.rendered_landmarks`).
    lighting : (9, C) float
        The lighting rendered with.
    shading : (H, W) or (H, W, C) float32
        The unclipped ``sum_i h_i(n) l_i`` (0 outside).
    pose : solver.fit.Pose
        The pose of the mesh.
    identity : (K,) float
        The mesh's identity weights.
    expression : (53,) float
        The mesh's expression weights.
    skin : (H, W) bool
        The covered pixels of the face's skin (where the model's albedo and normals were rendered; the eyes,
        eyebrows, lips and the inner mouth are the rest of ``coverage``).
    exemplar : str or None
        The model subject whose albedo was used (None for a given array).
    """

    image: np.ndarray
    albedo: np.ndarray
    normals: np.ndarray
    coverage: np.ndarray
    landmarks: np.ndarray
    lighting: np.ndarray
    shading: np.ndarray
    pose: Pose
    identity: np.ndarray
    expression: np.ndarray
    skin: np.ndarray
    exemplar: str | None = None

    @property
    def channels(self) -> int:
        """int: the image's channels C (1 for an H x W image)."""
        return 1 if self.image.ndim == 2 else self.image.shape[2]


def _face_width(model) -> float:
    """The outer jaw-landmark span (landmarks 0 and 16) of the model's mean face (model units): the face
    width of :func:`default_pose`'s ``face_fraction``."""
    t = np.asarray(model.template, dtype=np.float64)
    return float(np.linalg.norm(t[0] - t[16]))


def default_pose(model, shape=(400, 360), *, face_fraction: float = 0.55, pitch: float = 0.0,
                 yaw: float = 0.0, roll: float = 0.0) -> Pose:
    """A pose centring the model's mean landmarks in an image of ``shape``.

    Parameters
    ----------
    model : solver.model.FaceModel
        The face model (its mean landmarks, ``model.template``).
    shape : tuple of int, optional
        ``(H, W)`` of the image (default (400, 360)).
    face_fraction : float, optional
        The face's width (jaw landmarks 0 to 16) as a fraction of W (default 0.55).
    pitch, yaw, roll : float, optional
        The pose's angles in degrees (default 0: frontal).

    Returns
    -------
    solver.fit.Pose
    """
    H, W = int(shape[0]), int(shape[1])
    scale = face_fraction * W / _face_width(model)
    centre = np.asarray(model.template, dtype=np.float64).mean(axis=0) * scale       # frontal: template x, -y
    return Pose(float(scale), float(pitch), float(yaw), float(roll),
                (float((W - 1) / 2.0 - centre[0]), float((H - 1) / 2.0 - centre[1])))


def default_lighting(channels: int = 1) -> np.ndarray:
    """A key light from the upper right front plus ambient: faces well exposed.

    Parameters
    ----------
    channels : int, optional
        Columns of the result (default 1).

    Returns
    -------
    (9, channels) float64
        SH lighting in the paper's convention (:func:`solver.sh.lighting_from_direction`, direction
        (0.35, 0.25, 0.9), intensity 0.75, ambient 0.25).
    """
    return lighting_from_direction([0.35, 0.25, 0.9], color=(1.0,) * channels, intensity=0.75,
                                   ambient=0.25)


def render_face(model=None, *, albedo=0, normal_coeffs=None, lighting=None, pose=None, identity=None,
                expression=None, shape=(400, 360), background=0.35, part_albedo: float = 0.6) -> SyntheticFace:
    """Render a face of the model with known albedo, normals and lighting (Eq. 20/22's image model).

    The mesh is posed and rasterized exactly as :func:`solver.decompose.decompose` does
    (:func:`solver.decompose.face_region`). On the skin the albedo and the normal PCA (rotated into camera
    space) are sampled bilinearly at each pixel's texel coordinates (the normals renormalised); the other
    parts take ``part_albedo`` and the mesh's normals. The result has one channel per lighting column (or
    per albedo column); a one-channel result is H x W.

    Parameters
    ----------
    model : solver.model.FaceModel, optional
        Default: the shipped model.
    albedo : int or array_like, optional
        An exemplar index into ``model.exemplar_albedo`` (a real subject; default 0), or per-texel albedo
        (N,) or (N, C).
    normal_coeffs : array_like, optional
        lambda of the normal PCA (Eq. 19), up to ``K`` values (default: the mean normals).
    lighting : (9,) or (9, C) array_like, optional
        SH lighting in the paper's convention (default :func:`default_lighting`).
    pose : solver.fit.Pose, optional
        Default :func:`default_pose`.
    identity : array_like, optional
        ICT identity weights (up to K) of the mesh (default: the neutral mean face).
    expression : array_like or dict, optional
        Expression weights (53, or a ``{name: weight}`` dict) of the mesh (default: neutral).
    shape : tuple of int, optional
        ``(H, W)`` of the image (default (400, 360)).
    background : float, sequence of float or array_like, optional
        A gray level, per-channel levels, or an H x W (x C) image for the pixels off the face (default 0.35).
    part_albedo : float, optional
        The flat albedo of the parts without a statistical one (eyes, eyebrows, lips, the inner mouth and
        teeth), shaded on the posed mesh's normals (default 0.6).

    Returns
    -------
    SyntheticFace
        The image and its truth.

    Raises
    ------
    solver.errors.RelightError
        For an exemplar index out of range, an albedo, lighting or background of the wrong shape, more
        normal coefficients or identity weights than the model has, an unknown expression name, or a pose
        whose face covers no pixel.
    solver.errors.LightingError
        For invalid lighting coefficients.

    References
    ----------
    Wang et al. 2009, Eq. 5, Eq. 19, Eq. 20 and Eq. 22.
    """
    if model is None:
        model = load_model()
    H, W = int(shape[0]), int(shape[1])
    N = model.n_pixels
    exemplar = None
    if np.ndim(albedo) == 0:
        k = int(albedo)
        M = model.exemplar_albedo.shape[0]
        if not -M <= k < M:
            raise RelightError(f"exemplar index {k} out of range: the model has {M} exemplars")
        rho = model.exemplar_albedo[k].astype(np.float64)
        subjects = model.subjects
        exemplar = subjects[k] if len(subjects) == M else str(k % M)
    else:
        rho = np.asarray(albedo, dtype=np.float64)
        if rho.shape[0] != N or rho.ndim not in (1, 2):
            raise RelightError(f"albedo must have shape ({N},) or ({N}, C), got {rho.shape}")
    rho = rho.reshape(N, -1)
    L = default_lighting(rho.shape[1]) if lighting is None else as_lighting(lighting)
    C = max(L.shape[1], rho.shape[1])
    if {L.shape[1], rho.shape[1]} - {1, C}:
        raise RelightError(f"lighting has {L.shape[1]} channels but the albedo has {rho.shape[1]}")
    L = np.broadcast_to(L, (9, C))
    rho = np.broadcast_to(rho, (N, C))

    nrm = model.normals.mean.copy()
    if normal_coeffs is not None:
        lam = np.asarray(normal_coeffs, dtype=np.float64).ravel()
        K = model.normals.components.shape[0]
        if lam.size > K:
            raise RelightError(f"{lam.size} normal coefficients given, the model has {K} components")
        nrm = nrm + lam @ model.normals.components[:lam.size]
    nrm = nrm.reshape(N, 3)
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)

    mesh = model.ict_mesh()
    ident = np.zeros(0) if identity is None else np.asarray(identity, dtype=np.float64).ravel()
    if ident.size > model.n_identity:
        raise RelightError(f"{ident.size} identity weights given, the model has {model.n_identity} modes")
    expr = np.zeros(len(mesh.expression_names))
    if isinstance(expression, dict):
        for name, wgt in expression.items():
            if name not in mesh.expression_names:
                raise RelightError(f"unknown expression {name!r}")
            expr[mesh.expression_names.index(name)] = float(wgt)
    elif expression is not None:
        expr[:] = np.asarray(expression, dtype=np.float64).ravel()
    if pose is None:
        pose = default_pose(model, (H, W))
    region = face_region(model, pose, mesh.vertices(ident, expr), (H, W))
    fi = region.face_index
    if fi.size == 0:
        raise RelightError("the posed face does not cover any pixel of the image")
    skin = region.skin
    samp = CanonicalSampler(model, region.uv[skin])
    n_px = region.mesh_normals.copy()                                  # camera-space normals (n, 3)
    n_skin = samp(nrm @ pose.rotation.T)
    n_px[skin] = n_skin / np.maximum(np.linalg.norm(n_skin, axis=1, keepdims=True), 1e-12)
    rho_px = np.full((fi.size, C), float(part_albedo))                 # (n, C)
    rho_px[skin] = samp(rho)
    shading_px = sh_basis(n_px) @ L                                    # sum_i h_i(n) l_i, (n, C)

    img = _background(background, H, W, C).reshape(-1, C)
    img[fi] = np.clip(rho_px * shading_px, 0.0, 1.0)
    alb = np.zeros((H * W, C), np.float32)
    alb[fi] = rho_px
    sh = np.zeros((H * W, C), np.float32)
    sh[fi] = shading_px
    normals = np.zeros((H * W, 3), np.float32)
    normals[fi] = n_px
    skin_map = np.zeros(H * W, bool)
    skin_map[fi[skin]] = True
    lm = rendered_landmarks(mesh, pose, ident, expr)

    def _shape(a):
        a = a.reshape(H, W, C)
        return a[..., 0] if C == 1 else a

    return SyntheticFace(image=_shape(img.astype(np.float32)), albedo=_shape(alb),
                         normals=normals.reshape(H, W, 3), coverage=region.coverage.copy(), landmarks=lm,
                         lighting=np.array(L), shading=_shape(sh), pose=pose, identity=ident, expression=expr,
                         skin=skin_map.reshape(H, W), exemplar=exemplar)


def _background(background, H, W, C) -> np.ndarray:
    b = np.asarray(background, dtype=np.float32)
    if b.ndim <= 1:
        out = np.empty((H, W, C), np.float32)
        out[...] = np.broadcast_to(b.reshape(-1), (C,))
        return out
    if b.shape[:2] != (H, W):
        raise RelightError(f"background image must be {H} x {W}, got {b.shape[:2]}")
    return np.broadcast_to(b.reshape(H, W, -1), (H, W, C)).astype(np.float32).copy()


# ----------------------------------------------------------------------------------------------------------
# damage

def _iod(landmarks) -> float:
    lm = as_landmarks(landmarks)
    return float(np.linalg.norm(lm[36] - lm[45]))


def _grid(image):
    H, W = np.shape(image)[:2]
    yy, xx = np.mgrid[:H, :W].astype(np.float64)
    return xx, yy


def _soft(outside_distance, softness):
    """1 where the (signed) distance outside a region is <= 0, falling smoothly to 0 at ``softness``."""
    if softness <= 0:
        return (outside_distance <= 0).astype(np.float64)
    t = np.clip(1.0 - outside_distance / softness, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _ellipse_distance(xx, yy, centre, radii):
    """Approximate distance outside an axis-aligned ellipse (negative inside), in pixels."""
    cx, cy = centre
    rx, ry = radii
    r = np.sqrt(((xx - cx) / rx) ** 2 + ((yy - cy) / ry) ** 2)
    return (r - 1.0) * min(rx, ry)


def _cheek(lm, side: int) -> np.ndarray:
    """The cheek on ``side`` (-1 image left, +1 right): the mean of the outer eye corner, the mouth
    corner and the nostril on that side (landmarks 36, 48, 31 or 45, 54, 35)."""
    return lm[[36, 48, 31]].mean(0) if side < 0 else lm[[45, 54, 35]].mean(0)


def _per_channel(weight, image):
    return weight if np.ndim(image) == 2 else weight[..., None]


def shadow_region(landmarks, shape, *, region: str = "nose", side: int = 1, width: float = 0.45,
                  centre=None, radii=None, softness: float = 0.06):
    """Weight of :func:`cast_shadow`'s region: 1 inside it, a smooth edge outside.

    Parameters
    ----------
    landmarks : (68, 2) array_like
        The face's landmarks.
    shape : tuple of int
        The image's shape (its first two entries, H and W, are used).
    region, side, width, centre, radii, softness
        As for :func:`cast_shadow`.

    Returns
    -------
    (H, W) float64
        The weight, in [0, 1].

    Raises
    ------
    solver.errors.RelightError
        For an unknown region or a side other than -1 or 1 (``"nose"``).
    """
    lm = np.asarray(landmarks, dtype=np.float64)
    iod = _iod(lm)
    xx, yy = _grid(np.empty(shape[:2]))
    soft = softness * iod
    if region == "nose":
        if side not in (-1, 1):
            raise RelightError(f"side must be -1 (image left) or 1 (image right), got {side}")
        top, tip = lm[27], lm[33]                      # nose bridge top, nose base
        axis = (tip - top) / max(np.linalg.norm(tip - top), 1e-9)
        normal = np.array([axis[1], -axis[0]])         # perpendicular, pointing to the image right
        if normal[0] < 0:
            normal = -normal
        normal = normal * side
        px, py = xx - top[0], yy - top[1]
        along = px * axis[0] + py * axis[1]
        across = px * normal[0] + py * normal[1]
        length = float(np.linalg.norm(tip - top))
        nose_half = 0.5 * float(np.linalg.norm(lm[31] - lm[35]))     # half the nostril width
        # the strip from the side of the nose out to ``width`` iod, from below the eyes to below the nose
        d = np.maximum.reduce([nose_half * 0.5 - across, across - width * iod, 0.35 * length - along,
                               along - 1.25 * length])
        return _soft(d, soft)
    if region == "blob":
        if centre is None:
            centre = _cheek(lm, side)
        radii = (0.25 * iod, 0.2 * iod) if radii is None else radii
        return _soft(_ellipse_distance(xx, yy, centre, radii), soft)
    raise RelightError(f"unknown shadow region {region!r}; use 'nose' or 'blob'")


def cast_shadow(image, landmarks, *, factor: float = 0.04, region: str = "nose", side: int = 1,
                width: float = 0.45, centre=None, radii=None, softness: float = 0.06):
    """A cast shadow: the region's pixels multiplied by ``factor`` (smooth edge outside the region).

    With ``factor * 255 < 15`` every pixel of the returned mask is below the paper's shadow threshold.

    Parameters
    ----------
    image : (H, W) or (H, W, C) array_like
        The image in [0, 1] (not modified).
    landmarks : (68, 2) array_like
        Its landmarks.
    factor : float, optional
        The shadow's attenuation, in [0, 1] (default 0.04).
    region : str, optional
        ``"nose"`` (the default): the strip beside the nose on ``side``, from the nose's side out to ``width``
        inter-ocular distances, from a third of the way down the nose (the bridge is landmark 27) to a
        quarter nose-length below the nose base (33) -- the shadow the nose casts under a light from the
        other side. ``"blob"``: an ellipse at ``centre`` with ``radii``.
    side : int, optional
        +1 image right (the default), -1 image left.
    width : float, optional
        ``"nose"``: the strip's width in iod (default 0.45).
    centre : tuple of float, optional
        ``"blob"``: the centre ``(x, y)`` in pixels (default the cheek on ``side``, between the outer eye
        corner, the mouth corner and the nostril).
    radii : tuple of float, optional
        ``"blob"``: the radii in pixels (default 0.25 x 0.2 iod).
    softness : float, optional
        The width of the edge in iod (default 0.06).

    Returns
    -------
    damaged : float32, the image's shape
        The shadowed image.
    mask : (H, W) bool
        Where the shadow is complete (its soft edge lies outside).

    Raises
    ------
    solver.errors.RelightError
        For a factor outside [0, 1], an unknown region or a bad side.
    """
    img = np.asarray(image, dtype=np.float32)
    if not 0.0 <= factor <= 1.0:
        raise RelightError(f"shadow factor must be in [0, 1], got {factor}")
    s = shadow_region(landmarks, img.shape, region=region, side=side, width=width, centre=centre,
                      radii=radii, softness=softness)
    atten = 1.0 - s * (1.0 - factor)
    out = (img * _per_channel(atten, img)).astype(np.float32)
    return out, s >= 1.0


def saturate(image, landmarks, *, centre=None, radii=None, boost: float = 1.0, side: int = -1,
             softness: float = 0.1):
    """A saturated patch: ``boost`` added inside an ellipse (smooth edge outside), clipped to 1.

    With ``boost >= 1`` every pixel of the mask is 1.0, above the paper's 240/255 saturation threshold.

    Parameters
    ----------
    image : (H, W) or (H, W, C) array_like
        The image in [0, 1] (not modified).
    landmarks : (68, 2) array_like
        Its landmarks.
    centre : tuple of float, optional
        ``(x, y)`` in pixels (default: the cheek on ``side``, the mean of its outer eye corner, mouth corner
        and nostril landmarks).
    radii : tuple of float, optional
        In pixels (default 0.22 x 0.18 iod).
    boost : float, optional
        Added inside the ellipse (default 1).
    side : int, optional
        -1 image left (the default), +1 image right.
    softness : float, optional
        The width of the edge in iod (default 0.1).

    Returns
    -------
    damaged : float32, the image's shape
        The image with the patch.
    mask : (H, W) bool
        Where the patch is complete.
    """
    img = np.asarray(image, dtype=np.float32)
    lm = np.asarray(landmarks, dtype=np.float64)
    iod = _iod(lm)
    if centre is None:
        centre = _cheek(lm, side)
    radii = (0.22 * iod, 0.18 * iod) if radii is None else radii
    xx, yy = _grid(img)
    s = _soft(_ellipse_distance(xx, yy, centre, radii), softness * iod)
    out = np.clip(img + boost * _per_channel(s, img), 0.0, 1.0).astype(np.float32)
    return out, s >= 1.0


def occlusion_box(landmarks, shape, *, where: str = "mouth") -> tuple[int, int, int, int]:
    """Default occluder rectangle: over the mouth or one eye.

    Parameters
    ----------
    landmarks : (68, 2) array_like
        The face's landmarks.
    shape : tuple of int
        The image's shape (H and W clip the box).
    where : str, optional
        ``"mouth"`` (the default), ``"left_eye"`` (landmarks 36-41) or ``"right_eye"`` (42-47).

    Returns
    -------
    tuple of int
        ``(x0, y0, x1, y1)`` in pixels, end-exclusive.

    Raises
    ------
    solver.errors.RelightError
        For an unknown place.
    """
    lm = np.asarray(landmarks, dtype=np.float64)
    iod = _iod(lm)
    if where == "mouth":
        pts = lm[48:68]
        pad = (0.12 * iod, 0.1 * iod)
    elif where in ("left_eye", "right_eye"):
        pts = lm[36:42] if where == "left_eye" else lm[42:48]
        pad = (0.1 * iod, 0.12 * iod)
    else:
        raise RelightError(f"unknown occluder place {where!r}; use 'mouth', 'left_eye' or 'right_eye'")
    H, W = shape[:2]
    x0 = int(np.clip(np.floor(pts[:, 0].min() - pad[0]), 0, W))
    x1 = int(np.clip(np.ceil(pts[:, 0].max() + pad[0]) + 1, 0, W))
    y0 = int(np.clip(np.floor(pts[:, 1].min() - pad[1]), 0, H))
    y1 = int(np.clip(np.ceil(pts[:, 1].max() + pad[1]) + 1, 0, H))
    return x0, y0, x1, y1


def occlude(image, landmarks=None, *, box=None, where: str = "mouth", value=0.5, texture: float = 0.12,
            period: float = 0.15, seed: int = 0):
    """An occluding rectangle ``box`` (default over the mouth).

    It is painted ``value`` plus, when ``texture`` > 0, a seeded sum of random sinusoids of amplitude
    ``texture`` and wavelengths around ``period`` iod (a fabric- or hand-like pattern), clipped to
    [20, 235] / 255 so that neither of the paper's thresholds catches it. ``texture=0`` paints it flat
    (``value=0``: black, caught by the shadow threshold).

    Parameters
    ----------
    image : (H, W) or (H, W, C) array_like
        The image in [0, 1] (not modified).
    landmarks : (68, 2) array_like, optional
        Its landmarks (needed without ``box``; they also size the texture).
    box : tuple of int, optional
        ``(x0, y0, x1, y1)`` (pixels, end-exclusive; default :func:`occlusion_box` of ``where``).
    where : str, optional
        :func:`occlusion_box`'s place (default ``"mouth"``).
    value : float or sequence of float, optional
        A gray level or per-channel levels (default 0.5).
    texture : float, optional
        The pattern's amplitude (default 0.12; 0: flat).
    period : float, optional
        The pattern's wavelength in iod (default 0.15), or in the box's longer side without landmarks.
    seed : int, optional
        The pattern's random seed (default 0).

    Returns
    -------
    damaged : float32, the image's shape
        The occluded image.
    mask : (H, W) bool
        The rectangle.

    Raises
    ------
    solver.errors.RelightError
        Without landmarks and box, or for a box that does not overlap the image.
    """
    img = np.asarray(image, dtype=np.float32)
    H, W = img.shape[:2]
    if box is None:
        if landmarks is None:
            raise RelightError("occlude needs landmarks or an explicit box")
        box = occlusion_box(landmarks, img.shape, where=where)
    x0, y0, x1, y1 = (int(v) for v in box)
    x0, x1 = max(0, x0), min(W, x1)
    y0, y1 = max(0, y0), min(H, y1)
    if x1 <= x0 or y1 <= y0:
        raise RelightError(f"occluder box {tuple(box)} does not overlap the {W} x {H} image")
    mask = np.zeros((H, W), bool)
    mask[y0:y1, x0:x1] = True
    C = 1 if img.ndim == 2 else img.shape[2]
    val = np.broadcast_to(np.asarray(value, dtype=np.float64).reshape(-1), (C,))
    patch = np.broadcast_to(val, (y1 - y0, x1 - x0, C)).copy()
    if texture > 0:
        scale = (_iod(landmarks) if landmarks is not None else max(x1 - x0, y1 - y0)) * period
        rng = np.random.default_rng(seed)
        yy, xx = np.mgrid[y0:y1, x0:x1].astype(np.float64)
        pattern = np.zeros(xx.shape)
        n_waves = 6
        for _ in range(n_waves):
            ang = rng.uniform(0.0, np.pi)
            k = 2.0 * np.pi / (scale * rng.uniform(0.6, 1.6))
            pattern += np.sin(k * (np.cos(ang) * xx + np.sin(ang) * yy) + rng.uniform(0.0, 2 * np.pi))
        pattern *= texture / np.sqrt(n_waves / 2.0)               # unit variance, then the amplitude
        patch = np.clip(patch + pattern[..., None], 20.0 / 255.0, 235.0 / 255.0)
    out = img.copy()
    out[y0:y1, x0:x1] = patch[..., 0] if img.ndim == 2 else patch
    return out.astype(np.float32), mask


# ----------------------------------------------------------------------------------------------------------
# scoring a decomposition against the truth

def _erode(mask, steps: int) -> np.ndarray:
    """``mask`` eroded ``steps`` times by the 4-neighbourhood (pixels off the image count as outside):
    ``scipy.ndimage.binary_erosion`` (whose ``iterations=0`` would mean "until nothing changes")."""
    m = np.asarray(mask, dtype=bool)
    if int(steps) <= 0:
        return m.copy()
    return binary_erosion(m, structure=generate_binary_structure(2, 1), iterations=int(steps), border_value=0)


def albedo_scale(estimate, truth, region) -> np.ndarray:
    """Per channel the least-squares gain ``k = argmin ||k est - truth||^2`` over ``region``.

    The image model determines albedo and lighting only up to one factor per channel (``rho l =
    (k rho)(l / k)``); this is the factor that best maps an estimated albedo onto the truth.

    Parameters
    ----------
    estimate : (H, W) or (H, W, C) array_like
        The estimated albedo.
    truth : same shape as estimate, array_like
        The true albedo.
    region : (H, W) bool
        The pixels compared.

    Returns
    -------
    (C,) float64
        The gain ``k`` per channel.
    """
    e = np.asarray(estimate, dtype=np.float64)
    t = np.asarray(truth, dtype=np.float64)
    if e.ndim == 2:
        e, t = e[..., None], t[..., None]
    e, t = e[region], t[region]
    return (e * t).sum(0) / np.maximum((e * e).sum(0), 1e-12)


def evaluate(decomposition, face: SyntheticFace, damage=None, *, changed=None, rim: float = 0.05) -> dict:
    """Albedo and normal errors of a decomposition of ``face`` inside and outside a damaged area.

    The face is the pixels both the truth and the decomposition cover, less a rim of ``rim`` inter-ocular
    distances along the border of the truth's coverage (mixed face / background pixels). ``inside`` = face and
    damage, ``outside`` = face less ``changed``. Albedo is compared after :func:`albedo_scale` fitted on
    ``outside`` (the undamaged face pixels): RMSE on the 0-255 scale, of the unclipped reflectance; normals by
    their mean angular error in degrees. Also the lighting's relative error as irradiance on the face,
    ``||h(n) . (raw_lighting / k) - h(n) . l|| / ||h(n) . l||`` over the face's true normals ``n``, same gain
    ``k``.

    Parameters
    ----------
    decomposition : solver.decomposition.Decomposition
        The decomposition of ``face.image`` (or of its damaged copy).
    face : SyntheticFace
        The truth.
    damage : (H, W) bool, optional
        The damaged area (None: undamaged).
    changed : (H, W) or (H, W, C) bool, optional
        Every pixel the damage altered (reduced over the channels; default ``damage``; a soft-edged shadow
        changes a band around its mask).
    rim : float, optional
        The rim left out, in inter-ocular distances (default 0.05).

    Returns
    -------
    dict
        ``{"scale", "lighting_rel_error", "inside": {...}, "outside": {...}}``, each region with
        ``pixels``, ``albedo_rmse``, ``normal_deg`` (None for an empty region); ``lighting_rel_error`` is
        None when the lighting's shapes differ.

    Raises
    ------
    solver.errors.RelightError
        When the decomposition's size is not the face's, or no undamaged face pixel is left.
    """
    d = decomposition
    H, W = face.coverage.shape
    if d.albedo.shape[:2] != (H, W):
        raise RelightError(f"decomposition is {d.albedo.shape[:2]}, the synthetic face {H} x {W}")
    steps = int(round(rim * _iod(face.landmarks)))
    region = _erode(face.coverage, steps) & d.coverage
    dmg = np.zeros((H, W), bool) if damage is None else np.asarray(damage, dtype=bool)
    if changed is not None:
        changed = np.asarray(changed, dtype=bool)
        changed = changed if changed.ndim == 2 else changed.any(axis=-1)
    chg = dmg if changed is None else (changed | dmg)
    inside, outside = region & dmg, region & ~chg
    if not outside.any():
        raise RelightError("no undamaged face pixels to fit the albedo scale on")
    # the estimate as recovered (up to the gain k): the unclipped reflectance, not the [0, 1] image ``albedo``
    estimate = d.albedo if getattr(d, "reflectance", None) is None else d.reflectance
    k = albedo_scale(estimate, face.albedo, outside)
    est = np.asarray(estimate, dtype=np.float64)
    est = (est[..., None] if est.ndim == 2 else est) * k
    tru = np.asarray(face.albedo, dtype=np.float64)
    tru = tru[..., None] if tru.ndim == 2 else tru
    cos = np.clip(np.sum(np.asarray(d.normals, np.float64) * face.normals, axis=-1), -1.0, 1.0)
    ang = np.degrees(np.arccos(cos))

    def score(r):
        if not r.any():
            return {"pixels": 0, "albedo_rmse": None, "normal_deg": None}
        return {"pixels": int(r.sum()), "albedo_rmse": float(np.sqrt(np.mean((est[r] - tru[r]) ** 2)) * 255),
                "normal_deg": float(ang[r].mean())}

    # the lighting as a function on this face: its irradiance on the TRUE normals (the SH coefficients
    # themselves are ill-determined on a face: h1 and h2 ~ n_z are nearly collinear over its normals)
    L = np.asarray(face.lighting, dtype=np.float64)
    raw = np.asarray(d.raw_lighting, dtype=np.float64)
    light_err = None
    if raw.shape == L.shape:
        hb = sh_basis(np.asarray(face.normals, np.float64)[region])
        truth_E = hb @ L
        light_err = float(np.linalg.norm(hb @ (raw / k[None, :]) - truth_E) / np.linalg.norm(truth_E))
    return {"scale": k.tolist(), "lighting_rel_error": light_err, "inside": score(inside),
            "outside": score(outside)}
