"""The GL rasterizer (relight_app.render.raster_gl) against the numpy reference and against pyrender.

The GL tests take the ``egl`` fixture (tests/conftest.py): without an EGL OpenGL context they skip with
one line naming the Debian packages; CI installs Mesa (.ci/run) and sets ``RELIGHT_REQUIRE_DISPLAY=1``,
under which a missing context is a failure.
"""

from __future__ import annotations

import multiprocessing
import os
import threading
from concurrent.futures import ProcessPoolExecutor

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")   # for pyrender (PyOpenGL), before it is imported

import numpy as np
import pytest

from relight_app.render import GLRasterizer, gl_available, load_shader, standalone_context
from relight_app.render import gl as gl_module
from solver.errors import RelightError
from solver.fit import Pose
from solver.raster import rasterize

#: A pixel centre this close to a triangle edge may fall on either side of it in GL (Mesa snaps
#: vertices to 1/256 px and applies the top-left fill rule; the reference includes every edge).
EDGE_PX = 1.0 / 256

# posed-model cases: (H, W, scale, pitch, yaw); the model is in cm, its face (jaw landmarks 0-16) 14.7 cm
# wide: scale 6.8 gives a face ~100 px wide, 41 ~600 px (the head around it fills the image)
CASES = [
    (333, 517, 6.8, 10.0, 0.0),
    (517, 333, 6.8, 0.0, 25.0),
    (333, 517, 6.8, 10.0, -25.0),
    (777, 701, 41.0, 10.0, 0.0),
    (777, 701, 41.0, 10.0, 25.0),
    (701, 777, 41.0, 0.0, -25.0),
]


@pytest.fixture(scope="module")
def mesh(shipped_model):
    """The model's render mesh (the ICT mesh split at its UV seams: face, head and neck, mouth, eyes, teeth;
    both the sides facing the camera and those facing away, so the depth test decides) on the mean shape,
    centred on its landmarks."""
    from solver.model.uv import vertex_normals

    model = shipped_model
    ict, rm = model.ict_mesh(), model.render_mesh()
    V = ict.neutral - ict.neutral[ict.landmarks].mean(axis=0)
    vertices = V[rm.vertex]
    # 5 attributes: texel (x, y) and the vertex normal, so attributes need two GL passes
    attributes = np.hstack([rm.texel, vertex_normals(V, ict.triangles)[rm.vertex]])
    return vertices, rm.triangles, attributes


@pytest.fixture(scope="module")
def gl(egl):
    return GLRasterizer()


def _posed(vertices, H, W, scale, pitch, yaw):
    pose = Pose(scale, pitch, yaw, 0.0, (W / 2 + 0.3, H / 2 - 0.2))
    return pose.project(vertices)


def _edge_distance(xy, triangles, t, px, py):
    """Distance (px) from pixel centres (px, py) to the nearest edge of triangles ``t``."""
    P = xy[triangles[t]]
    q = np.stack([px, py], axis=1).astype(np.float64)
    best = np.full(len(t), np.inf)
    for i in range(3):
        a, e = P[:, i], P[:, (i + 1) % 3] - P[:, i]
        s = np.clip(((q - a) * e).sum(1) / (e * e).sum(1), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(q - a - s[:, None] * e, axis=1))
    return best


def _attribute_gradient(xy, triangles, attributes, t):
    """(n, A) the length of each attribute's screen gradient (per pixel) on triangles ``t``."""
    P = xy[triangles[t]]
    A = np.asarray(attributes, dtype=np.float64)[triangles[t]]
    M = np.stack([P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]], axis=-1)
    dA = np.stack([A[:, 1] - A[:, 0], A[:, 2] - A[:, 0]], axis=1)
    return np.linalg.norm(np.einsum("nji,njk->nik", np.linalg.inv(M), dA), axis=1)


def _compare(ref, got, xy, depth, triangles, attributes=None):
    """Agreement figures of two Rasters of the same triangles.

    ``attr_err_px`` (with ``attributes``): the attribute error as a distance in the image, the error over
    the attribute's screen gradient on its triangle (less 4 float32 ulps of the value): how far from the
    pixel centre the point lies whose attributes were interpolated. The ICT mesh has tiny triangles
    (teeth, eyelids) whose attributes change by texels per pixel, and texel coordinates up to 700 (the
    UV tiles of the other parts), where an absolute bound would measure the mesh, not the rasterizer.
    """
    cov_r, cov_g = ref.coverage, got.coverage
    union = (cov_r | cov_g).sum()
    iou = (cov_r & cov_g).sum() / union if union else 1.0
    mismatch = cov_r != cov_g
    py, px = np.nonzero(mismatch)
    t = np.where(cov_r[mismatch], ref.triangle[mismatch], got.triangle[mismatch])
    d_mismatch = _edge_distance(xy, triangles, t, px, py).max() if t.size else 0.0
    both = cov_r & cov_g
    other = both & (ref.triangle != got.triangle)
    py, px = np.nonzero(other)
    # near an edge of either winner (a pixel centre within EDGE_PX of one triangle's edge may fall in it)
    d_other = np.minimum(_edge_distance(xy, triangles, ref.triangle[other], px, py),
                         _edge_distance(xy, triangles, got.triangle[other], px, py)).max() if py.size else 0.0
    same = both & (ref.triangle == got.triangle)
    span = max(float(depth.max() - depth.min()), float(np.abs(depth).max()), 1e-12)
    extra = {}
    if attributes is not None and same.any():
        err = np.abs(ref.attributes[same].astype(np.float64) - got.attributes[same])
        f32 = 4.0 * np.spacing(np.abs(ref.attributes[same])).astype(np.float64)
        grad = _attribute_gradient(xy, triangles, attributes, ref.triangle[same])
        extra["attr_err_px"] = float((np.maximum(err - f32, 0.0) / np.maximum(grad, 1e-12)).max())
    return {**extra,
        "iou": iou, "mismatch": int(mismatch.sum()), "covered": int(cov_r.sum()),
        "mismatch_edge_px": d_mismatch, "other_triangle": int(other.sum()), "other_edge_px": d_other,
        "attr_err": float(np.abs(ref.attributes[same] - got.attributes[same]).max(initial=0.0)),
        "depth_err_rel": float(np.abs(ref.depth[same] - got.depth[same]).max()) / span if same.any() else 0.0,
    }


def _check_raster_types(r, H, W, A):
    assert r.coverage.shape == (H, W) and r.coverage.dtype == bool
    assert r.depth.shape == (H, W) and r.depth.dtype == np.float32
    assert r.attributes.shape == (H, W, A) and r.attributes.dtype == np.float32
    assert r.triangle.shape == (H, W) and r.triangle.dtype == np.int32
    assert np.all(np.isneginf(r.depth[~r.coverage]))
    assert np.all(r.attributes[~r.coverage] == 0)
    assert np.all(r.triangle[~r.coverage] == -1) and np.all(r.triangle[r.coverage] >= 0)


# ---------------------------------------------------------------------------------------- context

def test_egl_context_is_available(egl):
    assert gl_available(), "no EGL OpenGL context (CI installs Mesa: libegl1 libegl-mesa0 libgl1-mesa-dri)"
    ctx = standalone_context()
    assert ctx.version_code >= 330
    assert standalone_context() is ctx              # cached per thread


def test_shaders_load_from_package():
    for name in ("raster.vert", "raster.frag"):
        assert load_shader(name).startswith("#version 330")
    with pytest.raises(RelightError, match="no_such.frag"):
        load_shader("no_such.frag")


def test_context_failure_is_one_line_relight_error(monkeypatch):
    import moderngl

    def fail(**kwargs):
        raise Exception("eglInitialize failed\n0x3001")
    monkeypatch.setattr(moderngl, "create_standalone_context", fail)
    caught = []

    def worker():                                   # a fresh thread has no cached context
        try:
            gl_module.standalone_context()
        except Exception as exc:                    # noqa: BLE001 - the type is what is checked
            caught.append(exc)
    th = threading.Thread(target=worker)
    th.start()
    th.join()
    assert len(caught) == 1 and isinstance(caught[0], RelightError)
    msg = str(caught[0])
    assert "\n" not in msg and "EGL" in msg and "eglInitialize failed 0x3001" in msg


# ---------------------------------------------------------------------------------------- vs numpy

@pytest.mark.slow
@pytest.mark.parametrize("H,W,scale,pitch,yaw", CASES)
def test_matches_numpy_reference_on_posed_model(mesh, gl, H, W, scale, pitch, yaw):
    vertices, triangles, attributes = mesh
    xy, depth = _posed(vertices, H, W, scale, pitch, yaw)
    ref = rasterize(xy, depth, triangles, (H, W), attributes)
    got = gl(xy, depth, triangles, (H, W), attributes)
    _check_raster_types(got, H, W, attributes.shape[1])
    f = _compare(ref, got, xy, depth, triangles, attributes)
    assert ref.coverage.sum() > 0.02 * H * W
    assert f["iou"] >= 0.995, f
    assert f["mismatch"] <= 0.005 * f["covered"], f
    assert f["mismatch_edge_px"] <= EDGE_PX, f       # coverage differs only on edges ...
    assert f["other_edge_px"] <= EDGE_PX, f          # ... and so does the winning triangle
    # texel coordinates and normals interpolated at the pixel centre: measured within 0.18 EDGE_PX
    # (the 2D model's test asked an absolute 1e-3 texel; here texels reach 700 and change by several per
    # pixel on the teeth, so a bound in texels measures the mesh, not the rasterizer)
    assert f["attr_err_px"] <= EDGE_PX, f
    assert f["depth_err_rel"] <= 1e-4, f


def test_matches_numpy_without_attributes(mesh, gl):
    vertices, triangles, _ = mesh
    xy, depth = _posed(vertices, 201, 187, 11.0, 5.0, 10.0)
    ref = rasterize(xy, depth, triangles, (201, 187))
    got = gl(xy, depth, triangles, (201, 187))
    _check_raster_types(got, 201, 187, 0)
    f = _compare(ref, got, xy, depth, triangles)
    assert f["iou"] >= 0.995 and f["mismatch_edge_px"] <= EDGE_PX and f["depth_err_rel"] <= 1e-4, f


def test_depth_test_keeps_largest_depth_whatever_the_order(gl):
    # two overlapping triangles, the nearer (larger depth) first and then last in the list
    xy = np.array([[2.2, 1.7], [28.3, 4.1], [9.6, 25.2]] * 2) + np.repeat([[0, 0], [3.1, 2.3]], 3, 0)
    depth = np.array([5.0, 5.0, 5.0, 1.0, 2.0, 3.0])
    for tris in ([[0, 1, 2], [3, 4, 5]], [[3, 4, 5], [0, 1, 2]]):
        tris = np.array(tris)
        ref = rasterize(xy, depth, tris, (30, 33), xy)
        got = gl(xy, depth, tris, (30, 33), xy)
        f = _compare(ref, got, xy, depth, tris)
        assert f["mismatch_edge_px"] <= EDGE_PX and f["other_edge_px"] <= EDGE_PX, f
        near = int(np.nonzero(tris[:, 0] == 0)[0][0])
        assert np.all(got.depth[got.triangle == near] == 5.0)
        assert (got.triangle == near).sum() > 100


def test_many_attributes_take_several_passes(gl):
    rng = np.random.default_rng(3)
    xy = rng.uniform(-8, 48, (40, 2))
    depth = rng.uniform(-3, 7, 40)
    tris = rng.integers(0, 40, (30, 3))
    attributes = rng.normal(size=(40, 11))           # 3 passes of 4
    ref = rasterize(xy, depth, tris, (37, 41), attributes)
    got = gl(xy, depth, tris, (37, 41), attributes)
    _check_raster_types(got, 37, 41, 11)
    f = _compare(ref, got, xy, depth, tris)
    assert f["mismatch_edge_px"] <= EDGE_PX and f["other_edge_px"] <= EDGE_PX, f
    assert f["attr_err"] <= 1e-4 and f["depth_err_rel"] <= 1e-5, f


# ---------------------------------------------------------------------------------------- tiling

@pytest.mark.slow
def test_tiled_rendering_matches_untiled(mesh, gl):
    vertices, triangles, attributes = mesh
    H, W = 777, 701
    xy, depth = _posed(vertices, H, W, 41.0, 10.0, 25.0)
    tiled = GLRasterizer(max_tile=128)
    assert tiled.max_tile == 128
    whole = gl(xy, depth, triangles, (H, W), attributes)
    parts = tiled(xy, depth, triangles, (H, W), attributes)
    _check_raster_types(parts, H, W, attributes.shape[1])
    f = _compare(whole, parts, xy, depth, triangles, attributes)
    assert f["iou"] >= 0.9999 and f["mismatch_edge_px"] <= EDGE_PX and f["other_edge_px"] <= EDGE_PX, f
    assert f["attr_err_px"] <= EDGE_PX and f["depth_err_rel"] <= 1e-4, f
    # and directly against the reference, with tiles cutting through large triangles
    ref = rasterize(xy, depth, triangles, (H, W), attributes)
    f = _compare(ref, parts, xy, depth, triangles, attributes)
    assert f["iou"] >= 0.995 and f["mismatch_edge_px"] <= EDGE_PX and f["attr_err_px"] <= EDGE_PX, f


def test_tiles_cut_large_triangles_correctly(egl):
    xy = np.array([[-30.5, -20.25], [90.75, 10.5], [20.3, 100.1], [65.2, 2.4]])
    depth = np.array([1.0, 5.0, 3.0, -2.0])
    tris = np.array([[0, 1, 2], [1, 3, 2]])
    ref = rasterize(xy, depth, tris, (77, 70), xy)
    for tile in (7, 16):
        got = GLRasterizer(max_tile=tile)(xy, depth, tris, (77, 70), xy)
        f = _compare(ref, got, xy, depth, tris)
        assert f["mismatch_edge_px"] <= EDGE_PX and f["other_edge_px"] <= EDGE_PX, f
        assert f["attr_err"] <= 1e-4 and f["depth_err_rel"] <= 1e-5, f


# ---------------------------------------------------------------------------------------- pyrender

def _pyrender_depth(xy, depth, triangles, H, W):
    """Depth toward the viewer rendered by pyrender (EGL) with an orthographic camera on the photo grid.

    Camera space: x = photo x, y = -photo y, z = depth. The camera looks down -z from z_cam; its view
    is W x H units centred so that pixel (i, j)'s centre sees the point (j, -i).
    """
    import pyrender
    import trimesh

    span = float(depth.max() - depth.min()) + 1.0
    z_cam = float(depth.max()) + span
    n, f = 0.5 * span, 2.5 * span
    verts = np.column_stack([xy[:, 0], -xy[:, 1], depth])
    tm = trimesh.Trimesh(vertices=verts, faces=triangles, process=False)
    scene = pyrender.Scene()
    scene.add(pyrender.Mesh.from_trimesh(tm, smooth=False))
    camera = pyrender.OrthographicCamera(xmag=W / 2, ymag=H / 2, znear=n, zfar=f)
    pose = np.eye(4)
    pose[:3, 3] = [(W - 1) / 2, -(H - 1) / 2, z_cam]
    scene.add(camera, pose=pose)
    renderer = pyrender.OffscreenRenderer(W, H)
    try:
        raw = renderer.render(scene, flags=pyrender.RenderFlags.DEPTH_ONLY
                              | pyrender.RenderFlags.SKIP_CULL_FACES).astype(np.float64)
    finally:
        renderer.delete()
    covered = raw > 0
    # pyrender 0.1.45 "linearizes" every depth buffer with the perspective formula
    # d = 2 n f / (f + n - z_ndc (f - n)), also for an OrthographicCamera, whose z_ndc is linear in the
    # distance s: z_ndc = (2 s - f - n) / (f - n). Undoing one and applying the other: s = f + n - n f / d.
    dist = np.where(covered, f + n - n * f / np.where(covered, raw, 1.0), np.nan)
    return covered, z_cam - dist


@pytest.fixture(scope="module")
def pyrender_process():
    # pyrender runs in a process of its own: OffscreenRenderer.delete() calls eglTerminate on the EGL
    # display of the device, the same display glcontext uses, which kills this process's GL context.
    with ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn")) as pool:
        yield pool


#: pyrender draws into a 4x multisampled framebuffer and resolves its depth by keeping one sample per
#: pixel, which lies off the pixel centre: in the standard 4x pattern at (+-1/8, +-3/8) or (+-3/8, +-1/8)
#: px from it (Mesa's sample 0 is (-1/8, -3/8) in window coordinates, y up).
MSAA4_OFFSETS = [(sx * a, sy * b) for a, b in ((0.125, 0.375), (0.375, 0.125)) for sx in (1, -1) for sy in (1, -1)]


@pytest.mark.slow
@pytest.mark.parametrize("H,W,scale,pitch,yaw", [CASES[1], CASES[4]])
def test_depth_matches_pyrender(mesh, gl, pyrender_process, H, W, scale, pitch, yaw):
    vertices, triangles, _ = mesh
    xy, depth = _posed(vertices, H, W, scale, pitch, yaw)
    cov_p, depth_p = pyrender_process.submit(_pyrender_depth, xy, depth, triangles, H, W).result(timeout=120)
    rng = float(depth.max() - depth.min())

    def agreement(got):
        both = got.coverage & cov_p
        iou = both.sum() / (got.coverage | cov_p).sum()
        return iou, float(np.abs(got.depth[both] - depth_p[both]).mean())

    # at the pixel centres: the sample offset and the multisampled edges bound the agreement
    iou, mean_err = agreement(gl(xy, depth, triangles, (H, W)))
    assert iou >= 0.98, iou
    assert mean_err < 0.005 * rng, (mean_err, rng)
    # at pyrender's own sample position the two must agree to its depth buffer's precision; this is
    # what pins the pixel grid (half a pixel off would show here, not above). A sample at window
    # offset (dx, dy) sees the photo point (x + dx, y - dy), which the GL rasterizer puts at the
    # pixel centre when the vertices are moved by (-dx, +dy).
    (iou_s, err_s), offset = max(((agreement(gl(xy + [-dx, dy], depth, triangles, (H, W))), (dx, dy))
                                  for dx, dy in MSAA4_OFFSETS), key=lambda r: (r[0][0], -r[0][1]))
    assert iou_s >= 0.999 and err_s < 1e-4 * rng, (offset, iou_s, err_s, rng)


# ---------------------------------------------------------------------------------------- degenerate

def test_no_triangles(gl):
    xy = np.array([[1.0, 2.0], [3.0, 4.0], [0.0, 5.0]])
    got = gl(xy, np.zeros(3), np.zeros((0, 3), dtype=np.int64), (5, 7), xy)
    _check_raster_types(got, 5, 7, 2)
    assert not got.coverage.any()
    got = gl(np.zeros((0, 2)), np.zeros(0), np.zeros((0, 3), dtype=np.int64), (4, 3))
    _check_raster_types(got, 4, 3, 0)
    assert not got.coverage.any()


def test_triangle_outside_the_image(gl):
    xy = np.array([[-20.0, -5.0], [-3.0, -5.0], [-10.0, 40.0], [30.0, 50.0], [60.0, 50.0], [40.0, 80.0]])
    tris = np.array([[0, 1, 2], [3, 4, 5]])
    ref = rasterize(xy, np.arange(6.0), tris, (20, 25), xy)
    got = gl(xy, np.arange(6.0), tris, (20, 25), xy)
    assert not ref.coverage.any()
    _check_raster_types(got, 20, 25, 2)
    assert not got.coverage.any()


def test_one_pixel_image(gl):
    xy = np.array([[-0.6, -0.4], [1.3, -0.5], [0.2, 1.4]])
    attrs = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.5]])
    depth = np.array([0.5, 1.5, 2.5])
    ref = rasterize(xy, depth, np.array([[0, 1, 2]]), (1, 1), attrs)
    got = gl(xy, depth, np.array([[0, 1, 2]]), (1, 1), attrs)
    _check_raster_types(got, 1, 1, 3)
    assert ref.coverage[0, 0] and got.coverage[0, 0] and got.triangle[0, 0] == 0
    np.testing.assert_allclose(got.attributes, ref.attributes, atol=1e-5)
    np.testing.assert_allclose(got.depth, ref.depth, atol=1e-5)
    # a triangle that misses the only pixel centre
    miss = gl(xy + [5.0, 0.0], depth, np.array([[0, 1, 2]]), (1, 1), attrs)
    assert not miss.coverage.any() and miss.triangle[0, 0] == -1


def test_non_finite_vertices_cover_nothing(gl):
    xy = np.array([[0.0, 0.0], [20.0, 0.0], [0.0, 20.0], [np.nan, 5.0]])
    tris = np.array([[0, 1, 2], [1, 3, 2]])
    with np.errstate(invalid="ignore"):             # the reference computes with the NaN
        ref = rasterize(xy, np.zeros(4), tris, (21, 21))
    got = gl(xy, np.zeros(4), tris, (21, 21))
    assert set(np.unique(got.triangle)) == {-1, 0}
    assert _compare(ref, got, xy, np.zeros(4), tris)["mismatch_edge_px"] <= EDGE_PX


def test_bad_input_is_rejected(gl):
    xy = np.zeros((3, 2))
    with pytest.raises(ValueError, match="indices"):
        gl(xy, np.zeros(3), np.array([[0, 1, 3]]), (4, 4))
    with pytest.raises(ValueError, match="depth"):
        gl(xy, np.zeros(2), np.array([[0, 1, 2]]), (4, 4))
    with pytest.raises(ValueError, match="attributes"):
        gl(xy, np.zeros(3), np.array([[0, 1, 2]]), (4, 4), np.zeros((2, 1)))


@pytest.mark.slow
@pytest.mark.parametrize("shape,angles", [((420, 380), (5.0, 20.0, 0.0)), ((1100, 900), (-5.0, -35.0, 8.0))])
def test_face_region_through_the_gl_rasterizer(shipped_model, gl, shape, angles):
    """solver.decompose.face_region (the rasterize stage) with rasterizer=GLRasterizer gives the numpy
    reference's region: coverage, parts, skin, texel coordinates and mesh normals, on an open-mouthed face
    of another identity."""
    from solver.decompose import face_region
    from solver.synthetic import default_pose

    model = shipped_model
    mesh = model.ict_mesh()
    expression = np.zeros(len(mesh.expression_names))
    expression[mesh.expression_names.index("jawOpen")] = 0.5
    V = mesh.vertices(np.random.default_rng(0).normal(size=20) * 0.5, expression)
    pitch, yaw, roll = angles
    pose = default_pose(model, shape, pitch=pitch, yaw=yaw, roll=roll)
    ref = face_region(model, pose, V, shape)
    got = face_region(model, pose, V, shape, rasterizer=gl)
    # measured: 3 and 0 pixels of 72,431 and 414,353 differ in coverage; on the pixels both cover the
    # texel coordinates agree to 1.5e-4 texel (99.9th percentile; 0.02 at most, on the teeth's tiny
    # triangles), the normals to 0.003, the skin (nearest-texel labels) but on 1 pixel
    assert (ref.coverage != got.coverage).sum() <= 1e-3 * ref.coverage.sum()
    both = np.intersect1d(ref.face_index, got.face_index)
    i, j = np.searchsorted(ref.face_index, both), np.searchsorted(got.face_index, both)
    assert both.size > 0.99 * ref.face_index.size
    np.testing.assert_array_equal(ref.on_face[i], got.on_face[j])
    assert (ref.skin[i] == got.skin[j]).mean() > 0.9999
    uv_err = np.abs(ref.uv[i] - got.uv[j]).max(axis=1)
    assert np.percentile(uv_err, 99.9) < 0.01 and uv_err.max() < 0.1
    assert np.abs(ref.mesh_normals[i] - got.mesh_normals[j]).max() < 0.01
    np.testing.assert_array_equal(ref.mask, ref.coverage.astype(np.float32))


@pytest.mark.slow
def test_decompose_with_gl_rasterizer_matches_numpy(data_dir, egl):
    """The whole fit through the GL rasterizer gives the numpy reference's result."""
    import solver
    from relight_app.render.raster_gl import GLRasterizer

    path = data_dir / "portraits" / "ffhq_00040.png"
    ref = solver.decompose(path)
    gl = solver.decompose(path, rasterizer=GLRasterizer(), landmarks=ref.landmarks)
    assert (gl.coverage != ref.coverage).mean() < 1e-4
    np.testing.assert_allclose(gl.raw_lighting, ref.raw_lighting, rtol=1e-3, atol=1e-4)
    L = solver.lighting_from_direction([0.5, 0.2, 0.8])
    # the relit photos agree wherever the coverage does; the mask is the hard coverage (relit to its edge,
    # the halo beyond), so a pixel next to the face's edge, covered by one rasterizer and not the other, can
    # be relit by the face's formula in one photo and by the halo in the other (measured in the default
    # hybrid mode: two such pixels 1-3.8 / 255 apart; everywhere else under 0.01 / 255; in eq22 all under
    # 0.13 / 255)
    agree = gl.coverage == ref.coverage
    diff = np.abs(solver.relight(gl, L) - solver.relight(ref, L))[agree].max(axis=-1)
    assert diff.max() < 5 / 255 and (diff > 1 / 255).sum() <= 5
    assert np.abs(solver.relight(gl, L, mode="eq22") - solver.relight(ref, L, mode="eq22"))[agree].max() < 1 / 255
