"""The face-model builder on real Extended Yale B subjects, and the model file format."""

import shutil
import warnings

import numpy as np
import pytest

from solver.errors import ModelError
from solver.model.build import build_model
from solver.model.face_model import load_model, save_model, shipped_model_path
from solver.sh import sh_basis

SUBJECTS = ["yaleB11", "yaleB15", "yaleB22"]


@pytest.fixture(scope="module")
def small_model(data_dir):
    return build_model(data_dir / "CroppedYale", subjects=SUBJECTS)


def test_small_model_contents(small_model):
    m = small_model
    N = m.n_pixels
    assert m.subjects == SUBJECTS
    assert m.mask.shape == (128, 112) and N > 5000
    assert m.template.shape == (68, 2) and m.control_points.shape == (78, 2)
    sizes = {"shape": 3 * N + 204, "normals": 3 * N, "albedo": N, "shb": 9 * N}
    for name, D in sizes.items():
        p = getattr(m, name)
        assert p.mean.shape == (D,)
        assert p.components.shape == (len(SUBJECTS) - 1, D)
        np.testing.assert_allclose(p.components @ p.components.T, np.eye(len(SUBJECTS) - 1), atol=1e-6)
        assert np.all(np.diff(p.std) <= 1e-9) and np.isclose(p.explained.sum(), 1.0, atol=1e-6)
    assert m.exemplar_albedo.shape == (len(SUBJECTS), N)
    np.testing.assert_allclose(m.albedo.mean, m.exemplar_albedo.mean(axis=0), atol=1e-6)
    # b1 = rho h1 with the constant h1 = 1/sqrt(4 pi): the albedo is sqrt(4 pi) b1 (used by Eq. 13)
    b = m.shb.mean.reshape(N, 9)
    np.testing.assert_allclose(np.sqrt(4 * np.pi) * b[:, 0], m.albedo.mean, atol=1e-6)
    assert m.region_labels.shape == (N,) and m.region_sigma.shape[1] == len(SUBJECTS) - 1
    assert np.all(m.region_sigma > 0)
    figs = m.meta["figures"]
    assert set(figs["photometric_stereo_mae_gray_levels"]) == {"subset_1", "subset_2", "subset_3",
                                                               "subsets_1_3"}
    assert "loso_albedo_rmse_gray_levels" in figs and "loso_normal_error_deg" in figs


def test_small_model_is_physically_plausible(small_model):
    m = small_model
    N = m.n_pixels
    n = m.normals.mean.reshape(N, 3)
    xy = m.pixel_coords()
    W = m.mask.shape[1]
    # camera-space normals: z toward the viewer; the left of the picture faces left (x < 0)
    assert np.median(n[:, 2]) > 0.5
    left, right = xy[:, 0] < 0.25 * W, xy[:, 0] > 0.75 * W
    assert np.median(n[left, 0]) < -0.1 < 0.1 < np.median(n[right, 0])
    # the nose tip (landmark 30) is the closest inner landmark to the viewer
    _, lm3 = m.mean_shape()
    assert np.argmax(lm3[17:68, 2]) + 17 in (30, 31, 32, 33, 34, 35)
    # eyes above the nose above the mouth, in the model frame (Y up)
    assert lm3[36:48, 1].mean() > lm3[30, 1] > lm3[48:68, 1].mean()
    # the photometric-stereo renderings fit the real photos (a wrong light sign gives ~40+)
    assert m.meta["figures"]["photometric_stereo_mae_gray_levels"]["subsets_1_3"] < 20


def test_shb_mean_is_albedo_times_basis(small_model):
    m = small_model
    N = m.n_pixels
    # each exemplar's b = rho H(n) is in the span of the mean and components; check the mean exemplar
    A = m.exemplar_albedo
    nrm = m.normals.reconstruct(m.normals.project(m.normals.mean)).reshape(N, 3)
    assert np.allclose(nrm, m.normals.mean.reshape(N, 3))
    b_mean = m.shb.mean.reshape(N, 9)
    # band 0 is exact; the higher bands average rho * h_i(n_e) over exemplars, close to rho_mean h_i(n_mean)
    approx = A.mean(0)[:, None] * sh_basis(nrm / np.linalg.norm(nrm, axis=1, keepdims=True))
    assert np.corrcoef(b_mean[:, 1:].ravel(), approx[:, 1:].ravel())[0, 1] > 0.95


def test_build_is_deterministic(data_dir, small_model):
    again = build_model(data_dir / "CroppedYale", subjects=SUBJECTS, loso=False)
    for name in ("shape", "normals", "albedo", "shb"):
        np.testing.assert_array_equal(getattr(again, name).components, getattr(small_model, name).components)
    np.testing.assert_array_equal(again.mask, small_model.mask)


def test_save_load_round_trip(small_model, tmp_path):
    path = save_model(small_model, tmp_path / "m.npz")
    m = load_model(path)
    assert m.subjects == SUBJECTS and m.meta["format_version"] == 1
    np.testing.assert_allclose(m.shb.components, small_model.shb.components, atol=1e-6)
    np.testing.assert_array_equal(m.region_pairs, small_model.region_pairs)
    with pytest.raises(ModelError, match="exists"):
        save_model(small_model, path)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".tmp")]


def test_load_refuses_bad_files(tmp_path):
    with pytest.raises(ModelError, match="not found"):
        load_model(tmp_path / "missing.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip file")
    with pytest.raises(ModelError, match="not a readable"):
        load_model(bad)
    other = tmp_path / "other.npz"
    np.savez(other, a=np.zeros(3))
    with pytest.raises(ModelError, match="not a relight face model"):
        load_model(other)


def test_shipped_model_loads():
    path = shipped_model_path()
    assert path.is_file() and path.stat().st_size <= 25 * 1024 * 1024
    m = load_model()
    assert len(m.subjects) == 28 and m.shape.components.shape[0] == 27


def _copy_subject(src, dst, n=None):
    dst.mkdir(parents=True)
    files = sorted(src.glob("*.pgm"))
    for f in files[:n] if n else files:
        shutil.copy(f, dst / f.name)


def test_builder_bad_input(data_dir, tmp_path):
    yale = data_dir / "CroppedYale"
    with pytest.raises(ModelError, match="not found"):
        build_model(tmp_path / "nope")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ModelError, match="no subject folders"):
        build_model(empty)
    with pytest.raises(ModelError, match="subjects not found"):
        build_model(yale, subjects=["yaleB99"])
    root = tmp_path / "yale"
    _copy_subject(yale / "yaleB11", root / "yaleB11")
    _copy_subject(yale / "yaleB12", root / "yaleB12", n=5)        # too few photos
    (root / "yaleB13").mkdir()                                     # no photos at all
    (root / "yaleB11" / "yaleB11_P00A+000E+00.pgm.bad").write_bytes(b"garbage")
    # a photo of the wrong size and one that is not an image
    from PIL import Image
    Image.new("L", (50, 40), 128).save(root / "yaleB11" / "yaleB11_P00A+005E+10.pgm")
    (root / "yaleB11" / "yaleB11_P00A+010E+00.pgm").write_bytes(b"P5 not really")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with pytest.raises(ModelError, match="at least 2 usable subjects"):
            build_model(root)
    text = " | ".join(str(w.message) for w in caught)
    assert "yaleB12: only 5 usable" in text and "yaleB13: only 0 usable" in text
    assert "differs from the subject's 168x192" in text
    assert "yaleB11_P00A+010E+00.pgm" in text
