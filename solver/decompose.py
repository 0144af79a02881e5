"""From a photo to albedo, normals and lighting, and back: the public API of Sec. 3.1, 4.2, 5.1 and 6.

:func:`decompose` runs the paper's pipeline on one face, one named stage function each (:data:`STAGES`):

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
7. ``composite`` -- :func:`assemble`: the full-size maps and the white-balanced lighting.

:class:`Stages` reports each stage to a ``progress`` callback (which may cancel the solve) and times it.

:func:`relight`, :func:`delight` then use the relight formulas of :mod:`solver.relighting`, composited into
the whole photo through the face mask, the new shading fading out beyond it (:class:`Halo`): Eq. 22 with the
Gaussian ratio detail for an MRF decomposition, the ratio image of Eq. 16 for an SHBMM one; the albedo
``rho`` of Eq. 20 (MRF) or the delit face of Eq. 13 (SHBMM).

Colour: the model is gray, so the lighting estimated per channel also carries the face's colour. The
estimate is split into ``chroma`` (C,), the face's mean shading per channel relative to their mean, and
``lighting = raw / chroma``, treated as the light itself (white-balanced: the photo's light is taken
to be white). A target lighting is multiplied by the face's ``chroma`` before it is applied, so
``relight(d, d.lighting)`` gives back the photo and a white light keeps the skin colour.
"""

from __future__ import annotations

import functools
import time
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy.ndimage import distance_transform_edt

from .errors import RelightError
from .fit import FaceFit, Pose, fit_face
from .mrf import MrfResult, mrf_refine
from .raster import CanonicalSampler, Raster, rasterize
from .relighting import (SATURATION_LEVEL, SHADOW_LEVEL, blend_ratio, channel_lighting, composite, face_detail,
                         ratio_tint, relight_eq22, relight_normal_ratio, relight_ratio, shading_floor)
from .sh import sh_basis, sh_rotation
from .shbmm import ShbmmResult, fit_weights, shbmm_fit
from .working import DIRECT_PIXELS, WORK_PIXELS, WorkingCopy, make_working_copy, needs_working_copy, out_of_memory

__all__ = ["METHODS", "DEFAULT_METHOD", "STAGES", "NoFaceError", "FaceRegion", "ShbmmFit", "Decomposition",
           "Stages", "load_image", "find_landmarks", "rasterize_face", "face_region", "fit_shbmm", "assemble", "decompose",
           "relight", "delight", "estimate_lighting"]

#: Decomposition methods: ``"mrf"`` (Algorithm 2, the default) refines the ``"shbmm"`` fit (Algorithm 1).
METHODS = ("mrf", "shbmm")
DEFAULT_METHOD = "mrf"
#: Relight modes (:func:`relight`): ``"hybrid"`` (the default for ``"mrf"``: the shading ratio on the
#: recovered geometry, Eq. 22 where the photo lost the face: :meth:`Decomposition.resynthesized`),
#: ``"eq22"`` (the paper's Eq. 22 with the Gaussian ratio detail everywhere on the skin), ``"ratio"``
#: (Eq. 16; the default and only mode for ``"shbmm"``).
RELIGHT_MODES = ("eq22", "ratio", "hybrid")
#: ``"hybrid"``: width of the transition between the shading ratio (W = 1) and Eq. 22 (W = 0), a Gaussian
#: of this sigma as a fraction of the outer-eye-corner distance.
HYBRID_FEATHER = 0.02
#: ``"hybrid"``: a W = 0 piece of skin within this fraction of the eye distance of the face region's border
#: frames the face (hair, a hat brim, background) and is not re-synthesized (:meth:`Decomposition.resynthesized`).
HYBRID_BORDER = 0.1
#: ``"hybrid"``: a W = 0 piece smaller than a square of this side (fraction of the eye distance) is no damage
#: worth re-synthesizing (a nostril, a pore, a strand of hair).
HYBRID_MIN_AREA = 0.1
#: ``"hybrid"``: a dark pixel whose recovered face ``rho E(n; l)`` is below this share of the lit skin's
#: median is in attached shadow, explained by the lighting, and re-synthesized wherever it is.
HYBRID_ATTACHED = 0.3
#: ``"hybrid"``: when more than this share of the skin has W = 0 the light is harsh, and all of it is
#: re-synthesized (measured: 1.4-24 % on the six FFHQ portraits, 32-63 % on Yale B side lights beyond
#: 35 degrees, 7-10 % on its near-frontal ones).
HYBRID_HARSH = 0.3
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
                 "mrf": 0.25, "composite": 0.05}
STAGES = tuple(STAGE_WEIGHTS)


class NoFaceError(RelightError):
    """No face was found in the image."""


@dataclass(frozen=True)
class FaceRegion:
    """Where the posed model covers the photo (the ``rasterize`` stage).

    ``coverage`` H x W bool (pixels the model covers), ``mask`` H x W float32 (the relit region: the
    coverage, relit to its edge; beyond it the :class:`Halo` fades the new shading out), ``face_index``
    (n,) the covered pixels as flat indices into H x W, ``uv`` (n, 2) their texel coordinates, ``skin``
    (n,) bool the pixels of the face's skin whose texels carry a statistical albedo (the rest -- eyes,
    eyebrows, lips, the inner mouth and teeth -- is relit by its shading ratio), ``on_face`` (n,) bool
    the pixels of the face part (skin, eyebrows, lips, eyelids: the model's normals reach them; the rest
    -- eyeballs, the inner mouth, teeth -- takes the mesh's), and ``mesh_normals`` (n, 3) the posed
    mesh's camera-space normals.
    """

    coverage: np.ndarray
    mask: np.ndarray
    face_index: np.ndarray
    uv: np.ndarray
    skin: np.ndarray
    mesh_normals: np.ndarray
    on_face: np.ndarray

    @property
    def skin_index(self) -> np.ndarray:
        """Indices into the face pixels of the skin pixels."""
        return np.flatnonzero(self.skin)


@dataclass(frozen=True)
class Halo:
    """The pixels just beyond the face (``index``, flat into H x W) where the new shading fades out:
    ``normals`` (m, 3) the face's normals carried outward (a normalized Gaussian convolution, then an
    edge-aware guided filter with the photo as guide), ``weight`` (m,) in (0, 1], 1 at the face's edge
    falling to 0 at :data:`HALO_REACH`. They are relit by the shading ratio on those normals, so no
    edge shows where the model ends (:func:`halo_of`)."""

    index: np.ndarray
    normals: np.ndarray
    weight: np.ndarray


@dataclass(frozen=True)
class ShbmmFit:
    """Algorithm 1's result (the ``shbmm`` stage): ``result`` (gamma, raw lighting (9, C), iterations,
    convergence, RMS history), ``sample`` the indices into the face pixels it was fitted on, ``shb``
    (n, 9) the fitted basis ``b = b_mean + B gamma`` at every face pixel (camera space), ``normals``
    (n, 3) the unit normals it implies."""

    result: ShbmmResult
    sample: np.ndarray
    shb: np.ndarray
    normals: np.ndarray

    @property
    def fit_pixels(self) -> int:
        return int(self.sample.size)


@dataclass
class Decomposition:
    """What :func:`decompose` recovers from one photo. Arrays are full-size unless noted.

    The stage results: ``landmarks`` (68, 2), ``pose_fit`` (:class:`solver.fit.FaceFit`: pose, identity
    and expression weights, landmark residuals), ``region`` (:class:`FaceRegion`), ``shbmm``
    (:class:`ShbmmFit`), ``mrf`` (:class:`solver.mrf.MrfResult`, or None for ``method="shbmm"``).

    Assembled from them: ``image`` H x W or H x W x C float32 (colour channels only; ``alpha`` kept
    aside), ``albedo`` (same shape as ``image``: the MRF's ``rho`` of Eq. 20 or the delit face of Eq. 13,
    white-balanced, 0 outside the face, **clipped to [0, 1]** like every image of the package: what
    :func:`delight`, ``--save-maps``' albedo.png and the app's albedo view show; a value of 1 means "at
    least 1": the reflectance the photo implies is brighter than white there, mostly on the non-skin parts,
    whose albedo is the photo over the shading, ``I / E(n; l)``, where that shading is small, and in Eq. 13's
    division by a small shading), ``reflectance`` (the same, unclipped: what Eq. 22 renders with,
    :func:`solver.relighting.maps_from_decomposition`'s albedo map, so relit pixels never depend on the
    clipping; None for a decomposition made without it: ``albedo`` then), ``normals`` H x W x 3
    camera-space unit normals (0 outside), ``lighting`` (9, C) white-balanced lighting, ``chroma`` (C,), ``shb`` the fitted SH basis values
    (n, 9) at the face pixels, ``timings`` seconds per stage, ``source`` the ImageInfo of a file input,
    ``ratio_weight`` (n,) in [0, 1] or None: where the face is relit by the shading ratio on its normals
    (:func:`solver.relighting.relight_normal_ratio`: the photo's own texture under the new shading, for
    parts without a statistical albedo) instead of the method's formula.
    """

    image: np.ndarray
    landmarks: np.ndarray
    pose_fit: FaceFit
    region: FaceRegion
    shbmm: ShbmmFit
    mrf: MrfResult | None
    method: str
    albedo: np.ndarray
    normals: np.ndarray
    lighting: np.ndarray
    chroma: np.ndarray
    shb: np.ndarray
    timings: dict = field(default_factory=dict)
    alpha: np.ndarray | None = None
    source: object = None
    ratio_weight: np.ndarray | None = None
    halo: "Halo | None" = None
    #: For a photo of more than :data:`solver.working.DIRECT_PIXELS` pixels: how the working copy it was solved on
    #: (``image`` and every map here) maps to the full photo, with the photo's samples
    #: (:class:`solver.working.WorkingCopy`; :func:`solver.working.full_resolution` relights the full photo);
    #: None when the photo was solved at its own size.
    working: "WorkingCopy | None" = None
    #: The white-balanced reflectance before ``albedo``'s clipping to [0, 1] (see the class text; None: ``albedo``).
    reflectance: np.ndarray | None = None
    #: What is relit: ``"face"`` (the face and the :class:`Halo` fading beyond it) or ``"person"`` (the whole
    #: person in ``matte``; ``halo`` then covers the person outside the face, :func:`solver.person.with_scope`).
    scope: str = "face"
    #: The person's automatic alpha matte (H x W float32 in [0, 1], :func:`solver.person.person_matte`), or
    #: None before the person scope was asked for; ``matte_strokes`` the user's brush strokes painted on it
    #: (:func:`solver.person.apply_strokes`, in this image's pixels); :attr:`person_alpha` the result.
    matte: np.ndarray | None = None
    matte_strokes: tuple = ()
    #: The face's own fading halo while ``scope`` is ``"person"`` (so the face scope comes back without a solve).
    face_halo: "Halo | None" = None
    #: What relighting derives from the decomposition alone, computed once (:meth:`_derived`); not compared.
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    @property
    def person_alpha(self) -> np.ndarray | None:
        """The person's matte with the user's strokes (H x W float32), or None without a matte."""
        if self.matte is None:
            return None
        if not self.matte_strokes:
            return self.matte
        from .person import apply_strokes

        return self._derived("person_alpha", lambda: apply_strokes(self.matte, list(self.matte_strokes)))

    def _derived(self, key, compute):
        """``compute()`` once per ``key``: the relight weights, the ratio's guard and tint basis depend on the
        decomposition only, not on the lighting, so a new light (a slider drag, a batch of presets) reuses
        them. (``dataclasses.replace`` gives a fresh cache; a decomposition unpickled from before the
        field existed gets one here.)"""
        cache = self.__dict__.setdefault("_cache", {})
        if key not in cache:
            cache[key] = compute()
        return cache[key]

    @property
    def pose(self) -> Pose:
        return self.pose_fit.pose

    @property
    def full_landmarks(self) -> np.ndarray:
        """The landmarks (68, 2) in the full photo's pixels (``landmarks`` itself unless solved on a working copy)."""
        return self.landmarks if self.working is None else self.working.to_full(self.landmarks)

    @property
    def full_pose(self) -> Pose:
        """The pose in the full photo's pixels (``pose`` itself unless solved on a working copy)."""
        return self.pose if self.working is None else self.working.pose_to_full(self.pose)

    @property
    def mask(self) -> np.ndarray:
        return self.region.mask

    @property
    def coverage(self) -> np.ndarray:
        return self.region.coverage

    @property
    def face_index(self) -> np.ndarray:
        return self.region.face_index

    @property
    def rho(self) -> np.ndarray | None:
        """``"mrf"``: the albedo rho (n, C) of Eq. 20 as fitted (raw, not white-balanced), else None."""
        return None if self.mrf is None else self.mrf.albedo

    @property
    def weights(self) -> np.ndarray | None:
        """``"mrf"``: the weights W (n, C) it used (0: shadow, saturated, occluded), else None."""
        return None if self.mrf is None else self.mrf.weights

    @property
    def iterations(self) -> int:
        """Iterations of the method's fit: Algorithm 2's for ``"mrf"``, Algorithm 1's for ``"shbmm"``."""
        return self.shbmm.result.iterations if self.mrf is None else self.mrf.iterations

    @property
    def converged(self) -> bool:
        return self.shbmm.result.converged if self.mrf is None else self.mrf.converged

    @property
    def channels(self) -> int:
        return 1 if self.image.ndim == 2 else self.image.shape[2]

    @property
    def raw_lighting(self) -> np.ndarray:
        """The lighting as fitted per channel (``lighting * chroma``), which reproduces the photo."""
        return self.lighting * self.chroma[None, :]

    def target(self, lighting) -> np.ndarray:
        """A target lighting as raw per-channel coefficients (9, C) for this face: validated and given
        one column per channel by :func:`solver.relighting.channel_lighting`, then times ``chroma``."""
        return channel_lighting(lighting, self.channels) * self.chroma[None, :]

    def shading(self, lighting=None) -> np.ndarray:
        """The face rendered without detail, per covered pixel (n, C), under the face's raw lighting or a
        target lighting: ``b . l`` (Eq. 10) for ``"shbmm"``, ``rho h(n) . l`` (Eq. 22) for ``"mrf"``."""
        L = self.raw_lighting if lighting is None else self.target(lighting)
        if self.mrf is not None:
            return relight_eq22(self.mrf.albedo, self.normals.reshape(-1, 3)[self.face_index], L)
        return self.shb @ L

    @property
    def relight_mode(self) -> str:
        """The default relight mode of the decomposition's method (:data:`RELIGHT_MODES`): ``"hybrid"`` for
        ``"mrf"`` (the photo's own pixels under the new shading, Eq. 22 where the photo lost the face),
        ``"ratio"`` (Eq. 16) for ``"shbmm"``."""
        return "hybrid" if self.mrf is not None else "ratio"

    def check_mode(self, mode: str | None) -> str:
        """``mode`` (None: :attr:`relight_mode`) checked against the method; one-line RelightError."""
        mode = self.relight_mode if mode is None else mode
        if mode not in RELIGHT_MODES:
            raise RelightError(f"unknown relight mode {mode!r}; available: {', '.join(RELIGHT_MODES)}")
        if self.mrf is None and mode != "ratio":
            raise RelightError(f"relight mode {mode!r} needs an mrf decomposition (shbmm relights by its "
                               f"ratio, Eq. 16)")
        return mode

    def relight_weights(self, mode: str | None = None) -> np.ndarray | None:
        """(n,) in [0, 1]: where a relight in ``mode`` uses the shading ratio on the normals
        (:func:`solver.relighting.relight_normal_ratio`) instead of the mode's formula, or None for
        nowhere: the non-skin parts (:attr:`ratio_weight`), and in ``"hybrid"`` every pixel but the damage
        Eq. 22 re-synthesizes (:meth:`resynthesized`), with a Gaussian transition of :data:`HYBRID_FEATHER`
        into it."""
        mode = self.check_mode(mode)
        if mode != "hybrid":
            return self.ratio_weight
        return self._derived(("relight_weights", mode), self._hybrid_weights)

    def _hybrid_weights(self) -> np.ndarray:
        keep = (~self.resynthesized()).astype(np.float64)
        iod = float(np.linalg.norm(self.landmarks[36] - self.landmarks[45]))
        sigma = HYBRID_FEATHER * iod
        if sigma > 0.3 and keep.min() < 1.0:
            blur = _face_blur(self.region, self.image.shape[:2], np.stack([keep, np.ones_like(keep)], axis=1),
                              sigma)
            keep = np.minimum(keep, blur[:, 0] / np.maximum(blur[:, 1], 1e-6))
        k = np.clip(keep, 0.0, 1.0)
        if self.ratio_weight is not None:
            k = np.maximum(k, self.ratio_weight)
        return k.astype(np.float32)

    def resynthesized(self) -> np.ndarray:
        """(n,) bool: the damage that ``"hybrid"`` relights by Eq. 22 (for ``"mrf"``; all False otherwise).

        The skin pixels the MRF gave W = 0 by its thresholds in some channel (shadowed below 15/255 or
        saturated above 240/255; not those only its occlusion test flags), less the specks (a binary
        opening of :data:`HYBRID_FEATHER` radius), that are either

        * *explained by the lighting*: a channel below 15/255 where the recovered face under the
          estimated light, ``rho E(n; l)``, is below :data:`HYBRID_ATTACHED` of its median over the
          reliable skin (an attached shadow: the dark side of a side-lit face, which the shading ratio
          cannot bring back to light), or
        * in a connected piece *inside* the face: at least :data:`HYBRID_MIN_AREA` squared, and not
          within :data:`HYBRID_BORDER` of the face region's border (a cast shadow, a highlight or an
          black occluder on the face).

        When more than :data:`HYBRID_HARSH` of the skin lost its data, the light is harsh (a strong side or
        top light, the Yale B subsets 4-5) and all of it is re-synthesized, as the paper's Eq. 22 does.
        Otherwise the rest -- dark pieces that reach the border where the lit face says they should be bright:
        hair over the forehead, a hat brim, a collar, the background below the jaw that the model's
        region covers -- keeps its own texture under the shading ratio, and is never painted over with a
        model albedo. Distances are fractions of the eye distance (outer corners)."""
        return self._derived("resynthesized", self._resynthesized)

    def _resynthesized(self) -> np.ndarray:
        n = self.face_index.size
        if self.mrf is None:
            return np.zeros(n, dtype=bool)
        from scipy.ndimage import binary_dilation, label

        H, W = self.image.shape[:2]
        C = self.channels
        iod = float(np.linalg.norm(self.landmarks[36] - self.landmarks[45]))
        I = self.image.reshape(-1, C)[self.face_index]
        skin = self.region.skin
        # the photo lost the face: below 15/255 or above 240/255 in some channel (the MRF's thresholds; what
        # only its occlusion test flags is most likely an object in front of the face, a hand or a
        # microphone, and is as often a false alarm on clean skin: 2-17 % of it; it keeps its texture)
        unreliable = skin & ((I < SHADOW_LEVEL) | (I > SATURATION_LEVEL)).any(axis=1)
        predicted = self.mrf.albedo * (sh_basis(self.normals.reshape(-1, 3)[self.face_index]) @ self.raw_lighting)
        lit = skin & ~unreliable
        level = np.median(predicted[lit], axis=0) if lit.any() else np.full(C, np.inf)
        explained = unreliable & ((I < SHADOW_LEVEL) & (predicted < HYBRID_ATTACHED * level)).any(axis=1)
        bad = np.zeros(H * W, dtype=bool)
        bad[self.face_index] = unreliable
        r = max(1, int(round(HYBRID_FEATHER * iod)))
        yy, xx = np.mgrid[-r:r + 1, -r:r + 1]
        disk = (xx * xx + yy * yy) <= r * r
        bad = _binary_opening(bad.reshape(H, W), disk)
        out = np.zeros(H * W, dtype=bool)
        if bad.any():
            labels, count = label(bad, structure=np.ones((3, 3), dtype=bool))
            reach = max(1, int(round(HYBRID_BORDER * iod)))
            framing = np.unique(labels[binary_dilation(~self.coverage, iterations=reach) & bad])
            sizes = np.bincount(labels.ravel(), minlength=count + 1)
            small = np.flatnonzero(sizes < (HYBRID_MIN_AREA * iod) ** 2)
            out = (bad & ~np.isin(labels, np.concatenate([framing[framing > 0], small]))).ravel()
        ex = np.zeros(H * W, dtype=bool)
        harsh = skin.any() and unreliable.sum() > HYBRID_HARSH * skin.sum()
        ex[self.face_index] = unreliable if harsh else explained
        ex = _binary_opening(ex.reshape(H, W), disk).ravel()
        return (out | ex)[self.face_index]

    def mean_basis(self) -> np.ndarray:
        """(9,) the mean SH basis ``h(n)`` of the face's normals (the tint of the shading ratio,
        :func:`solver.relighting.ratio_tint`)."""
        return self._derived("mean_basis",
                             lambda: sh_basis(self.normals.reshape(-1, 3)[self.face_index]).mean(axis=0))

    def normal_ratio_eps(self) -> np.ndarray:
        """(C,) guard of the shading ratio on the normals: 2 % of the 95th percentile of the source
        irradiance ``E(n; l_s)`` over the face (the rule of Eq. 16's guard)."""
        def compute():
            n = self.normals.reshape(-1, 3)[self.face_index]
            return shading_floor(sh_basis(n) @ self.raw_lighting, 0.02)[0]
        return self._derived("normal_ratio_eps", compute)


def _binary_opening(mask, structure) -> np.ndarray:
    """``scipy.ndimage.binary_opening(mask, structure)`` (outside the image counts as False), by OpenCV's
    erode and dilate: the same pixels, 40x faster for a disc of radius 8 at 1 MP (scipy's binary
    morphology visits the whole structure at every pixel)."""
    import cv2

    k = np.asarray(structure, dtype=np.uint8)
    m = np.ascontiguousarray(mask, dtype=bool).view(np.uint8)
    border = {"borderType": cv2.BORDER_CONSTANT, "borderValue": 0}
    return cv2.dilate(cv2.erode(m, k, **border), k, **border).astype(bool)


# --------------------------------------------------------------------------------------------------------------
# progress, cancellation and timing

class Stages:
    """Reports and times the stages of one solve.

    ``with stages("pose"): ...`` calls ``progress(stage, fraction)`` as the stage starts (``fraction`` in
    [0, 1), the share of the work done, weighted by :data:`STAGE_WEIGHTS` over the stages that run) and
    records the stage's seconds in ``timings``; ``stages.report("mrf", within)`` reports progress inside a
    stage. ``progress`` may raise :class:`solver.errors.Cancelled`, which propagates to the caller.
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
    """``(colour float32 array H x W or H x W x 3, alpha H x W or None, ImageInfo or None)`` of a path
    (:func:`solver.io.read_image`) or an array (:func:`solver.io.as_float_image`)."""
    from .io import as_float_image, read_image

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
    """The 68 landmarks of face ``face`` (0: the largest) of :func:`solver.landmarks.find_faces` in ``img``;
    raises :class:`NoFaceError` when there is none, :class:`RelightError` when ``face`` is out of range.

    Faces under strong side light score below dlib's default threshold, so when none is found a weaker
    detection is accepted: down to :data:`WEAK_SCORE` anywhere, and down to :data:`CROP_SCORE` when it
    fills a tight crop (Yale B). False detections on these photos score about -0.9 to -1.0 and are small.
    """
    from .landmarks import find_faces, pick_face

    faces = find_faces(img, weak_score=WEAK_SCORE, crop_score=CROP_SCORE)
    if not faces:
        raise NoFaceError("no face found in the image")
    return pick_face(faces, face).landmarks


def rasterize_face(model, fit: FaceFit, landmarks, shape, rasterizer=None) -> FaceRegion:
    """The posed model mesh rasterized into an image of ``shape`` (H, W) by ``rasterizer`` (default
    :func:`solver.raster.rasterize`). Raises :class:`NoFaceError` when fewer than 50 pixels are covered.

    The ICT mesh of the fitted identity and expression (:class:`solver.fit.FaceFit`), split at UV seams,
    its front-facing triangles; the face region is every part but the head and neck (the face skin, eye
    sockets and eyeballs, the mouth socket, gums and teeth: where the mouth or eyes are open, the z-buffer
    shows those); ``skin`` is the face part's texels outside the eyebrow, eye and lip regions of
    :func:`solver.model.uv.region_labels`.
    """
    region = face_region(model, fit.pose, fit.mesh_vertices(model.ict_mesh()), shape, rasterizer)
    if region.face_index.size < 50:
        raise NoFaceError("the face is too small or outside the image (fewer than 50 face pixels)")
    return region


def face_region(model, pose: Pose, vertices, shape, rasterizer=None) -> FaceRegion:
    """The :class:`FaceRegion` of the model's mesh with ``vertices`` (V, 3) (model frame) posed by ``pose``
    in an image of ``shape``: what :func:`rasterize_face` computes for a fit (and
    :func:`solver.synthetic.render_face` for a known shape). Its front-facing triangles but the head and
    neck's are rasterized with their texel coordinates and camera-space vertex normals."""
    from .model.ict import PART_NAMES
    from .model.uv import REGION_NAMES, vertex_normals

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
    """Mean (N, 9) and components (K, N, 9) of the SH basis, rotated into camera space by the head
    rotation ``R``: ``H(R n) = D(R) H(n)`` (:func:`solver.sh.sh_rotation`)."""
    N = model.n_pixels
    D = sh_rotation(R)
    mean = model.shb.mean.reshape(N, 9) @ D.T
    comps = model.shb.components.reshape(-1, N, 9) @ D.T
    return mean, comps


def fit_shbmm(model, face_values, region: FaceRegion, R, width: int, *, prior: float = 1e-3,
              sampler: CanonicalSampler | None = None) -> ShbmmFit:
    """Algorithm 1 on a regular subsample (at most :data:`MAX_FIT_PIXELS`) of the face pixels inside the
    feather (the rim may be background). ``face_values`` (n, C) the photo at the face pixels, ``R`` the
    head rotation, ``width`` the photo's width (for the subsample grid), ``sampler`` the
    :class:`solver.raster.CanonicalSampler` of ``region.uv`` (made when None)."""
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


def assemble(img, landmarks, pose_fit, region: FaceRegion, fit: ShbmmFit, mrf: MrfResult | None,
             method: str) -> Decomposition:
    """The :class:`Decomposition` of the stage results: white-balanced lighting and the full-size albedo
    (``rho`` of Eq. 20 for MRF, the delit face of Eq. 13 for SHBMM) and normals maps.

    Pixels outside the skin (eyes, eyebrows, lips, the inner mouth) take the posed mesh's normals,
    the albedo ``I / E(n; l)`` (the photo under the estimated lighting's shading removed) and a
    ``ratio_weight`` of 1, feathered over a few pixels into the skin, so they are relit by their shading
    ratio and keep their own texture; the colour balance ``chroma`` is taken over the skin."""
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
    inner = ~region.on_face                          # eyeballs, the inner mouth, teeth: the mesh's normals
    nrm[inner] = _smooth_normals(region, (H, W), landmarks)[inner]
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
    return Decomposition(
        image=img, landmarks=landmarks, pose_fit=pose_fit, region=region, shbmm=fit, mrf=mrf, method=method,
        albedo=clipped, normals=normals.reshape(H, W, 3),
        lighting=raw / chroma[None, :], chroma=chroma, shb=shb.astype(np.float32), ratio_weight=ratio_weight,
        halo=halo, reflectance=reflectance)


#: Width of the ratio weight's ramp from the non-skin parts into the skin, as a fraction of the
#: outer-eye-corner distance (a Gaussian of that sigma, kept at 1 on the parts themselves).
RATIO_FEATHER = 0.08
#: Smoothing of the mesh normals that shade the non-skin parts (Gaussian sigma, fraction of the
#: outer-eye-corner distance): the shading ratio of teeth, eyeballs and the inner mouth follows the
#: low-frequency shape, not each tooth's facets, which the fitted mesh does not place exactly.
NORMAL_SMOOTHING = 0.08


def _smooth_normals(region: FaceRegion, shape, landmarks) -> np.ndarray:
    """(n, 3) the posed mesh's normals, Gaussian-smoothed in the image (:data:`NORMAL_SMOOTHING`, over the
    face's pixels only: a normalized convolution) and renormalized."""
    sigma = NORMAL_SMOOTHING * float(np.linalg.norm(landmarks[36] - landmarks[45]))
    if sigma <= 0.3:
        return region.mesh_normals
    values = np.concatenate([region.mesh_normals, np.ones((region.face_index.size, 1))], axis=1)
    blur = _face_blur(region, shape, values, sigma)
    n = blur[:, :3] / np.maximum(blur[:, 3:], 1e-6)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def _face_blur(region: FaceRegion, shape, values, sigma: float) -> np.ndarray:
    """Per face pixel values (n, K) Gaussian-blurred in the image (0 outside the face), back at the face
    pixels. ``cv2.GaussianBlur`` on the face's bounding box plus 3 sigma (scipy.ndimage is several
    times slower at these widths); a wide blur runs on a copy scaled down to about 4 pixels per sigma
    (``cv2.resize``, area down, bilinear up), which keeps the low frequencies it passes."""
    import cv2

    H, W = shape
    rows, cols = np.divmod(region.face_index, W)
    m = int(np.ceil(3 * sigma))
    y0, y1 = max(int(rows.min()) - m, 0), min(int(rows.max()) + m + 1, H)
    x0, x1 = max(int(cols.min()) - m, 0), min(int(cols.max()) + m + 1, W)
    K = values.shape[1]
    h, w = y1 - y0, x1 - x0
    img = np.zeros((h, w, K), dtype=np.float32)
    img[rows - y0, cols - x0] = values
    f = min(1.0, 4.0 / sigma)
    if f < 0.5:
        size = (max(2, int(round(w * f))), max(2, int(round(h * f))))
        small = cv2.resize(img, size, interpolation=cv2.INTER_AREA).reshape(size[1], size[0], K)
        s = sigma * small.shape[1] / w
        k = 2 * int(np.ceil(3 * s)) + 1
        blur = np.stack([cv2.GaussianBlur(small[..., j], (k, k), s, borderType=cv2.BORDER_CONSTANT)
                         for j in range(K)], axis=-1)
        out = cv2.resize(blur, (w, h), interpolation=cv2.INTER_LINEAR).reshape(h, w, K)
    else:
        k = 2 * m + 1
        out = np.stack([cv2.GaussianBlur(img[..., j], (k, k), sigma, borderType=cv2.BORDER_CONSTANT)
                        for j in range(K)], axis=-1)
    return out[rows - y0, cols - x0].astype(np.float64)


def _ratio_weight(region: FaceRegion, shape, landmarks) -> np.ndarray:
    """(n,) weight of the shading-ratio relight: 1 on the non-skin pixels, a Gaussian ramp into the skin
    (:data:`RATIO_FEATHER`), so the two relights meet without an edge."""
    other = (~region.skin).astype(np.float64)
    sigma = RATIO_FEATHER * float(np.linalg.norm(landmarks[36] - landmarks[45]))
    if sigma <= 0.3:
        return other.astype(np.float32)
    soft = _face_blur(region, shape, other[:, None], sigma)[:, 0]
    return np.clip(np.maximum(soft, other), 0.0, 1.0).astype(np.float32)


def halo_of(img, region: FaceRegion, normals, landmarks) -> Halo | None:
    """The :class:`Halo` of a face: the pixels within :data:`HALO_REACH` outside its coverage, the face's
    ``normals`` (n, 3) extended to them and their fade weight.

    The normals are extended by a normalized Gaussian convolution (:data:`HALO_SMOOTHING`) of the face's
    normals, then smoothed edge-aware with ``cv2.ximgproc.guidedFilter`` guided by the photo, so the
    extension follows the hair, ears and neck next to the face rather than crossing into the background
    evenly; the weight is a smoothstep of the distance from the face, guided the same way. Both are
    low-frequency, so they are computed on a copy of the face's surroundings scaled to about
    :data:`HALO_IOD_PX` pixels between the eyes and brought back by bilinear interpolation.
    """
    import cv2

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
              crop: bool = True) -> Decomposition:
    """Recover lighting, SH basis parameters, albedo and normals of the face in ``image``.

    Parameters
    ----------
    image : path, or array (uint8, uint16, or float in [0, 1]; H x W or H x W x C with C in 1, 3, 4)
    model : a :class:`solver.model.FaceModel` (default: the shipped model)
    method : ``"mrf"`` (default: Algorithm 2, :func:`solver.mrf.mrf_refine` after Algorithm 1) or
        ``"shbmm"`` (Algorithm 1 alone)
    landmarks : (68, 2) landmarks to use instead of detecting them
    rasterizer : callable with the signature of :func:`solver.raster.rasterize` (e.g. the GL one)
    prior : weight of the Gaussian prior on gamma in Algorithm 1 (0: the paper's plain least squares)
    progress : optional callable ``progress(stage, fraction)``, called as each stage of :data:`STAGES`
        starts (``fraction`` in [0, 1), the share of the work done); it may raise
        :class:`solver.errors.Cancelled` to stop the solve, which then propagates to the caller.
    occlusion : ``"mrf"`` only: also leave out pixels the regional texture model cannot explain
        (occluders), see :mod:`solver.mrf`
    face : which detected face to solve when ``landmarks`` is None (0: the largest; :func:`find_landmarks`;
        out of range: :class:`RelightError`)

    direct_pixels, work_pixels : a photo of more than ``direct_pixels`` pixels (None: never) is solved on a
        working copy of at most ``work_pixels`` (:mod:`solver.working`: the face's crop, scaled down; the
        decomposition is then in its pixels, ``d.working`` maps it to the photo; ``landmarks`` are given
        in the photo's pixels)
    crop : for a working copy: the face's crop (True, the default; the command line's) or the whole photo
        scaled down to at most ``work_pixels`` (False; the desktop app's, so its views show the whole photo)

    Raises :class:`NoFaceError` when no face is found, :class:`solver.errors.ImageError` for an
    unreadable image, :class:`RelightError` for an unknown method or bad landmarks, and
    :class:`solver.working.OutOfMemory` (a one-line RelightError) when memory runs out.
    """
    if method not in METHODS:
        raise RelightError(f"unknown method {method!r}; available: {', '.join(METHODS)}")
    try:
        return _decompose(image, model=model, method=method, landmarks=landmarks, rasterizer=rasterizer,
                          prior=prior, progress=progress, occlusion=occlusion, face=face,
                          direct_pixels=direct_pixels, work_pixels=work_pixels, crop=crop)
    except MemoryError as exc:
        raise out_of_memory(exc, "to solve this photo") from None


def _large_photo(image, direct_pixels):
    """``(samples, ImageInfo or None)`` of a photo of more than ``direct_pixels`` pixels (a path: its header
    says, then :func:`solver.io.read_samples`; an array: as it is, validated), or None for any other."""
    from .io import as_float_image, image_pixels, read_samples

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
               work_pixels, crop=True):
    from .landmarks import as_landmarks

    stage = Stages(progress, STAGES if method == "mrf" else tuple(s for s in STAGES if s != "mrf"))
    with stage("load"):
        big = _large_photo(image, direct_pixels)
        if big is None:
            img, alpha, info = load_image(image)
    if model is None:
        model = _shipped_model()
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
        d = assemble(img, lm, pose_fit, region, fit, mrf, method)
    d.timings, d.alpha, d.source, d.working = stage.timings, alpha, info, working
    return d


@functools.lru_cache(maxsize=1)
def _shipped_model():
    from .model import load_model

    return load_model()


# --------------------------------------------------------------------------------------------------------------
# relighting and delighting a decomposition

def _composite(d: Decomposition, face_values) -> np.ndarray:
    """The photo with ``face_values`` (n, C) blended in through the face mask, in the input's
    layout (gray stays gray; the alpha channel is re-attached)."""
    C = d.channels
    out = d.image.reshape(-1, C).astype(np.float32).copy()
    m = d.mask.ravel()[d.face_index][:, None]
    out[d.face_index] = composite(out[d.face_index], face_values, m)
    return with_alpha(out.reshape(d.image.shape), d.alpha)


def with_alpha(image, alpha) -> np.ndarray:
    """``image`` (H x W or H x W x 3) with an alpha channel re-attached (RGBA; gray + alpha is written
    as RGBA with equal R, G, B), or ``image`` itself when ``alpha`` is None."""
    if alpha is None:
        return image
    rgb = image if image.ndim == 3 else np.repeat(image[..., None], 3, axis=2)
    return np.dstack([rgb, alpha])


def relight(decomposition: Decomposition, lighting, *, detail: bool = True, mode: str | None = None) -> np.ndarray:
    """The photo relit to ``lighting`` (shape (9,), (9, 1) or (9, 3)), same shape as the input.

    ``mode`` (:data:`RELIGHT_MODES`; None: the method's own):

    * ``"hybrid"`` (the default for ``"mrf"``): the shading ratio on the recovered geometry,
      ``I (E(n; l_t) + eps) / (E(n; l_s) + eps)`` with the MRF's normals and lighting, which keeps the photo
      (its own lighting gives it back exactly), except where the photo lost the face
      (:meth:`Decomposition.resynthesized`: a cast shadow, highlight or occluder inside the face, an
      attached shadow, a harsh light's dark side), which Eq. 22 with the detail re-synthesizes, so those
      shadows are still removed; a soft transition between them (:meth:`Decomposition.relight_weights`);
    * ``"eq22"`` (the paper's): Eq. 22, ``rho sum_i h_i(n) l'_i`` with the recovered albedo and normals on
      all the skin, times (``detail``) the ratio of the photo to its Gaussian-smoothed self (Sec. 7.1; the
      kernel scales with the face: :func:`solver.relighting.detail_kernel`);
    * ``"ratio"`` (``"shbmm"``): with ``detail`` the ratio image of Eq. 16, ``I_r = I_s (b . l_t) /
      (b . l_s)``, which keeps every detail of the photo; without it, the SHBMM rendering ``b . l_t``
      (Eq. 10). Both shadings get ``eps`` = 2% of the source shading's 95th percentile added, so deep
      shadows are not amplified into noise and the photo's own lighting gives the photo back exactly.

    With ``detail``, pixels with a relight weight (the non-skin parts, and the reliable ones
    in ``"hybrid"``) are blended toward the shading ratio on the normals. Exactly what the renderer draws
    for :func:`solver.relighting.maps_from_decomposition` of the same mode; the formulas are those of
    :mod:`solver.relighting`.
    """
    try:
        return _relight(decomposition, lighting, detail=detail, mode=mode)
    except MemoryError as exc:
        raise out_of_memory(exc, "to relight this photo") from None


def _relight(decomposition: Decomposition, lighting, *, detail: bool, mode: str | None) -> np.ndarray:
    d = decomposition
    mode = d.check_mode(mode)
    target = d.target(lighting)
    if mode in ("eq22", "hybrid"):           # Eq. 22, times the Gaussian ratio image of Sec. 7.1
        n = d.normals.reshape(-1, 3)[d.face_index]
        dr = d._derived("face_detail", lambda: face_detail(d.image, d.face_index)) if detail else None
        face = relight_eq22(d.mrf.albedo, n, target, dr)
    elif detail:                             # Eq. 16
        I = d.image.reshape(-1, d.channels)[d.face_index]
        face = relight_ratio(I, d.shb, target, d.raw_lighting, shading_floor(d.shading(), 0.02))
    else:                                    # Eq. 10
        face = d.shb @ target
    tint = ratio_tint(d.mean_basis(), target, d.raw_lighting)       # the light's colour change
    k = d.relight_weights(mode)
    if k is not None and np.any(k > 0):
        I = d.image.reshape(-1, d.channels)[d.face_index]
        n = d.normals.reshape(-1, 3)[d.face_index]
        face = blend_ratio(face, relight_normal_ratio(I, n, target, d.raw_lighting, d.normal_ratio_eps(), tint), k)
    out = _composite(d, face.astype(np.float32))
    if d.halo is not None:                   # the new shading carried on beyond the face, fading out
        h = d.halo
        flat = out.reshape(-1, out.shape[-1]) if out.ndim == 3 else out.reshape(-1, 1)
        C = d.channels
        I = d.image.reshape(-1, C)[h.index]
        ratio = relight_normal_ratio(I, h.normals, target, d.raw_lighting, d.normal_ratio_eps(), tint)
        flat[h.index, :C] = composite(I, ratio.astype(np.float32), h.weight[:, None])
    return out


def delight(decomposition: Decomposition) -> np.ndarray:
    """The delit photo composited into the photo: the face's albedo ``rho`` for ``"mrf"`` (Eq. 20), the
    delit face of Eq. 13 (the albedo with the photo's detail) for ``"shbmm"``."""
    d = decomposition
    try:
        return _composite(d, d.albedo.reshape(-1, d.channels)[d.face_index])
    except MemoryError as exc:
        raise out_of_memory(exc, "to delight this photo") from None


def estimate_lighting(image, **kwargs) -> np.ndarray:
    """The white-balanced lighting (9, C) of the face in ``image`` (see :func:`decompose`)."""
    return decompose(image, **kwargs).lighting
