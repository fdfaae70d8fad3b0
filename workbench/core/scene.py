"""Scenes as plain data: a TOML/JSON file (or a dict) of meshes, materials, motion, lights, camera.

Example (sessions/scenes/brick.toml):

    [scene]
    name = "brick"
    background = [0.05, 0.05, 0.08]

    [camera]
    eye = [0, 0, 6]
    target = [0, 0, 0]
    fov_y = 40
    motion = { type = "pan", velocity = [0.013, 0.004, 0] }

    [[objects]]
    name = "wall"
    mesh = "plane"            # plane | box | sphere | cylinder | torus | lathe | a path (OBJ, PLY, GLB, ...)
    size = [8, 6]
    material = "brick"        # a built-in material, or a user shader: an OpenCL C file next to the scene
    params = { scale = 4.0 }  # ("stripes.cl", workbench/core/user_shaders.py), checked against its @param lines
    motion = { type = "static" }

    [[lights]]
    position = [2, 3, 6]
    color = [1, 1, 1]
    # switch_on_frame = 8     # optional: the light is off (ambient only) before frame 8

Optional `[scene] events = [{ frame = 6, kind = "disocclusion" }]` names frames where something
happens that a method must recover from (kinds: EVENT_KINDS). The stability measures
(workbench/experiments/stability.py) also derive events from the scene itself: a camera `cut` at its
`at_frame`, a light's `switch_on_frame`.

Deforming meshes (workbench/core/deform.py): `mesh = "horse_*.ply"`-style key-frame sequences
(`key_frames`, `cycle`) or `deform = { type = "gallop" | "wave", ... }`; each deforming triangle
is one more "slot" in the frame record, so reprojection follows the vertices exactly.

Meshes are read with Open3D; everything about frame t (cameras, transforms, lights) is a pure
function of the file and t. A scene's shading "changes over time" when a light or an object
moves, or a view-dependent material is seen by a moving camera; only then does the amortized
method allocate its residual buffers (§6).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from workbench.core import deform, user_shaders
from workbench.core.errors import WorkbenchError
from workbench.core.materials import MATERIALS, MaterialInfo, material_params
from workbench.core.meshes import Mesh, _o3d
from workbench.core.motion import Motion, euler_matrix
from workbench.core.schema import Table, read_table
from workbench.core.user_shaders import UserShader

EVENT_KINDS = {"cut", "light_on", "disocclusion", "leave", "enter"}
# Float32 shading breaks down beyond these (tests/test_robustness.py): world coordinates of the
# eye, the light and object origins at any frame, and a pattern's feature coordinate scale × extent.
MAX_COORD = 1e8
MAX_PATTERN = 5e7

# Frame record layout, shared with the kernels through -D defines (shaders/common/frame.cl):
# float4 rows: world->camera 3×4, intrinsics, eye, light, light colour+ambient, background,
# then per object: object->world 3×4 and world->object 3×4.
FRAME_LAYOUT = {
    "FR_CAM": 0,
    "FR_INTR": 3,
    "FR_EYE": 4,
    "FR_LIGHT": 5,
    "FR_LIGHT_COLOR": 6,
    "FR_BACKGROUND": 7,
    "FR_OBJ": 8,
    "FR_OBJ_STRIDE": 6,
}


MAX_PARAM = 1e6  # any material parameter (a bump of 1e20 overflows the shaders' float32)
# Parameters that divide (smoothstep's edge width): 0 gives 0/0 on a regular jitter-free grid.
PARAM_LO = {("voronoi", "groove"): 1e-6}


def _check_object_range(ot: Table, mat: str, params: np.ndarray, mesh: Mesh, scale: float,
                        info: MaterialInfo | None = None) -> None:
    """Refuse what float32 shading cannot represent (NaN in the kernels otherwise), and a user
    shader's parameters outside the ranges its file declares."""
    info = info if info is not None else MATERIALS[mat]
    names = [n for n, _ in info.params]
    for i, name in enumerate(names):
        lo, hi = info.ranges[i] if info.ranges else (PARAM_LO.get((mat, name), -MAX_PARAM), MAX_PARAM)
        if not lo <= float(params[i]) <= hi:
            declared = f" (declared in {info.source})" if info.source else ""
            raise WorkbenchError(f"must lie in [{lo:g}, {hi:g}]{declared}, got {float(params[i]):g}",
                                 file=ot.file, field=ot.path(f"params.{name}"))
    extent = float(np.abs(mesh.vertices).max())
    if extent * scale > MAX_COORD:
        raise WorkbenchError(f"object reaches {extent * scale:.3g} world units from its origin (at most {MAX_COORD:g})",
                             file=ot.file, field=ot.path("scale" if ot.has("scale") else "mesh"))
    if info.source is None and "scale" in names and abs(float(params[names.index("scale")])) * extent > MAX_PATTERN:
        raise WorkbenchError(f"pattern too fine for an object this large: scale × extent = "
                             f"{abs(float(params[names.index('scale')])) * extent:.3g} (at most {MAX_PATTERN:g})",
                             file=ot.file, field=ot.path("params.scale"))


# }}}


@dataclass
class SceneObject:
    name: str
    mesh: Mesh
    material: str
    params: np.ndarray  # (8,) float32, material parameters in the order of MATERIALS
    rest: np.ndarray  # 4×4 object->world at rest
    motion: Motion
    user: MaterialInfo | None = None  # a user shader's (material is then its file, "stripes.cl")
    deform: Any = None  # a deforming mesh's vertex animation (workbench/core/deform.py), None: rigid

    @property
    def info(self) -> MaterialInfo:
        """The material's id, parameters and shininess (built-in or user shader)."""
        return self.user if self.user is not None else MATERIALS[self.material]


@dataclass
class Light:
    position: np.ndarray
    color: np.ndarray
    motion: Motion
    switch_on_frame: int | None = None  # off (colour 0, ambient only) before this frame


@dataclass
class Camera:
    eye: np.ndarray
    target: np.ndarray
    up: np.ndarray
    fov_y: float
    motion: Motion


@dataclass
class Scene:
    name: str
    objects: list[SceneObject]
    lights: list[Light]
    camera: Camera
    background: np.ndarray
    ambient: float
    source: Any = None  # the file path or "<dict>"
    raw: dict[str, Any] = field(default_factory=dict)
    _rc_cache: tuple[int, Any] | None = None
    # view(t) and frame_record(t, w, h), which every method asks for several times per frame
    # (amortized: 13 views, ~4 ms at 512×384): pure functions of t, kept read-only.
    _memo: dict[tuple, Any] = field(default_factory=dict, repr=False, compare=False)
    events: list[tuple[int, str]] = field(default_factory=list)  # [scene] events: (frame, kind)
    # The user shader files the objects name (workbench/core/user_shaders.py), id USER_BASE + index.
    user_shaders: list[UserShader] = field(default_factory=list)
    # `[scene] dynamic_shading = true|false`: what the file says, over what the lights and motions imply.
    dynamic_shading_given: bool | None = None

    # {{{ loading

    @staticmethod
    def load(path: str | Path) -> Scene:
        p = Path(path)
        return Scene.from_dict(read_table(p), file=p, base=p.parent)

    @staticmethod
    def from_dict(data: dict[str, Any], file: object = "<dict>", base: Path | None = None) -> Scene:
        root = Table(data, file)
        root.reject_unknown({"scene", "camera", "objects", "lights"})
        head = root.table("scene", default={}) or Table({}, file, "scene")
        head.reject_unknown({"name", "background", "ambient", "dynamic_shading", "events"})
        cam_t = root.table("camera")
        camera = Scene.parse_camera(cam_t)
        objects = []
        shaders: dict[Path, int] = {}  # user shader file -> index in user_list
        user_list: list[UserShader] = []
        for ot in root.list_of_tables("objects", min_len=1):
            ot.reject_unknown(
                {"name", "mesh", "size", "radius", "tube_radius", "height", "resolution", "profile", "segments",
                 "material", "params", "translate", "rotate_deg", "scale", "motion"} | deform.OBJECT_KEYS
            )
            mat = ot.str("material")
            user = None
            if user_shaders.is_user_shader(mat):
                shader = user_shaders.load(mat, base, file, ot.path("material"))
                k = shaders.setdefault(shader.path, len(user_list))
                if k == len(user_list):
                    user_list.append(shader)
                user = user_list[k].info(k)
            elif mat not in MATERIALS:
                raise WorkbenchError(
                    f"unknown shader '{mat}' (one of {', '.join(sorted(MATERIALS))}, or a user shader file "
                    f"'NAME.cl')", file=file, field=ot.path("material")
                )
            params = material_params(mat, ot.table("params", default={}), user)
            rest = np.eye(4)
            s = ot.num("scale", default=1.0, lo=1e-9)
            rest[:3, :3] = euler_matrix(ot.vec("rotate_deg", 3, default=[0, 0, 0])) * s
            rest[:3, 3] = ot.vec("translate", 3, default=[0, 0, 0])
            mesh, deformer = deform.load_object_mesh(ot, base)  # a plain mesh, or a deforming one
            _check_object_range(ot, mat, params, mesh, s, user)
            objects.append(
                SceneObject(
                    name=ot.str("name", default=f"object{len(objects)}"),
                    mesh=mesh,
                    material=mat,
                    params=params,
                    rest=rest,
                    motion=Motion.parse(ot.table("motion", default=None), "object"),
                    user=user,
                    deform=deformer,
                )
            )
        lights = []
        for lt in root.list_of_tables("lights", default=[]):
            lt.reject_unknown({"position", "color", "motion", "switch_on_frame"})
            if np.abs(lt.vec("color", 3, default=[1, 1, 1])).max() > MAX_PARAM:
                raise WorkbenchError(f"must lie within ±{MAX_PARAM:g}", file=file, field=lt.path("color"))
            lights.append(
                Light(lt.vec("position", 3), lt.vec("color", 3, default=[1, 1, 1]),
                      Motion.parse(lt.table("motion", default=None), "light"),
                      lt.int("switch_on_frame", lo=0) if lt.has("switch_on_frame") else None)
            )
        if len(lights) > 1:
            raise WorkbenchError("at most one light is supported", file=file, field="lights")
        if not lights:  # a headlight-free default: one white light above the camera
            lights.append(Light(camera.eye + np.array([0.0, 2.0, 0.0]), np.ones(3), Motion("light", "static", {})))
        bg = head.vec("background", 3, default=[0.05, 0.05, 0.08])
        if np.abs(bg).max() > MAX_PARAM:  # kernels hold colours in float32
            raise WorkbenchError(f"must lie within ±{MAX_PARAM:g}", file=file, field=head.path("background"))
        scene = Scene(
            name=head.str("name", default=Path(str(file)).stem),
            objects=objects,
            lights=lights,
            camera=camera,
            background=bg,
            ambient=head.num("ambient", default=0.15, lo=0.0, hi=1.0),
            source=file,
            raw=data,
            user_shaders=user_list,
        )
        if head.has("dynamic_shading"):
            scene.dynamic_shading_given = head.bool("dynamic_shading")
        for et in head.list_of_tables("events", default=[]):
            et.reject_unknown({"frame", "kind"})
            scene.events.append((et.int("frame", lo=0), et.str("kind", choices=EVENT_KINDS)))
        return scene

    @staticmethod
    def parse_camera(cam_t: Table) -> Camera:
        cam_t.reject_unknown({"eye", "target", "up", "fov_y", "motion"})
        eye = cam_t.vec("eye", 3)
        target = cam_t.vec("target", 3)
        if np.linalg.norm(target - eye) < 1e-9:
            raise WorkbenchError("eye and target coincide", file=cam_t.file, field=cam_t.path("target"))
        up = cam_t.vec("up", 3, default=[0, 1, 0], nonzero=True)
        if np.linalg.norm(np.cross(target - eye, up)) < 1e-9 * np.linalg.norm(target - eye):
            raise WorkbenchError("up is parallel to the view direction", file=cam_t.file, field=cam_t.path("up"))
        return Camera(eye, target, up, cam_t.num("fov_y", default=40.0, lo=1.0, hi=170.0),
                      Motion.parse(cam_t.table("motion", default=None), "camera"))

    def with_camera(self, cam_t: Table) -> Scene:
        """The same scene seen along another camera path (a session may override the camera)."""
        data = dict(self.raw)
        data["camera"] = cam_t.data
        out = Scene(self.name, self.objects, self.lights, Scene.parse_camera(cam_t), self.background,
                    self.ambient, self.source, data)
        out.dynamic_shading_given = self.dynamic_shading_given
        out.events = list(self.events)
        out.user_shaders = list(self.user_shaders)
        return out

    # }}}

    # {{{ frame t as a pure function

    def _in_range(self, p: np.ndarray, t: float, what: str, field_name: str) -> np.ndarray:
        """A position at frame t, refused (one-line error) where float32 kernels cannot represent it."""
        if not (np.all(np.isfinite(p)) and float(np.abs(p).max()) <= MAX_COORD):
            raise WorkbenchError(f"{what} leaves the representable range at frame {t:g} "
                                 f"(|coordinate| at most {MAX_COORD:g})", file=self.source, field=field_name)
        return p

    def object_to_world(self, o: int, t: float) -> np.ndarray:
        obj = self.objects[o]
        if obj.motion.type == "rotate":
            # `rotate` spins the object about its own (object-space) center: conjugate by the rest pose.
            m = obj.rest @ obj.motion.rigid(t)
        else:
            m = obj.motion.rigid(t) @ obj.rest
        self._in_range(m[:3, 3], t, f"object '{obj.name}'", f"objects[{o}].motion")
        return m

    def light_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        light = self.lights[0]
        m = light.motion.rigid(t)
        pos = self._in_range(m[:3, :3] @ light.position + m[:3, 3], t, "the light", "lights[0].position")
        if light.switch_on_frame is not None and t < light.switch_on_frame:
            return pos, np.zeros(3)  # not switched on yet: ambient only
        return pos, light.color

    def _remember(self, key: tuple, value: Any) -> Any:
        if len(self._memo) >= 256:
            self._memo.clear()
        for a in value if isinstance(value, tuple) else (value,):
            a.flags.writeable = False
        self._memo[key] = value
        return value

    def view(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(world->camera 3×4 in OpenCV axes: x right, y down, z forward; eye position)."""
        hit = self._memo.get(("view", t))
        return hit if hit is not None else self._remember(("view", t), self._view(t))

    def _view(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        c = self.camera
        eye, target, up = c.motion.camera(t, c.eye, c.target, c.up)
        self._in_range(eye, t, "the camera", "camera.eye")
        fwd = target - eye
        if not np.linalg.norm(fwd) >= 1e-9:  # also NaN
            raise WorkbenchError(f"eye and target coincide at frame {t:g}", file=self.source, field="camera.target")
        fwd = fwd / np.linalg.norm(fwd)
        right = np.cross(fwd, up)
        nr = np.linalg.norm(right)
        if nr < 1e-9:
            raise WorkbenchError(f"camera looks along its up vector at frame {t}", file=self.source, field="camera.up")
        right /= nr
        down = np.cross(fwd, right)
        r = np.stack([right, down, fwd])
        return np.concatenate([r, (-r @ eye)[:, None]], axis=1), eye

    def intrinsics(self, width: int, height: int) -> np.ndarray:
        fy = 0.5 * height / math.tan(math.radians(self.camera.fov_y) / 2)
        return np.array([[fy, 0, width / 2], [0, fy, height / 2], [0, 0, 1]])

    def frame_record(self, t: float, width: int, height: int) -> np.ndarray:
        """Everything a kernel needs to know about frame t, as float4 rows (FRAME_LAYOUT)."""
        key = ("record", t, width, height)
        hit = self._memo.get(key)
        return hit if hit is not None else self._remember(key, self._frame_record(t, width, height))

    def _frame_record(self, t: float, width: int, height: int) -> np.ndarray:
        n = len(self.objects)
        L = FRAME_LAYOUT
        rec = np.zeros((L["FR_OBJ"] + L["FR_OBJ_STRIDE"] * n, 4), np.float64)
        w2c, eye = self.view(t)
        k = self.intrinsics(width, height)
        rec[0:3] = w2c
        rec[L["FR_INTR"]] = [k[0, 0], k[1, 1], k[0, 2], k[1, 2]]
        rec[L["FR_EYE"], :3] = eye
        lp, lc = self.light_at(t)
        rec[L["FR_LIGHT"], :3] = lp
        rec[L["FR_LIGHT_COLOR"], :3] = lc
        rec[L["FR_LIGHT_COLOR"], 3] = self.ambient
        rec[L["FR_BACKGROUND"], :3] = self.background
        for o in range(n):
            m = self.object_to_world(o, t)
            base = L["FR_OBJ"] + L["FR_OBJ_STRIDE"] * o
            rec[base : base + 3] = m[:3]
            rec[base + 3 : base + 6] = np.linalg.inv(m)[:3]
        if any(o.deform is not None for o in self.objects):  # one more "object" per deforming triangle
            rec = np.concatenate([rec, deform.slot_rows(self, t)])
        return rec.astype(np.float32)

    def raycasting_scene(self, t: int) -> Any:
        """Open3D RaycastingScene of the world-space meshes at frame t (geometry id = object index)."""
        if self._rc_cache is not None and self._rc_cache[0] == t:
            return self._rc_cache[1]
        o3d = _o3d()
        rc = o3d.t.geometry.RaycastingScene()
        for o, obj in enumerate(self.objects):
            m = self.object_to_world(o, t)
            if obj.deform is not None:  # the vertices at frame t (workbench/core/deform.py)
                vw = deform.world_vertices(self, o, t)
            else:
                vw = (obj.mesh.vertices.astype(np.float64) @ m[:3, :3].T + m[:3, 3]).astype(np.float32)
            gid = rc.add_triangles(o3d.core.Tensor(vw), o3d.core.Tensor(obj.mesh.triangles.astype(np.uint32)))
            assert gid == o, "Open3D geometry ids are expected in insertion order"
        self._rc_cache = (t, rc)
        return rc

    @property
    def dynamic_shading(self) -> bool:
        """Does shading at a fixed surface point change over time (§6)? Then residuals are needed."""
        if self.dynamic_shading_given is not None:
            return self.dynamic_shading_given
        if self._lights_change():
            return True
        if any(not o.motion.is_static or o.deform is not None for o in self.objects):
            return True  # a moving or deforming object turns under a fixed light
        view_dependent = any(o.info.specular(o.params) > 0 for o in self.objects)
        return view_dependent and not self.camera.motion.is_static

    def _lights_change(self) -> bool:
        """A light moves or is switched on during the run."""
        return any(not light.motion.is_static or light.switch_on_frame is not None for light in self.lights)

    def static_shading(self) -> list[bool]:
        """Per object: does its shading at a fixed surface point stay the same over time? Every
        light still and never switched, the object still (no motion, no deformation), and its
        shading view-independent or the camera still. (False for all where the scene declares its
        shading dynamic.)"""
        if self.dynamic_shading_given or self._lights_change():
            return [False] * len(self.objects)
        return [o.motion.is_static and o.deform is None and (o.info.specular(o.params) == 0
                                                              or self.camera.motion.is_static)
                for o in self.objects]

    def digest(self) -> str:
        """A stable hash of the scene data (for the ground-truth cache)."""
        blob = json.dumps(self.raw, sort_keys=True, default=str).encode()
        for obj in self.objects:
            blob += obj.mesh.vertices.tobytes() + obj.mesh.triangles.tobytes()
        blob += deform.digest(self)  # b"" for a rigid scene
        for shader in self.user_shaders:  # what a user shader computes is its source (none: as before)
            blob += b"user shader\0" + shader.spec.encode() + b"\0" + shader.source.encode()
        return hashlib.sha256(blob).hexdigest()[:16]

    # }}}
