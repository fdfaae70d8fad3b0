"""The procedural materials a scene may name, with their parameters (shaders/materials.cl).

Each material is a static layer (albedo, bumped normal, specular weight) evaluated by
`material_<name>` in shaders/materials.cl; the dynamic layer is the shared Blinn-Phong
`lighting()`. Parameters are 8 floats per object, in the order listed here. This table is the one
source of the ids and the parameter order: every kernel is built with them as -D defines
(`material_defines`: MATERIAL_BRICK=0, ..., BRICK_SCALE=0, ...), and materials.cl names them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from workbench.core.errors import WorkbenchError
from workbench.core.schema import Table


@dataclass(frozen=True)
class MaterialInfo:
    id: int  # the switch index in shaders/shade.cl
    params: tuple[tuple[str, float], ...]  # (name, default), at most 8
    specular_param: str | None = None  # which parameter scales the specular term, if any
    shininess: float = 1.0  # the Blinn-Phong exponent materials.cl sets (relit shading reads it)
    # User shaders (workbench/core/user_shaders.py): the declared (lo, hi) of each parameter, the file,
    # and True where the shading counts as view-dependent whatever the parameters (no `ks`).
    ranges: tuple[tuple[float, float], ...] | None = None
    source: str | None = None
    view_dependent: bool | None = None

    def specular(self, values: np.ndarray) -> float:
        if self.view_dependent:
            return 1.0
        if self.specular_param is None:
            return 0.0
        names = [n for n, _ in self.params]
        return float(values[names.index(self.specular_param)])


MATERIALS: dict[str, MaterialInfo] = {
    # Defaults suit a wall of 8×6 object units seen at 512×384; the tables in shaders/materials.cl
    # say what each parameter means.
    "brick": MaterialInfo(0, (("scale", 10.0), ("aspect", 0.5), ("mortar", 0.08), ("pits", 0.3),
                              ("bump", 1.0), ("seed", 0.0), ("variation", 1.0), ("ks", 0.25)), "ks", 24.0),
    "marble_checker": MaterialInfo(1, (("scale", 1.0), ("veins", 2.0), ("turbulence", 3.0), ("bump", 1.0),
                                       ("seed", 0.0), ("grout", 0.02), ("contrast", 0.85), ("ks", 0.6)), "ks", 80.0),
    "wood": MaterialInfo(2, (("scale", 6.0), ("distortion", 0.5), ("grain", 24.0), ("bump", 1.0),
                             ("seed", 0.0), ("axis", 1.0), ("grain_amt", 0.4), ("ks", 0.3)), "ks", 32.0),
    "voronoi": MaterialInfo(3, (("scale", 6.0), ("jitter", 0.9), ("groove", 0.12), ("bump", 1.0),
                                ("seed", 0.0), ("variation", 1.0), ("roughness", 0.5), ("ks", 0.5)), "ks", 48.0),
}


def material_params(name: str, tbl: Table | None, info: MaterialInfo | None = None) -> np.ndarray:
    """The 8-float parameter block of a material (MATERIALS[name], or `info`: a user shader's), from
    a scene file's `params` table."""
    info = info if info is not None else MATERIALS[name]
    out = np.zeros(8, np.float32)
    given = tbl.data if tbl is not None else {}
    known = {n for n, _ in info.params}
    for key in given:
        if key not in known:
            raise WorkbenchError(
                f"unknown parameter of '{name}' (known: {', '.join(sorted(known))})", file=tbl.file, field=tbl.path(key)
            )
    for i, (pname, default) in enumerate(info.params):
        out[i] = tbl.num(pname, default=default) if tbl is not None else default
    return out


PARAMS_PER_OBJECT = 8


def material_defines() -> dict[str, int]:
    """The ids and parameter slots of the built-in materials, as materials.cl reads them:
    MATERIAL_<NAME> (the id), MATERIAL_COUNT, MATERIAL_PARAMS and <NAME>_<PARAM> (the slot)."""
    out = {f"MATERIAL_{name.upper()}": info.id for name, info in MATERIALS.items()}
    out["MATERIAL_COUNT"] = len(MATERIALS)
    out["MATERIAL_PARAMS"] = PARAMS_PER_OBJECT
    for name, info in MATERIALS.items():
        out.update({f"{name.upper()}_{p.upper()}": i for i, (p, _) in enumerate(info.params)})
    return out
