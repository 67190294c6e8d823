"""SE(3) helpers, quaternions (w, x, y, z), pose interpolation and gate symmetry.

Convention (``../shared/spec/frames.md``, copied in ``docs/frames.md``): ``T_a_b`` is a
4x4 homogeneous transform mapping coordinates in frame ``b`` to frame ``a``
(``p_a = T_a_b @ p_b``). Every function here accepts a single item or a batch with any
number of leading dimensions (``(..., 4, 4)``, ``(..., 4)`` quaternions, ``(..., 3)``
vectors) and returns new arrays; nothing is modified in place.

This module depends on numpy only (no other part of gatepose).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "GATE_FLIP",
    "upright_gate",
    "se3",
    "invert",
    "compose",
    "transform_points",
    "quat_wxyz_to_matrix",
    "matrix_to_quat_wxyz",
    "skew",
    "axis_angle_to_matrix",
    "matrix_to_axis_angle",
    "rpy_to_matrix",
    "matrix_to_rpy",
    "rotation_from_column_major",
    "rotation_to_column_major",
    "rotation_angle",
    "quat_slerp",
    "interpolate_poses",
    "average_rotations",
    "flip_gate",
    "canonical_gate_pose",
    "gate_pose_distance",
    "project_to_so3",
]

#: Rotation of 180 deg about the gate's z axis, as a 4x4 transform: the gate's symmetry.
GATE_FLIP = np.diag([-1.0, -1.0, 1.0, 1.0])


def se3(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Build ``T`` (..., 4, 4) from rotations ``R`` (..., 3, 3) and translations ``t`` (..., 3)."""
    R = np.asarray(R, dtype=float)
    t = np.asarray(t, dtype=float)
    shape = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = np.zeros(shape + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms ``T`` (..., 4, 4): ``T_b_a`` from ``T_a_b``."""
    T = np.asarray(T, dtype=float)
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    Rt = np.swapaxes(R, -1, -2)
    return se3(Rt, -np.einsum("...ij,...j->...i", Rt, t))


def compose(*Ts: np.ndarray) -> np.ndarray:
    """Chain transforms left to right: ``compose(T_w_b, T_b_c) == T_w_b @ T_b_c`` (broadcasts)."""
    if not Ts:
        raise ValueError("compose needs at least one transform")
    out = np.asarray(Ts[0], dtype=float)
    for T in Ts[1:]:
        out = out @ np.asarray(T, dtype=float)
    return out


def transform_points(T_a_b: np.ndarray, points_b: np.ndarray) -> np.ndarray:
    """Map points (N, 3) in frame b to frame a with ``T_a_b`` (4, 4); returns (N, 3)."""
    T_a_b = np.asarray(T_a_b, dtype=float)
    p = np.asarray(points_b, dtype=float)
    return p @ T_a_b[:3, :3].T + T_a_b[:3, 3]


def quat_wxyz_to_matrix(q_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) from quaternions (..., 4) ordered (w, x, y, z); normalised first."""
    q = np.asarray(q_wxyz, dtype=float)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n == 0):
        raise ValueError("zero-norm quaternion")
    w, x, y, z = np.moveaxis(q / n, -1, 0)
    R = np.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
            2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
            2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
        ],
        axis=-1,
    )
    return R.reshape(q.shape[:-1] + (3, 3))


def matrix_to_quat_wxyz(R: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) (w, x, y, z) with w >= 0 from rotations (..., 3, 3).

    Uses the largest-diagonal branch (Shepperd) so it stays accurate near 180 deg.
    """
    R = np.asarray(R, dtype=float)
    m = R.reshape(-1, 3, 3)
    q = np.empty((m.shape[0], 4))
    tr = np.trace(m, axis1=1, axis2=2)
    diag = np.stack([tr, m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], axis=1)
    k = np.argmax(diag, axis=1)
    for branch in range(4):
        s = k == branch
        if not np.any(s):
            continue
        a = m[s]
        if branch == 0:
            r = np.sqrt(1.0 + tr[s]) * 2
            q[s] = np.stack([0.25 * r, (a[:, 2, 1] - a[:, 1, 2]) / r,
                             (a[:, 0, 2] - a[:, 2, 0]) / r, (a[:, 1, 0] - a[:, 0, 1]) / r], 1)
        elif branch == 1:
            r = np.sqrt(1.0 + a[:, 0, 0] - a[:, 1, 1] - a[:, 2, 2]) * 2
            q[s] = np.stack([(a[:, 2, 1] - a[:, 1, 2]) / r, 0.25 * r,
                             (a[:, 0, 1] + a[:, 1, 0]) / r, (a[:, 0, 2] + a[:, 2, 0]) / r], 1)
        elif branch == 2:
            r = np.sqrt(1.0 + a[:, 1, 1] - a[:, 0, 0] - a[:, 2, 2]) * 2
            q[s] = np.stack([(a[:, 0, 2] - a[:, 2, 0]) / r, (a[:, 0, 1] + a[:, 1, 0]) / r,
                             0.25 * r, (a[:, 1, 2] + a[:, 2, 1]) / r], 1)
        else:
            r = np.sqrt(1.0 + a[:, 2, 2] - a[:, 0, 0] - a[:, 1, 1]) * 2
            q[s] = np.stack([(a[:, 1, 0] - a[:, 0, 1]) / r, (a[:, 0, 2] + a[:, 2, 0]) / r,
                             (a[:, 1, 2] + a[:, 2, 1]) / r, 0.25 * r], 1)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1
    return q.reshape(R.shape[:-2] + (4,))


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices (..., 3, 3) of vectors (..., 3): ``skew(a) @ b == cross(a, b)``."""
    v = np.asarray(v, dtype=float)
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S


def axis_angle_to_matrix(rvec: np.ndarray) -> np.ndarray:
    """Rodrigues: rotations (..., 3, 3) from axis-angle vectors (..., 3) (radians), as cv2.Rodrigues."""
    r = np.asarray(rvec, dtype=float)
    theta = np.linalg.norm(r, axis=-1)
    small = theta < 1e-12
    axis = r / np.where(small, 1.0, theta)[..., None]
    x, y, z = np.moveaxis(axis, -1, 0)
    zero = np.zeros_like(x)
    Kx = np.stack([zero, -z, y, z, zero, -x, -y, x, zero], -1).reshape(r.shape[:-1] + (3, 3))
    s = np.sin(theta)[..., None, None]
    c = np.cos(theta)[..., None, None]
    R = np.eye(3) + s * Kx + (1 - c) * (Kx @ Kx)
    return np.where(small[..., None, None], np.eye(3), R)


def matrix_to_axis_angle(R: np.ndarray) -> np.ndarray:
    """Axis-angle vectors (..., 3) with angle in [0, pi] from rotations (..., 3, 3)."""
    q = matrix_to_quat_wxyz(R)
    w = np.clip(q[..., 0], -1.0, 1.0)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1)
    angle = 2 * np.arctan2(s, w)
    scale = np.where(s < 1e-12, 2.0, angle / np.where(s < 1e-12, 1.0, s))
    return v * scale[..., None]


def rpy_to_matrix(rpy: np.ndarray) -> np.ndarray:
    """Rotations (..., 3, 3) from (roll, pitch, yaw) (..., 3): ``Rz(yaw) @ Ry(pitch) @ Rx(roll)``."""
    rpy = np.asarray(rpy, dtype=float)
    r, p, y = np.moveaxis(rpy, -1, 0)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    R = np.stack(
        [
            cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr,
            sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,
            -sp, cp * sr, cp * cr,
        ],
        -1,
    )
    return R.reshape(rpy.shape[:-1] + (3, 3))


def matrix_to_rpy(R: np.ndarray) -> np.ndarray:
    """(roll, pitch, yaw) (..., 3) of rotations (..., 3, 3), inverse of :func:`rpy_to_matrix`."""
    R = np.asarray(R, dtype=float)
    pitch = np.arcsin(np.clip(-R[..., 2, 0], -1.0, 1.0))
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return np.stack([roll, pitch, yaw], -1)


def rotation_from_column_major(rot9: np.ndarray) -> np.ndarray:
    """Rotations (..., 3, 3) from the dataset's ``*_rot[0..8]`` columns (..., 9), stored column-major."""
    rot9 = np.asarray(rot9, dtype=float)
    if rot9.shape[-1] != 9:
        raise ValueError(f"expected (..., 9) rotation columns, got {rot9.shape}")
    return np.swapaxes(rot9.reshape(rot9.shape[:-1] + (3, 3)), -1, -2)


def rotation_to_column_major(R: np.ndarray) -> np.ndarray:
    """The dataset's column-major ``rot[0..8]`` layout (..., 9) of rotations (..., 3, 3)."""
    R = np.asarray(R, dtype=float)
    return np.swapaxes(R, -1, -2).reshape(R.shape[:-2] + (9,))


def rotation_angle(R: np.ndarray) -> np.ndarray:
    """Rotation angle in radians (...,) of rotations (..., 3, 3), robust near 0 and pi."""
    q = matrix_to_quat_wxyz(R)
    return 2 * np.arctan2(np.linalg.norm(q[..., 1:], axis=-1), np.abs(q[..., 0]))


def project_to_so3(M: np.ndarray) -> np.ndarray:
    """Nearest rotation (..., 3, 3) to arbitrary 3x3 matrices (..., 3, 3) (SVD, det +1)."""
    M = np.asarray(M, dtype=float)
    U, _, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.zeros(M.shape)
    D[..., 0, 0] = 1
    D[..., 1, 1] = 1
    D[..., 2, 2] = d
    return U @ D @ Vt


def quat_slerp(q0: np.ndarray, q1: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Spherical interpolation between unit quaternions (..., 4) at fractions ``s`` (...,) in [0, 1]."""
    q0 = np.asarray(q0, dtype=float)
    q1 = np.asarray(q1, dtype=float)
    s = np.asarray(s, dtype=float)[..., None]
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)  # shortest arc
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_t = np.sin(theta)
    near = sin_t < 1e-9
    safe = np.where(near, 1.0, sin_t)
    a = np.where(near, 1 - s, np.sin((1 - s) * theta) / safe)
    b = np.where(near, s, np.sin(s * theta) / safe)
    q = a * q0 + b * q1
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def interpolate_poses(
    t_query: np.ndarray, t_src: np.ndarray, T_src: np.ndarray, valid: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Poses at arbitrary times: linear translation, SLERP rotation.

    Args:
        t_query: (M,) query times, same unit as ``t_src``.
        t_src: (N,) strictly increasing sample times.
        T_src: (N, ..., 4, 4) poses at ``t_src`` (extra dims, e.g. gates, are interpolated too).
        valid: optional (N,) mask; invalid samples are dropped before interpolating.

    Returns:
        ``(T (M, ..., 4, 4), ok (M,))``; ``ok`` is False outside the sampled range, where
        ``T`` holds the nearest sample (never an extrapolation).
    """
    t_src = np.asarray(t_src, dtype=float)
    T_src = np.asarray(T_src, dtype=float)
    t_query = np.asarray(t_query, dtype=float)
    if valid is not None:
        keep = np.asarray(valid, dtype=bool)
        t_src, T_src = t_src[keep], T_src[keep]
    if t_src.size == 0:
        raise ValueError("no valid samples to interpolate")
    if np.any(np.diff(t_src) <= 0):
        raise ValueError("sample times must be strictly increasing")
    ok = (t_query >= t_src[0]) & (t_query <= t_src[-1])
    if t_src.size == 1:
        return np.broadcast_to(T_src[0], t_query.shape + T_src.shape[1:]).copy(), ok
    i1 = np.clip(np.searchsorted(t_src, t_query, side="right"), 1, t_src.size - 1)
    i0 = i1 - 1
    s = np.clip((t_query - t_src[i0]) / (t_src[i1] - t_src[i0]), 0.0, 1.0)
    A, B = T_src[i0], T_src[i1]
    extra = (1,) * (T_src.ndim - 3)
    s_b = s.reshape(s.shape + extra)
    t = (1 - s_b[..., None]) * A[..., :3, 3] + s_b[..., None] * B[..., :3, 3]
    q = quat_slerp(matrix_to_quat_wxyz(A[..., :3, :3]), matrix_to_quat_wxyz(B[..., :3, :3]), s_b)
    return se3(quat_wxyz_to_matrix(q), t), ok


def average_rotations(R: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Weighted mean rotation (3, 3) of rotations (N, 3, 3) (Markley's quaternion eigen-average).

    Sign-invariant (q and -q are the same rotation), unlike averaging matrix entries.
    """
    q = matrix_to_quat_wxyz(np.asarray(R, dtype=float).reshape(-1, 3, 3))
    w = np.ones(len(q)) if weights is None else np.asarray(weights, dtype=float).reshape(-1)
    if len(w) != len(q) or np.any(w < 0) or w.sum() <= 0:
        raise ValueError("weights must be (N,) non-negative with a positive sum")
    M = (q * w[:, None]).T @ q
    _, vecs = np.linalg.eigh(M)
    return quat_wxyz_to_matrix(vecs[:, -1])


def flip_gate(T_x_g: np.ndarray) -> np.ndarray:
    """The same physical gate turned 180 deg about its own z axis: ``T_x_g @ GATE_FLIP`` (..., 4, 4)."""
    return np.asarray(T_x_g, dtype=float) @ GATE_FLIP


def canonical_gate_pose(T_x_g: np.ndarray, reference_dir: np.ndarray = (1.0, 0.0, 0.0)) -> np.ndarray:
    """Representative of each gate pose (..., 4, 4) modulo the 180 deg flip about the gate's z.

    The representative's x axis (gate normal) has a non-negative component along
    ``reference_dir`` (3,) in frame x, e.g. the direction of travel through the gate.
    """
    T = np.asarray(T_x_g, dtype=float)
    ref = np.asarray(reference_dir, dtype=float)
    flip = np.einsum("...i,...i->...", T[..., :3, 0], np.broadcast_to(ref, T[..., :3, 0].shape)) < 0
    return np.where(flip[..., None, None], T @ GATE_FLIP, T)


def upright_gate(T_x_g: np.ndarray, up: np.ndarray = (0.0, 0.0, 1.0)) -> np.ndarray:
    """The gate pose (..., 4, 4) turned by the multiple of 90 deg about its own x axis (the
    normal) whose z axis points closest to ``up`` (3,) in frame x (the world's up).

    A square opening is symmetric under those turns, so PnP on corners named as they look
    in a rolled image (:func:`gatepose.labelling.projection.image_corner_order`) returns
    the gate turned by one of them; gates stand upright. Origin and normal are unchanged.
    """
    T = np.asarray(T_x_g, dtype=float)
    u = np.asarray(up, dtype=float)
    # z axis of T @ Rx(k 90 deg) for k = 0..3: z, -y, -z, y
    cand = np.stack([T[..., :3, 2], -T[..., :3, 1], -T[..., :3, 2], T[..., :3, 1]], axis=-2)  # (..., 4, 3)
    k = np.argmax(cand @ u, axis=-1)
    out = T.copy()
    y, z = T[..., :3, 1], T[..., :3, 2]
    new_y = np.stack([y, z, -y, -z], axis=-2)  # y axis after the turn
    new_z = np.stack([z, -y, -z, y], axis=-2)
    out[..., :3, 1] = np.take_along_axis(new_y, k[..., None, None], axis=-2)[..., 0, :]
    out[..., :3, 2] = np.take_along_axis(new_z, k[..., None, None], axis=-2)[..., 0, :]
    return out


def gate_pose_distance(T_a: np.ndarray, T_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Translation (m) and rotation (rad) distance between gate poses (..., 4, 4) modulo the flip.

    Returns ``(dt (...,), dr (...,))``; ``dr`` is the smaller of the angle to ``T_b`` and to
    ``flip_gate(T_b)``. The origin (centre of the opening) is unchanged by the flip.
    """
    T_a = np.asarray(T_a, dtype=float)
    T_b = np.asarray(T_b, dtype=float)
    dt = np.linalg.norm(T_a[..., :3, 3] - T_b[..., :3, 3], axis=-1)
    rel = np.swapaxes(T_a[..., :3, :3], -1, -2) @ T_b[..., :3, :3]
    dr = np.minimum(rotation_angle(rel), rotation_angle(rel @ GATE_FLIP[:3, :3]))
    return dt, dr
