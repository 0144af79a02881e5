"""The v2 model's appearance frame: the ICT face UV tile rasterized to texels.

Model v2 (issue 11) keeps albedo, normals and SH basis images (Eq. 1-9, 17-19) on the texels of the ICT
Face Model Light's UV layout instead of the pixels of a canonical photo: the face part's UVs lie in the
tile [0, 1]^2 (head and neck in [1, 2] x [0, 1], gums, teeth further right; the eyeballs reuse [0, 1]^2
for their own texture), so the face's texels are the tile rasterized at ``resolution`` texels a side.

Texel conventions (those of :mod:`solver.raster`, as if the tile were a photo): texel ``(col, row)`` has
its centre at ``x = u R - 1/2``, ``y = (1 - v) R - 1/2`` (rows from the top, v up), so
:func:`solver.raster.rasterize` on the face triangles with ``xy = uv_to_texel(uv)`` gives, per texel, the
triangle it lies in and its barycentric coordinates; any per-vertex quantity (positions of a shape,
vertex normals) is evaluated at the texels by that barycentric combination (:meth:`TexelFrame.evaluate`,
or :meth:`TexelFrame.matrix` as a sparse (N, V) map). Texels are listed in row-major mask order, as the
pixels of :class:`solver.model.face_model.FaceModel`.

Regions (:func:`region_labels`): skin, eyebrows, eye surround (the eyelids) and lips, drawn into the
texel grid from the 68 landmark vertices' own UVs (polygons built from the iBUG contours, see there).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.sparse import csr_matrix

from ..raster import rasterize

__all__ = ["DEFAULT_RESOLUTION", "REGION_NAMES", "TexelFrame", "texel_frame", "uv_to_texel",
           "texel_to_uv", "vertex_normals", "landmark_uv", "region_labels", "RenderMesh", "render_mesh",
           "MODEL_PARTS", "unique_pairs"]

#: Texels per side of the face tile. Measured on the ICT face part: 160 -> 24,492 face texels,
#: 176 -> 29,628, 192 -> 35,257, 256 -> 62,684 (issue 11 asks >= 20,000). 176 keeps the v2 model file
#: under 40 MB with float16 storage and samples the Yale crops' face (about 110 px between the cheeks)
#: at about one texel per crop pixel there.
DEFAULT_RESOLUTION = 176
#: Region labels of :func:`region_labels`.
REGION_NAMES = ("skin", "eyebrow", "eye", "lip")
#: The parts the v2 model keeps (the rest -- lacrimal fluid, eye blend and occlusion meshes, eyelashes --
#: are render tricks of the upstream rig; they are the last vertices and triangles, so the kept ones are
#: a prefix of both).
MODEL_PARTS = ("face", "head_neck", "mouth_socket", "eye_socket_left", "eye_socket_right", "gums_tongue",
               "teeth", "eyeball_left", "eyeball_right")


def uv_to_texel(uv, resolution: int) -> np.ndarray:
    """UV coordinates as texel coordinates.

    Parameters
    ----------
    uv : array_like, shape (..., 2)
        UV in [0, 1], v up.
    resolution : int
        Texels per side of the tile.

    Returns
    -------
    numpy.ndarray, shape (..., 2)
        ``(x, y)`` = (column, row from the top), texel centres at integers.
    """
    uv = np.asarray(uv, dtype=np.float64)
    return np.stack([uv[..., 0] * resolution - 0.5, (1.0 - uv[..., 1]) * resolution - 0.5], axis=-1)


def texel_to_uv(xy, resolution: int) -> np.ndarray:
    """Texel coordinates as UV: the inverse of :func:`uv_to_texel`.

    Parameters
    ----------
    xy : array_like, shape (..., 2)
        (column, row from the top).
    resolution : int
        Texels per side of the tile.

    Returns
    -------
    numpy.ndarray, shape (..., 2)
        UV, v up.
    """
    xy = np.asarray(xy, dtype=np.float64)
    return np.stack([(xy[..., 0] + 0.5) / resolution, 1.0 - (xy[..., 1] + 0.5) / resolution], axis=-1)


def vertex_normals(vertices, triangles) -> np.ndarray:
    """Unit area-weighted vertex normals.

    The sum of the incident triangles' cross products; counter-clockwise triangles face outward, as the
    ICT mesh is wound.

    Parameters
    ----------
    vertices : array_like, shape (V, 3)
        Vertex positions.
    triangles : array_like of int, shape (T, 3)
        Vertex indices.

    Returns
    -------
    numpy.ndarray, shape (V, 3)
        Unit normals; (0, 0, 1) for vertices of no triangle.
    """
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    fn = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])       # 2 x area, outward
    # each triangle's normal onto its three corners: a weighted bincount per axis accumulates repeated
    # indices (np.add.at does the same ~10x slower)
    corners = t.ravel()
    n = np.stack([np.bincount(corners, weights=np.repeat(fn[:, a], 3), minlength=v.shape[0])
                  for a in range(3)], axis=1)
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    out = np.where(norm > 1e-12, n / np.maximum(norm, 1e-12), [0.0, 0.0, 1.0])
    return out


@dataclass(frozen=True, eq=False)
class TexelFrame:
    """The face tile's texels and where each lies on the mesh.

    Attributes
    ----------
    resolution : int
        R, texels per side.
    mask : numpy.ndarray of bool, shape (R, R)
        The texels covered by the part.
    triangle : numpy.ndarray, shape (N,)
        Per texel (row-major), the mesh triangle it lies in (index into the mesh's triangle list).
    vertex : numpy.ndarray, shape (N, 3)
        That triangle's vertex ids.
    bary : numpy.ndarray, shape (N, 3)
        The texel centre's barycentric coordinates.
    """

    resolution: int
    mask: np.ndarray
    triangle: np.ndarray
    vertex: np.ndarray
    bary: np.ndarray

    @property
    def n_texels(self) -> int:
        """N, the texels of the part."""
        return int(self.triangle.size)

    def texel_xy(self) -> np.ndarray:
        """Texel coordinates (column, row) of the texels, row-major.

        Returns
        -------
        numpy.ndarray, shape (N, 2)
        """
        r, c = np.nonzero(self.mask)
        return np.stack([c, r], axis=1).astype(np.float64)

    def evaluate(self, values) -> np.ndarray:
        """Per-vertex values at the texels: the barycentric combination of each texel's triangle corners.

        Parameters
        ----------
        values : array_like, shape (V, ...)
            Per-vertex values.

        Returns
        -------
        numpy.ndarray, shape (N, ...)
        """
        v = np.asarray(values, dtype=np.float64)
        b = self.bary.reshape(self.bary.shape + (1,) * (v.ndim - 1))
        return (b * v[self.vertex]).sum(axis=1)

    def matrix(self, n_vertices: int):
        """:meth:`evaluate` as a sparse matrix: ``S @ values == evaluate(values)``.

        Parameters
        ----------
        n_vertices : int
            V, the mesh's vertex count.

        Returns
        -------
        scipy.sparse.csr_matrix, shape (N, V)
        """
        N = self.n_texels
        return csr_matrix((self.bary.ravel(), (np.repeat(np.arange(N), 3), self.vertex.ravel())),
                          shape=(N, n_vertices))

    def to_image(self, values, fill=0.0) -> np.ndarray:
        """Scatter per-texel values into a texel image.

        Parameters
        ----------
        values : array_like, shape (N, ...)
            Per-texel values.
        fill : float, optional
            The value outside the mask.

        Returns
        -------
        numpy.ndarray, shape (R, R, ...)
        """
        v = np.asarray(values)
        out = np.full(self.mask.shape + v.shape[1:], fill, dtype=v.dtype if v.dtype.kind == "f" else float)
        out[self.mask] = v
        return out


def texel_frame(mesh, resolution: int = DEFAULT_RESOLUTION, part: str = "face") -> TexelFrame:
    """Rasterize ``part``'s triangles of an :class:`solver.model.ict.IctMesh` in UV space.

    Each triangle corner is its own raster vertex (so UV seams need no care); the interpolated attributes
    are the corners' unit vectors, i.e. the barycentric coordinates. The UV chart does not overlap itself,
    so the (constant) depth plays no part.

    Parameters
    ----------
    mesh : solver.model.ict.IctMesh
        The ICT mesh.
    resolution : int, optional
        Texels per side (default :data:`DEFAULT_RESOLUTION`).
    part : str, optional
        The mesh part whose UV tile is rasterized.

    Returns
    -------
    TexelFrame

    Raises
    ------
    ValueError
        For a resolution under 8.
    """
    R = int(resolution)
    if R < 8:
        raise ValueError(f"texel resolution must be at least 8, got {resolution}")
    tri_ids = np.nonzero(mesh.part_mask(part))[0]
    T = tri_ids.size
    corner_uv = mesh.uv[mesh.triangle_uv[tri_ids]].reshape(-1, 2)           # (3T, 2)
    xy = uv_to_texel(corner_uv, R)
    # UDIM tiles: shift the part's tile to the origin (the face is already in [0, 1]^2)
    tile = np.floor(np.median(corner_uv[:, 0]))
    xy[:, 0] -= tile * R
    attrs = np.tile(np.eye(3), (T, 1))
    ras = rasterize(xy, np.zeros(3 * T), np.arange(3 * T).reshape(T, 3), (R, R), attrs)
    mask = ras.coverage
    local = ras.triangle[mask].astype(np.int64)
    bary = ras.attributes[mask].astype(np.float64)
    bary /= bary.sum(axis=1, keepdims=True)
    tri = tri_ids[local]
    return TexelFrame(R, mask, tri, mesh.triangles[tri], bary)


def landmark_uv(mesh) -> np.ndarray:
    """UV of the 68 landmark vertices.

    The UV of each one's first corner in the face part (the face landmarks lie on no UV seam).

    Parameters
    ----------
    mesh : solver.model.ict.IctMesh
        The ICT mesh.

    Returns
    -------
    numpy.ndarray, shape (68, 2)
    """
    face = mesh.part_mask("face")
    tri = mesh.triangles[face].ravel()
    tuv = mesh.triangle_uv[face].ravel()
    first = {}
    for v, t in zip(tri.tolist(), tuv.tolist()):
        first.setdefault(v, t)
    return mesh.uv[[first[int(v)] for v in mesh.landmarks]]


def _scaled(points, factor):
    c = points.mean(axis=0)
    return c + factor * (points - c)


def region_labels(frame: TexelFrame, mesh) -> np.ndarray:
    """Region label per texel, indices into :data:`REGION_NAMES`.

    Drawn in texel space (``cv2.fillPoly``) from the landmarks' UVs (:func:`landmark_uv`), in this order
    (later ones win):

    * eye surround: an ellipse about the eye contour's centre (landmarks 36-41, 42-47), 1.5 eye widths
      (corner to corner) wide and 0.8 high -- the eyelids around the UV hole of the eye;
    * eyebrow: a band along the brow points (17-21, 22-26), half as high as the brow-to-upper-lid
      distance (landmarks 37-38, 43-44), centred on the brow line and 10 % longer than it;
    * lip: the outer lip contour (48-59) scaled by 1.1 (the mouth opening is a hole in the UV chart).

    The rest is skin.

    Parameters
    ----------
    frame : TexelFrame
        The face tile's texels.
    mesh : solver.model.ict.IctMesh
        The ICT mesh (its landmark vertices).

    Returns
    -------
    numpy.ndarray, shape (N,)
    """
    R = frame.resolution
    lm = uv_to_texel(landmark_uv(mesh), R)
    img = np.zeros((R, R), dtype=np.uint8)

    def fill(poly, label):
        cv2.fillPoly(img, [np.round(poly * 16).astype(np.int32)], int(label), lineType=cv2.LINE_8, shift=4)

    for eye in (np.arange(36, 42), np.arange(42, 48)):
        c, width = lm[eye].mean(axis=0), float(np.linalg.norm(lm[eye[3]] - lm[eye[0]]))
        t = np.linspace(0.0, 2.0 * np.pi, 48, endpoint=False)
        fill(c + np.stack([0.75 * width * np.cos(t), 0.4 * width * np.sin(t)], axis=1), REGION_NAMES.index("eye"))
    for brow, lid in ((np.arange(17, 22), (37, 38)), (np.arange(22, 27), (43, 44))):
        b = _scaled(lm[brow], 1.1)
        h = 0.25 * float(np.mean(lm[list(lid), 1]) - np.mean(lm[brow, 1]))
        fill(np.concatenate([b - [0.0, h], (b + [0.0, h])[::-1]]), REGION_NAMES.index("eyebrow"))
    fill(_scaled(lm[48:60], 1.1), REGION_NAMES.index("lip"))
    return img[frame.mask].astype(np.int64)


@dataclass(frozen=True, eq=False)
class RenderMesh:
    """The model mesh split at UV seams for rasterization.

    Attributes
    ----------
    vertex : numpy.ndarray, shape (K,)
        Render vertex ``k`` is mesh vertex ``vertex[k]``.
    texel : numpy.ndarray, shape (K, 2)
        Its texel coordinates (:func:`uv_to_texel` of its UV; only the face part's corners index the face
        texels, other parts' UVs lie in other tiles or, for the eyeballs, in their own texture).
    triangles : numpy.ndarray, shape (T, 3)
        Render vertex indices.
    part : numpy.ndarray, shape (T,)
        Each triangle's part, an index into :data:`solver.model.ict.PART_NAMES`.
    """

    vertex: np.ndarray
    texel: np.ndarray
    triangles: np.ndarray
    part: np.ndarray


def unique_pairs(a, b) -> tuple[np.ndarray, np.ndarray]:
    """The distinct ``(a, b)`` pairs of two integer arrays, and each input's index among them.

    ``np.unique(np.stack([a, b], 1), axis=0, return_inverse=True)``, by one int64 key a pair: ``axis=0``
    sorts rows as opaque records, ~10x slower.

    Parameters
    ----------
    a, b : array_like of int, shape (n,)
        Non-negative integers, equal lengths.

    Returns
    -------
    pairs : numpy.ndarray, shape (P, 2), int64
        Lexicographic order.
    inverse : numpy.ndarray, shape (n,)
        ``pairs[inverse] == stack([a, b], 1)``.
    """
    a = np.asarray(a, dtype=np.int64).ravel()
    b = np.asarray(b, dtype=np.int64).ravel()
    base = int(b.max()) + 1 if b.size else 1
    key, inverse = np.unique(a * base + b, return_inverse=True)
    return np.stack(np.divmod(key, base), axis=1), inverse.ravel()


def render_mesh(mesh, resolution: int = DEFAULT_RESOLUTION, parts=MODEL_PARTS) -> RenderMesh:
    """The mesh split at UV seams: one render vertex per distinct (vertex, UV) corner pair.

    Parameters
    ----------
    mesh : solver.model.ict.IctMesh
        The ICT mesh.
    resolution : int, optional
        Texels per side of the UV tile.
    parts : sequence of str, optional
        The parts kept (default :data:`MODEL_PARTS`).

    Returns
    -------
    RenderMesh
    """
    keep = np.nonzero(mesh.part_mask(*parts))[0]
    pairs, inverse = unique_pairs(mesh.triangles[keep].ravel(), mesh.triangle_uv[keep].ravel())
    return RenderMesh(vertex=pairs[:, 0].astype(np.int64),
                      texel=uv_to_texel(mesh.uv[pairs[:, 1]], resolution),
                      triangles=inverse.reshape(-1, 3).astype(np.int64),
                      part=mesh.triangle_part[keep].astype(np.int64))
