"""`relight run / delight / estimate / presets`: outputs, maps, lighting files, folders, exit codes.

The commands run in this process (the ``cli`` fixture) except the ``obama`` fixture's, a whole
``relight run`` with every map on a real photo in a subprocess (end to end).
"""

import json

import numpy as np
import pytest

from helpers import one_line_error, run_cli

from solver.errors import RelightError
from solver.io import read_image, write_image

pytestmark = pytest.mark.slow          # whole solves of real photos, processes: not in `make test-fast`


def halves(image, mask, landmarks):
    """Mean of the face's left and right halves (picture left/right of the nose tip)."""
    g = image if image.ndim == 2 else image[..., :3].mean(axis=2)
    xs = np.arange(g.shape[1])[None, :]
    inner = mask > 0.9
    cx = landmarks[30, 0]
    return g[inner & (xs < cx)].mean(), g[inner & (xs > cx)].mean()


@pytest.fixture(scope="module")
def obama(obama_photo, tmp_path_factory):
    """One preset run with every map, end to end in a subprocess (shared by the tests below)."""
    tmp = tmp_path_factory.mktemp("obama")
    src = obama_photo
    out, maps = tmp / "relit.png", tmp / "maps"
    r = run_cli("run", src, "-o", out, "--light", "rembrandt-left", "--save-maps", maps)
    assert r.returncode == 0, r.stderr
    return src, out, maps, r


@pytest.fixture(scope="module")
def gray16(yale_frontal, tmp_path_factory):
    """A 16-bit gray PNG made from a Yale crop."""
    img, _ = read_image(yale_frontal)
    path = tmp_path_factory.mktemp("gray16") / "yale16.png"
    write_image(path, img, bit_depth=16)
    return path


def test_run_writes_output_like_the_input_and_every_map(obama, shipped_model):
    from relight_app.maps import UV_TEXTURE_SIZE
    from solver.model.ict import PART_NAMES
    from solver.sh import sh_basis

    src, out, maps, r = obama
    assert "rembrandt-left" in r.stdout and "exposure matched" in r.stdout
    photo, pinfo = read_image(src)
    relit, oinfo = read_image(out)
    assert relit.shape == photo.shape and (oinfo.mode, oinfo.bit_depth) == ("RGB", 8)

    # the photo's maps, and the mesh's texture: the delit face laid out in the ICT UVs
    uv_size = (UV_TEXTURE_SIZE, UV_TEXTURE_SIZE)
    expect = {"albedo.png": (16, 3, pinfo.size), "normals.png": (8, 3, pinfo.size), "shading.png": (16, 3, pinfo.size),
              "mask.png": (8, 1, pinfo.size), "face_albedo.png": (8, 3, uv_size)}
    loaded = {}
    for name, (bits, channels, size) in expect.items():
        img, info = read_image(maps / name)
        assert (info.bit_depth, info.channels, info.size) == (bits, channels, size), name
        loaded[name] = img
    assert 0.1 < (loaded["face_albedo.png"].max(axis=2) > 0).mean() < 0.9      # the face's UV chart, filled
    assert loaded["normals.png"][0, 0].max() == 0            # black outside the face
    assert loaded["shading.png"].max() == pytest.approx(1.0)
    assert loaded["mask.png"].max() == 1.0 and loaded["mask.png"][0, 0] == 0

    lighting = json.loads((maps / "lighting.json").read_text())
    assert {"coefficients", "channels", "sh_order", "convention", "chroma", "raw_coefficients"} <= set(lighting)
    L = np.array(lighting["coefficients"])
    assert L.shape == (9, 3) and lighting["channels"] == 3 and lighting["sh_order"] == 2
    assert np.allclose(np.array(lighting["raw_coefficients"]), L * np.array(lighting["chroma"]), atol=1e-6)
    conv = lighting["convention"]
    assert conv["order"] == [f"h{i}" for i in range(1, 10)] and "z toward the viewer" in conv["axes"]
    n = np.random.default_rng(0).normal(size=(50, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    env = {"pi": np.pi, "sqrt": np.sqrt, "x": n[:, 0], "y": n[:, 1], "z": n[:, 2]}
    written = np.stack([np.broadcast_to(eval(conv["basis"][h], env), (50,)) for h in conv["order"]], axis=1)
    assert np.allclose(written, sh_basis(n))                 # the formulas are solver.sh's basis

    lm = json.loads((maps / "landmarks.json").read_text())
    assert lm["image"] == "obama.jpg" and "iBUG" in lm["convention"]
    assert np.array(lm["landmarks"]).shape == (68, 2)

    trimesh = pytest.importorskip("trimesh")
    model = shipped_model
    mesh = trimesh.load(maps / "face.obj", process=False)
    # the face part of the fitted ICT mesh, split at its UV seams (relight_app.maps.face_mesh)
    rm = model.render_mesh()
    face_tri = rm.triangles[rm.part == PART_NAMES.index("face")]
    assert len(mesh.faces) == len(face_tri) == int((model.triangle_part == PART_NAMES.index("face")).sum())
    assert mesh.vertices.shape == (np.unique(face_tri).size, 3)
    uv = np.asarray(mesh.visual.uv)
    assert uv.shape == (len(mesh.vertices), 2) and uv.min() >= 0 and uv.max() <= 1
    assert "map_Kd face_albedo.png" in (maps / "face.mtl").read_text()
    assert mesh.face_normals[:, 2].mean() > 0.3              # the face looks at the viewer (+z)
    # image-aligned: the vertices lie over the landmarks' box in the photo (x = column, y = -row)
    box = np.array(lm["landmarks"])
    assert box[:, 0].min() - 50 < mesh.vertices[:, 0].mean() < box[:, 0].max() + 50
    assert -box[:, 1].max() - 50 < mesh.vertices[:, 1].mean() < -box[:, 1].min() + 50


def test_run_relights_the_person_and_keeps_the_background(obama):
    """The default scope, person: the face and the person in the matte take the new light, the background
    outside the matte keeps the photo's pixels; the matte, its normals and the scope are in the maps."""
    src, out, maps, _ = obama
    photo, _ = read_image(src)
    relit, _ = read_image(out)
    mask, _ = read_image(maps / "mask.png")
    matte, info = read_image(maps / "matte.png")
    assert (info.bit_depth, info.channels) == (8, 1)
    assert json.loads((maps / "scope.json").read_text())["scope"] == "person"
    lm = np.array(json.loads((maps / "landmarks.json").read_text())["landmarks"])
    background = matte == 0
    assert background.mean() > 0.1 and np.array_equal(relit[background], photo[background])
    person = (matte == 1) & (mask == 0)                     # beyond the face: hair, neck, clothes
    assert person.mean() > 0.1
    assert np.abs(relit[person] - photo[person]).max(axis=1).mean() > 0.01
    nrm, _ = read_image(maps / "person_normals.png")
    assert nrm[person].max(axis=1).min() > 0                  # normals wherever the person is relit
    inside = mask > 0.99
    assert np.abs(relit[inside] - photo[inside]).mean() > 0.02
    left, right = halves(relit, mask, lm)
    p_left, p_right = halves(photo, mask, lm)
    assert left / right > 1.3 * p_left / p_right             # rembrandt-left lights the picture's left


def test_run_scope_face_changes_the_face_only(cli, obama, tmp_path):
    from scipy.ndimage import distance_transform_edt

    from solver.decompose import HALO_REACH

    src, _, maps, _ = obama
    out = tmp_path / "face.png"
    r = cli("run", src, "-o", out, "--light", "rembrandt-left", "--scope", "face", "--landmarks",
            maps / "landmarks.json", "--save-maps", tmp_path / "maps")
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "maps" / "scope.json").read_text())["scope"] == "face"
    assert not (tmp_path / "maps" / "matte.png").exists()
    photo, _ = read_image(src)
    relit, _ = read_image(out)
    mask, _ = read_image(maps / "mask.png")
    lm = np.array(json.loads((maps / "landmarks.json").read_text())["landmarks"])
    # the face, and the new shading fading out just beyond it (the halo, HALO_REACH eye distances)
    iod = float(np.linalg.norm(lm[36] - lm[45]))
    dist = distance_transform_edt(mask == 0)
    beyond = dist > 1.05 * HALO_REACH * iod
    assert beyond.mean() > 0.3 and np.array_equal(relit[beyond], photo[beyond])
    near = (dist > 0) & (dist < 0.1 * iod)
    assert np.abs(relit[near] - photo[near]).mean() > 0.005
    inside = mask > 0.99
    assert np.abs(relit[inside] - photo[inside]).mean() > 0.02


def test_estimate_json_round_trip_on_16bit_gray(cli, gray16, tmp_path):
    r = cli("estimate", gray16, "--json", "--method", "shbmm")
    assert r.returncode == 0, r.stderr
    est = json.loads(r.stdout)
    assert np.array(est["coefficients"]).shape == (9, 1) and est["channels"] == 1
    assert np.array(est["landmarks"]).shape == (68, 2)
    pose = est["pose"]
    assert set(pose) == {"scale", "pitch_deg", "yaw_deg", "roll_deg", "translation"}
    assert pose["scale"] > 0 and len(pose["translation"]) == 2
    assert all(abs(pose[k]) < 30 for k in ("pitch_deg", "yaw_deg", "roll_deg"))   # a frontal crop
    assert est["timings_s"]["total"] > 0
    light = tmp_path / "light.json"
    light.write_text(r.stdout)
    out = tmp_path / "out.png"
    r = cli("run", gray16, "-o", out, "--light", light, "--method", "shbmm")
    assert r.returncode == 0, r.stderr
    img, info = read_image(out)
    src, sinfo = read_image(gray16)
    assert (info.bit_depth, info.channels, info.is_gray, info.size) == (16, 1, True, sinfo.size)
    assert np.abs(img - src).max() < 1e-3                   # Eq. 16: the photo's own lighting gives it back
    # the default method (mrf, Eq. 22 with Gaussian detail) under its own estimated lighting stays close
    r = cli("estimate", gray16, "--json")
    light.write_text(r.stdout)
    assert json.loads(r.stdout)["method"] == "mrf"
    r = cli("run", gray16, "-o", out, "--light", light, "--overwrite")
    assert r.returncode == 0, r.stderr
    img, _ = read_image(out)
    assert np.abs(img - src).mean() * 255 < 10

    r = cli("estimate", gray16)
    assert r.returncode == 0, r.stderr
    assert "h1" in r.stdout and "h9" in r.stdout and "pose:" in r.stdout and "z toward the viewer" in r.stdout


def test_light_from_another_photo(cli, gray16, yale_side, tmp_path):
    out, maps = tmp_path / "out.png", tmp_path / "maps"
    r = cli("run", gray16, "-o", out, "--light-from", yale_side, "--save-maps", maps)
    assert r.returncode == 0, r.stderr
    img, info = read_image(out)
    src, _ = read_image(gray16)
    mask, _ = read_image(maps / "mask.png")
    lm = np.array(json.loads((maps / "landmarks.json").read_text())["landmarks"])
    left, right = halves(img, mask, lm)
    s_left, s_right = halves(src, mask, lm)
    assert left / right > 1.2 * s_left / s_right             # the reference is lit from the picture's left


def test_rgba_input_keeps_its_alpha(cli, obama_photo, tmp_path):
    photo, _ = read_image(obama_photo)
    small = photo[::2, ::2]
    H, W = small.shape[:2]
    alpha = np.tile(np.linspace(0.2, 1.0, W, dtype=np.float32), (H, 1))
    src = tmp_path / "rgba.png"
    write_image(src, np.dstack([small, alpha]))
    out = tmp_path / "out.png"
    r = cli("run", src, "-o", out, "--light", "split-right", "--no-detail")
    assert r.returncode == 0, r.stderr
    img, info = read_image(out)
    sin, _ = read_image(src)
    assert info.has_alpha and img.shape == (H, W, 4)
    assert np.array_equal(img[..., 3], sin[..., 3])
    assert not np.array_equal(img[..., :3], sin[..., :3])


def test_folder_input_reports_failures_and_goes_on(cli, yale_frontal, tmp_path):
    fin, fout = tmp_path / "in", tmp_path / "out"
    fin.mkdir()
    (fin / "a_yale.pgm").write_bytes(yale_frontal.read_bytes())
    (fin / "b_bad.png").write_text("this is not an image\n")
    write_image(fin / "c_flat.png", np.full((160, 160), 0.5, np.float32))
    (fin / "notes.txt").write_text("skipped: not an image suffix\n")
    r = cli("run", fin, "-o", fout, "--light", "top", "--save-maps", tmp_path / "maps")
    assert r.returncode == 4, r.stderr                       # the first failure (b_bad.png) is unreadable
    assert sorted(p.name for p in fout.iterdir()) == ["a_yale.pgm"]
    assert read_image(fout / "a_yale.pgm")[1].size == (168, 192)
    assert (tmp_path / "maps" / "a_yale" / "face.obj").is_file()
    err = r.stderr.splitlines()
    assert any(line.startswith("b_bad.png: ") and "cannot read" in line for line in err)
    assert any(line.startswith("c_flat.png: ") and "no face" in line for line in err)
    assert "Traceback" not in r.stderr and "1 of 3" in r.stdout
    r = cli("delight", fin, "-o", fout)                  # existing outputs: refused up front
    assert r.returncode == 2 and one_line_error(r)


def test_exit_codes_and_one_line_errors(cli, gray16, tmp_path):
    src = gray16
    before = src.read_bytes()
    r = cli("run", src, "-o", tmp_path / "x.png", "--light", "moonlight")
    assert r.returncode == 2 and one_line_error(r) and "rembrandt-left" in r.stderr
    existing = tmp_path / "exists.png"
    existing.write_bytes(b"keep")
    r = cli("run", src, "-o", existing)
    assert r.returncode == 2 and one_line_error(r) and "--overwrite" in r.stderr
    assert existing.read_bytes() == b"keep"
    r = cli("run", src, "-o", src, "--overwrite")
    assert r.returncode == 2 and one_line_error(r) and "input" in r.stderr
    assert src.read_bytes() == before
    r = cli("delight", tmp_path / "missing.png", "-o", tmp_path / "y.png")
    assert r.returncode == 4 and one_line_error(r)
    corrupt = tmp_path / "corrupt.png"
    corrupt.write_bytes(before[:200])
    r = cli("run", corrupt, "-o", tmp_path / "y.png")
    assert r.returncode == 4 and one_line_error(r) and "corrupt.png" in r.stderr
    flat = tmp_path / "flat.png"
    write_image(flat, np.full((160, 160, 3), 0.5, np.float32))
    r = cli("run", flat, "-o", tmp_path / "y.png")
    assert r.returncode == 3 and one_line_error(r) and "no face" in r.stderr
    assert not (tmp_path / "y.png").exists()


def test_presets_listed_and_lighting_api(cli, yale_frontal):
    from solver.decompose import decompose
    from solver.presets import PRESETS, match_exposure, preset_lighting

    names = ["front", "left", "right", "top", "bottom", "rembrandt-left", "rembrandt-right", "split-left",
             "split-right", "butterfly", "loop-left", "loop-right"]
    r = cli("presets")
    assert r.returncode == 0, r.stderr
    listed = {line.split()[0] for line in r.stdout.splitlines() if line.strip()}
    assert set(names) <= listed and set(names) <= set(PRESETS) and "exposure" in r.stdout
    assert PRESETS["left"].direction[0] < 0 < PRESETS["right"].direction[0]     # left = picture left = -x
    assert PRESETS["top"].direction[1] > 0 > PRESETS["bottom"].direction[1]
    for name in names:
        assert preset_lighting(name).shape == (9, 1)
    with pytest.raises(RelightError, match="butterfly"):
        preset_lighting("nope")
    d = decompose(yale_frontal)
    w = d.mask.ravel()[d.face_index]
    L = match_exposure(d, preset_lighting("split-left"))
    assert np.average(d.shading(L).mean(1), weights=w) == pytest.approx(
        np.average(d.shading().mean(1), weights=w), rel=1e-9)
    P = preset_lighting("split-left")
    assert np.allclose(L, P * (L[0, 0] / P[0, 0]))          # one scale factor: the light keeps its shape


def test_delight(cli, gray16, tmp_path):
    out = tmp_path / "delit.tif"
    r = cli("delight", gray16, "-o", out)
    assert r.returncode == 0, r.stderr
    img, info = read_image(out)
    src, sinfo = read_image(gray16)
    assert (info.format, info.bit_depth, info.channels, info.size) == ("TIFF", 16, 1, sinfo.size)
    assert np.abs(img - src).max() > 0.02 and "delit" in r.stdout


@pytest.fixture(scope="module")
def export_cases(yale_frontal, obama_photo, tmp_path_factory):
    """Decompositions of a gray, a gray + alpha and an RGBA photo (for the renderer export)."""
    from solver.decompose import decompose

    tmp = tmp_path_factory.mktemp("export")
    gray, _ = read_image(yale_frontal)
    photo, _ = read_image(obama_photo)
    small = photo[::2, ::2]
    la, rgba = tmp / "la.png", tmp / "rgba.png"
    write_image(la, np.dstack([np.repeat(gray[..., None], 3, 2), np.full(gray.shape, 0.6, np.float32)]))
    write_image(rgba, np.dstack([small, np.tile(np.linspace(0.2, 1.0, small.shape[1], dtype=np.float32),
                                                (small.shape[0], 1))]))
    return {"gray": decompose(yale_frontal), "gray+alpha": decompose(la), "rgba": decompose(rgba)}


@pytest.mark.parametrize("case", ["gray", "gray+alpha", "rgba"])
def test_run_renders_through_the_renderer_like_solver_relight(export_cases, case):

    import solver
    from relight_app.pipeline import render_relit

    d = export_cases[case]
    L = solver.lighting_from_direction([-0.6, 0.2, 0.8], color=(1.0, 0.9, 0.8), ambient=0.2)
    for renderer in ("gl", "numpy", "auto"):
        for no_detail in (False, True):
            want = solver.relight(d, L, detail=not no_detail)
            got = render_relit(d, L, renderer=renderer, detail=not no_detail)
            assert got.shape == want.shape and got.dtype == np.float32, (case, renderer)
            assert np.abs(got - want).max() <= 1.0 / 255.0, (case, renderer, no_detail)
            if d.alpha is not None:
                assert np.array_equal(got[..., 3], want[..., 3])


def test_run_renderer_choice_keeps_size_channels_and_depth(cli, gray16, tmp_path):
    src, sinfo = read_image(gray16)
    outs = {}
    for renderer in ("gl", "numpy"):
        for extra in ((), ("--no-detail",)):
            out = tmp_path / f"{renderer}{'-nd' if extra else ''}.png"
            r = cli("run", gray16, "-o", out, "--light", "top", "--renderer", renderer, *extra)
            assert r.returncode == 0, r.stderr
            img, info = read_image(out)
            assert img.shape == src.shape and (info.mode, info.bit_depth) == (sinfo.mode, sinfo.bit_depth)
            outs[renderer, bool(extra)] = img
    for nd in (False, True):
        assert np.abs(outs["gl", nd] - outs["numpy", nd]).max() <= 1.0 / 255.0
    # the detail is Eq. 22's: this frontal crop lost nothing, so the default hybrid keeps the photo's
    # pixels under the shading ratio with or without it; in eq22 --no-detail renders the model's face
    assert np.array_equal(outs["gl", False], outs["gl", True])
    eq22 = {}
    for extra in ((), ("--no-detail",)):
        out = tmp_path / f"eq22{'-nd' if extra else ''}.png"
        assert cli("run", gray16, "-o", out, "--light", "top", "--relight-mode", "eq22", *extra).returncode == 0
        eq22[bool(extra)] = read_image(out)[0]
    assert np.abs(eq22[False] - eq22[True]).max() > 10 / 255


def test_relight_mode_and_a_model_file(cli, project_root, portraits_dir, tmp_path):
    """relight run --model (a model file) --relight-mode hybrid relights the whole face and --save-maps
    writes the fitted ICT face with its UVs; a mode the method cannot do is a usage error (exit 2, one
    line)."""
    import numpy as np
    from PIL import Image

    from helpers import one_line_error

    photo = portraits_dir / "ffhq_00104.png"
    model = project_root / "resources" / "face_model.npz"
    out, maps = tmp_path / "relit.png", tmp_path / "maps"
    r = cli("run", photo, "-o", out, "--light", "left", "--model", model, "--relight-mode", "hybrid",
            "--save-maps", maps)
    assert r.returncode == 0, r.stderr
    relit = np.asarray(Image.open(out)).astype(int)
    src = np.asarray(Image.open(photo).convert("RGB")).astype(int)
    mask = np.asarray(Image.open(maps / "mask.png")) > 127
    assert relit.shape == src.shape and mask.mean() > 0.15                 # the whole face, not a patch
    assert np.abs(relit - src)[mask].mean() > 5
    obj = (maps / "face.obj").read_text()
    assert obj.count("\nvt ") > 5000 and obj.count("\nf ") == 18460        # the ICT face part, with UVs
    bad = cli("run", photo, "-o", tmp_path / "x.png", "--method", "shbmm", "--relight-mode", "hybrid")
    assert bad.returncode == 2 and one_line_error(bad) and "relight mode" in bad.stderr
    assert not (tmp_path / "x.png").exists()
