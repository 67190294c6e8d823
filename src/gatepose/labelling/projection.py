"""Projection labels: MoCap gate poses -> YOLO-pose corner labels per frame, vectorised.

For frame n, ``T_c_w = inv(T_w_b[n] @ T_b_c)``; each gate's inner corners (static
``T_w_g`` from :func:`gatepose.dataset.tii.gate_poses`) are projected with
:meth:`Camera.project` for all frames at once. Visibility per corner:

- 0: behind the camera, beyond the distortion polynomial's monotonic radius, or outside
  the image (``Camera.project``'s ``valid``); coordinates are then 0;
- 1: a nearer solid lies on the ray to the corner (another gate's frame, stand or base,
  or the gate's own frame at a grazing angle: :mod:`gatepose.labelling.occlusion`);
- 2: otherwise.

Corner order is as seen in the image (:func:`image_corner_order`): when the camera is
behind the gate (on its +x side) the label's tl, tr, br, bl are the gate's tr, tl, bl, br
(``flip_idx`` 1, 0, 3, 2); when the gate appears turned by more than 45 deg in the image
(a banked drone), the names turn with it, so the corner that looks top-left is tl.
The box covers the outer frame: its outer edges are sampled, projected, clipped to the
image. A gate is kept when at least ``min_corners_in_image`` corners are in the image.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from gatepose import geometry as geo
from gatepose.camera import Camera
from gatepose.containers import Flight, GateLabel
from gatepose.errors import ConfigError
from gatepose.gate import FLIP_LR, GateModel
from gatepose.labelling.occlusion import corners_occluded

__all__ = ["project_labels", "project_flight", "ProjectionConfig", "ProjectedFlight",
           "BEHIND_PERM", "CORNER_ORDERS", "image_corner_order", "frame_poses"]

log = logging.getLogger(__name__)

#: Gate-frame corner index of each image corner (tl, tr, br, bl) for a gate seen from behind.
BEHIND_PERM = np.array(FLIP_LR)
#: ``"image"``: names turn with the gate's roll in the image (default, learnable from the
#: gate's look); ``"upright"``: names follow the gate's own up (only the behind swap).
CORNER_ORDERS = ("image", "upright")
# Image directions (x right, y down) of tl, tr, br, bl for an unturned gate.
_TARGET_DIRS = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
_CYCLES = (np.arange(4)[None, :] + np.arange(4)[:, None]) % 4  # (shift, k) -> (k + shift) % 4


def image_corner_order(T_c_g: np.ndarray, corner_order: str = "image") -> np.ndarray:
    """Gate-frame corner index of each image corner tl, tr, br, bl: (..., 4) int.

    Args:
        T_c_g: (..., 4, 4) gate poses in the camera frame (OpenCV camera: x right, y
            down, z forward; gate x is its normal, z its up; frames.md).
        corner_order: ``"image"`` or ``"upright"`` (:data:`CORNER_ORDERS`).

    A square opening looks the same turned by 90 deg, so a network can only learn names
    it can see. Seen from behind (camera on the gate's +x side) left and right swap
    (:data:`BEHIND_PERM`); with ``"image"`` the cyclic shift is then chosen whose corners
    point (from the gate's centre, linearised projection) closest to the image's
    top-left, top-right, bottom-right and bottom-left: a gate turned by up to 45 deg keeps
    its own names, one turned by 80 deg (a drone banked in a turn) is named as it looks.
    PnP on such corners returns the gate turned by a multiple of 90 deg about its normal;
    :func:`gatepose.geometry.upright_gate` undoes that with the world's up.
    """
    if corner_order not in CORNER_ORDERS:
        raise ConfigError(f"corner_order must be one of {CORNER_ORDERS}, got {corner_order!r}")
    T = np.asarray(T_c_g, dtype=float)
    R, t = T[..., :3, :3], T[..., :3, 3]
    behind = -np.einsum("...i,...i->...", R[..., :, 0], t) > 0  # camera centre's gate x
    base = np.where(behind[..., None], BEHIND_PERM, np.arange(4))
    if corner_order == "upright":
        return base
    unit = np.array([[0.0, 1, 1], [0, -1, 1], [0, -1, -1], [0, 1, -1]])  # tl tr br bl, gate frame
    d = np.einsum("...ij,kj->...ki", R, unit)  # (..., 4, 3) camera frame
    z = t[..., 2:3]
    ok = z > 1e-6
    # d(x/z) along d at the centre, up to the positive factor 1/z
    dirs = np.where(ok[..., None], d[..., :2] - t[..., None, :2] / np.where(ok, z, 1.0)[..., None] * d[..., 2:3],
                    d[..., :2])
    dirs = np.take_along_axis(dirs, base[..., None], axis=-2)
    perm = base[..., _CYCLES]  # (..., shift, 4)
    score = np.einsum("...ski,ki->...s", dirs[..., _CYCLES, :], _TARGET_DIRS)
    best = np.argmax(score, axis=-1)
    return np.take_along_axis(perm, best[..., None, None], axis=-2)[..., 0, :]


@dataclass(frozen=True, eq=False)
class ProjectedFlight:
    """Arrays of a projected flight (F frames, G gates; frames not ok hold zeros).

    ``labels``: per frame the kept GateLabels (empty for frames not ok); ``frame_ok``
    (F,) True where the drone pose was valid (and, with a time offset, interpolated);
    ``corners_px`` (F, G, 4, 2) and ``visibility`` (F, G, 4) in image order; ``kept``
    (F, G); ``behind`` (F, G) camera on the gate's back side; ``box_xyxy`` (F, G, 4);
    ``corner_perm`` (F, G, 4) the gate-frame corner index of each image corner.
    """

    labels: list
    frame_ok: np.ndarray
    corners_px: np.ndarray
    visibility: np.ndarray
    kept: np.ndarray
    behind: np.ndarray
    box_xyxy: np.ndarray
    gate_ids: np.ndarray
    corner_perm: np.ndarray | None = None


def frame_poses(flight: Flight, time_offset_s: float = 0.0, smoothing_ms: float = 0.0,
                smoothing_order: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Drone poses at the frames' times shifted by ``time_offset_s``: ``(T_w_b (N, 4, 4), ok (N,))``.

    Frame n uses the MoCap pose at ``t_n + time_offset_s`` (s), linear + SLERP
    interpolated between valid rows; ``ok`` is False for invalid rows, outside the
    valid rows' time range and inside a gap of valid rows longer than 3 nominal
    periods. With a zero offset the rows are used as they are. With ``smoothing_ms`` > 0
    the valid rows are first smoothed in time (:func:`gatepose.pose_smoothing.smooth_poses`:
    a local polynomial of degree ``smoothing_order`` over a window of that many ms).
    """
    ok = flight.valid.copy()
    # relative to the first row: epoch µs as float seconds would lose sub-µs precision
    t = (flight.timestamps_us - flight.timestamps_us[0]).astype(float) / 1e6 if len(flight) else np.zeros(0)
    rows = flight.T_w_b
    if smoothing_ms > 0 and len(flight):
        from gatepose.pose_smoothing import smooth_poses

        rows = smooth_poses(t, rows, flight.valid, smoothing_ms / 1000.0, smoothing_order)
    if time_offset_s == 0.0 or len(flight) == 0:
        return np.array(rows), ok
    keep = flight.valid.copy()
    # interpolation needs strictly increasing sample times: drop repeated stamps
    idx = np.flatnonzero(keep)
    if len(idx) == 0:
        return np.array(flight.T_w_b), ok
    ts = t[idx]
    inc = np.concatenate([[True], np.diff(ts) > 0])
    while not np.all(inc):
        idx = idx[inc]
        ts = t[idx]
        inc = np.concatenate([[True], np.diff(ts) > 0])
    q = t + time_offset_s
    for edge in (ts[0], ts[-1]):  # within 1 µs of the first/last row counts as on it (float rounding)
        q = np.where(np.abs(q - edge) < 1e-6, edge, q)
    T, in_range = geo.interpolate_poses(q, ts, rows[idx])
    if len(ts) >= 2:
        # no interpolation across a MoCap gap longer than 3 nominal periods
        gap = 3.0 * float(np.median(np.diff(ts)))
        i1 = np.clip(np.searchsorted(ts, q, side="left"), 1, len(ts) - 1)
        exact = np.isclose(ts[i1], q, rtol=0, atol=1e-9) | np.isclose(ts[i1 - 1], q, rtol=0, atol=1e-9)
        in_range &= exact | (ts[i1] - ts[i1 - 1] <= gap)
    return T, ok & in_range


def _outline_samples(gate_model: GateModel, per_edge: int) -> np.ndarray:
    """Closed outlines (4, 4 * per_edge, 3) in the gate frame: outer front, outer back, inner front, inner back."""
    s = np.linspace(0.0, 1.0, per_edge, endpoint=False)
    d = gate_model.depth / 2
    rings = []
    for c in (gate_model.outer_corners(), gate_model.inner_corners()):
        pts = np.concatenate([c[k] + s[:, None] * (c[(k + 1) % 4] - c[k]) for k in range(4)])
        rings += [pts + [-d, 0, 0], pts + [d, 0, 0]]
    return np.stack(rings)


@dataclass(frozen=True)
class ProjectionConfig:
    """How :func:`project_flight` labels a flight (YAML-loadable with ``load_config``).

    Attributes:
        gate_model: gate sizes and solids.
        time_offset_s: label frame n with the MoCap pose at ``t_n + time_offset_s``.
        gate_source: ``"rigid-body"`` or ``"markers"`` (:func:`gate_poses`).
        min_corners_in_image: keep a gate with at least this many corners (v > 0).
        self_occlusion_m: see :func:`corners_occluded` (None: frame depth).
        box_samples_per_edge: outer-edge samples per side for the box.
        corner_order: ``"image"`` (default) or ``"upright"``: :func:`image_corner_order`.
        mocap_smoothing_ms: smooth the MoCap's body poses in time over a window of this
            many ms before projecting (0: the rows as they are): the MoCap's per-sample
            noise (0.2 deg of attitude in the simulator, ~1 px at 4 m) averages out while
            the flight's motion passes (:mod:`gatepose.pose_smoothing`). The default 90 ms
            (11 rows at 120 Hz) was chosen on simulated flights, where it lowered the
            labels' distance to the image truth on every flight (docs/calibration.md).
        mocap_smoothing_order: degree of the local polynomial (2: a constant acceleration
            passes unchanged; 3 gives the same centre values as 2).
    """

    gate_model: GateModel = field(default_factory=GateModel)
    time_offset_s: float = 0.0
    gate_source: str = "rigid-body"
    min_corners_in_image: int = 1
    self_occlusion_m: float | None = None
    box_samples_per_edge: int = 12
    corner_order: str = "image"
    mocap_smoothing_ms: float = 90.0
    mocap_smoothing_order: int = 2

    def __post_init__(self) -> None:
        if not (np.isfinite(self.mocap_smoothing_ms) and 0 <= self.mocap_smoothing_ms <= 1000):
            raise ConfigError(f"mocap_smoothing_ms must be in [0, 1000] ms, got {self.mocap_smoothing_ms}")
        if self.mocap_smoothing_order not in (0, 1, 2, 3, 4):
            raise ConfigError(f"mocap_smoothing_order must be 0..4, got {self.mocap_smoothing_order}")


def project_flight(flight: Flight, camera: Camera, T_b_c: np.ndarray, config: ProjectionConfig | None = None, *,
                   T_w_g: np.ndarray | None = None) -> ProjectedFlight:
    """Project every gate into every frame (vectorised over frames and gates).

    Args:
        flight: the flight (N rows).
        camera: intrinsics and image size.
        T_b_c: (4, 4) camera pose in the body frame.
        config: the projection settings (default ``ProjectionConfig()``).
        T_w_g: (G, 4, 4) gate poses overriding ``config.gate_source``.

    Returns:
        :class:`ProjectedFlight`.
    """
    from gatepose.dataset.tii import gate_poses

    cfg = config if config is not None else ProjectionConfig()
    gm, time_offset_s, gate_source = cfg.gate_model, cfg.time_offset_s, cfg.gate_source
    min_corners_in_image, self_occlusion_m, corner_order = cfg.min_corners_in_image, cfg.self_occlusion_m, cfg.corner_order
    box_samples_per_edge = cfg.box_samples_per_edge
    if corner_order not in CORNER_ORDERS:
        raise ConfigError(f"corner_order must be one of {CORNER_ORDERS}, got {corner_order!r}")
    if min_corners_in_image < 1 or min_corners_in_image > 4:
        raise ConfigError(f"min_corners_in_image must be 1..4, got {min_corners_in_image}")
    if not np.isfinite(time_offset_s):
        raise ConfigError(f"time offset must be finite, got {time_offset_s}")
    T_b_c = np.asarray(T_b_c, dtype=float)
    if T_b_c.shape != (4, 4) or not np.all(np.isfinite(T_b_c)):
        raise ConfigError(f"T_b_c must be a finite 4x4 transform, got shape {T_b_c.shape}")
    n = len(flight)
    gates = np.asarray(gate_poses(flight, gate_source) if T_w_g is None else T_w_g, dtype=float).reshape(-1, 4, 4)
    g_all = len(gates)
    gate_ok = np.all(np.isfinite(gates.reshape(g_all, -1)), axis=1)
    T_w_b, frame_ok = frame_poses(flight, time_offset_s, cfg.mocap_smoothing_ms, cfg.mocap_smoothing_order)
    corners_px = np.zeros((n, g_all, 4, 2))
    vis = np.zeros((n, g_all, 4), dtype=int)
    kept = np.zeros((n, g_all), dtype=bool)
    behind = np.zeros((n, g_all), dtype=bool)
    boxes = np.zeros((n, g_all, 4))
    corner_perm = np.broadcast_to(np.arange(4), (n, g_all, 4)).copy()
    fi = np.flatnonzero(frame_ok)
    gi = np.flatnonzero(gate_ok)
    F, G = len(fi), len(gi)
    if F and G:
        Tg = gates[gi]
        inner_g = gm.inner_corners()  # (4, 3)
        corners_w = np.einsum("gij,kj->gki", Tg[:, :3, :3], inner_g) + Tg[:, None, :3, 3]  # (G, 4, 3)
        T_g_w = geo.invert(Tg)
        samples = _outline_samples(gm, box_samples_per_edge).reshape(-1, 3)  # (4 M, 3)
        samp_w = np.einsum("gij,sj->gsi", Tg[:, :3, :3], samples) + Tg[:, None, :3, 3]  # (G, 4 M, 3)
        for c0 in range(0, F, _CHUNK):  # bounded memory on long flights
            fb = fi[c0:c0 + _CHUNK]
            pix, v, keep, beh, bx, perm = _project_block(T_w_b[fb], T_b_c, camera, gm, (Tg, T_g_w, corners_w, samp_w),
                                                   (min_corners_in_image, self_occlusion_m, corner_order))
            corners_px[np.ix_(fb, gi)] = pix
            vis[np.ix_(fb, gi)] = v
            kept[np.ix_(fb, gi)] = keep
            behind[np.ix_(fb, gi)] = beh
            corner_perm[np.ix_(fb, gi)] = perm
            boxes[np.ix_(fb, gi)] = np.nan_to_num(bx)
    labels: list[list[GateLabel]] = [[] for _ in range(n)]
    gate_ids = np.asarray(flight.gate_ids, dtype=int)
    for f, g in zip(*np.nonzero(kept)):
        x1, y1, x2, y2 = boxes[f, g]
        labels[f].append(GateLabel(box_xywh=[(x1 + x2) / 2, (y1 + y2) / 2, x2 - x1, y2 - y1],
                                   corners_px=corners_px[f, g], visibility=vis[f, g],
                                   gate_id=int(gate_ids[g]) if g < len(gate_ids) else int(g)))
    return ProjectedFlight(labels=labels, frame_ok=frame_ok, corners_px=corners_px, visibility=vis, kept=kept,
                           behind=behind, box_xyxy=boxes, gate_ids=gate_ids, corner_perm=corner_perm)


_CHUNK = 4096  # frames per block


def _project_block(T_w_b, T_b_c, camera, gm, gates: tuple, rules: tuple):
    """Projection of all gates in frames ``T_w_b`` (F, 4, 4): see :func:`project_flight`.
    ``gates``: ``(Tg (G, 4, 4), T_g_w, corners_w (G, 4, 3), samp_w (G, S, 3))`` in the world;
    ``rules``: ``(min_corners_in_image, self_occlusion_m, corner_order)``.

    Returns ``pix (F, G, 4, 2), v (F, G, 4), keep (F, G), behind (F, G), box_xyxy (F, G, 4),
    perm (F, G, 4)`` (image order).
    """
    Tg, T_g_w, corners_w, samp_w = gates
    min_corners_in_image, self_occlusion_m, corner_order = rules
    F, G = len(T_w_b), len(Tg)
    T_w_c = T_w_b @ T_b_c
    T_c_w = geo.invert(T_w_c)
    cam_w = T_w_c[:, :3, 3]  # (F, 3)
    pc = np.einsum("fij,gkj->fgki", T_c_w[:, :3, :3], corners_w) + T_c_w[:, None, None, :3, 3]
    pix, valid = camera.project(pc.reshape(-1, 3))
    pix = pix.reshape(F, G, 4, 2)
    valid = valid.reshape(F, G, 4)
    # camera centre in each gate frame: x > 0 means seen from behind
    cam_g_x = np.einsum("gj,fj->fg", T_g_w[:, 0, :3], cam_w) + T_g_w[None, :, 0, 3]
    beh = cam_g_x > 0
    # 3D occlusion for corners in the image
    ff, gg, kk = np.nonzero(valid)
    occ = corners_occluded(cam_w[ff], corners_w[gg, kk], gg, Tg, gm, self_occlusion_m)
    v = np.zeros((F, G, 4), dtype=int)
    v[ff, gg, kk] = np.where(occ, 1, 2)
    pix = np.where(valid[..., None], pix, 0.0)
    # image order: seen from behind left and right swap; names turn with the gate's roll
    perm = image_corner_order(T_c_w[:, None] @ Tg[None], corner_order)  # (F, G, 4)
    pix = np.take_along_axis(pix, perm[..., None], axis=2)
    v = np.take_along_axis(v, perm, axis=2)
    keep = np.sum(v > 0, axis=2) >= min_corners_in_image
    # box: outer frame edges, projected where modelled, clipped to the image (kept gates only)
    bx = np.full((F, G, 4), np.nan)
    kf, kg = np.nonzero(keep)
    if len(kf):
        R, t = T_c_w[kf, :3, :3], T_c_w[kf, :3, 3]
        sc = np.einsum("kij,ksj->ksi", R, samp_w[kg]) + t[:, None, :]
        rings_c = sc.reshape(len(kf), 4, -1, 3)  # outer front/back, inner front/back; camera frame
        cpix = np.where(v[kf, kg][..., None] > 0, pix[kf, kg], np.nan)
        bx[kf, kg] = _visible_extent(camera, rings_c, cpix)
    keep &= np.all(np.isfinite(bx), axis=2)
    return pix, v, keep, beh, bx, perm


_Z_NEAR = 1e-3  # m: outline edges are cut at this depth before projecting


def _visible_extent(camera: Camera, rings_c: np.ndarray, extra_px: np.ndarray) -> np.ndarray:
    """Box (K, 4) x1 y1 x2 y2 of a gate's frame in the image, from its outlines.

    ``rings_c`` (K, 4, M, 3): closed outlines in the camera frame (outer front, outer
    back, inner front, inner back). Each outline edge is cut at the near plane (the part
    behind the camera is dropped), its ends are projected (:func:`_box_pixels`) and the
    2D segment is clipped to ``[0, W] x [0, H]`` (Liang-Barsky). An image corner counts
    when it lies on the frame (inside an outer outline, outside that face's inner one;
    crossing number, a cut outline closed along the near plane), so a frame that
    surrounds the view reaches the image's corners while a view through the opening
    does not. ``extra_px`` (K, E, 2): more points in the image (NaN = none), e.g. the
    visible inner corners.
    """
    W, H = camera.width, camera.height
    K, R, M, _ = rings_c.shape
    outer = rings_c[:, :2]
    z0 = outer[..., 2]
    in0 = z0 > _Z_NEAR
    V = np.where(in0[..., None], _box_pixels(camera, outer.reshape(-1, 3)).reshape(K, 2, M, 2), np.nan)
    extra = extra_px.reshape(K, -1, 2)
    # fast path: the whole outer outline in front of the camera and inside the image
    inside_img = (V[..., 0] >= 0) & (V[..., 0] <= W) & (V[..., 1] >= 0) & (V[..., 1] <= H)
    simple = np.all(inside_img, axis=(1, 2))
    box = np.full((K, 4), np.nan)
    if np.any(simple):
        pts = np.concatenate([V[simple].reshape(int(simple.sum()), -1, 2), extra[simple]], axis=1)
        with np.errstate(all="ignore"), _quiet_nan():
            box[simple] = np.concatenate([np.nanmin(pts, axis=1), np.nanmax(pts, axis=1)], axis=1)
    if np.all(simple):
        return box
    hard = ~simple
    rc = rings_c[hard]
    inner = rc[:, 2:]  # the outer outlines are projected already
    Vin = np.where((inner[..., 2] > _Z_NEAR)[..., None],
                   _box_pixels(camera, inner.reshape(-1, 3)).reshape(inner.shape[:-1] + (2,)), np.nan)
    Vall = np.concatenate([V[hard], Vin], axis=1)
    box[hard] = _clipped_extent(camera, rc, Vall, extra[hard])
    return box


def _clipped_extent(camera: Camera, rings_c: np.ndarray, V: np.ndarray, extra: np.ndarray) -> np.ndarray:
    """:func:`_visible_extent` for outlines that leave the image or cross the near plane."""
    W, H = camera.width, camera.height
    K, R, M, _ = rings_c.shape
    P0 = rings_c
    P1 = np.roll(rings_c, -1, axis=2)
    z0, z1 = P0[..., 2], P1[..., 2]
    in0, in1 = z0 > _Z_NEAR, z1 > _Z_NEAR
    edge_ok = in0 | in1
    A = V.copy()
    B = np.roll(V, -1, axis=2)
    cut = in0 != in1
    if np.any(cut):
        t = (_Z_NEAR - z0[cut]) / (z1[cut] - z0[cut])
        cp = _box_pixels(camera, P0[cut] + t[:, None] * (P1[cut] - P0[cut]))
        A[cut & ~in0] = cp[~in0[cut]]
        B[cut & ~in1] = cp[~in1[cut]]
    edge_ok &= np.all(np.isfinite(A), axis=-1) & np.all(np.isfinite(B), axis=-1)
    # 2D clip of each segment A -> B to the image (Liang-Barsky)
    d = B - A
    t0 = np.zeros((K, R, M))
    t1 = np.ones((K, R, M))
    ok = edge_ok.copy()
    with np.errstate(divide="ignore", invalid="ignore"):
        for p, q in ((-d[..., 0], A[..., 0]), (d[..., 0], W - A[..., 0]),
                     (-d[..., 1], A[..., 1]), (d[..., 1], H - A[..., 1])):
            r = q / p
            ok &= ~((p == 0) & (q < 0))
            t0 = np.where(p < 0, np.maximum(t0, r), t0)
            t1 = np.where(p > 0, np.minimum(t1, r), t1)
    ok &= t0 <= t1
    CA = np.where(ok[..., None], A + t0[..., None] * d, np.nan)
    CB = np.where(ok[..., None], A + t1[..., None] * d, np.nan)
    # closed 2D outline: the edges A -> B plus, after each kept edge, a link to the next kept edge
    idx = np.arange(2 * M)
    valid2 = np.concatenate([edge_ok, edge_ok], axis=-1)
    nxt = np.where(valid2, idx, 4 * M)
    nxt = np.minimum.accumulate(nxt[..., ::-1], axis=-1)[..., ::-1]  # next kept index at or after j
    nxt_of = nxt[..., 1:M + 1] % (2 * M) % M  # next kept edge strictly after k (cyclic)
    A_next = np.take_along_axis(A, nxt_of[..., None], axis=2)
    LA = np.where(edge_ok[..., None], B, np.nan)
    LB = np.where(edge_ok[..., None], A_next, np.nan)
    ex0 = np.concatenate([A, LA], axis=2)
    ex1 = np.concatenate([B, LB], axis=2)
    e_ok = np.concatenate([edge_ok, edge_ok], axis=2)
    x0, y0, x1, y1 = ex0[..., 0], ex0[..., 1], ex1[..., 0], ex1[..., 1]
    corners = np.array([[0.0, 0.0], [W, 0.0], [W, H], [0.0, H]])
    inside = []
    for cx, cy in corners:
        with np.errstate(divide="ignore", invalid="ignore"):
            cross = e_ok & ((y0 > cy) != (y1 > cy)) & (cx < x0 + (cy - y0) * (x1 - x0) / (y1 - y0))
        odd = np.sum(cross, axis=-1) % 2 == 1  # (K, R): inside ring r
        on_frame = odd[:, :2] & ~odd[:, 2:4] if R == 4 else odd  # outer face f minus its opening
        inside.append(np.any(on_frame, axis=1))  # (K,)
    inside = np.stack(inside, axis=-1)  # (K, 4)
    cin = np.where(inside[..., None], corners[None], np.nan)
    pts = np.concatenate([CA.reshape(K, -1, 2), CB.reshape(K, -1, 2), cin, extra], axis=1)
    with np.errstate(all="ignore"), _quiet_nan():
        box = np.concatenate([np.nanmin(pts, axis=1), np.nanmax(pts, axis=1)], axis=1)
    box[:, [0, 2]] = np.clip(box[:, [0, 2]], 0.0, W)
    box[:, [1, 3]] = np.clip(box[:, [1, 3]], 0.0, H)
    return box


def _box_pixels(camera: Camera, points_c: np.ndarray) -> np.ndarray:
    """Pixels (N, 2) of outer-frame samples (N, 3) in the camera frame, for the box only.

    Inside the lens model: ``Camera.project``. In front of the camera but beyond the
    monotonic radius, the lens still sees the point, further out than the model's
    largest radius ``rd_max``: it is placed on the linear radial continuation
    ``rd = rd_max * r / r_max`` (the same continuation the renderer draws with), which
    then is clipped to the image. Behind the camera: NaN.
    """
    pix, _ = camera.project(points_c, require_in_image=False)
    if not np.isfinite(camera.r2_max):
        return pix
    P = np.asarray(points_c, dtype=float)
    beyond = np.isnan(pix[:, 0]) & (P[:, 2] > 1e-6) & np.all(np.isfinite(P), axis=1)
    if np.any(beyond):
        k1, k2, _, _, k3 = camera.dist
        rm = np.sqrt(camera.r2_max) * 0.999
        rd_max = rm * (1 + k1 * rm ** 2 + k2 * rm ** 4 + k3 * rm ** 6)
        xy = P[beyond, :2] / P[beyond, 2:3] * (rd_max / rm)
        K = camera.K
        pix[beyond] = np.stack([K[0, 0] * xy[:, 0] + K[0, 1] * xy[:, 1] + K[0, 2], K[1, 1] * xy[:, 1] + K[1, 2]], 1)
    return pix


class _quiet_nan:
    """Silence numpy's "All-NaN slice" RuntimeWarning (a gate with no modelled sample)."""

    def __enter__(self):
        import warnings

        self._w = warnings.catch_warnings()
        self._w.__enter__()
        warnings.simplefilter("ignore", RuntimeWarning)

    def __exit__(self, *exc):
        return self._w.__exit__(*exc)


def project_labels(flight: Flight, camera: Camera, T_b_c: np.ndarray,
                   config: ProjectionConfig | None = None) -> list[list[GateLabel]]:
    """Labels per frame (N lists of :class:`GateLabel`, pixels, image corner order).

    Frames whose drone pose is invalid (MoCap dropout) get an empty list: use
    :func:`project_flight` (``frame_ok``) to tell them from frames with no gate in view.
    Arguments as :func:`project_flight`.
    """
    return project_flight(flight, camera, T_b_c, config).labels
