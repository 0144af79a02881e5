"""``Decomposition.albedo`` is an image in [0, 1] (issue 13), and relit pixels do not depend on that clipping.

On ffhq_00104.png the white-balanced reflectance reaches 20 (mrf: the non-skin parts' ``I / E(n; l)``;
shbmm: Eq. 13's division by a small shading). ``albedo`` (delight, ``--save-maps``, the app's albedo view) is
it clipped to [0, 1]; ``reflectance`` keeps it unclipped for Eq. 22 (the renderer maps), so ``solver.relight``
and the renderers give the same pixels as with the unclipped albedo.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import solver
from relight_app.render.renderer import render_image
from solver.presets import match_exposure, preset_lighting
from solver.relight import prepare

pytestmark = pytest.mark.slow          # whole solves of real photos, processes: not in `make test-fast`


@pytest.fixture(scope="module", params=["mrf", "shbmm"])
def solved(request, portraits_dir):
    return solver.decompose(portraits_dir / "ffhq_00104.png", method=request.param)


def test_albedo_is_in_0_1(solved):
    d = solved
    assert d.albedo.dtype == np.float32 and d.albedo.shape == d.image.shape
    assert np.all(np.isfinite(d.albedo))
    assert d.albedo.min() >= 0.0 and d.albedo.max() <= 1.0
    # what it was clipped from: the unclipped reflectance leaves [0, 1] on this photo (up to ~20 measured)
    assert d.reflectance is not None and d.reflectance.max() > 1.5
    np.testing.assert_array_equal(d.albedo, np.clip(d.reflectance, 0.0, 1.0))
    delit = solver.delight(d)
    assert delit.min() >= 0.0 and delit.max() <= 1.0


def test_relit_pixels_do_not_depend_on_the_clipping(solved):
    """solver.relight and the numpy renderer give bit for bit the pixels of the same decomposition whose albedo
    is the unclipped reflectance (what it was before the clipping)."""
    d = solved
    unclipped = dataclasses.replace(d, recovered=dataclasses.replace(d.recovered, albedo=d.reflectance, reflectance=None))
    modes = ("hybrid", "eq22") if d.method == "mrf" else ("ratio",)
    L = match_exposure(d, preset_lighting("rembrandt-left"))
    for mode in modes:
        np.testing.assert_array_equal(solver.relight(d, L, mode=mode), solver.relight(unclipped, L, mode=mode))
        maps, ref = prepare(d, mode), prepare(unclipped, mode)
        np.testing.assert_array_equal(maps.albedo, ref.albedo)           # Eq. 22's albedo: unclipped
        a = render_image(maps, L, renderer="numpy", mode=maps.mode)
        b = render_image(ref, L, renderer="numpy", mode=ref.mode)
        np.testing.assert_array_equal(a, b)
        view = render_image(maps, L, renderer="numpy", mode=maps.mode, view="albedo")
        assert view.max() <= 1.0                                           # the albedo view: in [0, 1]
