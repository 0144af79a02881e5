"""The person's matte and geometry beyond the face (solver.person)."""

import numpy as np
import pytest

from solver import person
from solver import synthetic as S

SHAPE = (300, 260)
BACKGROUND = np.array([0.20, 0.35, 0.70])         # a flat blue backdrop, far from skin and hair colours
HAIR = np.array([0.30, 0.20, 0.12])


@pytest.fixture(scope="module")
def scene(shipped_model):
    """A rendered face, the rest of the posed head and neck painted in a hair colour (shaded by its own
    normals), on a flat backdrop."""
    model = shipped_model
    pose = S.default_pose(model, SHAPE, face_fraction=0.4)
    light = np.zeros((9, 3))
    light[0] = 2.6
    light[1] = 1.2
    face = S.render_face(model, lighting=light, pose=pose, shape=SHAPE, background=BACKGROUND)
    verts = model.ict_mesh().vertices(face.identity, face.expression)
    head = person.head_region(model, pose, verts, SHAPE)
    img = np.broadcast_to(BACKGROUND, SHAPE + (3,)).copy()
    shade = np.clip(0.6 + 0.4 * head.normals[..., 2:3], 0, 1)
    img[head.coverage] = (HAIR * shade)[head.coverage]
    img[face.coverage] = face.image[face.coverage]
    return face, head, np.clip(img, 0, 1).astype(np.float32)


def test_head_region_reaches_beyond_the_face(scene):
    face, head, _ = scene
    assert (head.coverage[face.coverage]).mean() > 0.99          # the face's pixels are the mesh's too
    assert head.head.sum() > 0.3 * face.coverage.sum()           # scalp, ears and neck beyond the face
    assert not (head.head & face.coverage).any()
    n = head.normals[head.coverage]
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-4)
    assert (head.normals[~head.coverage] == 0).all()


def test_head_region_at_a_smaller_scale(shipped_model, scene):
    face, head, _ = scene
    verts = shipped_model.ict_mesh().vertices(face.identity, face.expression)
    small = person.head_region(shipped_model, face.pose, verts, SHAPE, scale=0.5)
    assert small.coverage.shape == (150, 130)
    big = head.coverage.reshape(150, 2, 130, 2).mean(axis=(1, 3)) > 0.5
    assert (small.coverage == big).mean() > 0.97


def test_matte_holds_the_person_and_leaves_the_backdrop(scene):
    face, head, img = scene
    alpha = person.person_matte(img, face.coverage, head.coverage)
    assert alpha.shape == SHAPE and alpha.dtype == np.float32
    assert alpha.min() >= 0 and alpha.max() <= 1
    assert (alpha[face.coverage] == 1).all()
    assert (alpha[head.coverage] > 0.5).mean() > 0.97
    # the backdrop away from the head (the torso prior below it included) is background
    from scipy import ndimage

    far = ndimage.distance_transform_edt(~head.coverage) > 8
    assert (alpha[far] < 0.5).mean() > 0.97


def test_a_segmentation_keeps_a_background_of_the_person_colours_out_of_the_matte(scene):
    """A patch of the backdrop below the head painted in the hair's colour (where a torso would be): GrabCut
    alone takes it in with the hair; a learned person mask that calls it background keeps it out, and the
    person stays in."""
    face, head, img = scene
    from scipy import ndimage

    rows, cols = np.nonzero(head.coverage)
    bottom, centre = rows.max(), (cols.min() + cols.max()) // 2
    patch = np.zeros(SHAPE, bool)
    patch[bottom - 10:bottom + 30, centre - 40:centre + 40] = True
    patch &= ~ndimage.binary_dilation(head.coverage, iterations=3)
    leaky = img.copy()
    leaky[patch] = HAIR * 0.8
    plain = person.person_matte(leaky, face.coverage, head.coverage)
    assert (plain[patch] > 0.5).mean() > 0.5                          # the colours alone: a leak
    seg = np.where(patch, 0.0, 1.0).astype(np.float32)                 # the segmenter: the patch is background
    fused = person.person_matte(leaky, face.coverage, head.coverage, segmentation=seg)
    assert (fused[patch] < 0.5).mean() > 0.95
    assert (fused[face.coverage] == 1).all() and (fused[head.coverage] > 0.5).mean() > 0.97
    # a segmentation that misses the face missed the person: it is not trusted
    blind = person.person_matte(leaky, face.coverage, head.coverage, segmentation=np.zeros(SHAPE, np.float32))
    np.testing.assert_array_equal(blind, plain)


def test_selfie_segmentation_finds_the_person_of_a_portrait(obama_photo):
    from solver.io import read_image
    from solver.segment import selfie_segmentation

    img, _ = read_image(obama_photo)
    m = selfie_segmentation(img)
    H, W = m.shape
    assert (H, W) == img.shape[:2] and m.dtype == np.float32 and 0 <= m.min() and m.max() <= 1
    assert m[H // 2:9 * H // 10, 3 * W // 10:7 * W // 10].mean() > 0.9   # the person's shoulders and chest
    assert m[:H // 10, :W // 10].mean() < 0.1 and m[:H // 10, -W // 10:].mean() < 0.1     # the top corners


def test_selfie_segmentation_prints_nothing():
    """LiteRT's native INFO line when it makes its CPU delegate stays off stderr (a command's stderr is its
    errors)."""
    import subprocess
    import sys

    code = ("import numpy as np; from solver.segment import selfie_segmentation; "
            "m = selfie_segmentation(np.zeros((64, 48, 3), np.float32)); print(m.shape)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "(64, 48)" and r.stderr == ""


def test_matte_needs_a_face():
    with pytest.raises(ValueError, match="face mask"):
        person.person_matte(np.zeros((40, 40, 3), np.float32), np.zeros((40, 40)))


def test_inflated_normals_of_a_disc():
    yy, xx = np.mgrid[0:201, 0:201]
    disc = ((xx - 100) ** 2 + (yy - 100) ** 2 <= 80 ** 2).astype(np.float32)
    n = person.inflated_normals(disc, face_width=100)
    assert np.allclose(np.linalg.norm(n, axis=-1), 1.0, atol=1e-5)
    assert n[100, 100, 2] > 0.99                                   # the middle faces the camera
    assert n[100, 176, 0] > 0.5 and n[100, 24, 0] < -0.5            # right rim right, left rim left
    assert n[24, 100, 1] > 0.5 and n[176, 100, 1] < -0.5            # top rim up (camera y up), bottom down
    assert (n[disc == 0] == (0, 0, 1)).all()


def test_person_normals_follow_the_mesh_and_are_continuous(scene):
    from scipy import ndimage

    face, head, _ = scene
    # a matte reaching past the mesh all around (hair volume): the mesh's outline lies inside it
    alpha = ndimage.binary_dilation(head.coverage, iterations=20).astype(np.float32)
    fw = float(face.coverage.any(0).sum())
    n = person.person_normals(alpha, head, face_width=fw)
    assert n.shape == SHAPE + (3,)
    assert np.allclose(np.linalg.norm(n, axis=-1), 1.0, atol=1e-4)
    deep = ndimage.distance_transform_edt(head.coverage) > 3.5 * 0.1 * fw     # past the blend's ramp
    assert np.abs(n[deep] - head.normals[deep]).max() < 0.05       # the mesh's own normals inside
    # no seam at the mesh's outline: across it neighbouring normals differ little (a hard switch from the
    # mesh's normals to the inflated ones would jump there)
    inside = alpha > 0.5
    c = head.coverage
    rows = (c[1:] != c[:-1]) & inside[1:] & inside[:-1]
    cols = (c[:, 1:] != c[:, :-1]) & inside[:, 1:] & inside[:, :-1]
    assert rows.sum() > 50 and cols.sum() > 50
    def across(m):
        return np.concatenate([np.linalg.norm(np.diff(m, axis=0), axis=-1)[rows],
                               np.linalg.norm(np.diff(m, axis=1), axis=-1)[cols]])

    hard = np.where(c[..., None], head.normals, person.inflated_normals(alpha, face_width=fw))
    soft_seam, hard_seam = np.percentile(across(n), 90), np.percentile(across(hard), 90)
    assert soft_seam < 0.25 * hard_seam, (soft_seam, hard_seam)
    assert across(n).max() < 0.25


# ---------------------------------------------------------------------------------------------- the scope

@pytest.fixture(scope="module")
def scene_decomposition(shipped_model, scene):
    """The scene decomposed (the face's exact landmarks, shbmm: fast) and set to the person scope."""
    import solver

    face, _, img = scene
    d = solver.decompose(img, model=shipped_model, method="shbmm", landmarks=face.landmarks)
    return d, person.with_scope(d, "person", model=shipped_model)


def test_scope_person_relights_head_and_neck_and_keeps_the_background(scene, scene_decomposition):
    """A rendered head on a flat backdrop relit with scope person: the head and neck beyond the face
    change, the backdrop away from the head is identical; scope face changes nothing beyond the halo."""
    import solver
    from scipy import ndimage

    face, head, img = scene
    d, dp = scene_decomposition
    assert dp.scope.name == "person" and dp.scope.matte.shape == SHAPE and d.scope.name == "face" and d.scope.matte is None
    L = solver.lighting_from_direction([-0.8, 0.3, 0.5], ambient=0.1)
    relit_p, relit_f = solver.relight(dp, L), solver.relight(d, L)
    beyond = head.head & ~ndimage.binary_dilation(face.coverage, iterations=25)   # scalp, ears, neck
    assert beyond.sum() > 500
    changed = np.abs(relit_p - img).max(axis=2) > 2 / 255
    assert changed[beyond].mean() > 0.8
    assert (np.abs(relit_f - img).max(axis=2) > 2 / 255)[beyond].mean() < 0.05
    far = ndimage.distance_transform_edt(~head.coverage) > 8
    far &= ndimage.distance_transform_edt(~(dp.person_alpha > 0)) > 0     # the backdrop outside the matte
    assert far.mean() > 0.2
    np.testing.assert_array_equal(relit_p[far], img[far])
    # the light from the picture's left brightens the head's left side against its right
    cols = np.arange(SHAPE[1])[None, :]
    cx = face.landmarks[30, 0]
    gain = relit_p.mean(axis=2) / np.maximum(img.mean(axis=2), 1e-3)
    assert gain[beyond & (cols < cx)].mean() > 1.2 * gain[beyond & (cols > cx)].mean()
    # its own lighting gives the photo back, the person included; going back to face costs no matte
    np.testing.assert_allclose(solver.relight(dp, dp.lighting), img, atol=2e-6)
    back = person.with_scope(dp, "face")
    assert back.scope.name == "face" and back.scope.matte is dp.scope.matte
    np.testing.assert_array_equal(solver.relight(back, L), relit_f)


def test_scope_person_gl_matches_the_numpy_reference(scene_decomposition):
    import solver
    from relight_app.render.renderer import render_image
    from solver.relight import prepare

    pytest.importorskip("moderngl")
    _, dp = scene_decomposition
    L = solver.lighting_from_direction([-0.8, 0.3, 0.5], ambient=0.1)
    maps = prepare(dp, "ratio")
    gl = render_image(maps, L, renderer="gl", mode="ratio")
    ref = render_image(maps, L, renderer="numpy", mode="ratio")
    assert np.abs(gl - ref).max() <= 1 / 255
    np.testing.assert_allclose(ref, solver.relight(dp, L), atol=1e-5)


def test_strokes_add_and_remove_and_round_trip(scene_decomposition):
    import json

    _, dp = scene_decomposition
    H, W = SHAPE
    strokes = [{"mode": "add", "radius": 6, "points": [[10, 10], [60, 12]]},
               {"mode": "remove", "radius": 4.5, "points": [[W / 2, H / 2]]},
               {"mode": "add", "radius": 3, "points": [[-500, -500], [-400, -450]]}]    # off the photo
    edited = person.with_scope(dp, "person", strokes=strokes)
    a = edited.person_alpha
    assert (a[8:13, 15:55] == 1).all() and dp.person_alpha[8:13, 15:55].max() < 0.5
    assert a[H // 2, W // 2] == 0 and edited.scope.matte is dp.scope.matte          # the automatic matte is kept
    off = np.ones(SHAPE, bool)
    off[:20, :70] = False
    off[H // 2 - 6:H // 2 + 7, W // 2 - 6:W // 2 + 7] = False
    np.testing.assert_array_equal(a[off], dp.person_alpha[off])          # nothing else moved
    # the strokes are plain JSON and come back as they went
    again = person.as_strokes(json.loads(json.dumps(list(edited.scope.strokes))))
    np.testing.assert_array_equal(person.apply_strokes(dp.scope.matte, again), a)


@pytest.mark.parametrize("bad", [
    "abc", [1], [{"mode": "paint", "radius": 3, "points": [[1, 2]]}], [{"mode": "add", "radius": -1, "points": [[1, 2]]}],
    [{"mode": "add", "radius": True, "points": [[1, 2]]}], [{"mode": "add", "radius": 3, "points": []}],
    [{"mode": "add", "radius": 3, "points": [[1, float("nan")]]}], [{"mode": "add", "radius": 3, "points": "xy"}],
    [{"mode": "add", "radius": float("inf"), "points": [[1, 2]]}], [{"mode": "add", "radius": 3, "points": [[1, 2, 3]]}]])
def test_bad_strokes_are_one_line_errors(bad):
    with pytest.raises(ValueError) as e:
        person.as_strokes(bad)
    assert "\n" not in str(e.value) and "stroke" in str(e.value)


def test_huge_strokes_are_harmless():
    m = np.zeros((50, 40), np.float32)
    out = person.apply_strokes(m, [{"mode": "add", "radius": 1e9, "points": [[1e12, -1e12], [5, 5]]}])
    assert out.shape == m.shape and np.isfinite(out).all() and out.min() >= 0 and out.max() <= 1


def test_person_normals_at_given_pixels_are_the_map_there(scene):
    from scipy import ndimage

    face, head, _ = scene
    alpha = ndimage.binary_dilation(head.coverage, iterations=20).astype(np.float32)
    fw = float(face.coverage.any(0).sum())
    full = person.person_normals(alpha, head, face_width=fw)
    index = np.flatnonzero(alpha.ravel() > 0.5)[::7]
    some = person.person_normals(alpha, head, face_width=fw, index=index)
    assert some.shape == (index.size, 3)
    assert np.allclose(some, full.reshape(-1, 3)[index], atol=1e-6)


@pytest.fixture(scope="module")
def covered_ears(shipped_model, scene):
    """The scene with everything beyond the face under a flat hair-coloured layer (long hair over the
    ears: the photo shows no ear), decomposed and set to the person scope."""
    import solver

    face, head, img = scene
    flat = img.copy()
    flat[head.coverage & ~face.coverage] = HAIR
    d = solver.decompose(flat, model=shipped_model, method="shbmm", landmarks=face.landmarks)
    return flat, person.with_scope(d, "person", model=shipped_model)


def _unexplained(relit, photo, sigma=2.0):
    """Pixels where log(relit / photo) changes by more than 0.08 per sigma (the seams benchmark's rule)."""
    from scipy import ndimage

    lum = np.array([0.2126, 0.7152, 0.0722])
    r = np.log(np.maximum(relit @ lum, 1 / 255) / np.maximum(photo @ lum, 1 / 255))
    gy, gx = np.gradient(ndimage.gaussian_filter(r, sigma))
    return np.hypot(gx, gy) * sigma > 0.08


def test_ears_under_hair_are_not_drawn(scene, covered_ears):
    """Where the photo shows a flat layer of hair over the head mesh's ears, the relight under a side light
    changes the hair smoothly: no ear outline (the mesh's ears relit on the shading ratio drew one)."""
    import dataclasses

    import solver
    from scipy import ndimage
    from solver.relight import prepare, render

    face, head, _ = scene
    flat, dp = covered_ears
    L = solver.lighting_from_direction([-0.8, 0.3, 0.5], ambient=0.1)
    relit = solver.relight(dp, L)
    # the covered head, away from the photo's own edges (the face's outline, the silhouette)
    inner = ndimage.binary_erosion(head.coverage & ~face.coverage, iterations=6)
    inner &= ~ndimage.binary_dilation(face.coverage, iterations=6)
    assert inner.sum() > 1000
    assert (np.abs(relit - flat).max(axis=2) > 2 / 255)[inner].mean() > 0.8    # the hair takes the light
    share = _unexplained(relit, flat)[inner].mean()
    maps = prepare(dp)
    plain = render(dataclasses.replace(maps, field=None), L)                    # the mesh's own edges
    base = _unexplained(plain, flat)[inner].mean()
    assert share < 0.01 and base > 5 * share + 0.02


def test_inner_face_keeps_the_face_and_leaves_its_ears(scene):
    """The face model's region reaches its ears (the ICT face part holds them): the inner face that keeps the
    face's own relight is inside the jaw line -- eyes, nose and mouth in it, the region's pixels beyond the
    jaw's outermost landmarks out of it."""
    from solver.relight.edge_aware import inner_face

    face, _, _ = scene
    lm = face.landmarks
    inner = inner_face(lm, SHAPE)
    for i in (30, 36, 45, 48, 54, 57):                       # nose tip, eye corners, mouth
        x, y = np.round(lm[i]).astype(int)
        assert inner[y, x]
    cols = np.arange(SHAPE[1])[None, :]
    lateral = face.coverage & ((cols < lm[:17, 0].min() - 1) | (cols > lm[:17, 0].max() + 1))
    assert lateral.sum() > 50 and not inner[lateral].any()
