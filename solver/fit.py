"""Pose and shape from 68 landmarks: the weak-perspective fit of Eq. 2-3.

The posed model projects a 3D model point ``p`` (model frame: X right, Y up, Z toward the viewer, see
:mod:`solver.model.face_model`) to the photo pixel::

    (x, y) = f * P R p + t,      P = [[1, 0, 0], [0, -1, 0]]   (image rows grow downward)

with scale ``f``, rotation ``R = Rz(roll) Ry(yaw) Rx(pitch)`` and 2D translation ``t``. The camera-space
position of ``p`` is ``f R p`` (x right, y up, z toward the viewer), so camera-space normals are ``R n``.

:func:`fit_pose` minimizes Eq. 3 over the landmarks, with the shape parameters ``alpha`` of the
model's shape PCA regularized by their variances (a Gaussian prior, as in Blanz & Vetter 1999), and a
robust (soft-L1) loss so that a few wrong landmarks do not pull the fit.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from .errors import RelightError
from .landmarks import as_landmarks
from .model.warp import similarity_fit

#: Landmarks used by the fit: brows, nose, eyes, mouth. The jaw line (0-16) is left out: the model is
#: built from tight Yale B crops whose jaw lies at or beyond the crop border, so the model's jaw points
#: are the predictor's extrapolation, not the real jaw.
FIT_LANDMARKS = np.arange(17, 68)
_FLIP = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def rotation_matrix(pitch: float, yaw: float, roll: float) -> np.ndarray:
    """``R = Rz(roll) Ry(yaw) Rx(pitch)``, angles in radians (camera space, right-handed)."""
    cx, sx = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    cz, sz = np.cos(roll), np.sin(roll)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


@dataclass(frozen=True)
class Pose:
    """Weak-perspective pose: ``x = scale * P R p + translation``; angles in degrees."""

    scale: float
    pitch: float
    yaw: float
    roll: float
    translation: tuple[float, float]

    @property
    def rotation(self) -> np.ndarray:
        return rotation_matrix(*np.radians([self.pitch, self.yaw, self.roll]))

    def project(self, points) -> tuple[np.ndarray, np.ndarray]:
        """Image coordinates (N, 2) and depth toward the viewer (N,) of model points (N, 3)."""
        cam = self.scale * (np.asarray(points, dtype=np.float64) @ self.rotation.T)
        return cam @ _FLIP.T + np.asarray(self.translation), cam[:, 2]

    def as_dict(self) -> dict:
        return {"scale": self.scale, "pitch_deg": self.pitch, "yaw_deg": self.yaw, "roll_deg": self.roll,
                "translation": list(self.translation)}


@dataclass
class PoseFit:
    pose: Pose
    alpha: np.ndarray                 # (K,) shape parameters
    residual_px: np.ndarray           # (68,) landmark reprojection error in pixels
    inliers: np.ndarray               # (68,) bool: used landmarks with a small residual
    info: dict = field(default_factory=dict)


def model_landmarks(model, alpha=None) -> np.ndarray:
    """The model's 68 3D landmarks (68, 3) for shape parameters ``alpha`` (mean when None)."""
    N3 = 3 * model.n_pixels
    lm = model.shape.mean[N3:]
    if alpha is not None:
        lm = lm + np.asarray(alpha) @ model.shape.components[:, N3:]
    return lm.reshape(68, 3)


def model_vertices(model, alpha=None) -> np.ndarray:
    """Dense model vertices (N, 3), one per canonical face pixel, for shape parameters ``alpha``."""
    N3 = 3 * model.n_pixels
    v = model.shape.mean[:N3]
    if alpha is not None:
        v = v + np.asarray(alpha) @ model.shape.components[:, :N3]
    return v.reshape(-1, 3)


def _pack(f, angles, t, alpha):
    return np.concatenate([[np.log(f)], angles, t, alpha])


def _unpack(x, K):
    return float(np.exp(x[0])), x[1:4], x[4:6], x[6:6 + K]


def fit_pose(landmarks, model, *, n_components: int | None = None, prior_weight: float = 1.0,
             landmark_sigma: float = 0.03, use=FIT_LANDMARKS) -> PoseFit:
    """Fit scale, rotation, 2D translation and shape parameters alpha to 68 landmarks (Eq. 3).

    Parameters
    ----------
    landmarks : (68, 2) photo landmarks (x, y) in pixels, iBUG order
    model : :class:`solver.model.FaceModel`
    n_components : shape components to fit (default: all)
    prior_weight : weight of the Gaussian prior ``sum (alpha_k / std_k)^2``
    landmark_sigma : assumed landmark noise as a fraction of the outer-eye-corner distance; residuals
        are measured in this unit, which makes the fit independent of the photo's resolution
    use : indices of the landmarks that enter Eq. 3

    Works for frontal and turned faces (tested to +-30 degrees of yaw). Raises :class:`RelightError`
    for landmark arrays of the wrong shape or degenerate (collapsed) landmark sets.
    """
    obs = as_landmarks(landmarks)
    use = np.asarray(use)
    iod = np.linalg.norm(obs[36] - obs[45])
    if not iod > 1.0:
        raise RelightError("landmarks are degenerate (the eye corners coincide)")
    K = model.shape.components.shape[0] if n_components is None else int(n_components)
    N3 = 3 * model.n_pixels
    mean = model.shape.mean[N3:].reshape(68, 3)[use]
    comps = model.shape.components[:K, N3:].reshape(K, 68, 3)[:, use]
    std = np.maximum(model.shape.std[:K], 1e-9)
    sigma_px = landmark_sigma * iod
    target = obs[use]

    # start: the 2D similarity (Umeyama) between the mean landmarks (y flipped) and the photo's landmarks
    f0, Rm, _ = similarity_fit(mean[:, :2] * [1.0, -1.0], target)
    roll0 = -np.arctan2(Rm[1, 0], Rm[0, 0])           # image rotation -> camera roll (y flipped)
    # translation so that the start projects the mean exactly like the similarity
    R0 = rotation_matrix(0.0, 0.0, roll0)
    x0 = _pack(f0, [0.0, 0.0, roll0], target.mean(0) - (f0 * (mean @ R0.T) @ _FLIP.T).mean(0), np.zeros(K))
    w_prior = np.sqrt(prior_weight)

    def residuals(x):
        f, ang, t, alpha = _unpack(x, K)
        R = rotation_matrix(*ang)
        P = mean + np.tensordot(alpha, comps, axes=1)
        proj = f * (P @ R.T) @ _FLIP.T + t
        return np.concatenate([((proj - target) / sigma_px).ravel(), w_prior * alpha / std])

    lo = np.full_like(x0, -np.inf)
    hi = np.full_like(x0, np.inf)
    lo[1:3], hi[1:3] = -np.radians(60), np.radians(60)     # pitch, yaw
    x0 = np.clip(x0, lo + 1e-9, hi - 1e-9)
    sol = least_squares(residuals, x0, bounds=(lo, hi), loss="soft_l1", f_scale=3.0, x_scale="jac",
                        max_nfev=200)
    f, ang, t, alpha = _unpack(sol.x, K)
    full_alpha = np.zeros(model.shape.components.shape[0])
    full_alpha[:K] = alpha
    pose = Pose(float(f), *map(float, np.degrees(ang)), (float(t[0]), float(t[1])))
    proj, _ = pose.project(model_landmarks(model, full_alpha))
    res = np.linalg.norm(proj - obs, axis=1)
    inl = np.zeros(68, dtype=bool)
    inl[use] = res[use] < 3.0 * sigma_px
    return PoseFit(pose, full_alpha, res, inl, {"nfev": int(sol.nfev), "cost": float(sol.cost),
                                               "rms_px": float(np.sqrt(np.mean(res[use] ** 2)))})
