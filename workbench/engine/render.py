"""The sampling pipeline every method shares: rays at any subpixel positions, surface, shade.

    screen positions (host) ──> Open3D RaycastingScene.cast_rays ──> gpu "surface" ──> gpu "shade"
    (or gpu "rays": Gaussian-jittered rays drawn on the device, for amortized supersampling)

Screen positions are continuous pixels with pixel p's center at p + 0.5 (Open3D's pinhole
convention). Rays are built with NumPy as R^T K^-1 [x, y, 1] (unnormalized, so t_hit is the
view depth). The renderer counts rays cast and shader evaluations for the frame being drawn.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
import pyopencl as cl
import pyopencl.array as cla
import pyopencl.tools as clt

from workbench.core import deform, user_shaders
from workbench.core.materials import material_defines
from workbench.core.scene import FRAME_LAYOUT, Scene
from workbench.core.schema import check_size
from workbench.engine.alpha_table import phi_defines
from workbench.engine.deforming import DeformingSurfaces
from workbench.gpu import guard
from workbench.gpu.context import GpuContext, GpuError, default_context
from workbench.gpu.launch import Pass

# depth_view is kept in half-float history buffers (§7): beyond the largest half it would be Inf.
# Farther hits store this depth, so their reprojection depth test fails and they are re-shaded.
DEPTH_MAX = 65504.0
# What every kernel is built with: the frame-record layout, the material ids and parameter slots
# (workbench/core/materials.py), the subpixel offsets φ_k (engine/alpha_table.py), and the depth
# clamp shared by the host casts and the depths pass "gather" derives.
KERNEL_DEFINES = dict(FRAME_LAYOUT, **material_defines(), **phi_defines(), DEPTH_MAX=f"{DEPTH_MAX}f")


@dataclass
class Surface:
    """Device arrays for n surface samples (see shaders/surface.cl)."""

    p_obj: cla.Array  # float4: object-space point, w = object index (-1 background)
    n_obj: cla.Array  # float4: object-space unit normal, w = depth_view
    n: int


class Renderer:
    """Casts and shades samples of one scene at one resolution on one OpenCL device."""

    def __init__(self, scene: Scene, width: int, height: int, gpu: GpuContext | None = None) -> None:
        check_size(width, height)
        self.scene, self.width, self.height = scene, width, height
        self.gpu = gpu or default_context()
        # The scene's user shaders, if any, reach every kernel that includes materials.cl (the
        # methods copy these defines): USER_MATERIALS_H names their generated header.
        self.defines = dict(KERNEL_DEFINES, **user_shaders.define(scene.user_shaders))
        g = self.gpu
        verts, norms, tris, offsets = [], [], [], []
        vbase = tbase = 0
        for obj in scene.objects:
            m = obj.mesh
            verts.append(np.c_[m.vertices, np.ones(len(m.vertices), np.float32)])
            norms.append(np.c_[m.normals, np.zeros(len(m.normals), np.float32)])
            tris.append(np.c_[m.triangles + vbase, np.zeros(len(m.triangles), np.int32)])
            offsets.append(tbase)
            vbase += len(m.vertices)
            tbase += len(m.triangles)
        self.d_vertices = g.to_device(np.concatenate(verts).astype(np.float32))
        self.d_normals = g.to_device(np.concatenate(norms).astype(np.float32))
        self.d_triangles = g.to_device(np.concatenate(tris).astype(np.int32))
        self.d_tri_offset = g.to_device(np.asarray(offsets, np.int32))
        self.d_material = g.to_device(np.asarray([o.info.id for o in scene.objects], np.int32))
        self.d_params = g.to_device(np.concatenate([o.params for o in scene.objects]).astype(np.float32))
        self.d_shininess = g.to_device(np.asarray([o.info.shininess for o in scene.objects], np.float32))
        # The object each frame-record object or slot belongs to (a deforming mesh's triangle slots
        # are its own; deforming.py): the identity for a rigid scene.
        self.d_owner = g.to_device(np.arange(len(scene.objects), dtype=np.int32))
        self.surface_pass = Pass(g, "surface.cl", "surface", self.defines)
        try:
            if scene.user_shaders:
                with user_shaders.compiler_output():
                    self.shade_pass = Pass(g, "shade.cl", "shade", self.defines)
            else:
                self.shade_pass = Pass(g, "shade.cl", "shade", self.defines)
        except GpuError as exc:  # a user shader that does not build: one line naming its file and line
            bad = user_shaders.build_failure(exc.log, scene.user_shaders, g.info.spec)
            if bad is None:
                raise
            raise bad from None
        self.rays_pass = Pass(g, "rays.cl", "rays", self.defines)
        self.no_static = g.zeros((1, 4), np.float32)  # rw_static of a shade launch without STATIC_OUT (never written)
        # Deforming meshes: per-triangle slots, the frame's normals, pass "surface_deform".
        self._deform = DeformingSurfaces(self) if deform.deforming(scene) else None
        self._no_items = g.zeros((1,), np.int32)  # r_items of a frame-mode "rays" launch (never read)
        self._ray_store: np.ndarray | None = None
        self._ray_buffer: cl.Buffer | None = None  # USE_HOST_PTR over the whole _ray_store, made with it
        # A frame's own device arrays (each cast's surface, each shade's colours) come from this pool
        # and go back to it when dropped; host rays for `cast` are built in one reused store. Fresh
        # memory costs its page faults again (on a CPU device they land inside the kernels that
        # first write it): ss4 at 512×384, ~150 MB of these a frame, spent ~6 % of its sum of passes
        # on them (surface 32 -> 16 ms). Reuse is safe: the queue runs in order, so a kernel that
        # writes a recycled buffer runs after every kernel enqueued on its former holder. Both keep the
        # largest batch seen (ss4, or a ground-truth batch: 16 samples a pixel) for the renderer's life.
        self._scratch = clt.MemoryPool(clt.ImmediateAllocator(g.queue))
        self._host_rays: np.ndarray | None = None  # float32: (n, 6) rays then (n, 3) [a, b, 1] of `cast`
        self._frames: dict[int, cla.Array] = {}
        self._centers: np.ndarray | None = None
        self._in_flight: list[tuple[cl.Event, object]] = []  # host memory queued kernels read (cast)
        self.rays_cast = 0
        self.shader_evals = 0

    def __del__(self) -> None:
        # Kernels still queued may read host memory this renderer holds (the casts' hit arrays, the
        # ray store: USE_HOST_PTR buffers). When a run stops on an error mid-frame, that memory goes
        # with the renderer: let the queue drain first, or the device reads freed memory (a crash
        # seen in tests/test_bad_input.py).
        try:
            self.gpu.queue.finish()
        except Exception:  # interpreter shutdown, a lost device: nothing left to protect
            pass

    # {{{ frames and positions

    def frame(self, t: int) -> cla.Array:
        """The frame record of frame t on the device (kept for the last few frames)."""
        d = self._frames.get(t)
        if d is None:
            d = self.gpu.upload(self.scene.frame_record(t, self.width, self.height))  # no wait on the queue
            self._frames[t] = d
            for old in [k for k in self._frames if k < t - 40 or k > t + 40]:
                del self._frames[old]
        return d

    def pixel_centers(self) -> np.ndarray:
        """(H, W, 2) float32 screen positions of pixel centers (one read-only array, built once:
        every method asks for it every frame, and building it cost ~2 ms at 512×384)."""
        if self._centers is None:
            ys, xs = np.mgrid[0 : self.height, 0 : self.width].astype(np.float32)
            self._centers = np.stack([xs + 0.5, ys + 0.5], axis=-1)
            self._centers.flags.writeable = False
        return self._centers

    def rays(self, t: int, px: np.ndarray, store: np.ndarray | None = None) -> np.ndarray:
        """(..., 6) float32 rays (origin, unnormalized direction) through screen positions px (..., 2);
        built in `store` (float32, at least 9 floats per ray) where given, else in new arrays."""
        w2c, eye = self.scene.view(t)
        k = self.scene.intrinsics(self.width, self.height)
        # [a, b, 1] @ M with a = (x - cx) / fx, b = (y - cy) / fy and M = [[0, R_0], [0, R_1], [eye, R_2]]:
        # one float32 matrix product straight into the (..., 6) output gives origin (exactly eye:
        # the other terms are exact zeros) and direction [a, b, 1] @ R. Writing the two halves
        # separately into the interleaved array cost 4× more (8.7 against 1.7 ms at 512×384).
        m = np.zeros((3, 6), np.float32)
        m[:, 3:] = w2c[:, :3]
        m[2, :3] = eye
        lead = px.shape[:-1]
        n = int(np.prod(lead, dtype=np.int64))
        if store is None:
            ab1, out = np.empty(lead + (3,), np.float32), np.empty(lead + (6,), np.float32)
        else:
            out, ab1 = store[: 6 * n].reshape(lead + (6,)), store[6 * n : 9 * n].reshape(lead + (3,))
        ab1[..., 0] = (px[..., 0] - np.float32(k[0, 2])) * np.float32(1.0 / k[0, 0])
        ab1[..., 1] = (px[..., 1] - np.float32(k[1, 2])) * np.float32(1.0 / k[1, 1])
        ab1[..., 2] = 1.0
        return np.matmul(ab1, m, out=out)

    # }}}

    # {{{ passes

    def cast(self, t: int, px: np.ndarray) -> Surface:
        """Ray cast at screen positions px (..., 2) at frame t, then the surface pass."""
        t0 = time.perf_counter()
        n = int(np.prod(px.shape[:-1], dtype=np.int64))
        if self._host_rays is None or self._host_rays.size < 9 * n:
            self._host_rays = np.empty(9 * max(n, self.width * self.height), np.float32)
        # (the rays are read only during the cast itself: Open3D's cast_rays returns when done)
        return self._cast_rays(t, self.rays(t, px, self._host_rays).reshape(-1, 6), t0)

    def cast_jittered(self, t: int, key: tuple[int, int], sigma: float, quad: int | None = None,
                      items: cla.Array | None = None) -> Surface:
        """Ray cast at pixel center + φ_k + g, g Gaussian (σ px) drawn on the device (pass "rays"),
        then the surface pass. Either every pixel with quadrant `quad`, or the rays `items` lists."""
        with self._device_rays(t, key, sigma, quad, items) as rays:
            return self._cast_rays(t, rays, time.perf_counter())

    def jittered_rays(self, t: int, key: tuple[int, int], sigma: float, quad: int | None = None,
                      items: cla.Array | None = None) -> np.ndarray:
        """A copy of the (n, 6) rays `cast_jittered` casts (for tests and tools)."""
        with self._device_rays(t, key, sigma, quad, items) as rays:
            return rays.copy()

    @contextmanager
    def _device_rays(self, t: int, key: tuple[int, int], sigma: float, quad: int | None,
                     items: cla.Array | None) -> Iterator[np.ndarray]:
        """Pass "rays" (shaders/rays.cl): Philox4x32-10 keyed by `key` (rng.philox_key), counter
        (⌊pixel/2⌋·4 + k, t), Box–Muller, the ray. Yields the rays mapped into host memory."""
        g = self.gpu
        n = self.width * self.height if items is None else items.size
        if n == 0:
            yield np.zeros((0, 6), np.float32)
            return
        if self._ray_store is None or len(self._ray_store) < n:
            # One host array reused frame to frame: a fresh 9 MB array costs its page faults again.
            # Its USE_HOST_PTR buffer is made with it, once (recreated only when the store grows): on a
            # CPU device that buffer is the host array itself.
            self._ray_store = np.empty((max(n, self.width * self.height), 6), np.float32)
            self._ray_buffer = cl.Buffer(g.ctx, cl.mem_flags.WRITE_ONLY | cl.mem_flags.USE_HOST_PTR,
                                         hostbuf=self._ray_store)
        buf = self._ray_buffer
        # The kernel writes the first n rays; mapping them (no copy on a CPU device) is what makes
        # its writes visible to the host by the OpenCL rules, and the map is released before the
        # next frame's kernel writes the buffer again.
        ev = self.rays_pass.over(n, per_item=g.lanes, r_frame=self.frame(t),
                                 r_items=items if items is not None else self._no_items,
                                 quad=-1 if quad is None else quad, width=self.width, key0=key[0], key1=key[1],
                                 t=t & 0xFFFFFFFF, sigma=sigma, rw_rays=buf)
        rays, _ = cl.enqueue_map_buffer(g.queue, buf, cl.map_flags.READ, 0, (n, 6), np.float32, wait_for=[ev],
                                        is_blocking=True)
        try:
            yield rays
        finally:
            rays.base.release(g.queue)

    def _cast_rays(self, t: int, rays: np.ndarray, t0: float) -> Surface:
        """Open3D cast of (n, 6) rays at frame t, then the surface pass; host time since t0 is "raycast"."""
        import open3d as o3d

        rc = self.scene.raycasting_scene(t) if self._deform is None else self._deform.raycasting_scene(t)
        hit = rc.cast_rays(o3d.core.Tensor.from_numpy(rays))
        # t_hit is inf on a miss; "surface" never reads it there (it keys misses on the geometry id).
        hits = [np.ascontiguousarray(hit[name].numpy(), dtype)
                for name, dtype in (("geometry_ids", np.uint32), ("primitive_ids", np.uint32),
                                    ("primitive_uvs", np.float32), ("t_hit", np.float32))]
        np.minimum(hits[3], np.float32(DEPTH_MAX), out=hits[3])
        self.gpu.timer.add_host("raycast", (time.perf_counter() - t0) * 1e3)
        n = rays.shape[0]
        self.rays_cast += n
        g = self.gpu
        p_obj = cla.empty(g.queue, (n, 4), np.float32, allocator=self._scratch)
        n_obj = cla.empty(g.queue, (n, 4), np.float32, allocator=self._scratch)
        # The hit arrays go to "surface" without a copy: on a CPU device (PoCL) a USE_HOST_PTR
        # buffer is the host memory itself. That memory must outlive the queued kernel, whoever
        # drops the Surface: it is held with the kernel's event until the event completes.
        inputs = [cl.Buffer(g.ctx, cl.mem_flags.READ_ONLY | cl.mem_flags.USE_HOST_PTR, hostbuf=a) for a in hits]
        if self._deform is None:
            geometry_id, primitive_id, uv, t_hit = inputs
            ev = self.surface_pass.over(n, r_geometry_id=geometry_id, r_primitive_id=primitive_id, r_uv=uv,
                                        r_t_hit=t_hit, r_vertices=self.d_vertices, r_normals=self.d_normals,
                                        r_triangles=self.d_triangles, r_tri_offset=self.d_tri_offset, rw_p_obj=p_obj,
                                        rw_n_obj=n_obj)
        else:
            ev = self._deform.surface(t, inputs, p_obj, n_obj)
        done = cl.command_execution_status.COMPLETE
        self._in_flight = [(e, k) for e, k in self._in_flight if e.command_execution_status != done]
        self._in_flight.append((ev, (hit, hits, inputs)))
        return Surface(p_obj, n_obj, n)

    def shade(self, t: int, surf: Surface, out: cla.Array | None = None,
              static: cla.Array | None = None) -> cla.Array:
        """Evaluate the procedural shader at every sample of surf (float4 rgb + depth_view). With
        `static` ((2n, 4) float32), also its static layer there (shade.cl STATIC_OUT: albedo and
        depth_view, bumped object-space normal and ks), from the same evaluation."""
        g = self.gpu
        if out is None:
            out = cla.empty(g.queue, (surf.n, 4), np.float32, allocator=self._scratch)
        try:
            shade = self.shade_pass if static is None else Pass(g, "shade.cl", "shade",
                                                                 dict(self.defines, STATIC_OUT=1))
            shade.over(surf.n, per_item=g.lanes, r_p_obj=surf.p_obj, r_n_obj=surf.n_obj, r_frame=self.frame(t),
                       r_material=self.d_material, r_params=self.d_params, rw_color=out,
                       rw_static=self.no_static if static is None else static)
        except guard.NonFiniteOutput as exc:  # --debug: name the object and material that made it
            raise guard.NonFiniteOutput(f"{exc}; {self._material_at(surf, out, static)}") from None
        self.shader_evals += surf.n
        return out

    def _material_at(self, surf: Surface, out: cla.Array, static: cla.Array | None) -> str:
        """Which object's material wrote the first non-finite sample of a shade pass (debug runs)."""
        bad = ~np.isfinite(out.get().reshape(surf.n, 4)).all(axis=1)
        if static is not None:
            bad |= ~np.isfinite(static.get().reshape(surf.n, 8)).all(axis=1)
        if not bad.any():
            return "no sample of this pass is non-finite"
        i = int(np.argmax(bad))
        o = int(surf.p_obj.get()[i, 3])
        if o < 0:
            return f"at sample {i} (background)"
        obj = self.scene.objects[o]
        kind = f"user shader {obj.info.source}" if obj.info.source else "built-in material"
        return f"first at sample {i}: object '{obj.name}', material '{obj.material}' ({kind})"

    def sample(self, t: int, px: np.ndarray) -> tuple[Surface, cla.Array]:
        surf = self.cast(t, px)
        return surf, self.shade(t, surf)

    def sample_jittered(self, t: int, key: tuple[int, int], sigma: float, quad: int | None = None,
                        items: cla.Array | None = None, static: cla.Array | None = None) -> tuple[Surface, cla.Array]:
        surf = self.cast_jittered(t, key, sigma, quad, items)
        return surf, self.shade(t, surf, static=static)

    def take_counts(self) -> tuple[int, int]:
        """(rays cast, shader evaluations) since the last call."""
        out = (self.rays_cast, self.shader_evals)
        self.rays_cast = self.shader_evals = 0
        return out

    # }}}
