"""Which MoCap gate and which of its corners each labelled image corner is.

Labels name corners as seen in the image (docs/frames.md): a gate seen from behind has
left and right swapped, a gate turned by more than 45 deg in the image has its names
turned with it. The square opening is symmetric under the 8 maps of the dihedral
group (the 180 deg turn about the gate's z axis times the 90 deg turns about its
normal), so :func:`associate` tries every gate under all 8 corner permutations
(:data:`PERMS`) and keeps the one closest to the current projection.

A mount far off its file (the piloted camera's published 60 deg for a 30 deg camera)
projects too far off for that: :func:`vote_rotation` recovers the mount's rotation
without any starting value, from per-label PnP (the gate's pose in the camera) and the
MoCap (the gate's and the body's pose in the world): every label, gate and symmetry
gives one candidate ``R_b_c``; the right ones agree, the wrong ones scatter.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gatepose import geometry as geo
from gatepose.calibration.model import PoseTrack, camera_of, points_in_camera
from gatepose.camera import Camera

__all__ = ["PERMS", "SYMMETRIES", "Observations", "Association", "associate", "vote_rotation"]

_BASES = (np.arange(4), np.array([1, 0, 3, 2]))
#: (8, 4) gate-frame corner index of image corner k, for each symmetry of the square.
PERMS = np.array([b[(np.arange(4) + s) % 4] for b in _BASES for s in range(4)])
#: (8, 3, 3) the gate-frame rotations of the same symmetries (180 deg about z, 90 deg about x).
SYMMETRIES = np.array([geo.axis_angle_to_matrix(np.array([0.0, 0.0, np.pi * a])) @
                       geo.axis_angle_to_matrix(np.array([np.pi / 2 * b, 0.0, 0.0]))
                       for a in (0, 1) for b in range(4)])


#: PnP voting: the largest labels used, the cluster radius, the translation gate.
VOTE_LABELS, VOTE_RADIUS_DEG, VOTE_REACH_M = 150, 3.0, 0.5


@dataclass(frozen=True, eq=False)
class Observations:
    """Labelled image corners of a flight: per label (L) its frame row, corners and mask.

    ``label_rows`` (L,) int, ``corners_px`` (L, 4, 2) image order tl tr br bl,
    ``mask`` (L, 4) bool the corners to use.
    """

    label_rows: np.ndarray
    corners_px: np.ndarray
    mask: np.ndarray

    @classmethod
    def from_labels(cls, labels_per_row, min_visibility: int = 2) -> "Observations":
        """From per-row lists of :class:`~gatepose.containers.GateLabel` (None: no label file);
        labels with fewer than 2 corners at ``min_visibility`` are left out."""
        rows, corners, mask = [], [], []
        for r, labs in enumerate(labels_per_row):
            for lab in labs or ():
                m = np.asarray(lab.visibility) >= min_visibility
                if m.sum() >= 2:
                    rows.append(r)
                    corners.append(lab.corners_px)
                    mask.append(m)
        return cls(np.array(rows, int), np.array(corners, float).reshape(-1, 4, 2),
                   np.array(mask, bool).reshape(-1, 4))

    def subset(self, keep: np.ndarray) -> "Observations":
        return Observations(self.label_rows[keep], self.corners_px[keep], self.mask[keep])


@dataclass(frozen=True, eq=False)
class Association:
    """Per label (L): ``gate`` index (-1: none within reach), ``perm`` (L, 4) the gate
    corner of each image corner, ``cost_px`` (L,) mean corner distance of the match."""

    gate: np.ndarray
    perm: np.ndarray
    cost_px: np.ndarray

    @property
    def matched(self) -> np.ndarray:
        return self.gate >= 0


def associate(full: np.ndarray, R_b_c0: np.ndarray, camera0: Camera, track: PoseTrack, obs: Observations,
              corners_w: np.ndarray, max_px: float) -> Association:
    """Match each label to the gate (and corner permutation) it projects closest to.

    Args:
        full: (11,) parameters (:mod:`gatepose.calibration.model`).
        R_b_c0: (3, 3) nominal mount rotation; camera0: nominal camera; track: body poses.
        obs: the labels (:class:`Observations`, L of them).
        corners_w: (G, 4, 3) the gates' inner corners in the world (gate corner order).
        max_px: a label whose best mean corner distance exceeds this matches no gate.
    """
    label_rows, corners_px, mask = obs.label_rows, obs.corners_px, obs.mask
    L, G = len(label_rows), len(corners_w)
    if L == 0 or G == 0:
        return Association(np.full(L, -1), np.zeros((L, 4), int), np.full(L, np.inf))
    pc = points_in_camera(full, R_b_c0, track, label_rows, corners_w.reshape(-1, 3))
    pix, _ = camera_of(full, camera0).project(pc.reshape(-1, 3), require_in_image=False)
    pix = pix.reshape(L, G, 4, 2)
    n = np.maximum(mask.sum(axis=1), 1)
    cost = np.empty((L, G, len(PERMS)))
    for j, p in enumerate(PERMS):
        d = np.linalg.norm(pix[:, :, p] - corners_px[:, None], axis=-1)  # (L, G, 4)
        d = np.where(mask[:, None], d, 0.0)
        cost[:, :, j] = np.where(np.isfinite(d).all(axis=-1), d.sum(axis=-1) / n[:, None], np.inf)
    flat = cost.reshape(L, -1)
    best = np.argmin(flat, axis=1)
    c = flat[np.arange(L), best]
    gate = np.where(c <= max_px, best // len(PERMS), -1)
    return Association(gate, PERMS[best % len(PERMS)], c)


def _pnp_T_c_g(camera: Camera, corners_px: np.ndarray, side: float) -> np.ndarray | None:
    """Gate pose in the camera (4, 4) from 4 image corners (4, 2) by planar PnP, or None."""
    import cv2

    xy = camera.undistort_points(corners_px)
    h = side / 2
    obj = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]], dtype=np.float64)  # IPPE_SQUARE order
    ok, rvec, tvec = cv2.solvePnP(obj, xy.astype(np.float64), np.eye(3), None, flags=cv2.SOLVEPNP_IPPE_SQUARE)
    if not ok:
        return None
    R_c_o = cv2.Rodrigues(rvec)[0]
    # object frame o (x right, y up, z to the camera) in the gate frame (x normal away, y left, z up)
    R_g_o = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    return geo.se3(R_c_o @ R_g_o.T, tvec.ravel())


def vote_rotation(camera0: Camera, track: PoseTrack, obs: Observations, T_w_g: np.ndarray, gate_side: float,
                  t_b_c0: np.ndarray) -> tuple[np.ndarray | None, int]:
    """The mount rotation ``R_b_c`` (3, 3) most labels agree on, and how many agree.

    Every label with 4 corners (the :data:`VOTE_LABELS` largest in the image, where PnP
    is most accurate) gives, for each gate (``T_w_g`` (G, 4, 4)) and symmetry, a candidate
    mount ``inv(T_w_b) @ T_w_g @ S @ inv(T_c_g)``; candidates whose translation lies farther
    than :data:`VOTE_REACH_M` from the nominal ``t_b_c0`` (3,) are a wrong gate (a mount is
    known to a few cm, a rotation maybe not at all). The densest rotation (within
    :data:`VOTE_RADIUS_DEG`) wins. Returns ``(None, 0)`` when no candidate is left.
    """
    label_rows, corners_px, mask = obs.label_rows, obs.corners_px, obs.mask
    max_labels, radius_deg, reach_m = VOTE_LABELS, VOTE_RADIUS_DEG, VOTE_REACH_M
    full4 = np.flatnonzero(mask.all(axis=1))
    if len(full4) == 0:
        return None, 0
    size = np.ptp(corners_px[full4], axis=1).max(axis=1)
    pick = full4[np.argsort(-size)[:max_labels]]
    R_w_b, p_w_b = track.at(track.t[label_rows[pick]])
    Tg = np.asarray(T_w_g, float)
    cands = []
    for k, i in enumerate(pick):
        T_c_g = _pnp_T_c_g(camera0, corners_px[i], gate_side)
        if T_c_g is None:
            continue
        T_g_c = geo.invert(T_c_g)
        # R_b_c = R_w_b^T R_w_g S R_g_c, t_b_c = R_w_b^T (p_w_g + R_w_g S t_g_c - p_w_b), every gate and symmetry
        R = np.einsum("ji,gjk,skl,lm->gsim", R_w_b[k], Tg[:, :3, :3], SYMMETRIES, T_g_c[:3, :3])
        p_w_c = Tg[:, None, :3, 3] + np.einsum("gjk,skl,l->gsj", Tg[:, :3, :3], SYMMETRIES, T_g_c[:3, 3])
        t = np.einsum("ji,gsj->gsi", R_w_b[k], p_w_c - p_w_b[k])
        near = np.linalg.norm(t - np.asarray(t_b_c0, float), axis=-1) <= reach_m
        cands.append(R[near])
    C = np.concatenate(cands) if cands else np.zeros((0, 3, 3))
    C = C[np.all(np.isfinite(C.reshape(len(C), 9)), axis=1)]  # 9: an empty C has no -1 to infer
    if len(C) == 0:
        return None, 0
    q = geo.matrix_to_quat_wxyz(C)
    cos_half = np.cos(np.radians(radius_deg) / 2)
    counts = np.zeros(len(q), int)
    for a in range(0, len(q), 1024):  # bounded memory
        counts[a:a + 1024] = (np.abs(q[a:a + 1024] @ q.T) >= cos_half).sum(axis=1)
    best = int(np.argmax(counts))
    near = np.abs(q @ q[best]) >= cos_half
    return geo.average_rotations(C[near]), int(counts[best])
