"""Sub-pixel refinement of a gate's 4 inner corners on the full-resolution image.

The network places corners to about a pixel of its own input (3 px of the 640x480
image at imgsz 192). The inner edges of the gate's frame are straight in 3D, hence
straight after undistortion, and they are visible over their whole length: fitting a
line to each side and intersecting neighbours recovers the corners to a fraction of a
pixel. Steps (all vectorised over the four sides):

1. Sample each side of the coarse quadrilateral *as a curve*: points interpolated on the
   straight side in undistorted coordinates, distorted back, so the band follows the
   lens' curvature. Along the local normal of each sample, a band of
   ``clip(0.1 x side, 4, 16)`` px is read by bilinear interpolation (cv2.remap) of a
   float crop of the image around the gate.
2. Per side pick the colour channel and polarity with the strongest consistent edge;
   per sample take the innermost strong gradient peak (the opening's silhouette lies
   inside the frame's other edges), sub-pixel by a parabola.
3. Undistort the edge points (exact Newton, :meth:`Camera.undistort`), fit each side's
   line robustly (deterministic pair-RANSAC, then Huber IRLS).
4. Fit the gate's pose to the edge points of all good sides (Gauss-Newton on the
   point-to-projected-edge distances, starting from PnP on the coarse corners, a weak
   prior on the coarse corners). The frame has a depth: the opening's visible boundary
   is the back (or front) edge of each bar, not the mid-plane the labels use. The pose
   says which edge each side sees and how far its intersection lies from the
   mid-plane corner; that small correction is added. A side without enough evidence
   borrows its line from the pose (three good sides rescue a fourth); a side whose line
   disagrees with the pose is dropped.
5. Intersect neighbouring lines, add the depth correction, distort back.

A corner keeps its coarse position, with quality 0, when its evidence is weak: a
missing line, no edge support near the corner on both of its sides (occluded, outside
the image), or a move beyond ``max_shift`` px. Never raises for corners outside the
image, NaN corners or a blank image.
"""

from __future__ import annotations

from dataclasses import dataclass

import warnings
from functools import lru_cache

import numpy as np

from gatepose.camera import Camera
from gatepose.containers import Detection
from gatepose.gate import GateModel
from gatepose.geometry import axis_angle_to_matrix, skew

__all__ = ["RefineConfig", "RefineResult", "refine_corners", "refine_corners_full",
           "refine_detection", "refine_detections"]


@dataclass(frozen=True)
class RefineConfig:
    """Edge refinement settings (defaults: the issue-6 prototype, tuned on synthetic gates;
    checked on training flights 03a and 10a with the default model: a wider band and
    bound helped the first, coarser model and hurt the current one, docs/refinement.md).

    Attributes:
        band_frac, band_min_px, band_max_px: half-width of the search band along each
            side's normal: ``clip(band_frac x side length, min, max)`` px.
        samples_min, samples_max, sample_spacing_px: samples per side
            (``clip(side / spacing, min, max)``).
        t_margin: skip this fraction of each side at both ends (the neighbouring side's
            edges live there).
        peak_ratio: a gradient peak counts when it reaches this fraction of the sample's
            strongest peak; the innermost counting peak is taken.
        inner_edge_ratio: a (channel, polarity) whose mean edge strength reaches this
            fraction of the side's strongest competes; the innermost one wins (the
            silhouette, not the edge between a shaded inner face and the front face).
        min_contrast: weakest accepted edge (linear grey levels per pixel, 0-255 scale).
        snr: an edge peak must also exceed ``snr`` x the band's noise (robust std of the
            derivative, per side and channel).
        inlier_px: line inlier distance (undistorted px).
        min_inlier_frac: a side is good when at least this fraction of its samples are
            inliers of its line.
        corner_support: fraction of inliers needed in the part of a side next to a
            corner (``near_frac`` of the side) for that side to support the corner.
        max_shift_px, max_shift_frac: a refined corner may move at most
            ``min(max_shift_px, max(2, max_shift_frac x shortest side))`` px.
        consistency_px: a side whose edge points lie (median) farther than this from the
            pose's projected edge is dropped.
        prior_sigma_px: weight of the coarse corners in the pose fit (their std, px).
        use_pose: fit the pose (depth correction, rescue of a weak side).
        corners_from: "lines" (intersect the per-side lines: tolerant of a gate that is
            not a perfect square) or "pose" (project the fitted pose's corners).
        blur_sigma: optional Gaussian pre-smoothing of the crop (px), 0 = none.
        max_edge_width_px: a side whose gradient lobe (above half maximum) is wider than
            this (heavy motion blur: the ramp outgrows the band) gives no line.
        strip_min_px: a visible inner face at least this wide (px, from the pose) is
            tested for being the edge found (see refine_corners_full).
        tangent_samples, tangent_half_px: each normal profile is the mean of this many
            parallel profiles spread over +-half px along the side (noise averaging).
        auto_blur_noise, auto_blur_sigma: with ``blur_sigma`` 0, smooth the crop by
            ``auto_blur_sigma`` when its estimated pixel noise (grey levels) exceeds
            ``auto_blur_noise`` (low light); clean images keep their sharp edges.
        gamma: the image's encoding gamma (sRGB-like cameras and our renderer: 2.2);
            values are linearised before the gradients. 0 or 1: use the values as they are.
    """

    band_frac: float = 0.1
    band_min_px: float = 4.0
    band_max_px: float = 16.0
    samples_min: int = 8
    samples_max: int = 40
    sample_spacing_px: float = 3.0
    t_margin: float = 0.1
    peak_ratio: float = 0.5
    inner_edge_ratio: float = 0.35
    min_contrast: float = 2.0
    snr: float = 3.0
    inlier_px: float = 1.0
    min_inlier_frac: float = 0.35
    corner_support: float = 0.3
    near_frac: float = 0.35
    max_shift_px: float = 8.0
    max_shift_frac: float = 0.15
    consistency_px: float = 1.0
    prior_sigma_px: float = 4.0
    use_pose: bool = True
    corners_from: str = "lines"
    blur_sigma: float = 0.0
    max_edge_width_px: float = 6.0
    strip_min_px: float = 1.5
    tangent_samples: int = 7
    tangent_half_px: float = 3.0
    auto_blur_noise: float = 3.0
    auto_blur_sigma: float = 1.0
    gamma: float = 2.2

    def __post_init__(self) -> None:
        if self.corners_from not in ("lines", "pose"):
            raise ValueError(f"RefineConfig.corners_from must be 'lines' or 'pose', got {self.corners_from!r}")
        if not (0 < self.band_min_px <= self.band_max_px):
            raise ValueError("RefineConfig: need 0 < band_min_px <= band_max_px")


@dataclass(frozen=True)
class RefineResult:
    """Everything :func:`refine_corners_full` found for one gate.

    ``corners_px`` (4, 2) refined (or coarse) corners, ``quality`` (4,) in [0, 1] (0 =
    coarse kept), ``refined`` (4,) bool, ``side_ok`` (4,) bool (sides tl-tr, tr-br,
    br-bl, bl-tl with a good own line), ``side_quality`` (4,), ``T_c_g`` (4, 4) the fitted
    pose in the *gate* frame convention (NaN when none), ``edge_points_px`` list of 4
    (Ni, 2) distorted pixels that were inliers, ``reason`` per corner.
    """

    corners_px: np.ndarray
    quality: np.ndarray
    refined: np.ndarray
    side_ok: np.ndarray
    side_quality: np.ndarray
    T_c_g: np.ndarray
    edge_points_px: list
    reasons: tuple


# Local fitting frame of the gate: u right, v down (as in the image for a camera in
# front), w along the gate normal away from the camera. u = -y, v = -z, w = x of the
# gate frame (a proper rotation), so tl = (-a, -a, 0), tr = (a, -a, 0), ...
_R_G_L = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # gate <- local
# Design choices that were measured (docs/refinement.md): sub-pixel peaks by the centroid
# of the half-maximum lobe (a 3-point Gaussian fit where there is none), the purest
# candidate of the innermost edge, derivatives over a 1 px baseline, bicubic sampling.
_EV_IN, _EV_OUT = 0.5, 0.25  # strip test: edge found inside / outside by a strip width
_SAME_EDGE_PX = 0.5  # px: candidates this close to the innermost edge count as that edge
_INTERP = 2  # cv2.INTER_CUBIC: less peak-locking than bilinear


def _nanmedian(x: np.ndarray, axis: int) -> np.ndarray:
    """Median over ``axis`` ignoring NaN (NaN where all are NaN); np.nanmedian is slow here."""
    x = np.moveaxis(np.asarray(x), axis, -1)
    srt = np.sort(x, axis=-1)  # NaN sorts last
    k = np.sum(~np.isnan(x), axis=-1)
    lo = np.clip((k - 1) // 2, 0, None)[..., None]
    hi = np.clip(k // 2, 0, None)[..., None]
    hi = np.minimum(hi, x.shape[-1] - 1)
    lo = np.minimum(lo, x.shape[-1] - 1)
    med = 0.5 * (np.take_along_axis(srt, lo, -1)[..., 0] + np.take_along_axis(srt, hi, -1)[..., 0])
    return np.where(k > 0, med, np.nan)


@lru_cache(maxsize=8)
def _gamma_lut(gamma: float) -> np.ndarray:
    """(256,) float32: 8-bit encoded value -> linear value on the 0-255 scale."""
    lut = (255.0 * (np.arange(256) / 255.0) ** gamma).astype(np.float32)
    lut.setflags(write=False)
    return lut


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (..., 3) arrays (np.cross is slow for small arrays)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


_I3x4 = np.broadcast_to(np.eye(3), (4, 3, 3))


def _to_gray_or_bgr(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 2:
        return img[:, :, None]
    if img.ndim == 3 and img.shape[2] in (1, 3, 4):
        return img[:, :, :3]
    raise ValueError(f"image must be (H, W), (H, W, 1) or (H, W, 3), got {img.shape}")


class _Geometry:
    """Undistorted-pixel helpers of one camera: ``u = K [x, y, 1]`` (ideal pinhole)."""

    def __init__(self, camera: Camera):
        self.cam = camera
        self.K = camera.K
        self.Kinv = np.linalg.inv(camera.K)

    def undist(self, px: np.ndarray) -> np.ndarray:
        # Newton from the distorted point converges in a few steps on this lens; 8 are
        # ~1e-12 accurate inside the image (Camera.undistort uses up to 20).
        xy = self.cam.undistort_points(px, iterations=8)
        K = self.K
        return np.stack([K[0, 0] * xy[:, 0] + K[0, 1] * xy[:, 1] + K[0, 2], K[1, 1] * xy[:, 1] + K[1, 2]], 1)

    def dist(self, u: np.ndarray) -> np.ndarray:
        u = np.asarray(u, float).reshape(-1, 2)
        h = np.concatenate([u, np.ones((len(u), 1))], 1) @ self.Kinv.T
        return self.cam.distort_normalized(h[:, :2] / h[:, 2:3])


@dataclass(frozen=True)
class _SideGrid:
    """Where the four sides of the coarse quadrilateral are read (padded to ``n`` samples).

    ``t`` (4, n) sample parameters along each side, ``valid`` (4, n) bool (a real sample
    inside the image and the lens model), ``centre`` / ``tangent`` / ``normal`` (4, n, 2)
    the samples on the side in distorted px and the unit directions there (normal
    outwards), ``offsets`` (O,) px along the normal (0.5 px steps, the band plus one step
    each way), ``grid`` (4, n, O, 2) every profile point (px), ``band`` (4,) half-width of
    the search band (px), ``n_samples`` (4,) samples per side, ``side_len`` (4,) chord (px).
    """

    t: np.ndarray
    valid: np.ndarray
    centre: np.ndarray
    tangent: np.ndarray
    normal: np.ndarray
    offsets: np.ndarray
    grid: np.ndarray
    band: np.ndarray
    n_samples: np.ndarray
    side_len: np.ndarray


@dataclass(frozen=True)
class _EdgeChoice:
    """Per side, the (channel, polarity) whose edge is the opening's silhouette.

    ``channel``, ``polarity`` (4,), ``threshold`` (4,) weakest accepted peak of that
    channel, ``trend`` (4, n) the chosen edge's offset along the side (px), ``contrast``
    (4,) its mean consistent peak strength, ``noise_thr`` (4, C) per-channel thresholds.
    """

    channel: np.ndarray
    polarity: np.ndarray
    threshold: np.ndarray
    trend: np.ndarray
    contrast: np.ndarray
    noise_thr: np.ndarray


@dataclass(frozen=True)
class _SideSamples:
    """The edge points found on one side.

    ``points`` (M, 2) distorted px, ``t`` (M,) their parameters along the side, ``strength``
    (M,) gradient peaks, ``n`` samples tried, ``band`` (px), ``contrast`` the chosen edge's
    strength (0: no usable edge), ``threshold`` its weakest accepted peak (None: no edge
    searched), ``edge_width`` median lobe width (px), and for the strip test:
    ``strength_map`` (M, B) edge strength (any channel or polarity, in thresholds) per
    offset of ``offset_grid`` (B,), ``offsets`` (M,) the points' offsets along the normal.
    """

    points: np.ndarray
    t: np.ndarray
    strength: np.ndarray
    n: int
    band: float
    contrast: float
    threshold: float | None = None
    edge_width: float = 0.0
    strength_map: np.ndarray | None = None
    offsets: np.ndarray | None = None
    offset_grid: np.ndarray | None = None


# ------------------------------------------------------------------------- sampling
def _side_grid(geo: _Geometry, coarse_u: np.ndarray, cfg: RefineConfig, shape_hw: tuple) -> _SideGrid:
    """Sample each side as a curve: points on the straight undistorted side, distorted back."""
    H, W = shape_hw
    a_u = coarse_u
    b_u = np.roll(coarse_u, -1, axis=0)
    # Side lengths in the distorted image (chord), for band and sample count.
    c_px = geo.dist(coarse_u)
    side_len = np.linalg.norm(np.roll(c_px, -1, 0) - c_px, axis=1)
    band = np.clip(cfg.band_frac * side_len, cfg.band_min_px, cfg.band_max_px)
    ns = np.clip(np.round(side_len / cfg.sample_spacing_px), cfg.samples_min, cfg.samples_max).astype(int)
    n_max = int(ns.max())
    # Sample parameters per side, padded to n_max (padding flagged invalid).
    t = np.zeros((4, n_max))
    t_valid = np.zeros((4, n_max), bool)
    for s in range(4):
        t[s, :ns[s]] = np.linspace(cfg.t_margin, 1 - cfg.t_margin, ns[s])
        t_valid[s, :ns[s]] = True
    eps = 1e-3
    tt = np.stack([t - eps, t, t + eps], 0)  # (3, 4, n)
    pts_u = a_u[None, :, None, :] + tt[..., None] * (b_u - a_u)[None, :, None, :]
    pts_d = geo.dist(pts_u.reshape(-1, 2)).reshape(3, 4, n_max, 2)
    centre = pts_d[1]
    tang = pts_d[2] - pts_d[0]
    tang /= np.maximum(np.linalg.norm(tang, axis=-1, keepdims=True), 1e-12)
    normal = np.stack([tang[..., 1], -tang[..., 0]], -1)  # outward for clockwise tl,tr,br,bl
    quad_c = np.mean(c_px, axis=0)
    flip = np.sum(normal * (centre - quad_c), axis=-1).mean(axis=1) < 0
    normal[flip] *= -1
    # Offsets along the normal: 0.5 px steps; derivative over a 1 px baseline.
    hmax = float(band.max())
    n_off = int(np.ceil(hmax / 0.5)) + 1
    offs = np.arange(-n_off, n_off + 1) * 0.5  # includes +-0.5 px beyond the band for the derivative
    grid = centre[:, :, None, :] + offs[None, None, :, None] * normal[:, :, None, :]  # (4, n, O, 2)
    finite = np.all(np.isfinite(grid), axis=(-1, -2))
    inside = finite & np.all((grid[..., 0] >= 0) & (grid[..., 0] <= W - 1)
                             & (grid[..., 1] >= 0) & (grid[..., 1] <= H - 1), axis=-1)
    # Samples beyond the lens model's monotonic radius have no pixel (a completed corner).
    h = np.concatenate([pts_u[1], np.ones(pts_u.shape[1:3] + (1,))], -1) @ geo.Kinv.T
    r2 = np.sum((h[..., :2] / h[..., 2:3]) ** 2, -1)
    valid = t_valid & inside & (r2 < 0.98 * geo.cam.r2_max)
    return _SideGrid(t, valid, centre, tang, normal, offs, grid, band, ns, side_len)


def _linear_crop(img: np.ndarray, sg: _SideGrid, cfg: RefineConfig) -> tuple[np.ndarray, int, int, bool]:
    """(crop (h, w, C) float32 in linear light, x0, y0 of its origin, quiet) around the valid samples.

    A noisy (low-light) crop is smoothed by ``auto_blur_sigma``; ``quiet`` says its noise is
    under half the blur threshold (fewer profiles suffice).
    """
    import cv2

    H, W = img.shape[:2]
    g = sg.grid[sg.valid]
    m = int(np.ceil(cfg.tangent_half_px)) + 3  # bicubic support and the tangent spread
    x0 = max(int(np.floor(g[..., 0].min())) - m, 0)
    y0 = max(int(np.floor(g[..., 1].min())) - m, 0)
    x1 = min(int(np.ceil(g[..., 0].max())) + m, W)
    y1 = min(int(np.ceil(g[..., 1].max())) + m, H)
    raw = img[y0:y1, x0:x1]
    blur = cfg.blur_sigma
    quiet = False
    if blur <= 0 and cfg.auto_blur_noise > 0 and raw.shape[0] > 8 and raw.shape[1] > 8:
        # Pixel noise from the Laplacian's median absolute value (edges are sparse; every
        # 2nd row is plenty), smoothed when high.
        g = raw[::2, :, min(1, raw.shape[2] - 1)].astype(np.float32)
        lap = g[1:-1, 1:-1] * 4 - g[:-2, 1:-1] - g[2:, 1:-1] - g[1:-1, :-2] - g[1:-1, 2:]
        sigma_px = 1.4826 * float(np.median(np.abs(lap))) / np.sqrt(20.0)
        if sigma_px > cfg.auto_blur_noise:
            blur = cfg.auto_blur_sigma
        quiet = sigma_px < 0.5 * cfg.auto_blur_noise
    crop = None
    if cfg.gamma > 0 and cfg.gamma != 1.0:
        # Back to linear light: a blurred edge is symmetric there, so its gradient peak
        # sits on the edge; in gamma-encoded values it leans to the dark side.
        if raw.dtype == np.uint8:
            crop = _gamma_lut(float(cfg.gamma))[raw]
        else:
            crop = 255.0 * np.power(np.clip(raw.astype(np.float32), 0, 255) / 255.0, cfg.gamma,
                                    dtype=np.float32)
    if crop is None:
        crop = raw.astype(np.float32)
    if blur > 0:
        crop = cv2.GaussianBlur(crop, (0, 0), blur)
    if crop.ndim == 2:
        crop = crop[:, :, None]
    return crop, x0, y0, quiet


def _normal_derivatives(crop: np.ndarray, x0: int, y0: int, quiet: bool, sg: _SideGrid,
                        cfg: RefineConfig) -> np.ndarray:
    """(4, n, O - 2, C) derivative of the profiles along each sample's normal (1 px baseline),
    at ``sg.offsets[1:-1]``.

    Each profile is the mean of ``tangent_samples`` parallel profiles within
    +-``tangent_half_px`` along the side: noise down by ~sqrt(n), the edge stays put.
    """
    import cv2

    C = crop.shape[2]
    n_max, n_o = sg.t.shape[1], len(sg.offsets)
    nt = max(int(cfg.tangent_samples), 1)
    half_t = cfg.tangent_half_px
    if quiet:  # clean image: 3 profiles over +-1 px suffice
        nt, half_t = min(nt, 3), min(half_t, 1.0)
    tof = np.linspace(-half_t, half_t, nt) if nt > 1 else np.zeros(1)
    gt = sg.grid.astype(np.float32)[:, :, None, :, :] \
        + (tof[None, None, :, None, None] * sg.tangent[:, :, None, None, :]).astype(np.float32)  # (4, n, T, O, 2)
    # (no clipping: samples beyond the crop only belong to masked, invalid samples)
    mx = np.nan_to_num(gt[..., 0] - np.float32(x0), copy=False, nan=-10).reshape(-1, n_o)
    my = np.nan_to_num(gt[..., 1] - np.float32(y0), copy=False, nan=-10).reshape(-1, n_o)
    prof = cv2.remap(crop, mx, my, _INTERP, borderMode=cv2.BORDER_REPLICATE)
    prof = prof.reshape(4, n_max, nt, n_o, C).mean(axis=2)
    return prof[:, :, 2:, :] - prof[:, :, :-2, :]


def _choose_edge(deriv: np.ndarray, sg: _SideGrid, cfg: RefineConfig) -> _EdgeChoice:
    """Channel and polarity per side.

    Candidates are (channel, polarity) pairs with a strong, consistent edge (peaks above
    the noise, lined up along the side); the opening's silhouette is the innermost of
    them: a visible inner face of the bar (often shaded dark) adds a second edge farther
    out (face -> front face). Among the candidates of the innermost edge the purest wins.
    """
    C = deriv.shape[3]
    o_in = sg.offsets[1:-1]
    valid, band, t = sg.valid, sg.band, sg.t
    in_band = np.abs(o_in)[None, :] <= band[:, None]  # (4, B)
    band_ok = (valid[:, :, None] & in_band[:, None, :])[..., None]  # (4, n, B, 1)
    absd = np.abs(deriv)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        # Noise per side and channel: robust std of the derivative in the band (edges are sparse).
        noise = np.full((4, C), np.nan)
        for s_ in range(4):
            vals = absd[s_][band_ok[s_, :, :, 0]][::3]  # (m, C), every 3rd is plenty
            if len(vals):
                noise[s_] = 1.4826 * np.median(vals, axis=0)
    thr = np.maximum(cfg.min_contrast, cfg.snr * np.nan_to_num(noise, nan=np.inf))  # (4, C)
    thr2 = np.concatenate([thr, thr], axis=1)  # (4, 2C)
    D = np.concatenate([deriv, -deriv], axis=3)  # (4, n, B, 2C): polarity-major
    D = np.where(band_ok, D, -np.inf)
    Dmax = D.max(axis=2)  # (4, n, 2C)
    Dp = np.pad(D, ((0, 0), (0, 0), (1, 1), (0, 0)), constant_values=-np.inf)
    cand_pk = (D > Dp[:, :, :-2]) & (D >= Dp[:, :, 2:]) & (D >= cfg.peak_ratio * Dmax[:, :, None]) \
        & (D >= thr2[:, None, None, :])
    has = cand_pk.any(axis=2)  # (4, n, 2C)
    nv = np.maximum(valid.sum(axis=1), 1)[:, None]
    first = np.argmax(cand_pk, axis=2)
    off_first = np.where(has, o_in[first], np.nan)  # (4, n, 2C)
    tt = t[:, :, None]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        # Trend of the innermost peaks along the side (the coarse side may be tilted to
        # the edge): medians of both halves, a line through them.
        lo = tt < 0.5
        m1 = _nanmedian(np.where(lo, off_first, np.nan), axis=1)
        m2 = _nanmedian(np.where(~lo, off_first, np.nan), axis=1)
        m1, m2 = np.where(np.isnan(m1), m2, m1), np.where(np.isnan(m2), m1, m2)
        trend = m1[:, None, :] + (tt - 0.3) * ((m2 - m1) / 0.4)[:, None, :]  # (4, n, 2C)
        cons = has & (np.abs(off_first - trend) <= 1.5)
        cons_frac = cons.sum(axis=1) / nv  # (4, 2C)
        cand_contrast = np.where(cons, Dmax, 0.0).sum(axis=1) / nv  # mean consistent peak strength
        med_off = 0.5 * (m1 + m2)
    # Purity of each candidate's edge: how little other edge (either polarity) follows it
    # 1-3 px farther out. A channel in which the shaded inner face and the front face
    # differ merges the two edges (biased outwards) or pushes the peak (biased inwards).
    Bn0 = D.shape[2]
    win = first[:, :, None, :] + np.arange(2, 7)[None, None, :, None]  # (4, n, 5, 2C)
    wc = np.clip(win, 0, Bn0 - 1)
    sec = np.concatenate([np.take_along_axis(absd, wc[..., :C], axis=2),
                          np.take_along_axis(absd, wc[..., C:], axis=2)], axis=3)
    sec = np.where(win < Bn0, sec, 0.0).max(axis=2)  # (4, n, 2C)
    pk_first = np.take_along_axis(D, first[:, :, None, :], axis=2)[:, :, 0, :]
    ratio = np.where(cons, np.clip(sec / np.maximum(pk_first, 1e-6), 0, 1), np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        purity = 1.0 - _nanmedian(ratio, axis=1)
    qualify = (cons_frac >= cfg.min_inlier_frac) & np.isfinite(med_off)
    cmax = np.where(qualify, cand_contrast, 0.0).max(axis=1, keepdims=True)
    qualify &= cand_contrast >= cfg.inner_edge_ratio * cmax
    inner = np.where(qualify, med_off, np.inf).min(axis=1, keepdims=True)
    same_edge = qualify & (med_off <= inner + _SAME_EDGE_PX)  # candidates of the innermost edge
    score = np.where(same_edge, np.nan_to_num(purity) * np.sqrt(cand_contrast), -np.inf)
    best = np.argmax(score, axis=1)
    none = ~qualify.any(axis=1)
    if none.any():
        best[none] = np.argmax(cand_contrast[none], axis=1)
    ch = best % C
    return _EdgeChoice(channel=ch, polarity=np.where(best // C == 0, 1.0, -1.0),
                       threshold=thr[np.arange(4), ch], trend=trend[np.arange(4), :, best],
                       contrast=cand_contrast[np.arange(4), best], noise_thr=thr)


def _edge_points(deriv: np.ndarray, sg: _SideGrid, edge: _EdgeChoice, cfg: RefineConfig) -> list[_SideSamples]:
    """Per sample, the chosen edge's gradient peak nearest to its trend, to sub-pixel:
    the centroid of the peak's lobe above half its maximum (a 3-point Gaussian fit where
    the lobe is empty)."""
    o_in = sg.offsets[1:-1]
    valid, t, ns = sg.valid, sg.t, sg.n_samples
    in_band = np.abs(o_in)[None, :] <= sg.band[:, None]  # (4, B)
    G = edge.polarity[:, None, None] * deriv[np.arange(4), :, :, edge.channel]  # (4, n, B)
    G = np.where(in_band[:, None, :], G, -np.inf)
    gmax = G.max(axis=2, keepdims=True)
    Gp = np.pad(G, ((0, 0), (0, 0), (1, 1)), constant_values=-np.inf)
    is_pk = (Gp[..., 1:-1] > Gp[..., :-2]) & (Gp[..., 1:-1] >= Gp[..., 2:])
    thr_s = edge.threshold  # (4,)
    ok_pk = is_pk & (G >= cfg.peak_ratio * gmax) & (G >= thr_s[:, None, None])
    # The qualifying peak nearest to the chosen edge's trend (noise peaks elsewhere lose).
    dist_tr = np.where(ok_pk, np.abs(o_in[None, None, :] - np.nan_to_num(edge.trend)[:, :, None]), np.inf)
    j = np.argmin(dist_tr, axis=2)
    ok_pk &= dist_tr <= 2.0
    Bn = G.shape[2]
    jj = np.clip(j, 1, Bn - 2)
    gm = np.take_along_axis(G, (jj - 1)[..., None], 2)[..., 0]
    g0 = np.take_along_axis(G, jj[..., None], 2)[..., 0]
    gp = np.take_along_axis(G, (jj + 1)[..., None], 2)[..., 0]
    keep = valid & np.take_along_axis(ok_pk, j[..., None], 2)[..., 0] & (j > 0) & (j < Bn - 1) \
        & np.isfinite(gm) & np.isfinite(gp)
    strength = g0
    # Gaussian 3-point fit: unbiased for a Gaussian-shaped gradient peak.
    with np.errstate(invalid="ignore", divide="ignore"):
        gm, g0, gp = (np.log(np.maximum(v, 1e-3)) for v in (gm, g0, gp))
    with np.errstate(invalid="ignore", divide="ignore"):
        den = gm - 2 * g0 + gp
        delta = np.where(np.abs(den) > 1e-12, 0.5 * (gm - gp) / np.where(den == 0, 1, den), 0.0)
    delta = np.clip(np.nan_to_num(delta), -0.5, 0.5)
    off = o_in[jj] + delta * 0.5
    # Centroid of the peak's whole contiguous lobe above half its maximum (at most
    # +-8 px): no peak-locking, and a motion-blurred edge (a broad, flat-topped
    # gradient) is located at its centre, not at whichever noise bump tops it.
    half = 0.5 * np.nan_to_num(np.take_along_axis(G, jj[..., None], 2), neginf=0.0, posinf=0.0)
    idx = np.arange(Bn)[None, None, :]
    Gf = np.where(np.isfinite(G), G, -np.inf)
    below = Gf < half
    left = np.where(below & (idx < jj[..., None]), idx, -1).max(axis=2)
    right = np.where(below & (idx > jj[..., None]), idx, Bn).min(axis=2)
    left = np.maximum(left, jj - 16)
    right = np.minimum(right, jj + 16)
    lobe = (idx > left[..., None]) & (idx < right[..., None])
    w = np.where(lobe, np.maximum(Gf - half, 0.0), 0.0)
    sw = w.sum(axis=2)
    cen = (w * o_in[None, None, :]).sum(axis=2) / np.maximum(sw, 1e-9)
    off = np.where(sw > 0, cen, off)
    width = (right - left - 1) * 0.5  # px: lobe width above half maximum
    p = sg.centre + off[..., None] * sg.normal  # (4, n, 2)
    # normalised edge strength (any channel / polarity) per sample and offset: the strip test
    strength_map = (np.abs(deriv) / edge.noise_thr[:, None, None, :]).max(axis=3)  # (4, n, B)
    out = []
    for s in range(4):
        k = keep[s]
        enough = valid[s].sum() >= 3
        if not enough:
            k = np.zeros_like(k)
        out.append(_SideSamples(points=p[s][k], t=t[s][k], strength=strength[s][k], n=int(ns[s]),
                                band=float(sg.band[s]), contrast=float(edge.contrast[s]) if enough else 0.0,
                                threshold=float(thr_s[s]),
                                edge_width=float(np.median(width[s][k])) if k.any() else np.inf,
                                strength_map=strength_map[s][k], offsets=off[s][k], offset_grid=o_in))
    return out


def _sample_sides(img: np.ndarray, geo: _Geometry, coarse_u: np.ndarray, cfg: RefineConfig) -> list[_SideSamples]:
    """Edge points of the four sides of the coarse quadrilateral (undistorted px ``coarse_u`` (4, 2))."""
    sg = _side_grid(geo, coarse_u, cfg, img.shape[:2])
    if not sg.valid.any():
        return [_SideSamples(points=np.zeros((0, 2)), t=np.zeros(0), strength=np.zeros(0), n=int(sg.n_samples[s]),
                             band=float(sg.band[s]), contrast=0.0) for s in range(4)]
    crop, x0, y0, quiet = _linear_crop(img, sg, cfg)
    deriv = _normal_derivatives(crop, x0, y0, quiet, sg, cfg)
    return _edge_points(deriv, sg, _choose_edge(deriv, sg, cfg), cfg)


# ----------------------------------------------------------------------- line fits
def _fit_line(p: np.ndarray, cfg: RefineConfig):
    """Robust line through undistorted points (M, 2): (l (3,) with |l[:2]| = 1, inlier mask)."""
    m = len(p)
    if m < 3:
        return None, np.zeros(m, bool)
    # Deterministic pair-RANSAC: pairs between the first and the last third.
    k = max(m // 3, 1)
    i_idx, j_idx = np.meshgrid(np.arange(k), np.arange(m - k, m), indexing="ij")
    i_idx, j_idx = i_idx.ravel(), j_idx.ravel()
    if len(i_idx) > 150:
        sel = np.linspace(0, len(i_idx) - 1, 150).astype(int)
        i_idx, j_idx = i_idx[sel], j_idx[sel]
    a, b = p[i_idx], p[j_idx]
    d = b - a
    nrm = np.stack([-d[:, 1], d[:, 0]], 1)
    ln = np.linalg.norm(nrm, axis=1)
    good = ln > 1e-9
    if not good.any():
        return None, np.zeros(m, bool)
    nrm = nrm[good] / ln[good, None]
    c = -np.sum(nrm * a[good], axis=1)
    dist = np.abs(p @ nrm.T + c[None, :])  # (m, pairs)
    score = np.sum(np.minimum(dist, 2 * cfg.inlier_px) ** 2, axis=0)  # MSAC
    best = int(np.argmin(score))
    line = np.array([nrm[best, 0], nrm[best, 1], c[best]])
    # Huber IRLS (weighted total least squares).
    for _ in range(3):
        r = p @ line[:2] + line[2]
        ar = np.abs(r)
        # Huber threshold from the inliers' own spread (sharp, clean edges: ~0.3 px), so
        # that a bent stretch near an occluder does not pull the line; at most inlier_px.
        close = ar[ar <= 2 * cfg.inlier_px]
        spread = 1.4826 * float(np.median(close)) if close.size else cfg.inlier_px
        kh = float(np.clip(2.0 * spread, 0.3, cfg.inlier_px))
        w = np.where(ar <= kh, 1.0, kh / np.maximum(ar, 1e-12))
        w[ar > 4 * kh] = 0.0
        sw = w.sum()
        if sw < 2:
            break
        mu = w @ p / sw
        q = p - mu
        wq = w[:, None] * q
        sxx, syy, sxy = wq[:, 0] @ q[:, 0], wq[:, 1] @ q[:, 1], wq[:, 0] @ q[:, 1]
        # Direction of the largest spread of the 2x2 covariance; the normal is its perpendicular.
        th = 0.5 * np.arctan2(2 * sxy, sxx - syy)
        nvec = np.array([-np.sin(th), np.cos(th)])
        line = np.array([nvec[0], nvec[1], -nvec @ mu])
    r = p @ line[:2] + line[2]
    return line, np.abs(r) <= cfg.inlier_px


def _intersect(l1: np.ndarray, l2: np.ndarray) -> np.ndarray:
    x = _cross(l1, l2)
    if abs(x[2]) < 1e-12:
        return np.array([np.nan, np.nan])
    return x[:2] / x[2]


# ----------------------------------------------------------------------- pose fit
class _PoseModel:
    """The gate's inner silhouette edges in the local frame (u right, v down, w back)."""

    def __init__(self, gate: GateModel):
        a = gate.inner_side / 2
        self.a = a
        self.d = gate.depth / 2
        self.mid = np.array([[-a, -a, 0], [a, -a, 0], [a, a, 0], [-a, a, 0]], float)
        # Sides whose measured edge is the inner face's front edge (face -> front face)
        # although the face is visible: its silhouette against the background was too
        # faint (set by the fit, see refine_corners_full).
        self.front_override = np.zeros(4, bool)

    def visible_faces(self, R: np.ndarray, t: np.ndarray) -> np.ndarray:
        """(4,) bool: is each bar's inner face (top, right, bottom, left) seen by the camera."""
        C = -R.T @ t
        a = self.a
        return np.array([C[1] > -a, C[0] < a, C[1] < a, C[0] > -a])

    def side_lines_3d(self, R: np.ndarray, t: np.ndarray) -> np.ndarray:
        """(4, 2, 3) end points (local frame) of each side's visible silhouette edge.

        A bar's inner face is seen when the camera is on the opening's side of it; the
        opening's boundary is then the bar's back edge (w = +d), otherwise its front edge.
        """
        d = self.d
        vis = self.visible_faces(R, t)  # top, right, bottom, left
        w = np.where(vis & ~self.front_override, d, -d)
        m = self.mid
        ends = np.stack([m, np.roll(m, -1, 0)], 1).copy()  # (4, 2, 3) side s: corner s -> s+1
        ends[:, :, 2] = w[:, None]
        return ends


def _lines_from_pose(K, R, t, ends):
    """Projected lines (4, 3) (undistorted px, |l[:2]| = 1) and their jacobians (4, 3, 6)."""
    A = ends[:, 0] @ R.T + t  # (4, 3) camera frame
    B = ends[:, 1] @ R.T + t
    a, b = A @ K.T, B @ K.T
    l = _cross(a, b)
    # dl = -[b]x K dA + [a]x K dB, dP = [-[P]x, I] delta
    dA = np.concatenate([-skew(A), _I3x4], -1)
    dB = np.concatenate([-skew(B), _I3x4], -1)
    J = -skew(b) @ (K @ dA) + skew(a) @ (K @ dB)
    return l, J


def _fit_pose(geo: _Geometry, model: _PoseModel, R, t, pts_u, sides, prior_u, prior_w, cfg, iters=5):
    """Gauss-Newton on edge-point-to-projected-line distances (+ corner prior). Returns R, t, per-side median residual."""
    K = geo.K
    P = np.concatenate([np.concatenate([p, np.ones((len(p), 1))], 1) for p in pts_u]) if pts_u else np.zeros((0, 3))
    sid = np.concatenate([np.full(len(p), s) for p, s in zip(pts_u, sides)]).astype(int) if pts_u else np.zeros(0, int)
    lam = 1e-10  # tiny ridge only: Marquardt damping would stall along the tilt valley
    for _ in range(iters):
        ends = model.side_lines_3d(R, t)
        l, Jl = _lines_from_pose(K, R, t, ends)
        n = np.linalg.norm(l[:, :2], axis=1)
        ls, Js, ns = l[sid], Jl[sid], n[sid]
        lp = np.sum(ls * P, axis=1)
        r = lp / ns
        drdl = P / ns[:, None] - (lp / ns ** 3)[:, None] * np.concatenate([ls[:, :2], np.zeros((len(ls), 1))], 1)
        J = np.einsum("ni,nij->nj", drdl, Js)
        # Huber weights; the threshold follows the residuals down while far from the
        # optimum (plain IRLS-Huber converges only linearly from a 4 px start).
        kh = max(cfg.inlier_px, 2.0 * float(np.median(np.abs(r)))) if len(r) else cfg.inlier_px
        w = np.where(np.abs(r) <= kh, 1.0, kh / np.maximum(np.abs(r), 1e-12))
        # Corner prior: projected mid-plane corners near the coarse ones.
        Pc = model.mid @ R.T + t
        z = Pc[:, 2:3]
        q = (Pc @ K.T)[:, :2] / z
        rq = (q - prior_u).ravel()
        dq = np.zeros((4, 2, 3))
        dq[:, 0, 0] = K[0, 0] / z[:, 0]
        dq[:, 0, 1] = K[0, 1] / z[:, 0]
        dq[:, 0, 2] = -(q[:, 0] - K[0, 2]) / z[:, 0]
        dq[:, 1, 1] = K[1, 1] / z[:, 0]
        dq[:, 1, 2] = -(q[:, 1] - K[1, 2]) / z[:, 0]
        dP = np.concatenate([-skew(Pc), _I3x4], -1)
        Jq = (dq @ dP).reshape(8, 6)
        wq = np.repeat(prior_w, 2) / cfg.prior_sigma_px ** 2
        Hm = J.T @ (w[:, None] * J) + Jq.T @ (wq[:, None] * Jq)
        g = J.T @ (w * r) + Jq.T @ (wq * rq)
        Hm = Hm + lam * np.diag(np.diag(Hm) + 1e-9)
        try:
            delta = -np.linalg.solve(Hm, g)
        except np.linalg.LinAlgError:
            break
        if not np.all(np.isfinite(delta)):
            break
        dR = axis_angle_to_matrix(delta[:3])
        R = dR @ R
        t = dR @ t + delta[3:]
        if np.abs(delta).max() < 1e-5:  # rad / m: far below a tenth of a pixel's worth
            break
    ends = model.side_lines_3d(R, t)
    l, _ = _lines_from_pose(K, R, t, ends)
    l = l / np.linalg.norm(l[:, :2], axis=1, keepdims=True)
    med = np.full(4, np.inf)
    for s in range(4):
        m = sid == s
        if m.any():
            med[s] = float(np.median(np.abs(P[m] @ l[s])))
    return R, t, l, med


def _init_pose(geo: _Geometry, model: _PoseModel, coarse_u: np.ndarray):
    """PnP (IPPE, ideal pinhole) of the mid-plane corners; None when it fails or is behind."""
    import cv2

    try:
        ok, rvec, tvec = cv2.solvePnP(model.mid, coarse_u.astype(np.float64), geo.K, None,
                                      flags=cv2.SOLVEPNP_IPPE)
    except cv2.error:
        return None
    if not ok:
        return None
    R, _ = cv2.Rodrigues(rvec)
    t = tvec.reshape(3)
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))) or np.any((model.mid @ R.T + t)[:, 2] <= 0.05):
        return None
    return R, t


def _project(K, R, t, P):
    Pc = P @ R.T + t
    q = Pc @ K.T
    return q[:, :2] / q[:, 2:3]


# ---------------------------------------------------------------------------- main
@dataclass(frozen=True)
class _SideLines:
    """The per-side line fits: ``lines`` 4 x ((3,) undistorted px line, |l[:2]| = 1, or
    None), ``inliers`` 4 x (Mi,) bool over the side's edge points, ``points_u`` 4 x (Mi, 2)
    the edge points undistorted, ``quality`` (4,), ``ok`` (4,) bool (a good own line)."""

    lines: tuple
    inliers: tuple
    points_u: tuple
    quality: np.ndarray
    ok: np.ndarray

    def without(self, s: int) -> "_SideLines":
        """These lines with side ``s`` dropped (no line, quality 0, not ok)."""
        lines, quality, ok = list(self.lines), self.quality.copy(), self.ok.copy()
        lines[s], quality[s], ok[s] = None, 0.0, False
        return _SideLines(tuple(lines), self.inliers, self.points_u, quality, ok)


def _fallback(coarse: np.ndarray, reason: str) -> RefineResult:
    return RefineResult(coarse.copy(), np.zeros(4), np.zeros(4, bool), np.zeros(4, bool), np.zeros(4),
                        np.full((4, 4), np.nan), [np.zeros((0, 2))] * 4, (reason,) * 4)


def _undistorted_corners(coarse: np.ndarray, camera: Camera):
    """(coarse_u (4, 2) undistorted px, in_model (4,) bool), or None with fewer than 3 corners
    inside the lens model's valid radius.

    A gate partly out of the image often has one corner beyond it (the lens model ends
    short of the image's left and right edges): that corner is completed as a
    parallelogram from the other three in undistorted pixels (a start for the sampling and
    the pose, no prior weight) and keeps its coarse position; the other three are refined.
    """
    xy = camera.undistort_points(coarse)
    with np.errstate(invalid="ignore"):
        rt = np.abs(camera.distort_normalized(np.nan_to_num(xy)) - coarse).max(axis=1)
        in_model = np.all(np.isfinite(xy), axis=1) & (np.sum(xy ** 2, 1) < camera.r2_max) & (rt <= 1e-3)
    if in_model.sum() < 3:
        return None
    K = camera.K
    xy = np.nan_to_num(xy)
    coarse_u = np.stack([K[0, 0] * xy[:, 0] + K[0, 1] * xy[:, 1] + K[0, 2], K[1, 1] * xy[:, 1] + K[1, 2]], 1)
    if not in_model.all():
        k = int(np.flatnonzero(~in_model)[0])
        coarse_u[k] = coarse_u[(k - 1) % 4] + coarse_u[(k + 1) % 4] - coarse_u[(k + 2) % 4]
    return coarse_u, in_model


def _fit_side_lines(samples: list, geo: _Geometry, cfg: RefineConfig) -> _SideLines:
    """A robust line per side through its undistorted edge points (:func:`_fit_line`)."""
    lines, inl, pts_u_all, side_q = [None] * 4, [None] * 4, [None] * 4, np.zeros(4)
    side_ok = np.zeros(4, bool)
    counts = [len(smp.points) for smp in samples]
    all_u = geo.undist(np.concatenate([smp.points for smp in samples])) if sum(counts) else np.zeros((0, 2))
    splits = np.split(all_u, np.cumsum(counts)[:-1])
    for s, smp in enumerate(samples):
        if len(smp.points) < max(3, int(np.ceil(cfg.min_inlier_frac * smp.n))):
            pts_u_all[s] = np.zeros((0, 2))
            inl[s] = np.zeros(0, bool)
            continue
        pu = splits[s]
        pts_u_all[s] = pu
        line, mask = _fit_line(pu, cfg)
        inl[s] = mask
        if line is None:
            continue
        frac = mask.sum() / smp.n
        if smp.edge_width > cfg.max_edge_width_px:
            continue  # heavy motion blur: the edge's centre is not measurable in the band
        if frac >= cfg.min_inlier_frac and mask.sum() >= 3:
            threshold = cfg.min_contrast if smp.threshold is None else smp.threshold
            lines[s] = line
            side_ok[s] = True
            side_q[s] = min(1.0, frac / 0.8) * min(1.0, smp.contrast / (2 * threshold))
    return _SideLines(tuple(lines), tuple(inl), tuple(pts_u_all), side_q, side_ok)


def _start_corners(sides: _SideLines, coarse_u: np.ndarray, cfg: RefineConfig) -> np.ndarray:
    """(4, 2) PnP start: the line intersections where both lines exist, else the coarse corners
    (close to the optimum: the planar-pose cost has a curved, flat valley that Gauss-Newton
    walks slowly)."""
    start_u = coarse_u.copy()
    for k in range(4):
        l1, l2 = sides.lines[(k - 1) % 4], sides.lines[k]
        if l1 is not None and l2 is not None:
            x = _intersect(l1, l2)
            if np.all(np.isfinite(x)) and np.linalg.norm(x - coarse_u[k]) < 3 * cfg.max_shift_px:
                start_u[k] = x
    return start_u


def _front_edges(geo: _Geometry, model: _PoseModel, R, t, pose_lines, use, samples, coarse_u,
                 cfg: RefineConfig) -> np.ndarray:
    """(4,) bool: the sides whose edge found is the inner face's front edge, not the silhouette.

    A side with a visible inner face shows two edges, the silhouette and, a strip width w
    farther out, the face -> front-face edge. If the edge found has another edge w *inside*
    it and none w outside, it is the front one (the silhouette was the fainter).
    """
    vis = model.visible_faces(R, t)
    model.front_override[:] = False
    fr = model.side_lines_3d(R, t).copy()
    fr[:, :, 2] = -model.d
    lf, _ = _lines_from_pose(geo.K, R, t, fr)
    lf = lf / np.linalg.norm(lf[:, :2], axis=1, keepdims=True)
    switch = np.zeros(4, bool)
    for s_ in use:
        smp = samples[s_]
        if not vis[s_] or smp.offsets is None or len(smp.offsets) < 3:
            continue
        # strip width: distance between the two lines at the side's middle (px)
        mid_pt = 0.5 * (coarse_u[s_] + coarse_u[(s_ + 1) % 4])
        w_strip = abs(float(np.r_[mid_pt, 1.0] @ pose_lines[s_] - np.r_[mid_pt, 1.0] @ lf[s_]))
        if w_strip < cfg.strip_min_px:
            continue
        ev = []
        for sign in (-1.0, 1.0):
            tgt = smp.offsets + sign * w_strip
            win = np.abs(smp.offset_grid[None, :] - tgt[:, None]) <= 0.75
            ev.append(float(np.mean(np.any(win & (smp.strength_map >= 1.0), axis=1))))
        switch[s_] = ev[0] >= _EV_IN and ev[1] < _EV_OUT
    return switch


def _fit_gate_pose(geo: _Geometry, model: _PoseModel, pose, sides: _SideLines, samples, coarse_u, in_model,
                   cfg: RefineConfig):
    """(pose (R, t) or None, pose_lines (4, 3) or None, sides): the pose fitted to the edge
    points of the good sides; the most inconsistent side is dropped and the pose refitted
    (once), and sides that see the front edge are switched (``model.front_override``)."""
    if pose is None or sides.ok.sum() < 3:
        return pose, None, sides
    R, t = pose
    for _ in range(2):  # fit, drop the most inconsistent side, refit
        use = [s for s in range(4) if sides.ok[s]]
        pts = [sides.points_u[s][sides.inliers[s]] for s in use]
        prior_w = in_model.astype(float)
        R1, t1, pl, med = _fit_pose(geo, model, R, t, pts, use, coarse_u, prior_w, cfg)
        bad = [s for s in use if med[s] > cfg.consistency_px]
        if not bad:
            switch = _front_edges(geo, model, R1, t1, pl, use, samples, coarse_u, cfg)
            if switch.any():
                model.front_override[:] = switch
                R2, t2, pl2, med2 = _fit_pose(geo, model, R1, t1, pts, use, coarse_u, prior_w, cfg)
                if np.median([med2[s_] for s_ in use]) <= 1.5 * np.median([med[s_] for s_ in use]) + 0.1:
                    R1, t1, pl, med = R2, t2, pl2, med2
                else:
                    model.front_override[:] = False
            return (R1, t1), pl, sides
        sides = sides.without(max(bad, key=lambda s: med[s]))
        if sides.ok.sum() < 3:
            break
    return pose, None, sides


def _depth_correction(geo: _Geometry, model: _PoseModel, pose, pose_lines) -> np.ndarray:
    """(4, 2) undistorted px: mid-plane corner minus the silhouette lines' intersection, by the pose."""
    delta = np.zeros((4, 2))
    if pose is None:
        return delta
    R, t = pose
    if pose_lines is None:
        l, _ = _lines_from_pose(geo.K, R, t, model.side_lines_3d(R, t))
        pose_lines = l / np.linalg.norm(l[:, :2], axis=1, keepdims=True)
    mid_u = _project(geo.K, R, t, model.mid)
    for k in range(4):
        x = _intersect(pose_lines[(k - 1) % 4], pose_lines[k])
        if np.all(np.isfinite(x)):
            delta[k] = mid_u[k] - x
    return delta


def _corner_support(samples, sides: _SideLines, s: int, at_start: bool, cfg: RefineConfig) -> float:
    """Fraction of inliers of side ``s`` near its start (or end) corner."""
    smp = samples[s]
    if not sides.ok[s] or len(smp.t) == 0:
        return 0.0
    tt = smp.t
    near = tt <= cfg.near_frac if at_start else tt >= 1 - cfg.near_frac
    n_near = max(1, int(round(smp.n * (cfg.near_frac - cfg.t_margin) / (1 - 2 * cfg.t_margin))))
    return float(np.sum(sides.inliers[s][near])) / n_near


def refine_corners_full(image, corners_px, camera: Camera, gate_model: GateModel | None = None,
                        config: RefineConfig | None = None) -> RefineResult:
    """Refine one gate's corners and return the diagnostics (:class:`RefineResult`).

    Args:
        image: (H, W, 3) BGR uint8 (or any numeric dtype), or (H, W) grey, full resolution
            in the camera's distorted pixels.
        corners_px: (4, 2) coarse inner corners tl, tr, br, bl (distorted pixels).
        camera: the image's camera model.
        gate_model: gate geometry (depth of the frame); default :class:`GateModel`.
        config: :class:`RefineConfig`.
    """
    cfg = config or RefineConfig()
    gate_model = gate_model or GateModel()
    coarse = np.array(corners_px, dtype=float).reshape(4, 2)
    img = _to_gray_or_bgr(image)
    if not np.all(np.isfinite(coarse)):
        return _fallback(coarse, "non-finite corners")
    c_d = np.roll(coarse, -1, 0) - coarse
    side_px = np.linalg.norm(c_d, axis=1)
    area = 0.5 * abs(np.sum(coarse[:, 0] * np.roll(coarse[:, 1], -1) - np.roll(coarse[:, 0], -1) * coarse[:, 1]))
    if side_px.min() < 6 or area < 36:
        return _fallback(coarse, "gate too small")
    geo = _Geometry(camera)
    undistorted = _undistorted_corners(coarse, camera)
    if undistorted is None:
        return _fallback(coarse, "corners outside the camera model")
    coarse_u, in_model = undistorted
    samples = _sample_sides(img, geo, coarse_u, cfg)
    model = _PoseModel(gate_model)
    sides = _fit_side_lines(samples, geo, cfg)
    pose = None
    if cfg.use_pose:
        start_u = _start_corners(sides, coarse_u, cfg)
        pose = _init_pose(geo, model, start_u) or _init_pose(geo, model, coarse_u)
    pose, pose_lines, sides = _fit_gate_pose(geo, model, pose, sides, samples, coarse_u, in_model, cfg)

    # Per side: own line if good, else the fitted pose's line (rescue), else none.
    final_lines, line_q = [None] * 4, np.zeros(4)
    for s in range(4):
        if sides.ok[s]:
            final_lines[s], line_q[s] = sides.lines[s], sides.quality[s]
        elif pose_lines is not None:
            final_lines[s], line_q[s] = pose_lines[s], 0.5 * float(np.mean(sides.quality[sides.ok]))
    delta = _depth_correction(geo, model, pose, pose_lines)

    bound = min(cfg.max_shift_px, max(2.0, cfg.max_shift_frac * float(side_px.min())))
    out = coarse.copy()
    quality = np.zeros(4)
    refined = np.zeros(4, bool)
    reasons = []
    cand_u = _project(geo.K, *pose, model.mid) if cfg.corners_from == "pose" and pose_lines is not None else None
    for k in range(4):
        s_in, s_out = (k - 1) % 4, k  # corner k: end of side k-1, start of side k
        l1, l2 = final_lines[s_in], final_lines[s_out]
        if not in_model[k]:
            reasons.append("corner outside the camera model")
            continue
        if l1 is None or l2 is None:
            reasons.append("weak edge evidence")
            continue
        sup = max(_corner_support(samples, sides, s_in, False, cfg), _corner_support(samples, sides, s_out, True, cfg))
        if sup < cfg.corner_support:
            reasons.append("no edge support near the corner")
            continue
        if cand_u is not None:
            xu = cand_u[k]
        else:
            xu = _intersect(l1, l2)
            if not np.all(np.isfinite(xu)):
                reasons.append("parallel sides")
                continue
            xu = xu + delta[k]
        xp = geo.dist(xu)[0]
        if not np.all(np.isfinite(xp)) or np.linalg.norm(xp - coarse[k]) > bound:
            reasons.append("moved beyond the bound")
            continue
        out[k] = xp
        refined[k] = True
        quality[k] = float(np.clip(min(line_q[s_in], line_q[s_out]) * min(1.0, sup / 0.8), 0.0, 1.0))
        reasons.append("")
    T_c_g = np.full((4, 4), np.nan)
    if pose is not None:
        R, t = pose
        T_c_g = np.eye(4)
        T_c_g[:3, :3] = R @ _R_G_L.T
        T_c_g[:3, 3] = t
    edge_px = [samples[s].points[sides.inliers[s]] if sides.inliers[s] is not None and len(sides.inliers[s])
               else np.zeros((0, 2)) for s in range(4)]
    return RefineResult(out, quality, refined, sides.ok.copy(), sides.quality, T_c_g, edge_px, tuple(reasons))


def refine_corners(image, corners_px, camera: Camera, gate_model: GateModel | None = None,
                   config: RefineConfig | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Refined inner corners of one gate.

    Args:
        image: (H, W, 3) BGR or (H, W) grey full-resolution image (distorted pixels).
        corners_px: (4, 2) coarse corners tl, tr, br, bl in pixels (e.g. the network's).
        camera: :class:`Camera` of the image.
        gate_model: :class:`GateModel` (frame depth); default ``GateModel()``.
        config: :class:`RefineConfig`; default ``RefineConfig()``.

    Returns:
        ``(corners_px (4, 2), quality (4,))``: quality in [0, 1]; 0 means the coarse corner
        was kept (weak evidence, occluded, outside the image, moved beyond the bound).
    """
    r = refine_corners_full(image, corners_px, camera, gate_model, config)
    return r.corners_px, r.quality


def refine_detection(image, detection: Detection, camera: Camera, gate_model: GateModel | None = None,
                     config: RefineConfig | None = None) -> Detection:
    """``detection`` with refined corners and ``corner_quality`` (:meth:`Detection.with_corners`)."""
    corners, quality = refine_corners(image, detection.corners_px, camera, gate_model, config)
    return detection.with_corners(corners, quality)


def refine_detections(image, detections, camera: Camera, gate_model: GateModel | None = None,
                      config: RefineConfig | None = None) -> list:
    """:func:`refine_detection` for each detection of one image (list in, list out)."""
    return [refine_detection(image, d, camera, gate_model, config) for d in detections]
