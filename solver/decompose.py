"""From a photo to albedo, normals and lighting: the paper's solve (Sec. 3.1, 4.2, 5.1 and 6).

:func:`decompose` runs the pipeline on one face, one named stage function each (:data:`STAGES`), each
giving one part of the frozen :class:`solver.decomposition.Decomposition`:

1. ``load`` -- :func:`load_image`: the photo as float32 (alpha kept aside);
2. ``landmarks`` -- :func:`find_landmarks` (:func:`solver.landmarks.detect_faces`), or the given ones;
3. ``pose`` -- pose, identity and expression by Eq. 3 extended (:func:`solver.fit.fit_face`);
4. ``rasterize`` -- :func:`rasterize_face`: the posed model mesh rasterized into the photo
   (:func:`solver.raster.rasterize`, or a GL rasterizer with the same interface), giving each face
   pixel its texel coordinates, mesh normal and part, and the face mask;
5. ``shbmm`` -- :func:`fit_shbmm`: the SH basis images ``b_mean`` and components ``B`` rotated into
   camera space with the head (``H(R n) = D(R) H(n)``, :func:`solver.sh.sh_rotation`) and Algorithm 1
   (:func:`solver.shbmm.shbmm_fit`) on a subsample of the face pixels;
6. ``mrf`` (``method="mrf"``, the default) -- Algorithm 2 (:func:`solver.mrf.mrf_refine`): per-pixel
   albedo, normals and lighting that survive cast shadows, saturation and occluders;
7. ``composite`` -- :func:`assemble`: the full-size maps and the white-balanced lighting;
8. ``scope`` (``scope="person"``) -- :func:`solver.person.with_scope`: the person's matte and geometry, so a
   relight changes the whole person.

:class:`Stages` reports each stage to a ``progress`` callback (which may cancel the solve) and times it.
:func:`solver.relight` relights the result (:mod:`solver.relight`), :func:`delight` gives its albedo.

Colour: the model is gray, so the lighting estimated per channel also carries the face's colour. The
estimate is split into ``chroma`` (C,), the face's mean shading per channel relative to their mean, and
``lighting = raw / chroma``, treated as the light itself (white-balanced: the photo's light is taken
to be white). A target lighting is multiplied by the face's ``chroma`` before it is applied, so
``relight(d, d.lighting)`` gives back the photo and a white light keeps the skin colour.
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
from scipy.ndimage import distance_transform_edt

from .decomposition import Decomposition, FaceRegion, Halo, Recovered, ShbmmFit
from .errors import RelightError
from .filters import face_blur
from .fit import FaceFit, Pose, fit_face
from .io import as_float_image, image_pixels, read_image, read_samples
from .landmarks import as_landmarks, find_faces, pick_face
from .lighting import shading_floor
from .model import shipped_model
from .model.ict import PART_NAMES
from .model.uv import REGION_NAMES, vertex_normals
from .mrf import MrfResult, mrf_refine
from .person import SCOPES, with_scope
from .raster import CanonicalSampler, Raster, rasterize
from .relight.core import with_alpha
from .relight.maps import composite
from .sh import sh_basis, sh_rotation
from .shbmm import fit_weights, shbmm_fit
from .working import DIRECT_PIXELS, WORK_PIXELS, make_working_copy, needs_working_copy, out_of_memory

__all__ = ["METHODS", "DEFAULT_METHOD", "STAGES", "NoFaceError", "Decomposition", "Stages", "load_image",
           "find_landmarks", "rasterize_face", "face_region", "fit_shbmm", "assemble", "decompose", "delight",
           "estimate_lighting", "with_timing"]

#: Decomposition methods: ``"mrf"`` (Algorithm 2, the default) refines the ``"shbmm"`` fit (Algorithm 1).
METHODS = ("mrf", "shbmm")
DEFAULT_METHOD = "mrf"
#: How far beyond the face the change of shading carries on into the hair, ears and neck before it
#: has faded out, and the width of the Gaussian that extends the face's normals there (fractions of the
#: outer-eye-corner distance).
HALO_REACH = 0.35
HALO_SMOOTHING = 0.15
#: The halo's working scale: its maps are computed at about this many pixels between the eyes.
HALO_IOD_PX = 100.0
#: Detection scores accepted when the default threshold (0) finds no face: any face, or a crop-filling one.
WEAK_SCORE = -0.5
CROP_SCORE = -1.0
#: At most this many photo pixels enter the SHBMM fit (a regular subsample of the face).
MAX_FIT_PIXELS = 8000
SQRT_4PI = float(np.sqrt(4.0 * np.pi))
#: The stages :func:`decompose` reports to its ``progress`` callback, in order, with their share of the
#: work (for the progress fraction).
STAGE_WEIGHTS = {"load": 0.02, "landmarks": 0.25, "pose": 0.05, "rasterize": 0.08, "shbmm": 0.3,
                 "mrf": 0.25, "composite": 0.05, "scope": 0.05}
STAGES = tuple(STAGE_WEIGHTS)


class NoFaceError(RelightError):
    """No face was found in the image.

    A :class:`solver.errors.RelightError` (one line), raised by :func:`find_landmarks`,
    :func:`rasterize_face` and :func:`decompose`.
    """


# --------------------------------------------------------------------------------------------------------------
# progress, cancellation and timing

class Stages:
    """Reports and times the stages of one solve.

    ``with stages("pose"): ...`` calls ``progress(stage, fraction)`` as the stage starts (``fraction`` in
    [0, 1), the share of the work done, weighted by :data:`STAGE_WEIGHTS` over the stages that run) and
    records the stage's seconds in ``timings``; ``stages.report("mrf", within)`` reports progress inside a
    stage. ``progress`` may raise :class:`solver.errors.Cancelled`, which propagates to the caller.

    Parameters
    ----------
    progress : callable or None, optional
        ``progress(stage: str, fraction: float)``; None reports nothing (the stages are still timed).
    stages : tuple of str, optional
        The stages that run, in order (default :data:`STAGES`, all of them); their weights in
        :data:`STAGE_WEIGHTS` are normalised over these.

    Attributes
    ----------
    progress : callable or None
        The callback given.
    timings : dict of str to float
        Seconds of each stage that has run, in the order they ran.
    """

    def __init__(self, progress=None, stages=STAGES):
        self.progress = progress
        self.timings: dict[str, float] = {}
        total = sum(STAGE_WEIGHTS[s] for s in stages)
        self._start, self._share, acc = {}, {}, 0.0
        for s in stages:
            self._start[s], self._share[s] = acc / total, STAGE_WEIGHTS[s] / total
            acc += STAGE_WEIGHTS[s]

    def report(self, stage: str, within: float = 0.0) -> None:
        """Report progress ``within`` a stage to the callback (nothing without one).

        Parameters
        ----------
        stage : str
            One of the stages given to :class:`Stages`.
        within : float, optional
            The share of the stage done, clamped to [0, 0.99] (default 0: its start).

        Raises
        ------
        solver.errors.Cancelled
            When the ``progress`` callback raises it (to cancel the solve).
        KeyError
            If ``stage`` is not one of the stages given.
        """
        if self.progress is not None:
            self.progress(stage, float(self._start[stage] + min(max(within, 0.0), 0.99) * self._share[stage]))

    @contextmanager
    def __call__(self, stage: str):
        self.report(stage)
        t = time.perf_counter()
        yield self
        self.timings[stage] = time.perf_counter() - t


# --------------------------------------------------------------------------------------------------------------
# the stages

def load_image(image):
    """The photo of the ``load`` stage: colour channels as float32, alpha kept aside.

    A path is read by :func:`solver.io.read_image`, an array validated by :func:`solver.io.as_float_image`.
    A gray-with-alpha file (``info.mode == "LA"``, read as RGBA with the gray replicated) comes back gray.

    Parameters
    ----------
    image : str, pathlib.Path or array_like
        A file path, or an image array as :func:`solver.io.as_float_image` accepts it.

    Returns
    -------
    colour : (H, W) or (H, W, 3) float32
        The colour channels, C-contiguous.
    alpha : (H, W) float32 or None
        The alpha channel, or None without one.
    info : solver.io.ImageInfo or None
        What was learnt about the file; None for an array.

    Raises
    ------
    solver.errors.ImageError
        For an unreadable file or an invalid array.
    solver.working.OutOfMemory
        A one-line :class:`solver.errors.RelightError` when memory runs out.
    """
    info = None
    try:
        if isinstance(image, (str, Path)):
            arr, info = read_image(image)
        else:
            arr = as_float_image(image)
    except MemoryError as exc:
        raise out_of_memory(exc, "to load this photo") from None
    alpha = None
    if arr.ndim == 3 and arr.shape[2] == 4:
        arr, alpha = arr[..., :3], arr[..., 3]
        if info is not None and info.mode == "LA":
            arr = arr[..., 0]
    return np.ascontiguousarray(arr, dtype=np.float32), alpha, info


def find_landmarks(img, face: int = 0) -> np.ndarray:
    """The 68 landmarks of one face of :func:`solver.landmarks.find_faces` in ``img``.

    Faces under strong side light score below dlib's default threshold, so when none is found a weaker
    detection is accepted: down to :data:`WEAK_SCORE` anywhere, and down to :data:`CROP_SCORE` when it
    fills a tight crop (Yale B). False detections on these photos score about -0.9 to -1.0 and are small.

    Parameters
    ----------
    img : (H, W) or (H, W, C) float32
        The photo, values in [0, 1].
    face : int, optional
        Which detected face: 0 (the default) is the largest.

    Returns
    -------
    (68, 2) float
        The landmarks ``(x, y)`` in ``img``'s pixels, iBUG order.

    Raises
    ------
    NoFaceError
        When no face is found.
    solver.errors.RelightError
        When ``face`` is out of range.
    """
    faces = find_faces(img, weak_score=WEAK_SCORE, crop_score=CROP_SCORE)
    if not faces:
        raise NoFaceError("no face found in the image")
    return pick_face(faces, face).landmarks


def rasterize_face(model, fit: FaceFit, landmarks, shape, rasterizer=None) -> FaceRegion:
    """The posed model mesh of a fit rasterized into an image of ``shape`` (the ``rasterize`` stage).

    The ICT mesh of the fitted identity and expression (:class:`solver.fit.FaceFit`), split at UV seams,
    its front-facing triangles; the face region is every part but the head and neck (the face skin, eye
    sockets and eyeballs, the mouth socket, gums and teeth: where the mouth or eyes are open, the z-buffer
    shows those); ``skin`` is the face part's texels outside the eyebrow, eye and lip regions of
    :func:`solver.model.uv.region_labels`. The work is :func:`face_region`'s.

    Parameters
    ----------
    model : solver.model.FaceModel
        The face model fitted.
    fit : solver.fit.FaceFit
        The pose, identity and expression of the ``pose`` stage.
    landmarks : (68, 2) float
        The face's landmarks (the rasterization itself does not read them).
    shape : tuple of int
        ``(H, W)`` of the photo.
    rasterizer : callable, optional
        With the signature of :func:`solver.raster.rasterize` (the default), e.g. a GL rasterizer.

    Returns
    -------
    solver.decomposition.FaceRegion
        Where the posed model covers the photo.

    Raises
    ------
    NoFaceError
        When fewer than 50 pixels are covered (the face is too small or outside the image).
    """
    region = face_region(model, fit.pose, fit.mesh_vertices(model.ict_mesh()), shape, rasterizer)
    if region.face_index.size < 50:
        raise NoFaceError("the face is too small or outside the image (fewer than 50 face pixels)")
    return region


def face_region(model, pose: Pose, vertices, shape, rasterizer=None) -> FaceRegion:
    """The :class:`FaceRegion` of the model's mesh with ``vertices`` posed by ``pose`` in an image of ``shape``.

    What :func:`rasterize_face` computes for a fit (and :func:`solver.synthetic.render_face` for a known
    shape). Its front-facing triangles but the head and neck's are rasterized with their texel coordinates and
    camera-space vertex normals; the face is relit to its edge (no ramp inside the mask).

    Parameters
    ----------
    model : solver.model.FaceModel
        The face model (its ICT mesh, render mesh, texel frame and regions).
    pose : solver.fit.Pose
        The weak-perspective pose.
    vertices : (V, 3) float
        The mesh's vertices in the model frame (cm).
    shape : tuple of int
        ``(H, W)`` of the image.
    rasterizer : callable, optional
        With the signature of :func:`solver.raster.rasterize` (the default).

    Returns
    -------
    solver.decomposition.FaceRegion
        Its ``coverage``, ``mask`` (the coverage as float32), ``face_index``, ``uv``, ``skin``,
        ``mesh_normals`` (unit, camera space) and ``on_face``.
    """
    mesh, rm = model.ict_mesh(), model.render_mesh()
    verts = np.asarray(vertices, dtype=np.float64)
    xy, depth = pose.project(verts)
    nrm = vertex_normals(verts, mesh.triangles) @ pose.rotation.T        # camera space
    attrs = np.concatenate([rm.texel, nrm[rm.vertex]], axis=1)
    # the triangles that can be seen: front-facing (clockwise on screen, y down, for the mesh's outward
    # winding), not of the head and neck (left to the whole-portrait relight)
    P = xy[rm.vertex][rm.triangles]
    cross = ((P[:, 1, 0] - P[:, 0, 0]) * (P[:, 2, 1] - P[:, 0, 1])
             - (P[:, 1, 1] - P[:, 0, 1]) * (P[:, 2, 0] - P[:, 0, 0]))
    keep = np.flatnonzero((cross < 0) & (rm.part != PART_NAMES.index("head_neck")))
    raster: Raster = (rasterizer or rasterize)(xy[rm.vertex], depth[rm.vertex], rm.triangles[keep], shape, attrs)
    H, W = int(shape[0]), int(shape[1])
    coverage = raster.coverage
    face_index = np.flatnonzero(coverage)
    part = rm.part[keep[raster.triangle.ravel()[face_index]]]
    a = raster.attributes.reshape(H * W, -1)[face_index].astype(np.float64)
    uv, mesh_normals = a[:, :2], a[:, 2:5]
    mesh_normals /= np.maximum(np.linalg.norm(mesh_normals, axis=1, keepdims=True), 1e-12)
    # skin: the face part, on a texel of the skin region (nearest texel of the texel frame)
    Rz = model.resolution
    col = np.clip(np.rint(uv[:, 0]).astype(np.int64), 0, Rz - 1)
    row = np.clip(np.rint(uv[:, 1]).astype(np.int64), 0, Rz - 1)
    texel = model.derived("texel_index", lambda: _texel_index(model.mask))[row, col]
    region = np.where(texel >= 0, model.texel_region[np.maximum(texel, 0)], -1)
    on_face = part == PART_NAMES.index("face")
    skin = on_face & (region == REGION_NAMES.index("skin"))
    # no ramp inside: the face is relit to its edge, and the halo (:func:`halo_of`) fades the new shading
    # out beyond it (the mask stays a separate map: an edited or imported mask may be soft)
    return FaceRegion(coverage=coverage, mask=coverage.astype(np.float32), face_index=face_index, uv=uv,
                      skin=skin, mesh_normals=mesh_normals, on_face=on_face)


def _texel_index(mask) -> np.ndarray:
    """(R, R) index of each texel in the model's row-major texel list, -1 outside the mask."""
    idx = -np.ones(mask.shape, dtype=np.int64)
    idx[mask] = np.arange(int(mask.sum()))
    return idx


def rotated_shb(model, R):
    """The model's SH basis rotated into camera space by the head rotation ``R``.

    ``H(R n) = D(R) H(n)`` with ``D(R)`` of :func:`solver.sh.sh_rotation`.

    Parameters
    ----------
    model : solver.model.FaceModel
        The face model (its ``shb`` basis model of N texels).
    R : (3, 3) float
        The head rotation, model to camera (:attr:`solver.fit.Pose.rotation`).

    Returns
    -------
    mean : (N, 9) float64
        The mean SH basis ``b_mean`` per texel.
    components : (K, N, 9) float64
        The components ``B``.
    """
    N = model.n_pixels
    D = sh_rotation(R)
    mean = model.shb.mean.reshape(N, 9) @ D.T
    comps = model.shb.components.reshape(-1, N, 9) @ D.T
    return mean, comps


def fit_shbmm(model, face_values, region: FaceRegion, R, width: int, *, prior: float = 1e-3,
              sampler: CanonicalSampler | None = None) -> ShbmmFit:
    """Algorithm 1 on a regular subsample of the face pixels (the ``shbmm`` stage).

    At most :data:`MAX_FIT_PIXELS` skin pixels inside the feather (the rim may be background) enter the fit
    (:func:`solver.shbmm.shbmm_fit`, weighted by :func:`solver.shbmm.fit_weights`), on the basis rotated into
    camera space (:func:`rotated_shb`); the fitted basis is then sampled at every face pixel and its first-band
    coefficients give the normals.

    Parameters
    ----------
    model : solver.model.FaceModel
        The face model.
    face_values : (n, C) float
        The photo at the face pixels.
    region : solver.decomposition.FaceRegion
        The face region of the ``rasterize`` stage.
    R : (3, 3) float
        The head rotation.
    width : int
        The photo's width (for the subsample grid).
    prior : float, optional
        Weight of the Gaussian prior on gamma (0: the paper's plain least squares; default 1e-3).
    sampler : solver.raster.CanonicalSampler, optional
        The sampler of ``region.uv`` (made when None).

    Returns
    -------
    solver.decomposition.ShbmmFit
        The fit, the sample it was fitted on, the basis ``b = b_mean + B gamma`` (n, 9) and its unit
        normals (n, 3) at every face pixel.

    References
    ----------
    Wang et al. 2009, Sec. 4.2, Algorithm 1 (Eq. 10-11).
    """
    b_mean, comps = rotated_shb(model, R)
    inner = region.skin_index[region.mask.ravel()[region.face_index[region.skin_index]] > 0.5]
    stride = max(1, int(np.ceil(np.sqrt(inner.size / MAX_FIT_PIXELS))))
    rows, cols = np.divmod(region.face_index[inner], width)
    sel = inner[(rows % stride == 0) & (cols % stride == 0)]
    samp = CanonicalSampler(model, region.uv[sel]) if sampler is None else sampler.subset(sel)
    I_fit = np.asarray(face_values[sel], dtype=np.float64)
    res = shbmm_fit(I_fit, samp(b_mean), samp(np.moveaxis(comps, 0, -1)), weights=fit_weights(I_fit),
                    std=model.shb.std, prior=prior)
    b_fit = b_mean + np.tensordot(res.gamma, comps, axes=1)          # (N, 9) in camera space
    shb = (sampler or CanonicalSampler(model, region.uv))(b_fit)     # (n, 9) at every face pixel
    nrm = shb[:, [3, 2, 1]]
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)
    return ShbmmFit(result=res, sample=sel, shb=shb, normals=nrm)


def assemble(img, landmarks, region: FaceRegion, fit: ShbmmFit, mrf: MrfResult | None) -> Recovered:
    """The :class:`solver.decomposition.Recovered` part of the stage results (the ``composite`` stage).

    White-balanced lighting and the full-size albedo (``rho`` of Eq. 20 for MRF, the delit face of Eq. 13
    for SHBMM) and normals maps.

    Pixels off the face part (eyeballs, the inner mouth, teeth) take the face surface's smoothed normals
    (:func:`_smooth_normals`, :data:`NORMAL_SMOOTHING`), and the lips', lids' and brows' recovered normals are
    turned toward them where they stray (:data:`RIM_AGREE`: at the rims of the lips and lids they turn away
    from the camera, which lit the rims as lines), all of them smoothed across the parts' borders
    (:data:`RIM_SMOOTHING`); those pixels get the albedo ``I / E(n; l)`` (the photo
    under the estimated lighting's shading removed) and a ``ratio_weight`` of 1, feathered over a few pixels into the skin
    (:data:`RATIO_FEATHER`), so they are relit by their shading ratio and keep their own texture; the colour
    balance ``chroma`` is taken over the skin. The face's :class:`solver.decomposition.Halo` comes from
    :func:`halo_of`.

    Parameters
    ----------
    img : (H, W) or (H, W, C) float32
        The photo (or its working copy).
    landmarks : (68, 2) float
        In ``img``'s pixels (their outer-eye-corner distance sizes the feathers).
    region : solver.decomposition.FaceRegion
        The face region.
    fit : solver.decomposition.ShbmmFit
        Algorithm 1's result.
    mrf : solver.mrf.MrfResult or None
        Algorithm 2's result, None for ``method="shbmm"``.

    Returns
    -------
    solver.decomposition.Recovered
        ``albedo`` clipped to [0, 1] (``reflectance`` unclipped), ``normals`` (H, W, 3) float32,
        ``lighting = raw / chroma`` (9, C), ``chroma`` (C,), ``shb`` (n, 9) float32, ``ratio_weight`` and
        ``halo``.

    References
    ----------
    Wang et al. 2009, Eq. 13 (SHBMM) and Eq. 20 (MRF).
    """
    H, W = img.shape[:2]
    C = 1 if img.ndim == 2 else img.shape[2]
    face_index = region.face_index
    I = img.reshape(-1, C)[face_index]
    skin = region.skin_index
    if mrf is None:
        raw, nrm, shb = fit.result.lighting, fit.normals.copy(), fit.shb.copy()          # (9, C)
        shading = shb @ raw                                                             # (n, C)
    else:
        raw, nrm = mrf.lighting, mrf.normals.astype(np.float64)
        shading = sh_basis(nrm) @ raw                                                   # irradiance E(n) (n, C)
        shb = fit.shb
    level = np.maximum(shading[skin], 0.0).mean(axis=0)             # mean skin shading per channel
    chroma = level / level.mean() if np.all(level > 1e-6) else np.ones(C)
    if mrf is None:
        rho = SQRT_4PI * shb[:, 0]
        face_albedo = rho[:, None] * chroma[None, :] * I / np.maximum(shading, shading_floor(shading))  # Eq. 13
    else:
        face_albedo = mrf.albedo * chroma[None, :]                  # rho of Eq. 20, white-balanced
    other = ~region.skin
    # eyeballs, the inner mouth, teeth: the face's smooth surface spanning the openings; lips, lids and brows:
    # their recovered normals, turned toward that surface where they stray from it (at the rims of the lips
    # and lids, where they turn away from the camera and lit the rims as bright or dark lines)
    smooth = _smooth_normals(region, (H, W), landmarks)
    agree = np.einsum("ij,ij->i", nrm, smooth)
    beta = np.clip((RIM_AGREE[0] - agree) / (RIM_AGREE[0] - RIM_AGREE[1]), 0.0, 1.0)
    beta = np.where(region.on_face, np.where(other, beta, 0.0), 1.0)[:, None]
    nrm = nrm * (1.0 - beta) + smooth * beta
    # and, off the skin, smoothed over a few pixels across the parts' own borders (the eyeball's spanning
    # surface meets the lid's margin, which faces up, in one pixel: a bright line under the eye)
    sigma = RIM_SMOOTHING * float(np.linalg.norm(landmarks[36] - landmarks[45]))
    if sigma > 0.3 and other.any():
        nrm[other] = face_blur(region, (H, W), nrm, sigma, pixels_per_sigma=1.5)[other]
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)
    n_other = nrm[other]
    E = sh_basis(n_other) @ raw
    rho_other = I[other] / np.maximum(E, shading_floor(E))
    face_albedo[other] = rho_other * chroma[None, :]
    if mrf is None:
        shb[other] = rho_other.mean(axis=1)[:, None] * sh_basis(n_other)
    ratio_weight = _ratio_weight(region, (H, W), landmarks)
    halo = halo_of(img, region, nrm, landmarks)
    albedo = np.zeros((H * W, C), dtype=np.float32)
    albedo[face_index] = face_albedo
    normals = np.zeros((H * W, 3), dtype=np.float32)
    normals[face_index] = nrm
    reflectance = albedo.reshape(H, W, C)
    reflectance = reflectance if img.ndim == 3 else reflectance[..., 0]
    clipped = np.clip(reflectance, 0.0, 1.0)          # an image in [0, 1] (the package's convention)
    return Recovered(albedo=clipped, normals=normals.reshape(H, W, 3), lighting=raw / chroma[None, :],
                     chroma=chroma, shb=shb.astype(np.float32), ratio_weight=ratio_weight, halo=halo,
                     reflectance=reflectance)


#: Width of the ratio weight's ramp from the non-skin parts into the skin, as a fraction of the
#: outer-eye-corner distance (a Gaussian of that sigma, kept at 1 on the parts themselves).
RATIO_FEATHER = 0.08
#: Smoothing of the mesh normals that shade the non-skin parts (Gaussian sigma, fraction of the
#: outer-eye-corner distance): the shading ratio of teeth, eyeballs and the inner mouth follows the
#: low-frequency shape, not each tooth's facets, which the fitted mesh does not place exactly.
NORMAL_SMOOTHING = 0.08
#: Off the skin, a recovered normal whose cosine with the face surface's smooth one (:func:`_smooth_normals`)
#: is below the first value is blended toward it, replaced by it below the second.
RIM_AGREE = (0.8, 0.5)
#: Off the skin the normals are then Gaussian-smoothed (this sigma, a fraction of the outer-eye-corner
#: distance) across the parts' own borders.
RIM_SMOOTHING = 0.02


def _smooth_normals(region: FaceRegion, shape, landmarks) -> np.ndarray:
    """(n, 3) the normals of the face's surface over its openings, Gaussian-smoothed in the image.

    A normalized convolution (:data:`NORMAL_SMOOTHING`) of the posed mesh's normals of the face part only
    (the skin, lips and lids that face the camera), renormalized: over the eyes and the open mouth it spans
    the opening with the face's own surface, so the eyeballs, teeth and the inner mouth take the light of
    the face around them. The mesh's own normals there (the mouth socket's walls, the eyeballs' spheres)
    turn away from the camera at the rims and lit them as bright or dark lines along the lips and lids.
    Pixels the face part does not reach within a few sigma keep the mesh's own normals (their ``z``
    made non-negative: the camera sees them)."""
    sigma = NORMAL_SMOOTHING * float(np.linalg.norm(landmarks[36] - landmarks[45]))
    own = region.mesh_normals.copy()
    own[:, 2] = np.maximum(own[:, 2], 0.0)
    if sigma <= 0.3:
        return own / np.maximum(np.linalg.norm(own, axis=1, keepdims=True), 1e-12)
    w = (region.on_face & (region.mesh_normals[:, 2] > 0)).astype(np.float64)[:, None]
    values = np.concatenate([region.mesh_normals * w, w], axis=1)
    blur = face_blur(region, shape, values, sigma)
    reached = blur[:, 3] > 1e-3
    n = np.where(reached[:, None], blur[:, :3] / np.maximum(blur[:, 3:], 1e-6), own)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def _ratio_weight(region: FaceRegion, shape, landmarks) -> np.ndarray:
    """(n,) weight of the shading-ratio relight: 1 on the non-skin pixels, a Gaussian ramp into the skin
    (:data:`RATIO_FEATHER`), so the two relights meet without an edge."""
    other = (~region.skin).astype(np.float64)
    sigma = RATIO_FEATHER * float(np.linalg.norm(landmarks[36] - landmarks[45]))
    if sigma <= 0.3:
        return other.astype(np.float32)
    soft = face_blur(region, shape, other[:, None], sigma)[:, 0]
    return np.clip(np.maximum(soft, other), 0.0, 1.0).astype(np.float32)


def halo_of(img, region: FaceRegion, normals, landmarks) -> Halo | None:
    """The :class:`Halo` of a face: the pixels within :data:`HALO_REACH` outside its coverage.

    The face's ``normals`` are extended to them by a normalized Gaussian convolution
    (:data:`HALO_SMOOTHING`) of the face's normals, then smoothed edge-aware with
    ``cv2.ximgproc.guidedFilter`` guided by the photo, so the extension follows the hair, ears and neck next
    to the face rather than crossing into the background evenly; their fade weight is a smoothstep of the
    distance from the face, guided the same way. Both are low-frequency, so they are computed on a copy of the
    face's surroundings scaled to about :data:`HALO_IOD_PX` pixels between the eyes and brought back by
    bilinear interpolation.

    Parameters
    ----------
    img : (H, W) or (H, W, C) float32
        The photo (the guide).
    region : solver.decomposition.FaceRegion
        The face region.
    normals : (n, 3) float
        The face's unit normals at its pixels.
    landmarks : (68, 2) float
        In ``img``'s pixels (the outer-eye-corner distance sets the reach).

    Returns
    -------
    solver.decomposition.Halo or None
        The pixels (flat indices), their unit normals (m, 3) float64 and weights (m,) float32 in (0, 1];
        None when the reach is under 2 pixels or no pixel gets weight.

    References
    ----------
    He, Sun & Tang, "Guided image filtering", PAMI 2013 (``cv2.ximgproc.guidedFilter``).
    """
    H, W = img.shape[:2]
    iod = float(np.linalg.norm(landmarks[36] - landmarks[45]))
    if HALO_REACH * iod < 2:
        return None
    rows, cols = np.divmod(region.face_index, W)
    m = int(np.ceil((HALO_REACH + 3 * HALO_SMOOTHING) * iod))
    y0, y1 = max(int(rows.min()) - m, 0), min(int(rows.max()) + m + 1, H)
    x0, x1 = max(int(cols.min()) - m, 0), min(int(cols.max()) + m + 1, W)
    h, w = y1 - y0, x1 - x0
    f = min(1.0, HALO_IOD_PX / iod)                           # the working scale
    hs, ws = max(2, int(round(h * f))), max(2, int(round(w * f)))
    cov = region.coverage[y0:y1, x0:x1]
    stack = np.zeros((h, w, 4), dtype=np.float32)
    stack[rows - y0, cols - x0, :3] = normals
    stack[rows - y0, cols - x0, 3] = 1.0
    small = cv2.resize(stack, (ws, hs), interpolation=cv2.INTER_AREA)
    guide = img[y0:y1, x0:x1]
    guide = (guide if guide.ndim == 3 else np.repeat(guide[..., None], 3, axis=2)).astype(np.float32)
    guide = cv2.resize(guide, (ws, hs), interpolation=cv2.INTER_AREA)
    inside = small[..., 3] > 0.5
    sigma = HALO_SMOOTHING * iod * f
    k = 2 * int(np.ceil(3 * sigma)) + 1
    blur = cv2.GaussianBlur(small, (k, k), sigma, borderType=cv2.BORDER_CONSTANT)
    ext = blur[..., :3] / np.maximum(blur[..., 3:], 1e-6)
    t = np.clip(1.0 - distance_transform_edt(~inside) / (HALO_REACH * iod * f), 0.0, 1.0)
    weight = (t * t * (3.0 - 2.0 * t)).astype(np.float32)
    radius = max(1, int(round(0.05 * iod * f)))
    ext = cv2.ximgproc.guidedFilter(guide, ext.astype(np.float32), radius, 1e-3)
    weight = cv2.ximgproc.guidedFilter(guide, weight, radius, 1e-3)
    ext = cv2.resize(ext, (w, h), interpolation=cv2.INTER_LINEAR)
    weight = np.clip(cv2.resize(weight, (w, h), interpolation=cv2.INTER_LINEAR), 0.0, 1.0)
    weight *= cv2.resize((t > 0).astype(np.float32), (w, h), interpolation=cv2.INTER_NEAREST)   # within reach
    weight[cov] = 0.0
    sel = np.flatnonzero(weight.ravel() > 1e-3)
    if sel.size == 0:
        return None
    n = ext.reshape(-1, 3)[sel].astype(np.float64)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    r, c = np.divmod(sel, w)
    return Halo(index=(r + y0) * W + (c + x0), normals=n, weight=weight.ravel()[sel].astype(np.float32))


def _mrf_on_skin(face_values, region: FaceRegion, model, R, fit: ShbmmFit, *, occlusion, progress, sampler=None):
    """Algorithm 2, its iterations on the skin samples; its normals and closed-form albedo at every pixel of
    the face part; the result spans every face pixel (off the skin: W = 0, their albedo filled in by
    :func:`assemble`)."""
    part = np.flatnonzero(region.on_face)
    pos = np.searchsorted(part, fit.sample)            # the fit's (skin) samples, as indices into ``part``
    mrf = mrf_refine(face_values[part], region.uv[part], model, R, fit.result.lighting, fit.normals[part],
                     sample=pos, occlusion=occlusion,
                     sampler=CanonicalSampler(model, region.uv[part]) if sampler is None else sampler.subset(part),
                     progress=progress)
    n = region.face_index.size

    def full(a, fill=0.0):
        out = np.full((n,) + a.shape[1:], fill, dtype=a.dtype)
        out[part] = a
        return out
    weights = full(mrf.weights)
    weights[~region.skin] = 0.0                        # no data term off the skin
    return replace(mrf, albedo=full(mrf.albedo), normals=full(mrf.normals), weights=weights)


def decompose(image, *, model=None, method: str = DEFAULT_METHOD, landmarks=None, rasterizer=None,
              prior: float = 1e-3, progress=None, occlusion: bool = True, face: int = 0,
              direct_pixels: int | None = DIRECT_PIXELS, work_pixels: int = WORK_PIXELS,
              crop: bool = True, scope: str = "face", strokes=()) -> Decomposition:
    """Recover lighting, SH basis parameters, albedo and normals of the face in ``image``.

    Runs the stages of :data:`STAGES` (module text) and returns their parts as one frozen
    :class:`solver.decomposition.Decomposition`, with the seconds of each stage.

    Parameters
    ----------
    image : str, pathlib.Path or array_like
        A path, or an array (uint8, uint16, or float in [0, 1]; H x W or H x W x C with C in 1, 3, 4).
    model : solver.model.FaceModel, optional
        Default: the shipped model.
    method : str, optional
        ``"mrf"`` (default: Algorithm 2, :func:`solver.mrf.mrf_refine` after Algorithm 1) or ``"shbmm"``
        (Algorithm 1 alone).
    landmarks : (68, 2) array_like, optional
        Landmarks to use instead of detecting them (in the photo's pixels).
    rasterizer : callable, optional
        With the signature of :func:`solver.raster.rasterize` (e.g. the GL one).
    prior : float, optional
        Weight of the Gaussian prior on gamma in Algorithm 1 (0: the paper's plain least squares).
    progress : callable, optional
        ``progress(stage, fraction)``, called as each stage of :data:`STAGES` starts (``fraction`` in [0, 1),
        the share of the work done); it may raise :class:`solver.errors.Cancelled` to stop the solve, which
        then propagates to the caller.
    occlusion : bool, optional
        ``"mrf"`` only: also leave out pixels the regional texture model cannot explain (occluders), see
        :mod:`solver.mrf`.
    face : int, optional
        Which detected face to solve when ``landmarks`` is None (0: the largest; :func:`find_landmarks`; out
        of range: :class:`RelightError`).
    direct_pixels : int or None, optional
        A photo of more than ``direct_pixels`` pixels (None: never) is solved on a working copy of at most
        ``work_pixels`` (:mod:`solver.working`: the face's crop, scaled down; the decomposition is then in its
        pixels, ``d.working`` maps it to the photo; ``landmarks`` are given in the photo's pixels).
    work_pixels : int, optional
        The working copy's largest size, in pixels.
    crop : bool, optional
        For a working copy: the face's crop (True, the default) or the whole photo scaled down to at most
        ``work_pixels`` (False; the desktop app's and the person scope's, so the whole person is in it).
    scope : str, optional
        ``"face"`` (the default: the face and the halo fading beyond it) or ``"person"`` (the ``scope``
        stage: the person's matte with the brush ``strokes`` and its geometry, :func:`solver.person.with_scope`,
        so that :func:`solver.relight` changes the whole person).
    strokes : sequence of dict, optional
        The brush strokes of the person scope (:func:`solver.person.as_strokes`).

    Returns
    -------
    solver.decomposition.Decomposition
        The frozen result, its ``stage_seconds`` filled in.

    Raises
    ------
    NoFaceError
        When no face is found.
    solver.errors.ImageError
        For an unreadable image.
    solver.errors.RelightError
        For an unknown method or scope, or bad landmarks.
    solver.working.OutOfMemory
        A one-line RelightError, when memory runs out.

    References
    ----------
    Wang et al. 2009, Sec. 3.1, 4.2, 5.1 and 6; Algorithms 1 and 2.
    """
    if method not in METHODS:
        raise RelightError(f"unknown method {method!r}; available: {', '.join(METHODS)}")
    if scope not in SCOPES:
        raise RelightError(f"unknown scope {scope!r}; available: {', '.join(SCOPES)}")
    try:
        return _decompose(image, model=model, method=method, landmarks=landmarks, rasterizer=rasterizer,
                          prior=prior, progress=progress, occlusion=occlusion, face=face,
                          direct_pixels=direct_pixels, work_pixels=work_pixels, crop=crop, scope=scope,
                          strokes=strokes)
    except MemoryError as exc:
        raise out_of_memory(exc, "to solve this photo") from None


def _large_photo(image, direct_pixels):
    """``(samples, ImageInfo or None)`` of a photo of more than ``direct_pixels`` pixels (a path: its header
    says, then :func:`solver.io.read_samples`; an array: as it is, validated), or None for any other."""
    if direct_pixels is None:
        return None
    if isinstance(image, (str, Path)):
        n = image_pixels(image)
        if n is None or n <= direct_pixels:
            return None
        return read_samples(image)
    a = np.asarray(image)
    if a.ndim < 2 or not needs_working_copy(a.shape, direct_pixels):
        return None
    if a.dtype not in (np.uint8, np.uint16):
        a = as_float_image(a)                       # validated (no copy for a valid float32 image)
    elif not (a.ndim == 2 or (a.ndim == 3 and a.shape[2] in (1, 3, 4))):
        as_float_image(a[:1, :1])                   # the shape's one-line error
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[..., 0]
    return a, None


def _decompose(image, *, model, method, landmarks, rasterizer, prior, progress, occlusion, face, direct_pixels,
               work_pixels, crop, scope, strokes):
    skip = {"mrf"} if method != "mrf" else set()
    if scope != "person":
        skip.add("scope")
    stage = Stages(progress, tuple(s for s in STAGES if s not in skip))
    with stage("load"):
        big = _large_photo(image, direct_pixels)
        if big is None:
            img, alpha, info = load_image(image)
    if model is None:
        model = shipped_model()
    working = None
    with stage("landmarks"):
        if big is None:
            lm = find_landmarks(img, face) if landmarks is None else as_landmarks(landmarks)
        else:                                        # the face on the full photo, solved on a working copy
            samples, info = big
            lm_full = find_landmarks(samples, face) if landmarks is None else as_landmarks(landmarks)
            working, pixels = make_working_copy(samples, lm_full, work_pixels, crop=crop)
            img, alpha, _ = load_image(pixels)
            if info is not None and info.mode == "LA" and img.ndim == 3:
                img = np.ascontiguousarray(img[..., 0])
            lm = working.to_work(lm_full)
    work = img if img.ndim == 3 else img[..., None]
    with stage("pose"):
        pose_fit = fit_face(lm, model.ict_mesh())
    with stage("rasterize"):
        region = rasterize_face(model, pose_fit, lm, img.shape[:2], rasterizer)
    face_values = work.reshape(-1, work.shape[2])[region.face_index]
    R = pose_fit.pose.rotation
    with stage("shbmm"):
        sampler = CanonicalSampler(model, region.uv)
        fit = fit_shbmm(model, face_values, region, R, img.shape[1], prior=prior, sampler=sampler)
    mrf = None
    if method == "mrf":
        with stage("mrf"):
            mrf = _mrf_on_skin(face_values, region, model, R, fit, occlusion=occlusion, sampler=sampler,
                               progress=lambda frac: stage.report("mrf", frac))
    with stage("composite"):
        d = Decomposition(image=img, landmarks=lm, fit=pose_fit, region=region, shbmm=fit, mrf=mrf, method=method,
                          recovered=assemble(img, lm, region, fit, mrf), alpha=alpha, source=info, working=working)
    if scope == "person":
        with stage("scope"):
            d = with_scope(d, "person", model=model, strokes=strokes, rasterizer=rasterizer)
    return replace(d, stage_seconds=tuple(stage.timings.items()))


def with_timing(d: Decomposition, stage: str, seconds: float) -> Decomposition:
    """``d`` with ``seconds`` added to its ``stage``'s time: a new decomposition sharing every part.

    For a stage run outside :func:`decompose`, e.g. the command line's own face detection for ``landmarks``.

    Parameters
    ----------
    d : solver.decomposition.Decomposition
        The decomposition (unchanged).
    stage : str
        The stage's name.
    seconds : float
        Seconds to add to it.

    Returns
    -------
    solver.decomposition.Decomposition
    """
    t = dict(d.stage_seconds)
    t[stage] = t.get(stage, 0.0) + float(seconds)
    return replace(d, stage_seconds=tuple(t.items()))


def delight(decomposition: Decomposition) -> np.ndarray:
    """The delit photo composited into the photo, in the input's layout.

    The face's albedo ``rho`` for ``"mrf"`` (Eq. 20), the delit face of Eq. 13 (the albedo with the photo's
    detail) for ``"shbmm"``; gray stays gray, the alpha channel is re-attached.

    Parameters
    ----------
    decomposition : solver.decomposition.Decomposition
        The decomposition of the photo.

    Returns
    -------
    (H, W), (H, W, 3) or (H, W, 4) float32
        The delit photo, values in [0, 1].

    Raises
    ------
    solver.working.OutOfMemory
        When memory runs out.

    References
    ----------
    Wang et al. 2009, Eq. 13 and Eq. 20.
    """
    d = decomposition
    try:
        C = d.channels
        out = d.image.reshape(-1, C).astype(np.float32).copy()
        m = d.mask.ravel()[d.face_index][:, None]
        out[d.face_index] = composite(out[d.face_index], d.albedo.reshape(-1, C)[d.face_index], m)
        return with_alpha(out.reshape(d.image.shape), d.alpha)
    except MemoryError as exc:
        raise out_of_memory(exc, "to delight this photo") from None


def estimate_lighting(image, **kwargs) -> np.ndarray:
    """The white-balanced lighting of the face in ``image`` (see :func:`decompose`).

    Parameters
    ----------
    image : str, pathlib.Path or array_like
        As for :func:`decompose`.
    **kwargs
        :func:`decompose`'s keyword arguments.

    Returns
    -------
    (9, C) float
        ``decompose(image, **kwargs).lighting``.
    """
    return decompose(image, **kwargs).lighting
