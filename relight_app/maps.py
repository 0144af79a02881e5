"""Writing what :func:`solver.decompose.decompose` recovered as files (``relight run/delight --save-maps``).

:func:`save_maps` writes into one folder (shared by the command line and the GUI):

``albedo.png``
    The delit face (Eq. 13), 16-bit, gray or RGB like the photo, 0 outside the face, clipped to [0, 1].
``normals.png``
    Camera-space normals as RGB ``(n + 1) / 2`` (x right, y up, z toward the viewer), 8-bit, black
    where the model does not cover the photo.
``shading.png``
    The fitted shading ``b . l`` per channel (the raw per-channel lighting, which reproduces the photo),
    divided by its largest value over all channels (so colour ratios are kept), negatives at 0, 16-bit.
``mask.png``
    The face mask through which results are blended into the photo, 8-bit gray.
``lighting.json``
    :func:`lighting_record`: the white-balanced lighting (``coefficients``, 9 rows of C), ``chroma``,
    ``raw_coefficients`` (= coefficients * chroma), and the SH convention spelled out.
    ``relight run --light lighting.json`` reads it back.
``landmarks.json``
    The 68 landmarks used, in the format of the demo (``image``, ``convention``, ``landmarks``);
    ``relight run --landmarks landmarks.json`` reads it back.
``scope.json``
    What the relight changed: ``{"scope": "face" | "person", "matte_strokes": [...]}`` (the user's brush
    strokes on the person's matte, :func:`solver.person.as_strokes`, in the photo's pixels).
``matte.png``, ``person_normals.png`` (scope ``person`` only)
    The person's alpha matte (the strokes painted on it), 8-bit gray; the normals the person is relit
    with (the face's own, and beyond it those of :func:`solver.person.person_halo`), as ``normals.png``.
``face.obj``, ``face.mtl``, ``face_albedo.png``
    The posed, fitted face mesh: the face part of the fitted ICT mesh (identity and expression) with the
    ICT UVs, written with trimesh, textured with the delit photo laid out in that UV layout
    (:func:`uv_albedo`, 8-bit, :data:`UV_TEXTURE_SIZE` a side).
    Coordinates are *image-aligned* camera space, in photo pixels: ``x`` = photo column, ``y`` = minus
    the photo row, ``z`` = depth toward the viewer (the camera-space position ``scale * R p`` shifted by
    the pose's 2D translation), so the mesh viewed from +z lies exactly over the photo. Opens in Blender
    (File > Import > Wavefront).

Every file is written atomically; existing files are refused unless ``overwrite``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from PIL import Image
from scipy.ndimage import map_coordinates

from solver.decompose import delight
from solver.errors import RelightError
from solver.io import atomic_write_bytes, same_file, write_image
from solver.model.ict import PART_NAMES
from solver.model.uv import texel_to_uv
from solver.raster import rasterize

#: The files :func:`save_maps` writes, in order.
MAP_NAMES = ("albedo.png", "normals.png", "shading.png", "mask.png", "lighting.json", "landmarks.json",
             "scope.json", "face.obj", "face.mtl", "face_albedo.png")
#: The files it adds for a decomposition of scope ``person``.
PERSON_MAP_NAMES = ("matte.png", "person_normals.png")
#: Every file it may write (what is checked against the inputs and existing files).
ALL_MAP_NAMES = MAP_NAMES + PERSON_MAP_NAMES

#: The SH basis of :mod:`solver.sh` (the paper's Eq. 5 order) as Python expressions in a unit normal
#: ``(x, y, z)``; ``h_i = K_i * Y_i`` with ``K = (1, 2pi/3 x 3, pi/4 x 5)`` (the paper's bare h1).
SH_BASIS_FORMULAS = {
    "h1": "1 / sqrt(4*pi)",
    "h2": "(2*pi/3) * sqrt(3/(4*pi)) * z",
    "h3": "(2*pi/3) * sqrt(3/(4*pi)) * y",
    "h4": "(2*pi/3) * sqrt(3/(4*pi)) * x",
    "h5": "(pi/4) * (1/2) * sqrt(5/(4*pi)) * (3*z**2 - 1)",
    "h6": "(pi/4) * sqrt(15/(4*pi)) * y * z",
    "h7": "(pi/4) * sqrt(15/(4*pi)) * x * z",
    "h8": "(pi/4) * sqrt(15/(4*pi)) * x * y",
    "h9": "(pi/4) * (1/2) * sqrt(15/(4*pi)) * (x**2 - y**2)",
}

LANDMARK_CONVENTION = "pixel (x, y), 0-based, iBUG 68-point order"


def sh_convention() -> dict:
    """The lighting convention, spelled out for JSON files."""
    return {
        "reference": "Wang et al., Face Relighting from a Single Image under Arbitrary Unknown Lighting "
                     "Conditions, IEEE PAMI 2009, Eq. 4-5; constants of solver.sh",
        "order": list(SH_BASIS_FORMULAS),
        "basis": dict(SH_BASIS_FORMULAS),
        "irradiance": "E(n) = sum_i h_i(n) * l_i  (l = one column of coefficients)",
        "axes": "camera space: x to the right of the picture, y up, z toward the viewer; n is the unit "
                "surface normal, light directions point from the surface toward the light",
        "radiance_to_lighting": "l_1 = pi * L_1, l_i = L_i (i >= 2) for radiance SH coefficients L",
        "white_balance": "coefficients are white-balanced (the photo's light taken as white); "
                         "raw_coefficients = coefficients * chroma per channel reproduce the photo",
    }


def _channel_names(C: int) -> list[str]:
    return ["gray"] if C == 1 else ["R", "G", "B"][:C] if C <= 3 else [f"c{i}" for i in range(C)]


def lighting_record(decomposition, image_name: str | None = None) -> dict:
    """The lighting of a decomposition as a JSON-ready dict (the ``lighting.json`` format)."""
    d = decomposition
    L = np.asarray(d.lighting, dtype=np.float64)
    rec = {
        "coefficients": np.round(L, 8).tolist(),
        "channels": int(L.shape[1]),
        "channel_names": _channel_names(int(L.shape[1])),
        "sh_order": 2,
        "convention": sh_convention(),
        "chroma": np.round(np.asarray(d.chroma, dtype=np.float64), 8).tolist(),
        "raw_coefficients": np.round(np.asarray(d.raw_lighting, dtype=np.float64), 8).tolist(),
        "method": d.method,
    }
    if image_name is not None:
        rec = {"image": image_name, **rec}
    return rec


def landmarks_record(decomposition, image_name: str | None = None) -> dict:
    """The landmarks as in the demo's ``landmarks.json``: image name, convention, 68 ``[x, y]``."""
    return {"image": image_name, "convention": LANDMARK_CONVENTION,
            "landmarks": np.round(np.asarray(decomposition.landmarks, dtype=np.float64), 3).tolist()}


def face_mesh(decomposition, model):
    """Vertices (N, 3) image-aligned, faces (T, 3), UVs (N, 2) of the posed, fitted face (see the module):
    the face part of the fitted ICT mesh, split at its UV seams, with the ICT UVs."""
    d = decomposition
    mesh, rm = model.ict_mesh(), model.render_mesh()
    xy, depth = d.pose.project(d.fit.mesh_vertices(mesh))
    tri = rm.triangles[rm.part == PART_NAMES.index("face")]
    used, faces = np.unique(tri, return_inverse=True)
    v = rm.vertex[used]
    positions = np.stack([xy[v, 0], -xy[v, 1], depth[v]], axis=1)
    return positions, faces.reshape(-1, 3), texel_to_uv(rm.texel[used], model.resolution)


#: Size of the UV albedo texture of the face mesh (texels a side).
UV_TEXTURE_SIZE = 1024


def uv_albedo(decomposition, model, delit, size: int = UV_TEXTURE_SIZE) -> np.ndarray:
    """The delit photo carried into the face's UV layout (``size`` x ``size``, v up, row 0 = v = 1): every
    texel of the face part is a point of the posed mesh; where that point is what the
    photo shows (the photo's z-buffer of the face region), it takes the delit photo's value there
    (bilinear), elsewhere 0."""
    d = decomposition
    positions, faces, uv = face_mesh(d, model)
    H, W = d.image.shape[:2]
    xy = np.stack([positions[:, 0], -positions[:, 1]], axis=1)
    txy = np.stack([uv[:, 0] * size - 0.5, (1.0 - uv[:, 1]) * size - 0.5], axis=1)
    r = rasterize(txy, np.zeros(len(txy)), faces, (size, size), np.concatenate([xy, positions[:, 2:3]], axis=1))
    a = r.attributes.reshape(-1, 3)
    cov = r.coverage.ravel()
    # visible: the texel's depth is the photo's depth there (the z-buffer of the same posed mesh)
    zbuf = np.full((H, W), -np.inf, dtype=np.float64)
    rp = rasterize(xy, positions[:, 2], faces, (H, W))
    zbuf[rp.coverage] = rp.depth[rp.coverage]
    col = np.clip(np.rint(a[:, 0]).astype(np.int64), 0, W - 1)
    row = np.clip(np.rint(a[:, 1]).astype(np.int64), 0, H - 1)
    inside = (a[:, 0] >= 0) & (a[:, 0] <= W - 1) & (a[:, 1] >= 0) & (a[:, 1] <= H - 1)
    tol = 0.02 * float(d.pose.scale) * 10.0
    seen = cov & inside & (zbuf[row, col] <= a[:, 2] + tol)
    img = delit if delit.ndim == 3 else delit[..., None]
    out = np.zeros((size * size, img.shape[2]), dtype=np.float32)
    for c in range(img.shape[2]):
        out[seen, c] = map_coordinates(img[..., c], [a[seen, 1], a[seen, 0]], order=1, mode="nearest")
    out = out.reshape(size, size, -1)
    return out[..., 0] if delit.ndim == 2 else out


def _full(d, values) -> np.ndarray:
    """Per covered pixel values (n, C) scattered into an H x W (x C) image, 0 elsewhere."""
    H, W = d.mask.shape
    C = values.shape[1]
    out = np.zeros((H * W, C), dtype=np.float32)
    out[d.face_index] = values
    out = out.reshape(H, W, C)
    return out[..., 0] if C == 1 else out


def _json_bytes(obj) -> bytes:
    return (json.dumps(obj, indent=2) + "\n").encode("utf-8")


def save_maps(decomposition, model, folder, *, overwrite: bool = False, image_name: str | None = None,
              protect=()) -> list[Path]:
    """Write the maps of ``decomposition`` (see the module) into ``folder``; returns the written paths.

    ``model`` is the face model the decomposition was computed with. ``folder`` is created if missing.
    Without ``overwrite`` nothing is written when any of the files exists already
    (:class:`solver.errors.RelightError`); a file that is one of ``protect`` (the inputs) is never
    replaced. ``image_name`` goes into the JSON files.
    """
    # trimesh (the OBJ export) takes 0.7 s to import: only when the maps are written
    import trimesh
    from trimesh.exchange.obj import export_obj
    from trimesh.visual import TextureVisuals
    from trimesh.visual.material import SimpleMaterial

    d = decomposition
    folder = Path(folder)
    targets = [folder / n for n in ALL_MAP_NAMES]
    for t in targets:
        for p in ([protect] if isinstance(protect, (str, Path)) else protect):
            if same_file(t, p):
                raise RelightError(f"cannot write {t}: it is the input {p}; refusing to overwrite an input")
    if not overwrite:
        existing = [t for t in targets if t.exists()]
        if existing:
            raise RelightError(f"cannot write {existing[0]}: the file already exists (pass --overwrite "
                               f"to replace it)")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RelightError(f"cannot create the folder {folder}: {exc.strerror or exc}") from None

    written: list[Path] = []

    def image(name, img, bits):
        written.append(write_image(folder / name, img, bit_depth=bits, overwrite=overwrite))

    def text(name, payload: bytes):
        atomic_write_bytes(folder / name, payload, overwrite=overwrite, error=RelightError)
        written.append(folder / name)

    image("albedo.png", np.clip(np.nan_to_num(d.albedo), 0.0, 1.0), 16)
    cov = np.asarray(d.coverage, dtype=np.float32)[..., None]
    image("normals.png", np.clip((np.asarray(d.normals) + 1.0) / 2.0, 0.0, 1.0) * cov, 8)
    shading = np.maximum(np.asarray(d.shading(), dtype=np.float64), 0.0)
    peak = float(shading.max()) if shading.size else 0.0
    image("shading.png", _full(d, (shading / peak if peak > 0 else shading).astype(np.float32)), 16)
    image("mask.png", np.clip(d.mask, 0.0, 1.0), 8)
    text("lighting.json", _json_bytes(lighting_record(d, image_name)))
    text("landmarks.json", _json_bytes(landmarks_record(d, image_name)))
    text("scope.json", _json_bytes({"image": image_name, "scope": d.scope.name,
                                    "matte_strokes": [dict(s) for s in d.scope.strokes]}))
    if d.scope.name == "person" and d.scope.matte is not None:
        image("matte.png", np.clip(d.person_alpha, 0.0, 1.0), 8)
        nrm = np.asarray(d.normals, dtype=np.float32).reshape(-1, 3).copy()
        seen = np.asarray(d.coverage, dtype=bool).reshape(-1).copy()
        if d.halo is not None:
            nrm[d.halo.index] = d.halo.normals
            seen[d.halo.index] = True
        nrm[~seen] = 0.0
        H, W = d.image.shape[:2]
        image("person_normals.png", np.clip((nrm.reshape(H, W, 3) + 1.0) / 2.0, 0.0, 1.0)
              * seen.reshape(H, W, 1), 8)

    positions, faces, uv = face_mesh(d, model)
    texture = delight(d)
    if texture.ndim == 3 and texture.shape[2] == 4:
        texture = texture[..., :3]
    texture = uv_albedo(d, model, texture)          # the fitted ICT face with its own UVs: the albedo in UV
    stem = "face_albedo"
    # trimesh names the texture after the material and writes its own copy of the image; a 1 x 1
    # placeholder is enough for it to emit ``map_Kd face_albedo.png``: the texture itself is written
    # below with write_image (atomic, 8-bit, gray or RGB like the photo).
    material = SimpleMaterial(image=Image.new("RGB", (1, 1)), name=stem, diffuse=[255, 255, 255, 255],
                              ambient=[255, 255, 255, 255], specular=[0, 0, 0, 255], glossiness=1.0)
    mesh = trimesh.Trimesh(positions, faces, visual=TextureVisuals(uv=uv, material=material), process=False)
    obj_text, files = export_obj(mesh, include_normals=False, include_texture=True, return_texture=True,
                                 mtl_name="face.mtl", header=None)
    header = (f"# relight face mesh of {image_name or 'a photo'}: {len(positions)} vertices, {len(faces)} "
              f"triangles; image-aligned camera space in photo pixels (x = column, y = -row, "
              f"z = depth toward the viewer)\n")
    text("face.obj", (header + obj_text).encode("utf-8"))
    text("face.mtl", files["face.mtl"])
    image("face_albedo.png", np.clip(texture, 0.0, 1.0), 8)
    return written
