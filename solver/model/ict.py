"""The ICT Face Model Light (ICT-FaceKit, USC Institute for Creative Technologies; MIT): reading it.

A linear 3D morphable model of the whole head on one topology of 26,719 vertices: a shape is

    v = neutral + sum_i w_i identity_i + sum_j e_j expression_j

with identity weights ``w ~ N(0, 1)`` (100 modes, already scaled by their standard deviation) and
expression weights ``e`` in [0, 1] (53 ARKit blendshapes: jawOpen, mouthSmile_L, eyeBlink_R, ...).
Units are centimetres; axes x toward the picture's right, y up, z toward the viewer -- the camera-like
frame of :mod:`solver` (landmark 36, the subject's right outer eye corner, has x < 0).

The data folder (``../shared/data/ict-facekit``) holds ``shapes.npz`` (neutral, identity, expression,
their names), ``generic_neutral_mesh.obj`` (the polygons and their UVs) and ``vertex_indices.json`` (the
68 Multi-PIE landmark vertices and the fitting sets). :func:`load_ict` reads them into an
:class:`IctMesh`: the polygons triangulated (quads split along one diagonal), every triangle labelled
with its part (:data:`PARTS`, the polygon ranges of the upstream README), and the UV coordinates kept
per triangle corner (a vertex on a UV seam has several).

Reference: R. Li et al., "Learning Formation of Physically-Based Face Attributes", CVPR 2020.
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ModelError

__all__ = ["PARTS", "SKIN_PARTS", "ICT_ENV", "IctMesh", "load_ict", "default_ict_folder",
           "JAW_RIGHT", "JAW_LEFT"]

#: Environment variable naming another ICT-FaceKit folder.
ICT_ENV = "RELIGHT_ICT"
#: Parts of the topology: name -> (first, last) polygon index, inclusive (upstream README table).
PARTS = {
    "face": (0, 9229),
    "head_neck": (9230, 11143),
    "mouth_socket": (11144, 13225),
    "eye_socket_left": (13226, 13629),
    "eye_socket_right": (13630, 14033),
    "gums_tongue": (14034, 17005),
    "teeth": (17006, 21495),
    "eyeball_left": (21496, 23093),
    "eyeball_right": (23094, 24691),
    "lacrimal_left": (24692, 24854),
    "lacrimal_right": (24855, 25017),
    "eye_blend_left": (25018, 25032),
    "eye_blend_right": (25033, 25047),
    "eye_occlusion_left": (25048, 25175),
    "eye_occlusion_right": (25176, 25303),
    "eyelashes_left": (25304, 25843),
    "eyelashes_right": (25844, 26383),
}
PART_NAMES = tuple(PARTS)
#: Parts covered by skin (the face and the head and neck).
SKIN_PARTS = ("face", "head_neck")
#: Vertex ranges of the face ([0:9408]) and of the head and neck ([9409:11247]), inclusive.
FACE_VERTICES = (0, 9408)
HEAD_NECK_VERTICES = (9409, 11247)
#: Candidate vertices of the jaw line for the contour correspondence (the upstream "extended jawline"
#: sets), ordered from the ear to the chin: image landmarks 0-7 (the subject's right) and 16-9 (left).
JAW_RIGHT = (1280, 1278, 1275, 1272, 1248, 12, 820, 1834, 1902, 243, 844, 781, 1673, 2199, 801, 1447, 800)
JAW_LEFT = (3041, 3661, 3042, 4390, 3880, 3022, 3085, 2484, 4102, 4036, 3061, 2253, 3466, 3490, 3493, 3496,
            3498)
_FILES = ("shapes.npz", "generic_neutral_mesh.obj", "vertex_indices.json")


@dataclass(frozen=True, eq=False)
class IctMesh:
    """The ICT Face Model Light, as :func:`load_ict` reads it.

    Attributes
    ----------
    neutral : numpy.ndarray, shape (V, 3)
        float64, cm, model frame (x right, y up, z toward the viewer).
    identity : numpy.ndarray, shape (100, V, 3)
        float32 identity offsets (weights N(0, 1)).
    expression : numpy.ndarray, shape (53, V, 3)
        float32 expression blendshape offsets (weights in [0, 1]).
    identity_names, expression_names : tuple of str
        The modes' names (ARKit names for the expressions).
    triangles : numpy.ndarray, shape (T, 3)
        Vertex indices.
    triangle_uv : numpy.ndarray, shape (T, 3)
        Indices into ``uv``.
    uv : numpy.ndarray, shape (U, 2)
        UV in [0, 1], v up.
    triangle_part : numpy.ndarray, shape (T,)
        Each triangle's part, an index into :data:`PART_NAMES`.
    landmarks : numpy.ndarray, shape (68,)
        Vertex indices in the iBUG/Multi-PIE order.

    References
    ----------
    R. Li et al., "Learning Formation of Physically-Based Face Attributes", CVPR 2020 (ICT-FaceKit).
    """

    neutral: np.ndarray
    identity: np.ndarray
    expression: np.ndarray
    identity_names: tuple
    expression_names: tuple
    triangles: np.ndarray
    triangle_uv: np.ndarray
    uv: np.ndarray
    triangle_part: np.ndarray
    landmarks: np.ndarray

    @property
    def n_vertices(self) -> int:
        """V, the vertex count."""
        return int(self.neutral.shape[0])

    def part_mask(self, *names) -> np.ndarray:
        """The triangles of the named parts.

        Parameters
        ----------
        *names : str
            Part names of :data:`PART_NAMES`.

        Returns
        -------
        numpy.ndarray of bool, shape (T,)
        """
        ids = [PART_NAMES.index(n) for n in names]
        return np.isin(self.triangle_part, ids)

    def vertices(self, identity=None, expression=None) -> np.ndarray:
        """Vertices of a shape: neutral + identity weights . identity + expression weights . expression.

        Parameters
        ----------
        identity : array_like, shape (K,), optional
            Weights of the first K identity modes (K may be fewer than the modes).
        expression : array_like, shape (E,), optional
            Weights of the first E expressions.

        Returns
        -------
        numpy.ndarray, shape (V, 3)
            float64, cm.
        """
        v = self.neutral.copy()
        if identity is not None and np.size(identity):
            w = np.asarray(identity, dtype=np.float64)
            v += np.tensordot(w, self.identity[:w.size], axes=1)
        if expression is not None and np.size(expression):
            e = np.asarray(expression, dtype=np.float64)
            v += np.tensordot(e, self.expression[:e.size], axes=1)
        return v


def default_ict_folder() -> Path:
    """Where the ICT-FaceKit data is read from.

    Returns
    -------
    pathlib.Path
        ``$RELIGHT_ICT``, or ``../shared/data/ict-facekit`` beside the project (where the data is laid).
    """
    env = os.environ.get(ICT_ENV)
    if env:
        return Path(env)
    root = Path(__file__).resolve().parents[2]
    return root.parent / "shared" / "data" / "ict-facekit"


def _read_obj(path: Path):
    """Triangles (T, 3) of vertex indices, their UV indices (T, 3), the UVs (U, 2) and each triangle's
    polygon index (T,) from the ``f v/vt ...`` and ``vt`` lines of an OBJ (polygons fanned from their first
    corner). Written here because the mesh readers at hand (trimesh) re-index vertices at UV seams,
    which would lose the correspondence with ``shapes.npz``."""
    uv, polys = [], []
    with open(path, "r", encoding="utf-8", errors="strict") as f:
        for line in f:
            if line.startswith("vt "):
                uv.append(line.split()[1:3])
            elif line.startswith("f "):
                polys.append([tuple(c.split("/")[:2]) for c in line.split()[1:]])
    if not polys or not uv:
        raise ValueError("no faces or no texture coordinates")
    tri, tuv, pid = [], [], []
    for p, corners in enumerate(polys):
        if len(corners) < 3 or any(len(c) < 2 or not c[1] for c in corners):
            raise ValueError(f"polygon {p} has fewer than 3 corners or no texture coordinates")
        vi = [int(c[0]) - 1 for c in corners]
        ti = [int(c[1]) - 1 for c in corners]
        for k in range(1, len(corners) - 1):
            tri.append((vi[0], vi[k], vi[k + 1]))
            tuv.append((ti[0], ti[k], ti[k + 1]))
            pid.append(p)
    return (np.asarray(tri, dtype=np.int64), np.asarray(tuv, dtype=np.int64),
            np.asarray(uv, dtype=np.float64), np.asarray(pid, dtype=np.int64), len(polys))


def load_ict(folder=None) -> IctMesh:
    """Read the ICT Face Model Light.

    Parameters
    ----------
    folder : str or os.PathLike, optional
        The ICT-FaceKit folder (default :func:`default_ict_folder`).

    Returns
    -------
    IctMesh
        26,719 vertices, 100 identity modes, 53 expression blendshapes, per-corner UVs, parts and the 68
        landmark vertices.

    Raises
    ------
    solver.errors.ModelError
        With a one-line message when the folder or one of its files is missing, unreadable, or does not
        hold the expected arrays.
    """
    folder = default_ict_folder() if folder is None else Path(folder)
    if not folder.is_dir():
        raise ModelError(f"ICT-FaceKit folder not found: {folder} (set {ICT_ENV} or lay the data at "
                         f"../shared/data/ict-facekit)")
    for name in _FILES:
        if not (folder / name).is_file():
            raise ModelError(f"ICT-FaceKit folder {folder} lacks {name}")
    try:
        with np.load(folder / "shapes.npz", allow_pickle=False) as z:
            neutral = z["neutral"].astype(np.float64)
            identity = z["identity"].astype(np.float32)
            expression = z["expression"].astype(np.float32)
            identity_names = tuple(str(s) for s in z["identity_names"])
            expression_names = tuple(str(s) for s in z["expression_names"])
    except KeyError as exc:
        raise ModelError(f"{folder / 'shapes.npz'} lacks the array {exc.args[0]}") from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise ModelError(f"{folder / 'shapes.npz'} is not a readable shapes file "
                         f"({type(exc).__name__})") from None
    V = neutral.shape[0] if neutral.ndim == 2 else -1
    if (neutral.ndim != 2 or neutral.shape[1] != 3 or identity.shape[1:] != (V, 3)
            or expression.shape[1:] != (V, 3) or len(identity_names) != identity.shape[0]
            or len(expression_names) != expression.shape[0]):
        raise ModelError(f"{folder / 'shapes.npz'}: inconsistent array shapes (neutral {neutral.shape}, "
                         f"identity {identity.shape}, expression {expression.shape})")
    if not (np.all(np.isfinite(neutral)) and np.all(np.isfinite(identity)) and np.all(np.isfinite(expression))):
        raise ModelError(f"{folder / 'shapes.npz'} holds NaN or infinite values")
    try:
        tri, tuv, uv, pid, n_poly = _read_obj(folder / "generic_neutral_mesh.obj")
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ModelError(f"{folder / 'generic_neutral_mesh.obj'} is not a readable mesh ({exc})") from None
    if tri.max() >= V or tri.min() < 0 or tuv.max() >= len(uv) or tuv.min() < 0:
        raise ModelError(f"{folder / 'generic_neutral_mesh.obj'} does not match shapes.npz "
                         f"({V} vertices)")
    if n_poly != PARTS["eyelashes_right"][1] + 1:
        raise ModelError(f"{folder / 'generic_neutral_mesh.obj'} has {n_poly} polygons, not the "
                         f"{PARTS['eyelashes_right'][1] + 1} of the ICT Face Model Light")
    part = np.empty(pid.size, dtype=np.int64)
    for k, (lo, hi) in enumerate(PARTS.values()):
        part[(pid >= lo) & (pid <= hi)] = k
    try:
        with open(folder / "vertex_indices.json", "r", encoding="utf-8") as f:
            landmarks = np.asarray(json.load(f)["idx_to_landmark_verts"], dtype=np.int64)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise ModelError(f"{folder / 'vertex_indices.json'} is not readable ({type(exc).__name__})") from None
    if landmarks.shape != (68,) or landmarks.min() < 0 or landmarks.max() >= V:
        raise ModelError(f"{folder / 'vertex_indices.json'}: expected 68 landmark vertex indices")
    return IctMesh(neutral=neutral, identity=identity, expression=expression, identity_names=identity_names,
                   expression_names=expression_names, triangles=tri, triangle_uv=tuv, uv=uv,
                   triangle_part=part, landmarks=landmarks)
