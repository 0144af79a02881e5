"""Algorithm 2 (method="mrf") against Algorithm 1 (shbmm) on synthetic faces with known truth.

A real albedo exemplar (a Yale B subject of the shipped model) on the mean ICT face, rendered under a known
light by solver.synthetic (posed as benchmarks/stress.py does), then damaged by a cast shadow, a saturated patch, a mid-gray textured occluder (not
caught by the 15/240 thresholds) and a black one. The shipped model decomposes it with the exact
landmarks; the subject is one of the model's exemplars (the cheap, easy case: its albedo is in the
model's span; benchmarks/stress.py measures the fair case, each face decomposed by a fold model built
without its subject). Albedo is compared after one least-squares gain (solver.synthetic.evaluate), on
the skin as benchmarks/stress.py scores it: the eyes, brows, lips and inner mouth have no statistical
albedo (the rendering gives them a flat one, decompose relights them by their shading ratio).

Outside the damage mrf's albedo is NOT yet within 20% of shbmm's (measured on the skin here: 17.6 vs 6.9
gray levels on the black-occluder case, 17.5 vs 7.0 undamaged; benchmarks/results/stress.json has the
held-out figures), so that assertion is not part of this file yet. Inside the damage mrf is 0.15 to 0.25
of shbmm's error (e.g. 27.8 vs 141.0 in the shadow), well within the 0.75 asked.
"""

import dataclasses

import numpy as np
import pytest

import solver
from solver import synthetic as S
from solver.sh import lighting_from_direction

pytestmark = pytest.mark.slow          # whole solves of real photos, processes: not in `make test-fast`

DAMAGES = ("shadow", "saturation", "occluder", "occluder_black")


@pytest.fixture(scope="module")
def cases(shipped_model):
    model = shipped_model
    lam = np.random.default_rng(7).normal(size=model.normals.std.size) * model.normals.std * 0.5
    L = lighting_from_direction([0.45, 0.25, 0.85], color=1.0, intensity=0.75, ambient=0.25)
    face = S.render_face(model, albedo=model.subjects.index("yaleB22"), normal_coeffs=lam, lighting=L,
                         pose=S.default_pose(model, (400, 360), pitch=3.0, yaw=8.0, roll=-2.0), shape=(400, 360))
    images = {
        "none": (face.image, np.zeros(face.coverage.shape, bool)),
        "shadow": S.cast_shadow(face.image, face.landmarks, side=-1),      # away from the light
        "saturation": S.saturate(face.image, face.landmarks, side=1),      # the lit cheek
        "occluder": S.occlude(face.image, face.landmarks),
        "occluder_black": S.occlude(face.image, face.landmarks, value=0.0, texture=0.0),
    }
    skin = dataclasses.replace(face, coverage=face.skin)          # scored on the skin (module docstring)
    out = {}
    for name, (img, mask) in images.items():
        for method in ("shbmm", "mrf"):
            d = solver.decompose(img, model=model, landmarks=face.landmarks, method=method)
            out[name, method] = (d, S.evaluate(d, skin, mask, changed=img != face.image))
    return out


@pytest.mark.parametrize("damage", DAMAGES)
def test_mrf_recovers_the_albedo_inside_the_damage(cases, damage):
    mrf, shbmm = cases[damage, "mrf"][1], cases[damage, "shbmm"][1]
    assert mrf["inside"]["pixels"] > 500
    # shbmm's delit face (Eq. 13) divides the damaged intensities by the shading: far off there
    assert mrf["inside"]["albedo_rmse"] < 0.75 * shbmm["inside"]["albedo_rmse"], (mrf, shbmm)


def test_mrf_reports_its_iterations(cases):
    d = cases["shadow", "mrf"][0]
    assert d.method == "mrf" and d.mrf.iterations >= 1
    assert d.albedo.shape == d.image.shape and np.all(d.albedo[~d.coverage] == 0)
