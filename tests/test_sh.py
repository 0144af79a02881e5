"""SH irradiance math of Eq. 4-5 (solver.sh)."""

import numpy as np
import pytest

from solver.sh import (CLAMPED_COSINE_MAX_ERROR, ambient_lighting, irradiance, lighting_from_direction,
                       rotate_lighting, sh_basis, sh_basis_jacobian)


def random_normals(n, seed=0):
    v = np.random.default_rng(seed).normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def random_rotation(seed):
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def test_basis_matches_eq5_as_printed():
    n = random_normals(50)
    x, y, z = n.T
    pi = np.pi
    c1 = 2 * pi / 3 * np.sqrt(3 / (4 * pi))
    c2 = 3 * pi / 4 * np.sqrt(5 / (12 * pi))
    expected = np.stack([
        np.full_like(x, 1 / np.sqrt(4 * pi)), c1 * z, c1 * y, c1 * x,
        pi / 8 * np.sqrt(5 / (4 * pi)) * (3 * z ** 2 - 1),
        c2 * y * z, c2 * x * z, c2 * x * y, 3 * pi / 8 * np.sqrt(5 / (12 * pi)) * (x ** 2 - y ** 2),
    ], axis=-1)
    np.testing.assert_allclose(sh_basis(n), expected, rtol=1e-12, atol=1e-15)


def test_basis_vectorized_over_maps():
    n = random_normals(6 * 7).reshape(6, 7, 3)
    H = sh_basis(n)
    assert H.shape == (6, 7, 9)
    np.testing.assert_allclose(H[2, 3], sh_basis(n[2, 3]))


def test_jacobian_against_finite_differences():
    n = random_normals(200, seed=1) * 1.3  # not only unit vectors: the derivative is of Eq. 5 itself
    J = sh_basis_jacobian(n)
    eps = 1e-6
    for c in range(3):
        d = np.zeros(3)
        d[c] = eps
        fd = (sh_basis(n + d) - sh_basis(n - d)) / (2 * eps)
        np.testing.assert_allclose(J[..., c], fd, atol=1e-8)


@pytest.mark.parametrize("seed", range(5))
def test_directional_light_within_9_term_bound(seed):
    rng = np.random.default_rng(100 + seed)
    w = random_normals(1, seed=200 + seed)[0]
    n = random_normals(20000, seed=300 + seed)
    color = rng.uniform(0.2, 1.5, size=3)
    intensity = rng.uniform(0.5, 2.0)
    ambient = rng.uniform(0.0, 0.3, size=3)
    L = lighting_from_direction(w, color=color, intensity=intensity, ambient=ambient)
    assert L.shape == (9, 3)
    E = irradiance(n, L)
    exact = intensity * color * np.maximum(n @ w, 0.0)[:, None] + ambient
    err = np.abs(E - exact) / (intensity * color)
    # The 9-term bound 3/32 holds everywhere and is attained (at the terminator n.w = 0).
    assert err.max() <= CLAMPED_COSINE_MAX_ERROR + 1e-9
    assert err.max() > 0.9 * CLAMPED_COSINE_MAX_ERROR


def test_directional_light_constants_exact_band_limited_kernel():
    # E(n) of a unit light is exactly 3/32 + t/2 + 15 t^2 / 32, t = n.w (band-limited clamped cosine):
    # this pins the pi that the paper's h1 leaves to l_1 (a missing pi would shift every value).
    w = np.array([0.3, -0.5, 0.8])
    w /= np.linalg.norm(w)
    n = random_normals(1000, seed=7)
    t = n @ w
    E = irradiance(n, lighting_from_direction(w, color=1.0))
    np.testing.assert_allclose(E[:, 0], 3 / 32 + t / 2 + 15 * t ** 2 / 32, atol=1e-12)
    # Facing the light the band-limited kernel gives 1 + 1/16.
    np.testing.assert_allclose(irradiance(w, lighting_from_direction(w, color=1.0))[0], 17 / 16)


def test_ambient_is_exact():
    n = random_normals(100, seed=3)
    E = irradiance(n, ambient_lighting([0.2, 0.4, 0.6]))
    np.testing.assert_allclose(E, np.broadcast_to([0.2, 0.4, 0.6], (100, 3)), atol=1e-12)


def test_irradiance_shapes():
    n = random_normals(12).reshape(3, 4, 3)
    L = lighting_from_direction([0, 0, 1])
    assert irradiance(n, L).shape == (3, 4, 3)
    assert irradiance(n, L[:, 0]).shape == (3, 4)
    assert irradiance(n, L[:, :1]).shape == (3, 4, 1)
    with pytest.raises(ValueError):
        irradiance(n, np.zeros(8))


@pytest.mark.parametrize("seed", range(4))
def test_rotate_lighting_equals_rotated_normals(seed):
    R = random_rotation(seed)
    L = np.random.default_rng(seed).normal(size=(9, 3))
    n = random_normals(500, seed=50 + seed)
    Lr = rotate_lighting(L, R)
    np.testing.assert_allclose(irradiance(n, Lr), irradiance(n @ R, L), atol=1e-10)  # n @ R = R^T n
    np.testing.assert_allclose(rotate_lighting(L[:, 0], R), Lr[:, 0], atol=1e-12)


def test_rotate_directional_light_moves_the_light():
    R = random_rotation(11)
    w = np.array([0.0, 0.6, 0.8])
    np.testing.assert_allclose(rotate_lighting(lighting_from_direction(w), R),
                               lighting_from_direction(R @ w), atol=1e-10)


def test_bad_arguments():
    with pytest.raises(ValueError):
        lighting_from_direction([0, 0, 0])
    with pytest.raises(ValueError):
        lighting_from_direction([0, 0, 1], color=(1, 1), ambient=(0, 0, 0))
    with pytest.raises(ValueError):
        rotate_lighting(np.zeros(9), np.diag([1.0, 1.0, -1.0]))


def test_sh_rotation_rotates_basis_values():
    from solver.sh import sh_rotation
    R = random_rotation(21)
    n = random_normals(300, seed=22)
    D = sh_rotation(R)
    np.testing.assert_allclose(sh_basis(n @ R.T), sh_basis(n) @ D.T, atol=1e-10)   # H(R n) = D H(n)
    np.testing.assert_allclose(D @ D.T, np.eye(9), atol=1e-10)
