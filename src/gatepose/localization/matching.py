"""Detections matched to map gates by where the state predicts each gate in the image.

A detection names its corners as they look in the image (docs/frames.md): seen from
behind, or in a banked turn, its ``tl`` is another of the gate's corners. The square
opening looks the same under the 8 symmetries of the square (4 turns about the normal,
times the 180 deg flip), so a detection is compared with a predicted gate under every
one of them and keeps the best: the symmetry is resolved by the prediction, never by a
convention. Detections and predicted gates are then paired one-to-one by the Hungarian
algorithm (``scipy.optimize.linear_sum_assignment``) on that mean corner distance, unless
each detection's nearest gate is its own (then that is the optimum).

A gate at the image's edge can have a single corner inside the lens model (the polynomial
is monotonic only up to a radius the image's corners and side edges pass; the detector
still finds the gate there): the detections left over are then paired with such gates by
that one corner (``MatchConfig.single_corner``, off by default: measured worse), the
only corner the update can model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gatepose.errors import ConfigError

__all__ = ["MatchConfig", "GateMatch", "DIHEDRAL", "match_detections", "predict_gate_corners",
           "single_corner_matches"]

#: (8, 4): detection corner k <-> gate corner DIHEDRAL[s, k] for the 8 symmetries of a square
DIHEDRAL = np.array([[(k + s) % 4 for k in range(4)] for s in range(4)]
                    + [[(s - k) % 4 for k in range(4)] for s in range(4)])
_PREV = np.array([3, 0, 1, 2])  # each corner's predecessor around the gate


@dataclass(frozen=True)
class MatchConfig:
    """When a detection is the predicted gate.

    Attributes:
        max_px: a pair is a match when its mean corner distance is below
            ``max(max_px, max_rel * predicted side length in px)``.
        max_rel: see ``max_px``.
        min_corners: corners both visible in the detection and predicted in the image.
        kpt_conf: a detection's corner counts when its confidence is at least this.
        border_px: ... and when it is farther than this from the image border.
        min_score: detections scoring less are not matched (the shipped detector's false
            positives on the test flights score 0.45 in the median, its true ones 0.9).
        single_corner: a detection left unpaired is paired with a gate that has exactly one
            corner inside the lens model when one of its usable corners, and only one, is
            near that corner (within ``max_px`` plus the slack, the others at least twice
            as far): :func:`single_corner_matches`.
    """

    max_px: float = 40.0
    max_rel: float = 0.5
    min_corners: int = 2
    kpt_conf: float = 0.5
    # the detector places a cut-off gate's unseen corners on the image edge or up to ~22 px
    # inside it, 20-47 px from their true place (docs/results.md, issue 19): the mapper's
    # border_margin_px rule, per corner
    border_px: float = 20.0
    min_score: float = 0.5
    # off: on the test flights 611 (09a) and 242 (06a) true detections are of a gate with one
    # corner inside the lens model; using that corner keeps them, yet the APE gets worse
    # (09a MoCap map 0.040 -> 0.067 m: the edge corner carries the calibration's error;
    # docs/results.md, issue 19, "The true detections the filter drops")
    single_corner: bool = False

    def __post_init__(self) -> None:
        if not (self.max_px > 0 and self.max_rel >= 0 and 1 <= self.min_corners <= 4):
            raise ConfigError("match: max_px > 0, max_rel >= 0, 1 <= min_corners <= 4")


@dataclass(frozen=True)
class GateMatch:
    """Detection ``det`` is map gate ``gate``; its corner k is the gate's ``perm[k]``;
    ``cost_px`` the mean corner distance to the prediction."""

    det: int
    gate: int
    perm: np.ndarray
    cost_px: float


def predict_gate_corners(camera, points_c: np.ndarray, margin_px: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (G, 4, 2) and in-image mask (G, 4) of gate corners given in the camera frame (G, 4, 3).

    ``margin_px`` also keeps corners that far outside the image (a detector's corner may be)."""
    pc = np.asarray(points_c, float)
    G = pc.shape[0]
    px, ok = camera.project(pc.reshape(-1, 3), require_in_image=False)
    px = px.reshape(G, 4, 2)
    ok = ok.reshape(G, 4)
    with np.errstate(invalid="ignore"):
        inside = ((px[..., 0] >= -margin_px) & (px[..., 0] < camera.width + margin_px)
                  & (px[..., 1] >= -margin_px) & (px[..., 1] < camera.height + margin_px))
    return px, ok & inside


def _pair_costs(det_px: np.ndarray, det_vis: np.ndarray, pred_px: np.ndarray, pred_ok: np.ndarray,
                min_corners: int, penalty_px: float = 20.0) -> tuple[np.ndarray, np.ndarray]:
    """Mean corner distance (D, G) px and best symmetry index (D, G) of every detection
    against every predicted gate (inf where fewer than ``min_corners`` corners compare)."""
    P = pred_px[:, DIHEDRAL]                      # (G, 8, 4, 2): gate corner of detection corner k
    O = pred_ok[:, DIHEDRAL]                      # (G, 8, 4)
    vis = det_vis[:, None, None, :]
    m = vis & O[None]                             # (D, G, 8, 4)
    diff = det_px[:, None, None] - P[None]
    dist = np.sqrt(np.einsum("...i,...i->...", diff, diff))  # (D, G, 8, 4)
    # a detected corner whose partner is not predicted (beyond the lens model: the detector
    # puts such corners on the image border) costs a moderate penalty, so that among the
    # symmetries the one comparing more corners wins without losing the gate; NaN (an
    # unprojected partner) costs the penalty too
    per = np.where(m & (dist == dist), dist, penalty_px)
    tot = np.sum(per, axis=-1, where=vis)
    cost = tot / np.maximum(det_vis.sum(-1), 1)[:, None, None]
    cost[m.sum(-1) < min_corners] = np.inf
    return cost.min(axis=-1), cost.argmin(axis=-1)


def match_detections(det_px: np.ndarray, det_vis: np.ndarray, pred_px: np.ndarray, pred_ok: np.ndarray,
                     config: MatchConfig = MatchConfig(), extra_px: float = 0.0) -> list[GateMatch]:
    """Pair detections with predicted gates.

    Args:
        det_px: (D, 4, 2) detected corners (image order); det_vis: (D, 4) bool, used corners.
        extra_px: added to ``config.max_px`` (the prediction's own uncertainty).
        pred_px: (G, 4, 2) predicted corners (gate order); pred_ok: (G, 4) bool, projected
            (in front of the camera, inside the lens model; in the image or not: a detector
            places corners just outside it too).

    Returns:
        The matches, one per paired detection (unpaired detections: spurious).
    """
    D, G = len(det_px), len(pred_px)
    if D == 0 or G == 0:
        return []
    cost, sym = _pair_costs(det_px, det_vis, pred_px, pred_ok, config.min_corners)
    edge = pred_px - pred_px[:, _PREV]
    side = np.sqrt(np.einsum("gki,gki->gk", edge, edge)).mean(axis=-1)  # (G,) mean side length
    side = np.where(pred_ok.all(axis=1), side, 0.0)  # finite where every corner is projected
    limit = np.maximum(config.max_px + extra_px, config.max_rel * side)
    cost = np.where((cost < limit[None, :]) & (pred_ok.sum(axis=1) >= config.min_corners)[None, :], cost, np.inf)
    finite = np.isfinite(cost)
    out = []
    if finite.any():
        rows, cols = _assign(cost, finite)
        out = [GateMatch(int(d), int(g), DIHEDRAL[sym[d, g]].copy(), float(cost[d, g]))
               for d, g in zip(rows, cols) if finite[d, g]]
    if config.single_corner:
        free_d = np.ones(D, bool)
        free_g = np.ones(G, bool)
        free_d[[m.det for m in out]] = False
        free_g[[m.gate for m in out]] = False
        free_d &= det_vis.sum(axis=1) >= config.min_corners
        out += single_corner_matches(det_px, det_vis, pred_px, pred_ok, free_d, free_g, config.max_px + extra_px)
    return out


def single_corner_matches(det_px: np.ndarray, det_vis: np.ndarray, pred_px: np.ndarray, pred_ok: np.ndarray,
                          free_det: np.ndarray, free_gate: np.ndarray, limit_px: float) -> list[GateMatch]:
    """Detections ``free_det`` (D,) paired one-to-one with gates ``free_gate`` (G,) that have
    one projected corner, by the distance of the detection's nearest usable corner to it.

    A pair counts when that distance is under ``limit_px`` and the detection's other usable
    corners are at least twice as far (else which corner it is would be a guess); its
    ``perm`` names that corner right (the others' names are arbitrary: their gate corners
    are not projected, so never measured)."""
    dets, gates = np.flatnonzero(free_det), np.flatnonzero(free_gate & (pred_ok.sum(axis=1) == 1))
    if len(dets) == 0 or len(gates) == 0:
        return []
    k = pred_ok[gates].argmax(axis=1)                     # (g,) the projected corner
    p = pred_px[gates, k]                                 # (g, 2)
    diff = det_px[dets][:, None] - p[None, :, None]       # (d, g, 4, 2)
    dist = np.where(det_vis[dets][:, None], np.sqrt(np.einsum("...i,...i->...", diff, diff)), np.inf)
    order = np.sort(dist, axis=-1)
    cost = np.where((order[..., 0] < limit_px) & (order[..., 1] >= 2 * order[..., 0]), order[..., 0], np.inf)
    finite = np.isfinite(cost)
    if not finite.any():
        return []
    which = dist.argmin(axis=-1)                          # (d, g) the detection's corner
    rows, cols = _assign(cost, finite)
    return [GateMatch(int(dets[r]), int(gates[c]), DIHEDRAL[(k[c] - which[r, c]) % 4].copy(), float(cost[r, c]))
            for r, c in zip(rows, cols) if finite[r, c]]


def _assign(cost: np.ndarray, finite: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The minimum-cost one-to-one pairing of rows and columns (``inf``: no pair).

    When every row that has a finite cost has its cheapest column to itself (the common
    frame: each detection near one predicted gate), that is the optimum (each row at its
    own minimum) and no assignment problem is solved; otherwise the Hungarian algorithm."""
    rows = np.flatnonzero(finite.any(axis=1))
    cols = cost[rows].argmin(axis=1)
    if len(set(cols.tolist())) == len(cols):
        return rows, cols
    from scipy.optimize import linear_sum_assignment

    return linear_sum_assignment(np.where(finite, cost, 1e9))
