"""Building blocks of the face-model builder on synthetic data with known answers."""

import numpy as np
import pytest
from skimage.transform import SimilarityTransform

from solver.model.depth import depth_from_normals
from solver.model.pca import pca
from solver.model.photometric_stereo import photometric_stereo, render_lambertian
from solver.model.regions import grid_labels, grid_pairs, region_statistics
from solver.model.warp import apply_similarity, similarity_fit
from solver.model.yale import light_direction, light_subset


def sphere(H=64, W=64, r=28.0):
    yy, xx = np.mgrid[0:H, 0:W].astype(float)
    x = (xx - W / 2) / r
    y = -(yy - H / 2) / r          # camera y is up, rows go down
    inside = x ** 2 + y ** 2 < 0.95 ** 2
    z = np.sqrt(np.clip(1 - x ** 2 - y ** 2, 0, None))
    n = np.stack([x, y, z], axis=-1) * inside[..., None]
    return n, inside


def yale_like_lights():
    dirs = []
    for a in (-110, -70, -35, -10, 0, 10, 35, 70, 110):
        for e in (-35, -10, 0, 20, 45):
            dirs.append(light_direction(a, e))
    return np.array(dirs)


def test_light_convention_and_subsets():
    # positive azimuth lights the left of the picture (camera -x); positive elevation comes from above
    assert light_direction(70, 0)[0] < 0
    assert light_direction(0, 45)[1] > 0
    np.testing.assert_allclose(light_direction(0, 0), [0, 0, 1])
    assert [light_subset(0, 0), light_subset(20, -10), light_subset(35, 40), light_subset(70, 0),
            light_subset(110, 40)] == [1, 2, 3, 4, 5]


def test_photometric_stereo_recovers_sphere_despite_shadows_and_highlights():
    n, inside = sphere()
    rng = np.random.default_rng(0)
    albedo = np.where(inside, rng.uniform(0.4, 0.9, inside.shape), 0.0)
    L = yale_like_lights()
    imgs = np.stack([render_lambertian(albedo, n, w) for w in L])
    # a cast shadow band in a third of the photos and a specular spot in a few more
    imgs[::3, 20:30, :] *= 0.2
    imgs[1::7, 30:36, 30:36] = np.minimum(imgs[1::7, 30:36, 30:36] + 0.5, 1.0)
    imgs = np.clip(imgs, 0, 1)
    rho, nn, valid, used = photometric_stereo(imgs, L)
    sel = inside & valid
    assert sel.sum() > 0.95 * inside.sum()
    ang = np.degrees(np.arccos(np.clip((nn[sel] * n[sel]).sum(-1), -1, 1)))
    assert np.median(ang) < 0.5 and np.percentile(ang, 95) < 3.0
    assert np.median(np.abs(rho[sel] - albedo[sel]) / albedo[sel]) < 0.01


def test_depth_from_normals_recovers_surface():
    H, W = 50, 60
    yy, xx = np.mgrid[0:H, 0:W].astype(float)
    z = 20 * np.exp(-((xx - 30) ** 2 + (yy - 25) ** 2) / 300.0)   # a bump toward the viewer
    dzdc = np.gradient(z, axis=1)
    dzdr = np.gradient(z, axis=0)
    n = np.stack([-dzdc, dzdr, np.ones_like(z)], axis=-1)          # y up: dz/dy = -dz/drow
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    mask = np.zeros((H, W), bool)
    mask[5:45, 5:55] = True
    d = depth_from_normals(n, mask)
    truth = z - z[mask].mean()
    assert np.abs(d[mask] - truth[mask]).max() < 0.3
    assert d[25, 30] > d[6, 6]            # the bump comes toward the viewer


def test_similarity_fit_recovers_a_similarity():
    rng = np.random.default_rng(1)
    src = rng.uniform(0, 100, (30, 2))
    th = 0.3
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    dst = apply_similarity(src, 1.7, R, np.array([5.0, -3.0]))
    s, R2, t = similarity_fit(src, dst)
    assert s == pytest.approx(1.7) and np.allclose(R2, R) and np.allclose(t, [5, -3])


@pytest.mark.parametrize("mirror", [False, True])
def test_similarity_fit_is_skimages_estimate(mirror):
    """The one Umeyama fit equals scikit-image's SimilarityTransform estimate (noisy points, and targets
    mirrored, where the best proper rotation needs the determinant correction)."""
    rng = np.random.default_rng(7)
    for n in (3, 17, 68):
        src = rng.uniform(0, 200, (n, 2))
        dst = src @ rng.normal(size=(2, 2)) + rng.normal(0, 30, 2) + rng.normal(0, 2, (n, 2))
        dst = dst * [-1, 1] if mirror else dst
        s, R, t = similarity_fit(src, dst)
        ref = SimilarityTransform.from_estimate(src, dst)
        assert abs(s - ref.scale) <= 1e-9 * ref.scale
        np.testing.assert_allclose(R, ref.params[:2, :2] / ref.scale, rtol=0, atol=1e-9)
        np.testing.assert_allclose(t, ref.params[:2, 2], rtol=0, atol=1e-9)
        np.testing.assert_allclose(R @ R.T, np.eye(2), atol=1e-12)
        assert np.linalg.det(R) > 0


def test_pca_is_deterministic_and_orthonormal():
    X = np.random.default_rng(2).normal(size=(6, 40))
    p = pca(X)
    assert p.components.shape == (5, 40)
    np.testing.assert_allclose(p.components @ p.components.T, np.eye(5), atol=1e-10)
    np.testing.assert_allclose(p.reconstruct(p.project(X)), X, atol=1e-10)   # M-1 comps span the data
    assert np.isclose(p.explained.sum(), 1.0)
    q = pca(X.copy())
    np.testing.assert_array_equal(p.components, q.components)


def test_region_statistics():
    mask = np.ones((24, 36), bool)
    labels, cells = grid_labels(mask, 12)
    assert labels.max() + 1 == 6 and len(cells) == 6
    pairs = grid_pairs(cells)
    assert len(pairs) == 7          # 2 x 3 grid: 4 horizontal + 3 vertical neighbours
    rng = np.random.default_rng(3)
    base = rng.normal(size=(8, 1)) * np.ones((1, mask.sum()))   # a brightness shared by all regions
    X = 0.5 + 0.1 * base + 0.01 * rng.normal(size=(8, mask.sum()))
    comps, sigma, coeffs = region_statistics(X, labels, pairs)
    assert comps.shape == (7, mask.sum()) and sigma.shape == (7, 7)
    for q in range(6):
        c = comps[:, labels == q]
        np.testing.assert_allclose(c @ c.T, np.eye(7), atol=1e-8)
    # the shared first mode makes neighbouring first coefficients agree: small sigma for k = 1
    assert np.all(sigma[:, 0] < 0.2 * coeffs[:, :, 0].std())


def test_grid_labels_number_the_cells_row_by_row():
    rng = np.random.default_rng(5)
    mask = rng.random((50, 70)) < 0.6
    labels, cells = grid_labels(mask, 8)
    r, c = np.nonzero(mask)
    np.testing.assert_array_equal(cells[labels], np.stack([r // 8, c // 8], axis=1))   # each pixel's cell
    order = cells[:, 0] * 1000 + cells[:, 1]
    assert (np.diff(order) > 0).all()                                                  # row-major, distinct
