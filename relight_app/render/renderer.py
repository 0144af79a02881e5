"""Interactive GL renderer of the relit photo; same result as :func:`solver.render_ref.render`.

The maps (:class:`solver.render_ref.RenderMaps`) are uploaded once (:meth:`Renderer.upload`) into
RGBA32F textures, sanitised as the reference does (:func:`solver.render_ref.sanitize`):

* ``image``   rgb photo, a = effective mask;   ``albedo`` rgb albedo, a = b9;
* ``b0``, ``b1`` SH basis values b1..b4, b5..b8;  ``normals`` rgb;
* ``blur``    the Gaussian-blurred photo G(I) of the detail ratio (Sec. 7.1), computed at upload by two
  1-D passes of ``shaders/blur.frag`` (rows, then columns) into float textures.

A frame (:meth:`Renderer.render`) is one full-viewport triangle with ``shaders/relight_frame.frag``;
the target lighting is its only per-frame data (27 floats of uniforms), so relighting never touches a
texture (``upload_count`` counts texture uploads). Frames render offscreen into an RGBA32F framebuffer
and are read back as H x W x 3 float32 (rows top first), or are drawn into a caller's framebuffer
(:meth:`Renderer.render_to`, e.g. Qt's ``ctx.detect_framebuffer()``; rows flipped so the photo's top
is at the top of the screen).

Sizes: the maps must fit the context's texture size limit (``GL_MAX_TEXTURE_SIZE``, 16384 on Mesa
llvmpipe; larger maps raise :class:`~solver.errors.RelightError`, the textures are not tiled). The
output of :meth:`render` may be any size (``size=(w, h)``, nearest-sampled like the reference): it is
drawn and read back in tiles of at most ``max_tile`` pixels a side.
"""

from __future__ import annotations

import numpy as np

from solver.errors import RelightError
from solver import render_ref as ref

from .gl import load_shader, standalone_context

#: Default largest side of the offscreen framebuffer tile.
DEFAULT_MAX_TILE = 4096
_MODES = {m: i for i, m in enumerate(ref.MODES)}
_VIEWS = {v: i for i, v in enumerate(ref.VIEWS)}


class Renderer:
    """Render relit frames with OpenGL; see the module docstring.

    Parameters
    ----------
    ctx : moderngl.Context, optional
        The context to draw with (e.g. ``moderngl.create_context()`` in Qt's current GL context); this
        thread's standalone EGL context when None.
    max_tile : int, optional
        Largest side of an offscreen tile (capped by the context's viewport/texture limits).

    Use it in the thread whose context it holds. Calls leave the context's framebuffer binding and
    enable flags as they found them (``ctx.scope``).
    """

    def __init__(self, ctx=None, *, max_tile: int | None = None):
        import moderngl

        self._mgl = moderngl
        self.ctx = standalone_context() if ctx is None else ctx
        info = self.ctx.info
        self.max_texture_size = int(info["GL_MAX_TEXTURE_SIZE"])
        self._fb_limit = min(int(min(info["GL_MAX_VIEWPORT_DIMS"])), int(info["GL_MAX_RENDERBUFFER_SIZE"]),
                             self.max_texture_size)
        want = DEFAULT_MAX_TILE if max_tile is None else int(max_tile)
        if want < 1:
            raise ValueError(f"max_tile must be >= 1, got {max_tile}")
        self.max_tile = min(want, self._fb_limit)
        vert = load_shader("relight.vert")
        with self.ctx:
            self._blur = self.ctx.program(vertex_shader=vert, fragment_shader=load_shader("blur.frag"))
            self._blur_vao = self.ctx.vertex_array(self._blur, [])
        self.upload_count = 0
        self.maps: ref.RenderMaps | None = None
        self._tex: dict = {}
        self._target = None            # (size, texture, framebuffer) of the offscreen tile
        self._units = {"u_image": 0, "u_albedo": 1, "u_b0": 2, "u_b1": 3, "u_normals": 4, "u_blur": 5}
        self._vert = vert
        self._frag = load_shader("relight_frame.frag")
        self._variants = {}            # (mode, detail, view) -> (program, vertex array)
        self._constants = {}           # (mode, detail, view) -> the maps whose constants it holds
        self._prog = None
        self._vao = None
        with self.ctx:
            self._variant(0, 1, 0)

    # ------------------------------------------------------------------ helpers
    def _variant(self, mode: int, detail: int, view: int):
        """Select (compiling on first use) the frame program for one mode/detail/view combination."""
        key = (mode, detail, view)
        if key not in self._variants:
            head, sep, rest = self._frag.partition("\n")
            src = head + sep + f"#define MODE {mode}\n#define DETAIL {detail}\n#define VIEW {view}\n" + rest
            prog = self.ctx.program(vertex_shader=self._vert, fragment_shader=src)   # caller holds ctx
            self._variants[key] = (prog, self.ctx.vertex_array(prog, []))
        self._prog, self._vao = self._variants[key]
        return self._prog

    def _set(self, name, value, prog=None):
        prog = self._prog if prog is None else prog
        if name in prog:
            prog[name].value = value

    def _write(self, name, array, prog=None):
        prog = self._prog if prog is None else prog
        if name in prog:
            prog[name].write(np.ascontiguousarray(array, dtype=np.float32).tobytes())

    def _texture(self, data):
        """A new RGBA32F texture holding ``data`` (H x W x 4 float32, row 0 = photo top); one upload."""
        H, W = data.shape[:2]
        t = self.ctx.texture((W, H), 4, np.ascontiguousarray(data, dtype=np.float32).tobytes(), dtype="f4")
        t.filter = (self._mgl.NEAREST, self._mgl.NEAREST)
        t.repeat_x = t.repeat_y = False
        self.upload_count += 1
        return t

    def _release_textures(self):
        for t in self._tex.values():
            t.release()
        self._tex = {}

    def _release_target(self):
        if self._target is not None:
            self._target[2].release()
            self._target[1].release()
            self._target = None

    def release(self):
        """Free the GL objects; the renderer is unusable afterwards."""
        with self.ctx:
            self._release_textures()
            self._release_target()
            for prog, vao in self._variants.values():
                vao.release()
                prog.release()
            self._variants = {}
            for o in (self._blur_vao, self._blur):
                o.release()

    # ------------------------------------------------------------------ upload
    def upload(self, maps: ref.RenderMaps) -> None:
        """Upload the maps (textures, once) and compute the blurred photo of the detail ratio."""
        mp = ref.sanitize(maps)
        H, W = mp.shape
        if H < 1 or W < 1:
            raise ValueError(f"maps must be at least 1 x 1, got {H} x {W}")
        if max(H, W) > self._fb_limit:
            raise RelightError(f"the image ({W} x {H}) exceeds this GL context's size limit "
                               f"({self._fb_limit} px a side)")
        mgl = self._mgl
        z = np.zeros((H, W, 1), np.float32)
        with self.ctx:
            self._release_textures()
            tex = {
                "u_image": self._texture(np.concatenate([mp.image, mp.mask[..., None]], axis=2)),
                "u_albedo": self._texture(np.concatenate([mp.albedo, mp.b[..., 8:9]], axis=2)),
                "u_b0": self._texture(mp.b[..., 0:4]),
                "u_b1": self._texture(mp.b[..., 4:8]),
                "u_normals": self._texture(np.concatenate([mp.normals, z], axis=2)),
            }
            # Gaussian of the detail ratio: rows into tmp, columns into blur (float textures)
            sigma, radius = ref.detail_kernel(mp.face_width)
            w = np.zeros(ref.MAX_RADIUS + 1, np.float32)
            w[:radius + 1] = ref.gaussian_kernel(sigma, radius)
            self._write("u_weights", w, self._blur)
            self._set("u_radius", radius, self._blur)
            self._set("u_src", 0, self._blur)
            tmp = self.ctx.texture((W, H), 4, dtype="f4")
            blur = self.ctx.texture((W, H), 4, dtype="f4")
            try:
                for t in (tmp, blur):
                    t.filter = (mgl.NEAREST, mgl.NEAREST)
                for src, dst, direction in ((tex["u_image"], tmp, (1, 0)), (tmp, blur, (0, 1))):
                    fb = self.ctx.framebuffer([dst])
                    try:
                        with self.ctx.scope(fb, enable_only=mgl.NOTHING):
                            fb.viewport = (0, 0, W, H)
                            src.use(location=0)
                            self._set("u_dir", direction, self._blur)
                            self._blur_vao.render(mgl.TRIANGLES, vertices=3)
                    finally:
                        fb.release()
            finally:
                tmp.release()
            tex["u_blur"] = blur
            self._tex = tex
        self.maps = mp
        self.detail_kernel = (sigma, radius)

    # ------------------------------------------------------------------ frames
    def _prepare(self, lighting, mode, detail, view, split, exposure, gamma, out_size, flip):
        if self.maps is None:
            raise RelightError("no maps uploaded (call Renderer.upload first)")
        if mode not in _MODES:
            raise ValueError(f"mode must be one of {ref.MODES}, got {mode!r}")
        if view not in _VIEWS:
            raise ValueError(f"view must be one of {ref.VIEWS}, got {view!r}")
        w, h = out_size
        L = ref.target_lighting(self.maps, lighting, mode)
        prog = self._variant(_MODES[mode], int(bool(detail)), _VIEWS[view])
        key = (_MODES[mode], int(bool(detail)), _VIEWS[view])
        if self._constants.get(key) is not self.maps:     # per-upload constants, once a program
            mp = self.maps
            self._set("u_src_size", (mp.shape[1], mp.shape[0]))
            self._write("u_source", mp.source_lighting)
            self._write("u_eps", mp.eps)
            self._set("u_detail_eps", float(ref.DETAIL_EPS))
            self._set("u_detail_max", float(ref.DETAIL_MAX))
            self._constants[key] = mp
        self._write("u_light", L)                       # the per-frame data: 27 floats
        self._set("u_split_col", ref.split_column(split, w))
        self._set("u_out_size", (int(w), int(h)))
        self._set("u_flip", int(flip))
        self._set("u_use_exposure", int(exposure != 0))
        self._set("u_exposure_scale", float(2.0 ** exposure))
        self._set("u_use_gamma", int(gamma != 1))
        self._set("u_inv_gamma", float(1.0 / gamma) if gamma != 0 else 1.0)
        for name, unit in self._units.items():
            self._set(name, unit)
            self._tex[name].use(location=unit)

    def _tile_target(self, size):
        if self._target is not None and self._target[0] == size:
            return self._target
        self._release_target()
        t = self.ctx.texture(size, 4, dtype="f4")
        t.filter = (self._mgl.NEAREST, self._mgl.NEAREST)
        fb = self.ctx.framebuffer([t])
        self._target = (size, t, fb)
        return self._target

    def _out_size(self, size):
        H, W = self.maps.shape if self.maps is not None else (0, 0)
        if size is None:
            return W, H
        w, h = int(size[0]), int(size[1])
        if w < 1 or h < 1:
            raise ValueError(f"size must be at least (1, 1), got {size}")
        return w, h

    def render(self, lighting, *, mode: str = "ratio", detail: bool = True, view: str = "relit",
               split: float = 0.5, exposure: float = 0.0, gamma: float = 1.0, size=None,
               read: bool = True):
        """One frame as H x W x 3 float32 (``size = (w, h)`` for another output size).

        With ``read=False`` the frame is drawn (and ``ctx.finish()``-ed) without reading it back; returns
        None (for timing). Arguments as :func:`solver.render_ref.render`.
        """
        mgl = self._mgl
        if self.maps is None:
            raise RelightError("no maps uploaded (call Renderer.upload first)")
        w, h = self._out_size(size)
        tw, th = min(w, self.max_tile), min(h, self.max_tile)
        out = np.empty((h, w, 3), np.float32) if read else None
        with self.ctx:
            self._prepare(lighting, mode, detail, view, split, exposure, gamma, (w, h), False)
            _, _, fb = self._tile_target((tw, th))
            with self.ctx.scope(fb, enable_only=mgl.NOTHING):
                for y0 in range(0, h, th):
                    ch = min(th, h - y0)
                    for x0 in range(0, w, tw):
                        cw = min(tw, w - x0)
                        fb.viewport = (0, 0, cw, ch)
                        self._set("u_origin", (x0, y0))
                        self._vao.render(mgl.TRIANGLES, vertices=3)
                        if read:
                            data = fb.read(viewport=(0, 0, cw, ch), components=3, dtype="f4")
                            out[y0:y0 + ch, x0:x0 + cw] = np.frombuffer(data, np.float32).reshape(ch, cw, 3)
                if not read:
                    self.ctx.finish()
        return out

    def render_to(self, fbo, lighting, *, mode: str = "ratio", detail: bool = True, view: str = "relit",
                  split: float = 0.5, exposure: float = 0.0, gamma: float = 1.0, viewport=None) -> None:
        """Draw one frame into ``fbo`` (e.g. ``ctx.detect_framebuffer()`` of a Qt widget).

        The frame fills ``viewport = (x, y, w, h)`` (default: the whole framebuffer), nearest-sampled from
        the maps, photo top at the top. One draw, no tiling: the viewport must fit the GL limits.
        """
        mgl = self._mgl
        if viewport is None:
            viewport = (0, 0) + tuple(fbo.size)
        x, y, w, h = (int(v) for v in viewport)
        with self.ctx:
            self._prepare(lighting, mode, detail, view, split, exposure, gamma, (w, h), True)
            self._set("u_origin", (-x, -y))
            with self.ctx.scope(fbo, enable_only=mgl.NOTHING):
                fbo.viewport = (x, y, w, h)
                self._vao.render(mgl.TRIANGLES, vertices=3)
