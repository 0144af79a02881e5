"""What :func:`solver.decompose` recovers from one photo: a frozen :class:`Decomposition` of typed parts.

Each stage of the solve (:data:`solver.decompose.STAGES`) gives one part, and no part is changed after it is
made (``dataclasses.replace`` makes a new decomposition that shares the parts it keeps):

* ``fit`` -- :class:`solver.fit.FaceFit`: pose, identity and expression by Eq. 3 (the ``pose`` stage);
* ``region`` -- :class:`FaceRegion`: where the posed model covers the photo (``rasterize``);
* ``shbmm`` -- :class:`ShbmmFit`: Algorithm 1 (``shbmm``);
* ``mrf`` -- :class:`solver.mrf.MrfResult` of Algorithm 2, or None for ``method="shbmm"`` (``mrf``);
* ``recovered`` -- :class:`Recovered`: the full-size albedo and normals maps, the white-balanced lighting
  and the face's own fading :class:`Halo` (``composite``);
* ``scope`` -- :class:`Scope`: what a relight changes, the face or the whole person in its matte (``scope``);
* ``working`` -- the :class:`solver.working.WorkingCopy` a large photo was solved on, or None;
* ``timings`` -- seconds per stage (read-only).

What a relight mode derives from a decomposition (the hybrid's weights, the shading ratio's guard) lives with
that mode in :mod:`solver.relight`. Array conventions as in :mod:`solver`.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType
from typing import Mapping

import numpy as np

from .fit import FaceFit, Pose
from .lighting import channel_lighting
from .mrf import MrfResult
from .sh import sh_basis
from .shbmm import ShbmmResult
from .working import WorkingCopy

__all__ = ["SCOPES", "FaceRegion", "Halo", "ShbmmFit", "Recovered", "Scope", "FACE_SCOPE", "Decomposition"]

#: What a relight changes: the face (and the halo fading beyond it), or the whole person in the matte.
SCOPES = ("face", "person")


@dataclass(frozen=True, eq=False)
class FaceRegion:
    """Where the posed model covers the photo (the ``rasterize`` stage).

    Attributes
    ----------
    coverage : (H, W) bool
        The pixels the model covers.
    mask : (H, W) float32
        The relit region: the coverage, relit to its edge (beyond it the :class:`Halo` fades the new shading
        out).
    face_index : (n,) int
        The covered pixels as flat indices into H x W.
    uv : (n, 2) float
        Their texel coordinates.
    skin : (n,) bool
        The pixels of the face's skin whose texels carry a statistical albedo (the rest -- eyes, eyebrows,
        lips, the inner mouth and teeth -- is relit by its shading ratio).
    mesh_normals : (n, 3) float
        The posed mesh's camera-space normals.
    on_face : (n,) bool
        The pixels of the face part (skin, eyebrows, lips, eyelids: the model's normals reach them; the rest
        -- eyeballs, the inner mouth, teeth -- takes the mesh's).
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
        """(k,) int: indices into the face pixels of the skin pixels (``flatnonzero(skin)``)."""
        return np.flatnonzero(self.skin)


@dataclass(frozen=True, eq=False)
class Halo:
    """Pixels beyond the face that a relight changes by the shading ratio on approximate normals.

    Attributes
    ----------
    index : (m,) int
        The pixels, flat indices into H x W.
    normals : (m, 3) float
        Their camera-space normals (the face's carried outward, or the person's, :mod:`solver.person`).
    weight : (m,) float32 in (0, 1]
        How much of the new shading they take: for the face's halo 1 at the face's edge falling to 0 at
        :data:`solver.decompose.HALO_REACH`; for the person's the matte's alpha.
    """

    index: np.ndarray
    normals: np.ndarray
    weight: np.ndarray


@dataclass(frozen=True, eq=False)
class ShbmmFit:
    """Algorithm 1's result (the ``shbmm`` stage).

    Attributes
    ----------
    result : :class:`solver.shbmm.ShbmmResult`
        gamma, raw lighting (9, C), iterations, convergence, RMS history.
    sample : (s,) int
        The indices into the face pixels it was fitted on.
    shb : (n, 9) float
        The fitted basis ``b = b_mean + B gamma`` at every face pixel (camera space).
    normals : (n, 3) float
        The unit normals it implies.
    """

    result: ShbmmResult
    sample: np.ndarray
    shb: np.ndarray
    normals: np.ndarray

    @property
    def fit_pixels(self) -> int:
        """int: how many face pixels Algorithm 1 was fitted on (the size of ``sample``)."""
        return int(self.sample.size)


@dataclass(frozen=True, eq=False)
class Recovered:
    """The full-size maps and the lighting assembled from the stage results (the ``composite`` stage).

    Attributes
    ----------
    albedo : (H, W) or (H, W, C) float32 in [0, 1]
        The MRF's ``rho`` of Eq. 20 or the delit face of Eq. 13, white-balanced, 0 outside the face, clipped
        to [0, 1] like every image of the package (a value of 1 means "at least 1").
    reflectance : same shape, float32, or None
        The same before the clipping: what Eq. 22 renders with (None: ``albedo``).
    normals : (H, W, 3) float32
        Camera-space unit normals (0 outside the face).
    lighting : (9, C) float
        The white-balanced lighting (``raw / chroma``).
    chroma : (C,) float
        The face's mean shading per channel relative to their mean (the photo's light is taken as white).
    shb : (n, 9) float32
        The fitted SH basis values at the face pixels.
    ratio_weight : (n,) float32 in [0, 1], or None
        Where the face is relit by the shading ratio on its normals (the parts without a statistical
        albedo) instead of the method's formula.
    halo : :class:`Halo` or None
        The pixels just beyond the face where the new shading fades out.
    """

    albedo: np.ndarray
    normals: np.ndarray
    lighting: np.ndarray
    chroma: np.ndarray
    shb: np.ndarray
    ratio_weight: np.ndarray | None = None
    halo: Halo | None = None
    reflectance: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class Scope:
    """What a relight changes (the ``scope`` stage, :func:`solver.person.with_scope`).

    Attributes
    ----------
    name : str
        ``"face"`` (the face and its fading halo) or ``"person"`` (the whole person in the matte).
    matte : (H, W) float32 in [0, 1], or None
        The person's automatic alpha matte (:func:`solver.person.person_matte`); kept in the face scope
        too once computed, so going back and forth costs nothing.
    strokes : tuple of dict
        The user's brush strokes painted on the matte (:func:`solver.person.as_strokes`, image pixels).
    alpha : (H, W) float32, or None
        The matte with the strokes (:func:`solver.person.apply_strokes`).
    halo : :class:`Halo` or None
        ``"person"``: the person outside the face, relit by the shading ratio on the person's normals.
    """

    name: str = "face"
    matte: np.ndarray | None = None
    strokes: tuple = ()
    alpha: np.ndarray | None = None
    halo: Halo | None = None


#: The face scope of a fresh decomposition.
FACE_SCOPE = Scope()


@dataclass(frozen=True, eq=False)
class Decomposition:
    """What :func:`solver.decompose` recovers from one photo (see the module text for its parts).

    Frozen: ``dataclasses.replace`` makes a new decomposition that shares the parts it keeps. The properties
    below read the parts (the recovered maps and lighting, the fit, the region, the method's result).

    Attributes
    ----------
    image : (H, W) or (H, W, C) float32
        The photo's colour channels (``alpha`` kept aside), or its working copy (``working``).
    landmarks : (68, 2) float
        In ``image``'s pixels.
    fit : solver.fit.FaceFit
        Pose, identity and expression by Eq. 3 (the ``pose`` stage).
    region : FaceRegion
        Where the posed model covers the photo (``rasterize``).
    shbmm : ShbmmFit
        Algorithm 1 (``shbmm``).
    mrf : solver.mrf.MrfResult or None
        Algorithm 2, or None for ``method="shbmm"`` (``mrf``).
    method : str
        ``"mrf"`` or ``"shbmm"``.
    recovered : Recovered
        The full-size albedo and normals maps, the white-balanced lighting and the face's own fading
        :class:`Halo` (``composite``).
    alpha : (H, W) float32 or None
        The photo's alpha channel.
    source : solver.io.ImageInfo or None
        The file the photo came from.
    working : solver.working.WorkingCopy or None
        The working copy a large photo was solved on.
    scope : Scope
        What a relight changes, the face or the whole person in its matte (``scope``; default
        :data:`FACE_SCOPE`).
    stage_seconds : tuple of (str, float)
        The stages' seconds, in order (:attr:`timings` as a mapping).
    """

    image: np.ndarray
    landmarks: np.ndarray
    fit: FaceFit
    region: FaceRegion
    shbmm: ShbmmFit
    mrf: MrfResult | None
    method: str
    recovered: Recovered
    alpha: np.ndarray | None = None
    source: object = None
    working: WorkingCopy | None = None
    scope: Scope = FACE_SCOPE
    stage_seconds: tuple = ()

    def __repr__(self) -> str:
        shape = " x ".join(str(n) for n in self.image.shape)
        return (f"Decomposition(method={self.method!r}, image={shape}, face_pixels={self.face_index.size}, "
                f"scope={self.scope.name!r}, working={'yes' if self.working is not None else None})")

    # the recovered maps and lighting ----------------------------------------------------------------------
    @property
    def albedo(self) -> np.ndarray:
        """(H, W) or (H, W, C) float32 in [0, 1]: :attr:`Recovered.albedo`."""
        return self.recovered.albedo

    @property
    def reflectance(self) -> np.ndarray:
        """The unclipped albedo Eq. 22 renders with (:attr:`Recovered.reflectance`, else :attr:`albedo`); float32."""
        r = self.recovered.reflectance
        return self.recovered.albedo if r is None else r

    @property
    def normals(self) -> np.ndarray:
        """(H, W, 3) float32 camera-space unit normals, 0 outside the face."""
        return self.recovered.normals

    @property
    def lighting(self) -> np.ndarray:
        """(9, C) float: the white-balanced lighting."""
        return self.recovered.lighting

    @property
    def chroma(self) -> np.ndarray:
        """(C,) float: the face's colour balance."""
        return self.recovered.chroma

    @property
    def shb(self) -> np.ndarray:
        """(n, 9) float32: the fitted SH basis values at the face pixels."""
        return self.recovered.shb

    @property
    def ratio_weight(self) -> np.ndarray | None:
        """(n,) float32 or None: :attr:`Recovered.ratio_weight`."""
        return self.recovered.ratio_weight

    @property
    def halo(self) -> Halo | None:
        """The pixels beyond the face a relight changes (:class:`Halo` or None).

        The person's (:attr:`Scope.halo`) in the person scope, else the face's fading halo
        (:attr:`Recovered.halo`).
        """
        return self.scope.halo if self.scope.name == "person" else self.recovered.halo

    @property
    def person_alpha(self) -> np.ndarray | None:
        """(H, W) float32 or None: the person's matte with the user's strokes (None without a matte)."""
        return self.scope.alpha

    @property
    def timings(self) -> Mapping[str, float]:
        """Mapping of str to float: seconds per stage (read-only)."""
        return MappingProxyType(dict(self.stage_seconds))

    # the fit -------------------------------------------------------------------------------------------------
    @property
    def pose(self) -> Pose:
        """solver.fit.Pose: the fitted pose, in ``image``'s pixels."""
        return self.fit.pose

    @property
    def full_landmarks(self) -> np.ndarray:
        """(68, 2) float: the landmarks in the full photo's pixels.

        ``landmarks`` itself unless solved on a working copy.
        """
        return self.landmarks if self.working is None else self.working.to_full(self.landmarks)

    @property
    def full_pose(self) -> Pose:
        """solver.fit.Pose: the pose in the full photo's pixels (``pose`` itself unless solved on a working copy)."""
        return self.pose if self.working is None else self.working.pose_to_full(self.pose)

    @property
    def mask(self) -> np.ndarray:
        """(H, W) float32: the relit region's mask (:attr:`FaceRegion.mask`)."""
        return self.region.mask

    @property
    def coverage(self) -> np.ndarray:
        """(H, W) bool: the pixels the posed model covers (:attr:`FaceRegion.coverage`)."""
        return self.region.coverage

    @property
    def face_index(self) -> np.ndarray:
        """(n,) int: the covered pixels as flat indices into H x W (:attr:`FaceRegion.face_index`)."""
        return self.region.face_index

    @property
    def rho(self) -> np.ndarray | None:
        """(n, C) float or None: ``"mrf"``: the albedo rho of Eq. 20 as fitted (raw, not white-balanced), else None."""
        return None if self.mrf is None else self.mrf.albedo

    @property
    def weights(self) -> np.ndarray | None:
        """(n, C) float or None: ``"mrf"``: the weights W it used (0: shadow, saturated, occluded), else None."""
        return None if self.mrf is None else self.mrf.weights

    @property
    def iterations(self) -> int:
        """int: iterations of the method's fit: Algorithm 2's for ``"mrf"``, Algorithm 1's for ``"shbmm"``."""
        return self.shbmm.result.iterations if self.mrf is None else self.mrf.iterations

    @property
    def converged(self) -> bool:
        """bool: whether the method's fit converged (Algorithm 2's for ``"mrf"``, Algorithm 1's for ``"shbmm"``)."""
        return self.shbmm.result.converged if self.mrf is None else self.mrf.converged

    @property
    def channels(self) -> int:
        """int: the photo's colour channels C (1 for a gray ``image``)."""
        return 1 if self.image.ndim == 2 else self.image.shape[2]

    @property
    def raw_lighting(self) -> np.ndarray:
        """(9, C) float: the lighting as fitted per channel (``lighting * chroma``), which reproduces the photo."""
        return self.lighting * self.chroma[None, :]

    def target(self, lighting) -> np.ndarray:
        """A target lighting as raw per-channel coefficients for this face.

        Validated and given one column per channel by :func:`solver.lighting.channel_lighting`, then times
        ``chroma``.

        Parameters
        ----------
        lighting : array_like
            (9,), (9, 1) or (9, 3) SH coefficients.

        Returns
        -------
        (9, C) float64

        Raises
        ------
        solver.errors.LightingError
            For invalid coefficients, or a channel count that does not fit the photo's.
        """
        return channel_lighting(lighting, self.channels) * self.chroma[None, :]

    def face_normals(self) -> np.ndarray:
        """The recovered normals at the face pixels.

        Returns
        -------
        (n, 3) float32
        """
        return self.normals.reshape(-1, 3)[self.face_index]

    def shading(self, lighting=None) -> np.ndarray:
        """The face rendered without detail, per covered pixel, under the face's raw lighting or a target lighting.

        ``b . l`` (Eq. 10) for ``"shbmm"``, ``rho h(n) . l`` (Eq. 22) for ``"mrf"``.

        Parameters
        ----------
        lighting : array_like, optional
            A target lighting ((9,), (9, 1) or (9, 3), made raw by :meth:`target`); None (the default): the
            face's :attr:`raw_lighting`.

        Returns
        -------
        (n, C) float64

        References
        ----------
        Wang et al. 2009, Eq. 10 and Eq. 22.
        """
        L = self.raw_lighting if lighting is None else self.target(lighting)
        if self.mrf is not None:
            return self.mrf.albedo * (sh_basis(self.face_normals().astype(np.float64)) @ L)
        return self.shb @ L
