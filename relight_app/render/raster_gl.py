"""GL rasterizer for "put the posed model into the photo"; same result as :func:`solver.raster.rasterize`.

The triangles are drawn orthographically in photo pixel coordinates (pixel centres at integers, row 0
at the top) into float32 colour attachments: the interpolated attributes (RGBA32F, four per pass), the
interpolated depth (R32F) and the triangle id + 1 (R32I, from ``gl_PrimitiveID``), with a depth test
that keeps the largest depth toward the viewer, no culling, no blending and no multisampling.
Interpolation is linear in screen space (w = 1; see ``shaders/raster.vert`` for why the varyings are
not ``noperspective``), i.e. barycentric as in the reference.

Attributes beyond the first four are drawn in further passes (four per pass) that keep, per pixel,
only the fragment of the triangle that won the first pass, so every attribute comes from one triangle.
Images larger than the GL size limits (or than ``max_tile``) are drawn tile by tile, each tile with
its own projection.

Differences from the reference are confined to pixel centres on (or within the GL rasterizer's
sub-pixel precision of, 1/256 px on Mesa) a triangle edge: GL's fill rule gives such a centre to one
side of an edge where the reference's tolerance gives it to both (and the depth test picks one).
"""

from __future__ import annotations

import moderngl
import numpy as np

from solver.raster import Raster

from .gl import load_shader, standalone_context

#: Default upper bound on the tile side: beyond it the framebuffer (24 bytes a pixel + depth) gets big.
DEFAULT_MAX_TILE = 4096


def _with_defines(source: str, *defines: str) -> str:
    """``source`` with ``#define`` lines inserted after its ``#version`` line."""
    head, sep, rest = source.partition("\n")
    if not head.startswith("#version"):
        raise ValueError("shader source must start with a #version line")
    return head + sep + "".join(f"#define {d}\n" for d in defines) + rest


def _empty(H: int, W: int, A: int) -> Raster:
    return Raster(np.zeros((H, W), dtype=bool), np.full((H, W), -np.inf, dtype=np.float32),
                  np.zeros((H, W, A), dtype=np.float32), -np.ones((H, W), dtype=np.int32))


class GLRasterizer:
    """Rasterize triangles with OpenGL; call it like :func:`solver.raster.rasterize`.

    Parameters
    ----------
    ctx : moderngl.Context, optional
        The context to draw with (e.g. one made from Qt's current GL context); this thread's
        standalone EGL context when None.
    max_tile : int, optional
        Largest tile side in pixels; the image is drawn in tiles of at most this size (always capped
        by the context's max viewport, renderbuffer and texture sizes).

    Use it in the thread whose context it holds. A call leaves the context's framebuffer binding and
    enable flags as it found them (``ctx.scope``), but sets ``ctx.depth_func`` to ``"<"``. The depth test
    runs on the context's default depth renderbuffer (24-bit on Mesa) over the depth range of the
    call's vertices; the depth returned is the interpolated float32 value, not the buffer's.
    """

    def __init__(self, ctx=None, *, max_tile: int | None = None):
        self._mgl = moderngl
        self.ctx = standalone_context() if ctx is None else ctx
        info = self.ctx.info
        limit = min(int(min(info["GL_MAX_VIEWPORT_DIMS"])), int(info["GL_MAX_RENDERBUFFER_SIZE"]),
                    int(info["GL_MAX_TEXTURE_SIZE"]))
        want = DEFAULT_MAX_TILE if max_tile is None else int(max_tile)
        if want < 1:
            raise ValueError(f"max_tile must be >= 1, got {max_tile}")
        self.max_tile = min(want, limit)
        vert, frag = load_shader("raster.vert"), load_shader("raster.frag")
        with self.ctx:
            self._prog_first = self.ctx.program(vertex_shader=vert, fragment_shader=frag)
            self._prog_match = self.ctx.program(vertex_shader=vert,
                                                fragment_shader=_with_defines(frag, "MATCH_TRIANGLE"))
        self._targets = None      # (size, objects) of the last tile size used

    # ------------------------------------------------------------------ framebuffers
    def _framebuffers(self, size):
        if self._targets is not None and self._targets[0] == size:
            return self._targets[1]
        self._release_targets()
        ctx, mgl = self.ctx, self._mgl
        attr = ctx.texture(size, 4, dtype="f4")
        depth = ctx.texture(size, 1, dtype="f4")
        ids = ctx.texture(size, 1, dtype="i4")
        for t in (attr, depth, ids):
            t.filter = (mgl.NEAREST, mgl.NEAREST)
        zbuf = ctx.depth_renderbuffer(size)
        main = ctx.framebuffer([attr, depth, ids], zbuf)
        extra = ctx.framebuffer([attr])
        objs = {"attr": attr, "depth": depth, "ids": ids, "zbuf": zbuf, "main": main, "extra": extra}
        self._targets = (size, objs)
        return objs

    def _release_targets(self):
        if self._targets is not None:
            objs = self._targets[1]
            for k in ("main", "extra", "attr", "depth", "ids", "zbuf"):
                objs[k].release()
            self._targets = None

    def release(self):
        """Free the GL objects (programs, framebuffers); the rasterizer is unusable afterwards."""
        with self.ctx:
            self._release_targets()
            self._prog_first.release()
            self._prog_match.release()

    # ------------------------------------------------------------------ drawing
    def __call__(self, xy, depth, triangles, shape, attributes=None) -> Raster:
        """Rasterize triangles into an image of ``shape = (H, W)``; see :func:`solver.raster.rasterize`.

        xy : (N, 2) vertex positions in photo pixel coordinates (x, y); depth : (N,) toward the viewer
        (larger is closer); triangles : (T, 3) vertex indices; attributes : (N, A) or None.
        """
        xy = np.asarray(xy, dtype=np.float64)
        depth = np.asarray(depth, dtype=np.float64)
        tri = np.asarray(triangles, dtype=np.int64)
        if tri.size == 0:
            tri = tri.reshape(0, 3)
        if xy.size == 0:
            xy = xy.reshape(0, 2)
        if xy.ndim != 2 or xy.shape[1] != 2:
            raise ValueError(f"xy must be (N, 2), got shape {xy.shape}")
        if tri.ndim != 2 or tri.shape[1] != 3:
            raise ValueError(f"triangles must be (T, 3), got shape {tri.shape}")
        H, W = int(shape[0]), int(shape[1])
        N = xy.shape[0]
        if depth.shape != (N,):
            raise ValueError(f"xy has {N} vertices but depth has shape {depth.shape}")
        if attributes is None:
            attr = np.zeros((N, 0))
        else:
            attr = np.asarray(attributes, dtype=np.float64)
            if attr.ndim != 2 or attr.shape[0] != N:
                raise ValueError(f"attributes must be (N={N}, A), got shape {attr.shape}")
        A = attr.shape[1]
        if tri.size and (tri.min() < 0 or tri.max() >= N):
            raise ValueError(f"triangle vertex indices must lie in [0, {N}), got [{tri.min()}, {tri.max()}]")
        if H <= 0 or W <= 0:
            return _empty(max(H, 0), max(W, 0), A)

        # Triangles with a vertex that is not finite (in float32) cover nothing, as in the reference;
        # so do triangles entirely outside the image, which are left out here to save drawing.
        finite = np.isfinite(xy.astype(np.float32)).all(1) & np.isfinite(depth.astype(np.float32))
        keep = finite[tri].all(1)
        if keep.any():
            P = xy[tri[keep]]
            lo, hi = P.min(1), P.max(1)
            inside = (hi[:, 0] >= -0.5) & (lo[:, 0] <= W - 0.5) & (hi[:, 1] >= -0.5) & (lo[:, 1] <= H - 0.5)
            keep[np.nonzero(keep)[0][~inside]] = False
        kept = np.nonzero(keep)[0]
        if kept.size == 0:
            return _empty(H, W, A)
        tri_k = tri[kept]
        used = np.unique(tri_k)

        # Depth and attributes relative to their centre: float32 then only carries what varies.
        # The centres are float32 numbers, so adding them back in float32 rounds only once.
        d_used = depth[used]
        d_mid = np.float32(0.5 * (d_used.min() + d_used.max()))
        half = float(max(d_used.max() - d_mid, d_mid - d_used.min()))
        margin = 0.01 * half if half > 0 else 1.0
        depth_range = (-half - margin, half + margin)
        a_used = attr[used]
        a_mid = np.where(np.isfinite(a_used), a_used, 0.0).mean(0).astype(np.float32)
        n_groups = (A + 3) // 4

        ctx = self.ctx
        tile_w, tile_h = min(W, self.max_tile), min(H, self.max_tile)
        # which tiles any kept triangle's bounding box touches
        P = xy[tri_k]
        bb_lo, bb_hi = P.min(1), P.max(1)

        cov_ids = np.zeros((H, W), dtype=np.int32)
        out_depth = np.zeros((H, W), dtype=np.float32)
        out_attr = np.zeros((H, W, A), dtype=np.float32)

        with ctx:
            pos = np.empty((N, 3), dtype=np.float32)
            pos[:, :2] = xy
            pos[:, 2] = depth - np.float64(d_mid)
            pos[~finite] = 0.0
            buffers = [ctx.buffer(pos.tobytes()), ctx.buffer(tri_k.astype(np.uint32).tobytes())]
            vbo, ibo = buffers
            vaos = []
            try:
                for g in range(max(n_groups, 1)):
                    prog = self._prog_first if g == 0 else self._prog_match
                    content = [(vbo, "2f 1f", "in_xy", "in_depth")]
                    if A:
                        block = np.zeros((N, 4), dtype=np.float32)
                        cols = slice(4 * g, min(4 * g + 4, A))
                        block[:, :cols.stop - cols.start] = attr[:, cols] - a_mid[cols].astype(np.float64)
                        abuf = ctx.buffer(block.tobytes())
                        buffers.append(abuf)
                        content.append((abuf, "4f", "in_attr"))
                    vaos.append(ctx.vertex_array(prog, content, index_buffer=ibo, index_element_size=4))
                for prog in (self._prog_first, self._prog_match):
                    prog["u_depth_range"].value = depth_range
                self._prog_match["u_triangle_ids"].value = 0

                for y0 in range(0, H, tile_h):
                    th = min(tile_h, H - y0)
                    for x0 in range(0, W, tile_w):
                        tw = min(tile_w, W - x0)
                        if not ((bb_hi[:, 0] >= x0 - 0.5) & (bb_lo[:, 0] <= x0 + tw - 0.5)
                                & (bb_hi[:, 1] >= y0 - 0.5) & (bb_lo[:, 1] <= y0 + th - 0.5)).any():
                            continue
                        rows = slice(y0, y0 + th)
                        cols_ = slice(x0, x0 + tw)
                        self._draw_tile(vaos, (x0, y0), (tw, th), (tile_w, tile_h), A,
                                        cov_ids[rows, cols_], out_depth[rows, cols_], out_attr[rows, cols_])
            finally:
                for v in vaos:
                    v.release()
                for b in buffers:
                    b.release()

        cov = cov_ids > 0
        triangle = np.where(cov, kept.astype(np.int32)[cov_ids - 1], np.int32(-1))
        depth_out = np.where(cov, out_depth + d_mid, np.float32(-np.inf))
        if A:
            out_attr = np.where(cov[..., None], out_attr + a_mid, np.float32(0.0))
        return Raster(cov, depth_out, out_attr, triangle)

    def _draw_tile(self, vaos, origin, size, fb_size, A, ids_out, depth_out, attr_out):
        """Draw one tile and write its results (views of the output arrays, top row first)."""
        ctx, mgl = self.ctx, self._mgl
        t = self._framebuffers(fb_size)
        tw, th = size
        vp = (0, 0, tw, th)
        for prog in (self._prog_first, self._prog_match):
            prog["u_origin"].value = tuple(float(v) for v in origin)
            prog["u_size"].value = (float(tw), float(th))

        main, extra = t["main"], t["extra"]
        main.viewport = extra.viewport = vp
        ctx.depth_func = "<"

        def read(fb, attachment, components, dtype):
            # GL's row 0 is the bottom of the viewport, i.e. the tile's last photo row
            data = fb.read(viewport=vp, components=components, attachment=attachment, dtype=dtype)
            return np.frombuffer(data, dtype=np.dtype(dtype)).reshape(th, tw, components)[::-1]

        # clears and reads bind the framebuffer too, so they stay inside the scopes, which restore
        # the caller's framebuffer and enable flags on exit
        with ctx.scope(main, enable_only=mgl.DEPTH_TEST):
            main.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
            vaos[0].render(mgl.TRIANGLES)
            ids_out[...] = read(main, 2, 1, "i4")[..., 0]
            depth_out[...] = read(main, 1, 1, "f4")[..., 0]
            if A:
                attr_out[:, :, :min(4, A)] = read(main, 0, 4, "f4")[..., :min(4, A)]
        for g in range(1, len(vaos) if A else 0):
            with ctx.scope(extra, enable_only=mgl.NOTHING):
                t["ids"].use(location=0)
                extra.clear(0.0, 0.0, 0.0, 0.0)
                vaos[g].render(mgl.TRIANGLES)
                n = min(4, A - 4 * g)
                attr_out[:, :, 4 * g:4 * g + n] = read(extra, 0, 4, "f4")[..., :n]
