"""The sampling pipeline every method shares: rays at any subpixel positions, surface, shade.

    screen positions (host) ──> Open3D RaycastingScene.cast_rays ──> gpu "surface" ──> gpu "shade"

Screen positions are continuous pixels with pixel p's center at p + 0.5 (Open3D's pinhole
convention). Rays are built with NumPy as R^T K^-1 [x, y, 1] (unnormalized, so t_hit is the
view depth). The renderer counts rays cast and shader evaluations for the frame being drawn.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import pyopencl.array as cla

from gpu.context import GpuContext, default_context
from workbench.errors import WorkbenchError
from workbench.materials import MATERIALS
from workbench.scene import FRAME_LAYOUT, Scene

MAX_SIZE = 8192
MAX_PIXELS = 16_777_216


def check_size(width: int, height: int, file: object = None, field: str = "size") -> None:
    if width < 1 or height < 1:
        raise WorkbenchError(f"resolution {width}x{height} must be at least 1x1", file=file, field=field)
    if width > MAX_SIZE or height > MAX_SIZE or width * height > MAX_PIXELS:
        raise WorkbenchError(
            f"resolution {width}x{height} is too large (at most {MAX_SIZE} per side, {MAX_PIXELS} pixels)",
            file=file, field=field,
        )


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
        self.defines = dict(FRAME_LAYOUT)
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
        self.d_material = g.to_device(np.asarray([MATERIALS[o.material].id for o in scene.objects], np.int32))
        self.d_params = g.to_device(np.concatenate([o.params for o in scene.objects]).astype(np.float32))
        self.k_surface = g.kernel("surface.cl", "surface", self.defines)
        self.k_shade = g.kernel("shade.cl", "shade", self.defines)
        self._frames: dict[int, cla.Array] = {}
        self.rays_cast = 0
        self.shader_evals = 0

    # {{{ frames and positions

    def frame(self, t: int) -> cla.Array:
        """The frame record of frame t on the device (kept for the last few frames)."""
        d = self._frames.get(t)
        if d is None:
            d = self.gpu.to_device(self.scene.frame_record(t, self.width, self.height))
            self._frames[t] = d
            for old in [k for k in self._frames if k < t - 40 or k > t + 40]:
                del self._frames[old]
        return d

    def pixel_centers(self) -> np.ndarray:
        """(H, W, 2) float32 screen positions of pixel centers."""
        ys, xs = np.mgrid[0 : self.height, 0 : self.width].astype(np.float32)
        return np.stack([xs + 0.5, ys + 0.5], axis=-1)

    def rays(self, t: int, px: np.ndarray) -> np.ndarray:
        """(..., 6) float32 rays (origin, unnormalized direction) through screen positions px (..., 2)."""
        w2c, eye = self.scene.view(t)
        k = self.scene.intrinsics(self.width, self.height)
        r = w2c[:, :3].astype(np.float32)
        out = np.empty(px.shape[:-1] + (6,), np.float32)
        out[..., :3] = eye
        # [a, b, 1] @ R with a = (x - cx) / fx, b = (y - cy) / fy: one float32 matrix product
        ab1 = np.empty(px.shape[:-1] + (3,), np.float32)
        ab1[..., 0] = (px[..., 0] - np.float32(k[0, 2])) * np.float32(1.0 / k[0, 0])
        ab1[..., 1] = (px[..., 1] - np.float32(k[1, 2])) * np.float32(1.0 / k[1, 1])
        ab1[..., 2] = 1.0
        out[..., 3:] = ab1 @ r
        return out

    # }}}

    # {{{ passes

    def cast(self, t: int, px: np.ndarray) -> Surface:
        """Ray cast at screen positions px (..., 2) at frame t, then the surface pass."""
        import open3d as o3d

        t0 = time.perf_counter()
        rc = self.scene.raycasting_scene(t)
        rays = self.rays(t, px).reshape(-1, 6)
        hit = rc.cast_rays(o3d.core.Tensor.from_numpy(rays))
        geom = hit["geometry_ids"].numpy().astype(np.uint32, copy=False)
        prim = hit["primitive_ids"].numpy().astype(np.uint32, copy=False)
        uv = hit["primitive_uvs"].numpy().astype(np.float32, copy=False)
        t_hit = hit["t_hit"].numpy().astype(np.float32, copy=False)
        t_hit = np.where(np.isfinite(t_hit), t_hit, 0.0).astype(np.float32)
        self.gpu.timer.add_host("raycast", (time.perf_counter() - t0) * 1e3)
        n = rays.shape[0]
        self.rays_cast += n
        g = self.gpu
        p_obj = g.empty((n, 4), np.float32)
        n_obj = g.empty((n, 4), np.float32)
        g.run_1d("surface", self.k_surface, n, g.to_device(geom), g.to_device(prim), g.to_device(uv),
              g.to_device(t_hit), self.d_vertices, self.d_normals, self.d_triangles, self.d_tri_offset, p_obj, n_obj)
        return Surface(p_obj, n_obj, n)

    def shade(self, t: int, surf: Surface, out: cla.Array | None = None) -> cla.Array:
        """Evaluate the procedural shader at every sample of surf (float4 rgb + depth_view)."""
        g = self.gpu
        if out is None:
            out = g.empty((surf.n, 4), np.float32)
        g.run_1d("shade", self.k_shade, surf.n, surf.p_obj, surf.n_obj, self.frame(t), self.d_material,
              self.d_params, out, per_item=8)
        self.shader_evals += surf.n
        return out

    def sample(self, t: int, px: np.ndarray) -> tuple[Surface, cla.Array]:
        surf = self.cast(t, px)
        return surf, self.shade(t, surf)

    def take_counts(self) -> tuple[int, int]:
        """(rays cast, shader evaluations) since the last call."""
        out = (self.rays_cast, self.shader_evals)
        self.rays_cast = self.shader_evals = 0
        return out

    # }}}
