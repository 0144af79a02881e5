"""The landmark fit (solver.fit.fit_face): pose + identity + expression of the ICT model from 68
landmarks, on synthetic renders of the model with known parameters (solver.fit.rendered_landmarks)."""

from __future__ import annotations

import numpy as np
import pytest

from solver.errors import ModelError, RelightError
from solver.fit import Pose, fit_face, rendered_landmarks
from solver.model.ict import load_ict


@pytest.fixture(scope="module")
def mesh(data_dir):
    return load_ict(data_dir / "ict-facekit")


def _face(mesh, yaw, seed=0):
    """Known parameters: identity ~ N(0, 0.5), jawOpen 0.6, smile 0.5 (both sides), a head turn ``yaw``."""
    rng = np.random.default_rng(seed)
    names = list(mesh.expression_names)
    e = np.zeros(len(names))
    e[names.index("jawOpen")] = 0.6
    e[names.index("mouthSmile_L")] = e[names.index("mouthSmile_R")] = 0.5
    w = rng.normal(0.0, 0.5, mesh.identity.shape[0])
    pose = Pose(11.0, 4.0, float(yaw), -3.0, (320.0, 300.0))
    return pose, w, e, rendered_landmarks(mesh, pose, w, e)


@pytest.mark.slow
@pytest.mark.parametrize("yaw", [0.0, 30.0, -30.0])
def test_fit_recovers_jaw_open_and_head_turn(mesh, yaw):
    pose, w, e, obs = _face(mesh, yaw)
    fit = fit_face(obs, mesh)
    got = fit.expression_weights(mesh)
    assert abs(got["jawOpen"] - 0.6) < 0.15
    assert abs(fit.pose.yaw - yaw) < 3.0
    assert abs(fit.pose.pitch - pose.pitch) < 4.0 and abs(fit.pose.roll - pose.roll) < 2.0
    assert fit.info["rms_px"] < 0.5
    assert fit.expression.shape == (53,) and np.all((fit.expression >= 0) & (fit.expression <= 1))
    assert fit.identity.shape == (40,) and fit.residual_px.shape == (68,) and fit.vertices.shape == (68,)
    # the reported residuals are those of the reported fit
    proj, _ = fit.pose.project(fit.landmark_points(mesh))
    assert np.allclose(np.linalg.norm(proj - obs, axis=1), fit.residual_px)


def test_contour_step_fits_a_turned_jaw_line_better(mesh):
    pose, w, e, obs = _face(mesh, 35.0, seed=1)
    fixed, _ = pose.project(mesh.vertices(w, e)[mesh.landmarks])
    far = np.arange(9, 17)
    assert np.abs(obs[far] - fixed[far]).max() > 5.0          # the far side's jaw landmarks are on the outline
    with_contour = fit_face(obs, mesh)
    without = fit_face(obs, mesh, contour=False)
    jaw = np.r_[0:8, 9:17]
    rms = lambda f: float(np.sqrt(np.mean(f.residual_px[jaw] ** 2)))   # noqa: E731
    assert rms(with_contour) < 0.5 * rms(without)
    assert abs(with_contour.pose.yaw - 35.0) < abs(without.pose.yaw - 35.0) + 0.5
    assert abs(with_contour.pose.yaw - 35.0) < 3.0
    # the far side's jaw landmarks moved off their fixed vertices; the chin stays on its own
    assert np.any(with_contour.vertices[far] != mesh.landmarks[far])
    assert with_contour.vertices[8] == mesh.landmarks[8]


def test_fit_survives_noise_and_outliers(mesh):
    pose, w, e, obs = _face(mesh, 20.0, seed=2)
    rng = np.random.default_rng(3)
    noisy = obs + rng.normal(0.0, 2.0, obs.shape)
    calm = fit_face(noisy, mesh)                 # 2 px noise alone: yaw within a few degrees (16.8 here)
    bad = rng.choice(np.arange(17, 68), 5, replace=False)
    noisy[bad] += rng.choice([-1.0, 1.0], (5, 2)) * rng.uniform(25.0, 40.0, (5, 2))
    fit = fit_face(noisy, mesh)
    assert abs(fit.expression_weights(mesh)["jawOpen"] - 0.6) < 0.2
    assert abs(fit.pose.yaw - 20.0) < 5.0 and abs(calm.pose.yaw - 20.0) < 5.0
    # the outliers hardly move the pose (measured 1.1 deg here, under 1 deg for seeds 3-6)
    assert abs(fit.pose.yaw - calm.pose.yaw) < 1.5
    good = np.setdiff1d(np.arange(68), bad)
    assert np.sqrt(np.mean(fit.residual_px[good] ** 2)) < 4.0            # noise level, not pulled
    assert fit.residual_px[bad].min() > 15.0                             # the outliers stay outliers


def test_fit_options(mesh):
    _, _, _, obs = _face(mesh, 10.0)
    fit = fit_face(obs, mesh, n_identity=10, expressions=["jawOpen", 45, "mouthSmile_R"])
    assert fit.identity.shape == (10,)
    assert fit.info["expressions"] == ["jawOpen", "mouthSmile_L", "mouthSmile_R"]
    assert np.count_nonzero(fit.expression) <= 3
    with pytest.raises(ValueError, match="unknown expression"):
        fit_face(obs, mesh, expressions=["grin"])


def test_degenerate_landmarks_raise(mesh):
    with pytest.raises(RelightError):
        fit_face(np.zeros((10, 2)), mesh)
    with pytest.raises(RelightError):
        fit_face(np.zeros((68, 2)), mesh)
    line = np.stack([np.arange(68.0), 2.0 * np.arange(68.0)], axis=1)
    with pytest.raises(RelightError, match="degenerate"):
        fit_face(line, mesh)
    nan = np.ones((68, 2))
    nan[3] = np.nan
    with pytest.raises(RelightError):
        fit_face(nan, mesh)


def test_missing_ict_folder_is_a_one_line_model_error(tmp_path):
    with pytest.raises(ModelError) as info:
        load_ict(tmp_path / "nowhere")
    assert "\n" not in str(info.value) and "ICT-FaceKit folder not found" in str(info.value)
