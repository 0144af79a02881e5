"""The MRF-based refinement of albedo, normals and lighting: Algorithm 2 of the paper (Sec. 6, Appendix).

Starting from the SHBMM fit (Algorithm 1: pose, lighting ``l_init``, the SH-basis normals), the face is
explained pixel by pixel as ``I = rho * sum_i h_i(n^M) l_i`` (Eq. 4) with

* a per-pixel albedo ``rho`` tied to a per-region texture PCA ``rho^q = mean^q + sum_k beta_k^q t_k^q``
  (Eq. 17; the model's exemplar albedo restricted to each cell of a regular grid,
  :func:`solver.model.regions.region_statistics`),
* normals from the normal PCA ``n^M = normalize(n_mean + sum_j lambda_j n^j)`` (Eq. 19), rotated with the
  head pose,
* one global lighting ``l`` (9, C),

by minimizing the energy of Eq. 20::

    F = sum_p W_p (I_p - rho_p h(n_p) . l)^2 + W_MM sum_p (rho_p - rho^q_p)^2
        + W_SM N_sr sum_{(i,j) neighbours} sum_k ((beta_k^i - beta_k^j) / sigma_k^ij)^2
        [+ P_lambda sum_j (lambda_j / std_j)^2]

``W_p`` is 0 for shadowed (< 15/255) and saturated (> 240/255) samples, per channel, 1 elsewhere;
``W_MM = 4``, ``W_SM = 500``, ``N_sr`` the mean number of (fit) pixels of a region, ``sigma_k^ij`` from the
exemplars (Eq. 18). As in the paper the intensities and albedo are on the 0-255 scale inside this module
(the weights are meaningful on that scale); inputs and outputs are in [0, 1].

The alternation of Algorithm 2 step 3, each block solved exactly or by a descent step, so ``F`` never grows
within an iteration:

1. normals: ``lambda`` by Gauss-Newton / Levenberg-Marquardt on the data term with the analytic
   derivatives of the Appendix (Eq. 25; :func:`solver.sh.sh_basis_jacobian` chained with
   ``d n / d lambda``), plus a weak Gaussian prior ``P_lambda`` (our addition; the model's PCA ``std``,
   noise :data:`NOISE` gray levels) that keeps 27 normal coefficients well posed on a small face;
2. albedo and texture coefficients jointly, in closed form: for fixed ``beta`` the best ``rho_p`` is
   ``(W I s + W_MM rho^q) / (W s^2 + W_MM)`` (``s = h(n) . l``; zero of Eq. 24), and substituting it
   leaves ``sum_p w~_p (I_p - s_p rho^q_p)^2 + coherence`` with ``w~ = W W_MM / (W s^2 + W_MM)``: one
   linear system for all regions' ``beta`` (a dense Cholesky). Shadowed or occluded pixels
   (``W = 0``) carry no weight, so their regions' coefficients come from the coherence with their
   neighbours (Fig. 12), and their albedo is ``rho^q``;
3. lighting ``l`` by linear least squares given ``rho`` and ``n`` (the zero of Eq. 23);
4. the scale: Eq. 20 does not fix the albedo / lighting scale (the region coefficients absorb any albedo
   level, and the data term outweighs W_MM more the brighter the light), so ``rho -> k rho``,
   ``l -> l / k`` holds the mean shading at Algorithm 1's (:meth:`MrfProblem.hold_scale`; our addition).
   Without it the steps slide along that scale by 2-3 % of F an iteration and do not converge in 15;
   with it they stop in 3-5 (F may then rise by a fraction of a percent in the last iteration, which
   counts as converged).

The paper initializes the albedo by Eq. 21, ``rho_init = I / (h(n) . l_init)``; it is the albedo the first
normal step uses. The iterations run on a regular subsample of the face; the albedo of every face pixel is
then computed in closed form at full resolution.

Occlusions (our addition; the paper thresholds only): samples that the regional texture model cannot
explain, ``|I - s rho^q|`` over :data:`OCCLUSION_K` robust standard deviations (median absolute deviation)
on the channels' mean, are given ``W = 0`` after the first two iterations (``occlusion=False`` turns
this off), so an occluder that is neither dark nor saturated is filled in from the neighbours as well.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.linalg import cho_factor, cho_solve

from .errors import RelightError
from .raster import CanonicalSampler
from .sh import sh_basis, sh_basis_jacobian
from .model.regions import grid_labels, grid_pairs, region_statistics
from .lighting import SATURATION_LEVEL, SHADOW_LEVEL

__all__ = ["W_MM", "W_SM", "REGION_FRACTION", "NOISE", "OCCLUSION_K", "MrfResult", "MrfProblem",
           "region_model", "mrf_refine", "texture_weight", "UNOBSERVED_TEXTURE_WEIGHT"]

#: Weights of Eq. 20 (the paper's values, for intensities on the 0-255 scale).
W_MM = 4.0
W_SM = 500.0
#: Image noise (gray levels) that sets the weak prior on the normal coefficients.
NOISE = 5.0
#: Occlusion test: samples more than this many robust standard deviations from the texture model.
OCCLUSION_K = 3.5
SCALE = 255.0
#: Region size as a fraction of the face's width in the texel frame: the paper's 50 x 50 pixel regions in a
#: 640 x 480 photo, whose faces are about 170 px wide (the Yale B crops are 168 px wide at the photos'
#: scale), i.e. 50 / 168 of the face.
REGION_FRACTION = 50.0 / 168.0


def default_region_size(mask) -> int:
    """The MRF region grid size (texels) for a model mask: :data:`REGION_FRACTION` of its width.

    The region size thus scales with the face in the photo, as the issue asks.

    Parameters
    ----------
    mask : array_like of bool, shape (Hc, Wc)
        The model's texel mask.

    Returns
    -------
    int
        Texels per region side, at least 4.
    """
    width = int(np.asarray(mask, dtype=bool).any(axis=0).sum())
    return max(4, int(round(REGION_FRACTION * width)))


@dataclass
class MrfResult:
    """What :func:`mrf_refine` recovers at the face pixels it was given (n of them).

    Attributes
    ----------
    albedo : numpy.ndarray, shape (n, C)
        ``rho`` of Eq. 20, in [0, 1].
    normals : numpy.ndarray, shape (n, 3)
        Unit camera-space normals of Eq. 19.
    lighting : numpy.ndarray, shape (9, C)
        The scale of ``albedo * h(n) . lighting`` is the photo's.
    lam : numpy.ndarray, shape (K,)
        Normal PCA coefficients.
    beta : numpy.ndarray, shape (Q, K, C)
        Per-region texture coefficients (Eq. 17).
    weights : numpy.ndarray, shape (n, C)
        The ``W`` used (0: shadowed, saturated or occluded).
    iterations : int
        Iterations run.
    converged : bool
        Whether F fell by less than ``tol`` before ``max_iter``.
    energy : list of float
        F after each iteration.
    regions : int
        The number of regions Q.
    region_pixels : float
        N_sr: mean samples a region.
    samples : int
        The number of samples the iterations ran on.
    occluded_fraction : float
        The share of the face pixels with W = 0 in every channel.
    """

    albedo: np.ndarray
    normals: np.ndarray
    lighting: np.ndarray
    lam: np.ndarray
    beta: np.ndarray
    weights: np.ndarray
    iterations: int
    converged: bool
    energy: list = field(default_factory=list)
    regions: int = 0
    region_pixels: float = 0.0
    samples: int = 0
    occluded_fraction: float = 0.0


def region_model(model, region_size: int | None = None):
    """Per-region texture PCA of Eq. 17-18 on a grid of ``region_size`` texels (cached).

    The model's stored grid is used when the size matches; any other size (the default
    :func:`default_region_size`, 31 px on the shipped model, whose stored grid is 12 px) is computed from
    its exemplar albedo once per model.

    Parameters
    ----------
    model : solver.model.face_model.FaceModel
        The face model.
    region_size : int, optional
        Texels per region side (default :func:`default_region_size` of the model's mask).

    Returns
    -------
    labels : numpy.ndarray, shape (N,)
        Region of each texel.
    components : numpy.ndarray, shape (K, N)
        Each texel's region's texture components.
    pairs : numpy.ndarray, shape (P, 2)
        Neighbouring regions.
    sigma : numpy.ndarray, shape (P, K)
        ``sigma_k^ij`` of Eq. 18 for each pair.

    References
    ----------
    Wang et al. 2009, Sec. 5.1, Eq. 17-18.
    """
    if region_size is None:
        region_size = default_region_size(model.mask)
    region_size = int(region_size)
    if region_size == model.region_size:
        return model.region_labels, model.region_components, model.region_pairs, model.region_sigma

    def compute():
        labels, cells = grid_labels(model.mask, region_size)
        pairs = grid_pairs(cells)
        comps, sigma, _ = region_statistics(model.exemplar_albedo, labels, pairs)
        return labels, comps, pairs, sigma

    return model.derived(("regions", region_size), compute)


def _region_texture(model, region_size):
    """The texture matrix T (N x QK) of the region model and the exemplars' spread of each region
    coefficient (QK,) on the 0-255 scale (cached per model and grid size)."""
    def compute():
        labels, comps, _, _ = region_model(model, region_size)
        T = _texture_matrix(labels, comps, int(labels.max()) + 1)
        spread = ((model.exemplar_albedo - model.albedo.mean) @ T).std(axis=0) * SCALE
        return T, spread

    key = ("region_texture", region_size if region_size is not None else default_region_size(model.mask))
    return model.derived(key, compute)


def _weights(I255):
    """W of Eq. 20: 1 inside [15, 240] on the 0-255 scale, 0 for shadowed or saturated samples."""
    return ((I255 >= SHADOW_LEVEL * SCALE) & (I255 <= SATURATION_LEVEL * SCALE)).astype(np.float64)


#: Share of W_MM kept where no training photo saw the texel (``observed`` = 0).
UNOBSERVED_TEXTURE_WEIGHT = 0.2


def texture_weight(model, sample, w_mm: float = W_MM):
    """W_MM of Eq. 20 at some samples: ``w_mm (f + (1 - f) observed)``.

    ``observed`` is the model's per-texel weight of the training photos' view and ``f`` =
    :data:`UNOBSERVED_TEXTURE_WEIGHT` (our addition: the paper's model saw every texel).

    Parameters
    ----------
    model : solver.model.face_model.FaceModel
        The face model (its ``observed`` weights).
    sample : callable
        ``sample(values (N,)) -> (n,)``: the samples' interpolation of texel values.
    w_mm : float, optional
        The paper's W_MM (default :data:`W_MM`).

    Returns
    -------
    numpy.ndarray, shape (n, 1)
    """
    f = UNOBSERVED_TEXTURE_WEIGHT
    seen = np.clip(np.asarray(sample(np.asarray(model.observed, dtype=np.float64))), 0.0, 1.0)
    return float(w_mm) * (f + (1.0 - f) * seen)[:, None]


def _albedo(I255, s, rq, W, w_mm):
    """The zero of Eq. 24: ``rho = (W I s + W_MM rho^q) / (W s^2 + W_MM)`` (0-255 scale)."""
    return (W * I255 * s + w_mm * rq) / (W * s ** 2 + w_mm)


def _laplacian(pairs, sigma, Q: int, K: int):
    """The coherence term's matrix L (QK x QK): ``beta^T L beta = sum_pairs sum_k (d beta / sigma)^2``."""
    a = 1.0 / np.asarray(sigma, dtype=np.float64) ** 2                       # (P, K)
    i = pairs[:, 0:1] * K + np.arange(K)                                     # (P, K)
    j = pairs[:, 1:2] * K + np.arange(K)
    rows = np.concatenate([i.ravel(), j.ravel(), i.ravel(), j.ravel()])
    cols = np.concatenate([i.ravel(), j.ravel(), j.ravel(), i.ravel()])
    vals = np.concatenate([a.ravel(), a.ravel(), -a.ravel(), -a.ravel()])
    return sp.csr_matrix((vals, (rows, cols)), shape=(Q * K, Q * K))


def _texture_matrix(labels, comps, Q: int):
    """T (N x QK): ``(T beta)_j = sum_k beta_k^{q(j)} t_k^{q(j)}(j)`` (Eq. 17 without the mean)."""
    K, N = comps.shape
    rows = np.repeat(np.arange(N), K)
    cols = (labels[:, None] * K + np.arange(K)).ravel()
    return sp.csr_matrix((comps.T.ravel(), (rows, cols)), shape=(N, Q * K))


class MrfProblem:
    """Eq. 20 on a set of face pixels: the energy, its analytic gradients (Eq. 23-25) and the block steps.

    Intensities and albedo are on the 0-255 scale inside (the scale the paper's weights are given for).

    Parameters
    ----------
    I : array_like, shape (n, C)
        Image values in [0, 1].
    uv : array_like, shape (n, 2)
        Texel coordinates of those pixels.
    model : solver.model.face_model.FaceModel
        The face model.
    R : array_like, shape (3, 3)
        Head rotation (model -> camera).
    region_size : int, optional
        Texels per region (default: :data:`REGION_FRACTION` of the face width).
    w_mm, w_sm : float, optional
        The weights W_MM and W_SM of Eq. 20 (default :data:`W_MM`, :data:`W_SM`).
    noise : float, optional
        Image noise in gray levels, which sets the weak prior on the normal coefficients.

    References
    ----------
    Wang et al. 2009, Sec. 5.1, Eq. 17-25.
    """

    def __init__(self, I, uv, model, R, *, region_size=None, w_mm: float = W_MM, w_sm: float = W_SM,
                 noise: float = NOISE):
        self.I = np.asarray(I, dtype=np.float64).reshape(len(uv), -1) * SCALE        # (n, C)
        n, C = self.I.shape
        self.n, self.C = n, C
        N = model.n_pixels
        self.w_sm = float(w_sm)
        sampler = CanonicalSampler(model, np.asarray(uv, dtype=np.float64))
        S = sampler.matrix(N)
        # W_MM, per sample (n, 1), by how well the training photos saw each texel: the texture
        # prior of Eq. 17-18 is weaker where the training photos never saw the face, so the photo decides
        self.w_mm = texture_weight(model, lambda v: S @ v, w_mm)
        # Eq. 19: normal PCA sampled at the pixels, rotated into camera space
        Kn = model.normals.components.shape[0]
        mean_n = model.normals.mean.reshape(N, 3) @ R.T
        comps_n = model.normals.components.reshape(Kn, N, 3) @ R.T
        self.n_mean = S @ mean_n                                                   # (n, 3)
        self.n_comps = (S @ np.moveaxis(comps_n, 0, 1).reshape(N, Kn * 3)).reshape(n, Kn, 3)
        self._comps_t = np.ascontiguousarray(np.moveaxis(self.n_comps, 1, 2))                  # (n, 3, K)
        self._comps_flat = np.ascontiguousarray(np.moveaxis(self.n_comps, 1, 0).reshape(Kn, n * 3))
        self.lam_std = np.maximum(model.normals.std, 1e-9)
        self.W = _weights(self.I)
        # the normal prior: one standard deviation of every coefficient costs as much as an error of
        # ``noise`` gray levels on every usable sample
        self.p_lam = float(noise) ** 2 * float(self.W.sum()) / max(Kn, 1)
        # Eq. 17: region texture PCA, on the 0-255 scale. During the iterations each pixel takes the
        # texture of its nearest model pixel (one region per pixel: the normal equations of beta are
        # block-diagonal plus the coherence couplings); the final full-resolution albedo samples the
        # texture bilinearly.
        labels, comps, pairs, sigma = region_model(model, region_size)
        self.Q, self.K = int(labels.max()) + 1, comps.shape[0]
        owner = sampler.nearest()                                                        # nearest texel
        self.region = labels[owner]                                                      # (n,)
        self.X = np.ascontiguousarray(comps[:, owner].T)                                # (n, K) t_k^q(p)
        cols = (self.region[:, None] * self.K + np.arange(self.K)).ravel()
        self.ST = sp.csr_matrix((self.X.ravel(), (np.repeat(np.arange(n), self.K), cols)),
                                shape=(n, self.Q * self.K))                              # (n, QK)
        self.STt = self.ST.T.tocsr()
        self.rows = [np.flatnonzero(self.region == q) for q in range(self.Q)]
        self.mu = model.albedo.mean[owner] * SCALE                                       # (n,)
        self.L = _laplacian(pairs, sigma * SCALE, self.Q, self.K)
        # weak Gaussian prior on beta (our addition): the exemplars' spread of each region coefficient
        self.T, spread = _region_texture(model, region_size)
        self.beta_prior = float(noise) ** 2 / np.maximum(spread, 1e-3) ** 2
        # N_sr: the mean number of (these) pixels in a region that has any
        counts = np.bincount(self.region, minlength=self.Q)
        self.n_sr = float(counts[counts > 0].mean()) if n else 0.0

    # --- model pieces ---------------------------------------------------------------------------------

    def normals(self, lam):
        """Eq. 19: the normals of coefficients ``lam``.

        Parameters
        ----------
        lam : numpy.ndarray, shape (K,)
            Normal PCA coefficients.

        Returns
        -------
        unit : numpy.ndarray, shape (n, 3)
            Unit camera-space normals.
        N : numpy.ndarray, shape (n, 3)
            The unnormalized ``N``.
        """
        Nv = self.n_mean + (lam @ self._comps_flat).reshape(self.n, 3)
        norm = np.maximum(np.linalg.norm(Nv, axis=1, keepdims=True), 1e-12)
        return Nv / norm, Nv

    def shading(self, lam, l):
        """The shading ``s = h(n^M) . l``.

        Parameters
        ----------
        lam : numpy.ndarray, shape (K,)
            Normal PCA coefficients.
        l : numpy.ndarray, shape (9, C)
            Lighting.

        Returns
        -------
        numpy.ndarray, shape (n, C)
        """
        return sh_basis(self.normals(lam)[0]) @ l

    def texture(self, beta):
        """The regional texture ``rho^q`` of Eq. 17.

        Parameters
        ----------
        beta : numpy.ndarray, shape (Q, K, C)
            Per-region texture coefficients.

        Returns
        -------
        numpy.ndarray, shape (n, C)
            On the 0-255 scale.
        """
        return self.mu[:, None] + self.ST @ beta.reshape(self.Q * self.K, self.C)

    # --- Eq. 20 and its gradients -----------------------------------------------------------------------

    def energy(self, rho, beta, lam, l, W=None) -> float:
        """F of Eq. 20 (plus the normal prior).

        Parameters
        ----------
        rho : numpy.ndarray, shape (n, C)
            Albedo on the 0-255 scale.
        beta : numpy.ndarray, shape (Q, K, C)
            Texture coefficients.
        lam : numpy.ndarray, shape (K,)
            Normal coefficients.
        l : numpy.ndarray, shape (9, C)
            Lighting.
        W : numpy.ndarray, shape (n, C), optional
            Sample weights (default: the thresholds' ``W``).

        Returns
        -------
        float
        """
        W = self.W if W is None else W
        s = self.shading(lam, l)
        data = float((W * (self.I - rho * s) ** 2).sum())
        mm = float((self.w_mm * (rho - self.texture(beta)) ** 2).sum()) if np.ndim(self.w_mm) \
            else self.w_mm * float(((rho - self.texture(beta)) ** 2).sum())
        b = beta.reshape(self.Q * self.K, self.C)
        coh = self.w_sm * self.n_sr * float(np.einsum("ic,ic->", b, self.L @ b))
        prior = self.p_lam * float(((lam / self.lam_std) ** 2).sum())
        prior += float((self.beta_prior[:, None] * b ** 2).sum())
        return data + mm + coh + prior

    def _dn_dlam(self, lam):
        """``d n / d lambda`` (n, 3, K) of the Appendix: ``n^j / |N| - N (N . n^j) / |N|^3``."""
        n_unit, Nv = self.normals(lam)
        norm = np.linalg.norm(Nv, axis=1)
        proj = np.matmul(self.n_comps, Nv[:, :, None])[:, :, 0]                          # N . n^j (n, K)
        return (self._comps_t / norm[:, None, None]
                - Nv[:, :, None] * proj[:, None, :] / norm[:, None, None] ** 3), n_unit

    def _ds_dlam(self, lam, l):
        """``d s_c / d lambda`` (n, C, K): ``sum_i l_ic dh_i/dn . dn/dlambda`` (Eq. 25's inner sum)."""
        dn, n_unit = self._dn_dlam(lam)
        # only band 1-2 rows of dh/dn are non-zero; contract l first: (n, C, 3) then (n, C, K)
        lJ = np.matmul(l.T[None, :, :], sh_basis_jacobian(n_unit))                         # (n, C, 3)
        return np.matmul(lJ, dn), n_unit

    def gradient(self, rho, beta, lam, l, W=None) -> dict:
        """Analytic gradients of :meth:`energy`.

        Parameters
        ----------
        rho, beta, lam, l, W
            As for :meth:`energy`.

        Returns
        -------
        dict
            ``"l"`` (Eq. 23), ``"rho"`` (Eq. 24), ``"lam"`` (Eq. 25) and ``"beta"`` (the texture and
            coherence terms), each of its variable's shape.
        """
        W = self.W if W is None else W
        n_unit = self.normals(lam)[0]
        h = sh_basis(n_unit)
        s = h @ l
        r = W * (rho * s - self.I)                                                   # (n, C)
        g_l = 2.0 * h.T @ (r * rho)                                                    # Eq. 23
        g_rho = 2.0 * (r * s + self.w_mm * (rho - self.texture(beta)))                # Eq. 24
        ds, _ = self._ds_dlam(lam, l)
        g_lam = 2.0 * np.einsum("pc,pck->k", r * rho, ds, optimize=True) + 2.0 * self.p_lam * lam / self.lam_std ** 2
        b = beta.reshape(self.Q * self.K, self.C)
        g_b = (-2.0 * (self.ST.T @ (self.w_mm * (rho - self.texture(beta))) if np.ndim(self.w_mm)
                       else self.w_mm * (self.ST.T @ (rho - self.texture(beta))))
               + 2.0 * self.w_sm * self.n_sr * (self.L @ b) + 2.0 * self.beta_prior[:, None] * b)
        return {"l": g_l, "rho": g_rho, "lam": g_lam, "beta": g_b.reshape(self.Q, self.K, self.C)}

    # --- block steps ------------------------------------------------------------------------------------

    def solve_lighting(self, rho, lam, W=None):
        """Step "fix rho and n, solve l": weighted least squares of ``I = rho h(n) . l`` per channel.

        Parameters
        ----------
        rho : numpy.ndarray, shape (n, C)
            Albedo (0-255 scale).
        lam : numpy.ndarray, shape (K,)
            Normal coefficients.
        W : numpy.ndarray, shape (n, C), optional
            Sample weights.

        Returns
        -------
        numpy.ndarray, shape (9, C)
            The zero of Eq. 23.
        """
        W = self.W if W is None else W
        h = sh_basis(self.normals(lam)[0])
        l = np.zeros((9, self.C))
        for c in range(self.C):
            A = h * rho[:, c:c + 1]
            AtW = A.T * W[:, c]
            G = AtW @ A
            l[:, c] = np.linalg.solve(G + 1e-12 * np.trace(G) * np.eye(9), AtW @ self.I[:, c])
        return l

    def solve_albedo(self, lam, l, W=None):
        """Albedo ``rho`` and texture coefficients ``beta`` jointly, exactly (see the module docstring).

        Parameters
        ----------
        lam : numpy.ndarray, shape (K,)
            Normal coefficients.
        l : numpy.ndarray, shape (9, C)
            Lighting.
        W : numpy.ndarray, shape (n, C), optional
            Sample weights.

        Returns
        -------
        rho : numpy.ndarray, shape (n, C)
            The zero of Eq. 24 given ``beta``.
        beta : numpy.ndarray, shape (Q, K, C)
            The minimizer of the rest of Eq. 20.
        """
        W = self.W if W is None else W
        s = self.shading(lam, l)
        QK, K = self.Q * self.K, self.K
        beta = np.zeros((QK, self.C))
        if not hasattr(self, "_coh"):
            # the coherence and prior part, dense: the QK x QK system (a few hundred unknowns) fills in under
            # a sparse LU, and a dense Cholesky is ~4x faster
            self._coh = ((self.w_sm * self.n_sr) * self.L + sp.diags(self.beta_prior)).toarray()
        w_mm = self.w_mm[:, 0] if np.ndim(self.w_mm) else self.w_mm
        for c in range(self.C):
            wt = W[:, c] * w_mm / (W[:, c] * s[:, c] ** 2 + w_mm)
            a2 = wt * s[:, c] ** 2                                  # A = diag(sqrt(wt) s) ST
            y = wt * s[:, c] * (self.I[:, c] - s[:, c] * self.mu)   # A^T sqrt(wt) (I - s mu) = ST^T y
            G = self._coh.copy()
            for q, r in enumerate(self.rows):                       # A^T A: one K x K block per region
                G[q * K:(q + 1) * K, q * K:(q + 1) * K] += self.X[r].T @ (a2[r, None] * self.X[r])
            beta[:, c] = cho_solve(cho_factor(G), self.STt @ y)     # symmetric positive definite
        beta = beta.reshape(self.Q, self.K, self.C)
        rho = self.albedo_given(s, self.texture(beta), W)
        return rho, beta

    def hold_scale(self, rho, lam, l, level):
        """Albedo and lighting on a fixed scale: ``rho -> k rho``, ``l -> l / k`` per channel with ``k`` such
        that the mean shading ``h(n) . l`` over the samples is ``level`` (C,) again (the start's).

        The data term of Eq. 20 does not change. Its texture term does: Eq. 20 has no fixed scale (the
        region coefficients beta absorb any albedo level), and its minimum lies at ``rho -> 0``,
        ``l -> infinity``, where the data term outweighs W_MM ever more (W s^2 against W_MM); the block
        steps slide along it by 2-3 % of F an iteration and never converge. Holding the lighting's level at
        Algorithm 1's, whose basis images carry the model's albedo scale (the scale W_MM = 4 is set for),
        fixes that gauge (our addition; the paper does not say).

        Parameters
        ----------
        rho : numpy.ndarray, shape (n, C)
            Albedo.
        lam : numpy.ndarray, shape (K,)
            Normal coefficients.
        l : numpy.ndarray, shape (9, C)
            Lighting.
        level : numpy.ndarray, shape (C,)
            The mean shading to hold.

        Returns
        -------
        rho : numpy.ndarray, shape (n, C)
        l : numpy.ndarray, shape (9, C)
        """
        k = (self.shading(lam, l)).mean(axis=0) / level
        k = np.where(np.isfinite(k) & (k > 0), k, 1.0)
        return rho * k[None, :], l / k[None, :]

    def albedo_given(self, s, rq, W=None):
        """The zero of Eq. 24 at these pixels: ``rho = (W I s + W_MM rho^q) / (W s^2 + W_MM)``.

        Parameters
        ----------
        s : numpy.ndarray, shape (n, C)
            Shading.
        rq : numpy.ndarray, shape (n, C)
            Regional texture ``rho^q``.
        W : numpy.ndarray, shape (n, C), optional
            Sample weights.

        Returns
        -------
        numpy.ndarray, shape (n, C)
            Albedo on the 0-255 scale.
        """
        return _albedo(self.I, s, rq, self.W if W is None else W, self.w_mm)

    def solve_normals(self, rho, lam, l, W=None, steps: int = 3):
        """Levenberg-Marquardt steps on ``lambda`` (data term of Eq. 20 plus the prior); never worse.

        Parameters
        ----------
        rho : numpy.ndarray, shape (n, C)
            Albedo.
        lam : numpy.ndarray, shape (K,)
            Start.
        l : numpy.ndarray, shape (9, C)
            Lighting.
        W : numpy.ndarray, shape (n, C), optional
            Sample weights.
        steps : int, optional
            Levenberg-Marquardt steps.

        Returns
        -------
        numpy.ndarray, shape (K,)
            The coefficients, whose cost is at most the start's.
        """
        W = self.W if W is None else W
        sw = np.sqrt(W)
        Pd = self.p_lam / self.lam_std ** 2

        def cost(lm):
            return float((W * (self.I - rho * self.shading(lm, l)) ** 2).sum() + (Pd * lm ** 2).sum())

        f = cost(lam)
        mu = 1e-3
        for _ in range(steps):
            ds, n_unit = self._ds_dlam(lam, l)
            s = sh_basis(n_unit) @ l
            e = (sw * (self.I - rho * s)).reshape(-1)                                    # (nC,)
            J = (-(sw * rho)[..., None] * ds).reshape(-1, lam.size)                      # (nC, K)
            H = J.T @ J + np.diag(Pd)
            g = J.T @ e + Pd * lam
            for _ in range(8):
                step = np.linalg.solve(H + mu * np.diag(np.diag(H)), -g)
                f_new = cost(lam + step)
                if f_new < f:
                    lam, f, mu = lam + step, f_new, max(mu / 3.0, 1e-6)
                    break
                mu *= 4.0
            else:
                break
        return lam

    def normal_coefficients(self, normals_cam):
        """Least-squares normal PCA coefficients (Eq. 19) of normals at these pixels.

        A weak prior takes the normals as known to about 0.05 per component.

        Parameters
        ----------
        normals_cam : array_like, shape (n, 3)
            Camera-space normals.

        Returns
        -------
        numpy.ndarray, shape (K,)
        """
        A = self._comps_t.reshape(-1, self.lam_std.size)                                     # (3n, K)
        y = (np.asarray(normals_cam, dtype=np.float64) - self.n_mean).reshape(-1)
        Pd = 0.05 ** 2 / self.lam_std ** 2
        return np.linalg.solve(A.T @ A + np.diag(Pd), A.T @ y)

    def occluded(self, lam, l, beta, W=None, k: float = OCCLUSION_K):
        """Pixels the regional texture model cannot explain.

        Parameters
        ----------
        lam, l, beta, W
            As for :meth:`energy`.
        k : float, optional
            Threshold in robust standard deviations (default :data:`OCCLUSION_K`).

        Returns
        -------
        occluded : numpy.ndarray of bool, shape (n,)
        scale : numpy.ndarray, shape (C,)
            The robust scale (1.4826 x the median absolute residual) per channel.
        """
        W = self.W if W is None else W
        e = np.abs(self.I - self.shading(lam, l) * self.texture(beta))
        scale = np.ones(self.C)
        for c in range(self.C):
            good = W[:, c] > 0
            if good.sum() > 10:
                scale[c] = max(1.4826 * float(np.median(e[good, c])), 1.0)
        z = (e / scale).mean(axis=1)
        return z > k, scale


def mrf_refine(I, uv, model, R, lighting, normals, *, sample=None, region_size=None, max_iter: int = 15,
               tol: float = 5e-3, occlusion: bool = True, progress=None, w_mm: float | None = None,
               w_sm: float | None = None, sampler=None) -> MrfResult:
    """Algorithm 2: refine albedo, normals and lighting of one face from the SHBMM start.

    Parameters
    ----------
    I : array_like, shape (n, C) or (n,)
        Image values in [0, 1] at the face pixels.
    uv : array_like, shape (n, 2)
        Texel coordinates of those pixels.
    model : solver.model.face_model.FaceModel
        The face model.
    R : array_like, shape (3, 3)
        The head rotation of the pose fit (Eq. 3).
    lighting : array_like, shape (9, C)
        The SHBMM lighting ``l_init`` (Algorithm 1).
    normals : array_like, shape (n, 3)
        The SHBMM normals (camera space), giving the initial normal coefficients.
    sample : array_like of int, optional
        Indices of the pixels the iterations run on (default: all); the albedo of all n pixels is
        computed at the end.
    region_size : int, optional
        Texels per region (default :data:`REGION_FRACTION` of the face width).
    max_iter : int, optional
        Most iterations.
    tol : float, optional
        Stop when F falls by less than this fraction in an iteration.
    occlusion : bool, optional
        Also give ``W = 0`` to samples the texture model cannot explain (see the module docstring).
    progress : callable, optional
        Called as ``progress(fraction)`` before each iteration (``fraction`` = iterations done /
        ``max_iter``); may raise :class:`solver.errors.Cancelled`.
    w_mm, w_sm : float, optional
        The weights of Eq. 20 (default :data:`W_MM`, :data:`W_SM`).
    sampler : solver.raster.CanonicalSampler, optional
        The sampler of ``uv`` if the caller has one (saves time).

    Returns
    -------
    MrfResult
        Albedo, normals and lighting at the n pixels, with the fit's coefficients and history.

    Raises
    ------
    solver.errors.RelightError
        When ``lighting`` and ``I`` differ in channels, or fewer than 20 samples have weight.
    solver.errors.Cancelled
        When ``progress`` raises it.

    References
    ----------
    Wang et al. 2009, Sec. 5.1, Algorithm 2, Eq. 17-25.
    """
    w_mm = W_MM if w_mm is None else float(w_mm)
    w_sm = W_SM if w_sm is None else float(w_sm)
    I = np.asarray(I, dtype=np.float64)
    if I.ndim == 1:
        I = I[:, None]
    uv = np.asarray(uv, dtype=np.float64)
    n, C = I.shape
    sample = np.arange(n) if sample is None else np.asarray(sample)
    l = np.asarray(lighting, dtype=np.float64).reshape(9, -1)
    if l.shape[1] != C:
        raise RelightError(f"lighting has {l.shape[1]} channels but the image has {C}")
    prob = MrfProblem(I[sample], uv[sample], model, R, region_size=region_size, w_mm=w_mm, w_sm=w_sm)
    if prob.W.sum() < 20:
        raise RelightError("too few usable face pixels for the MRF refinement: the face is almost entirely "
                           "in shadow or saturated")
    lam = prob.normal_coefficients(np.asarray(normals)[sample])
    # Eq. 21: the initial albedo from the SHBMM lighting and normals (the first normal step uses it)
    s0 = prob.shading(lam, l)
    floor = np.maximum(0.05 * np.percentile(np.abs(s0), 95, axis=0), 1e-6)
    rho = prob.I / np.maximum(s0, floor)
    level = s0.mean(axis=0)
    W = prob.W.copy()
    history = []
    converged = False
    it = 0
    beta = np.zeros((prob.Q, prob.K, C))
    for it in range(1, max_iter + 1):
        if progress is not None:
            progress((it - 1) / max_iter)
        lam = prob.solve_normals(rho, lam, l, W)              # fix l: normals ...
        rho, beta = prob.solve_albedo(lam, l, W)              # ... albedo and texture coefficients
        if occlusion and it <= 2:
            occ, _ = prob.occluded(lam, l, beta, prob.W)
            W = prob.W * (~occ)[:, None]
            rho, beta = prob.solve_albedo(lam, l, W)
        l = prob.solve_lighting(rho, lam, W)                  # fix rho and n: lighting
        rho, l = prob.hold_scale(rho, lam, l, level)          # on Algorithm 1's scale
        history.append(prob.energy(rho, beta, lam, l, W))
        if it > (2 if occlusion else 1) and history[-2] - history[-1] < tol * history[-2]:
            converged = True
            break

    # every face pixel: normals of Eq. 19, the texture model, and the closed-form albedo
    full = CanonicalSampler(model, uv) if sampler is None else sampler
    N = model.n_pixels
    Kn = model.normals.components.shape[0]
    Ncan = model.normals.mean.reshape(N, 3) + np.tensordot(lam, model.normals.components.reshape(Kn, N, 3), 1)
    Nv = full(Ncan) @ R.T
    n_all = Nv / np.maximum(np.linalg.norm(Nv, axis=1, keepdims=True), 1e-12)
    rq_can = model.albedo.mean[:, None] * SCALE + prob.T @ beta.reshape(prob.Q * prob.K, C)   # (N, C)
    rq = full(rq_can)
    s = sh_basis(n_all) @ l
    Is = I * SCALE
    W_all = _weights(Is)
    if occlusion:
        _, scale = prob.occluded(lam, l, beta, W)
        W_all = W_all * ~((np.abs(Is - s * rq) / scale).mean(axis=1) > OCCLUSION_K)[:, None]
    rho_all = _albedo(Is, s, rq, W_all, texture_weight(model, full, w_mm))
    return MrfResult(albedo=(rho_all / SCALE).astype(np.float32), normals=n_all.astype(np.float32),
                     lighting=l, lam=lam, beta=beta, weights=W_all.astype(np.float32), iterations=it,
                     converged=converged, energy=history,
                     regions=prob.Q, region_pixels=float(prob.n_sr), samples=int(sample.size),
                     occluded_fraction=float((W_all.sum(1) == 0).mean()))
