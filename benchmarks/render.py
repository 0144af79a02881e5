"""Frame time of the GL renderer (relight_app.render.renderer) and of its numpy reference.

``python benchmarks/render.py [--json OUT] [--frames N]`` (default ``benchmarks/results/render.json``).

For each size (512^2, 1024^2, 2048^2) synthetic maps (a face ellipse covering ~45 % of the picture,
feathered mask, random albedo, normals of a sphere-like face, b = rho H(n)) are uploaded once; then the
relit view (ratio mode, Eq. 16, detail on; eq22 with the Gaussian detail; and hybrid, the default for an
mrf decomposition: eq22 blended with the shading ratio on the normals by a ratio-weight map, 1 on most
of the face and 0 in a blob, plus a fading halo around it) is timed per frame with a new lighting each
frame:

* ``gl_ms``: render + ``ctx.finish()``, no read-back (what an on-screen frame costs);
* ``gl_read_ms``: render + read-back of the H x W x 3 float32 frame;
The fourth case, ``person``, is the hybrid face with the person scope on (issue 14): hair around the
head and the shoulders below it relit by the shading ratio too, with the matte as the mask (97 % of the
frame relit).

* ``numpy_ms``: :func:`relight_app.render.reference.render` of the same frame (the Gaussian ratio precomputed,
  as the GL renderer does at upload).

Median over the frames after one warm-up frame. The shared 2-core host's llvmpipe throughput drifts by
up to 2x over seconds (the same build measured 5.9 and 10.3 ms at 512^2 a minute apart), so the GL figures
are measured in ``--rounds`` rounds (default 5), each round timing every size and mode once (uploading
again), and the reported ``gl_ms`` / ``gl_read_ms`` are the median over the rounds (each round's figure,
min and max in the JSON); numpy is timed in the first round. Goals: GL relit view <= 8 / 30 / 115 ms at
512^2 / 1024^2 / 2048^2 and >= 3x faster than numpy.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from solver.relight import RenderMaps          # noqa: E402
from solver.relight.eq22 import detail_kernel, gaussian_detail  # noqa: E402
from solver.relight.maps import sanitize  # noqa: E402
from relight_app.render import reference  # noqa: E402
from solver.sh import sh_basis                # noqa: E402

SIZES = (512, 1024, 2048)
GOALS_MS = {512: 8.0, 1024: 30.0, 2048: 115.0}
SPEEDUP_GOAL = 3.0


def synthetic_maps(n: int, seed: int = 0, hybrid: bool = False, person: bool = False) -> RenderMaps:
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:n, 0:n].astype(np.float64)
    u, v = (x - n / 2) / (0.35 * n), (n / 2 - y) / (0.45 * n)
    r2 = u * u + v * v
    inside = r2 < 1.0
    z = np.sqrt(np.clip(1.0 - r2, 0.0, 1.0))
    nrm = np.where(inside[..., None], np.dstack([u, v, z]), 0.0)
    rho = np.where(inside, rng.uniform(0.4, 0.8, (n, n)), 0.0)[..., None]
    b = (rho * sh_basis(nrm) * inside[..., None]).astype(np.float32)
    mask = np.clip((1.0 - np.sqrt(r2)) / 0.2, 0.0, 1.0) * inside
    img = rng.uniform(0.0, 1.0, (n, n, 3)).astype(np.float32)
    src = np.zeros((9, 3))
    src[0] = 2.0
    src[1] = 0.8
    weight = neps = None
    if hybrid:
        # the ratio weight of a hybrid relight: 1 but for a blob (a cast shadow Eq. 22 re-synthesizes) with
        # a soft edge, and a halo ring beyond the ellipse where the shading ratio fades out (mask < 1 there)
        blob = ((u - 0.3) ** 2 + (v + 0.1) ** 2) / 0.05
        weight = np.where(inside, np.clip(blob - 1.0, 0.0, 1.0), 0.0)
        ring = (r2 >= 1.0) & (r2 < 1.44)
        nrm = np.where(ring[..., None], np.dstack([u, v, np.full_like(u, 0.2)]) / np.sqrt(r2 + 0.04)[..., None],
                       nrm)
        weight = np.where(ring, 1.0, weight).astype(np.float32)
        mask = np.where(ring, 0.5 * (1.0 - (np.sqrt(r2) - 1.0) / 0.2), mask)
        if person:
            # the person scope: hair around the head and the shoulders below it, relit by the shading ratio
            # (weight 1) with the matte as mask -- 97 % of the frame (a heavy case)
            body = ((r2 >= 1.0) & (r2 < 2.4)) | ((v < -0.7) & (np.abs(u) < 1.4 + 0.8 * (-0.7 - v)))
            nb = np.dstack([0.4 * u, 0.4 * v, np.ones_like(u)])
            nrm = np.where(body[..., None], nb / np.linalg.norm(nb, axis=-1, keepdims=True), nrm)
            weight = np.where(body, 1.0, weight).astype(np.float32)
            mask = np.where(body, 1.0, mask)
        neps = np.full(3, 0.02)
    return RenderMaps(image=img, albedo=np.repeat(rho, 3, 2).astype(np.float32),
                         normals=nrm.astype(np.float32), b=b, mask=np.clip(mask, 0, 1).astype(np.float32),
                         source_lighting=src, eps=np.full(3, 0.02), chroma=np.array([1.1, 1.0, 0.9]),
                         face_width=0.7 * n, mode="eq22" if hybrid else "ratio", ratio_weight=weight,
                         normal_eps=neps)


def lighting(k: int) -> np.ndarray:
    L = np.zeros((9, 3))
    L[0] = 2.0
    L[1:4] = 0.8 * np.array([np.cos(0.3 * k), np.sin(0.3 * k), 1.0])[[2, 1, 0], None]
    return L


def _median_ms(fn, frames: int) -> float:
    fn(0)                                  # warm-up
    t = []
    for k in range(1, frames + 1):
        t0 = time.perf_counter()
        fn(k)
        t.append(time.perf_counter() - t0)
    return 1000.0 * float(np.median(t))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", default=str(ROOT / "benchmarks" / "results" / "render.json"))
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument("--numpy-frames", type=int, default=3)
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args(argv)

    from relight_app.render.renderer import Renderer

    r = Renderer()
    info = r.ctx.info
    modes = (("ratio", "ratio"), ("eq22", "eq22"), ("hybrid", "eq22"), ("person", "eq22"))
    rounds = {(n, name): {"gl_ms": [], "gl_read_ms": [], "upload_ms": []} for n in SIZES for name, _ in modes}
    numpy_ms = {}
    for k_round in range(args.rounds):
        for n in SIZES:
            for name, mode in modes:
                maps = synthetic_maps(n, hybrid=name in ("hybrid", "person"), person=name == "person")
                t0 = time.perf_counter()
                r.upload(maps)
                r.ctx.finish()
                got = rounds[(n, name)]
                got["upload_ms"].append(1000.0 * (time.perf_counter() - t0))
                got["gl_ms"].append(_median_ms(lambda k: r.render(lighting(k), mode=mode, read=False), args.frames))
                got["gl_read_ms"].append(_median_ms(lambda k: r.render(lighting(k), mode=mode), args.frames))
                if k_round == 0:
                    sigma, radius = detail_kernel(maps.face_width)
                    detail = gaussian_detail(sanitize(maps).image, sigma, radius)
                    numpy_ms[(n, name)] = _median_ms(
                        lambda k: reference.render(maps, lighting(k), mode=mode, detail_ratio=detail),
                        args.numpy_frames)
        print(f"round {k_round + 1}/{args.rounds}: " + "  ".join(
            f"{n} {name} {rounds[(n, name)]['gl_ms'][-1]:.1f}" for n in SIZES for name, _ in modes), flush=True)
    results = []
    all_met = True
    for n in SIZES:
        row = {"size": n}
        for name, _ in modes:
            got = rounds[(n, name)]
            gl, gl_read = float(np.median(got["gl_ms"])), float(np.median(got["gl_read_ms"]))
            npy = numpy_ms[(n, name)]
            met_time = gl <= GOALS_MS[n]
            met_speed = npy / gl >= SPEEDUP_GOAL
            row[name] = {"gl_ms": gl, "gl_read_ms": gl_read, "numpy_ms": npy, "speedup": npy / gl,
                         "speedup_with_read": npy / gl_read, "goal_ms": GOALS_MS[n],
                         "upload_ms": float(np.median(got["upload_ms"])),
                         "gl_ms_rounds": [round(v, 2) for v in got["gl_ms"]],
                         "gl_ms_min": min(got["gl_ms"]), "gl_ms_max": max(got["gl_ms"]),
                         "time_goal_met": met_time, "speedup_goal_met": met_speed}
            all_met &= met_time and met_speed
            print(f"{n:5d}^2 {name:6s} GL {gl:8.2f} ms ({min(got['gl_ms']):.1f}-{max(got['gl_ms']):.1f})  "
                  f"GL+read {gl_read:8.2f} ms  numpy {npy:9.1f} ms  "
                  f"x{npy / gl:6.1f}  goal <= {GOALS_MS[n]:.0f} ms: {'met' if met_time else 'NOT met'}; "
                  f">= {SPEEDUP_GOAL:.0f}x: {'met' if met_speed else 'NOT met'}", flush=True)
        results.append(row)
    r.release()
    print("all goals met" if all_met else "some goals NOT met")
    out = {
        "benchmark": "render", "command": " ".join([Path(sys.argv[0]).name] + (argv or sys.argv[1:])),
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                    "gl_renderer": info.get("GL_RENDERER"), "gl_version": info.get("GL_VERSION"),
                    "load_average_1_5_15": [round(v, 2) for v in os.getloadavg()]},
        "frames": args.frames, "numpy_frames": args.numpy_frames, "rounds": args.rounds, "view": "relit, detail on",
        "goals": {"gl_ms": GOALS_MS, "speedup": SPEEDUP_GOAL}, "all_goals_met": bool(all_met),
        "results": results,
    }
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
