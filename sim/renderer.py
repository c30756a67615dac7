"""OpenGL rasterizer (moderngl, EGL, Mesa llvmpipe): camera frames and the radar's visibility.

One pass per camera frame writes colour (textured, lit, smoke), per-pixel instance ids and
the depth buffer (depth sensor, occlusion); one low-resolution pass from the radar's pose writes,
per pixel, the nearest surface's sensor-frame position, incidence cosine and instance id, so the
radar draws its points only from surfaces it can see. Projections follow the intrinsics exactly
(pixel centres at integer coordinates, row 0 at the top, no flip needed on readback).

Mesa's software renderer gives the same bytes for the same input on a given build (checked by
the tests). The renderer sets ``LP_NUM_THREADS`` (read by Mesa when the context is made) to
``threads``: 0, the default, rasterizes in the calling thread, so a drive uses exactly one core
and spends no time handing tiles to worker threads (~15 % less CPU than one worker thread).
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from dataclasses import dataclass
from importlib.resources import files
from typing import Any, Concatenate, ParamSpec, TypeVar

import numpy as np
from numpy.typing import NDArray

from shared.geometry import se3_inv
from sim.config import R_MOUNT_OPTICAL
from sim.errors import RenderUnavailableError
from sim.scene import Scene
from sim.textures import sparse_texture_stack, texture_stack

F32 = np.ndarray  # dtype noted in the name; numpy dtype generics trip mypy
FloatArray = np.ndarray  # dtype noted in the name; numpy dtype generics trip mypy
_LAYOUT = (("in_pos", 3), ("in_normal", 3), ("in_uv", 2), ("in_tint", 3), ("in_layer", 1))
CULL_RANGE_M = 170.0  # static chunks this far beyond the radar's range are not drawn
CHUNK_M = 40.0  # static geometry is grouped in squares of this size for culling
BACKDROP_M = 150.0  # bodies wider than this (the ground) are drawn last


def projection(K: FloatArray, width: int, height: int, near: float, far: float) -> FloatArray:
    """OpenGL clip matrix of a pinhole camera in its optical frame (z forward, y down)."""
    A, B = (far + near) / (far - near), -2.0 * far * near / (far - near)
    return np.array(
        [
            [2 * K[0, 0] / width, 0.0, (2 * K[0, 2] + 1) / width - 1.0, 0.0],
            [0.0, 2 * K[1, 1] / height, (2 * K[1, 2] + 1) / height - 1.0, 0.0],
            [0.0, 0.0, A, B],
            [0.0, 0.0, 1.0, 0.0],
        ]
    )


def linear_depth(window_depth: F32, near: float, far: float) -> F32:
    """Optical-axis depth (m) from depth-buffer values; 1.0 (nothing drawn) becomes inf."""
    A, B = (far + near) / (far - near), -2.0 * far * near / (far - near)
    z_ndc = 2.0 * window_depth.astype(np.float64) - 1.0
    with np.errstate(divide="ignore"):
        z = B / (z_ndc - A)
    return np.where(window_depth >= 1.0, np.inf, z).astype(np.float32)


@dataclass(frozen=True)
class CameraImage:
    """One rendered camera frame."""

    rgb: NDArray[np.uint8]  # (H, W, 3)
    ids: NDArray[np.int32]  # (H, W) instance id per pixel, 0 = sky
    depth_buffer: F32 | None  # (H, W) raw depth-buffer values in [0, 1], when asked for
    near: float = 0.1
    far: float = 400.0

    @property
    def depth(self) -> F32 | None:
        """(H, W) optical-axis depth in metres (inf = sky), when it was asked for."""
        return (
            None
            if self.depth_buffer is None
            else linear_depth(self.depth_buffer, self.near, self.far)
        )


@dataclass(frozen=True)
class RadarView:
    """The radar's visibility pass."""

    points: F32  # (h, w, 3) nearest surface in radar coordinates
    cos_incidence: F32  # (h, w)
    ids: NDArray[np.int32]  # (h, w), 0 = nothing
    K: FloatArray  # intrinsics of the pass (optical convention)


def _sky_rows(R_world_cam: FloatArray, K: FloatArray, width: int, height: int) -> int:
    """How many image rows from the top can show sky (directions above the horizon), + margin."""
    Kinv = np.linalg.inv(K)
    best = -1.0
    for u in (0.0, width - 1.0):
        a = (R_world_cam @ Kinv @ np.array([u, 0.0, 1.0]))[2]  # world z of the ray at row 0
        b = (R_world_cam @ Kinv @ np.array([0.0, 1.0, 0.0]))[2]  # its change per row
        if a > 0 and b >= 0:
            return height  # looking up: sky everywhere
        v = height if b >= 0 else (a / -b if a > 0 else 0.0)
        best = max(best, v)
    return int(min(height, max(0.0, best + 8)))


def _shader(name: str) -> str:
    return files("sim").joinpath(f"shaders/{name}.glsl").read_text(encoding="utf-8")


def _mat(M: FloatArray) -> bytes:
    return np.ascontiguousarray(np.asarray(M, dtype=np.float32).T).tobytes()


def _set(program: Any, name: str, value: Any) -> None:
    """Set a uniform; matrices as arrays. Uniforms a shader does not use are optimised out."""
    if name not in program:
        return
    if isinstance(value, np.ndarray) and value.ndim == 2:
        program[name].write(_mat(value))
    else:
        program[name].value = value


P = ParamSpec("P")
R = TypeVar("R")


def _current(
    method: Callable[Concatenate[Renderer, P], R],
) -> Callable[Concatenate[Renderer, P], R]:
    """Run a drawing method with its renderer's context current (another may be)."""

    @functools.wraps(method)
    def wrapper(self: Renderer, *args: P.args, **kwargs: P.kwargs) -> R:
        with self._ctx:
            return method(self, *args, **kwargs)

    return wrapper


class Renderer:
    """Draws one scene for the camera and the radar; call :meth:`close` (or use ``with``)."""

    def __init__(
        self,
        scene: Scene,
        camera_size: tuple[int, int],
        radar_size: tuple[int, int],
        threads: int = 0,
        sparse_texture: bool = False,
    ) -> None:
        os.environ["LP_NUM_THREADS"] = str(threads)  # Mesa reads it when the context is made
        try:
            import moderngl
        except ImportError as err:  # pragma: no cover - moderngl is a dependency
            raise RenderUnavailableError("moderngl is not installed") from err
        try:
            self._ctx = moderngl.create_standalone_context(backend="egl")  # type: ignore[arg-type]
        except Exception as err:  # glcontext raises plain Exceptions naming the missing piece
            raise RenderUnavailableError(
                f"cannot start OpenGL through EGL ({err}); install Mesa's EGL software renderer "
                "(Debian: libegl1 libegl-mesa0 libgl1-mesa-dri; `make sysdeps`)"
            ) from err
        self._gl = moderngl
        self.scene = scene
        self._sparse = sparse_texture
        ctx = self._ctx
        vert = _shader("world_vert")
        self._cam_prog = ctx.program(vertex_shader=vert, fragment_shader=_shader("camera_frag"))
        self._radar_prog = ctx.program(vertex_shader=vert, fragment_shader=_shader("radar_frag"))
        self._sky_prog = ctx.program(
            vertex_shader=_shader("sky_vert"), fragment_shader=_shader("sky_frag")
        )
        self._sky_vao = ctx.vertex_array(self._sky_prog, [])
        self._textures()
        self._meshes()
        self._targets(camera_size, radar_size)
        _set(self._cam_prog, "u_tex", 0)
        _set(self._cam_prog, "u_wisp", 1)
        light = scene.lighting
        sun = np.asarray(light.sun, dtype=np.float64)
        _set(self._cam_prog, "u_sun", tuple(sun / np.linalg.norm(sun)))
        _set(self._cam_prog, "u_ambient", light.ambient)
        _set(self._sky_prog, "u_zenith", light.sky_zenith)
        _set(self._sky_prog, "u_horizon", light.sky_horizon)

    def _textures(self) -> None:
        ctx, gl = self._ctx, self._gl
        layers = sparse_texture_stack() if self._sparse else texture_stack()
        stack = layers[:, ::-1]  # image rows top-down; texture v = 0 is the bottom
        tex = ctx.texture_array(
            (*stack.shape[2:0:-1], stack.shape[0]), 3, np.ascontiguousarray(stack).tobytes()
        )
        tex.build_mipmaps()
        tex.filter = (gl.LINEAR_MIPMAP_NEAREST, gl.LINEAR)  # trilinear costs ~15 % more
        tex.use(0)
        rng = np.random.default_rng(7)
        f = np.fft.fftfreq(128)
        spec = rng.normal(size=(128, 128)) + 1j * rng.normal(size=(128, 128))
        spec /= np.maximum(np.hypot(f[:, None], f[None, :]), 1 / 128) ** 1.5
        wisp = np.real(np.fft.ifft2(spec))
        wisp = ((wisp - wisp.min()) / np.ptp(wisp) * 255).astype(np.uint8)
        wtex = ctx.texture((128, 128), 1, wisp.tobytes())
        wtex.filter = (gl.LINEAR, gl.LINEAR)
        wtex.use(1)
        self._tex = (tex, wtex)

    def _vao(
        self, program: Any, vertices: F32, ids: NDArray[np.int32], actor: NDArray[np.int32]
    ) -> Any:
        ctx = self._ctx
        vbo = ctx.buffer(np.ascontiguousarray(vertices, dtype=np.float32).tobytes())
        ibo = ctx.buffer(np.ascontiguousarray(np.stack([ids, actor], -1), dtype=np.int32).tobytes())
        used = [name for name, _ in _LAYOUT if name in program]  # unused inputs are optimised out
        fmt = " ".join(f"{n}f" if name in program else f"{n}x4" for name, n in _LAYOUT)
        return ctx.vertex_array(program, [(vbo, fmt, *used), (ibo, "1i 1i", "in_id", "in_actor")])

    def _meshes(self) -> None:
        """Static bodies in spatial chunks (culled, drawn near-to-far); all actors in one draw."""
        groups: dict[tuple[int, int], tuple[list[F32], list[NDArray[np.int32]]]] = {}
        actor_v: list[F32] = []
        actor_id: list[NDArray[np.int32]] = []
        actor_slot: list[NDArray[np.int32]] = []
        self._actor_ids: list[int] = []
        for index, body in enumerate(self.scene.bodies):
            iid = self.scene.instance_id(index)
            ids = np.full(len(body.mesh.vertices), iid, dtype=np.int32)
            if body.motion is not None:
                actor_v.append(body.mesh.vertices)
                actor_id.append(ids)
                actor_slot.append(np.full(len(ids), len(self._actor_ids), dtype=np.int32))
                self._actor_ids.append(iid)
                continue
            xyz = body.mesh.vertices[:, :3]
            big = np.ptp(xyz[:, :2], axis=0).max() > BACKDROP_M
            key = (1 << 30, 0) if big else tuple(np.floor(xyz[:, :2].mean(0) / CHUNK_M).astype(int))
            verts, idl = groups.setdefault(key, ([], []))
            verts.append(body.mesh.vertices)
            idl.append(ids)
        self._chunks: list[tuple[FloatArray, float, Any, Any]] = []
        self._backdrop: list[tuple[Any, Any]] = []
        for key in sorted(groups):
            v, i = np.concatenate(groups[key][0]), np.concatenate(groups[key][1])
            still = np.full(len(i), -1, dtype=np.int32)
            vaos = (
                self._vao(self._cam_prog, v, i, still),
                self._vao(self._radar_prog, v, i, still),
            )
            if key[0] == 1 << 30:
                self._backdrop.append(vaos)
                continue
            lo, hi = v[:, :3].min(0).astype(np.float64), v[:, :3].max(0).astype(np.float64)
            self._chunks.append(((lo + hi) / 2, float(np.linalg.norm(hi - lo) / 2), *vaos))
        self._centres = np.array([c[0] for c in self._chunks]).reshape(-1, 3)
        self._radii = np.array([c[1] for c in self._chunks])
        self._actor_vaos: tuple[Any, Any] | None = None
        if actor_v:
            v, i, a = np.concatenate(actor_v), np.concatenate(actor_id), np.concatenate(actor_slot)
            self._actor_vaos = (
                self._vao(self._cam_prog, v, i, a),
                self._vao(self._radar_prog, v, i, a),
            )
        rows = max(1, len(self._actor_ids))
        self._actor_tex = self._ctx.texture((4, rows), 4, dtype="f4")
        self._actor_tex.filter = (self._gl.NEAREST, self._gl.NEAREST)
        self._actor_tex.use(2)
        for prog in (self._cam_prog, self._radar_prog):
            _set(prog, "u_actors", 2)

    def _targets(self, camera_size: tuple[int, int], radar_size: tuple[int, int]) -> None:
        ctx = self._ctx
        self._cam_size, self._radar_size = camera_size, radar_size
        self._cam_color = ctx.renderbuffer(camera_size, 4)
        self._cam_ids = ctx.renderbuffer(camera_size, 1, dtype="i4")
        self._cam_depth = ctx.depth_texture(camera_size)
        self._cam_fbo = ctx.framebuffer([self._cam_color, self._cam_ids], self._cam_depth)
        self._radar_pts = ctx.renderbuffer(radar_size, 4, dtype="f4")
        self._radar_ids = ctx.renderbuffer(radar_size, 1, dtype="i4")
        self._radar_fbo = ctx.framebuffer(
            [self._radar_pts, self._radar_ids], ctx.depth_renderbuffer(radar_size)
        )
        w, h = camera_size
        self._rgb_buf = bytearray(w * h * 3)
        self._id_buf = bytearray(w * h * 4)

    def _draw(
        self,
        prog: Any,
        which: int,
        actor_poses: dict[int, FloatArray],
        eye: FloatArray,
        forward: FloatArray,
        half_angle: float,
    ) -> None:
        """Chunks that can be in view, nearest first (early depth rejection), then the actors
        (one draw; an actor without a pose is collapsed out of sight) and the backdrop (ground),
        which everything else hides."""
        rel = self._centres - eye
        dist = np.linalg.norm(rel, axis=1)
        cos_off = (rel @ forward) / np.maximum(dist, 1e-9)
        slack = np.arcsin(np.clip(self._radii / np.maximum(dist, 1e-9), 0.0, 1.0))
        angle = np.arccos(np.clip(cos_off, -1.0, 1.0))
        visible = (dist <= self._radii) | (
            (angle <= half_angle + slack) & (dist - self._radii < CULL_RANGE_M * 2)
        )
        for k in np.argsort(dist, kind="stable"):
            if visible[k]:
                self._chunks[k][2 + which].render()
        if self._actor_vaos is not None:
            poses = np.zeros((len(self._actor_ids), 4, 4), dtype=np.float32)
            for slot, iid in enumerate(self._actor_ids):
                T = actor_poses.get(iid)
                if T is not None:
                    poses[slot] = T
            # texel (j, a) = column j of pose a: the transposed matrices, row-major
            self._actor_tex.write(np.ascontiguousarray(poses.transpose(0, 2, 1)).tobytes())
            self._actor_vaos[which].render()
        for vaos in self._backdrop:
            vaos[which].render()

    @_current
    def camera(
        self,
        T_world_cam: FloatArray,
        K: FloatArray,
        near: float,
        far: float,
        actor_poses: dict[int, FloatArray],
        *,
        beta: float = 0.0,
        airlight: tuple[float, float, float] = (0.75, 0.75, 0.77),
        gain: float = 1.0,
        drift: tuple[float, float] = (0.0, 0.0),
        with_depth: bool = False,
        rows: tuple[int, int] | None = None,
    ) -> CameraImage:
        """Render one camera frame from ``T_world_cam`` (optical frame); with ``rows``
        (top, bottom) only that band of image rows is drawn (a rolling shutter's), the rest
        left undefined."""
        gl, w, h = self._gl, *self._cam_size
        viewproj = projection(K, w, h, near, far) @ se3_inv(T_world_cam)
        prog = self._cam_prog
        _set(prog, "u_viewproj", viewproj)
        _set(prog, "u_sensor_world", np.eye(4))
        _set(prog, "u_eye", tuple(float(v) for v in T_world_cam[:3, 3]))
        for p in (prog, self._sky_prog):
            _set(p, "u_beta", beta)
            _set(p, "u_airlight", airlight)
            _set(p, "u_gain", gain)
        _set(prog, "u_drift", drift)
        _set(self._sky_prog, "u_inv_viewproj", np.linalg.inv(viewproj))
        self._cam_fbo.use()
        self._ctx.enable(gl.DEPTH_TEST)
        self._ctx.depth_func = "<="
        # Red must be 0.0: the clear writes its bits into the integer id buffer too (id 0).
        top, bottom = rows if rows is not None else (0, h)
        self._ctx.scissor = None if rows is None else (0, top, w, bottom - top)
        self._cam_fbo.clear(0.0, 0.0, 0.0, 1.0, depth=1.0)
        half = float(np.arctan(np.hypot(w / 2 / K[0, 0], h / 2 / K[1, 1])))
        self._draw(prog, 0, actor_poses, T_world_cam[:3, 3], T_world_cam[:3, 2], half)
        sky = _sky_rows(T_world_cam[:3, :3], K, w, h) if self.scene.lighting.sky else 0
        sky = min(sky, bottom) - top
        if sky > 0:  # the sky pass only where sky can show: above the horizon
            self._ctx.scissor = (0, top, w, sky)
            self._sky_vao.render(gl.TRIANGLES, vertices=3)
        self._ctx.scissor = None
        self._cam_fbo.read_into(self._rgb_buf, components=3, attachment=0)
        self._cam_fbo.read_into(self._id_buf, components=1, attachment=1, dtype="i4")
        rgb = np.frombuffer(self._rgb_buf, np.uint8).reshape(h, w, 3).copy()
        ids = np.frombuffer(self._id_buf, np.int32).reshape(h, w).copy()
        raw = None
        if with_depth:
            raw = np.frombuffer(self._cam_depth.read(), np.float32).reshape(h, w)
        return CameraImage(rgb, ids, raw, near, far)

    @_current
    def radar(
        self,
        T_world_radar: FloatArray,
        half_fov: tuple[float, float],
        max_range: float,
        actor_poses: dict[int, FloatArray],
    ) -> RadarView:
        """The radar's view: nearest surfaces within ``half_fov`` (az, el, rad) and range."""
        gl, (w, h) = self._gl, self._radar_size
        K = np.array(
            [
                [(w / 2) / np.tan(half_fov[0]), 0.0, (w - 1) / 2],
                [0.0, (h / 2) / np.tan(half_fov[1]), (h - 1) / 2],
                [0.0, 0.0, 1.0],
            ]
        )
        T_world_opt = T_world_radar.copy()
        T_world_opt[:3, :3] = T_world_radar[:3, :3] @ R_MOUNT_OPTICAL
        prog = self._radar_prog
        _set(prog, "u_viewproj", (projection(K, w, h, 0.2, max_range * 1.2) @ se3_inv(T_world_opt)))
        _set(prog, "u_sensor_world", se3_inv(T_world_radar))
        self._radar_fbo.use()
        self._ctx.enable(gl.DEPTH_TEST)
        self._ctx.depth_func = "<"
        self._radar_fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        half = float(np.arctan(np.hypot(np.tan(half_fov[0]), np.tan(half_fov[1]))))
        self._draw(prog, 1, actor_poses, T_world_radar[:3, 3], T_world_radar[:3, 0], half)
        pts = np.frombuffer(
            self._radar_fbo.read(components=4, attachment=0, dtype="f4"), np.float32
        ).reshape(h, w, 4)
        ids = np.frombuffer(
            self._radar_fbo.read(components=1, attachment=1, dtype="i4"), np.int32
        ).reshape(h, w)
        return RadarView(pts[..., :3].copy(), pts[..., 3].copy(), ids.copy(), K)

    def close(self) -> None:
        """Release the OpenGL context."""
        self._ctx.release()

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
