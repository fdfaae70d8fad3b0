"""User shaders: an OpenCL C file of the user's, next to the scene, as an object's material.

A scene object names the file as its material (`material = "stripes.cl"`, relative to the scene
file; to the working folder for a scene given as a dict). The file defines the static layer as a
one-sample function, with the scalar helpers of shaders/noise.cl (nz_fbm, nz_grad, nz_hash3i,
nz_smoothstep, ...) and the `Material` record of shaders/materials.cl at hand:

    // @param scale  8.0  [0.1, 100]    stripes per object unit
    // @param ks     0.3  [0, 1]        specular weight
    // @shininess 32
    void user_material(float3 p, float3 n, __global const float* prm, Material* m)
    {
        m->albedo = ...; m->normal = n; m->ks = PRM_ks;   // or prm[1]
    }

p is the object-space point, n the object-space unit geometric normal, prm the object's
parameters in the order declared (also as PRM_<name>). The function sets the albedo (linear RGB in
[0, 1]), the bumped object-space unit normal and the specular weight; before the call they hold
(0.5, 0.5, 0.5), n and 0. m->shininess is set to the file's `@shininess` (default 32) after the
call, so the relit amortized modes, which read it per object, light it the same.

The dynamic layer is the shared Blinn-Phong lighting of materials.cl, unless the file also defines

    float3 user_lighting(Material m, float3 n_world, float3 pos_world, float3 eye_world,
                         float3 light_pos_world, float3 light_color, float ambient,
                         __global const float* prm)

(what materials.cl `lighting` takes, and the parameters): the static layer at the point, the
bumped normal in world space (unit, on the camera's side), the world point, the eye, the frame's
light and its colour, the ambient weight; it returns linear RGB. Pass "shade" calls it for the
object's samples (every method, the ground truth) and amortized's relit and native forms for each
buffer's reconstruction (gather.cl: there m is the reconstruction, its normal renormalized, ks and
shininess widened as for the shared lighting). A user lighting counts as view-dependent.

`// @param NAME DEFAULT [LO, HI]` declares a parameter (at most 8, each range within ±1e6); scene
files are checked against them (an unknown name, a value out of range or not finite is a one-line
error naming the scene file and field). A parameter named `ks` scales the specular term as in the
built-in materials (0: the shading is not view-dependent); without one the material counts as
view-dependent.

Build: the user files of a scene are copied into one generated header (`header()`), each
renamed `user_material_<k>` with `#line` directives so the compiler's messages name the user's
file and line; the header sits in the cache folder under a name that is the hash of its content,
and every kernel that includes materials.cl includes it through the define USER_MATERIALS_H
(`Renderer.defines`, which the methods copy). Material ids: USER_BASE + k, k-th distinct file of
the scene. A scene without user shaders builds exactly the programs it built before. The files
of one scene share one program: each file's top-level functions (found by `parse_source`) are
renamed `<name>__user<k>` by #define before its source and #undef after, and its own #defines are
undone after it, so two files may define helpers of the same name. Types they declare are shared.
"""

from __future__ import annotations

import hashlib
import math
import os
import re
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from workbench.core.errors import WorkbenchError
from workbench.core.materials import MaterialInfo

USER_BASE = 16  # the first material id of a user shader (materials.cl MATERIAL_USER_BASE)
MAX_USER_PARAMS = 8
MAX_VALUE = 1e6  # as scene.MAX_PARAM: float32 shading
DEFAULT_SHININESS = 32.0
MAX_SOURCE_BYTES = 1 << 20
SUFFIX = ".cl"

_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_PARAM = re.compile(r"^\s*//\s*@param\s+(?P<name>\S+)\s+(?P<default>\S+)\s*\[\s*(?P<lo>[^,\]]+?)\s*,"
                    r"\s*(?P<hi>[^\]]+?)\s*\](?P<doc>.*)$")
_DIRECTIVE = re.compile(r"^\s*//\s*@(?P<what>\w+)\b(?P<rest>.*)$")
_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def is_user_shader(material: str) -> bool:
    return material.endswith(SUFFIX)


@dataclass(frozen=True)
class UserParam:
    name: str
    default: float
    lo: float
    hi: float
    doc: str = ""


@dataclass(frozen=True)
class UserShader:
    """One user shader file as loaded (its source is kept: what is built is what was hashed)."""

    spec: str  # the material as the scene names it ("stripes.cl")
    path: Path  # resolved
    display: str  # the path messages name (the scene's folder joined with spec)
    source: str
    params: tuple[UserParam, ...]
    shininess: float
    helpers: tuple[str, ...] = ()  # its top-level functions other than user_material / user_lighting
    macros: tuple[str, ...] = ()  # the names it #defines
    lighting: bool = False  # defines user_lighting (its own dynamic layer)

    @property
    def digest(self) -> str:
        return hashlib.sha256(self.source.encode()).hexdigest()[:16]

    def info(self, index: int) -> MaterialInfo:
        names = [p.name for p in self.params]
        return MaterialInfo(USER_BASE + index, tuple((p.name, p.default) for p in self.params),
                            "ks" if "ks" in names else None, self.shininess,
                            ranges=tuple((p.lo, p.hi) for p in self.params), source=self.display,
                            view_dependent=None if "ks" in names and not self.lighting else True)


def _number(text: str, where: str, what: str) -> float:
    if not re.fullmatch(_NUM, text.strip()):
        raise WorkbenchError(f"{what} '{text.strip()}' is not a number", file=where)
    v = float(text)
    if not math.isfinite(v) or abs(v) > MAX_VALUE:
        raise WorkbenchError(f"{what} {text.strip()} must be finite and within ±{MAX_VALUE:g}", file=where)
    return v


def parse_declarations(source: str, display: str) -> tuple[tuple[UserParam, ...], float]:
    """The `// @param` and `// @shininess` lines of a user shader (one-line errors naming file:line)."""
    params: list[UserParam] = []
    shininess = DEFAULT_SHININESS
    for lineno, line in enumerate(source.splitlines(), 1):
        d = _DIRECTIVE.match(line)
        if d is None:
            continue
        where = f"{display}:{lineno}"
        what = d.group("what")
        if what == "param":
            m = _PARAM.match(line)
            if m is None:
                raise WorkbenchError("expected '// @param NAME DEFAULT [LO, HI]'", file=where)
            name = m.group("name")
            if not _IDENT.match(name):
                raise WorkbenchError(f"parameter name '{name}' is not an identifier", file=where)
            if name in {p.name for p in params}:
                raise WorkbenchError(f"parameter '{name}' is declared twice", file=where)
            if len(params) == MAX_USER_PARAMS:
                raise WorkbenchError(f"at most {MAX_USER_PARAMS} parameters", file=where)
            default = _number(m.group("default"), where, f"default of '{name}'")
            lo = _number(m.group("lo"), where, f"lower bound of '{name}'")
            hi = _number(m.group("hi"), where, f"upper bound of '{name}'")
            if not lo <= default <= hi:
                raise WorkbenchError(f"default {default:g} of '{name}' is outside [{lo:g}, {hi:g}]", file=where)
            params.append(UserParam(name, default, lo, hi, m.group("doc").strip()))
        elif what == "shininess":
            shininess = _number(d.group("rest"), where, "shininess")
            if not 0.0 < shininess <= 4096.0:
                raise WorkbenchError(f"shininess {shininess:g} must lie in (0, 4096]", file=where)
        else:
            raise WorkbenchError(f"unknown declaration '@{what}' (known: @param, @shininess)", file=where)
    if not re.search(r"\buser_material\s*\(", source):
        raise WorkbenchError("defines no 'void user_material(float3 p, float3 n, __global const float* prm, "
                             "Material* m)'", file=display)
    return tuple(params), shininess


LIGHTING_TYPES = ("Material", "float3", "float3", "float3", "float3", "float3", "float", "__global const float*")
LIGHTING_SIGNATURE = ("float3 user_lighting(Material m, float3 n_world, float3 pos_world, float3 eye_world, "
                      "float3 light_pos_world, float3 light_color, float ambient, __global const float* prm)")
ENTRY_POINTS = ("user_material", "user_lighting")
_FIELDS = {"albedo", "normal", "ks", "shininess", "prm", "m", "p", "n"}  # never renamed
_FUNC = re.compile(r"\b([A-Za-z_]\w*)\s*\(([^(){};]*)\)\s*\{")


def _blank(source: str) -> str:
    """The source with comments, string and character literals blanked (newlines kept)."""
    out, i, n = [], 0, len(source)
    while i < n:
        c = source[i]
        if source.startswith("//", i):
            j = source.find("\n", i)
            j = n if j < 0 else j
        elif source.startswith("/*", i):
            j = source.find("*/", i + 2)
            j = n if j < 0 else j + 2
        elif c in "\"'":
            j = i + 1
            while j < n and source[j] != c and source[j] != "\n":
                j += 2 if source[j] == "\\" else 1
            j = min(j + 1, n)
        else:
            out.append(c)
            i += 1
            continue
        out.append(re.sub(r"[^\n]", " ", source[i:j]))
        i = j
    return "".join(out)


def _top_level(text: str) -> str:
    """Only what lies outside braces (an opening brace at the top kept), preprocessor lines blanked;
    offsets as in `text`."""
    out, depth, directive = [], 0, False
    for line in text.split("\n"):
        if directive or depth == 0 and line.lstrip().startswith("#"):
            directive = line.rstrip().endswith("\\")  # continued on the next line
            out.append(" " * len(line))
            continue
        keep = []
        for c in line:
            if c == "{":
                keep.append("{" if depth == 0 else " ")
                depth += 1
            elif c == "}":
                depth = max(depth - 1, 0)
                keep.append(" ")
            else:
                keep.append(c if depth == 0 else " ")
        out.append("".join(keep))
    return "\n".join(out)


def _type(text: str) -> tuple[str, ...]:
    """A parameter's type as compared: `global` as `__global`; const dropped on values; pointers' words sorted."""
    toks = ["__global" if t == "global" else t for t in re.findall(r"[A-Za-z_]\w*|\*", text)]
    return tuple(sorted(toks)) if "*" in toks else tuple(t for t in toks if t != "const")


def parse_source(source: str, display: str) -> tuple[tuple[str, ...], tuple[str, ...], bool]:
    """The file's top-level helper functions, its #define names, and whether it defines
    user_lighting (its signature checked: a one-line error naming file:line)."""
    src = source.replace("\r\n", "\n")
    text = _blank(src)
    macros = tuple(dict.fromkeys(re.findall(r"(?m)^[ \t]*#[ \t]*define[ \t]+([A-Za-z_]\w*)", text)))
    top = _top_level(text)
    helpers: list[str] = []
    lighting = False
    for m in _FUNC.finditer(top):
        name = m.group(1)
        if name in ("if", "for", "while", "switch", "return", "sizeof"):
            continue
        if name == "user_lighting":
            start = max(top.rfind(";", 0, m.start()), top.rfind("{", 0, m.start()))
            ret = _type(top[start + 1:m.start()])
            params = [re.sub(r"[A-Za-z_]\w*\s*$", "", p.strip()) for p in m.group(2).split(",") if p.strip()]
            if not ret or ret[-1] != "float3" or [_type(p) for p in params] != [_type(t) for t in LIGHTING_TYPES]:
                sig = " ".join(top[start + 1:m.end() - 1].split())
                raise WorkbenchError(f"'user_lighting' must be '{LIGHTING_SIGNATURE}' (got '{sig}')",
                                     file=f"{display}:{top.count(chr(10), 0, m.start()) + 1}")
            lighting = True
        elif name not in ENTRY_POINTS and name not in _FIELDS and name not in helpers:
            helpers.append(name)
    use = re.search(r"\buser_lighting\b", top)
    if not lighting and use is not None:
        raise WorkbenchError(f"declares 'user_lighting' but does not define it as '{LIGHTING_SIGNATURE}'",
                             file=f"{display}:{top.count(chr(10), 0, use.start()) + 1}")
    return tuple(helpers), macros, lighting


def load(spec: str, base: Path | None, file: object, field: str) -> UserShader:
    """The user shader a scene object names (`file`/`field`: the scene file and the object's field)."""
    rel = Path(spec)
    folder = base if base is not None else Path.cwd()
    path = rel if rel.is_absolute() else folder / rel
    display = str(path) if rel.is_absolute() or base is None else str(base / rel)
    if not path.is_file():
        raise WorkbenchError(f"user shader '{spec}' not found (looked for {display})", file=file, field=field)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise WorkbenchError(f"user shader '{spec}' cannot be read ({exc.strerror})", file=file, field=field) from None
    if len(data) > MAX_SOURCE_BYTES:
        raise WorkbenchError(f"larger than {MAX_SOURCE_BYTES} bytes", file=display)
    try:
        source = data.decode("utf-8")
    except UnicodeDecodeError:
        raise WorkbenchError("is not UTF-8 text", file=display) from None
    params, shininess = parse_declarations(source, display)
    helpers, macros, lighting = parse_source(source, display)
    return UserShader(spec, path.resolve(), display, source, params, shininess, helpers, macros, lighting)


# {{{ the generated header


def _c_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def header_source(shaders: list[UserShader], header_name: str) -> str:
    """The OpenCL C that materials.cl includes for these user shaders (ids USER_BASE + k)."""
    out = ["// Generated by workbench/core/user_shaders.py from a scene's user shaders: do not edit.",
           f"#define MATERIAL_USER_BASE {USER_BASE}", ""]
    for k, s in enumerate(shaders):
        out += [f"// user shader {k}: {s.display}", f"#define user_material user_material_{k}"]
        if s.lighting:
            out.append(f"#define user_lighting user_lighting_{k}")
        out += [f"#define {h} {h}__user{k}" for h in s.helpers]  # its helpers: its own names
        out += [f"#define PRM_{p.name} (prm[{i}])" for i, p in enumerate(s.params)]
        out.append(f"#line 1 {_c_string(s.display)}")
        out += s.source.replace("\r\n", "\n").removesuffix("\n").split("\n")
        out.append(f"#line {len(out) + 2} {_c_string(header_name)}")  # this header's own lines again
        out += ["#undef user_material"] + (["#undef user_lighting"] if s.lighting else [])
        out += [f"#undef {h}" for h in s.helpers]
        out += [f"#undef {name}" for name in s.macros if name not in s.helpers]
        out += [f"#undef PRM_{p.name}" for p in s.params]
    out += ["",
            "// Lane-free dispatch: 1 when `kind` is a user shader's (m filled), else 0.",
            "NZ_INLINE int mt_user_static(int kind, float3 p, float3 n, __global const float* prm, Material* m)",
            "{",
            "    m->albedo = (float3)(0.5f, 0.5f, 0.5f); m->normal = n; m->ks = 0.0f;",
            "    switch (kind) {"]
    for k, s in enumerate(shaders):
        out.append(f"    case {USER_BASE + k}: user_material_{k}(p, n, prm, m); m->shininess = {s.shininess!r}f; "
                   "return 1;")
    out += ["    }", "    return 0;", "}", ""]
    lit = [k for k, s in enumerate(shaders) if s.lighting]
    if lit:  # (without a user lighting nothing of this: the shared lighting's programs as before)
        out += ["#define MT_USER_LIGHTING 1",
                "// 1 when `kind` has a user lighting (*c set), else 0.",
                "NZ_INLINE int mt_user_lighting(int kind, Material m, float3 n_world, float3 pos_world, "
                "float3 eye_world,",
                "                               float3 light_pos_world, float3 light_color, float ambient,",
                "                               __global const float* prm, float3* c)",
                "{",
                "    switch (kind) {"]
        for k in lit:
            out.append(f"    case {USER_BASE + k}: *c = user_lighting_{k}(m, n_world, pos_world, eye_world, "
                       "light_pos_world, light_color, ambient, prm); return 1;")
        out += ["    }", "    return 0;", "}", ""]
    return "\n".join(out)


def cache_root() -> Path:
    """Where generated headers and build logs go: $WORKBENCH_CACHE/shaders (default
    ~/.cache/amortized-workbench/shaders); the temporary folder when that path would not survive
    the build options (blanks or angle brackets in it)."""
    root = Path(os.environ.get("WORKBENCH_CACHE", Path.home() / ".cache" / "amortized-workbench")) / "shaders"
    if re.search(r"[\s<>\"]", str(root.resolve())):
        root = Path(tempfile.gettempdir()) / f"amortized-workbench-{os.getuid() if hasattr(os, 'getuid') else 0}"
    return root.resolve()


def header(shaders: list[UserShader]) -> Path:
    """The generated header for these shaders, written once under a name that hashes its content."""
    root = cache_root()
    probe = header_source(shaders, "user_materials.cl")
    digest = hashlib.sha256(probe.encode()).hexdigest()[:16]
    path = root / f"user_materials-{digest}.cl"
    if not path.exists():
        try:
            root.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=root, suffix=".cl.tmp")
            with os.fdopen(fd, "w") as fh:
                fh.write(header_source(shaders, str(path)))
            os.replace(tmp, path)  # atomic: processes building the same scene at once agree
        except OSError as exc:
            raise WorkbenchError(f"cannot write the user shaders' generated header ({exc.strerror}); set "
                                 "WORKBENCH_CACHE to a writable folder", file=root) from None
    return path


def define(shaders: list[UserShader]) -> dict[str, str]:
    """The define that makes materials.cl include the user shaders (none for no shaders)."""
    return {"USER_MATERIALS_H": f"<{header(shaders)}>"} if shaders else {}


# }}}

# {{{ build errors


@contextmanager
def compiler_output() -> Iterator[None]:
    """The compiler's own lines on fd 2 meanwhile ("1 error generated."), dropped: the build log
    holds them, and a user shader that does not build is one line from us. Other lines pass on."""
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            for line in tmp.read().decode(errors="replace").splitlines():
                if line.strip() and not re.fullmatch(r"\s*\d+ (errors?|warnings?)( and \d+ (errors?|warnings?))? "
                                                     r"generated\.\s*", line):
                    print(line, file=sys.stderr)


def build_failure(log: str, shaders: list[UserShader], device: str) -> WorkbenchError | None:
    """A build log that names a user shader, as one line: the file, its first compiler message
    and line, and where the full log went (None when no user shader is named)."""
    from workbench.core.errors import build_error_line

    lines = [ln.strip() for ln in log.splitlines() if ln.strip()]
    for s in shaders:
        pat = re.compile(re.escape(s.display) + r":(\d+)(?::(\d+))?:?\s*(.*)")
        hits = [(ln, pat.search(ln)) for ln in lines]
        hits = [(ln, m) for ln, m in hits if m is not None]
        if not hits:
            continue
        first = next(((ln, m) for ln, m in hits if "error" in ln.lower()), hits[0])
        ln, m = first
        msg = re.sub(r"^(error|warning):\s*", "", m.group(3)).strip() or build_error_line(log)
        kind = "error" if "error" in ln.lower() else "message"
        root = cache_root()
        root.mkdir(parents=True, exist_ok=True)
        log_path = root / f"{Path(s.display).stem}-{s.digest}.build.log"
        log_path.write_text(log)
        col = f":{m.group(2)}" if m.group(2) else ""
        return WorkbenchError(f"line {m.group(1)}{col}: {kind}: {msg} (does not build on OpenCL device '{device}'; "
                              f"full build log: {log_path})", file=s.display)
    return None


# }}}
