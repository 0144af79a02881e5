"""The ``"hybrid"`` relight (the default for an MRF decomposition): the photo's own pixels under the new
shading, Eq. 22 only where the photo lost the face (:data:`HYBRID`).

Most of the face is relit by the shading ratio on the recovered geometry
(:func:`solver.relight.shading_ratio.relight_normal_ratio`), which keeps the photo (its own lighting gives it
back exactly); the damage the photo cannot show under a new light -- a cast shadow, a highlight or an occluder
inside the face, an attached shadow, a harsh light's dark side (:func:`resynthesized`) -- is re-synthesized by
Eq. 22 with the Gaussian ratio detail, so those shadows are still removed, with a soft transition between the
two (:func:`hybrid_weights`).
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import binary_dilation, label

from ..filters import binary_opening, face_blur
from ..lighting import SATURATION_LEVEL, SHADOW_LEVEL
from ..sh import sh_basis
from .eq22 import Eq22Mode
from .maps import derived

__all__ = ["HYBRID_FEATHER", "HYBRID_BORDER", "HYBRID_MIN_AREA", "HYBRID_ATTACHED", "HYBRID_HARSH",
           "resynthesized", "hybrid_weights", "HybridMode", "HYBRID", "MODE"]

#: ``"hybrid"``: width of the transition between the shading ratio (W = 1) and Eq. 22 (W = 0), a Gaussian
#: of this sigma as a fraction of the outer-eye-corner distance.
HYBRID_FEATHER = 0.02
#: ``"hybrid"``: a W = 0 piece of skin within this fraction of the eye distance of the face region's border
#: frames the face (hair, a hat brim, background) and is not re-synthesized (:func:`resynthesized`).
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


def resynthesized(d) -> np.ndarray:
    """The damage that ``"hybrid"`` relights by Eq. 22 (for ``"mrf"``; all False otherwise).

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
    model albedo. Distances are fractions of the eye distance (outer corners). Computed once per
    recovered face (:func:`solver.relight.maps.derived`).

    Parameters
    ----------
    d : solver.decomposition.Decomposition
        The decomposition.

    Returns
    -------
    (n,) bool
        Per face pixel.

    References
    ----------
    Wang et al. 2009, Eq. 22 and Algorithm 2.
    """
    return derived(d, "resynthesized", lambda: _resynthesized(d))


def _resynthesized(d) -> np.ndarray:
    n = d.face_index.size
    if d.mrf is None:
        return np.zeros(n, dtype=bool)
    H, W = d.image.shape[:2]
    C = d.channels
    iod = float(np.linalg.norm(d.landmarks[36] - d.landmarks[45]))
    I = d.image.reshape(-1, C)[d.face_index]
    skin = d.region.skin
    # the photo lost the face: below 15/255 or above 240/255 in some channel (the MRF's thresholds; what
    # only its occlusion test flags is most likely an object in front of the face, a hand or a
    # microphone, and is as often a false alarm on clean skin: 2-17 % of it; it keeps its texture)
    unreliable = skin & ((I < SHADOW_LEVEL) | (I > SATURATION_LEVEL)).any(axis=1)
    predicted = d.mrf.albedo * (sh_basis(d.face_normals()) @ d.raw_lighting)
    lit = skin & ~unreliable
    level = np.median(predicted[lit], axis=0) if lit.any() else np.full(C, np.inf)
    explained = unreliable & ((I < SHADOW_LEVEL) & (predicted < HYBRID_ATTACHED * level)).any(axis=1)
    bad = np.zeros(H * W, dtype=bool)
    bad[d.face_index] = unreliable
    r = max(1, int(round(HYBRID_FEATHER * iod)))
    yy, xx = np.mgrid[-r:r + 1, -r:r + 1]
    disk = (xx * xx + yy * yy) <= r * r
    bad = binary_opening(bad.reshape(H, W), disk)
    out = np.zeros(H * W, dtype=bool)
    if bad.any():
        labels, count = label(bad, structure=np.ones((3, 3), dtype=bool))
        reach = max(1, int(round(HYBRID_BORDER * iod)))
        framing = np.unique(labels[binary_dilation(~d.coverage, iterations=reach) & bad])
        sizes = np.bincount(labels.ravel(), minlength=count + 1)
        small = np.flatnonzero(sizes < (HYBRID_MIN_AREA * iod) ** 2)
        out = (bad & ~np.isin(labels, np.concatenate([framing[framing > 0], small]))).ravel()
    ex = np.zeros(H * W, dtype=bool)
    harsh = skin.any() and unreliable.sum() > HYBRID_HARSH * skin.sum()
    ex[d.face_index] = unreliable if harsh else explained
    ex = binary_opening(ex.reshape(H, W), disk).ravel()
    return (out | ex)[d.face_index]


def hybrid_weights(d) -> np.ndarray:
    """Where ``"hybrid"`` relights decomposition ``d``'s face pixels by the shading ratio on the normals.

    Every pixel but the damage Eq. 22 re-synthesizes (:func:`resynthesized`), with a Gaussian transition of
    :data:`HYBRID_FEATHER` into it, and at least the non-skin parts' own weight
    (:attr:`solver.decomposition.Recovered.ratio_weight`).

    Parameters
    ----------
    d : solver.decomposition.Decomposition
        The decomposition.

    Returns
    -------
    (n,) float32
        In [0, 1], per face pixel.
    """
    keep = (~resynthesized(d)).astype(np.float64)
    iod = float(np.linalg.norm(d.landmarks[36] - d.landmarks[45]))
    sigma = HYBRID_FEATHER * iod
    if sigma > 0.3 and keep.min() < 1.0:
        blur = face_blur(d.region, d.image.shape[:2], np.stack([keep, np.ones_like(keep)], axis=1), sigma)
        keep = np.minimum(keep, blur[:, 0] / np.maximum(blur[:, 1], 1e-6))
    k = np.clip(keep, 0.0, 1.0)
    if d.ratio_weight is not None:
        k = np.maximum(k, d.ratio_weight)
    return k.astype(np.float32)


class HybridMode(Eq22Mode):
    """Eq. 22's formula (:class:`solver.relight.eq22.Eq22Mode`) with the shading ratio's weight.

    The weight is :func:`hybrid_weights`': 1 everywhere but the damage Eq. 22 re-synthesizes. Attributes as
    :class:`~solver.relight.mode.RelightMode`'s.
    """

    def weights(self, d) -> np.ndarray | None:
        """:func:`hybrid_weights` of ``d`` (computed once per recovered face), or its ``ratio_weight`` without an MRF.

        Parameters
        ----------
        d : solver.decomposition.Decomposition
            The decomposition.

        Returns
        -------
        (n,) float32 in [0, 1], or None
        """
        if d.mrf is None:
            return d.ratio_weight
        return derived(d, "hybrid_weights", lambda: hybrid_weights(d))


HYBRID = HybridMode(
    name="hybrid", label="Hybrid \u2014 keep the photo (default)", short="hybrid",
    tip="the photo's own pixels under the new shading; Eq. 22 only where the photo lost the face "
        "(cast shadows, highlights, occluders)",
    methods=("mrf",), defines={"MODE": 1})

#: This module's relight mode (:data:`solver.relight.REGISTRY`).
MODE = HYBRID
