"""NumPy reference for shaders/noise.cl and shaders/materials.cl.

A line-by-line transcription, vectorized over arrays of points: float32 arithmetic in the
kernels' order of operations (the kernels switch floating-point contraction off), uint32 for
the hashes, and the kernels' own floor, rsqrt, log2 and exp2 (they use no OpenCL built-ins),
so the results match the kernels bit for bit.

Public functions take float32 arrays of shape (N,) (coordinates) or (N, 3) (points,
normals), and seeds / parameters that broadcast against N:

    grad(x, y, z, seed), value(...), fbm(x, y, z, octaves, seed), turb(...)
    material(name, p, n, prm) -> dict(albedo (N, 3), normal (N, 3), ks (N,), shininess (N,))
    lighting(m, n_world, pos, eye, light_pos, light_color, ambient) -> colour (N, 3)

`prm` is the 8-float parameter block (shape (8,)) or one block per point (shape (N, 8)).
"""

from __future__ import annotations

import numpy as np

F = np.float32
U = np.uint32
I = np.int32  # noqa: E741

MATERIALS = ("brick", "marble_checker", "wood", "voronoi")

# noise.cl constants
PX, PY, PZ, SEED_MUL = U(0x8DA6B343), U(0xD8163841), U(0xCB1AB31F), U(0x9E3779B9)
GRAD_SCALE = F(1.5)
OCTAVE_SHIFT = (F(0.3125), F(0.1875), F(0.4375))
# materials.cl constants
EPS = F(1.0 / 256.0)
INV_EPS = F(256.0)


def _f(a) -> np.ndarray:
    return np.asarray(a, dtype=F)


def _u(a) -> np.ndarray:
    return np.asarray(a, dtype=U)


# {{{ math without built-ins (noise.cl)


def floor(x):
    t = x.astype(I).astype(F)
    return np.where(t > x, t - F(1), t)


def frac(x):
    return x - floor(x)


def fabs(x):
    return np.where(x < F(0), -x, x)


def fmin(a, b):
    return np.where(b < a, b, a)


def fmax(a, b):
    return np.where(b > a, b, a)


def clamp01(x):
    return np.where(x < F(0), F(0), np.where(x > F(1), F(1), x))


def smoothstep(e0, e1, x):
    t = clamp01((x - e0) / (e1 - e0))
    return t * t * (F(3) - F(2) * t)


def wave(x):
    t = frac(x)
    tri = F(1) - fabs(F(2) * t - F(1))
    return tri * tri * (F(3) - F(2) * tri)


def rsqrt(x):
    y = (U(0x5F375A86) - (x.view(U) >> U(1))).view(F)
    hx = F(0.5) * x
    for _ in range(3):
        y = y * (F(1.5) - hx * y * y)
    return y


def sqrt(x):
    return x * rsqrt(x)


def log2(x):
    b = x.view(U)
    e = ((b >> U(23)) & U(255)).view(I) - I(127)
    m = ((b & U(0x007FFFFF)) | U(0x3F800000)).view(F)
    big = m > F(1.5)
    m = np.where(big, m * F(0.5), m)
    e = np.where(big, e + I(1), e)
    t = (m - F(1)) / (m + F(1))
    t2 = t * t
    s = t * (F(2.8853900817779268) + t2 * (F(0.9617966939259756) + t2 * (F(0.5770780163555854)
             + t2 * (F(0.41219858311113244) + t2 * F(0.32059889797532523)))))
    return e.astype(F) + s


def exp2(y):
    yc = np.where(y < F(-126), F(-126), np.where(y > F(127), F(127), y))
    i = floor(yc)
    f = (yc - i) * F(0.6931471805599453)
    p = F(1) + f * (F(1) + f * (F(0.5) + f * (F(0.16666667) + f * (F(0.041666668)
        + f * (F(0.008333334) + f * (F(0.0013888889) + f * F(0.0001984127)))))))
    scale = ((i.astype(I) + I(127)).view(U) << U(23)).view(F)
    return np.where(y < F(-126), F(0), p * scale)


def power(x, y):
    with np.errstate(all="ignore"):
        return np.where(x > F(0), exp2(y * log2(x)), F(0))


# }}}

# {{{ hashing


def mix(h):
    h = h ^ (h >> U(16))
    h = h * U(0x7FEB352D)
    h = h ^ (h >> U(15))
    h = h * U(0x846CA68B)
    h = h ^ (h >> U(16))
    return h


def hash_parts(hx, hy, hz, seed):
    return mix(hx ^ hy ^ hz ^ (_u(seed) * SEED_MUL))


def hash3i(ix, iy, iz, seed):
    return hash_parts(ix.view(U) * PX, iy.view(U) * PY, iz.view(U) * PZ, seed)


def u01(h):
    return (h >> U(8)).astype(F) * F(1.0 / 16777216.0)


# }}}

# {{{ value and gradient noise


def fade(t):
    return t * t * t * (t * (t * F(6) - F(15)) + F(10))


def lerp(a, b, t):
    return a + t * (b - a)


def gdot(h, x, y, z):
    gx = ((h & U(1023)).astype(F) - F(511.5)) * F(1.0 / 512.0)
    gy = (((h >> U(10)) & U(1023)).astype(F) - F(511.5)) * F(1.0 / 512.0)
    gz = (((h >> U(20)) & U(1023)).astype(F) - F(511.5)) * F(1.0 / 512.0)
    return gx * x + gy * y + gz * z


def _lattice(x, y, z):
    flx, fly, flz = floor(x), floor(y), floor(z)
    cx, cy, cz = flx.astype(I), fly.astype(I), flz.astype(I)
    xs = (cx.view(U) * PX, (cx + I(1)).view(U) * PX)
    ys = (cy.view(U) * PY, (cy + I(1)).view(U) * PY)
    zs = (cz.view(U) * PZ, (cz + I(1)).view(U) * PZ)
    return (x - flx, y - fly, z - flz), xs, ys, zs


def _trilerp(a, u, v, w):
    b00, b10 = lerp(a[0, 0, 0], a[1, 0, 0], u), lerp(a[0, 1, 0], a[1, 1, 0], u)
    b01, b11 = lerp(a[0, 0, 1], a[1, 0, 1], u), lerp(a[0, 1, 1], a[1, 1, 1], u)
    c0, c1 = lerp(b00, b10, v), lerp(b01, b11, v)
    return lerp(c0, c1, w)


def grad(x, y, z, seed):
    (fx, fy, fz), xs, ys, zs = _lattice(x, y, z)
    ds = ((fx, fx - F(1)), (fy, fy - F(1)), (fz, fz - F(1)))
    a = {}
    for i in (0, 1):
        for j in (0, 1):
            for k in (0, 1):
                a[i, j, k] = gdot(hash_parts(xs[i], ys[j], zs[k], seed), ds[0][i], ds[1][j], ds[2][k])
    return GRAD_SCALE * _trilerp(a, fade(fx), fade(fy), fade(fz))


def value(x, y, z, seed):
    (fx, fy, fz), xs, ys, zs = _lattice(x, y, z)
    a = {(i, j, k): u01(hash_parts(xs[i], ys[j], zs[k], seed)) for i in (0, 1) for j in (0, 1) for k in (0, 1)}
    return F(2) * _trilerp(a, fade(fx), fade(fy), fade(fz)) - F(1)


def _fractal(x, y, z, octaves, seed, absolute):
    total = np.zeros_like(x)
    amp, norm = F(0.5), F(0)
    seed = _u(seed)
    for k in range(octaves):
        g = grad(x, y, z, seed + U(k))
        total = total + amp * (fabs(g) if absolute else g)
        norm = norm + amp
        amp = amp * F(0.5)
        x = x * F(2) + OCTAVE_SHIFT[0]
        y = y * F(2) + OCTAVE_SHIFT[1]
        z = z * F(2) + OCTAVE_SHIFT[2]
    return total / norm


def fbm(x, y, z, octaves, seed):
    return _fractal(x, y, z, octaves, seed, absolute=False)


def turb(x, y, z, octaves, seed):
    return _fractal(x, y, z, octaves, seed, absolute=True)


# }}}

# {{{ materials (materials.cl)


def mt_mix(a, b, t):
    return a + (b - a) * t


def _finish(albedo, n, h0, hx, hy, hz, s):
    """Clamped albedo and the bumped normal n' = normalize(n - s (g - (g.n) n))."""
    nx, ny, nz = n
    r = rsqrt(nx * nx + ny * ny + nz * nz)
    nx, ny, nz = nx * r, ny * r, nz * r
    gx, gy, gz = (hx - h0) * INV_EPS, (hy - h0) * INV_EPS, (hz - h0) * INV_EPS
    gn = gx * nx + gy * ny + gz * nz
    bx = nx - s * (gx - gn * nx)
    by = ny - s * (gy - gn * ny)
    bz = nz - s * (gz - gn * nz)
    rb = rsqrt(bx * bx + by * by + bz * bz)
    return np.stack([clamp01(c) for c in albedo], -1), np.stack([bx * rb, by * rb, bz * rb], -1)


def _bumped(height, x, y, z):
    """Height fields at q and q + eps e_x, e_y, e_z; fields of the first."""
    h0, f = height(x, y, z)
    hx, _ = height(x + EPS, y, z)
    hy, _ = height(x, y + EPS, z)
    hz, _ = height(x, y, z + EPS)
    return f, (h0, hx, hy, hz)


def _seed(v):
    return v.astype(I).view(U)


def brick(x, y, z, n, P):
    scale, aspect, mortar, pits, bump, _, variation, ks = P
    seed = _seed(P[5])
    inv_aspect = F(1) / aspect
    thr = F(0.5) - F(0.5) * pits
    pit_depth = fmin(F(8) * pits, F(1))
    x, y, z = x * scale, y * scale, z * scale

    def height(x, y, z):
        v = y * inv_aspect
        row = floor(v)
        odd = row - F(2) * floor(row * F(0.5))
        u = x + F(0.5) * odd
        col = floor(u)
        fu, fv = u - col, v - row
        d = fmin(fmin(fu, F(1) - fu), fmin(fv, F(1) - fv) * aspect)
        wn = fbm(x * F(4), y * F(4), z * F(4), 2, seed + U(11))
        w = F(0.5) * mortar * (F(1) + F(1.2) * wn)
        e = smoothstep(w, w + F(0.04), d)
        rough = fbm(x * F(16), y * F(16), z * F(16), 3, seed + U(21))
        pn = fbm(x * F(8), y * F(8), z * F(8), 2, seed + U(31))
        pit = smoothstep(thr, thr + F(0.1), pn) * e * pit_depth
        h = F(0.05) * e - F(0.04) * pit + F(0.006) * rough
        return h, dict(e=e, pit=pit, wn=wn, rough=rough, col=col.astype(I), row=row.astype(I))

    f, hs = _bumped(height, x, y, z)
    hb = hash3i(f["col"], f["row"], np.zeros_like(f["col"]), seed)
    r1, r2 = u01(hb), u01(mix(hb ^ U(0x5BD1E995)))
    burnt = np.where((hb & U(15)) == U(0), F(0.55), F(1))
    t = F(0.5) + variation * (r1 - F(0.5))
    b = (F(0.8) + variation * (F(0.4) * r2 - F(0.2))) * burnt
    grime = fbm(x * F(6), y * F(6), z * F(6), 4, seed + U(41))
    k = b * (F(0.85) + F(0.5) * grime + F(0.3) * f["rough"]) * (F(1) - F(0.7) * f["pit"])
    brick_c = [mt_mix(F(lo), F(hi), t) * k for lo, hi in ((0.50, 0.80), (0.15, 0.42), (0.09, 0.24))]
    km = F(0.85) + F(0.25) * f["wn"] + F(0.2) * f["rough"]
    mortar_c = [F(0.62) * km, F(0.60) * km, F(0.56) * km]
    albedo = [mt_mix(mc, bc, f["e"]) for mc, bc in zip(mortar_c, brick_c)]
    ks_out = ks * (F(0.3) + F(0.7) * f["e"]) * (F(1) - F(0.8) * f["pit"])
    return albedo, hs, bump, ks_out, F(24)


def marble_checker(x, y, z, n, P):
    scale, veins, turb_amt, bump, _, grout, contrast, ks = P
    seed = _seed(P[4])
    x, y, z = x * scale, y * scale, z * scale

    def height(x, y, z):
        tx, ty = floor(x), floor(y)
        fx, fy = x - tx, y - ty
        d = fmin(fmin(fx, F(1) - fx), fmin(fy, F(1) - fy))
        gw = F(0.5) * grout
        groove = smoothstep(gw, gw + F(0.01), d)
        uneven = fbm(x * F(3), y * F(3), z * F(3), 3, seed + U(51))
        return F(0.01) * groove + F(0.008) * uneven, dict(groove=groove, tx=tx.astype(I), ty=ty.astype(I))

    f, hs = _bumped(height, x, y, z)
    dark = ((f["tx"] + f["ty"]) & I(1)) != 0
    phase0 = F(8) * u01(hash3i(f["tx"], f["ty"], np.zeros_like(f["tx"]), seed))
    t = turb(x * F(2), y * F(2), z * F(2), 6, seed + U(61))
    ph = (x + F(0.5) * y + F(0.25) * z) * veins + turb_amt * t + phase0
    v1 = F(1) - wave(ph)
    v2 = v1 * v1
    vein = v2 * v2 * v2 * contrast
    cloud = F(0.9) + F(0.3) * t
    base = [np.where(dark, F(d), F(w)) for d, w in ((0.14, 0.90), (0.19, 0.88), (0.16, 0.84))]
    vc = [np.where(dark, F(d), F(w)) for d, w in ((0.70, 0.38), (0.74, 0.38), (0.68, 0.44))]
    c = [mt_mix(bc * cloud, v, vein) for bc, v in zip(base, vc)]
    albedo = [mt_mix(F(g), ci, f["groove"]) for g, ci in zip((0.30, 0.30, 0.29), c)]
    return albedo, hs, bump, ks * (F(0.15) + F(0.85) * f["groove"]), F(80)


def wood(x, y, z, n, P):
    scale, distortion, grain_f, bump, _, _, grain_amt, ks = P
    seed = _seed(P[4])
    axis = P[5].astype(I)
    axis = np.where(axis < 0, I(0), np.where(axis > 2, I(2), axis))
    x, y, z = x * scale, y * scale, z * scale

    def height(x, y, z):
        along = np.where(axis == 0, x, np.where(axis == 1, y, z))
        a = np.where(axis == 0, y, x)
        b = np.where(axis == 2, y, z)
        wob = fbm(a * F(0.8), b * F(0.8), along * F(0.15), 3, seed + U(71))
        r = sqrt(a * a + b * b) + distortion * wob
        t = frac(r)
        late = smoothstep(F(0.55), F(0.9), t) - smoothstep(F(0.95), F(1), t)
        gn = grad(a * grain_f, b * grain_f, along * (grain_f * F(0.04)), seed + U(81))
        grain = gn * grain_amt
        return F(0.02) * late - F(0.004) * grain, dict(late=late, grain=grain)

    f, hs = _bumped(height, x, y, z)
    tl, k = F(0.85) * f["late"], F(1) - F(0.5) * f["grain"]
    albedo = [mt_mix(F(lo), F(hi), tl) * k for lo, hi in ((0.80, 0.40), (0.58, 0.22), (0.35, 0.10))]
    return albedo, hs, bump, ks * (F(1) - F(0.5) * f["late"]), F(32)


def voronoi(x, y, z, n, P):
    scale, jitter, groove_w, bump, _, variation, roughness, ks = P
    seed = _seed(P[4])
    x, y, z = x * scale, y * scale, z * scale

    def height(x, y, z):
        flx, fly, flz = floor(x), floor(y), floor(z)
        cx, cy, cz = flx.astype(I), fly.astype(I), flz.astype(I)
        fx, fy, fz = x - flx, y - fly, z - flz
        f1 = np.full_like(x, F(1e30))
        f2 = np.full_like(x, F(1e30))
        cell = np.zeros(x.shape, U)
        for dz in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for dx in (-1, 0, 1):
                    h = hash3i(cx + I(dx), cy + I(dy), cz + I(dz), seed)
                    o = [((h >> U(s)) & U(1023)).astype(F) for s in (0, 10, 20)]
                    o = [(oi + F(0.5)) * F(1.0 / 1024.0) - F(0.5) for oi in o]
                    ex = (F(dx + 0.5) + jitter * o[0]) - fx
                    ey = (F(dy + 0.5) + jitter * o[1]) - fy
                    ez = (F(dz + 0.5) + jitter * o[2]) - fz
                    d2 = ex * ex + ey * ey + ez * ez
                    f2 = fmin(f2, fmax(f1, d2))
                    cell = np.where(d2 < f1, h, cell)
                    f1 = fmin(f1, d2)
        edge = sqrt(f2) - sqrt(f1)
        groove = smoothstep(F(0), groove_w, edge)
        rough = roughness * grad(x * F(12), y * F(12), z * F(12), seed + U(91))
        cell_h = u01(mix(cell))
        return groove * (F(0.04) + F(0.03) * cell_h) + F(0.004) * rough, dict(groove=groove, id=cell, rough=rough)

    f, hs = _bumped(height, x, y, z)
    hc = mix(f["id"] ^ U(0x27D4EB2F))
    r1, r2 = u01(hc), u01(mix(hc))
    t = F(0.5) + variation * (r1 - F(0.5))
    k = (F(0.75) + variation * (F(0.5) * r2 - F(0.25))) * (F(0.9) + F(0.25) * f["rough"])
    c = [mt_mix(F(lo), F(hi), t) * k for lo, hi in ((0.08, 0.88), (0.42, 0.66), (0.48, 0.20))]
    albedo = [mt_mix(F(g), ci, f["groove"]) for g, ci in zip((0.07, 0.05, 0.04), c)]
    return albedo, hs, bump, ks * (F(0.2) + F(0.8) * f["groove"]), F(48)


_IMPL = {"brick": brick, "marble_checker": marble_checker, "wood": wood, "voronoi": voronoi}


def material(name: str, p: np.ndarray, n: np.ndarray, prm: np.ndarray) -> dict[str, np.ndarray]:
    """Static layer of material `name` at object-space points p (N, 3) with normals n (N, 3)."""
    p, n = _f(p), _f(n)
    count = p.shape[0]
    P = np.broadcast_to(_f(prm), (count, 8))
    params = [np.ascontiguousarray(P[:, i]) for i in range(8)]
    albedo, (h0, hx, hy, hz), bump, ks, shininess = _IMPL[name](p[:, 0], p[:, 1], p[:, 2], None, params)
    albedo, normal = _finish(albedo, (n[:, 0], n[:, 1], n[:, 2]), h0, hx, hy, hz, bump)
    return dict(albedo=albedo, normal=normal, ks=ks, shininess=np.full(count, shininess, F))


# }}}

# {{{ lighting


def lighting(m, n_world, pos, eye, light_pos, light_color, ambient) -> np.ndarray:
    """ambient albedo + light (albedo max(n.l, 0) + ks max(n.h, 0)^shininess [n.l > 0]), in [0, 1]."""
    n_world, pos = _f(n_world), _f(pos)
    eye, light_pos, light_color, ambient = _f(eye), _f(light_pos), _f(light_color), F(ambient)

    def unit(v):
        r = rsqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        return [c * r for c in v]

    lv = unit([light_pos[i] - pos[:, i] for i in range(3)])
    vv = unit([eye[i] - pos[:, i] for i in range(3)])
    hv = unit([lv[i] + vv[i] for i in range(3)])
    nw = [n_world[:, i] for i in range(3)]
    ndl = nw[0] * lv[0] + nw[1] * lv[1] + nw[2] * lv[2]
    ndh = nw[0] * hv[0] + nw[1] * hv[1] + nw[2] * hv[2]
    spec = np.where(ndl > F(0), m["ks"] * power(ndh, m["shininess"]), F(0))
    diff = fmax(ndl, F(0))
    a = m["albedo"]
    return np.stack([clamp01(a[:, i] * ambient + light_color[i] * (a[:, i] * diff + spec)) for i in range(3)], -1)


# }}}
