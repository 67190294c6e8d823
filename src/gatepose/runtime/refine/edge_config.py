"""Settings of the edge refinement (:mod:`gatepose.runtime.refine.edge`)."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["RefineConfig"]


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
