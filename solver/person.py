"""The person beyond the face: a matte of the whole person and an approximate geometry for it.

The paper relights the face only (Sec. 6-7). To relight the rest of the person with the same SH lighting
(hair, ears, neck, shoulders), two things are needed where the face model does not reach, and this
module computes them from the photo and the fitted face:

1. :func:`person_matte` -- the person's alpha matte, without a learned model: OpenCV's GrabCut
   (``cv2.grabCut``; Rother et al., "GrabCut", SIGGRAPH 2004) at a reduced size, seeded by the fitted
   face (sure foreground), the posed head-and-neck of the face model and a torso prior below it
   (probable foreground) and the image border away from the head (background), then refined to full
   resolution by an edge-aware filter (``cv2.ximgproc.guidedFilter``; He et al., "Guided image
   filtering", PAMI 2013) guided by the photo, so hair strands and soft edges come out as alpha, not
   as a hard cut.
2. :func:`person_normals` -- camera-space normals inside the matte: the posed head-and-neck mesh's own
   normals where it projects (ears, scalp, neck, :func:`head_region`), and elsewhere those of a smooth
   inflated surface (:func:`inflated_normals`: a height field from the distance to the matte's
   silhouette), blended where they meet.

Assumptions (stated, since the geometry is a guess by construction): the person is in front of the
background and below the head (a portrait, the body toward the bottom edge); the silhouette of hair and
shoulders bulges toward the camera like an inflated balloon of the local thickness, i.e. it faces the
camera in its middle and turns sideways at its outline; nothing in the body is lit differently from the
face (one SH lighting for the whole person). Array conventions as in :mod:`solver`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np
from scipy import ndimage

from .decomposition import SCOPES, Halo, Scope
from .model import shipped_model
from .model.ict import PART_NAMES
from .model.uv import vertex_normals
from .raster import rasterize
from .segment import selfie_segmentation

__all__ = ["MATTE_PIXELS", "SCOPES", "HeadRegion", "apply_strokes", "as_strokes", "geometry_scale", "head_region",
           "inflated_normals", "person_halo", "person_matte", "person_normals", "with_scope"]

#: GrabCut runs on a copy of the photo with at most this many pixels (its cost grows with the pixels).
MATTE_PIXELS = 224 * 224
#: GrabCut iterations.
MATTE_ITERATIONS = 2
#: Below this a learned person mask (:func:`solver.segment.selfie_segmentation`) is taken as sure background.
SEGMENT_BACKGROUND = 0.05
#: The geometry (:func:`head_region`, :func:`person_normals`) is computed where the face is about this
#: many pixels wide (:func:`geometry_scale`) and scaled up: it is smooth by construction.
GEOMETRY_FACE_WIDTH = 96


@dataclass
class HeadRegion:
    """The posed model mesh's front-facing triangles of every part, rasterized into the photo.

    Made by :func:`head_region`, at ``scale`` times the photo's size.

    Attributes
    ----------
    coverage : (h, w) bool
        Any part covers the pixel.
    head : (h, w) bool
        The head-and-neck part (scalp, ears, neck) is the visible surface.
    normals : (h, w, 3) float32
        Camera-space unit vertex normals of the visible surface (0 where not covered).
    """

    coverage: np.ndarray
    head: np.ndarray
    normals: np.ndarray


def geometry_scale(face_width: float) -> float:
    """The scale (<= 1) at which a face ``face_width`` pixels wide is :data:`GEOMETRY_FACE_WIDTH` wide.

    Parameters
    ----------
    face_width : float
        The face's width in pixels (values below 1 count as 1).

    Returns
    -------
    float
        ``min(1, GEOMETRY_FACE_WIDTH / face_width)``.
    """
    return min(1.0, GEOMETRY_FACE_WIDTH / max(float(face_width), 1.0))


def head_region(model, pose, vertices, shape, scale: float = 1.0, rasterizer=None) -> HeadRegion:
    """The :class:`HeadRegion` of the model's mesh with ``vertices`` posed by ``pose`` in a photo of ``shape``.

    Rasterized at ``scale`` times the photo's size (pixel centres map as ``x' = (x + 0.5) scale - 0.5``), every
    part's front-facing triangles with their camera-space vertex normals.

    Parameters
    ----------
    model : solver.model.FaceModel
        The face model (its ICT mesh and render mesh).
    pose : solver.fit.Pose
        The weak-perspective pose, in the photo's pixels.
    vertices : (V, 3) float
        The mesh's vertices in the model frame.
    shape : tuple of int
        ``(H, W)`` of the photo.
    scale : float, optional
        The rasterization's scale (default 1: the photo's size); the result is ``round(H scale) x
        round(W scale)`` (at least 1 x 1).
    rasterizer : callable, optional
        As in :func:`solver.decompose.face_region` (default :func:`solver.raster.rasterize`).

    Returns
    -------
    HeadRegion
    """

    mesh, rm = model.ict_mesh(), model.render_mesh()
    verts = np.asarray(vertices, dtype=np.float64)
    xy, depth = pose.project(verts)
    xy = (xy + 0.5) * scale - 0.5
    shape = _scaled_shape(shape, scale)
    nrm = vertex_normals(verts, mesh.triangles) @ pose.rotation.T
    P = xy[rm.vertex][rm.triangles]
    cross = ((P[:, 1, 0] - P[:, 0, 0]) * (P[:, 2, 1] - P[:, 0, 1])
             - (P[:, 1, 1] - P[:, 0, 1]) * (P[:, 2, 0] - P[:, 0, 0]))
    keep = np.flatnonzero(cross < 0)                                   # front-facing, every part
    attrs = nrm[rm.vertex].astype(np.float32)
    r = (rasterizer or rasterize)(xy[rm.vertex], depth[rm.vertex], rm.triangles[keep], shape, attrs)
    H, W = int(shape[0]), int(shape[1])
    head = np.zeros((H, W), bool)
    tri = r.triangle
    covered = r.coverage
    head[covered] = rm.part[keep[tri[covered]]] == PART_NAMES.index("head_neck")
    n = r.attributes[..., :3].astype(np.float32)
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)
    n[~covered] = 0.0
    return HeadRegion(coverage=covered, head=head, normals=n)


def _scaled_shape(shape, scale: float) -> tuple[int, int]:
    return max(1, int(round(int(shape[0]) * scale))), max(1, int(round(int(shape[1]) * scale)))


def _work_size(shape, pixels: int) -> tuple[int, int]:
    H, W = int(shape[0]), int(shape[1])
    s = min(1.0, float(np.sqrt(pixels / float(H * W))))
    return max(8, int(round(W * s))), max(8, int(round(H * s)))


def _face_width(mask) -> float:
    cols = np.flatnonzero(np.asarray(mask).any(axis=0))
    return float(cols[-1] - cols[0] + 1) if cols.size else 0.0


def person_matte(image, face_mask, head_mask=None, *, segmentation=None, pixels: int = MATTE_PIXELS,
                 iterations: int = MATTE_ITERATIONS) -> np.ndarray:
    """The person's alpha matte, H x W float32 in [0, 1] (1 on the face).

    Seeds (``cv2.grabCut`` with ``GC_INIT_WITH_MASK``): sure foreground = the face mask shrunk by 4 % of
    the face width; probable foreground = the head mask grown by 10 % of the face width, and the torso
    prior: below the head's lowest row, a trapezoid from the head's width there to three face widths at
    the bottom edge; sure background = a band along the top, left and right edges (2 % of the short side)
    farther than half a face width from the grown head; probable background elsewhere. GrabCut's random
    state is seeded (``cv2.setRNGSeed(0)``), so a photo gives the same matte in any process. Of GrabCut's
    foreground only the parts connected to the face are kept. The binary result is scaled to full size
    and refined by ``cv2.ximgproc.guidedFilter`` (radius 2 % of the face width ... 1 %, eps 1e-4) guided
    by the photo, which turns hair and soft edges into fractional alpha; the face is set to 1.

    Parameters
    ----------
    image : (H, W, 3) or (H, W) float
        The photo, values in [0, 1].
    face_mask : (H, W) array_like
        > 0 on the fitted face (the decomposition's mask): sure foreground.
    head_mask : (h, w) bool, optional
        Mask of the posed model's whole mesh (:attr:`HeadRegion.coverage`, any size: it is scaled to
        GrabCut's): probable foreground, with the torso prior below it (default: the face mask).
    segmentation : (H', W') float, optional
        A learned person mask in [0, 1] (:func:`solver.segment.selfie_segmentation`, any size): where it is
        below :data:`SEGMENT_BACKGROUND` and away from the grown head (hats are half transparent to it) the
        seed is sure background, so GrabCut does not take in a background of the person's colours, and the
        torso prior holds only where it is not background. It only takes away: it sees every person in the
        frame, so its foreground adds no seed. It is ignored when it does not see the face (its mean there below
        0.5: an unusual picture, e.g. a portrait pasted into a canvas, where it can miss the whole person).
        None: the colour seeds alone.
    pixels : int, optional
        GrabCut's working size (the photo is scaled down to at most this many pixels; default
        :data:`MATTE_PIXELS`).
    iterations : int, optional
        GrabCut iterations (default :data:`MATTE_ITERATIONS`).

    Returns
    -------
    (H, W) float32
        The alpha matte in [0, 1], 1 on the face.

    Raises
    ------
    ValueError
        If ``face_mask`` is empty.

    References
    ----------
    Rother, Kolmogorov & Blake, "GrabCut", SIGGRAPH 2004 (``cv2.grabCut``); He, Sun & Tang, "Guided image
    filtering", PAMI 2013 (``cv2.ximgproc.guidedFilter``).
    """

    img = np.asarray(image, dtype=np.float32)
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    H, W = img.shape[:2]
    face = np.asarray(face_mask) > 0
    if not face.any():
        raise ValueError("person_matte needs a non-empty face mask")
    w, h = _work_size((H, W), pixels)
    small = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
    face_s = cv2.resize(face.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST).astype(bool)
    head_s = face_s.copy()
    if head_mask is not None:
        head_s |= cv2.resize(np.asarray(head_mask).astype(np.uint8), (w, h),
                             interpolation=cv2.INTER_NEAREST).astype(bool)
    fw = max(_face_width(face_s), 4.0)

    def disc(radius):
        r = max(1, int(round(radius)))
        return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))

    sure_fg = cv2.erode(face_s.astype(np.uint8), disc(0.04 * fw)).astype(bool)
    if not sure_fg.any():
        sure_fg = face_s
    grown = cv2.dilate(head_s.astype(np.uint8), disc(0.10 * fw)).astype(bool)
    # the torso prior: below the head, widening to three face widths at the bottom edge
    rows = np.flatnonzero(head_s.any(axis=1))
    bottom = int(rows[-1])
    cols = np.flatnonzero(head_s[bottom])
    c0, c1 = float(cols[0]), float(cols[-1])
    cx = 0.5 * (c0 + c1)
    yy, xx = np.mgrid[0:h, 0:w]
    t = np.clip((yy - bottom) / max(h - 1 - bottom, 1), 0.0, 1.0)
    half = (1.0 - t) * 0.5 * (c1 - c0) + t * 1.5 * fw
    torso = (yy > bottom) & (np.abs(xx - cx) <= half)
    prob_fg = grown | torso
    seg_bg = np.zeros((h, w), bool)
    seg = None if segmentation is None else cv2.resize(np.asarray(segmentation, dtype=np.float32), (w, h),
                                                       interpolation=cv2.INTER_AREA)
    if seg is not None and float(seg[face_s].mean()) >= 0.5:           # it sees the face: it sees the person
        seg_bg = (seg < SEGMENT_BACKGROUND) & ~grown
        prob_fg = grown | (torso & ~seg_bg)
    band = max(1, int(round(0.02 * min(w, h))))
    edge = np.zeros((h, w), bool)
    edge[:band] = True
    edge[:, :band] = True
    edge[:, -band:] = True
    near_head = cv2.distanceTransform((~grown).astype(np.uint8), cv2.DIST_L2, 3) < 0.5 * fw
    sure_bg = (edge & ~near_head & ~torso) | seg_bg

    seeds = np.full((h, w), cv2.GC_PR_BGD, np.uint8)
    seeds[prob_fg] = cv2.GC_PR_FGD
    seeds[sure_bg] = cv2.GC_BGD
    seeds[sure_fg] = cv2.GC_FGD
    bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
    if (seeds == cv2.GC_BGD).any() or (seeds == cv2.GC_PR_BGD).any():
        src = np.clip(small * 255.0 + 0.5, 0, 255).astype(np.uint8)
        # GrabCut's colour models start from k-means on OpenCV's RNG: seeded, so a photo gives the same
        # matte in any process and after any earlier call (batches compare bytes across workers)
        cv2.setRNGSeed(0)
        cv2.grabCut(src, seeds, None, bgd, fgd, int(iterations), cv2.GC_INIT_WITH_MASK)
    fg = (seeds == cv2.GC_FGD) | (seeds == cv2.GC_PR_FGD)
    # keep what is connected to the face
    _, labels = cv2.connectedComponents(fg.astype(np.uint8), connectivity=8)
    keep = np.unique(labels[sure_fg & fg])
    fg = np.isin(labels, keep[keep > 0])

    alpha = cv2.resize(fg.astype(np.float32), (W, H), interpolation=cv2.INTER_LINEAR)
    guide = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY) if img.shape[2] == 3 else img[..., 0]
    radius = max(2, int(round(0.02 * _face_width(face))))
    alpha = cv2.ximgproc.guidedFilter(np.ascontiguousarray(guide), alpha, radius, 1e-4)
    alpha = np.clip(alpha, 0.0, 1.0)
    alpha[face] = 1.0
    return alpha.astype(np.float32)


def inflated_normals(alpha, *, face_width: float, threshold: float = 0.5) -> np.ndarray:
    """Camera-space normals of a smooth surface inflated from the silhouette ``alpha > threshold``.

    With ``d`` the distance to the silhouette's outline (``cv2.distanceTransform``) and ``R`` the local
    thickness (the largest ``d`` within a face width, smoothed), the height is that of a round bulge of
    radius ``R``: ``h = sqrt(d (2 R - d))`` (a half-cylinder across a limb, a dome over a blob), smoothed
    by a Gaussian of a tenth of the face width; the normal is ``normalize(-dh/dx, -dh/dy, 1)`` in camera
    space (y up). Outside the silhouette the normal is (0, 0, 1).

    Parameters
    ----------
    alpha : (H, W) float
        The matte.
    face_width : float
        The face's width in pixels of ``alpha``.
    threshold : float, optional
        The silhouette is ``alpha > threshold`` (default 0.5).

    Returns
    -------
    (H, W, 3) float32
        Unit normals, camera space.
    """

    a = np.asarray(alpha, dtype=np.float32)
    sil = (a > threshold).astype(np.uint8)
    fw = max(float(face_width), 4.0)
    d = cv2.distanceTransform(sil, cv2.DIST_L2, 5).astype(np.float64)
    R = ndimage.maximum_filter(d, size=max(3, int(round(fw))))
    R = np.maximum(ndimage.gaussian_filter(R, 0.25 * fw, mode="nearest"), d)
    ht = np.sqrt(np.maximum(d * (2.0 * R - d), 0.0))
    ht = ndimage.gaussian_filter(ht, 0.1 * fw, mode="nearest")
    gy, gx = np.gradient(ht)                         # rows downward
    n = np.dstack([-gx, gy, np.ones_like(ht)])       # camera y up: -dh/dy_cam = +dh/drow
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    n[sil == 0] = (0.0, 0.0, 1.0)
    return n.astype(np.float32)


def person_normals(alpha, head: HeadRegion, *, face_width: float, blend: float = 0.1, index=None) -> np.ndarray:
    """Normals of the person, camera space, at ``alpha``'s size (or only the pixels of ``index``).

    Computed at ``head``'s resolution (:func:`head_region`'s ``scale``) and scaled up bilinearly: the posed
    mesh's normals where it projects (:attr:`HeadRegion.coverage`: the face, scalp, ears and neck), the
    inflated surface's (:func:`inflated_normals` of the matte) elsewhere, blended inside the mesh's outline
    with the mesh's weight ``clip(2 G(m) - 1, 0, 1)``, ``G`` a Gaussian of ``blend`` face widths over its
    coverage ``m``: 0 at the outline, 1 a few sigma inside, so the normals are continuous across it.

    Parameters
    ----------
    alpha : (H, W) float
        The person's matte.
    head : HeadRegion
        :func:`head_region` of the fit.
    face_width : float
        The face's width in photo pixels.
    blend : float, optional
        Sigma of the blend's Gaussian in face widths (default 0.1).
    index : (n,) int, optional
        Flat indices into H x W: only those pixels' normals.

    Returns
    -------
    (H, W, 3) or (n, 3) float32
        Unit normals (zero vectors stay zero).
    """

    a = np.asarray(alpha, dtype=np.float32)
    H, W = a.shape
    h, w = head.coverage.shape
    fw = float(face_width) * w / float(W)
    a_s = cv2.resize(a, (w, h), interpolation=cv2.INTER_AREA)
    inflated = inflated_normals(a_s, face_width=fw)
    m = head.coverage.astype(np.float32)
    wgt = np.clip(2.0 * ndimage.gaussian_filter(m, max(blend * fw, 0.5), mode="nearest") - 1.0,
                  0.0, 1.0)[..., None]
    n = wgt * head.normals + (1.0 - wgt) * inflated
    n = cv2.resize(n.astype(np.float32), (W, H), interpolation=cv2.INTER_LINEAR)
    if index is not None:
        n = np.take(n.reshape(-1, 3), np.asarray(index), axis=0)
    return _unit(n)


def _unit(n):
    """``n`` (..., 3) scaled to unit length in place (zero vectors stay zero) and returned. The lengths
    from the three components in the array's own precision: a fifth of ``np.linalg.norm``'s time."""
    x, y, z = n[..., 0], n[..., 1], n[..., 2]
    length = x * x + y * y + z * z
    np.sqrt(np.maximum(length, 1e-24, out=length), out=length)
    n /= length[..., None]
    return n


# --------------------------------------------------------------------------------------------------------------
# The user's corrections of the matte: brush strokes

#: The largest brush radius accepted, as a multiple of the photo's long side (anything larger is a typo).
MAX_STROKE_RADIUS = 1.0


def as_strokes(strokes) -> list[dict]:
    """Validated brush strokes.

    Points off the photo are allowed (they paint nothing).

    Parameters
    ----------
    strokes : list or tuple of dict, or None
        ``{"mode": "add" | "remove", "radius": r, "points": [[x, y], ...]}`` (pixels of the photo, x right, y
        down, ``r`` > 0 the brush radius in pixels; at least one finite point). None: no strokes.

    Returns
    -------
    list of dict
        The strokes as ``{"mode": str, "radius": float, "points": list of [x, y] floats}``.

    Raises
    ------
    ValueError
        With one line naming the first bad stroke.
    """
    if strokes is None:
        return []
    if not isinstance(strokes, (list, tuple)):
        raise ValueError("matte strokes must be a list of {mode, radius, points}")
    out = []
    for i, st in enumerate(strokes):
        if not isinstance(st, dict):
            raise ValueError(f"matte stroke {i}: not an object with mode, radius and points")
        mode = st.get("mode")
        if mode not in ("add", "remove"):
            raise ValueError(f"matte stroke {i}: mode must be 'add' or 'remove', got {mode!r}")
        r = st.get("radius")
        if isinstance(r, bool) or not isinstance(r, (int, float)) or not np.isfinite(r) or r <= 0:
            raise ValueError(f"matte stroke {i}: radius must be a positive number of pixels, got {r!r}")
        pts = st.get("points")
        try:
            a = np.asarray(pts, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"matte stroke {i}: points must be [[x, y], ...] numbers") from None
        if a.ndim != 2 or a.shape[1] != 2 or a.shape[0] < 1 or any(isinstance(v, bool) for p in pts for v in p):
            raise ValueError(f"matte stroke {i}: points must be [[x, y], ...] numbers (at least one point)")
        if not np.isfinite(a).all():
            raise ValueError(f"matte stroke {i}: points must be finite")
        out.append({"mode": mode, "radius": float(r), "points": a.tolist()})
    return out


def apply_strokes(matte, strokes) -> np.ndarray:
    """The matte with brush ``strokes`` painted in order.

    ``add`` sets 1, ``remove`` sets 0 along each stroke's polyline, a disc of its radius at every point of
    it (``cv2.line`` / ``cv2.circle``, anti-aliased edges blended). Parts off the photo paint nothing; radii
    are capped at :data:`MAX_STROKE_RADIUS` times the photo's long side.

    Parameters
    ----------
    matte : (H, W) float
        The matte in [0, 1] (not modified).
    strokes : list of dict
        As :func:`as_strokes` accepts them.

    Returns
    -------
    (H, W) float32
        The painted matte, in [0, 1].

    Raises
    ------
    ValueError
        For a bad stroke (:func:`as_strokes`).
    """

    out = np.array(matte, dtype=np.float32, copy=True)
    H, W = out.shape
    limit = MAX_STROKE_RADIUS * max(H, W)
    shift = 4                                        # sub-pixel coordinates for cv2's drawing (1/16 px)
    for st in as_strokes(strokes):
        r = min(st["radius"], limit)
        pts = np.asarray(st["points"], dtype=np.float64)
        # far-off points are clipped to a frame a radius beyond the photo (cv2 needs int32 coordinates)
        pts = np.clip(pts, -r - 2.0, np.array([W, H]) + r + 2.0)
        cover = np.zeros((H, W), np.uint8)
        p = np.round(pts * (1 << shift)).astype(np.int64)
        rad = max(1, int(round(r * (1 << shift))))
        if len(p) == 1:
            cv2.circle(cover, (int(p[0, 0]), int(p[0, 1])), rad, 255, -1, cv2.LINE_AA, shift)
        else:
            thick = max(1, int(round(2 * r)))
            for a, b in zip(p[:-1], p[1:]):
                cv2.line(cover, (int(a[0]), int(a[1])), (int(b[0]), int(b[1])), 255, thick, cv2.LINE_AA, shift)
            for a in p:
                cv2.circle(cover, (int(a[0]), int(a[1])), rad, 255, -1, cv2.LINE_AA, shift)
        c = cover.astype(np.float32) / 255.0
        target = 1.0 if st["mode"] == "add" else 0.0
        out += c * (target - out)
    return np.clip(out, 0.0, 1.0)


# --------------------------------------------------------------------------------------------------------------
# The person scope of a decomposition

def _head(d, model, rasterizer=None):
    """The :class:`HeadRegion` of decomposition ``d``'s fitted mesh (at :func:`geometry_scale`) and the face's
    width in pixels."""
    H, W = d.image.shape[:2]
    fw = _face_width(d.region.coverage)
    fit = d.fit
    head = head_region(model, fit.pose, fit.mesh_vertices(model.ict_mesh()), (H, W), geometry_scale(fw),
                       rasterizer)
    return head, fw


def person_halo(d, alpha, model, *, head=None, rasterizer=None) -> Halo | None:
    """The :class:`solver.decomposition.Halo` of the whole person.

    The pixels of ``alpha`` outside the face, their normals (:func:`person_normals`, joined to the face's
    own: near the face the normals of its fading halo, which carry the recovered normals outward, blended
    into the person's by that halo's weight) and their weight, the matte's alpha (so the new shading fades
    out with the matte and the background keeps its light).

    Parameters
    ----------
    d : solver.decomposition.Decomposition
        The decomposition.
    alpha : (H, W) float
        The matte of the decomposition's image.
    model : solver.model.FaceModel
        The decomposition's face model.
    head : HeadRegion, optional
        :func:`head_region` of ``d``'s fit (computed when None).
    rasterizer : callable, optional
        As in :func:`head_region`.

    Returns
    -------
    solver.decomposition.Halo or None
        Flat indices (m,), unit normals (m, 3) float64 and weights (m,) float32; None when the matte holds
        nothing beyond the face.
    """
    head, fw = _head(d, model, rasterizer) if head is None else (head, _face_width(d.region.coverage))
    weight = np.asarray(alpha, dtype=np.float32).copy()
    weight[d.region.coverage] = 0.0
    weight = weight.ravel()
    sel = np.flatnonzero(weight > 1e-3)
    if sel.size == 0:
        return None
    n = person_normals(alpha, head, face_width=fw, index=sel)
    face_halo = d.recovered.halo
    if face_halo is not None:                         # continuous with the face's recovered normals
        pos = np.full(weight.size, -1, np.int64)      # where each pixel is in sel
        pos[sel] = np.arange(sel.size)
        at = pos[face_halo.index]
        both = at >= 0
        at = at[both]
        w = face_halo.weight[both, None].astype(np.float32)
        mix = face_halo.normals[both].astype(np.float32)
        own = n[at]
        mix -= own                                    # own + w (halo - own), in place
        mix *= w
        mix += own
        n[at] = _unit(mix)
    return Halo(index=sel, normals=n.astype(np.float64), weight=weight[sel])


def with_scope(d, scope: str, *, model=None, matte=None, strokes=None, rasterizer=None):
    """The decomposition ``d`` set to relight ``scope`` (:data:`SCOPES`).

    A new decomposition with a new :class:`solver.decomposition.Scope` part, sharing every other part with
    ``d`` (``d`` is unchanged). ``"person"``: the person's automatic matte (``matte``, else ``d.scope.matte``,
    else :func:`person_matte` seeded by the face and the posed model's head and neck) with the user's brush
    ``strokes`` painted on it (``alpha``), and :func:`person_halo` over that: :func:`solver.relight` and the
    renderer then relight the person outside the face by the shading ratio on those normals, under the
    lighting estimated on the face. ``"face"``: the face and its fading halo only (the matte and strokes are
    kept, so going back costs nothing). :func:`solver.decompose` runs this as its ``scope`` stage.

    Parameters
    ----------
    d : solver.decomposition.Decomposition
        The decomposition.
    scope : str
        ``"face"`` or ``"person"``.
    model : solver.model.FaceModel, optional
        The decomposition's face model (default: the shipped one).
    matte : (H, W) array_like, optional
        The person's matte, at the image's size (default ``d.scope.matte``, else computed).
    strokes : list of dict, optional
        Brush strokes (:func:`as_strokes`); None: ``d.scope.strokes``.
    rasterizer : callable, optional
        As in :func:`head_region`.

    Returns
    -------
    solver.decomposition.Decomposition

    Raises
    ------
    ValueError
        For an unknown scope, a bad stroke, or a matte not of the image's size.
    """
    if scope not in SCOPES:
        raise ValueError(f"scope must be one of {', '.join(SCOPES)}, got {scope!r}")
    strokes = tuple(as_strokes(strokes)) if strokes is not None else tuple(d.scope.strokes)
    matte = d.scope.matte if matte is None else matte
    if scope == "face" and matte is None:
        return replace(d, scope=Scope(name="face", strokes=strokes))
    model = shipped_model() if model is None else model
    head = None
    if matte is None:
        head, _ = _head(d, model, rasterizer)
        matte = person_matte(d.image, d.region.coverage, head.coverage, segmentation=selfie_segmentation(d.image))
    matte = np.asarray(matte, dtype=np.float32)
    if matte.shape != d.image.shape[:2]:
        raise ValueError(f"the matte is {matte.shape[1]} x {matte.shape[0]}, the image "
                         f"{d.image.shape[1]} x {d.image.shape[0]}")
    same = matte is d.scope.matte and strokes == tuple(d.scope.strokes) and d.scope.alpha is not None
    alpha = d.scope.alpha if same else (apply_strokes(matte, list(strokes)) if strokes else matte)
    if scope == "face":
        return replace(d, scope=Scope(name="face", matte=matte, strokes=strokes, alpha=alpha))
    halo = person_halo(d, alpha, model, head=head, rasterizer=rasterizer)
    return replace(d, scope=Scope(name="person", matte=matte, strokes=strokes, alpha=alpha, halo=halo))
