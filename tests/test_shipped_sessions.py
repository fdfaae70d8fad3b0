"""The shipped sessions (SPEC §3, §9) and the `lathe` primitive their scenes use.

Every sessions/*.toml found on disk loads and renders 2 frames at 48×36 with every method,
with finite colours and maps; new sessions are covered without touching this file.
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import SESSIONS, TINY, make_scene
from workbench.core.errors import WorkbenchError
from workbench.engine import session as session_mod
from workbench.engine.loop import Sink, run

SESSION_FILES = sorted(SESSIONS.glob("*.toml"))
ALL_METHODS = ["noaa", "jittered", "ss2", "ss3", "ss4", "amortized", "taa"]


def test_sessions_found():
    names = {p.stem for p in SESSION_FILES}
    assert {"brick_pan", "disocclusion", "moving_light", "figure", "teapot", "indoor"} <= names


@pytest.mark.parametrize("path", SESSION_FILES, ids=lambda p: p.stem)
def test_shipped_session_runs(path, gpu):
    s = session_mod.load(path)
    assert s.frames >= 1 and s.size[0] <= 512 and s.size[1] <= 384
    assert s.methods
    s.size, s.frames, s.gt_samples, s.quality_every, s.quality_start = TINY, 2, 8, 1, None
    s.methods = list(ALL_METHODS)
    seen: dict[str, int] = {}

    def check(key, t, out):
        seen[key] = seen.get(key, 0) + 1
        assert out.color.shape == (TINY[1], TINY[0], 3), key
        assert np.all(np.isfinite(out.color)), f"{path.stem}/{key} frame {t}: non-finite colour"
        assert np.all(np.isfinite(out.evals)), f"{path.stem}/{key} frame {t}: non-finite evals"
        for name, m in out.maps.items():
            a = np.asarray(m)
            if a.dtype.kind in "fc":
                assert np.all(np.isfinite(a)), f"{path.stem}/{key} frame {t}: non-finite map {name}"

    res = run(s, progress=False, sinks=[Sink(output=check)])
    assert seen == {k: 2 for k in ALL_METHODS}
    for key in ALL_METHODS:
        assert np.all(np.isfinite(res.showcase[key]))
    ref = res.showcase["groundtruth"]
    assert np.all(np.isfinite(ref))
    # The camera sees something other than the background.
    bg = np.asarray(s.scene.background, np.float32)
    assert np.mean(np.any(np.abs(ref - bg) > 0.02, axis=-1)) > 0.3


# {{{ lathe

VASE = [[0.0, 0.0], [0.5, 0.0], [0.8, 0.4], [0.4, 1.0], [0.0, 1.0]]


def lathe(profile, **extra):
    return {"name": "pot", "mesh": "lathe", "profile": profile, "material": "voronoi", **extra}


def test_lathe_closed_and_outward():
    import open3d as o3d

    for prof in (VASE, [[0.5, 0.0], [0.5, 1.0]]):  # on the axis at both ends, and capped ends
        m = make_scene([lathe(prof, segments=32)]).objects[0].mesh
        om = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(m.vertices.astype(np.float64)),
                                       o3d.utility.Vector3iVector(m.triangles))
        assert om.is_watertight()
        c = m.vertices - np.array([0, 0.5, 0], np.float32)
        assert np.all(np.sum(m.normals * c, axis=1) > 0)  # normals point out
        assert np.abs(m.vertices[:, [0, 2]]).max() <= max(r for r, _ in prof) + 1e-6
        assert m.vertices[:, 1].min() == 0 and m.vertices[:, 1].max() == 1


def test_lathe_is_hit():
    """Rays from every side hit the lathe (no holes at the seam, the caps or the axis)."""
    import open3d as o3d

    m = make_scene([lathe(VASE)]).objects[0].mesh
    rc = o3d.t.geometry.RaycastingScene()
    rc.add_triangles(o3d.core.Tensor(m.vertices), o3d.core.Tensor(m.triangles.astype(np.uint32)))
    rays = []
    for a in np.linspace(0, 2 * np.pi, 37):
        for h in np.linspace(0.05, 0.95, 7):
            o = np.array([3 * np.cos(a), h, 3 * np.sin(a)])
            d = np.array([0, h, 0]) - o
            rays.append([*o, *(d / np.linalg.norm(d))])
    rays += [[0.01, 3, 0.02, 0, -1, 0], [0.01, -3, 0.02, 0, 1, 0]]  # along the axis, top and bottom
    hit = rc.cast_rays(o3d.core.Tensor(np.array(rays, np.float32)))["t_hit"].numpy()
    assert np.all(np.isfinite(hit))


@pytest.mark.parametrize("profile,must", [
    ([[0.5, 0.0]], "at least 2 points"),
    ([[0.5, 0.0], [-0.2, 1.0]], "radius must be >= 0"),
    ([[0.5, "a"], [0.5, 1.0]], "number pairs"),
    ([[0.5, 0.0, 1.0], [0.5, 1.0]], "number pairs"),
    ("tall", "number pairs"),
    ([[0.0, 0.0], [0.0, 1.0]], "radius > 0"),
])
def test_lathe_bad_profile(profile, must):
    with pytest.raises(WorkbenchError) as ei:
        make_scene([lathe(profile)])
    msg = str(ei.value)
    assert "\n" not in msg and must in msg and "objects[0].profile" in msg


def test_lathe_bad_segments():
    with pytest.raises(WorkbenchError, match=r"objects\[0\]\.segments"):
        make_scene([lathe(VASE, segments=2)])
    with pytest.raises(WorkbenchError, match=r"objects\[0\]\.segments"):
        make_scene([lathe(VASE, segments=12.5)])


def test_lathe_missing_profile():
    with pytest.raises(WorkbenchError, match=r"objects\[0\]\.profile.*required"):
        make_scene([{"name": "pot", "mesh": "lathe", "material": "wood"}])

# }}}
