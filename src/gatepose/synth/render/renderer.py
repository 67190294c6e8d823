"""The OpenGL renderer (moderngl, headless EGL): :class:`Renderer` turns a
:class:`~gatepose.synth.render.scene.Scene` into a
:class:`~gatepose.synth.render.scene.RenderResult` (how: :mod:`gatepose.synth.render`)."""

from __future__ import annotations

import threading

import numpy as np

from gatepose.camera import Camera
from gatepose.errors import MissingDependencyError
from gatepose.geometry import invert
from gatepose.synth.materials import Material
from gatepose.synth.render.mesh import _arena_soup, _box_soup, _gate_soup, _planar_uv
from gatepose.synth.render.scene import MAX_LIGHTS, RenderResult, Scene, Sensor
from gatepose.synth.render.sensor import _auto_gain, _exposure_grid, _noise_bank, _noise_params, sensor_response
from gatepose.synth.render.shaders import shader_source

__all__ = ["Renderer"]

_MAX_LAYERS = 64  # texture layers kept on the GL side (a whole texture bank stays resident)

class Renderer:
    """Renders :class:`Scene` s through ``camera`` (a :class:`gatepose.camera.Camera`).

    Args:
        camera: the real camera (size, ``K``, plumb-bob distortion).
        supersample: pass-1 resolution factor per axis, 1, 2 or 4 (box-filtered).
        msaa: 0 or 4: 4x multisampling of pass 1 (colour resolved by a box average of the
            samples; masks from a second, single-sample pass). Cheaper than
            ``supersample=2`` for similar edges.
        pinhole_scale: focal length of the pinhole canvas relative to the camera's; 1
            keeps the image centre at one canvas pixel per output pixel (the wide lens
            makes the canvas ~2.4x the output's pixels); 0.7 halves the fill cost.
        near_m, far_m: clip planes (m).

    The GL context, programs and framebuffers are created on first use and reused; a
    Renderer belongs to one thread (keep one per worker thread).
    """

    def __init__(self, camera: Camera, supersample: int = 2,
                 near_m: float = 0.05, far_m: float = 300.0, pinhole_scale: float = 1.0,
                 msaa: int = 0) -> None:
        if supersample not in (1, 2, 4):
            raise ValueError(f"supersample must be 1, 2 or 4, got {supersample}")
        if msaa not in (0, 4):
            raise ValueError(f"msaa must be 0 or 4, got {msaa}")
        self.msaa = int(msaa)
        if not 0.25 <= pinhole_scale <= 2.0:
            raise ValueError(f"pinhole_scale must be in [0.25, 2], got {pinhole_scale}")
        self.camera = camera
        self.supersample = int(supersample)
        self.pinhole_scale = float(pinhole_scale)
        self.near_m, self.far_m = float(near_m), float(far_m)
        self._gl = None
        self._build_maps()

    # ----------------------------------------------------------- camera geometry
    def _build_maps(self) -> None:
        """Per output pixel: its ray as a pinhole pixel; and the pinhole canvas."""
        cam = self.camera
        W, H = cam.width, cam.height
        u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
        pix = np.stack([u.ravel(), v.ravel()], axis=1)
        xy = cam.undistort_points(pix)
        r2 = np.sum(xy * xy, axis=1)
        back, _ = cam.project(np.c_[xy, np.ones(len(xy))], require_in_image=False)
        valid = (r2 < cam.r2_max) & np.all(np.abs(back - pix) < 1e-3, axis=1)
        if not np.all(valid):
            # Radial continuation beyond the monotonic radius (no ray in the model there).
            K = cam.K
            yd = (pix[:, 1] - K[1, 2]) / K[1, 1]
            xd = (pix[:, 0] - K[0, 2] - K[0, 1] * yd) / K[0, 0]
            rd = np.hypot(xd, yd)
            k1, k2, _, _, k3 = cam.dist
            rm2 = cam.r2_max if np.isfinite(cam.r2_max) else 4.0
            rm = np.sqrt(rm2) * 0.999
            rd_max = rm * (1 + k1 * rm ** 2 + k2 * rm ** 4 + k3 * rm ** 6)
            scale = rm * np.maximum(rd / max(rd_max, 1e-6), 1.0) / np.maximum(rd, 1e-12)
            cont = np.stack([xd, yd], axis=1) * scale[:, None]
            xy = np.where(valid[:, None], xy, cont)
        K = cam.K.copy()
        K[:2, :2] *= self.pinhole_scale  # < 1: a coarser canvas (faster, softer centre)
        up = K[0, 0] * xy[:, 0] + K[0, 1] * xy[:, 1]
        vp = K[1, 1] * xy[:, 1]
        margin = 3.0
        u0, v0 = np.floor(up.min()) - margin, np.floor(vp.min()) - margin
        Wp = int(np.ceil(up.max() - u0 + margin)) + 1
        Hp = int(np.ceil(vp.max() - v0 + margin)) + 1
        Wp += Wp % 2  # even, so the 2x2 mip level is an exact box average
        Hp += Hp % 2
        self.K_pinhole = np.array([[K[0, 0], K[0, 1], -u0], [0, K[1, 1], -v0], [0, 0, 1]])
        self.pinhole_size = (Wp, Hp)
        self.map_px = np.stack([up - u0, vp - v0], axis=1).reshape(H, W, 2).astype(np.float32)
        self.model_valid = valid.reshape(H, W)

    def projection_matrix(self) -> np.ndarray:
        """GL projection (4, 4) of camera-frame (OpenCV) points into the pinhole canvas.

        Window x = s (u + 0.5), y = s (v + 0.5) for pinhole pixel (u, v) (OpenCV centres),
        so OpenCV's integer pixel centre lands on GL's half-integer pixel centre.
        """
        Kp = self.K_pinhole
        Wp, Hp = self.pinhole_size
        n, f = self.near_m, self.far_m
        P = np.zeros((4, 4))
        P[0, 0] = 2 * Kp[0, 0] / Wp
        P[0, 1] = 2 * Kp[0, 1] / Wp
        P[0, 2] = 2 * (Kp[0, 2] + 0.5) / Wp - 1
        P[1, 1] = 2 * Kp[1, 1] / Hp
        P[1, 2] = 2 * (Kp[1, 2] + 0.5) / Hp - 1
        P[2, 2] = (f + n) / (f - n)
        P[2, 3] = -2 * f * n / (f - n)
        P[3, 2] = 1.0
        return P

    # --------------------------------------------------------------------- GL state
    def _ensure_gl(self):
        if self._gl is not None:
            return self._gl
        try:
            import moderngl
        except ImportError as e:  # pragma: no cover - moderngl is a core dependency here
            raise MissingDependencyError("rendering needs moderngl (pip install 'gatepose[synth]')") from e
        from gatepose.synth.textures import TEXTURE_SIZE

        ctx = moderngl.create_standalone_context(backend="egl")
        ctx.__enter__()  # current while building (several Renderers may share a thread)
        try:
            return self._build_gl(ctx, moderngl, TEXTURE_SIZE)
        finally:
            ctx.__exit__(None, None, None)

    def _build_gl(self, ctx, moderngl, TEXTURE_SIZE):
        Wp, Hp = self.pinhole_size
        s = self.supersample
        Ws, Hs = Wp * s, Hp * s
        W, H = self.camera.width, self.camera.height
        g = {"ctx": ctx, "thread": threading.get_ident()}
        g["prog"] = ctx.program(vertex_shader=shader_source("scene") % (MAX_LIGHTS, MAX_LIGHTS, MAX_LIGHTS),
                                fragment_shader=shader_source("shade"))
        g["prog_distort"] = ctx.program(vertex_shader=shader_source("quad"), fragment_shader=shader_source("distort"))
        # Pass 1: linear RGB (half float, HDR) with the packed gate/part id in alpha, and a
        # depth texture that pass 2 reads back as metric z.
        col = ctx.texture((Ws, Hs), 4, dtype="f2")
        col.filter = ((moderngl.LINEAR_MIPMAP_NEAREST, moderngl.LINEAR) if s > 1
                      else (moderngl.LINEAR, moderngl.LINEAR))
        col.repeat_x = col.repeat_y = False
        depth = ctx.depth_texture((Ws, Hs))
        depth.compare_func = ""
        depth.filter = (moderngl.NEAREST, moderngl.NEAREST)
        if self.msaa:
            g["fbo_ms"] = ctx.framebuffer([ctx.renderbuffer((Ws, Hs), 4, samples=self.msaa, dtype="f2")],
                                          ctx.depth_renderbuffer((Ws, Hs), samples=self.msaa))
            g["fbo_resolve"] = ctx.framebuffer([col])
            idt = ctx.texture((Ws, Hs), 4, dtype="f2")
            idt.filter = (moderngl.NEAREST, moderngl.NEAREST)
            g["fbo_main"] = ctx.framebuffer([idt], depth)
            g["prog_id"] = ctx.program(vertex_shader=shader_source("scene") % (MAX_LIGHTS, MAX_LIGHTS, MAX_LIGHTS),
                                       fragment_shader=shader_source("id"))
            g["prog_id"]["P"].write(self.projection_matrix().T.astype("f4").tobytes())
        else:
            idt = col  # the id rides in the colour's alpha
            g["fbo_main"] = ctx.framebuffer([col], depth)
        g["col"], g["depth"], g["id"] = col, depth, idt
        # Pass 2: the per-camera distortion map, output colour+id and depth.
        mp = ctx.texture((W, H), 2, data=self.map_px.tobytes(), dtype="f4")
        mp.filter = (moderngl.NEAREST, moderngl.NEAREST)
        g["map"] = mp
        g["out_col"] = ctx.texture((W, H), 4, dtype="f4")
        g["out_depth"] = ctx.texture((W, H), 1, dtype="f4")
        g["fbo_out"] = ctx.framebuffer([g["out_col"], g["out_depth"]])
        quad = np.array([-1, -1, 3, -1, -1, 3], dtype="f4")
        g["quad_vbo"] = ctx.buffer(quad.tobytes())
        g["quad_vao"] = ctx.vertex_array(g["prog_distort"], [(g["quad_vbo"], "2f", "in_xy")])
        pd = g["prog_distort"]
        pd["col_tex"].value, pd["depth_tex"].value, pd["map_tex"].value, pd["id_tex"].value = 0, 1, 2, 5
        pd["lod"].value = float(np.log2(s))
        pd["pin_size"].value = (float(Wp), float(Hp))
        pd["ss"].value = float(s)
        pd["near_far"].value = (self.near_m, self.far_m)
        pf = ctx.program(vertex_shader=shader_source("quad"), fragment_shader=shader_source("final"))
        g["prog_final"] = pf
        g["quad_vao_final"] = ctx.vertex_array(pf, [(g["quad_vbo"], "2f", "in_xy")])
        pf["col_tex"].value, pf["depth_tex"].value, pf["map_tex"].value, pf["noise_tex"].value = 0, 1, 2, 4
        pf["id_tex"].value = 5
        pf["lod"].value = float(np.log2(s))
        pf["pin_size"].value = (float(Wp), float(Hp))
        pf["ss"].value = float(s)
        pf["near_far"].value = (self.near_m, self.far_m)
        pf["out_h"].value = H
        g["final_bgra"] = ctx.texture((W, H), 4, dtype="f1")
        g["fbo_final"] = ctx.framebuffer([g["final_bgra"], g["out_depth"]])
        bank = _noise_bank(H, W)
        g["noise"] = ctx.texture((bank.shape[1], bank.shape[0]), 3, data=bank.tobytes(), dtype="f4")
        g["noise"].filter = (moderngl.NEAREST, moderngl.NEAREST)
        ys, xs = _exposure_grid(H, W)
        small = np.ascontiguousarray(self.map_px[ys, xs])
        g["small_shape"] = small.shape[:2]
        g["map_small"] = ctx.texture((small.shape[1], small.shape[0]), 2, data=small.tobytes(), dtype="f4")
        g["map_small"].filter = (moderngl.NEAREST, moderngl.NEAREST)
        g["fbo_small"] = ctx.framebuffer([ctx.texture((small.shape[1], small.shape[0]), 4, dtype="f4"),
                                          ctx.texture((small.shape[1], small.shape[0]), 1, dtype="f4")])
        g["buf_bgra"] = bytearray(W * H * 4)
        ts = TEXTURE_SIZE
        tex = ctx.texture_array((ts, ts, _MAX_LAYERS), 3, dtype="f1")
        tex.filter = (moderngl.LINEAR_MIPMAP_NEAREST, moderngl.LINEAR)
        tex.repeat_x = tex.repeat_y = True
        white = np.full((ts, ts, 3), 255, np.uint8)  # layer 0: untextured surfaces
        tex.write(white.tobytes(), viewport=(0, 0, 0, ts, ts, 1))
        tex.build_mipmaps()
        g["tex"], g["tex_keys"] = tex, ["<white>"] + [None] * (_MAX_LAYERS - 1)
        g["tex_age"] = []
        g["prog"]["P"].write(self.projection_matrix().T.astype("f4").tobytes())  # column-major
        g["prog"]["tex"].value = 3
        g["vbo"], g["vao"], g["vbo_cap"] = None, None, 0
        g["buf_col"] = bytearray(W * H * 16)
        g["buf_depth"] = bytearray(W * H * 4)
        self._gl = g
        return g

    def _bind_textures(self, g, keys: list[str]) -> dict:
        """Layers of the texture array holding ``keys``; textures stay resident, so the
        (costly) mipmap rebuild only happens when a new texture is first seen."""
        from gatepose.synth.textures import get_texture

        if len(keys) > _MAX_LAYERS - 1:
            raise ValueError(f"a scene may use at most {_MAX_LAYERS - 1} textures, got {len(keys)}")
        slots = g["tex_keys"]
        layer = {k: slots.index(k) for k in keys if k in slots}
        changed = False
        for k in keys:
            if k in layer:
                continue
            free = [i for i in range(1, _MAX_LAYERS) if slots[i] is None]
            if not free:  # evict the oldest layers this scene does not use
                free = [i for i in g["tex_age"] if slots[i] not in keys]
            i = free[0]
            img = get_texture(k)
            g["tex"].write(img.tobytes(), viewport=(0, 0, i, img.shape[1], img.shape[0], 1))
            slots[i] = k
            if i in g["tex_age"]:
                g["tex_age"].remove(i)
            g["tex_age"].append(i)
            layer[k] = i
            changed = True
        if changed:
            g["tex"].build_mipmaps()
        return layer

    def preload_textures(self, keys: list[str]) -> None:
        """Upload textures (keys of :func:`gatepose.synth.textures.get_texture`) now, with
        one mipmap build, instead of one rebuild per newly seen texture while rendering."""
        g = self._ensure_gl()
        keys = [k for k in dict.fromkeys(keys) if k not in g["tex_keys"]]
        with g["ctx"]:
            for i in range(0, len(keys), _MAX_LAYERS - 1):
                self._bind_textures(g, keys[i:i + _MAX_LAYERS - 1])

    # ---------------------------------------------------------------- geometry
    def _vertices(self, scene: Scene, g) -> np.ndarray:
        """Interleaved vertex data (N, 15) float32 in the camera frame."""
        T_c_w = invert(scene.T_w_c)
        keys: list[str] = []

        def key_of(mat: Material) -> str | None:
            if mat.texture is not None and mat.texture not in keys:
                keys.append(mat.texture)
            return mat.texture

        parts = []  # (pos_c, nrm_c, uv, material, gate_idx, part)

        def add(T_c_x, pos_l, nrm_l, uv, mat, gid, part):
            pos = pos_l @ T_c_x[:3, :3].T + T_c_x[:3, 3]
            nrm = nrm_l @ T_c_x[:3, :3].T
            parts.append((pos, nrm, uv, mat, key_of(mat), gid, part))

        for i, gate in enumerate(scene.gates):
            pos, nrm, fpart = _gate_soup(gate.model)
            T_c_g = T_c_w @ gate.T_w_g
            frame = fpart == 0
            for sel, mat in ((frame, gate.frame), (~frame, gate.stand)):
                if np.any(sel):
                    uv = _planar_uv(pos[sel], nrm[sel], mat.texture_scale_m)
                    add(T_c_g, pos[sel], nrm[sel], uv, mat, i, fpart[sel])
        if scene.arena is not None:
            a = scene.arena
            sx, sy, sz = a.size_xyz
            pos, nrm = _arena_soup((float(sx), float(sy), float(sz)))
            nz = nrm[:, 2]
            groups = ((nz < -0.5, a.floor), (nz > 0.5, a.ceiling), (np.abs(nz) <= 0.5, a.walls))
            for sel, mat in groups:
                uv = _planar_uv(pos[sel], nrm[sel], mat.texture_scale_m)
                add(T_c_w, pos[sel], nrm[sel], uv, mat, -1, np.full(int(sel.sum()), -1))
            for box in a.clutter:
                pos, nrm = _box_soup(box.size_xyz)
                uv = _planar_uv(pos, nrm, box.material.texture_scale_m)
                add(T_c_w @ box.T_w_o, pos, nrm, uv, box.material, -1, np.full(len(pos), -1))
        if scene.background is not None:
            # A camera-facing quad just before the far plane spanning the pinhole canvas.
            Wp, Hp = self.pinhole_size
            Kinv = np.linalg.inv(self.K_pinhole)
            z = self.far_m * 0.98
            c = np.array([[-0.5, -0.5], [Wp - 0.5, -0.5], [Wp - 0.5, Hp - 0.5], [-0.5, Hp - 0.5]])
            rays = np.c_[c, np.ones(4)] @ Kinv.T
            quad = rays * z
            uvq = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
            tri = np.array([0, 1, 2, 0, 2, 3])
            mat = Material((scene.background_gain,) * 3, scene.background, 1.0, emissive=True)
            parts.append((quad[tri], np.tile([0, 0, -1.0], (6, 1)), uvq[tri], mat, key_of(mat), -1,
                          np.full(6, -1)))
        layer = self._bind_textures(g, keys)
        rows = []
        for pos, nrm, uv, mat, key, gid, part in parts:
            n = len(pos)
            v = np.empty((n, 15), np.float32)
            v[:, 0:3] = pos
            v[:, 3:6] = nrm
            v[:, 6:9] = mat.albedo_rgb
            v[:, 9:11] = uv
            v[:, 11] = layer[key] if key is not None else 0
            v[:, 12] = 1.0 if mat.emissive else 0.0
            v[:, 13] = gid + 1
            v[:, 14] = np.asarray(part) + 1
            rows.append(v)
        return np.concatenate(rows) if rows else np.zeros((0, 15), np.float32)

    # ------------------------------------------------------------------ drawing
    def _draw(self, scene: Scene, final: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Pass 1 + pass 2. ``final=False``: linear colour (H, W, 3) float32 and aux
        (H, W, 2) float32 (packed id, depth). ``final=True``: the sensor runs in pass 2:
        BGRA (H, W, 4) uint8 (alpha = packed id) and depth (H, W) float32."""
        g = self._ensure_gl()
        if g["thread"] != threading.get_ident():
            raise RuntimeError("a Renderer must be used by the thread that created its GL context")
        with g["ctx"]:  # make this Renderer's context current
            self._pass1(scene, g)
            return self._pass2_final(scene, g) if final else self._pass2_linear(g)

    def _pass1(self, scene: Scene, g) -> None:
        import moderngl

        ctx = g["ctx"]
        verts = self._vertices(scene, g)
        data = verts.tobytes()
        if g["vbo"] is None or g["vbo_cap"] < len(data):
            if g["vbo"] is not None:
                g["vao"].release()
                if g.get("vao_id") is not None:
                    g["vao_id"].release()
                g["vbo"].release()
            cap = max(len(data), 1 << 16) * 2
            g["vbo"] = ctx.buffer(reserve=cap, dynamic=True)
            g["vbo_cap"] = cap
            g["vao"] = ctx.vertex_array(g["prog"], [(g["vbo"], "3f 3f 3f 2f 4f", "in_pos", "in_nrm",
                                                     "in_col", "in_uv", "in_misc")])
            if self.msaa:
                g["vao_id"] = ctx.vertex_array(g["prog_id"], [(g["vbo"], "3f 3f 3f 2f 4f", "in_pos", "in_nrm",
                                                               "in_col", "in_uv", "in_misc")], skip_errors=True)
        g["vbo"].write(data)
        nv = len(verts)
        prog = g["prog"]
        T_c_w = invert(scene.T_w_c)
        lp = np.zeros((MAX_LIGHTS, 3), "f4")
        lr = np.zeros((MAX_LIGHTS, 3), "f4")
        for i, li in enumerate(scene.lights):
            lp[i] = T_c_w[:3, :3] @ li.position_w + T_c_w[:3, 3]
            lr[i] = li.radiance_rgb
        prog["light_pos"].write(lp.tobytes())
        prog["light_rgb"].write(lr.tobytes())
        prog["ambient"].value = tuple(float(x) for x in scene.ambient_rgb)
        g["tex"].use(3)
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.disable(moderngl.CULL_FACE | moderngl.BLEND)
        if self.msaa:
            g["fbo_ms"].use()
            g["fbo_ms"].clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
            if nv:
                g["vao"].render(moderngl.TRIANGLES, vertices=nv)
            ctx.copy_framebuffer(g["fbo_resolve"], g["fbo_ms"])  # box average of the samples
        g["fbo_main"].use()
        g["fbo_main"].clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        if nv:
            g["vao_id" if self.msaa else "vao"].render(moderngl.TRIANGLES, vertices=nv)
        if self.supersample > 1:
            g["col"].build_mipmaps(0, int(np.log2(self.supersample)))
        ctx.disable(moderngl.DEPTH_TEST)
        g["col"].use(0)
        g["depth"].use(1)
        g["id"].use(5)

    def _pass2_linear(self, g) -> tuple[np.ndarray, np.ndarray]:
        import moderngl

        g["fbo_out"].use()
        g["map"].use(2)
        g["quad_vao"].render(moderngl.TRIANGLES, vertices=3)
        W, H = self.camera.width, self.camera.height
        g["fbo_out"].read_into(g["buf_col"], components=4, attachment=0, dtype="f4")
        g["fbo_out"].read_into(g["buf_depth"], components=1, attachment=1, dtype="f4")
        out = np.frombuffer(g["buf_col"], np.float32).reshape(H, W, 4)
        depth = np.frombuffer(g["buf_depth"], np.float32).reshape(H, W)
        return out[..., :3].copy(), np.stack([out[..., 3], depth], axis=-1)

    def _pass2_final(self, scene: Scene, g) -> tuple[np.ndarray, np.ndarray]:
        import moderngl

        sensor = scene.sensor
        if sensor.gain is None:  # auto exposure from the ~40x30 grid, same as sensor_response
            g["fbo_small"].use()
            g["map_small"].use(2)
            g["quad_vao"].render(moderngl.TRIANGLES, vertices=3)
            h, w = g["small_shape"]
            small = np.frombuffer(g["fbo_small"].read(components=4, attachment=0, dtype="f4"),
                                  np.float32).reshape(h * w, 4)
            gain = _auto_gain(small[:, :3].mean(axis=0, dtype=np.float64), sensor)
        else:
            gain = float(sensor.gain)
        pf = g["prog_final"]
        pf["gain"].value = gain
        pf["inv_gamma"].value = 1.0 / float(sensor.gamma)
        noisy = sensor.read_noise > 0 or sensor.shot_noise > 0
        pf["noise_on"].value = 1 if noisy else 0
        dy, dx, flip = _noise_params(sensor)
        pf["noise_off"].value = (dx, dy)
        pf["noise_flip"].value = 1 if flip else 0
        pf["noise_rs"].value = (float(sensor.read_noise) ** 2, float(sensor.shot_noise))
        g["fbo_final"].use()
        g["map"].use(2)
        g["noise"].use(4)
        g["quad_vao_final"].render(moderngl.TRIANGLES, vertices=3)
        W, H = self.camera.width, self.camera.height
        g["fbo_final"].read_into(g["buf_bgra"], components=4, attachment=0, dtype="f1")
        g["fbo_final"].read_into(g["buf_depth"], components=1, attachment=1, dtype="f4")
        bgra = np.frombuffer(g["buf_bgra"], np.uint8).reshape(H, W, 4).copy()
        depth = np.frombuffer(g["buf_depth"], np.float32).reshape(H, W).copy()
        return bgra, depth

    def _masks(self, aux: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        packed = np.rint(aux[..., 0]).astype(np.int32)
        gate = (packed // 4 - 1).astype(np.int16)
        part = (packed % 4 - 1).astype(np.int8)
        depth = aux[..., 1].astype(np.float32, copy=True)
        depth[depth > self.far_m * 0.9] = np.inf  # nothing drawn, or the background quad
        return gate, part, depth

    # ------------------------------------------------------------------- public
    def render_linear(self, scene: Scene) -> RenderResult:
        """Render without the sensor model: ``linear_rgb`` set, ``image_bgr`` from a fixed
        unit gain (no noise, no blur kernel)."""
        col, aux = self._draw(scene)
        gate, part, depth = self._masks(aux)
        img = sensor_response(col, Sensor(gain=1.0, gamma=scene.sensor.gamma))
        return RenderResult(img, gate, depth, part, col)

    def render(self, scene: Scene, keep_linear: bool = False) -> RenderResult:
        """Render ``scene`` to a :class:`RenderResult` (image through the sensor model).

        Fast path (``keep_linear=False``): the sensor runs in the GL distortion pass and
        only 8-bit pixels come back; a blur kernel is then convolved with the 8-bit image
        (as the thesis did). With ``keep_linear=True`` the linear image comes back and
        :func:`sensor_response` runs in numpy (kernel in linear light). Both use the same
        exposure grid and noise; pixels agree to a level or two of rounding.
        """
        if keep_linear or len(scene.gates) > 62:  # the 8-bit alpha holds ids of <= 62 gates
            col, aux = self._draw(scene)
            gate, part, depth = self._masks(aux)
            img = sensor_response(col, scene.sensor, scene.blur_kernel)
            return RenderResult(img, gate, depth, part, col if keep_linear else None)
        bgra, depth = self._draw(scene, final=True)
        gate, part, depth = self._masks(np.stack([bgra[..., 3].astype(np.float32), depth], axis=-1))
        img = np.ascontiguousarray(bgra[..., :3])
        if scene.blur_kernel is not None:
            import cv2

            img = cv2.filter2D(img, -1, scene.blur_kernel, borderType=cv2.BORDER_REFLECT)
        return RenderResult(img, gate, depth, part, None)

    def render_motion(self, scenes, weights=None, keep_linear: bool = False) -> RenderResult:
        """Physically based motion blur: average sub-frames in linear light.

        Args:
            scenes: sequence of :class:`Scene` s, the same world seen from the camera
                poses (and object poses) sampled over the exposure, in time order.
            weights: optional (n,) non-negative weights (default uniform: a box shutter).

        The sensor (gain, noise, gamma) and blur kernel of the middle scene are applied
        once to the average; masks and depth are those of the middle sub-frame (the
        instant the labels describe).
        """
        scenes = list(scenes)
        if not scenes:
            raise ValueError("render_motion needs at least one scene")
        w = np.ones(len(scenes)) if weights is None else np.asarray(weights, float).reshape(-1)
        if len(w) != len(scenes) or np.any(w < 0) or w.sum() <= 0:
            raise ValueError("weights must be (n,) non-negative with a positive sum")
        w = w / w.sum()
        mid = len(scenes) // 2
        acc = None
        aux_mid = None
        for i, sc in enumerate(scenes):
            col, aux = self._draw(sc)
            acc = col * np.float32(w[i]) if acc is None else acc + col * np.float32(w[i])
            if i == mid:
                aux_mid = aux
        gate, part, depth = self._masks(aux_mid)
        ref = scenes[mid]
        img = sensor_response(acc, ref.sensor, ref.blur_kernel)
        return RenderResult(img, gate, depth, part, acc if keep_linear else None)

    def close(self) -> None:
        """Release the GL context (the Renderer can be used again: it re-creates it)."""
        if self._gl is not None:
            try:
                self._gl["ctx"].release()
            finally:
                self._gl = None
