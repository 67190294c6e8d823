"""Edge refinement, step 1-2: the edge points of each side of the coarse quadrilateral.

Each side is sampled as a curve (points on the straight undistorted side, distorted
back), read along its normal in linear light; per side the colour channel and polarity
of the opening's silhouette is chosen and its gradient peak located to sub-pixel per
sample. Internal to :mod:`gatepose.runtime.refine.edge`.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from gatepose.camera import Camera
from gatepose.runtime.refine.edge_config import RefineConfig

__all__ = ["Geometry", "SideSamples", "sample_sides"]

# Design choices that were measured (docs/refinement.md): sub-pixel peaks by the centroid
# of the half-maximum lobe (a 3-point Gaussian fit where there is none), the purest
# candidate of the innermost edge, derivatives over a 1 px baseline, bicubic sampling.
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


class Geometry:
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
class SideSamples:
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


def _side_grid(geo: Geometry, coarse_u: np.ndarray, cfg: RefineConfig, shape_hw: tuple) -> _SideGrid:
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


def _edge_points(deriv: np.ndarray, sg: _SideGrid, edge: _EdgeChoice, cfg: RefineConfig) -> list[SideSamples]:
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
        out.append(SideSamples(points=p[s][k], t=t[s][k], strength=strength[s][k], n=int(ns[s]),
                                band=float(sg.band[s]), contrast=float(edge.contrast[s]) if enough else 0.0,
                                threshold=float(thr_s[s]),
                                edge_width=float(np.median(width[s][k])) if k.any() else np.inf,
                                strength_map=strength_map[s][k], offsets=off[s][k], offset_grid=o_in))
    return out


def sample_sides(img: np.ndarray, geo: Geometry, coarse_u: np.ndarray, cfg: RefineConfig) -> list[SideSamples]:
    """Edge points of the four sides of the coarse quadrilateral (undistorted px ``coarse_u`` (4, 2))."""
    sg = _side_grid(geo, coarse_u, cfg, img.shape[:2])
    if not sg.valid.any():
        return [SideSamples(points=np.zeros((0, 2)), t=np.zeros(0), strength=np.zeros(0), n=int(sg.n_samples[s]),
                             band=float(sg.band[s]), contrast=0.0) for s in range(4)]
    crop, x0, y0, quiet = _linear_crop(img, sg, cfg)
    deriv = _normal_derivatives(crop, x0, y0, quiet, sg, cfg)
    return _edge_points(deriv, sg, _choose_edge(deriv, sg, cfg), cfg)
