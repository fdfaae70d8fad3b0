"""Measuring blur and drift the way the paper does (Fig. 3, Fig. 6, eq. 11).

Reference images of eq. 2 with a Gaussian filter of any σ are computed deterministically, not by
Monte Carlo: the shader is point-sampled on a fine grid of spacing 1/ss pixel that contains
every pixel center (screen x_j = x0 + j/ss with x0 = 0.5 − margin), over the image plus a
margin, and the Gaussian-weighted sums of the fine samples (truncated at 4σ, weights
normalized) are taken at the pixel centers. The same fine image serves every σ, so the
references differ only by their filter (the quadrature error of the grid is common to all).

    (S * G_σ)(p) ≈ Σ_j G_σ(x_j − p) S(x_j) / Σ_j G_σ(x_j − p)

`best_sigma` picks the σ of the highest PSNR (Fig. 3), `predicted_sigma_bilinear` is eq. 11, and
`lk_shift` measures the sub-pixel translation of an image against a reference (Fig. 6 drift).
`chart_scene` / `pan_scene` / `screen_motion` build the charts those measurements run on: a
wall at z = 0 seen head-on from distance 6, panned parallel to itself at an exact screen
velocity. (Moved here from tests/reference/blur.py so `workbench figures` can use it; the tests
import it from here.)
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage


def fine_image(r, t: int, ss: int = 8, margin: int = 8) -> np.ndarray:
    """(ss·(H + 2m) − ss + 1, ss·(W + 2m) − ss + 1, 3) point samples of frame t on the fine grid.

    Fine sample (j, i) lies at screen (0.5 − m + i/ss, 0.5 − m + j/ss); pixel (y, x)'s center is
    fine sample (ss·(y + m), ss·(x + m)).
    """
    h, w = r.height, r.width
    nx = ss * (w + 2 * margin - 1) + 1
    ny = ss * (h + 2 * margin - 1) + 1
    xs = 0.5 - margin + np.arange(nx) / ss
    ys = 0.5 - margin + np.arange(ny) / ss
    out = np.empty((ny, nx, 3), np.float32)
    rows = max(1, 400_000 // nx)  # bounded batches: a few hundred thousand rays at a time
    for j0 in range(0, ny, rows):
        yy, xx = np.meshgrid(ys[j0 : j0 + rows], xs, indexing="ij")
        px = np.stack([xx, yy], axis=-1).astype(np.float32)
        _, s = r.sample(t, px)
        out[j0 : j0 + rows] = s.get().reshape(px.shape[0], nx, 4)[..., :3]
    r.take_counts()
    r.gpu.take_timings()
    return out


def _gaussian_matrix(n_out: int, n_fine: int, sigma: float, ss: int, margin: int) -> np.ndarray:
    """(n_out, n_fine) normalized 1-D Gaussian weights from the fine samples to the pixel centers."""
    centers = ss * (np.arange(n_out) + margin)
    d = (np.arange(n_fine)[None, :] - centers[:, None]) / (sigma * ss)
    g = np.where(np.abs(d) <= 4.0, np.exp(-0.5 * d * d), 0.0)  # truncated at 4σ
    return g / g.sum(axis=1, keepdims=True)


def gaussian_references(fine: np.ndarray, width: int, height: int, sigmas, ss: int = 8,
                        margin: int = 8) -> np.ndarray:
    """(len(sigmas), H, W, 3): eq. 2 with Gaussian filters of std σ (pixels) at every pixel center.

    The Gaussian is separable, so each reference is G_y · S · G_xᵀ per channel with the 1-D
    weight matrices from the fine samples to the pixel centers (normalized: a constant stays
    constant whatever σ).
    """
    ny, nx = fine.shape[:2]
    out = np.empty((len(sigmas), height, width, 3), np.float64)
    f = fine.astype(np.float64)
    for n, s in enumerate(sigmas):
        if 4.0 * s > margin:
            raise ValueError(f"sigma {s} needs a margin of at least {4 * s} px")
        gx = _gaussian_matrix(width, nx, s, ss, margin)
        gy = _gaussian_matrix(height, ny, s, ss, margin)
        tmp = np.einsum("xj,ijc->ixc", gx, f, optimize=True)  # (ny, W, 3)
        out[n] = np.einsum("yi,ixc->yxc", gy, tmp, optimize=True)
    return out


def best_sigma(img: np.ndarray, refs: np.ndarray, sigmas: np.ndarray, mask: np.ndarray) -> tuple[float, np.ndarray]:
    """(σ of the highest PSNR against img over the masked pixels, MSE per σ).

    The grid minimum is refined by the vertex of the parabola through it and its neighbours
    (PSNR is monotone in MSE, so the best PSNR is the least MSE).
    """
    d = refs[:, mask] - img[mask][None]
    mse = np.mean(d**2, axis=(1, 2))
    k = int(np.argmin(mse))
    if 0 < k < len(sigmas) - 1:
        x = sigmas[k - 1 : k + 2]
        y = mse[k - 1 : k + 2]
        a, b, _ = np.polyfit(x, y, 2)
        if a > 0:
            return float(np.clip(-b / (2 * a), x[0], x[2])), mse
    return float(sigmas[k]), mse


def predicted_sigma_bilinear(v: tuple[float, float], alpha: float, sigma_g2: float = 1.0 / 12.0) -> float:
    """σ_v of eq. 11: sqrt(σ_G² + (1 − α)/α · (v_x(1 − v_x) + v_y(1 − v_y)) / 2), v the fractional velocity."""
    vx, vy = (float(c) - np.floor(c) for c in v)
    return float(np.sqrt(sigma_g2 + (1 - alpha) / alpha * (vx * (1 - vx) + vy * (1 - vy)) / 2))


def lk_shift(img: np.ndarray, ref: np.ndarray, mask: np.ndarray, prefilter: float = 0.0,
             iters: int = 8) -> np.ndarray:
    """(dx, dy): the sub-pixel translation d with img(x) ≈ ref(x − d) over the mask (Lucas–Kanade).

    Gauss–Newton on the luminance: ref is resampled at x − d with cubic splines, its gradient
    taken by central differences; a few iterations converge for |d| under a pixel. With
    `prefilter` > 0 both images are first blurred by a Gaussian of that std (pixels): the
    estimate then rests on the low frequencies, where the phase of a blur kernel is −ω·μ with μ
    its mean offset, so it measures the kernel's first moment even when the kernel is skewed
    (a skewed kernel moves the phase of the high frequencies by other amounts).
    """
    lum_i = img.mean(axis=-1).astype(np.float64)
    lum_r = ref.mean(axis=-1).astype(np.float64)
    if prefilter > 0:
        lum_i = ndimage.gaussian_filter(lum_i, prefilter, mode="nearest")
        lum_r = ndimage.gaussian_filter(lum_r, prefilter, mode="nearest")
    d = np.zeros(2)
    yy, xx = np.mgrid[0 : lum_r.shape[0], 0 : lum_r.shape[1]].astype(np.float64)
    for _ in range(iters):
        warped = ndimage.map_coordinates(lum_r, [yy - d[1], xx - d[0]], order=3, mode="nearest")
        gy, gx = np.gradient(warped)
        e = (lum_i - warped)[mask]
        # img - ref(x - d - δ) ≈ e + ∇ref·δ  =>  least squares δ = -(JᵀJ)⁻¹ Jᵀ e with J = ∇ref
        jac = np.stack([gx[mask], gy[mask]], axis=1)
        delta = np.linalg.solve(jac.T @ jac, -jac.T @ e)
        d = d + delta
        if np.max(np.abs(delta)) < 1e-4:
            break
    return d


# {{{ charts: a wall panned at an exact screen velocity

CHART_DISTANCE = 6.0  # camera to wall (world units)
CHART_LIGHT = {"position": [3, 4, 8], "color": [1, 1, 1]}


def chart_scene(obj: dict, camera: dict | None = None, name: str = "chart"):
    """A scene of one object table (e.g. a 16×12 wall at z = 0), head-on camera at distance 6 by default."""
    from workbench.core.scene import Scene

    cam = camera or {"eye": [0, 0, CHART_DISTANCE], "target": [0, 0, 0], "fov_y": 40}
    return Scene.from_dict({"scene": {"name": name, "background": [0.05, 0.05, 0.08]}, "camera": dict(cam),
                            "objects": [dict(obj)], "lights": [dict(CHART_LIGHT)]})


def pan_scene(obj: dict, d_px: tuple[float, float], width: int, height: int, end_frame: int = 0,
              name: str = "chart"):
    """The chart under a camera panning parallel to the wall by d_px pixels per frame on screen.

    A world shift Δ of the camera moves the wall by f·Δ/6 pixels (f the focal length in pixels):
    exact, with no perspective change. The path is shifted so the camera is at (0, 0, 6) at
    `end_frame`, whatever the velocity, so every run ends on the same view.
    """
    f = chart_scene(obj, name=name).intrinsics(width, height)[0, 0]
    # Camera x right, y down (OpenCV): the wall moves by −Δx and +Δy on screen for a camera shift Δ.
    vel = np.array([-d_px[0] * CHART_DISTANCE / f, d_px[1] * CHART_DISTANCE / f, 0.0])
    eye = np.array([0.0, 0.0, CHART_DISTANCE]) - vel * end_frame
    cam = {"eye": eye.tolist(), "target": (eye - [0, 0, CHART_DISTANCE]).tolist(), "fov_y": 40,
           "motion": {"type": "pan", "velocity": vel.tolist()}}
    return chart_scene(obj, cam, name=name)


def screen_motion(scene, width: int, height: int) -> np.ndarray:
    """(dx, dy) pixels per frame of the world origin on screen between frames 0 and 1."""
    k = scene.intrinsics(width, height)

    def proj(t):
        w2c, _ = scene.view(t)
        pc = w2c[:, 3]  # camera-space position of the world origin
        return k[:2, :2] @ (pc[:2] / pc[2]) + k[:2, 2]

    return proj(1) - proj(0)


def history_mask(width: int, height: int, d: np.ndarray, frames: int, border: int = 2) -> np.ndarray:
    """Pixels whose last `frames` frames of history stayed in view under screen motion d (px/frame).

    π_{t−1}(x) = x − d: history comes from the −d side, where content enters; those columns and
    rows restarted there (α = 1) and are left out, plus `border` px all round.
    """
    mask = np.zeros((height, width), bool)
    mask[border : height - border, border : width - border] = True
    mx, my = int(np.ceil(frames * abs(d[0]))) + border, int(np.ceil(frames * abs(d[1]))) + border
    if d[0] > 0:
        mask[:, :mx] = False
    elif d[0] < 0:
        mask[:, width - mx :] = False
    if d[1] > 0:
        mask[:my, :] = False
    elif d[1] < 0:
        mask[height - my :, :] = False
    return mask


# }}}
