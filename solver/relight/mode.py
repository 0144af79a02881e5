"""The protocol every relight mode implements (:class:`RelightMode`), and the maps it prepares.

A mode is one module of :mod:`solver.relight` holding one :class:`RelightMode`:

* :meth:`RelightMode.prepare` -- a decomposition's :class:`~solver.relight.maps.RenderMaps` for the mode
  (the photo, albedo, normals, SH basis, mask and the shading ratio's weight; with the halo beyond the face
  of its scope);
* :meth:`RelightMode.apply` -- the relit face over those maps in numpy (the mode's formula, then the shading
  ratio where the weight is above 0, :func:`solver.relight.shading_ratio.blend`);
* :meth:`RelightMode.finish` -- the composited relight with the edge-aware change of light beyond the face
  (:mod:`solver.relight.edge_aware`);
* :attr:`RelightMode.defines` -- the GLSL ``#define`` values ``shaders/relight_frame.frag`` is compiled with
  for it (its ``MODE``: which formula), so the GL renderer draws the same pixels.

The registry (:data:`solver.relight.MODES`) lists them; the command line, the app's menu, project files and
the renderer read it.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from ..lighting import shading_floor
from .edge_aware import apply_field, inner_face, ratio_field
from .maps import RenderMaps, derived, rgb, target_lighting
from .shading_ratio import blend, mean_basis, normal_ratio_eps

__all__ = ["RelightMode", "face_maps"]


@dataclass(frozen=True)
class RelightMode(ABC):
    """One relight mode: its names, the methods it relights and its formula.

    Subclasses implement :meth:`formula`; an instance is a module's ``MODE`` in :data:`solver.relight.REGISTRY`.

    Attributes
    ----------
    name : str
        Its name on the command line (``--relight-mode``), in project files and the app.
    label, short, tip : str
        The app's menu entry, the status bar's short name and the menu's tool tip.
    methods : tuple of str
        The decomposition methods it can relight (:data:`solver.decompose.METHODS`).
    defines : dict
        The GLSL ``#define`` values of its formula (``MODE``: 0 Eq. 16, 1 Eq. 22).
    raw_target : bool
        Whether its formula renders the photo's raw shading, so a target lighting is multiplied by the
        face's ``chroma`` first (Eq. 16); Eq. 22's albedo carries the colour already. Default False.
    """

    name: str
    label: str
    short: str
    tip: str
    methods: tuple
    defines: dict
    raw_target: bool = False

    # preparing ----------------------------------------------------------------------------------------------
    def weights(self, d) -> np.ndarray | None:
        """Where this mode relights the face pixels of ``d`` by the shading ratio on the normals instead of its formula.

        Default: the parts without a statistical albedo (:attr:`solver.decomposition.Recovered.ratio_weight`).

        Parameters
        ----------
        d : solver.decomposition.Decomposition
            The decomposition.

        Returns
        -------
        (n,) float32 in [0, 1], or None
            The weight per face pixel; None: nowhere.
        """
        return d.ratio_weight

    def prepare(self, d) -> RenderMaps:
        """The :class:`RenderMaps` of decomposition ``d`` for this mode (:func:`face_maps`).

        Parameters
        ----------
        d : solver.decomposition.Decomposition
            The decomposition.

        Returns
        -------
        solver.relight.maps.RenderMaps
        """
        return face_maps(d, self)

    # relighting ---------------------------------------------------------------------------------------------
    def target(self, maps: RenderMaps, lighting) -> np.ndarray:
        """A target ``lighting`` as the per-channel coefficients this mode's formula applies to ``maps``.

        See :func:`solver.relight.maps.target_lighting` (with :attr:`raw_target`).

        Parameters
        ----------
        maps : solver.relight.maps.RenderMaps
            The maps relit.
        lighting : array_like
            (9,), (9, 1) or (9, 3) SH coefficients.

        Returns
        -------
        (9, 3) float64

        Raises
        ------
        solver.errors.LightingError
            For invalid coefficients.
        """
        return target_lighting(maps, lighting, self.raw_target)

    @abstractmethod
    def formula(self, maps: RenderMaps, target, *, detail: bool, shading: bool, detail_ratio=None) -> np.ndarray:
        """The mode's own formula over sanitized ``maps``, before the shading ratio's blend.

        Parameters
        ----------
        maps : solver.relight.maps.RenderMaps
            Sanitized maps (:func:`solver.relight.maps.sanitize`).
        target : (9, 3) float
            The per-channel target of :meth:`target`.
        detail : bool
            With the photo's detail.
        shading : bool
            The shading alone.
        detail_ratio : (H, W, 3) float32, optional
            A precomputed Gaussian ratio of the photo (Eq. 22).

        Returns
        -------
        (H, W, 3) float
            Each mode's subclass computes it.
        """

    def apply(self, maps: RenderMaps, target, *, detail: bool = True, shading: bool = False,
              detail_ratio=None) -> np.ndarray:
        """The relit face over sanitized ``maps``, before compositing.

        The mode's formula, then, where ``maps.ratio_weight`` > 0 and not ``shading``, blended toward the shading
        ratio on the normals (:func:`solver.relight.shading_ratio.blend`).

        Parameters
        ----------
        maps : solver.relight.maps.RenderMaps
            Sanitized maps.
        target : (9, 3) float
            The per-channel target of :meth:`target`.
        detail : bool, optional
            With the photo's detail (default True).
        shading : bool, optional
            The shading alone (default False).
        detail_ratio : (H, W, 3) float32, optional
            A precomputed Gaussian ratio of the photo (Eq. 22).

        Returns
        -------
        (H, W, 3) float32
        """
        face = self.formula(maps, target, detail=detail, shading=shading, detail_ratio=detail_ratio)
        if shading:
            return face
        return blend(face, maps, self.ratio_target(maps, target)).astype(np.float32)

    def ratio_target(self, maps: RenderMaps, target) -> np.ndarray:
        """The raw per-channel target of the shading ratio on the normals: ``target``, times the face's
        ``chroma`` unless the formula takes raw targets (:attr:`raw_target`).

        Parameters
        ----------
        maps : solver.relight.maps.RenderMaps
            The maps relit.
        target : (9, 3) float
            The per-channel target of :meth:`target`.

        Returns
        -------
        (9, 3) float64
        """
        t = np.asarray(target, dtype=np.float64)
        return t if self.raw_target else t * np.asarray(maps.chroma, dtype=np.float64)[None, :]

    def finish(self, relit, maps: RenderMaps, target) -> np.ndarray:
        """The composited relight ``relit`` with the edge-aware change of light beyond the face
        (:func:`solver.relight.edge_aware.apply_field`; ``relit`` itself when the maps have none).

        Parameters
        ----------
        relit : (H, W, 3) float32
            ``composite(image, apply(maps, target), mask)``.
        maps : solver.relight.maps.RenderMaps
            Sanitized maps.
        target : (9, 3) float
            The per-channel target of :meth:`target`.

        Returns
        -------
        (H, W, 3) float32
        """
        return apply_field(relit, maps, self.ratio_target(maps, target))


def face_maps(d, mode: RelightMode) -> RenderMaps:
    """The :class:`RenderMaps` of decomposition ``d`` relit in ``mode``.

    The photo, the unclipped reflectance (Eq. 22's albedo), the normals, the fitted SH basis and the mask at
    the face pixels, the mode's shading-ratio weight (:meth:`RelightMode.weights`), and beyond the face the
    scope's halo (:attr:`solver.decomposition.Decomposition.halo`: the new shading fading out, or the whole
    person), relit by the shading ratio on its normals with the halo's weight as mask, and its change of light
    made edge-aware (:func:`solver.relight.edge_aware.ratio_field`, computed once per recovered face, mode
    and scope; :meth:`RelightMode.finish` applies it). Eq. 16's guard ``eps``
    is :func:`solver.lighting.shading_floor` of the face's shading at 2 %.

    Parameters
    ----------
    d : solver.decomposition.Decomposition
        The decomposition.
    mode : RelightMode
        The mode.

    Returns
    -------
    solver.relight.maps.RenderMaps
        Full-size maps; a gray photo's channels replicated to three.
    """
    H, W = d.image.shape[:2]
    C = d.channels
    b = np.zeros((H * W, 9), dtype=np.float32)
    b[d.face_index] = d.shb
    cov = np.zeros(H * W, dtype=bool)
    cov[d.face_index] = True
    cov = cov.reshape(H, W)
    mask = np.where(cov, d.mask, 0.0).astype(np.float32)
    src = np.asarray(d.raw_lighting, dtype=np.float64)
    eps = shading_floor(d.shading(), 0.02)[0]
    chroma = np.asarray(d.chroma, dtype=np.float64)
    if C == 1:
        src, eps, chroma = np.repeat(src, 3, axis=1), np.repeat(eps, 3), np.repeat(chroma, 3)
    cols = np.flatnonzero(cov.any(axis=0))
    fw = float(cols[-1] - cols[0] + 1) if cols.size else None
    weight = neps = None
    k = mode.weights(d)
    if k is not None:
        weight = np.zeros(H * W, dtype=np.float32)
        weight[d.face_index] = k
        weight = weight.reshape(H, W)
        neps = normal_ratio_eps(d)
        if C == 1:
            neps = np.repeat(neps, 3)
    normals = rgb(d.normals)
    halo = d.halo
    if halo is not None:                     # beyond the face: the shading ratio on extended normals
        if weight is None:
            weight, neps = np.zeros((H, W), dtype=np.float32), normal_ratio_eps(d)
            neps = np.repeat(neps, 3) if C == 1 else neps
        mask, weight, normals = mask.copy(), weight.copy(), normals.copy()
        mask.reshape(-1)[halo.index] = halo.weight
        weight.reshape(-1)[halo.index] = 1.0
        normals.reshape(-1, 3)[halo.index] = halo.normals
        keep = np.where(cov, 1.0 - weight, 0.0).astype(np.float32)
        field = derived(d, f"ratio_field/{mode.name}", lambda: ratio_field(
            rgb(d.image), normals, mask, cov, keep, source_lighting=src, eps=neps,
            eye_distance=float(np.linalg.norm(d.landmarks[36] - d.landmarks[45])), face_width=fw or 0.0,
            inner=inner_face(d.landmarks, (H, W))), per_scope=True)
    else:
        field = None
    return RenderMaps(image=rgb(d.image), albedo=rgb(d.reflectance), normals=normals,
                      b=b.reshape(H, W, 9), mask=mask, source_lighting=src, eps=eps, chroma=chroma,
                      gray=(C == 1), face_width=fw, mode=mode.name, ratio_weight=weight, normal_eps=neps,
                      mean_basis=mean_basis(d), field=field)
