"""The procedural materials a scene may name, with their parameters (shaders/materials.cl).

Each material is a static layer (albedo, bumped normal, specular weight) evaluated by
`material_<name>` in shaders/materials.cl; the dynamic layer is the shared Blinn-Phong
`lighting()`. Parameters are 8 floats per object, in the order listed here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from workbench.errors import WorkbenchError
from workbench.schema import Table


@dataclass(frozen=True)
class MaterialInfo:
    id: int  # the switch index in shaders/shade.cl
    params: tuple[tuple[str, float], ...]  # (name, default), at most 8
    specular_param: str | None = None  # which parameter scales the specular term, if any

    def specular(self, values: np.ndarray) -> float:
        if self.specular_param is None:
            return 0.0
        names = [n for n, _ in self.params]
        return float(values[names.index(self.specular_param)])


MATERIALS: dict[str, MaterialInfo] = {
    "brick": MaterialInfo(0, (("scale", 4.0), ("mortar", 0.08), ("pits", 0.5), ("bump", 1.0),
                              ("seed", 0.0), ("ks", 0.0), ("shininess", 32.0)), "ks"),
    "marble_checker": MaterialInfo(1, (("scale", 1.0), ("veins", 6.0), ("turbulence", 4.0),
                                       ("ks", 0.3), ("shininess", 48.0)), "ks"),
    "wood": MaterialInfo(2, (("scale", 1.0), ("rings", 12.0), ("grain", 1.0), ("ks", 0.15),
                             ("shininess", 24.0)), "ks"),
    "voronoi": MaterialInfo(3, (("scale", 4.0), ("groove", 0.1), ("bump", 1.0), ("seed", 0.0),
                                ("ks", 0.5), ("shininess", 40.0)), "ks"),
}


def material_params(name: str, tbl: Table | None) -> np.ndarray:
    """The 8-float parameter block of a material, from a scene file's `params` table."""
    info = MATERIALS[name]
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
