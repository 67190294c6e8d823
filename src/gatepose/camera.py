"""Pinhole camera with OpenCV's plumb-bob distortion (k1 k2 p1 p2 k3) and validity checks.

Pixel convention: OpenCV's, pixel centres at integer coordinates; the image spans
``[0, width) x [0, height)`` for the "inside the image" test (so normalised label
coordinates ``x / width`` lie in [0, 1]).

Points are in the camera frame ``c`` (OpenCV RDF: x right, y down, z forward).
This module is pure numpy and depends on no other part of gatepose.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

__all__ = ["Camera", "CameraError", "PRESETS"]

#: Built-in calibrations of the TII dataset (package data, CC BY 4.0 TII Racing).
PRESETS = {
    "tii-ellipse-lemniscate": "calib_ap-ellipse-lemniscate.json",
    "tii-trackRATM-autonomous": "calib_a-trackRATM.json",
    "tii-trackRATM-piloted": "calib_p-trackRATM.json",
}

_Z_MIN = 1e-6  # a point must be this far in front of the optical centre (m)


class CameraError(ValueError):
    """A calibration file or camera parameter is malformed."""


def _critical_r2(dist: np.ndarray) -> float:
    """Largest undistorted r^2 where the radial polynomial's r_d(r) still increases.

    ``d r_d / d r = 1 + 3 k1 u + 5 k2 u^2 + 7 k3 u^3`` with ``u = r^2``: the first positive
    root bounds the model; beyond it OpenCV's projection folds back.
    """
    k1, k2, _, _, k3 = dist
    roots = np.roots([7 * k3, 5 * k2, 3 * k1, 1.0]) if k3 != 0 else np.roots([5 * k2, 3 * k1, 1.0])
    real = [r.real for r in np.atleast_1d(roots) if abs(r.imag) < 1e-12 and r.real > 0]
    return float(min(real)) if real else float("inf")


#: up to this many points :meth:`Camera.undistort_points` iterates on Python floats (the
#: same operations in the same order, so bit for bit the numpy loop's result): numpy pays
#: ~1-2 us per operation on a few points, dozens per Newton step
_SCALAR_MAX_POINTS = 32


def _newton_undistort_scalar(xd: list, yd: list, dist: tuple, iterations: int, group: int) -> list:
    """[(x, y), ...] of :meth:`Camera.undistort_points`' Newton loop on Python floats: normalised
    distorted ``xd``, ``yd`` (lists), ``dist`` = (k1, k2, p1, p2, k3); every ``group`` points
    stop together when all their steps are below 1e-12 (NaN counts as below). Each product
    below is one the array code computes (``2 * p1 * x`` is ``(2 * p1) * x`` there too), only
    computed once."""
    k1, k2, p1, p2, k3 = dist
    p1_2, p2_2, p1_6, p2_6, k2_2, k3_3 = 2 * p1, 2 * p2, p1 * 6, p2 * 6, 2 * k2, 3 * k3
    out = []
    for s in range(0, len(xd), group):
        gx, gy = xd[s:s + group], yd[s:s + group]
        X, Y = list(gx), list(gy)
        for _ in range(iterations):
            big = False
            for i in range(len(X)):
                x, y = X[i], Y[i]
                r2 = x * x + y * y
                radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
                dradial = k1 + r2 * (k2_2 + k3_3 * r2)
                xr2, yr2, p1x, p2x = x * dradial * 2, y * dradial * 2, p1_2 * x, p2_2 * x
                p2y = p2_2 * y
                fx = x * radial + p1x * y + p2 * (r2 + 2 * x * x) - gx[i]
                fy = y * radial + p1 * (r2 + 2 * y * y) + p2x * y - gy[i]
                j00 = radial + xr2 * x + p1_2 * y + p2_6 * x
                j01 = xr2 * y + p1x + p2y
                j10 = yr2 * x + p1x + p2y
                j11 = radial + yr2 * y + p1_6 * y + p2x
                det = j00 * j11 - j01 * j10
                if abs(det) < 1e-12:
                    det = 1e-12
                dx = (j11 * fx - j01 * fy) / det
                dy = (-j10 * fx + j00 * fy) / det
                X[i], Y[i] = x - dx, y - dy
                if abs(dx) + abs(dy) >= 1e-12:
                    big = True
            if not big:
                break
        out.extend(zip(X, Y))
    return out


@dataclass(frozen=True)
class Camera:
    """Intrinsics ``K`` (3, 3), distortion ``dist`` (5,) = (k1, k2, p1, p2, k3), image size.

    Build with :meth:`from_file`, :meth:`preset` or directly; shapes are checked here.
    """

    K: np.ndarray
    dist: np.ndarray
    width: int = 640
    height: int = 480
    name: str = ""
    r2_max: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        K = np.asarray(self.K, dtype=float)
        dist = np.asarray(self.dist, dtype=float).reshape(-1)
        if K.shape != (3, 3):
            raise CameraError(f"K must be 3x3, got shape {K.shape}")
        if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise CameraError("K must be finite with positive focal lengths")
        if dist.size not in (4, 5):
            raise CameraError(f"dist must have 5 values (k1 k2 p1 p2 k3), got {dist.size}")
        if dist.size == 4:
            dist = np.append(dist, 0.0)
        if not np.all(np.isfinite(dist)):
            raise CameraError("dist must be finite")
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise CameraError("image size must be positive")
        K.setflags(write=False)
        dist.setflags(write=False)
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "dist", dist)
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))
        object.__setattr__(self, "r2_max", _critical_r2(dist))

    # ----------------------------------------------------------------- loading
    @classmethod
    def from_file(cls, path: str | Path, width: int = 640, height: int = 480) -> "Camera":
        """Load the dataset's calibration: JSON ``{"mtx": K, "dist": [[k1..k3]]}`` or an NPZ.

        NPZ files may name the arrays ``mtx``/``K``/``camera_matrix`` and ``dist``/``dist_coeffs``
        (optionally ``width``/``height``).
        """
        path = Path(path)
        if not path.exists():
            raise CameraError(f"{path}: calibration file not found")
        try:
            if path.suffix.lower() == ".npz":
                with np.load(path) as data:
                    keys = set(data.files)
                    kk = next((k for k in ("mtx", "K", "camera_matrix") if k in keys), None)
                    dk = next((k for k in ("dist", "dist_coeffs", "D") if k in keys), None)
                    if kk is None or dk is None:
                        raise CameraError(f"{path}: NPZ needs 'mtx' and 'dist' arrays, has {sorted(keys)}")
                    K, dist = data[kk], data[dk]
                    width = int(data["width"]) if "width" in keys else width
                    height = int(data["height"]) if "height" in keys else height
            else:
                with open(path, encoding="utf-8") as f:
                    data = json.load(f)
                for key in ("mtx", "dist"):
                    if key not in data:
                        raise CameraError(f"{path}: missing field '{key}'")
                K, dist = data["mtx"], data["dist"]
                width = int(data.get("width", width))
                height = int(data.get("height", height))
            return cls(np.asarray(K, float), np.asarray(dist, float), width, height, name=path.stem)
        except CameraError:
            raise
        except (ValueError, TypeError, KeyError, json.JSONDecodeError) as e:
            raise CameraError(f"{path}: cannot read calibration ({e})") from None

    @classmethod
    def preset(cls, name: str) -> "Camera":
        """One of the dataset's real calibrations: see :data:`PRESETS` for the names."""
        if name not in PRESETS:
            raise CameraError(f"unknown camera preset '{name}'; choose from {sorted(PRESETS)}")
        ref = resources.files("gatepose") / "data" / "calibration" / PRESETS[name]
        with resources.as_file(ref) as p:
            cam = cls.from_file(p)
        return cls(cam.K, cam.dist, cam.width, cam.height, name=name)

    @classmethod
    def pixel(cls, width: int, height: int) -> "Camera":
        """An ideal pinhole of the image size, no distortion (focal = width, centre in the
        middle): for images without a calibration. Refinement then works in pixel space
        (the edge fit does not depend on the focal without distortion); poses from it are
        not metric, so nothing runs PnP with it (``name`` is ``"pixel"``)."""
        w, h = int(width), int(height)
        K = np.array([[float(w), 0.0, (w - 1) / 2.0], [0.0, float(w), (h - 1) / 2.0], [0.0, 0.0, 1.0]])
        return cls(K, np.zeros(5), w, h, name="pixel")

    def to_dict(self) -> dict:
        """JSON-ready dict in the dataset's calibration layout plus the image size."""
        return {"mtx": self.K.tolist(), "dist": [self.dist.tolist()], "width": self.width,
                "height": self.height}

    def with_intrinsics(self, K: np.ndarray | None = None, dist: np.ndarray | None = None) -> "Camera":
        """A copy with other ``K`` (3, 3) and/or ``dist`` (5,)."""
        return Camera(self.K if K is None else K, self.dist if dist is None else dist,
                      self.width, self.height, self.name)

    # -------------------------------------------------------------- projection
    def distort_normalized(self, xy_n: np.ndarray) -> np.ndarray:
        """Pixels (N, 2) of normalised undistorted image coordinates (N, 2) = (x/z, y/z)."""
        xy = np.asarray(xy_n, dtype=float).reshape(-1, 2)
        k1, k2, p1, p2, k3 = self.dist
        x, y = xy[:, 0], xy[:, 1]
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        K = self.K
        u = K[0, 0] * xd + K[0, 1] * yd + K[0, 2]
        v = K[1, 1] * yd + K[1, 2]
        return np.stack([u, v], axis=1)

    def in_image(self, pixels: np.ndarray) -> np.ndarray:
        """(N,) mask of pixels (N, 2) inside ``[0, width) x [0, height)``."""
        p = np.asarray(pixels, dtype=float).reshape(-1, 2)
        return (p[:, 0] >= 0) & (p[:, 0] < self.width) & (p[:, 1] >= 0) & (p[:, 1] < self.height)

    def project(self, points_c: np.ndarray, require_in_image: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Project camera-frame points (N, 3) to pixels.

        Returns ``(pixels (N, 2), valid (N,))``. ``valid`` is True only for points in front
        of the camera, inside the radius where the distortion polynomial is monotonic and
        (unless ``require_in_image=False``) inside the image. Pixels equal
        ``cv2.projectPoints`` wherever they are in front and inside the radius; elsewhere
        they are NaN (never a folded-back pixel).
        """
        P = np.asarray(points_c, dtype=float).reshape(-1, 3)
        z = P[:, 2]
        front = z > _Z_MIN
        zs = np.where(front, z, 1.0)
        xy = P[:, :2] / zs[:, None]
        r2 = np.sum(xy * xy, axis=1)
        ok = front & (r2 < self.r2_max) & np.all(np.isfinite(P), axis=1)
        pix = self.distort_normalized(xy)
        pix[~ok] = np.nan
        if require_in_image:
            ok = ok & self.in_image(np.nan_to_num(pix, nan=-1.0))
        return pix, ok

    def undistort_points(self, pixels: np.ndarray, iterations: int = 20, group: int = 0) -> np.ndarray:
        """Normalised undistorted coordinates (N, 2) (x/z, y/z) of distorted pixels (N, 2).

        Starts from the distorted coordinates and runs Newton steps on the full model
        (exact to ~1e-12 inside the monotonic radius; OpenCV's fixed-point
        ``undistortPoints`` is only approximate on this wide lens). ``group`` > 0: the
        points are groups of that many (a gate's 4 corners) that stop iterating each on
        its own, so every group comes out bit for bit as if undistorted alone. Up to 32
        points (a frame's gates) iterate on Python floats, more as numpy arrays: the same
        operations in the same order, the same bits.
        """
        p = np.asarray(pixels, dtype=float).reshape(-1, 2)
        K = self.K
        yd = (p[:, 1] - K[1, 2]) / K[1, 1]
        xd = (p[:, 0] - K[0, 2] - K[0, 1] * yd) / K[0, 0]
        k1, k2, p1, p2, k3 = self.dist.tolist()
        g = int(group) if group and len(p) % int(group) == 0 else len(p) or 1
        if len(p) <= _SCALAR_MAX_POINTS:
            return np.array(_newton_undistort_scalar(xd.tolist(), yd.tolist(), (k1, k2, p1, p2, k3), iterations, g),
                            dtype=float).reshape(-1, 2)
        x, y = xd.copy(), yd.copy()
        live = np.ones(len(p), dtype=bool)  # per point: its group has not converged yet
        for _ in range(iterations):
            r2 = x * x + y * y
            radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
            dradial = k1 + r2 * (2 * k2 + 3 * k3 * r2)  # d radial / d r2
            fx = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) - xd
            fy = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y - yd
            j00 = radial + x * dradial * 2 * x + 2 * p1 * y + p2 * 6 * x
            j01 = x * dradial * 2 * y + 2 * p1 * x + p2 * 2 * y
            j10 = y * dradial * 2 * x + p1 * 2 * x + 2 * p2 * y
            j11 = radial + y * dradial * 2 * y + p1 * 6 * y + 2 * p2 * x
            det = j00 * j11 - j01 * j10
            det = np.where(np.abs(det) < 1e-12, 1e-12, det)
            dx = (j11 * fx - j01 * fy) / det
            dy = (-j10 * fx + j00 * fy) / det
            if len(p) == 0:
                break
            if g == len(p):
                x, y = x - dx, y - dy
                # 1e-12 in normalised coordinates is ~3e-10 px: converged
                if not np.nanmax(np.abs(dx) + np.abs(dy)) >= 1e-12:
                    break
                continue
            x, y = np.where(live, x - dx, x), np.where(live, y - dy, y)
            with np.errstate(invalid="ignore"):
                step = np.abs(dx) + np.abs(dy)
                # a group stops when all its points' steps are below 1e-12 (NaN counts as below)
                big = (step >= 1e-12).reshape(-1, g).any(axis=1)
            live &= np.repeat(big, g)
            if not live.any():
                break
        return np.stack([x, y], axis=1)

    def undistort(self, pixels: np.ndarray) -> np.ndarray:
        """Pixels (N, 2) of the same rays in the ideal pinhole camera ``K`` (no distortion)."""
        xy = self.undistort_points(pixels)
        K = self.K
        return np.stack([K[0, 0] * xy[:, 0] + K[0, 1] * xy[:, 1] + K[0, 2],
                         K[1, 1] * xy[:, 1] + K[1, 2]], axis=1)

    def rays(self, pixels: np.ndarray) -> np.ndarray:
        """Unit ray directions (N, 3) in the camera frame through distorted pixels (N, 2)."""
        xy = self.undistort_points(pixels)
        d = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
        return d / np.linalg.norm(d, axis=1, keepdims=True)
