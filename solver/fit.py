"""Pose, identity and expression from 68 landmarks: the weak-perspective fit of Eq. 2-3, extended.

The posed model projects a 3D model point ``p`` (model frame: X right, Y up, Z toward the viewer; the ICT
Face Model's cm, :mod:`solver.model.ict`) to the photo pixel::

    (x, y) = f * P R p + t,      P = [[1, 0, 0], [0, -1, 0]]   (image rows grow downward)

with scale ``f``, rotation ``R = Rz(roll) Ry(yaw) Rx(pitch)`` and 2D translation ``t``. The camera-space
position of ``p`` is ``f R p`` (x right, y up, z toward the viewer), so camera-space normals are ``R n``.

:func:`fit_face` fits that :class:`Pose` with identity weights (prior N(0, 1), as in Blanz & Vetter 1999)
and expression weights (in [0, 1], L1 sparsity prior) to all 68 landmarks with a robust (soft-L1) loss,
the jaw line matched to the face's outline each round (contour correspondence, as eos does), and returns a
:class:`FaceFit`. :func:`rendered_landmarks` gives the landmarks of a synthetic render of the model, for
its tests and ``benchmarks/fit_synthetic.py``.
"""

from __future__ import annotations

import time
import weakref
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import csr_matrix
from scipy.spatial import Delaunay

from .landmarks import as_landmarks, check_landmark_geometry
from .model.ict import FACE_VERTICES, JAW_LEFT, JAW_RIGHT, PART_NAMES
from .model.warp import similarity_fit
from .raster import rasterize

_FLIP = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def rotation_matrix(pitch: float, yaw: float, roll: float) -> np.ndarray:
    """The rotation ``R = Rz(roll) Ry(yaw) Rx(pitch)`` (camera space, right-handed).

    Parameters
    ----------
    pitch, yaw, roll : float
        Angles in radians.

    Returns
    -------
    numpy.ndarray, shape (3, 3)
    """
    cx, sx = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    cz, sz = np.cos(roll), np.sin(roll)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


@dataclass(frozen=True)
class Pose:
    """Weak-perspective pose: ``x = scale * P R p + translation`` (see the module docstring).

    Attributes
    ----------
    scale : float
        Pixels per model unit (cm).
    pitch, yaw, roll : float
        Degrees; ``R = Rz(roll) Ry(yaw) Rx(pitch)``.
    translation : tuple of float
        (x, y) in pixels.
    """

    scale: float
    pitch: float
    yaw: float
    roll: float
    translation: tuple[float, float]

    @property
    def rotation(self) -> np.ndarray:
        """``R`` (3, 3), model -> camera (:func:`rotation_matrix`)."""
        return rotation_matrix(*np.radians([self.pitch, self.yaw, self.roll]))

    def project(self, points) -> tuple[np.ndarray, np.ndarray]:
        """Project model points into the photo.

        Parameters
        ----------
        points : array_like, shape (N, 3)
            Model-frame points (cm).

        Returns
        -------
        xy : numpy.ndarray, shape (N, 2)
            Image coordinates (x, y) in pixels.
        depth : numpy.ndarray, shape (N,)
            Depth toward the viewer (larger is closer), in pixels.
        """
        cam = self.scale * (np.asarray(points, dtype=np.float64) @ self.rotation.T)
        return cam @ _FLIP.T + np.asarray(self.translation), cam[:, 2]

    def as_dict(self) -> dict:
        """``{"scale", "pitch_deg", "yaw_deg", "roll_deg", "translation"}``, as ``relight estimate --json`` prints it."""
        return {"scale": self.scale, "pitch_deg": self.pitch, "yaw_deg": self.yaw, "roll_deg": self.roll,
                "translation": list(self.translation)}


#: The expressions :func:`fit_face` fits by default (ARKit names of the ICT model): the ones that move the
#: 68 landmarks most distinctly -- the jaw, lip corners, lip shape, eyelids and brows. The other 39 are
#: held at 0. ``expressions="all"`` fits all 53 (measured in ``benchmarks/fit_synthetic.py``).
DEFAULT_EXPRESSIONS = ("jawOpen", "mouthSmile_L", "mouthSmile_R", "mouthStretch_L", "mouthStretch_R",
                       "mouthFunnel", "mouthPucker", "mouthClose", "eyeBlink_L", "eyeBlink_R",
                       "browInnerUp_L", "browInnerUp_R", "browDown_L", "browDown_R")
#: Jaw-line landmarks whose model vertex is chosen by the contour correspondence (landmark 8, the chin,
#: stays on its vertex): 0-7 on the subject's right (picture left), 9-16 on the subject's left.
CONTOUR_RIGHT = np.arange(0, 8)
CONTOUR_LEFT = np.arange(9, 17)
#: Landmarks of the first round, before any contour correspondence: brows, nose, eyes, mouth and the chin.
INNER_LANDMARKS = np.concatenate([[8], np.arange(17, 68)])
_MAX_YAW = np.radians(80.0)
#: :func:`rendered_landmarks`: a jaw landmark's vertex is visible when the z-buffer in front of it is within
#: this many cm of its own depth.
VISIBLE_DEPTH_CM = 1.0
_MAX_PITCH = np.radians(60.0)


@dataclass
class FaceFit:
    """Result of :func:`fit_face`.

    Attributes
    ----------
    pose : Pose
        Weak perspective, model units cm -> pixels.
    identity : numpy.ndarray, shape (K,)
        Weights of the first K identity modes (prior N(0, 1)).
    expression : numpy.ndarray, shape (53,)
        Weights in [0, 1] in the mesh's ``expression_names`` order (the expressions not fitted are 0).
    residual_px : numpy.ndarray, shape (68,)
        Distance between each photo landmark and the projection of its model point.
    vertices : numpy.ndarray, shape (68,)
        The model vertex of each landmark after the contour step (for the jaw landmarks, the nearer end
        of the outline segment they were matched to: the jaw line moves with the pose).
    anchors : numpy.ndarray, shape (68, 2)
        Vertex pairs of the exact model points.
    weights : numpy.ndarray, shape (68, 2)
        Their weights (:meth:`landmark_points`).
    info : dict
        ``rms_px`` (over all 68), ``rms_inner_px`` (17-67), ``nfev``, ``rounds``, ``cost``, ``status``,
        ``time_s``, ``n_identity``, ``expressions`` (the names fitted), ``iod_px`` (the landmarks'
        outer-eye-corner distance, the unit of ``landmark_sigma``).
    """

    pose: Pose
    identity: np.ndarray
    expression: np.ndarray
    residual_px: np.ndarray
    vertices: np.ndarray
    anchors: np.ndarray
    weights: np.ndarray
    info: dict = field(default_factory=dict)

    def expression_weights(self, mesh) -> dict:
        """The 53 expression weights by name.

        Parameters
        ----------
        mesh : solver.model.ict.IctMesh
            The mesh fitted (its ``expression_names``).

        Returns
        -------
        dict of str to float
        """
        return dict(zip(mesh.expression_names, map(float, self.expression)))

    def mesh_vertices(self, mesh) -> np.ndarray:
        """Model-frame vertices of the fitted shape (project them with ``pose.project``).

        Parameters
        ----------
        mesh : solver.model.ict.IctMesh
            The mesh fitted.

        Returns
        -------
        numpy.ndarray, shape (V, 3)
        """
        return mesh.vertices(self.identity, self.expression)

    def landmark_points(self, mesh) -> np.ndarray:
        """Model-frame points the landmarks were fitted to (``weights``-mix of the ``anchors``).

        Parameters
        ----------
        mesh : solver.model.ict.IctMesh
            The mesh fitted.

        Returns
        -------
        numpy.ndarray, shape (68, 3)
        """
        idx = np.unique(self.anchors)
        V = mesh.neutral[idx] + np.tensordot(self.identity, mesh.identity[:self.identity.size, idx], axes=1) \
            + np.tensordot(self.expression, mesh.expression[:, idx], axes=1)
        pos = np.searchsorted(idx, self.anchors)
        return (V[pos] * self.weights[..., None]).sum(1)


@dataclass(frozen=True, eq=False)
class _FitBasis:
    """The rows of an :class:`~solver.model.ict.IctMesh` that the landmark fit reads, gathered once per mesh.

    ``index`` (n,) mesh vertex indices: the 68 landmark vertices, the jaw-line candidates and the outer-face
    "contour pool" (face vertices outside the brows-eyes-nose-mouth hull, below the temples); ``mean``
    (n, 3), ``identity`` (100, n, 3), ``expression`` (53, n, 3) float64 rows of them. ``landmark_rows``
    (68,) rows of the landmark vertices; ``tris`` (T, 3) rows: the face triangles of the pool;
    ``edge_tris`` (E, 2) the two triangles beside each interior pool edge and ``edge_rows`` (E, 2) its
    ends; ``incidence`` (n, T) sparse vertex-triangle incidence; ``right``/``left`` (n,) bool: the pool
    rows on each side (model x < 0: the subject's right); ``jaw_right``/``jaw_left`` rows of JAW_RIGHT /
    JAW_LEFT.
    """

    index: np.ndarray
    mean: np.ndarray
    identity: np.ndarray
    expression: np.ndarray
    landmark_rows: np.ndarray
    tris: np.ndarray
    edge_tris: np.ndarray
    edge_rows: np.ndarray
    incidence: object
    right: np.ndarray
    left: np.ndarray
    jaw_right: np.ndarray
    jaw_left: np.ndarray


_BASES: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _fit_basis(mesh) -> _FitBasis:
    """The cached :class:`_FitBasis` of ``mesh`` (built on first use, ~0.1 s; kept while the mesh lives)."""
    basis = _BASES.get(mesh)
    if basis is None:
        basis = _BASES[mesh] = _build_fit_basis(mesh)
    return basis


def _build_fit_basis(mesh) -> _FitBasis:
    V0 = mesh.neutral
    lm = np.asarray(mesh.landmarks)
    # the pool: face vertices outside the 2D (x, y) hull of the inner landmarks (whose nose, lips and eyelids
    # have outlines of their own) and below the temples (1.5 cm above landmarks 0 / 16)
    face = np.arange(FACE_VERTICES[0], FACE_VERTICES[1] + 1)
    inner = Delaunay(V0[lm[17:68], :2])
    top = max(V0[lm[0], 1], V0[lm[16], 1]) + 1.5
    outer = (inner.find_simplex(V0[face, :2]) < 0) & (V0[face, 1] <= top)
    in_pool = np.zeros(mesh.n_vertices, dtype=bool)
    in_pool[face[outer]] = True
    tri = mesh.triangles[mesh.part_mask("face")]
    tri = tri[in_pool[tri].all(axis=1)]
    jaw = np.asarray(JAW_RIGHT + JAW_LEFT)
    index = np.unique(np.concatenate([lm, jaw, tri.ravel()]))
    row = np.full(mesh.n_vertices, -1, dtype=np.int64)
    row[index] = np.arange(index.size)
    tris = row[tri]
    # interior edges of the pool and the two triangles beside each (an edge with one triangle is the pool's
    # border, never a silhouette)
    e = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    t = np.tile(np.arange(len(tris)), 3)
    key = np.sort(e, axis=1)
    order = np.lexsort((key[:, 1], key[:, 0]))
    key, t = key[order], t[order]
    pair = np.nonzero(np.all(key[1:] == key[:-1], axis=1))[0]
    n = index.size
    inc = csr_matrix((np.ones(tris.size), (tris.ravel(), np.repeat(np.arange(len(tris)), 3))),
                     shape=(n, len(tris)))
    x = V0[index, 0]
    pooled = np.zeros(n, dtype=bool)
    pooled[np.unique(tris)] = True
    return _FitBasis(
        index=index, mean=V0[index].astype(np.float64),
        identity=np.ascontiguousarray(mesh.identity[:, index], dtype=np.float64),
        expression=np.ascontiguousarray(mesh.expression[:, index], dtype=np.float64),
        landmark_rows=row[lm], tris=tris, edge_tris=np.stack([t[pair], t[pair + 1]], axis=1),
        edge_rows=key[pair], incidence=inc, right=pooled & (x < 0), left=pooled & (x > 0),
        jaw_right=row[np.asarray(JAW_RIGHT)], jaw_left=row[np.asarray(JAW_LEFT)])


def _expression_indices(mesh, expressions) -> np.ndarray:
    names = list(mesh.expression_names)
    if isinstance(expressions, str):
        if expressions != "all":
            raise ValueError(f"expressions must be 'all' or a list of names/indices, not {expressions!r}")
        return np.arange(len(names))
    out = []
    for e in expressions:
        if isinstance(e, str):
            if e not in names:
                raise ValueError(f"unknown expression {e!r} (the mesh has {', '.join(names)})")
            out.append(names.index(e))
        else:
            k = int(e)
            if not 0 <= k < len(names):
                raise ValueError(f"expression index {k} out of range 0..{len(names) - 1}")
            out.append(k)
    return np.unique(np.asarray(out, dtype=np.int64))


def _nearest_on_segments(pa, pb, q):
    """For each point of ``q`` (L, 2) the nearest point on the 2D segments ``pa``-``pb`` (S, 2): the
    segment's index (L,) and the position ``s`` in [0, 1] along it (L,)."""
    d = pb - pa
    n2 = np.maximum((d ** 2).sum(1), 1e-12)
    s = np.clip(((q[:, None, :] - pa[None]) * d[None]).sum(-1) / n2, 0.0, 1.0)      # (L, S)
    dist = ((pa[None] + s[..., None] * d[None] - q[:, None, :]) ** 2).sum(-1)
    k = np.argmin(dist, axis=1)
    return k, s[np.arange(len(q)), k]


def _contour_anchors(basis: _FitBasis, cam: np.ndarray, proj: np.ndarray, obs: np.ndarray):
    """The model point of each jaw landmark (0-7, 9-16) for the current shape and pose.

    The pattern of eos's contour and occluding-edge correspondences (P. Huber et al., "A Multiresolution
    3D Morphable Face Model and Fitting Framework", VISAPP 2016): a photo's jaw landmarks lie on the face's
    visible outline, which for a turned head is not a fixed set of vertices. The candidates of a landmark
    on one side are (a) the occluding edges of that side of the outer-face pool -- interior edges between
    a triangle facing the camera and one facing away: the silhouette --, (b) the side's extended jaw line
    (``JAW_RIGHT``/``JAW_LEFT``, consecutive vertices as segments) and (c) the landmark's own vertex, (b)
    and (c) where they face the camera. The landmark takes the nearest point of its candidates in the
    image, anywhere along a segment (so the outline is followed between vertices too); the chin (8)
    keeps its vertex.

    ``cam`` (n, 3) camera-space basis rows (``scale * R p``), ``proj`` (n, 2) their projections, ``obs``
    (68, 2) the photo's landmarks. Returns ``{landmark: (row_a, row_b, s)}``: the point
    ``(1 - s) row_a + s row_b``.
    """
    a, b, c = cam[basis.tris[:, 0]], cam[basis.tris[:, 1]], cam[basis.tris[:, 2]]
    nz = np.cross(b - a, c - a)[:, 2]                   # toward the viewer: > 0 faces the camera
    front = nz > 0
    silhouette = basis.edge_rows[front[basis.edge_tris[:, 0]] != front[basis.edge_tris[:, 1]]]
    facing = basis.incidence @ nz > 0                   # area-weighted vertex normal faces the camera
    out = {}
    for marks, side, jaw in ((CONTOUR_RIGHT, basis.right, basis.jaw_right),
                             (CONTOUR_LEFT, basis.left, basis.jaw_left)):
        seg = [silhouette[side[silhouette].all(axis=1)]]
        jaw_seg = np.stack([jaw[:-1], jaw[1:]], axis=1)
        seg.append(jaw_seg[facing[jaw_seg].all(axis=1)])
        own = basis.landmark_rows[marks]
        for j, r in zip(marks, own):
            cand = np.concatenate(seg + ([np.array([[r, r]])] if facing[r] else []))
            if len(cand) == 0:
                continue
            k, t = _nearest_on_segments(proj[cand[:, 0]], proj[cand[:, 1]], obs[j:j + 1])
            out[int(j)] = (int(cand[k[0], 0]), int(cand[k[0], 1]), float(t[0]))
    return out


def _rotation_and_derivatives(ang):
    """R = Rz(roll) Ry(yaw) Rx(pitch) (as :func:`rotation_matrix`) and dR/d(pitch, yaw, roll) (3, 3, 3)."""
    cx, sx = np.cos(ang[0]), np.sin(ang[0])
    cy, sy = np.cos(ang[1]), np.sin(ang[1])
    cz, sz = np.cos(ang[2]), np.sin(ang[2])
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    dRx = np.array([[0, 0, 0], [0, -sx, -cx], [0, cx, -sx]])
    dRy = np.array([[-sy, 0, cy], [0, 0, 0], [-cy, 0, -sy]])
    dRz = np.array([[-sz, -cz, 0], [cz, -sz, 0], [0, 0, 0]])
    return Rz @ Ry @ Rx, np.stack([Rz @ Ry @ dRx, Rz @ dRy @ Rx, dRz @ Ry @ Rx])


def _robust_loss(n_data: int, c: float):
    """soft-L1 (``2 c^2 (sqrt(1 + z / c^2) - 1)``, least_squares' own) on the first ``n_data`` residuals and
    plain squares on the rest (the priors): a least_squares loss callable returning rho, rho', rho'' of
    z = r^2. Written here because least_squares' built-in losses act on every residual, priors included."""

    def loss(z):
        rho = np.empty((3, z.size))
        u = 1.0 + z[:n_data] / c ** 2
        s = np.sqrt(u)
        rho[0, :n_data] = 2.0 * c ** 2 * (s - 1.0)
        rho[1, :n_data] = 1.0 / s
        rho[2, :n_data] = -0.5 / (c ** 2 * u * s)
        rho[0, n_data:] = z[n_data:]
        rho[1, n_data:] = 1.0
        rho[2, n_data:] = 0.0
        return rho

    return loss


def _solve_round(x0, M, A, B, target, sigma, prior_identity, sparsity, f_scale, bounds, max_nfev):
    """One least-squares solve of the extended Eq. 3 for fixed correspondences, analytic Jacobian.

    ``x = (log f, pitch, yaw, roll, t_x, t_y, w (K), e (E))``; ``M`` (U, 3), ``A`` (K, U, 3), ``B`` (E, U, 3)
    the model rows of the U landmarks ``target`` (U, 2). Residuals: the landmarks
    ``(f P R (M + A w + B e) + t - target) / sigma`` (soft-L1 with scale ``f_scale``), the identity prior
    ``sqrt(prior_identity) w`` (N(0, 1)), and one sparsity residual ``sqrt(1 + 2 sparsity sum(e))``, whose
    square ``1 + 2 sparsity sum(e)`` is an exact, smooth L1 penalty on e >= 0 (e bounded to [0, 1]).
    """
    K, E, U = A.shape[0], B.shape[0], M.shape[0]
    flip = np.array([1.0, -1.0])
    sq = np.sqrt(prior_identity)
    Af, Bf = A.reshape(K, 3 * U), B.reshape(E, 3 * U)
    n = 6 + K + E

    def shape(x):
        return M + (x[6:6 + K] @ Af + x[6 + K:] @ Bf).reshape(U, 3)

    def sparse(e):
        return np.sqrt(1.0 + 2.0 * sparsity * e.sum())

    def fun(x):
        R = rotation_matrix(*x[1:4])
        proj = np.exp(x[0]) * (shape(x) @ R[:2].T) * flip + x[4:6]
        return np.concatenate([((proj - target) / sigma).ravel(), sq * x[6:6 + K], [sparse(x[6 + K:])]])

    def jac(x):
        R, dR = _rotation_and_derivatives(x[1:4])
        P = shape(x)
        g = np.exp(x[0]) / sigma
        J = np.zeros((2 * U + K + 1, n))
        J[:2 * U, 0] = (g * (P @ R[:2].T) * flip).ravel()
        for k in range(3):
            J[:2 * U, 1 + k] = (g * (P @ dR[k][:2].T) * flip).ravel()
        J[0:2 * U:2, 4] = 1.0 / sigma
        J[1:2 * U:2, 5] = 1.0 / sigma
        J[:2 * U, 6:6 + K] = (g * (A @ R[:2].T) * flip).reshape(K, 2 * U).T
        J[:2 * U, 6 + K:] = (g * (B @ R[:2].T) * flip).reshape(E, 2 * U).T
        J[2 * U:2 * U + K, 6:6 + K] = sq * np.eye(K)
        J[-1, 6 + K:] = sparsity / sparse(x[6 + K:])
        return J

    lo, hi = bounds
    return least_squares(fun, np.clip(x0, lo, hi), jac=jac, bounds=(lo, hi), loss=_robust_loss(2 * U, f_scale),
                         f_scale=1.0, x_scale="jac", max_nfev=max_nfev)


def fit_face(landmarks, mesh, *, n_identity: int = 40, expressions=DEFAULT_EXPRESSIONS,
             prior_identity: float = 1.0, sparsity: float = 1.0, landmark_sigma: float = 0.02,
             f_scale: float = 3.0, contour: bool = True, rounds: int = 3, max_nfev: int = 100) -> FaceFit:
    """Fit pose, identity and expression of the ICT model to 68 landmarks.

    Eq. 3 of the paper extended to the whole face (jaw line included) and to expressions,

        min  sum_j rho(|f P R v_j(w, e) + t - x_j|^2 / sigma^2) + prior_identity |w|^2 + 2 sparsity sum(e)
        over f, R, t, w (identity, prior N(0, 1)) and e in [0, 1]^E (expressions, L1 sparsity prior),

    with ``v = neutral + sum w_i identity_i + sum e_j expression_j`` at each landmark's model point, the
    weak-perspective :class:`Pose` and the soft-L1 ``rho`` (scale ``f_scale`` sigmas; the priors are not
    robustified). Rounds, each warm-started from the last: the pose alone, then everything, on the inner
    landmarks (17-67) and the chin, from the 2D similarity (Umeyama) of the inner landmarks; then all 68, the jaw
    landmarks re-assigned to the face's outline before each round (:func:`_contour_anchors`, as eos
    does) until the assignment stops changing or ``rounds`` are done. ``contour=False`` keeps the jaw
    landmarks on their vertices (``mesh.landmarks``).

    Parameters
    ----------
    landmarks : array_like, shape (68, 2)
        Photo landmarks (x, y) in pixels, iBUG order (detected or edited).
    mesh : solver.model.ict.IctMesh
        The ICT mesh (:func:`solver.model.ict.load_ict`, or a model's ``ict_mesh()``).
    n_identity : int, optional
        Identity modes fitted (the first ones; the landmarks hardly see the later ones: mode 40 moves
        them by 0.03 cm on average, mode 100 by 0.007 cm).
    expressions : sequence of str or int, or "all", optional
        Names or indices of the expressions fitted (default :data:`DEFAULT_EXPRESSIONS`); the others
        stay 0.
    prior_identity : float, optional
        Weight of the identity prior ``|w|^2``.
    sparsity : float, optional
        Weight of the L1 prior on ``e``.
    landmark_sigma : float, optional
        Landmark noise as a fraction of the outer-eye-corner distance (the unit of the residuals, which
        makes the fit independent of the photo's resolution).
    f_scale : float, optional
        Scale of the soft-L1 loss, in sigmas.
    contour : bool, optional
        Re-assign the jaw landmarks to the face's outline each round (False: they stay on their
        vertices).
    rounds : int, optional
        Most rounds of the contour step.
    max_nfev : int, optional
        Most function evaluations of each least-squares solve (``scipy.optimize.least_squares``).

    Returns
    -------
    FaceFit
        Pose, identity, expression, residuals and the fit's ``info``.

    Raises
    ------
    solver.errors.RelightError
        For landmarks of the wrong shape or degenerate landmark sets.
    ValueError
        For unknown expressions.

    References
    ----------
    Wang et al. 2009, Eq. 2-3; Blanz & Vetter 1999 (the identity prior); the contour correspondence of
    eos (Huber et al. 2016).
    """
    t_start = time.perf_counter()
    obs = as_landmarks(landmarks)
    check_landmark_geometry(obs)
    iod = float(np.linalg.norm(obs[36] - obs[45]))
    basis = _fit_basis(mesh)
    K = int(min(max(n_identity, 0), basis.identity.shape[0]))
    sel = _expression_indices(mesh, expressions)
    E = sel.size
    sigma = landmark_sigma * iod
    A_all, B_all = basis.identity[:K], basis.expression[sel]
    lo = np.concatenate([[-np.inf, -_MAX_PITCH, -_MAX_YAW], np.full(3 + K, -np.inf), np.zeros(E)])
    hi = np.concatenate([[np.inf, _MAX_PITCH, _MAX_YAW], np.full(3 + K, np.inf), np.ones(E)])
    # anchors: landmark j sits at (1 - s_j) row_a[j] + s_j row_b[j] of the basis
    row_a, row_b, s = basis.landmark_rows.copy(), basis.landmark_rows.copy(), np.zeros(68)

    def mix(arr, use):
        return arr[..., row_a[use], :] * (1.0 - s[use, None]) + arr[..., row_b[use], :] * s[use, None]

    def solve(x, use, n_id, n_ex):
        return _solve_round(x, mix(basis.mean, use), mix(A_all[:n_id], use), mix(B_all[:n_ex], use), obs[use],
                            sigma, prior_identity, sparsity, f_scale,
                            (lo[:6 + n_id].tolist() + lo[6 + K:6 + K + n_ex].tolist(),
                             hi[:6 + n_id].tolist() + hi[6 + K:6 + K + n_ex].tolist()), max_nfev)

    # start: the 2D similarity between the inner model landmarks (y flipped) and the photo's
    inner = basis.mean[basis.landmark_rows[INNER_LANDMARKS]]
    f0, Rm, _ = similarity_fit(inner[:, :2] * [1.0, -1.0], obs[INNER_LANDMARKS])
    roll0 = -np.arctan2(Rm[1, 0], Rm[0, 0])
    R0 = rotation_matrix(0.0, 0.0, roll0)
    t0 = obs[INNER_LANDMARKS].mean(0) - (f0 * (inner @ R0.T) @ _FLIP.T).mean(0)
    x = np.concatenate([[np.log(f0), 0.0, 0.0, roll0], t0, np.zeros(K + E)])
    sol = solve(x[:6], INNER_LANDMARKS, 0, 0)
    nfev = int(sol.nfev)
    x[:6] = sol.x
    sol = solve(x, INNER_LANDMARKS, K, E)
    nfev, n_rounds = nfev + int(sol.nfev), 1
    everything = np.arange(68)
    for k in range(max(rounds, 1)):
        if contour:
            f, R = np.exp(sol.x[0]), rotation_matrix(*sol.x[1:4])
            P = basis.mean + (sol.x[6:6 + K] @ A_all.reshape(K, -1)
                              + sol.x[6 + K:] @ B_all.reshape(E, -1)).reshape(-1, 3)
            cam = f * (P @ R.T)
            anchors = _contour_anchors(basis, cam, cam[:, :2] * [1.0, -1.0] + sol.x[4:6], obs)
            new_a, new_b, new_s = row_a.copy(), row_b.copy(), s.copy()
            for j, (ra, rb, t) in anchors.items():
                new_a[j], new_b[j], new_s[j] = ra, rb, t
            if k > 0 and np.array_equal(new_a, row_a) and np.array_equal(new_b, row_b) and np.allclose(
                    new_s, s, atol=0.05):
                break
            row_a, row_b, s = new_a, new_b, new_s
        elif k > 0:
            break
        sol = solve(sol.x, everything, K, E)
        nfev += int(sol.nfev)
        n_rounds += 1

    f, ang, t = float(np.exp(sol.x[0])), sol.x[1:4], sol.x[4:6]
    w = sol.x[6:6 + K].copy()
    e = np.zeros(len(mesh.expression_names))
    e[sel] = sol.x[6 + K:]
    pose = Pose(f, *map(float, np.degrees(ang)), (float(t[0]), float(t[1])))
    anchors = np.stack([basis.index[row_a], basis.index[row_b]], axis=1)
    weights = np.stack([1.0 - s, s], axis=1)
    fit = FaceFit(pose, w, e, np.zeros(68), anchors[np.arange(68), np.argmax(weights, axis=1)], anchors, weights)
    proj, _ = pose.project(fit.landmark_points(mesh))
    res = np.linalg.norm(proj - obs, axis=1)
    fit.residual_px = res
    fit.info = {"rms_px": float(np.sqrt(np.mean(res ** 2))), "rms_inner_px": float(np.sqrt(np.mean(res[17:] ** 2))),
                "nfev": nfev, "rounds": n_rounds, "cost": float(sol.cost), "status": int(sol.status),
                "time_s": time.perf_counter() - t_start, "n_identity": K, "iod_px": iod,
                "expressions": [mesh.expression_names[i] for i in sel]}
    return fit


def rendered_landmarks(mesh, pose: Pose, identity=None, expression=None) -> np.ndarray:
    """The 68 landmarks a landmark detector would mark on a render of the ICT model.

    The projections of ``mesh.landmarks``, except that a jaw landmark (0-7, 9-16) whose vertex is hidden --
    the far side of a turned head -- moves along its image row to the visible outline of the face part
    in front of it, where a detector puts it. Visibility and outline come from a z-buffer of the mesh
    (:func:`solver.raster.rasterize` at the pose's scale), independently of :func:`fit_face`'s contour step.
    Used for synthetic tests and benchmarks of :func:`fit_face`.

    Parameters
    ----------
    mesh : solver.model.ict.IctMesh
        The ICT mesh.
    pose : Pose
        The render's pose.
    identity : array_like, shape (K,), optional
        Identity weights (default: the neutral shape).
    expression : array_like, shape (53,), optional
        Expression weights (default: none).

    Returns
    -------
    numpy.ndarray, shape (68, 2)
        (x, y) in pixels, iBUG order.
    """
    V = mesh.vertices(identity, expression)
    xy, depth = pose.project(V)
    skin = mesh.part_mask("face", "head_neck")
    tri = mesh.triangles[skin]
    part = mesh.triangle_part[skin]
    lm = np.asarray(mesh.landmarks)
    lo = np.floor(xy[tri].reshape(-1, 2).min(0)) - 2
    hi = np.ceil(xy[tri].reshape(-1, 2).max(0)) + 2
    shape = (int(hi[1] - lo[1]) + 1, int(hi[0] - lo[0]) + 1)
    r = rasterize(xy - lo, depth, tri, shape)
    best, zbuf = r.triangle, r.depth
    face_px = np.zeros(shape, dtype=bool)
    hit = best >= 0
    face_px[hit] = part[best[hit]] == PART_NAMES.index("face")
    out = xy[lm].copy()
    for j in list(CONTOUR_RIGHT) + list(CONTOUR_LEFT):
        x, y = xy[lm[j]] - lo
        col, row = int(round(x)), int(round(y))
        if not (0 <= row < shape[0] and 0 <= col < shape[1]):
            continue
        # visible: the detector marks the vertex itself. The z-buffer is read at the nearest pixel centre, up
        # to 0.7 px from the vertex, where a jaw-line surface seen edge-on is up to several pixels nearer;
        # a vertex hidden by the face (the far side of a turned head) lies centimetres behind it
        if hit[row, col] and zbuf[row, col] <= depth[lm[j]] + VISIBLE_DEPTH_CM * pose.scale:
            continue
        step = 1 if j in CONTOUR_LEFT else -1                # outward: the subject's left is the picture's right
        c = col
        while 0 <= c + step < shape[1] and face_px[row, c + step]:
            c += step
        if face_px[row, c]:
            out[j] = (c + 0.5 * step + lo[0], y + lo[1])     # the outline: the last face pixel's outer edge
    return out


# --------------------------------------------------------------------------------------------------------------
# plausibility of a fit

#: :func:`fit_plausibility`'s thresholds. Calibrated on every photo of the portraits and yalefaces folders and
#: a sample of CroppedYale (``benchmarks/plausibility.py``: none of them warns; mirrored, vertically flipped,
#: upside-down and 20x landmark sets all do).
#: RMS landmark residual of the fit (:attr:`FaceFit.info` ``rms_px``) in inter-ocular units (the distance of
#: the outer eye corners 36-45, the unit of 300-W's errors).
MAX_RESIDUAL_IOD = 0.12
#: In-plane rotation (roll, degrees) beyond which the face is taken as upside down or lying on its side.
MAX_ROLL_DEG = 60.0
#: Yaw and pitch (degrees) the model is fitted within (its bounds are 80 and 60 degrees; a fit that reaches
#: this close to them is clamped, i.e. out of the model's range).
MAX_YAW_DEG = 70.0
MAX_PITCH_DEG = 50.0
#: At most this fraction of the 68 landmarks may lie outside the photo by more than :data:`OUTSIDE_MARGIN_IOD`.
MAX_OUTSIDE_FRACTION = 0.25
OUTSIDE_MARGIN_IOD = 0.5
#: The inter-ocular distance in pixels must lie in [MIN_IOD_PX, MAX_IOD_SIDE * the photo's longer side] (the
#: tightest ordinary crops measured reach 0.83 of the longer side, the smallest faces 64 px).
MIN_IOD_PX = 8.0
MAX_IOD_SIDE = 1.5


def _handedness(landmarks: np.ndarray) -> float:
    """The signed area (image coordinates, rows down) of the triangle subject's-right-eye centre (36-41),
    left-eye centre (42-47), mouth centre (48-67), in inter-ocular units squared: positive for a face seen
    from the front at any roll, negative when the landmarks' left and right (or up and down) are swapped."""
    a, b, c = landmarks[36:42].mean(0), landmarks[42:48].mean(0), landmarks[48:68].mean(0)
    u, v = b - a, c - a
    iod = max(float(np.linalg.norm(landmarks[36] - landmarks[45])), 1e-9)
    return float(u[0] * v[1] - u[1] * v[0]) / iod ** 2


def fit_plausibility(fit: FaceFit, landmarks, image_shape) -> list[str]:
    """One-line warnings for a landmark fit that cannot describe a real face in the photo (empty: plausible).

    The quantities tested (thresholds are the module constants above):

    * the landmark residual: ``rms_px`` of the fit over the inter-ocular distance ``|x_36 - x_45|`` (landmarks
      Eq. 3 cannot fit: not a face, or a wrong landmark order) > :data:`MAX_RESIDUAL_IOD`;
    * the roll of the :class:`Pose`, ``|roll|`` > :data:`MAX_ROLL_DEG` (upside down or on its side: the
      detector and the model's statistics are of upright faces);
    * mirrored: the landmarks' handedness (:func:`_handedness`, the signed area of eyes-mouth) against the
      handedness the fitted pose projects the model's eyes-mouth triangle with, ``-det((P R)[:, :2])`` (a
      rotation never mirrors, so a mirrored or vertically flipped landmark set disagrees);
    * ``|yaw|`` > :data:`MAX_YAW_DEG` or ``|pitch|`` > :data:`MAX_PITCH_DEG` (at the fit's bounds: the model
      does not reach that far);
    * scale against the photo: more than :data:`MAX_OUTSIDE_FRACTION` of the landmarks farther outside the
      photo than :data:`OUTSIDE_MARGIN_IOD` inter-ocular distances, or an inter-ocular distance under
      :data:`MIN_IOD_PX` pixels or over :data:`MAX_IOD_SIDE` times the photo's longer side.

    Parameters
    ----------
    fit : FaceFit
        The landmark fit (:func:`fit_face`).
    landmarks : array_like, shape (68, 2)
        The landmarks ``fit`` was fitted to; or those in the pixels of another scaled and shifted copy of
        the photo (the full photo of a decomposition solved on a working copy, :mod:`solver.working`):
        every test but the scale's is invariant to that, and the residual is measured in the fit's own
        inter-ocular units (``fit.info["iod_px"]``).
    image_shape : tuple of int
        (H, W[, C]) of the photo ``landmarks`` are in.

    Returns
    -------
    list of str
        One-line warnings; empty when the fit is plausible.
    """
    obs = as_landmarks(landmarks)
    H, W = int(image_shape[0]), int(image_shape[1])
    pose = fit.pose
    out = []
    iod = float(np.linalg.norm(obs[36] - obs[45]))
    rms = float(fit.info.get("rms_px", np.sqrt(np.mean(np.asarray(fit.residual_px) ** 2))))
    unit = float(fit.info.get("iod_px", iod))          # the residual's own unit (the landmarks it was fitted to)
    if unit > 0 and rms / unit > MAX_RESIDUAL_IOD:
        out.append(f"the landmarks do not fit a face (residual {rms / unit:.2f} inter-ocular distances, "
                   f"over {MAX_RESIDUAL_IOD:g})")
    roll = (pose.roll + 180.0) % 360.0 - 180.0
    if abs(roll) > MAX_ROLL_DEG:
        what = "upside down" if abs(roll) > 135.0 else "on its side"
        out.append(f"the face is {what} (roll {roll:.0f} deg, beyond {MAX_ROLL_DEG:g})")
    M = (_FLIP @ pose.rotation)[:, :2]
    expected = -float(np.linalg.det(M))
    seen = _handedness(obs)
    if abs(expected) > 0.05 and seen * expected < 0:
        out.append("the landmarks are mirrored (their left and right are swapped against the fitted pose)")
    if abs(pose.yaw) > MAX_YAW_DEG:
        out.append(f"the head is turned beyond the model's range (yaw {pose.yaw:.0f} deg, over {MAX_YAW_DEG:g})")
    if abs(pose.pitch) > MAX_PITCH_DEG:
        out.append(f"the head is tilted beyond the model's range (pitch {pose.pitch:.0f} deg, "
                   f"over {MAX_PITCH_DEG:g})")
    margin = OUTSIDE_MARGIN_IOD * iod
    outside = ((obs[:, 0] < -margin) | (obs[:, 0] > W - 1 + margin)
               | (obs[:, 1] < -margin) | (obs[:, 1] > H - 1 + margin))
    if outside.mean() > MAX_OUTSIDE_FRACTION:
        out.append(f"{int(outside.sum())} of 68 landmarks lie outside the {W} x {H} photo")
    if iod < MIN_IOD_PX:
        out.append(f"the face is too small ({iod:.1f} px between the outer eye corners, under {MIN_IOD_PX:g})")
    elif iod > MAX_IOD_SIDE * max(H, W):
        out.append(f"the face is larger than the photo ({iod:.0f} px between the outer eye corners in a "
                   f"{W} x {H} photo)")
    return out
