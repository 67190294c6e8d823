"""Trajectory error against the MoCap with the ``evo`` library (APE and RPE, evo's alignment).

Both trajectories are :class:`evo.core.trajectory.PoseTrajectory3D` (positions, quaternions
w x y z, timestamps s); the estimate is aligned to the reference with evo's Umeyama SE(3)
alignment (``align(..., correct_scale=False)``, as ``evo_ape --align`` does) and scored
with ``evo.core.metrics.APE`` (translation part, m) and ``RPE`` (translation part over
``rpe_delta_m`` metres of travel). Frames where either side is missing are left out
(``coverage``: the fraction of the reference's frames that have an estimate). Needs the
``eval`` extra (``pip install evo``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from gatepose.errors import InputError, MissingDependencyError
from gatepose.geometry import matrix_to_quat_wxyz

__all__ = ["TrajectoryError", "trajectory_error"]


@dataclass
class TrajectoryError:
    """APE / RPE statistics (m) of one estimated trajectory.

    ``aligned_xyz`` (M, 3) is the aligned estimate and ``ape_m`` (M,) the per-frame error
    at ``t_s`` (M,): for the plots, not for JSON.
    """

    name: str
    frames: int
    coverage: float
    ape_rms_m: float
    ape_mean_m: float
    ape_max_m: float
    rpe_rms_m: float
    rpe_delta_m: float
    t_s: np.ndarray = field(repr=False, default=None)
    aligned_xyz: np.ndarray = field(repr=False, default=None)
    ape_m: np.ndarray = field(repr=False, default=None)

    @classmethod
    def empty(cls, name: str, rpe_delta_m: float = 1.0) -> "TrajectoryError":
        """The row of a method that gave no pose at all (no gate ever seen): 0 frames,
        0 coverage, NaN errors."""
        nan = float("nan")
        return cls(name=name, frames=0, coverage=0.0, ape_rms_m=nan, ape_mean_m=nan, ape_max_m=nan, rpe_rms_m=nan,
                   rpe_delta_m=float(rpe_delta_m), t_s=np.zeros(0), aligned_xyz=np.zeros((0, 3)), ape_m=np.zeros(0))

    def to_dict(self) -> dict:
        d = asdict(self)
        for k in ("t_s", "aligned_xyz", "ape_m"):
            d.pop(k)
        return d


def _evo():
    try:
        from evo.core import metrics
        from evo.core.trajectory import PoseTrajectory3D
    except ImportError:
        raise MissingDependencyError("trajectory evaluation needs evo: pip install 'gatepose[eval]'") from None
    return metrics, PoseTrajectory3D


def trajectory_error(name: str, t_s: np.ndarray, T_est: np.ndarray, T_ref: np.ndarray,
                     rpe_delta_m: float = 1.0, align: bool = True) -> TrajectoryError:
    """APE and RPE of poses ``T_est`` (N, 4, 4) against ``T_ref`` (N, 4, 4) at times ``t_s`` (N,).

    Rows where either pose is not finite are dropped. Raises InputError with fewer than
    3 common rows (nothing to align), unless it is the estimate that has none at all
    while the reference has 3 or more: then :meth:`TrajectoryError.empty` (a method that
    never produced a pose, e.g. resection on a flight where no gate was detected).
    """
    metrics, PoseTrajectory3D = _evo()
    t = np.asarray(t_s, float)
    E, R = np.asarray(T_est, float), np.asarray(T_ref, float)
    has_ref = np.all(np.isfinite(R.reshape(len(R), -1)), axis=1)
    ok = np.all(np.isfinite(E.reshape(len(E), -1)), axis=1) & has_ref
    if not ok.any() and has_ref.sum() >= 3:
        return TrajectoryError.empty(name, rpe_delta_m)
    if ok.sum() < 3:
        raise InputError(f"{name}: fewer than 3 frames with both an estimate and a reference pose")

    def traj(T):
        return PoseTrajectory3D(positions_xyz=T[ok, :3, 3], orientations_quat_wxyz=matrix_to_quat_wxyz(T[ok, :3, :3]),
                                timestamps=t[ok])

    ref, est = traj(R), traj(E)
    if align:
        est.align(ref, correct_scale=False)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    rpe_rms = float("nan")
    try:
        rpe = metrics.RPE(metrics.PoseRelation.translation_part, delta=rpe_delta_m, delta_unit=metrics.Unit.meters,
                          all_pairs=False)
        rpe.process_data((ref, est))
        rpe_rms = float(rpe.get_statistic(metrics.StatisticsType.rmse))
    except Exception:  # evo raises its own MetricsException when the path is shorter than delta
        pass
    S = metrics.StatisticsType
    return TrajectoryError(name=name, frames=int(ok.sum()), coverage=float(ok.sum() / has_ref.sum()),
                           ape_rms_m=float(ape.get_statistic(S.rmse)), ape_mean_m=float(ape.get_statistic(S.mean)),
                           ape_max_m=float(ape.get_statistic(S.max)), rpe_rms_m=rpe_rms, rpe_delta_m=float(rpe_delta_m),
                           t_s=t[ok], aligned_xyz=np.asarray(est.positions_xyz), ape_m=np.asarray(ape.error))
