"""The renderer's side of deforming meshes (workbench/core/deform.py): per-slot materials and owners, the slot
bases, the frame's vertex normals on the device, the ray-cast scene rebuilt per frame, and pass
"surface" in its deforming form (shaders/deform/surface.cl)."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from workbench.core import deform
from workbench.gpu.launch import Pass


class DeformingSurfaces:
    """What a Renderer adds for a scene with deforming objects: per-slot materials, the slot bases,
    the frame's vertex normals on the device, and pass "surface_deform" (shaders/deform/surface.cl)."""

    def __init__(self, r) -> None:
        self.r = r
        sc, g = r.scene, r.gpu
        self.bases = deform.slot_bases(sc)
        owner = list(range(len(sc.objects)))
        for o in deform.deforming(sc):
            owner += [o] * len(sc.objects[o].mesh.triangles)
        objs = [sc.objects[o] for o in owner]
        r.d_material = g.to_device(np.asarray([o.info.id for o in objs], np.int32))
        r.d_params = g.to_device(np.concatenate([o.params for o in objs]).astype(np.float32))
        r.d_shininess = g.to_device(np.asarray([o.info.shininess for o in objs], np.float32))
        r.d_owner = g.to_device(np.asarray(owner, np.int32))
        self.d_bases = g.to_device(self.bases)
        self.surface_pass = Pass(g, "deform/surface.cl", "surface_deform", r.defines, name="surface")
        self.vbase = np.cumsum([0] + [len(o.mesh.vertices) for o in sc.objects])
        self.rest_normals = np.concatenate([np.c_[o.mesh.normals, np.zeros(len(o.mesh.normals), np.float32)]
                                            for o in sc.objects]).astype(np.float32)
        self._normals: dict[int, Any] = {}

    def raycasting_scene(self, t: int):
        sc = self.r.scene
        fresh = sc._rc_cache is None or sc._rc_cache[0] != t
        t0 = time.perf_counter()
        rc = sc.raycasting_scene(t)
        if fresh:
            # Embree builds its BVH at the first cast: one ray here, so that the rebuild is timed
            # as such (rigid scenes pay it inside their first "raycast" of the frame).
            import open3d as o3d

            rc.cast_rays(o3d.core.Tensor(np.array([[0, 0, 0, 0, 0, 1]], np.float32)))
            ms = (time.perf_counter() - t0) * 1e3
            deform._timed(sc, t, "rc_build", ms)
            self.r.gpu.timer.add_host("deform", ms)
        return rc

    def frame_normals(self, t: int):
        d = self._normals.get(t)
        if d is None:
            sc = self.r.scene
            t0 = time.perf_counter()
            arr = self.rest_normals.copy()
            for o in deform.deforming(sc):
                arr[self.vbase[o] : self.vbase[o + 1], :3] = deform.normals(sc, o, t)
            t1 = time.perf_counter()
            d = self.r.gpu.to_device(arr)
            self.r.gpu.queue.finish()
            t2 = time.perf_counter()
            deform._timed(sc, t, "upload", (t2 - t1) * 1e3)
            self.r.gpu.timer.add_host("deform", (t2 - t0) * 1e3)
            self._normals = {k: v for k, v in self._normals.items() if t - 8 <= k <= t + 8}
            self._normals[t] = d
        return d

    def surface(self, t: int, inputs: list, p_obj, n_obj):
        r = self.r
        t0 = time.perf_counter()
        frame = r.frame(t)  # builds the slot maps of frame t (timed as "maps")
        r.gpu.timer.add_host("deform", (time.perf_counter() - t0) * 1e3)
        geometry_id, primitive_id, uv, t_hit = inputs
        return self.surface_pass.over(p_obj.shape[0], r_geometry_id=geometry_id, r_primitive_id=primitive_id,
                                      r_uv=uv, r_t_hit=t_hit, r_vertices=r.d_vertices, r_normals=r.d_normals,
                                      r_triangles=r.d_triangles, r_tri_offset=r.d_tri_offset,
                                      r_slot_base=self.d_bases, r_normals_t=self.frame_normals(t), r_frame=frame,
                                      rw_p_obj=p_obj, rw_n_obj=n_obj)
