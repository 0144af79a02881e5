"""Build the face model: ICT-FaceKit geometry with Extended Yale B photometric-stereo appearance in UV.

Pipeline (:func:`build_model`):

1. per Yale subject, :func:`solver.model.scan.scan_subject`: robust photometric stereo on the registered
   single-light photos (albedo, camera-space normals, valid pixels) and 68 landmarks in the 192 x 168 crop;
2. :func:`fit_scan`: the ICT model (identity modes, a few neutral-face expressions) and a weak-perspective
   pose fitted in 3D to the subject's inner landmarks *and* its photometric-stereo depth and normals
   (energy in its docstring);
3. :func:`carry_scan`: every face texel of the UV frame (:mod:`solver.model.uv`) is a point on the fitted
   mesh; projected into the crop it samples the measured albedo and normals (low-passed by a 1 px
   Gaussian against aliasing; normals rotated into the model frame) where it lands inside the crop, on a
   valid photometric-stereo pixel inside the landmarks' face hull, facing the camera and not hidden
   (z-buffer of the posed mesh). That product of soft weights is the texel's ``observed`` weight
   (:func:`observed_weight`). Elsewhere the normals are the fitted mesh's and the albedo is completed by a
   screened membrane fill in UV from the observed texels (:func:`membrane_fill`);
4. PCA blocks over the texels (Eq. 1, 7-9, 17-19): albedo, normals, normal detail (measured minus
   fitted-mesh normals), SH basis ``b = rho H(n)``, region statistics (Eq. 17-18) on a texel grid; the
   ICT shape (neutral, identity modes, expression blendshapes) and mesh are stored with them
   (:class:`FaceModel`, :func:`save_model`, :func:`load_model`).

Normal model. ``normals`` is the PCA of the exemplars' absolute unit normals in the model frame, as in
the paper (Eq. 19) and what the SH basis images are computed from. ``normal_detail`` is the PCA of
``d = observed * (n_measured - n_mesh)``, the measured normal minus the subject's fitted-mesh normal: on
a photo, the mesh fitted to its landmarks (identity and expression: an open mouth, a smile) gives the
base normals ``n_mesh`` and the detail PCA adds what the ICT shape does not model, ``n = normalize(n_mesh
+ d)``. Both are measured leave-one-subject-out (:func:`leave_one_out`).

Deterministic: no random numbers (sample triangles are a fixed stride of the narrow face area).
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from typing import Callable

import cv2
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.ndimage import binary_erosion, distance_transform_edt, gaussian_filter, map_coordinates
from scipy.optimize import least_squares

from .._version import __version__
from ..errors import ModelError
from ..fit import Pose, rotation_matrix
from ..raster import rasterize
from ..sh import sh_basis
from . import yale
from .depth import depth_from_normals
from .face_model import FORMAT_VERSION, FaceModel
from .ict import PART_NAMES, IctMesh, load_ict
from .pca import PCA, pca
from .regions import grid_labels, grid_pairs, region_statistics
from .scan import SubjectScan, control_points, scan_subject
from .uv import (
    DEFAULT_RESOLUTION,
    MODEL_PARTS,
    REGION_NAMES,
    TexelFrame,
    landmark_uv,
    region_labels,
    texel_frame,
    uv_to_texel,
    vertex_normals,
)
from .warp import similarity_fit

__all__ = ["FIT_EXPRESSIONS", "ScanFit", "fit_scan", "TexelExemplar", "carry_scan", "membrane_fill",
           "leave_one_out", "build_model"]

#: Landmarks of the 3D fit: brows, nose, eyes, mouth (the crop cuts the jaw; its points are extrapolated).
INNER = np.arange(17, 68)
#: Expressions fitted to the (neutral) Yale faces: how far the eyes, brows, lips and jaw are open or
#: raised in the scan, relative to the ICT neutral.
FIT_EXPRESSIONS = ("browDown_L", "browDown_R", "browInnerUp_L", "browInnerUp_R", "eyeBlink_L", "eyeBlink_R",
                   "eyeWide_L", "eyeWide_R", "jawOpen", "mouthClose", "mouthSmile_L", "mouthSmile_R",
                   "mouthPress_L", "mouthPress_R")
#: ICT identity modes kept in the model (the photo fit's statistical shape model): 60 modes hold 99.2 %
#: of the ICT identity variance (40: 97.9 %, 100: all).
KEPT_IDENTITY = 60
#: The last vertex of the kept parts (:data:`solver.model.uv.MODEL_PARTS`), inclusive.
LAST_MODEL_VERTEX = 24590
#: Vertices of the "narrow face area" ([0:6705], upstream README): the dense terms of the scan fit.
NARROW_FACE = 6705


# ----------------------------------------------------------------------------------------------- fit

@dataclass
class ScanFit:
    """The ICT model fitted to one Yale scan (:func:`fit_scan`).

    Attributes
    ----------
    pose : solver.fit.Pose
        Weak perspective, model units cm -> crop pixels.
    identity : numpy.ndarray, shape (K,) float64
        Weights of the first K identity modes (prior N(0, 1)).
    expression : numpy.ndarray, shape (53,) float64
        Weights in [0, 1] in the mesh's ``expression_names`` order (zero but for :data:`FIT_EXPRESSIONS`).
    depth_scale : float
        Scale ``a`` of the photometric-stereo depth map: ``f z_cam ~ a D + c``.
    depth_offset : float
        Its offset ``c``.
    info : dict
        The fit's residual figures: ``landmark_rms_px``, ``iod_px``, ``nfev``, ``samples``, ``depth_rms_px``
        and ``normal_median_deg`` (on the last round's sample triangles, when there are any), and
        ``identity_posterior_std`` (K,) (Gauss-Newton, 1 = prior only).
    """

    pose: Pose
    identity: np.ndarray
    expression: np.ndarray
    depth_scale: float
    depth_offset: float
    info: dict = field(default_factory=dict)

    def vertices(self, mesh) -> np.ndarray:
        """Model-frame vertices of the fitted shape (project them with ``pose.project``).

        Parameters
        ----------
        mesh : solver.model.ict.IctMesh
            The mesh the scan was fitted with.

        Returns
        -------
        numpy.ndarray, shape (V, 3)
            ``mesh.vertices(identity, expression)``, cm.
        """
        return mesh.vertices(self.identity, self.expression)


def _rotations(ang) -> np.ndarray:
    """(B, 3, 3) ``Rz(roll) Ry(yaw) Rx(pitch)`` for (B, 3) angles in radians (:func:`solver.fit.rotation_matrix`
    batched)."""
    cx, sx = np.cos(ang[:, 0]), np.sin(ang[:, 0])
    cy, sy = np.cos(ang[:, 1]), np.sin(ang[:, 1])
    cz, sz = np.cos(ang[:, 2]), np.sin(ang[:, 2])
    o, z = np.ones_like(cx), np.zeros_like(cx)
    Rx = np.stack([o, z, z, z, cx, -sx, z, sx, cx], axis=1).reshape(-1, 3, 3)
    Ry = np.stack([cy, z, sy, z, o, z, -sy, z, cy], axis=1).reshape(-1, 3, 3)
    Rz = np.stack([cz, -sz, z, sz, cz, z, z, z, o], axis=1).reshape(-1, 3, 3)
    return Rz @ Ry @ Rx


def _pseudo_huber(r):
    """The soft-L1 map ``sign(r) sqrt(2 (sqrt(1 + r^2) - 1))``: its square is scipy's soft_l1 loss of r.
    Applied to every data residual in units of its own sigma (so each term has its own robust scale) and
    differentiated with the rest by the finite-difference Jacobian."""
    return np.sign(r) * np.sqrt(2.0 * (np.sqrt(1.0 + r * r) - 1.0))


@dataclass
class _ScanData:
    """What the fit samples from one scan: depth (pixels), normals and their validity, stacked."""

    maps: np.ndarray        # (4, H, W): depth, n_x, n_y, n_z
    depth_mask: np.ndarray  # (H, W) bool
    valid: np.ndarray       # (H, W) bool: PS normals valid (eroded)
    iod: float


def _fill_nearest(values, valid):
    if valid.all():
        return values
    idx = distance_transform_edt(~valid, return_distances=False, return_indices=True)
    return values[tuple(idx)]


def _face_hull(scan: SubjectScan) -> np.ndarray:
    """(H, W) bool: the convex hull of the scan's 68 landmarks and the ten forehead points
    (:func:`solver.model.scan.control_points`), clipped to the crop: where the crop shows the face."""
    H, W = scan.albedo.shape
    hull = cv2.convexHull(np.round(control_points(scan.landmarks) * 16).astype(np.int32))
    face = np.zeros((H, W), np.uint8)
    cv2.fillConvexPoly(face, hull, 1, shift=4)
    return face.astype(bool)


def scan_maps(scan: SubjectScan) -> _ScanData:
    """The maps :func:`fit_scan` samples from one scan: depth over the face hull and the PS normals.

    Depth (by :func:`solver.model.depth.depth_from_normals`, crop pixel units) over the face hull (the
    convex hull of the landmarks and the forehead points, :func:`solver.model.scan.control_points`,
    clipped to the crop), and the PS normals (nearest-filled where invalid). The depth is nearest-filled
    outside the hull; the depth mask (eroded by 2 px) and the normals' validity (eroded by 1 px) come with
    them, and the outer-eye-corner distance (landmarks 36 and 45) that scales the landmark sigma.

    Parameters
    ----------
    scan : solver.model.scan.SubjectScan
        The scan, (H, W) crop.

    Returns
    -------
    _ScanData
        ``maps`` (4, H, W) float64 (depth, n_x, n_y, n_z), ``depth_mask`` (H, W) bool, ``valid`` (H, W) bool
        and ``iod`` (float, pixels).
    """
    normals = _fill_nearest(scan.normals.astype(np.float64), scan.valid)
    dmask = _face_hull(scan)
    depth = _fill_nearest(depth_from_normals(normals, dmask), dmask)
    valid = binary_erosion(scan.valid, iterations=1)
    maps = np.concatenate([depth[None], np.moveaxis(normals, -1, 0)]).astype(np.float64)
    iod = float(np.linalg.norm(scan.landmarks[36] - scan.landmarks[45]))
    return _ScanData(maps, binary_erosion(dmask, iterations=2), valid, iod)


class _FitProblem:
    """The batched residuals of :func:`fit_scan` (parameters ``x = [log f, pitch, yaw, roll, tx, ty,
    w (K), e (E), a, c]``) and their forward-difference Jacobian, evaluated on all perturbed parameter
    vectors at once (the vertex offsets of the linear parameters are added directly)."""

    def __init__(self, mesh, data: _ScanData, targets, K, expr_ids, samples, *, sigma_lm, sigma_depth,
                 sigma_normal, dense_weight, prior_a):
        self.K, self.E = K, len(expr_ids)
        self.data, self.targets = data, targets
        tri = mesh.triangles[samples] if samples is not None else np.zeros((0, 3), np.int64)
        verts = np.concatenate([mesh.landmarks[INNER], tri.ravel()])
        self.n_lm, self.S = INNER.size, tri.shape[0]
        self.base = mesh.neutral[verts]                                          # (n, 3)
        self.modes = np.concatenate([mesh.identity[:K, verts], mesh.expression[expr_ids][:, verts]])  # (K+E, n, 3)
        self.sigma_lm, self.sigma_d, self.sigma_n = sigma_lm, sigma_depth, sigma_normal
        self.dense = np.sqrt(dense_weight * self.n_lm / max(self.S, 1))
        self.prior_a = prior_a
        self.n_params = 6 + K + self.E + 2
        self.steps = np.concatenate([[1e-5, 1e-5, 1e-5, 1e-5, 1e-3, 1e-3], np.full(K + self.E, 1e-3),
                                     [1e-5, 1e-3]])

    def _vertices(self, X):
        lin = X[:, 6:6 + self.K + self.E]
        return self.base[None] + np.tensordot(lin, self.modes, axes=1)

    def residuals_of(self, X, verts):
        """Residuals (B, M) of parameter vectors X (B, P) with their model points ``verts`` (B, n, 3)."""
        B = X.shape[0]
        R = _rotations(X[:, 1:4])
        cam = np.exp(X[:, 0])[:, None, None] * np.einsum("bij,bnj->bni", R, verts)
        xy = np.stack([cam[..., 0] + X[:, 4:5], -cam[..., 1] + X[:, 5:6]], axis=-1)
        out = [(_pseudo_huber((xy[:, :self.n_lm] - self.targets) / self.sigma_lm)).reshape(B, -1)]
        if self.S:
            c3 = cam[:, self.n_lm:].reshape(B, self.S, 3, 3)
            pts = xy[:, self.n_lm:].reshape(B, self.S, 3, 2).mean(axis=2)
            z = c3[..., 2].mean(axis=2)
            n = np.cross(c3[:, :, 1] - c3[:, :, 0], c3[:, :, 2] - c3[:, :, 0])
            n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)
            coords = [pts[..., 1].ravel(), pts[..., 0].ravel()]
            smp = np.stack([map_coordinates(m, coords, order=1, mode="nearest") for m in self.data.maps],
                           axis=-1).reshape(B, self.S, 4)
            a, c = X[:, -2:-1], X[:, -1:]
            rd = _pseudo_huber((z - a * smp[..., 0] - c) / self.sigma_d) * self.dense
            rn = _pseudo_huber((n - smp[..., 1:]) / self.sigma_n) * self.dense
            out += [rd, rn.reshape(B, -1)]
        out += [X[:, 6:6 + self.K], X[:, 6 + self.K:6 + self.K + self.E] / 0.5,
                (X[:, -2:-1] - 1.0) / self.prior_a]
        return np.concatenate(out, axis=1)

    def fun(self, x):
        X = x[None]
        return self.residuals_of(X, self._vertices(X))[0]

    def jac(self, x):
        P = self.n_params
        X = np.repeat(x[None], P + 1, axis=0)
        X[1:] += np.diag(self.steps)
        base = self._vertices(x[None])[0]
        verts = np.repeat(base[None], P + 1, axis=0)
        lin = np.arange(6, 6 + self.K + self.E)
        verts[1 + lin] += self.steps[lin, None, None] * self.modes
        r = self.residuals_of(X, verts)
        return ((r[1:] - r[0]) / self.steps[:, None]).T


def _start(mesh, landmarks) -> np.ndarray:
    """Pose start: the 2D similarity (Umeyama, :func:`solver.model.warp.similarity_fit`) of the ICT neutral's
    inner landmarks (y flipped) onto the scan's, as :func:`solver.fit.fit_face` starts."""
    lm3 = mesh.neutral[mesh.landmarks[INNER]]
    f0, Rm, _ = similarity_fit(lm3[:, :2] * [1.0, -1.0], landmarks[INNER])
    roll0 = -np.arctan2(Rm[1, 0], Rm[0, 0])
    R0 = rotation_matrix(0.0, 0.0, roll0)
    proj = f0 * (lm3 @ R0.T)
    t0 = landmarks[INNER].mean(0) - np.stack([proj[:, 0], -proj[:, 1]], axis=1).mean(0)
    return np.array([np.log(f0), 0.0, 0.0, roll0, t0[0], t0[1]])


def _select_samples(mesh, candidates, pose, verts, data: _ScanData) -> np.ndarray:
    """The candidate triangles whose centroid projects inside the crop onto a valid PS pixel of the depth
    region, that face the camera (n_z > 0.3) and are not hidden by the posed face (z-buffer, 1 px)."""
    H, W = data.valid.shape
    xy, z = pose.project(verts)
    ras = rasterize(xy, z, mesh.triangles[mesh.part_mask("face")], (H, W))
    tri = mesh.triangles[candidates]
    c = xy[tri].mean(axis=1)
    zc = z[tri].mean(axis=1)
    cam = pose.scale * (verts[tri] @ pose.rotation.T)
    n = np.cross(cam[:, 1] - cam[:, 0], cam[:, 2] - cam[:, 0])
    nz = n[:, 2] / np.maximum(np.linalg.norm(n, axis=1), 1e-12)
    ci = np.rint(c).astype(int)
    inside = (ci[:, 0] >= 2) & (ci[:, 0] < W - 2) & (ci[:, 1] >= 2) & (ci[:, 1] < H - 2)
    ok = inside.copy()
    r, q = np.clip(ci[:, 1], 0, H - 1), np.clip(ci[:, 0], 0, W - 1)
    ok &= data.valid[r, q] & data.depth_mask[r, q] & (nz > 0.3) & (zc >= ras.depth[r, q] - 1.0)
    return candidates[ok]


def _depth_offset(pose, verts, tri, data: _ScanData, a) -> float:
    """The median of ``f z - a D`` over the sample triangles: the depth offset b a dense round starts from
    (the robust depth term moves a far-off b only slowly)."""
    xy, z = pose.project(verts)
    c = xy[tri].mean(axis=1)
    D = map_coordinates(data.maps[0], [c[:, 1], c[:, 0]], order=1, mode="nearest")
    return float(np.median(z[tri].mean(axis=1) - a * D)) if len(tri) else 0.0


def _pose_of(x) -> Pose:
    return Pose(float(np.exp(x[0])), *map(float, np.degrees(x[1:4])), (float(x[4]), float(x[5])))


def fit_scan(scan: SubjectScan, mesh: IctMesh, *, n_identity: int = KEPT_IDENTITY,
             expressions=FIT_EXPRESSIONS, landmark_sigma: float = 0.03, sigma_depth: float = 2.0,
             sigma_normal: float = 0.15, dense_weight: float = 0.5, prior_depth_scale: float = 0.25,
             n_samples: int = 800, rounds: int = 2, max_nfev: int = 25,
             data: _ScanData | None = None) -> ScanFit:
    """Fit pose, identity and a few expressions of the ICT model to a Yale scan, in 3D.

    Energy (minimized by :func:`scipy.optimize.least_squares`, trust-region reflective, with bounds
    ``e in [0, 1]``, pitch and yaw within +-60 degrees)::

        E = sum_{l in 17..67} rho(|Pi(v_l) - x_l| / s_l)^2                                (landmarks)
          + (51 / S) sum_{s in S} [ rho((f z_s - a D(Pi(c_s)) - b) / s_d)^2                (depth)
                                  + sum_xyz rho((R n_s - N(Pi(c_s))) / s_n)^2 ]          (normals)
          + |w|^2 + |e / 0.5|^2 + ((a - 1) / 0.25)^2                                     (priors)

    with the weak-perspective projection ``Pi(v) = f P R v + t`` (:class:`solver.fit.Pose`), the shape
    ``v = neutral + sum_k w_k identity_k + sum_j e_j expression_j`` (identity prior N(0, 1)), the 51 inner
    landmarks ``x_l`` (the crop cuts the jaw), ``S`` sample triangles of the narrow face area (centroid
    ``c_s``, camera-space depth ``f z_s`` and unit normal ``R n_s``), the photometric-stereo depth ``D``
    (crop pixels, known up to the scale ``a`` and offset ``b``) and normals ``N`` sampled bilinearly,
    ``rho`` the soft-L1 map (:func:`_pseudo_huber`) in units of each term's sigma (``s_l = landmark_sigma``
    x the outer-eye-corner distance, ``s_d = sigma_depth`` px, ``s_n = sigma_normal``). The dense terms are
    normalized by their sample count so that each weighs ``dense_weight`` times as much as the landmarks
    (on yaleB11 the landmark rms is 3.0 px with landmarks alone, 4.5 px at weight 1, 4.1 px at 0.5; the
    dense terms still set the pitch and the shape the landmarks cannot see: over the 28 subjects the LOSO
    normal error is 7.65 degrees with them and 8.70 with the landmark-only fit, the albedo 16.25 / 16.60
    gray levels).

    Rounds: a landmark-only fit, then ``rounds`` fits with the dense terms on the sample triangles that the
    current fit sees (inside the crop, on valid pixels, facing the camera, not hidden). The depth scale
    ``a`` is bounded to [0.3, 3]; each dense round starts its offset ``b`` from the median of ``f z - a D``
    over its samples.

    Parameters
    ----------
    scan : solver.model.scan.SubjectScan
        The scan (:func:`solver.model.scan.scan_subject`).
    mesh : solver.model.ict.IctMesh
        The ICT model (:func:`solver.model.ict.load_ict`).
    n_identity : int, optional
        Identity modes fitted, K (default :data:`KEPT_IDENTITY`, at most the mesh's).
    expressions : sequence of str, optional
        Names of the expressions fitted (default :data:`FIT_EXPRESSIONS`); the others stay 0.
    landmark_sigma : float, optional
        ``s_l`` as a fraction of the outer-eye-corner distance (default 0.03).
    sigma_depth : float, optional
        ``s_d``, crop pixels (default 2).
    sigma_normal : float, optional
        ``s_n`` (default 0.15).
    dense_weight : float, optional
        Weight of the dense terms relative to the landmarks (default 0.5).
    prior_depth_scale : float, optional
        Standard deviation of the prior on ``a`` around 1 (default 0.25).
    n_samples : int, optional
        About how many candidate sample triangles of the narrow face area (a fixed stride; default 800).
    rounds : int, optional
        Dense rounds after the landmark-only fit (default 2).
    max_nfev : int, optional
        Function evaluations per round (default 25).
    data : _ScanData, optional
        :func:`scan_maps` of ``scan``, when already computed.

    Returns
    -------
    ScanFit
        Pose, identity and expression weights, depth scale and offset, and the residual figures in ``info``.

    References
    ----------
    :func:`scipy.optimize.least_squares`; the ICT Face Model (Li et al., "Learning formation of
    physically-based face attributes", CVPR 2020).
    """
    data = scan_maps(scan) if data is None else data
    K = int(min(n_identity, mesh.identity.shape[0]))
    names = list(mesh.expression_names)
    expr_ids = np.array([names.index(e) for e in expressions], dtype=np.int64)
    targets = scan.landmarks[INNER]
    candidates = np.nonzero(mesh.part_mask("face") & (mesh.triangles.max(axis=1) <= NARROW_FACE))[0]
    candidates = candidates[::max(1, candidates.size // n_samples)]
    x = np.concatenate([_start(mesh, scan.landmarks), np.zeros(K + len(expr_ids)), [1.0, 0.0]])
    lo = np.full(x.size, -np.inf)
    hi = np.full(x.size, np.inf)
    lo[1:3], hi[1:3] = -np.radians(60), np.radians(60)
    lo[6 + K:6 + K + len(expr_ids)], hi[6 + K:6 + K + len(expr_ids)] = 0.0, 1.0
    lo[-2], hi[-2] = 0.3, 3.0
    opts = dict(sigma_lm=landmark_sigma * data.iod, sigma_depth=sigma_depth, sigma_normal=sigma_normal,
                dense_weight=dense_weight, prior_a=prior_depth_scale)
    nfev, samples = 0, None
    for rnd in range(rounds + 1):
        if rnd:
            expr = np.zeros(len(names))
            expr[expr_ids] = x[6 + K:6 + K + len(expr_ids)]
            verts = mesh.vertices(x[6:6 + K], expr)
            samples = _select_samples(mesh, candidates, _pose_of(x), verts, data)
            x[-1] = _depth_offset(_pose_of(x), verts, mesh.triangles[samples], data, x[-2])
        prob = _FitProblem(mesh, data, targets, K, expr_ids, samples, **opts)
        x = np.clip(x, lo + 1e-12, hi - 1e-12)
        sol = least_squares(prob.fun, x, jac=prob.jac, bounds=(lo, hi), method="trf", x_scale="jac",
                            max_nfev=max_nfev, ftol=1e-5, xtol=1e-6)
        x, nfev = sol.x, nfev + int(sol.nfev)
    expression = np.zeros(len(names))
    expression[expr_ids] = x[6 + K:6 + K + len(expr_ids)]
    fit = ScanFit(_pose_of(x), x[6:6 + K].copy(), expression, float(x[-2]), float(x[-1]))
    fit.info = _fit_report(fit, mesh, scan, data, samples, sol, K, nfev)
    return fit


def _fit_report(fit: ScanFit, mesh, scan, data: _ScanData, samples, sol, K, nfev) -> dict:
    """Landmark rms (px), depth rms (px) and median normal error (deg) on the last samples, and the
    posterior standard deviation of each identity weight (Gauss-Newton, ``(J^T J)^-1``; 1 = prior only)."""
    verts = fit.vertices(mesh)
    xy, z = fit.pose.project(verts)
    res = np.linalg.norm(xy[mesh.landmarks[INNER]] - scan.landmarks[INNER], axis=1)
    info = {"landmark_rms_px": float(np.sqrt(np.mean(res ** 2))), "iod_px": data.iod, "nfev": nfev,
            "samples": int(0 if samples is None else samples.size)}
    if samples is not None and samples.size:
        tri = mesh.triangles[samples]
        c = xy[tri].mean(axis=1)
        coords = [c[:, 1], c[:, 0]]
        D = map_coordinates(data.maps[0], coords, order=1, mode="nearest")
        N = np.stack([map_coordinates(m, coords, order=1, mode="nearest") for m in data.maps[1:]], axis=1)
        cam = fit.pose.scale * (verts[tri] @ fit.pose.rotation.T)
        n = np.cross(cam[:, 1] - cam[:, 0], cam[:, 2] - cam[:, 0])
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        dz = z[tri].mean(axis=1) - fit.depth_scale * D - fit.depth_offset
        info["depth_rms_px"] = float(np.sqrt(np.mean(dz ** 2)))
        info["normal_median_deg"] = float(np.median(np.degrees(np.arccos(np.clip((n * N).sum(1)
                                          / np.linalg.norm(N, axis=1), -1, 1)))))
    J = sol.jac
    try:
        cov = np.linalg.inv(J.T @ J)
        info["identity_posterior_std"] = np.sqrt(np.clip(np.diag(cov)[6:6 + K], 0, None)).tolist()
    except np.linalg.LinAlgError:
        info["identity_posterior_std"] = [1.0] * K
    return info


# --------------------------------------------------------------------------------- carry into UV

@dataclass
class TexelExemplar:
    """One subject in the texel frame (:func:`carry_scan`), N face texels.

    Attributes
    ----------
    name : str
        The subject, ``yaleBNN``.
    albedo : numpy.ndarray, shape (N,) float64
        Measured where observed, membrane-filled elsewhere (:func:`membrane_fill`).
    normals : numpy.ndarray, shape (N, 3) float64
        Unit normals in the model frame: ``normalize(mesh_normals + detail)``.
    mesh_normals : numpy.ndarray, shape (N, 3) float64
        The fitted mesh's unit normals.
    detail : numpy.ndarray, shape (N, 3) float64
        ``observed * (measured - mesh)``.
    observed : numpy.ndarray, shape (N,) float64
        The ``observed`` weight in [0, 1] (:func:`observed_weight`).
    fit : ScanFit
        The fit the texels were carried with.
    """

    name: str
    albedo: np.ndarray
    normals: np.ndarray
    mesh_normals: np.ndarray
    detail: np.ndarray
    observed: np.ndarray
    fit: ScanFit


def _smoothstep(x, lo, hi):
    t = np.clip((np.asarray(x, dtype=np.float64) - lo) / (hi - lo), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _sample(img, xy):
    """Bilinear samples (scipy.ndimage.map_coordinates) of (H, W) or (H, W, C) at (n, 2) points (x, y)."""
    coords = [xy[:, 1], xy[:, 0]]
    if img.ndim == 2:
        return map_coordinates(np.asarray(img, np.float64), coords, order=1, mode="nearest")
    return np.stack([map_coordinates(np.asarray(img[..., c], np.float64), coords, order=1, mode="nearest")
                     for c in range(img.shape[-1])], axis=1)


def observed_weight(xy, z, cam_nz, zbuffer, valid, *, border_px: float = 4.0, depth_tol: float = 1.5):
    """The soft weight of texels seen by the crop: ``inside x valid x facing x visible``.

    ``inside`` ramps from 0 at the crop edge to 1 at ``border_px`` inside it; ``valid`` is the bilinear
    sample of ``valid`` (PS-valid pixels inside the face hull of the landmarks); ``facing`` a smoothstep of
    the camera-space normal's z from 0.1 to 0.35; ``visible`` whether the texel's depth ``z`` is within
    ``depth_tol`` px of the posed mesh's z-buffer (read at the nearest pixel).

    Parameters
    ----------
    xy : numpy.ndarray, shape (N, 2) float
        The texels projected into the crop, (x, y) pixels.
    z : numpy.ndarray, shape (N,) float
        Their depth toward the viewer, pixels.
    cam_nz : numpy.ndarray, shape (N,) float
        The z component of their camera-space unit normals.
    zbuffer : numpy.ndarray, shape (H, W) float
        Depth of the posed mesh (larger is closer).
    valid : numpy.ndarray, shape (H, W) bool
        Pixels whose measurement may be used.
    border_px : float, optional
        Width of the ramp at the crop edge, pixels (default 4).
    depth_tol : float, optional
        Z-buffer tolerance, pixels (default 1.5).

    Returns
    -------
    numpy.ndarray, shape (N,) float64
        The weights, in [0, 1].
    """
    H, W = valid.shape
    edge = np.minimum.reduce([xy[:, 0] + 0.5, W - 0.5 - xy[:, 0], xy[:, 1] + 0.5, H - 0.5 - xy[:, 1]])
    inside = np.clip(edge / border_px, 0.0, 1.0)
    ci = np.clip(np.rint(xy).astype(int), 0, [W - 1, H - 1])
    visible = (z >= zbuffer[ci[:, 1], ci[:, 0]] - depth_tol).astype(np.float64)
    return inside * np.clip(_sample(valid.astype(np.float64), xy), 0, 1) * _smoothstep(cam_nz, 0.1, 0.35) * visible


def carry_scan(scan: SubjectScan, fit: ScanFit, mesh: IctMesh, frame: TexelFrame, *, fill_mu: float = 100.0,
               fill_eps: float = 1e-3, skin=None, prefilter: float = 1.0) -> TexelExemplar:
    """Carry a fitted scan's measured albedo and normals into the texel frame (see the module docstring).

    Texels sample the crop where the fitted mesh projects them (no further 2D warp: a thin-plate-spline
    correction onto the detected landmarks was measured and did not help, LOSO albedo 16.20 vs 16.25 gray
    levels, normals 8.19 vs 7.65 degrees). The crop's albedo and normals are low-passed first by a Gaussian
    of ``prefilter`` crop pixels (scipy.ndimage.gaussian_filter): texels lie about 2 crop pixels apart in
    the face, and sampling without it aliases (LOSO albedo 17.45 gray levels without, 16.25 with 1 px;
    normals 8.09 / 7.65 degrees). The PS validity is cut to the landmarks' face hull (:func:`_face_hull`):
    without it, neck texels of a too-wide fitted jaw landed on the cheeks at the crop's lower corners
    (LOSO albedo 18.47 instead of 17.45, both without the prefilter).
    ``skin`` (N,) bool selects the texels whose median observed albedo the fill decays to far from the
    observed region (default: all). Observed here means weight > 0.5 (:func:`observed_weight`); the
    normals are ``normalize(n_mesh + observed * (n_measured - n_mesh))``, the measured normals rotated
    into the model frame.

    Parameters
    ----------
    scan : solver.model.scan.SubjectScan
        The scan, (H, W) crop.
    fit : ScanFit
        Its fit (:func:`fit_scan`).
    mesh : solver.model.ict.IctMesh
        The mesh it was fitted with.
    frame : solver.model.uv.TexelFrame
        The UV texel frame, N face texels.
    fill_mu, fill_eps : float, optional
        ``mu`` and ``eps`` of :func:`membrane_fill` (defaults 100 and 1e-3).
    skin : numpy.ndarray, shape (N,) bool, optional
        The texels whose median observed albedo is the fill's far value (default all).
    prefilter : float, optional
        Standard deviation of the Gaussian low-pass, crop pixels (default 1; 0 turns it off).

    Returns
    -------
    TexelExemplar
        The subject's albedo, normals, mesh normals, detail and observed weight per texel, and ``fit``.
    """
    H, W = scan.albedo.shape
    verts = fit.vertices(mesh)
    vn = vertex_normals(verts, mesh.triangles[mesh.part_mask("face", "head_neck")])
    P = frame.evaluate(verts)
    n_mesh = frame.evaluate(vn)
    n_mesh /= np.maximum(np.linalg.norm(n_mesh, axis=1, keepdims=True), 1e-12)
    R = fit.pose.rotation
    xy, z = fit.pose.project(P)
    vxy, vz = fit.pose.project(verts)
    zbuf = rasterize(vxy, vz, mesh.triangles[mesh.part_mask(*MODEL_PARTS)], (H, W)).depth
    w = observed_weight(xy, z, n_mesh @ R.T[:, 2], zbuf, scan.valid & _face_hull(scan))
    alb_img = _fill_nearest(scan.albedo.astype(np.float64), scan.valid)
    nrm_img = _fill_nearest(scan.normals.astype(np.float64), scan.valid)
    if prefilter > 0:
        alb_img = gaussian_filter(alb_img, prefilter, mode="nearest")
        nrm_img = gaussian_filter(nrm_img, (prefilter, prefilter, 0), mode="nearest")
    albedo = _sample(alb_img, xy)
    n_cam = _sample(nrm_img, xy)
    n_obs = n_cam @ R                                   # R^T n: camera -> model frame
    n_obs /= np.maximum(np.linalg.norm(n_obs, axis=1, keepdims=True), 1e-12)
    detail = w[:, None] * (n_obs - n_mesh)
    normals = n_mesh + detail
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    sel = (w > 0.5) & (np.ones(w.size, bool) if skin is None else skin)
    target = float(np.median(albedo[sel])) if sel.any() else float(np.median(albedo[w > 0.5]))
    filled = membrane_fill(frame.mask, albedo, w, mu=fill_mu, eps=fill_eps, far_value=target)
    return TexelExemplar(scan.name, filled, normals, n_mesh, detail, w, fit)


def _grid_laplacian(mask) -> sp.csr_matrix:
    """Graph Laplacian (N, N) of the 4-neighbour pairs of ``mask``'s pixels (row-major order)."""
    idx = -np.ones(mask.shape, dtype=np.int64)
    idx[mask] = np.arange(int(mask.sum()))
    pairs = []
    for a, b in ((idx[:, :-1], idx[:, 1:]), (idx[:-1, :], idx[1:, :])):
        ok = (a >= 0) & (b >= 0)
        pairs.append(np.stack([a[ok], b[ok]], axis=1))
    e = np.concatenate(pairs)
    N = int(mask.sum())
    A = sp.coo_matrix((np.r_[np.ones(len(e)), -np.ones(len(e))],
                       (np.r_[np.arange(len(e)), np.arange(len(e))], np.r_[e[:, 0], e[:, 1]])),
                      shape=(len(e), N)).tocsr()
    return (A.T @ A).tocsr()


def membrane_fill(mask, values, weight, *, mu: float = 100.0, eps: float = 1e-3, far_value=None) -> np.ndarray:
    """Complete ``values`` on ``mask``'s texels from where ``weight`` says they were observed.

    A screened membrane (Laplace) fill, one sparse SPD solve (scipy.sparse.linalg.spsolve)::

        min_a  sum_{4-neighbours i~j} (a_i - a_j)^2 + mu sum_i w_i (a_i - o_i)^2 + eps sum_i (a_i - m)^2

    With ``mu`` large the observed texels keep their values (the fill's Dirichlet border), the unobserved
    ones interpolate harmonically from the observed border, and ``eps`` pulls them toward ``m``
    (``far_value``, default the weighted mean) beyond about ``1/sqrt(eps)`` texels from any observation,
    so that a dark border (hair, a brow) does not run across the whole forehead. Hand-written rather than
    ``cv2.inpaint``: the fill must take the soft weights (texels partly observed at the crop border), and
    Telea/Navier-Stokes inpainting on holes this large (three quarters of the chart) streaks along the
    border; on hidden observed forehead texels the membrane fill is the closest of the three
    (``benchmarks/model_build.py``, ``fill_check``).

    Parameters
    ----------
    mask : array_like, shape (H, W) bool
        The texel mask; its N texels in row-major order.
    values : array_like, shape (N,) float
        Observed values ``o`` (any value where unobserved).
    weight : array_like, shape (N,) float
        Observation weights ``w``, clipped to [0, 1].
    mu : float, optional
        Weight of the data term (default 100).
    eps : float, optional
        Weight of the pull toward ``m`` (default 1e-3).
    far_value : float, optional
        ``m``, the value far from any observation (default the ``weight``-weighted mean of ``values``).

    Returns
    -------
    numpy.ndarray, shape (N,) float64
        The completed values.
    """
    w = np.clip(np.asarray(weight, dtype=np.float64), 0.0, 1.0)
    o = np.asarray(values, dtype=np.float64)
    m = float((w * o).sum() / max(w.sum(), 1e-12)) if far_value is None else float(far_value)
    L = _grid_laplacian(np.asarray(mask, dtype=bool))
    A = (L + sp.diags(mu * w + eps)).tocsc()
    return spla.spsolve(A, mu * w * o + eps * m)


# -------------------------------------------------------------------------------------- LOSO

def _angle_deg(a, b):
    a = a / np.maximum(np.linalg.norm(a, axis=-1, keepdims=True), 1e-12)
    b = b / np.maximum(np.linalg.norm(b, axis=-1, keepdims=True), 1e-12)
    return np.degrees(np.arccos(np.clip((a * b).sum(-1), -1.0, 1.0)))


def leave_one_out(albedo, normals, mesh_normals, detail, observed, *, threshold: float = 0.5) -> dict:
    """Leave-one-subject-out reconstruction on each held-out subject's observed texels.

    Per subject: the albedo RMSE (gray levels) of its projection on the other subjects' albedo PCA; the
    normal error (degrees) of the absolute-normal PCA (the paper's Eq. 19) and of the detail model (its own
    fitted mesh normals + the projection of its detail on the others' detail PCA), each next to its
    mean-face baseline (and, for the detail model, the fitted mesh normals alone). Errors are taken over the
    texels whose observed weight is above ``threshold``; normal errors are mean angles.

    Parameters
    ----------
    albedo : numpy.ndarray, shape (M, N) float
        The M subjects' albedo per texel.
    normals : numpy.ndarray, shape (M, N, 3) float
        Their measured unit normals (model frame).
    mesh_normals : numpy.ndarray, shape (M, N, 3) float
        Their fitted meshes' normals.
    detail : numpy.ndarray, shape (M, N, 3) float
        Their normal detail, ``observed * (measured - mesh)``.
    observed : numpy.ndarray, shape (M, N) float
        Their observed weights.
    threshold : float, optional
        Texels with a weight above it count as observed (default 0.5).

    Returns
    -------
    dict
        ``per_subject``: a list of M dicts with ``albedo_rmse``, ``albedo_rmse_mean_face`` (gray levels),
        ``normal_deg``, ``normal_mean_face_deg``, ``normal_detail_deg``, ``normal_mesh_only_deg`` (degrees)
        and ``observed_texels``; and the mean over the subjects of each of these keys.
    """
    M = albedo.shape[0]
    rows = []
    for i in range(M):
        rest = np.delete(np.arange(M), i)
        sel = observed[i] > threshold
        pa = pca(albedo[rest])
        rec_a = pa.reconstruct(pa.project(albedo[i]))
        pn = pca(normals[rest].reshape(M - 1, -1))
        rec_n = pn.reconstruct(pn.project(normals[i].ravel())).reshape(-1, 3)
        pd = pca(detail[rest].reshape(M - 1, -1))
        rec_d = mesh_normals[i] + pd.reconstruct(pd.project(detail[i].ravel())).reshape(-1, 3)
        rows.append({
            "albedo_rmse": float(np.sqrt(np.mean((rec_a - albedo[i])[sel] ** 2)) * 255.0),
            "albedo_rmse_mean_face": float(np.sqrt(np.mean((pa.mean - albedo[i])[sel] ** 2)) * 255.0),
            "normal_deg": float(_angle_deg(rec_n, normals[i])[sel].mean()),
            "normal_mean_face_deg": float(_angle_deg(pn.mean.reshape(-1, 3), normals[i])[sel].mean()),
            "normal_detail_deg": float(_angle_deg(rec_d, normals[i])[sel].mean()),
            "normal_mesh_only_deg": float(_angle_deg(mesh_normals[i], normals[i])[sel].mean()),
            "observed_texels": int(sel.sum()),
        })
    keys = rows[0].keys()
    return {"per_subject": rows, **{k: float(np.mean([r[k] for r in rows])) for k in keys}}


# -------------------------------------------------------------------------------------- build

def _subject_folders(data_dir, subjects):
    folders = yale.list_subjects(data_dir)
    if subjects is None:
        return folders
    by_name = {f.name: f for f in folders}
    missing = [s for s in subjects if s not in by_name]
    if missing:
        raise ModelError(f"subjects not found in {data_dir}: {', '.join(missing)}")
    return [by_name[s] for s in subjects]


def _shape_block(mesh: IctMesh, n_identity: int) -> PCA:
    """The ICT identity modes as a PCA block over the kept vertices (see :class:`FaceModel`)."""
    V = LAST_MODEL_VERTEX + 1
    modes = mesh.identity[:, :V].reshape(mesh.identity.shape[0], -1).astype(np.float64)
    norms = np.linalg.norm(modes, axis=1)
    K = int(min(n_identity, modes.shape[0]))
    return PCA(mesh.neutral[:V].ravel(), modes[:K] / norms[:K, None], norms[:K],
               norms[:K] ** 2 / float((norms ** 2).sum()))


def _fit_figures(fits: list[ScanFit]) -> dict:
    post = np.array([f.info["identity_posterior_std"] for f in fits])
    mean_post = post.mean(axis=0)
    return {
        "fit_landmark_rms_px": round(float(np.mean([f.info["landmark_rms_px"] for f in fits])), 2),
        "fit_depth_rms_px": round(float(np.mean([f.info.get("depth_rms_px", np.nan) for f in fits])), 2),
        "fit_normal_median_deg": round(float(np.mean([f.info.get("normal_median_deg", np.nan) for f in fits])), 2),
        "fit_depth_scale": round(float(np.mean([f.depth_scale for f in fits])), 3),
        # a mode is "supported" when the scans halve its prior variance (posterior std < 1/sqrt(2))
        "fit_identity_modes_supported": int((mean_post < np.sqrt(0.5)).sum()),
        "fit_identity_posterior_std": [round(float(v), 3) for v in mean_post],
    }


def build_model(yale_dir, ict_dir=None, subjects=None, *, resolution: int = DEFAULT_RESOLUTION,
                   n_identity: int = KEPT_IDENTITY, fit_identity: int = KEPT_IDENTITY, region_size: int = 12,
                   min_photos: int = 12, loso: bool = True, fit_options: dict | None = None,
                   carry_options: dict | None = None, progress: Callable[[str], None] | None = None) -> FaceModel:
    """Build a :class:`FaceModel` from a CroppedYale folder and the ICT-FaceKit folder.

    The pipeline of the module docstring: per subject :func:`solver.model.scan.scan_subject`,
    :func:`fit_scan` and :func:`carry_scan`, then the PCA blocks, region statistics and figures over the
    exemplars, with the ICT shape and mesh. Unusable subjects are skipped with a warning and at least two
    must remain. ``meta["figures"]`` holds the figures measured on the way (LOSO on observed texels when
    ``loso`` and there are at least three subjects), ``meta["build_seconds"]`` and
    ``meta["stage_seconds"]`` the times.

    Parameters
    ----------
    yale_dir : str or os.PathLike
        The CroppedYale folder (subject folders ``yaleBNN``).
    ict_dir : str or os.PathLike, optional
        The ICT-FaceKit folder (default :func:`solver.model.ict.default_ict_folder`).
    subjects : sequence of str, optional
        The subject folder names (default all).
    resolution : int, optional
        Side of the UV texel frame (default :data:`solver.model.uv.DEFAULT_RESOLUTION`).
    n_identity : int, optional
        ICT identity modes kept in the model (default :data:`KEPT_IDENTITY`).
    fit_identity : int, optional
        Identity modes fitted to each scan (default :data:`KEPT_IDENTITY`).
    region_size : int, optional
        Side of the grid cells of the region statistics, texels (default 12).
    min_photos : int, optional
        Fewest usable photos of a subject (default 12).
    loso : bool, optional
        Measure the leave-one-subject-out figures (:func:`leave_one_out`; default True).
    fit_options : dict, optional
        Keyword arguments of :func:`fit_scan`.
    carry_options : dict, optional
        Keyword arguments of :func:`carry_scan`.
    progress : callable, optional
        Called with a line of text for the UV frame, then one per subject (scanned or skipped).

    Returns
    -------
    FaceModel
        The model (save it with :func:`solver.model.face_model.save_model`).

    Raises
    ------
    ModelError
        A one-line error, first, for a missing or corrupt ICT folder; for a missing Yale folder or
        subject; and when fewer than two usable subjects remain.

    Warns
    -----
    UserWarning
        For each subject skipped (and each photo skipped, :func:`solver.model.yale.load_subject`).

    References
    ----------
    Wang et al. 2009, Eq. 1, 7-9, 17-19; Extended Yale Face Database B (Georghiades et al. 2001, Lee et
    al. 2005); ICT-FaceKit (USC Institute for Creative Technologies).
    """
    t0 = time.perf_counter()
    say = progress or (lambda msg: None)
    mesh = load_ict(ict_dir)
    folders = _subject_folders(yale_dir, subjects)
    frame = texel_frame(mesh, resolution)
    labels = region_labels(frame, mesh)
    say(f"  UV frame {resolution}x{resolution}: {frame.n_texels} face texels")
    ex: list[TexelExemplar] = []
    times = {"scan": 0.0, "fit": 0.0, "carry": 0.0}
    for f in folders:
        try:
            t = time.perf_counter()
            scan = scan_subject(f, min_photos=min_photos)
        except ModelError as exc:
            warnings.warn(f"skipping subject {exc}", stacklevel=2)
            say(f"  skipped: {exc}")
            continue
        t1 = time.perf_counter()
        fit = fit_scan(scan, mesh, n_identity=fit_identity, **(fit_options or {}))
        t2 = time.perf_counter()
        ex.append(carry_scan(scan, fit, mesh, frame, skin=labels == 0, **(carry_options or {})))
        t3 = time.perf_counter()
        times["scan"] += t1 - t
        times["fit"] += t2 - t1
        times["carry"] += t3 - t2
        say(f"  {f.name}: {len(scan.photos)} photos; scan {t1 - t:.1f} s, fit {t2 - t1:.1f} s (landmark rms "
            f"{fit.info['landmark_rms_px']:.1f} px), carry {t3 - t2:.1f} s, "
            f"{int((ex[-1].observed > 0.5).sum())} texels observed")
    if len(ex) < 2:
        raise ModelError(f"need at least 2 usable subjects to build a model, found {len(ex)}")
    model = _assemble(mesh, frame, labels, ex, n_identity=n_identity, region_size=region_size, loso=loso)
    model.meta["build_seconds"] = round(time.perf_counter() - t0, 2)
    model.meta["stage_seconds"] = {k: round(v, 2) for k, v in times.items()}
    return model


def _assemble(mesh, frame: TexelFrame, labels, ex: list[TexelExemplar], *, n_identity, region_size,
              loso) -> FaceModel:
    """PCA blocks, region statistics and figures over the exemplars; the ICT shape and mesh."""
    M = len(ex)
    A = np.stack([e.albedo for e in ex])
    Nn = np.stack([e.normals for e in ex])
    Dn = np.stack([e.detail for e in ex])
    W = np.stack([e.observed for e in ex])
    B = np.stack([(sh_basis(e.normals) * e.albedo[:, None]).ravel() for e in ex])
    blocks = {"albedo": pca(A), "normals": pca(Nn.reshape(M, -1)), "normal_detail": pca(Dn.reshape(M, -1)),
              "shb": pca(B), "shape": _shape_block(mesh, n_identity)}
    grid, cells = grid_labels(frame.mask, region_size)
    pairs = grid_pairs(cells)
    rcomp, rsigma, _ = region_statistics(A, grid, pairs)
    figures = _fit_figures([e.fit for e in ex])
    figures["face_texels"] = frame.n_texels
    figures["observed_texels_per_subject"] = int(np.median((W > 0.5).sum(axis=1)))
    figures["observed_texels_any_subject"] = int((W > 0.5).any(axis=0).sum())
    figures["observed_texels_mean_weight"] = int((W.mean(axis=0) > 0.5).sum())
    if loso and M >= 3:
        lo = leave_one_out(A, Nn, np.stack([e.mesh_normals for e in ex]), Dn, W)
        for k in ("albedo_rmse", "albedo_rmse_mean_face"):
            figures[f"loso_{k}_gray_levels"] = round(lo[k], 2)
        for k in ("normal", "normal_mean_face", "normal_detail", "normal_mesh_only"):
            figures[f"loso_{k}_error_deg"] = round(lo[f"{k}_deg"], 2)
    for name in ("albedo", "normals", "normal_detail", "shb"):
        figures[f"explained_variance_{name}"] = [round(float(v), 4) for v in blocks[name].explained]
    V = LAST_MODEL_VERTEX + 1
    keep = mesh.part_mask(*MODEL_PARTS)
    # the kept parts are the first triangles and vertices, so texel triangles and vertex ids stay valid
    assert keep[:keep.sum()].all() and mesh.triangles[keep].max() < V
    lm3 = mesh.neutral[mesh.landmarks]
    meta = {
        "format_version": FORMAT_VERSION,
        "source": "ICT Face Model Light (shape) + Extended Yale Face Database B, cropped (appearance by "
                  "photometric stereo, fitted in 3D, carried into the ICT UV layout)",
        "subjects": [e.name for e in ex], "resolution": frame.resolution, "region_names": list(REGION_NAMES),
        "part_names": list(PART_NAMES), "model_parts": list(MODEL_PARTS),
        "model_frame": "ICT: x toward the picture's right, y up, z toward the viewer, cm",
        "texel_frame": "texel (col, row) centre at (u R - 1/2, (1 - v) R - 1/2), rows from the top",
        "normal_model": "normals: absolute (Eq. 19); normal_detail: observed * (measured - fitted mesh)",
        "fit_expressions": list(FIT_EXPRESSIONS),
        "credits": "ICT-FaceKit, USC Institute for Creative Technologies (MIT); Extended Yale Face Database B",
        "relight_version": __version__, "figures": figures,
        "fits": [{"subject": e.name, "pose": e.fit.pose.as_dict(), "depth_scale": round(e.fit.depth_scale, 4),
                  **{k: (round(v, 3) if isinstance(v, float) else v) for k, v in e.fit.info.items()
                     if k != "identity_posterior_std"}} for e in ex],
    }
    return FaceModel(
        mask=frame.mask, texel_triangle=frame.triangle, texel_vertex=frame.vertex, texel_bary=frame.bary,
        texel_region=labels, observed=W.mean(axis=0), template=np.stack([lm3[:, 0], -lm3[:, 1]], axis=1),
        landmark_texels=uv_to_texel(landmark_uv(mesh), frame.resolution),
        expression=mesh.expression[:, :V], expression_names=tuple(mesh.expression_names),
        triangles=mesh.triangles[keep], triangle_uv=mesh.triangle_uv[keep], uv=mesh.uv,
        triangle_part=mesh.triangle_part[keep], landmark_vertices=mesh.landmarks,
        exemplar_albedo=A, exemplar_observed=W,
        exemplar_identity=np.stack([_pad(e.fit.identity, n_identity) for e in ex]),
        exemplar_expression=np.stack([e.fit.expression for e in ex]), region_size=region_size,
        region_labels=grid, region_components=rcomp, region_pairs=pairs, region_sigma=rsigma,
        meta=meta, **blocks)


def _pad(w, K):
    out = np.zeros(K)
    out[:min(K, w.size)] = w[:K]
    return out
