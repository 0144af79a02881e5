"""The edge-aware change of light beyond the face (solver.relight.edge_aware, issue 21)."""

import numpy as np

from solver.relight import edge_aware as E
from solver.sh import sh_basis

H, W = 120, 200
FACE_WIDTH = 60.0


def _scene(photo_edge: bool):
    """A 'face' square on the left, a 'person' band right of it up to column 120, backdrop beyond. The
    person's normals turn to the left; the photo is flat except, with ``photo_edge``, a step at column 120
    (the person's silhouette)."""
    img = np.full((H, W, 3), 0.5, np.float32)
    if photo_edge:
        img[:, 120:] = 0.9
    cov = np.zeros((H, W), bool)
    cov[30:90, 10:60] = True
    mask = np.zeros((H, W), np.float32)
    mask[:, :120] = 1.0
    normals = np.zeros((H, W, 3), np.float32)
    normals[..., 2] = 1.0
    normals[:, 60:120] = (-0.6, 0.0, 0.8)
    keep = np.zeros((H, W), np.float32)
    light = np.zeros((9, 3))
    light[0] = 3.0
    return img, normals, mask, cov, keep, light


def _change(photo_edge: bool):
    img, normals, mask, cov, keep, src = _scene(photo_edge)
    f = E.ratio_field(img, normals, mask, cov, keep, source_lighting=src, eps=np.full(3, 0.05),
                      eye_distance=30.0, face_width=FACE_WIDTH)
    assert f is not None
    dl = np.zeros(9)
    dl[3] = -1.5                                  # light from the left (x to the right: h4 = x)
    y0, y1, x0, x1 = f.box
    ch = np.zeros((H, W, 3), np.float32)
    ch[y0:y1, x0:x1] = E.field_change(E.upsampled(f), dl, np.ones(3))
    return ch[..., 0] * f.support, f


def test_a_true_silhouette_keeps_its_edge():
    """Where the photo has the person's edge the change of light stops at it: full inside, none beyond."""
    ch, f = _change(photo_edge=True)
    row = ch[60]
    assert row[108:120].min() >= row[80:100].mean() > 0.5             # undiluted by the backdrop up to the edge
    np.testing.assert_array_equal(row[120:], 0.0)                     # the backdrop keeps its light
    assert np.all(f.weight[:, 120:] == 0)


def test_without_a_photo_edge_the_change_has_no_edge():
    """The same change where the photo is flat across the person's geometry (a layer of hair over a
    mesh's ear): no step at the geometry's own edge (column 60), a ramp over many pixels instead."""
    ch, _ = _change(photo_edge=False)
    img, normals, mask, cov, keep, src = _scene(False)
    h = sh_basis(normals[60].astype(np.float64))
    D = h @ src[:, 0] + 0.05
    hard = h[:, 3] * -1.5 / D                     # the unsmoothed change along the row
    row = ch[60, 40:118]
    assert np.abs(np.diff(hard[40:118])).max() > 0.2                      # the geometry has a step ...
    assert np.abs(np.diff(row)).max() < 0.25 * np.abs(np.diff(hard[40:118])).max()   # ... the change does not


def test_its_own_light_changes_nothing_and_gl_layout_is_bilinear():
    """dl = 0 and no tint: no change at all (the photo back exactly); the upsampled coefficients are a
    bilinear resize of the working-scale ones."""
    import cv2

    _, f = _change(photo_edge=True)
    up = E.upsampled(f)
    assert np.all(E.field_change(up, np.zeros(9), np.ones(3)) == 0)
    y0, y1, x0, x1 = f.box
    ref = cv2.resize(np.ascontiguousarray(f.coefficients[..., :4]), (x1 - x0, y1 - y0),
                     interpolation=cv2.INTER_LINEAR)
    np.testing.assert_array_equal(up[..., :4], ref)


def test_no_field_without_pixels_beyond_the_face():
    img, normals, mask, cov, keep, src = _scene(True)
    mask = np.where(cov, 1.0, 0.0).astype(np.float32)
    assert E.ratio_field(img, normals, mask, cov, keep, source_lighting=src, eps=np.full(3, 0.05),
                         eye_distance=30.0, face_width=FACE_WIDTH) is None


def test_the_result_does_not_depend_on_opencv_threads():
    """The same bits whatever OpenCV's thread count (a batch spread over machines writes the same files)."""
    import cv2

    img, normals, mask, cov, keep, src = _scene(True)
    kw = dict(source_lighting=src, eps=np.full(3, 0.05), eye_distance=30.0, face_width=FACE_WIDTH)
    before = cv2.getNumThreads()
    try:
        cv2.setNumThreads(4)
        a = E.ratio_field(img, normals, mask, cov, keep, **kw).coefficients
        cv2.setNumThreads(1)
        b = E.ratio_field(img, normals, mask, cov, keep, **kw).coefficients
    finally:
        cv2.setNumThreads(before)
    np.testing.assert_array_equal(a, b)
    assert cv2.getNumThreads() == before
