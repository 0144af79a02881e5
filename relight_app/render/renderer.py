"""Interactive GL renderer of the relit photo; same result as :func:`relight_app.render.reference.render`.

The maps (:class:`solver.relight.RenderMaps`) are uploaded once (:meth:`Renderer.upload`) into
RGBA32F textures, sanitised as the reference does (:func:`solver.relight.maps.sanitize`):

* ``image``   rgb photo, a = effective mask;   ``albedo`` rgb albedo, a = b9;
* ``b0``, ``b1`` SH basis values b1..b4, b5..b8;
* ``normals`` rgb, a = the per-upload source part of the shading ratio on the normals,
  ``max(E(n; w . l_s), 0) + w . eps`` (:func:`solver.relight.shading_ratio.relight_normal_ratio`);
* ``blur``    the Gaussian-blurred photo G(I) of the detail ratio (Sec. 7.1), computed at upload by two
  1-D passes of ``shaders/blur.frag`` (rows, then columns) into float textures;
* ``ratio``   rgb K = I / (max(b.l_s, 0) + eps), the per-upload source part of Eq. 16, a = b9;
* ``weight``  the ratio weight (one channel).

A frame (:meth:`Renderer.render`) draws ``shaders/relight_frame.frag`` block by block: at upload the
maps are cut into square blocks of texels (:func:`classify_blocks`), each classed by what its face
pixels need -- none (outside the face: the shader's cheap photo variant, the ``original`` view, which
is what every view but ``mask`` shows there), Eq. 22 / Eq. 16 alone (ratio weight 0), the shading ratio
on the normals alone (ratio weight 1, most of a hybrid face) or both -- and every frame draws each class's
blocks, mapped to output pixels and merged into rectangles (``shaders/relight_rect.vert``), with a
program compiled for that class only (llvmpipe runs both sides of every ``if``, so a program holding
all paths costs their sum on every pixel; compile-time variants also drop the resampling, the flip and
the display transfer when a frame does not need them). The pixels are those of one program over the
whole frame. The target lighting is the only per-frame data (27 floats of uniforms, 9 of its luminance, 3 of tint), so
relighting never touches a texture (``upload_count`` counts texture uploads). Frames render offscreen into an RGBA32F framebuffer
and are read back as H x W x 3 float32 (rows top first), or are drawn into a caller's framebuffer
(:meth:`Renderer.render_to`, e.g. Qt's ``ctx.detect_framebuffer()``; rows flipped so the photo's top
is at the top of the screen).

Sizes: the maps must fit the context's texture size limit (``GL_MAX_TEXTURE_SIZE``, 16384 on Mesa
llvmpipe; :meth:`Renderer.fits`; larger maps make :meth:`Renderer.upload` raise
:class:`~solver.errors.RelightError`, the textures are not tiled). :func:`render_image` is the one call
for one-shot rendering (CLI export, app): GL when a context exists and the maps fit, else the numpy
reference, or either one by name. The
output of :meth:`render` may be any size (``size=(w, h)``, nearest-sampled like the reference): it is
drawn and read back in tiles of at most ``max_tile`` pixels a side.
"""

from __future__ import annotations

import dataclasses

import moderngl
import numpy as np

from relight_app.state.views import VIEWS, sample_index, split_column
from solver.errors import RelightError
from solver.lighting import LUMINANCE
from solver.relight import RenderMaps
from solver.relight.eq22 import DETAIL_EPS, DETAIL_MAX, MAX_RADIUS, detail_kernel, gaussian_kernel
from solver.relight.maps import sanitize
from solver.relight.shading_ratio import RATIO_MAX, ratio_tint
from solver.sh import sh_basis

from . import reference
from .gl import gl_available, load_shader, standalone_context

#: Default largest side of the offscreen framebuffer tile.
DEFAULT_MAX_TILE = 4096
#: Smallest side of the blocks of texels classified at upload (larger maps get larger blocks, at most
#: :data:`MAX_BLOCKS` a side).
BLOCK = 16
MAX_BLOCKS = 256
#: Block classes (:func:`classify_blocks`): no face pixel; ratio weight 0 on all face pixels; 1 on all; mixed.
NO_FACE, MODEL_ONLY, RATIO_ONLY, MIXED = 0, 1, 2, 3
#: Added to a block's class where some pixel takes the edge-aware change of light beyond the face.
WITH_FIELD = 4


def classify_blocks(mask: np.ndarray, ratio_weight: np.ndarray, block: int, field_weight=None) -> np.ndarray:
    """Class of each ``block`` x ``block`` square of texels (the last row/column of blocks may be
    smaller): :data:`NO_FACE` when no pixel has ``mask > 0``; else :data:`MODEL_ONLY` when
    ``ratio_weight`` is 0 on all its face pixels, :data:`RATIO_ONLY` when it is 1 on all of them, and
    :data:`MIXED` otherwise; plus :data:`WITH_FIELD` where ``field_weight`` (the edge-aware change's,
    :class:`solver.relight.edge_aware.RatioField`) is above 0 on a face pixel. Returns an int8 array of
    ceil(H / block) x ceil(W / block)."""
    H, W = mask.shape
    nr, nc = -(-H // block), -(-W // block)
    face = np.zeros((nr * block, nc * block), bool)
    face[:H, :W] = mask > 0
    k = np.zeros(face.shape, np.float32)
    k[:H, :W] = ratio_weight

    def per_block(a):
        return a.reshape(nr, block, nc, block).any(axis=(1, 3))

    has_face = per_block(face)
    some_model = per_block(face & (k < 1.0))
    some_ratio = per_block(face & (k > 0.0))
    cls = np.full((nr, nc), NO_FACE, np.int8)
    cls[has_face & ~some_ratio] = MODEL_ONLY
    cls[has_face & ~some_model] = RATIO_ONLY
    cls[has_face & some_model & some_ratio] = MIXED
    if field_weight is not None:
        g = np.zeros(face.shape, np.float32)
        g[:H, :W] = field_weight
        cls[has_face & per_block(face & (g > 0))] += WITH_FIELD
    return cls
_VIEWS = {v: i for i, v in enumerate(VIEWS)}


class Renderer:
    """Render relit frames with OpenGL; see the module docstring.

    Parameters
    ----------
    ctx : moderngl.Context, optional
        The context to draw with (e.g. ``moderngl.create_context()`` in Qt's current GL context); this
        thread's standalone EGL context when None.
    max_tile : int, optional
        Largest side of an offscreen tile (capped by the context's viewport/texture limits).
    block : int, optional
        Smallest side of the blocks of texels classified at upload (:func:`classify_blocks`; default
        :data:`BLOCK`); maps over ``block * MAX_BLOCKS`` a side get larger blocks.

    Use it in the thread whose context it holds. Calls leave the context's framebuffer binding and
    enable flags as they found them (``ctx.scope``).
    """

    def __init__(self, ctx=None, *, max_tile: int | None = None, block: int = BLOCK):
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
        if int(block) < 1:
            raise ValueError(f"block must be >= 1, got {block}")
        self.block = int(block)
        vert = load_shader("relight.vert")
        with self.ctx:
            self._blur = self.ctx.program(vertex_shader=vert, fragment_shader=load_shader("blur.frag"))
            self._blur_vao = self.ctx.vertex_array(self._blur, [])
        self.upload_count = 0
        self.maps: RenderMaps | None = None
        self._tex: dict = {}
        self._target = None            # (size, texture, framebuffer) of the offscreen tile
        self._units = {"u_image": 0, "u_albedo": 1, "u_b0": 2, "u_b1": 3, "u_normals": 4, "u_blur": 5,
                       "u_ratio": 6, "u_weight": 7, "u_fieldw": 8, "u_field0": 9, "u_field1": 10, "u_field2": 11}
        self._vert = load_shader("relight_rect.vert")
        self._blocks = None            # (block size, classes) of the uploaded maps (classify_blocks)
        self._geometry = {}            # draw key -> (vertex bytes, [(class, first, count)])
        self._vbo = None               # the rectangles' vertex buffer (sized at upload) ...
        self._vbo_key = None           # ... and the draw key whose rectangles it holds
        self._frag = load_shader("relight_frame.frag")
        self._variants = {}            # program key (see _variant) -> program
        self._vaos = {}                # program key -> vertex array over self._vbo
        self._constants = {}           # program key -> the maps whose constants it holds
        self._prog = None
        with self.ctx:
            self._variant((0, 1, 0, 3, 1, 0, 1, 1, 0))

    # ------------------------------------------------------------------ helpers
    _DEFINES = ("MODE", "DETAIL", "VIEW", "PATH", "RESAMPLE", "FLIP", "EXPOSURE", "GAMMA", "FIELD")

    def _variant(self, key: tuple):
        """Select (compiling on first use) the frame program of ``key``: the values of
        :attr:`_DEFINES` (see ``shaders/relight_frame.frag``)."""
        if key not in self._variants:
            head, sep, rest = self._frag.partition("\n")
            defines = "".join(f"#define {n} {int(v)}\n" for n, v in zip(self._DEFINES, key))
            self._variants[key] = self.ctx.program(vertex_shader=self._vert,       # caller holds ctx
                                                   fragment_shader=head + sep + defines + rest)
        self._prog = self._variants[key]
        return self._prog

    def _vao(self, key: tuple):
        """The vertex array of program ``key`` over the rectangles' vertex buffer."""
        if key not in self._vaos:
            self._vaos[key] = self.ctx.vertex_array(self._variants[key], [(self._vbo, "2f", "in_pos")])
        return self._vaos[key]

    def fits(self, maps_or_shape) -> bool:
        """Whether maps (or an ``(H, W)`` shape) fit this context's size limits (else :meth:`upload` raises)."""
        shape = getattr(maps_or_shape, "shape", maps_or_shape)
        H, W = (int(v) for v in tuple(shape)[:2])
        return max(H, W) <= self._fb_limit

    def _set(self, name, value, prog=None):
        prog = self._prog if prog is None else prog
        if name in prog:
            prog[name].value = value

    def _write(self, name, array, prog=None):
        prog = self._prog if prog is None else prog
        if name in prog:
            prog[name].write(np.ascontiguousarray(array, dtype=np.float32).tobytes())

    def _texture(self, data, linear: bool = False):
        """A new float32 texture holding ``data`` (H x W x C or H x W, row 0 = photo top); one upload.
        ``linear``: sampled bilinearly (else nearest)."""
        H, W = data.shape[:2]
        t = self.ctx.texture((W, H), data.shape[2] if data.ndim == 3 else 1,
                             np.ascontiguousarray(data, dtype=np.float32).tobytes(), dtype="f4")
        f = self._mgl.LINEAR if linear else self._mgl.NEAREST
        t.filter = (f, f)
        t.repeat_x = t.repeat_y = False
        self.upload_count += 1
        return t

    def _release_textures(self):
        for t in self._tex.values():
            t.release()
        self._tex = {}
        self._release_vbo()

    def _release_vbo(self):
        for vao in self._vaos.values():
            vao.release()
        self._vaos = {}
        if self._vbo is not None:
            self._vbo.release()
            self._vbo = self._vbo_key = None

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
            for prog in self._variants.values():
                prog.release()
            self._variants = {}
            for o in (self._blur_vao, self._blur):
                o.release()

    # ------------------------------------------------------------------ upload
    def upload(self, maps: RenderMaps) -> None:
        """Upload the maps (textures, once) and compute the blurred photo of the detail ratio."""
        mp = sanitize(maps)
        H, W = mp.shape
        if H < 1 or W < 1:
            raise ValueError(f"maps must be at least 1 x 1, got {H} x {W}")
        if not self.fits((H, W)):
            raise RelightError(f"the image ({W} x {H}) exceeds this GL context's size limit "
                               f"({self._fb_limit} px a side); render it with the numpy reference "
                               "(render_image(..., renderer='auto' or 'numpy'))")
        mgl = self._mgl
        # the source-lighting part of Eq. 16, constant per upload: K = I / (max(b.l_s, 0) + eps)
        source = mp.b.reshape(-1, 9) @ mp.source_lighting
        K = (mp.image.reshape(-1, 3) / (np.maximum(source, 0.0) + mp.eps[None, :])).astype(np.float32)
        K = np.where(np.isfinite(K), K, 0.0).reshape(H, W, 3)
        block = max(self.block, -(-max(H, W) // MAX_BLOCKS))
        classes = classify_blocks(mp.mask, mp.ratio_weight, block,
                                  None if mp.field is None else mp.field.weight)
        with self.ctx:
            self._release_textures()
            tex = {
                "u_image": self._texture(np.concatenate([mp.image, mp.mask[..., None]], axis=2)),
                "u_albedo": self._texture(np.concatenate([mp.albedo, mp.b[..., 8:9]], axis=2)),
                "u_b0": self._texture(mp.b[..., 0:4]),
                "u_b1": self._texture(mp.b[..., 4:8]),
                "u_normals": self._texture(np.concatenate([mp.normals, _source_shading(mp)[..., None]], axis=2)),
                "u_ratio": self._texture(np.concatenate([K, mp.b[..., 8:9]], axis=2)),
                "u_weight": self._texture(mp.ratio_weight),
            }
            field = mp.field
            if field is not None:              # the edge-aware change of light beyond the face
                c = field.coefficients
                tex["u_fieldw"] = self._texture(np.dstack([field.weight, field.support]))
                tex["u_field0"] = self._texture(c[..., 0:4], linear=True)
                tex["u_field1"] = self._texture(c[..., 4:8], linear=True)
                tex["u_field2"] = self._texture(np.dstack([c[..., 8:10], np.zeros(c.shape[:2] + (2,))]),
                                                linear=True)
            # Gaussian of the detail ratio: rows into tmp, columns into blur (float textures)
            sigma, radius = detail_kernel(mp.face_width)
            w = np.zeros(MAX_RADIUS + 1, np.float32)
            w[:radius + 1] = gaussian_kernel(sigma, radius)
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
            # every rectangle of a frame is a block or a merged run of blocks: 6 vertices of 2 floats
            self._vbo = self.ctx.buffer(reserve=classes.size * 6 * 2 * 4)
        self.maps = mp
        self.detail_kernel = (sigma, radius)
        self._blocks = (block, classes)
        self._geometry = {}

    # ------------------------------------------------------------------ frames
    def _prepare(self, lighting, mode, detail, view, split, exposure, gamma, out_size, flip):
        """Set up the programs of one frame; returns ``{block class: program key}``."""
        if self.maps is None:
            raise RelightError("no maps uploaded (call Renderer.upload first)")
        relight_mode = reference.check_options(self.maps.mode if mode is None else mode, view)
        L = relight_mode.target(self.maps, lighting)
        w, h = out_size
        tail = (int((w, h) != (self.maps.shape[1], self.maps.shape[0])), int(bool(flip)),
                int(exposure != 0), int(gamma != 1))
        m, d, v = int(relight_mode.defines["MODE"]), int(bool(detail)), _VIEWS[view]
        classes = (NO_FACE, MODEL_ONLY, RATIO_ONLY, MIXED)
        if view in ("original", "mask"):          # the same code on every pixel
            programs = dict.fromkeys(classes, (m, d, v, MIXED) + tail + (0,))
        else:
            # outside the face every other view shows the photo: the cheap "original" program
            cheap = (m, 0, _VIEWS["original"], MIXED) + tail + (0,)
            if view in ("relit", "split"):
                programs = {NO_FACE: cheap, MODEL_ONLY: (m, d, v, MODEL_ONLY) + tail + (0,),
                            RATIO_ONLY: (m, d, v, RATIO_ONLY) + tail + (0,), MIXED: (m, d, v, MIXED) + tail + (0,)}
            else:                                 # shading: no ratio weight; albedo, normals: no relight
                face = (m, d, v, MODEL_ONLY) + tail + (0,)
                programs = {NO_FACE: cheap, MODEL_ONLY: face, RATIO_ONLY: face, MIXED: face}
        # blocks taking the edge-aware change of light (relit views): the same programs with FIELD 1
        field = view in ("relit", "split")
        programs.update({c + WITH_FIELD: programs[c][:-1] + (int(field),) for c in classes})
        present = np.unique(self._blocks[1]) if len(set(programs.values())) > 1 else [NO_FACE]
        for key in dict.fromkeys(programs[int(c)] for c in present):
            self._setup(key, L, relight_mode.raw_target, split, exposure, gamma, out_size)
        return programs

    def _setup(self, key, L, raw_target, split, exposure, gamma, out_size):
        """Select the program of ``key`` and set its uniforms and textures for one frame."""
        w, h = out_size
        self._variant(key)
        if self._constants.get(key) is not self.maps:     # per-upload constants, once a program
            mp = self.maps
            self._set("u_src_size", (mp.shape[1], mp.shape[0]))
            self._write("u_eps", mp.eps)
            self._set("u_neps", float(np.dot(mp.normal_eps, LUMINANCE)))
            self._set("u_ratio_max", float(RATIO_MAX))
            self._set("u_detail_eps", float(DETAIL_EPS))
            self._set("u_detail_max", float(DETAIL_MAX))
            if mp.field is not None:
                y0, y1, x0, x1 = mp.field.box
                self._set("u_field_box", (int(x0), int(y0), int(x1), int(y1)))
            self._constants[key] = mp
        self._write("u_light", L)                       # the per-frame data: 27 floats ...
        mp = self.maps
        raw = L * (np.ones(3) if raw_target else mp.chroma)[None, :]
        self._write("u_lum_light", raw @ LUMINANCE)                                 # ... its luminance ...
        self._write("u_tint", ratio_tint(mp.mean_basis, raw, mp.source_lighting))   # ... and 3 of tint
        self._write("u_dl", (raw - mp.source_lighting) @ LUMINANCE)    # (and the field's change of light)
        self._set("u_split_col", split_column(split, w))
        self._set("u_out_size", (int(w), int(h)))
        self._set("u_exposure_scale", float(2.0 ** exposure))
        self._set("u_inv_gamma", float(1.0 / gamma) if gamma != 0 else 1.0)
        for name, unit in self._units.items():
            if name in self._prog and name in self._tex:
                self._prog[name].value = unit

    def _rectangles(self, out_size, tile, flip, programs):
        """The frame's rectangles in viewport pixels of ``tile = (x, y, w, h)`` (output pixels, row 0 =
        the photo's top): ``(vertex bytes, [(program key, first vertex, count)])``, cached per frame
        geometry. Block edges map to output pixels by :func:`~relight_app.state.views.sample_index`, the
        shader's own nearest-texel rule, so each output pixel is drawn by its texel's block."""
        w, h = out_size
        tx, ty, tw, th = tile
        key = (w, h, tile, flip, tuple(sorted(programs.items())))
        if key in self._geometry:
            return self._geometry[key]
        if len(set(programs.values())) == 1:
            rects = {programs[NO_FACE]: np.array([[0, 0, tw, th]], np.int64)}
        else:
            block, classes = self._blocks
            H, W = self.maps.shape
            oy = np.searchsorted(sample_index(h, H), np.minimum(np.arange(classes.shape[0] + 1) * block, H))
            ox = np.searchsorted(sample_index(w, W), np.minimum(np.arange(classes.shape[1] + 1) * block, W))
            order = list(dict.fromkeys(programs.values()))
            label = np.array([order.index(programs[c]) for c in range(2 * WITH_FIELD)])[classes]
            out = {k: [] for k in order}
            for i in range(classes.shape[0]):
                y0, y1 = oy[i], oy[i + 1]
                if y0 == y1:
                    continue
                row = label[i]
                cut = np.flatnonzero(np.diff(row)) + 1          # runs of blocks of one program
                starts = np.concatenate([[0], cut])
                ends = np.concatenate([cut, [row.size]])
                for s0, e0 in zip(starts, ends):
                    if ox[s0] < ox[e0]:
                        out[order[row[s0]]].append((ox[s0], y0, ox[e0], y1))
            rects = {}
            for k, r in out.items():
                r = np.array(r, np.int64).reshape(-1, 4) - np.array([tx, ty, tx, ty])
                r = np.stack([np.clip(r[:, 0], 0, tw), np.clip(r[:, 1], 0, th),
                              np.clip(r[:, 2], 0, tw), np.clip(r[:, 3], 0, th)], axis=1)
                r = r[(r[:, 0] < r[:, 2]) & (r[:, 1] < r[:, 3])]
                if flip:
                    r = np.stack([r[:, 0], th - r[:, 3], r[:, 2], th - r[:, 1]], axis=1)
                if len(r):
                    rects[k] = r
        verts, groups, first = [], [], 0
        for k, r in rects.items():
            x0, y0, x1, y1 = r.T
            v = np.stack([x0, y0, x1, y0, x0, y1, x1, y0, x1, y1, x0, y1], axis=1).reshape(-1, 2)
            verts.append(v.astype(np.float32))
            groups.append((k, first, len(v)))
            first += len(v)
        data = np.concatenate(verts).tobytes() if verts else b""
        self._geometry[key] = (key, data, groups)
        return self._geometry[key]

    def _draw(self, geometry, vw, vh, origin):
        """Draw one viewport (``vw`` x ``vh``): each program over its rectangles (:meth:`_rectangles`)."""
        key, data, groups = geometry
        if self._vbo_key != key:
            self._vbo.write(data)
            self._vbo_key = key
        for name, unit in self._units.items():
            if name in self._tex:
                self._tex[name].use(location=unit)
        for pk, first, count in groups:
            prog = self._variant(pk)
            prog["u_vsize"].value = (float(vw), float(vh))
            if "u_origin" in prog:
                prog["u_origin"].value = origin
            self._vao(pk).render(self._mgl.TRIANGLES, vertices=count, first=first)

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

    def render(self, lighting, *, mode: str | None = None, detail: bool = True, view: str = "relit",
               split: float = 0.5, exposure: float = 0.0, gamma: float = 1.0, size=None,
               read: bool = True):
        """One frame as H x W x 3 float32 (``size = (w, h)`` for another output size).

        With ``read=False`` the frame is drawn (and ``ctx.finish()``-ed) without reading it back; returns
        None (for timing). Arguments as :func:`relight_app.render.reference.render`.
        """
        mgl = self._mgl
        if self.maps is None:
            raise RelightError("no maps uploaded (call Renderer.upload first)")
        w, h = self._out_size(size)
        tw, th = min(w, self.max_tile), min(h, self.max_tile)
        out = np.empty((h, w, 3), np.float32) if read else None
        with self.ctx:
            programs = self._prepare(lighting, mode, detail, view, split, exposure, gamma, (w, h), False)
            _, _, fb = self._tile_target((tw, th))
            with self.ctx.scope(fb, enable_only=mgl.NOTHING):
                for y0 in range(0, h, th):
                    ch = min(th, h - y0)
                    for x0 in range(0, w, tw):
                        cw = min(tw, w - x0)
                        fb.viewport = (0, 0, cw, ch)
                        tile = self._rectangles((w, h), (x0, y0, cw, ch), False, programs)
                        self._draw(tile, cw, ch, (x0, y0))
                        if read:
                            data = fb.read(viewport=(0, 0, cw, ch), components=3, dtype="f4")
                            out[y0:y0 + ch, x0:x0 + cw] = np.frombuffer(data, np.float32).reshape(ch, cw, 3)
                if not read:
                    self.ctx.finish()
        return out

    def render_to(self, fbo, lighting, *, mode: str | None = None, detail: bool = True, view: str = "relit",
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
            programs = self._prepare(lighting, mode, detail, view, split, exposure, gamma, (w, h), True)
            geometry = self._rectangles((w, h), (0, 0, w, h), True, programs)
            with self.ctx.scope(fbo, enable_only=mgl.NOTHING):
                fbo.viewport = (x, y, w, h)
                self._draw(geometry, w, h, (-x, -y))


def _source_shading(mp: RenderMaps, rows: int = 256) -> np.ndarray:
    """H x W float32: ``max(E(n; w . l_s), 0) + w . eps`` over the maps' normals, the denominator of
    :func:`solver.relight.shading_ratio.relight_normal_ratio` (constant per upload), in bands of ``rows`` rows."""
    w = LUMINANCE
    ew = float(np.dot(mp.normal_eps, w))
    ls = mp.source_lighting @ w
    H, W = mp.shape
    out = np.empty((H, W), np.float32)
    for y in range(0, H, rows):
        n = mp.normals[y:y + rows].astype(np.float64)
        out[y:y + rows] = np.maximum(sh_basis(n) @ ls, 0.0) + ew
    return out


RENDERERS = ("auto", "gl", "numpy")
_thread = __import__("threading").local()


def _thread_renderer() -> Renderer:
    """This thread's :class:`Renderer` on its standalone context (made on first use)."""
    r = getattr(_thread, "renderer", None)
    if r is None:
        r = _thread.renderer = Renderer()
    return r


def render_image(maps: RenderMaps, lighting, *, renderer: str = "auto", **kw) -> np.ndarray:
    """One frame of ``maps`` under ``lighting`` (H x W x 3 float32), by GL or by the numpy reference.

    ``renderer``: ``"gl"`` (this thread's offscreen context; :class:`~solver.errors.RelightError` when
    there is none), ``"numpy"`` (:func:`relight_app.render.reference.render`) or ``"auto"`` (GL when a context
    exists, else the numpy reference; the two agree within 1/255). Maps larger than the GL size limit
    are rendered in overlapping tiles (:func:`_render_tiled`); a resized view (``size``) of such maps
    is left to the numpy reference under ``"auto"`` and refused under ``"gl"``. ``kw``: as
    :func:`relight_app.render.reference.render` (``mode``, ``detail``, ``view``, ...).
    The GL textures are freed afterwards (one-shot use; interactive callers keep a :class:`Renderer`).
    """
    if renderer not in RENDERERS:
        raise ValueError(f"renderer must be one of {RENDERERS}, got {renderer!r}")
    if renderer == "numpy":
        return reference.render(maps, lighting, **kw)

    if renderer == "auto" and not gl_available():
        return reference.render(maps, lighting, **kw)
    try:
        r = _thread_renderer()
    except RelightError:
        if renderer == "gl":
            raise
        return reference.render(maps, lighting, **kw)
    if not r.fits(maps.shape):
        if kw.get("size") is not None:           # a resized view of huge maps: the numpy reference
            if renderer == "gl":
                raise RelightError("maps beyond the GL size limit can be rendered by GL only at full size")
            return reference.render(maps, lighting, **kw)
        return _render_tiled(r, maps, lighting, **kw)
    return _render_once(r, maps, lighting, **kw)


def _render_once(r: Renderer, maps, lighting, **kw) -> np.ndarray:
    try:
        r.upload(maps)
        return r.render(lighting, **kw)
    finally:
        with r.ctx:
            r._release_textures()
            r.maps = None


def _crop(maps: RenderMaps, y0: int, y1: int, x0: int, x1: int) -> RenderMaps:
    field = maps.field
    if field is not None:                 # the same coefficients, their box in the tile's pixels
        fy0, fy1, fx0, fx1 = field.box
        field = dataclasses.replace(field, box=(fy0 - y0, fy1 - y0, fx0 - x0, fx1 - x0),
                                    weight=field.weight[y0:y1, x0:x1], support=field.support[y0:y1, x0:x1])
    return dataclasses.replace(
        maps, field=field, image=maps.image[y0:y1, x0:x1], albedo=maps.albedo[y0:y1, x0:x1],
        normals=maps.normals[y0:y1, x0:x1], b=maps.b[y0:y1, x0:x1], mask=maps.mask[y0:y1, x0:x1],
        ratio_weight=None if maps.ratio_weight is None else maps.ratio_weight[y0:y1, x0:x1],
        face_width=maps.face_width if maps.face_width is not None else _face_width(maps.mask))


def _face_width(mask) -> float | None:
    cols = np.nonzero(np.asarray(mask).max(axis=0) > 0)[0]
    return float(cols[-1] - cols[0] + 1) if cols.size else None


def _render_tiled(r: Renderer, maps: RenderMaps, lighting, *, split: float = 0.5, **kw) -> np.ndarray:
    """Maps larger than the GL limit: render overlapping tiles and keep each tile's interior.

    The tiles overlap by the detail Gaussian's radius (+1), so every kept pixel sees the same blur as
    in one full-size pass; the face's width (which sizes the Gaussian) and the split column are those of
    the whole image.
    """
    H, W = maps.shape
    face_width = maps.face_width if maps.face_width is not None else _face_width(maps.mask)
    _, radius = detail_kernel(face_width)
    margin = radius + 1
    step = r._fb_limit - 2 * margin
    if step < 16:
        raise RelightError("the GL size limit is too small to tile these maps")
    column = split_column(split, W)
    out = np.empty((H, W, 3), dtype=np.float32)
    for y in range(0, H, step):
        for x in range(0, W, step):
            y0, y1 = max(0, y - margin), min(H, y + step + margin)
            x0, x1 = max(0, x - margin), min(W, x + step + margin)
            tile_split = (column - x0) / (x1 - x0)       # the same split column, in tile pixels
            frame = _render_once(r, _crop(maps, y0, y1, x0, x1), lighting,
                                 split=float(np.clip(tile_split, 0.0, 1.0)), **kw)
            ye, xe = min(H, y + step), min(W, x + step)
            out[y:ye, x:xe] = frame[y - y0:ye - y0, x - x0:xe - x0]
    return out
