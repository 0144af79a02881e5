"""Pixel hashes of what the pipeline computes, to show a refactor moved no pixel.

For the six FFHQ portraits, obama.jpg and a Yale B crop it records SHA-256 hashes (of the float32 bytes)
of the decomposition (albedo, reflectance, normals, lighting, the fitted SH basis, the mask), the person
scope (the matte and the halo), ``solver.relight`` (default mode and ``eq22``, face and person scope),
``solver.delight`` and the export the command line writes (``relight_app.export.render_relit`` with the
numpy and the GL renderer), then writes them as JSON. Run it on two checkouts and compare the files::

    python benchmarks/pixel_hashes.py -o /tmp/after.json --arrays /tmp/after
    python benchmarks/pixel_hashes.py --compare /tmp/before.json /tmp/after.json --arrays-a /tmp/before --arrays-b /tmp/after

``--arrays DIR`` also saves every array (``.npy``) so that a differing hash can be told apart from a
rounding change (``--compare`` then prints the largest absolute difference of each differing item).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("RELIGHT_SHARED", ROOT.parent / "shared"))
PORTRAITS = SHARED / "data" / "portraits"
PHOTOS = [f"ffhq_{n}.png" for n in ("00104", "00110", "00290", "00295", "00300", "00322")] + ["obama.jpg"]
YALE = SHARED / "data" / "CroppedYale" / "yaleB11" / "yaleB11_P00A+035E+15.pgm"


def digest(a) -> str:
    a = np.ascontiguousarray(np.asarray(a))
    return hashlib.sha256(str(a.dtype).encode() + str(a.shape).encode() + a.tobytes()).hexdigest()[:16]


def measure(arrays: Path | None) -> dict:
    import solver
    try:
        from relight_app.pipeline import render_relit
    except ImportError:                   # before the pipeline module
        from relight_app.pipeline import render_relit
    from solver.person import with_scope
    from solver.presets import preset_lighting

    out: dict[str, str] = {}

    def put(key, a):
        a = np.asarray(a)
        out[key] = digest(a)
        if arrays is not None:
            np.save(arrays / f"{key.replace('/', '__')}.npy", a)

    light = preset_lighting("rembrandt-left")
    cases = [(PORTRAITS / p, "mrf") for p in PHOTOS] + [(PORTRAITS / "obama.jpg", "shbmm"), (YALE, "mrf"),
                                                         (YALE, "shbmm")]
    for path, method in cases:
        name = f"{path.stem}-{method}"
        print(name, file=sys.stderr, flush=True)
        d = solver.decompose(str(path), method=method)
        for k in ("albedo", "reflectance", "normals", "lighting", "shb", "mask"):
            v = getattr(d, k)
            if v is not None:
                put(f"{name}/decompose.{k}", v)
        put(f"{name}/delight", solver.delight(d))
        put(f"{name}/relight.face", solver.relight(d, light))
        if method == "mrf":
            put(f"{name}/relight.face.eq22", solver.relight(d, light, mode="eq22"))
        put(f"{name}/export.face.numpy", render_relit(d, light, renderer="numpy"))
        p = with_scope(d, "person")
        put(f"{name}/person.matte", p.scope.matte if hasattr(p.scope, "matte") else p.matte)
        if p.halo is not None:
            put(f"{name}/person.halo.normals", p.halo.normals)
            put(f"{name}/person.halo.weight", p.halo.weight)
        put(f"{name}/relight.person", solver.relight(p, light))
        put(f"{name}/export.person.numpy", render_relit(p, light, renderer="numpy"))
        put(f"{name}/export.person.gl", render_relit(p, light, renderer="gl"))
    return out


def compare(a_path, b_path, arrays_a=None, arrays_b=None) -> int:
    a, b = json.loads(Path(a_path).read_text()), json.loads(Path(b_path).read_text())
    same = [k for k in a if b.get(k) == a[k]]
    differ = [k for k in a if k in b and b[k] != a[k]]
    missing = [k for k in a if k not in b] + [k for k in b if k not in a]
    print(f"{len(same)} identical, {len(differ)} differ, {len(missing)} in one file only")
    for k in differ:
        line = f"  differs: {k}"
        if arrays_a and arrays_b:
            fa = Path(arrays_a) / f"{k.replace('/', '__')}.npy"
            fb = Path(arrays_b) / f"{k.replace('/', '__')}.npy"
            if fa.exists() and fb.exists():
                x, y = np.load(fa), np.load(fb)
                if x.shape == y.shape:
                    d = np.abs(x.astype(np.float64) - y.astype(np.float64))
                    line += f"  max |diff| {d.max():.3g}, {np.mean(d > 0) * 100:.3f} % of values"
                else:
                    line += f"  shapes {x.shape} vs {y.shape}"
        print(line)
    for k in missing:
        print(f"  only in one: {k}")
    return 0 if not differ and not missing else 1


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("-o", "--output", default=str(ROOT / "benchmarks" / "results" / "pixel_hashes.json"))
    p.add_argument("--arrays", help="also save every array as .npy into this folder")
    p.add_argument("--compare", nargs=2, metavar=("A.json", "B.json"))
    p.add_argument("--arrays-a")
    p.add_argument("--arrays-b")
    args = p.parse_args(argv)
    if args.compare:
        return compare(*args.compare, args.arrays_a, args.arrays_b)
    arrays = None
    if args.arrays:
        arrays = Path(args.arrays)
        arrays.mkdir(parents=True, exist_ok=True)
    hashes = measure(arrays)
    Path(args.output).write_text(json.dumps(hashes, indent=1, sort_keys=True) + "\n")
    print(f"{len(hashes)} hashes -> {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
