"""Trajectory error of a pose estimate against ground truth, computed by ``evo`` (APE and RPE).

The run report, the lockstep runs and ``benchmarks/odometry.py`` all judge localisation with this one
computation, so a figure means the same thing wherever it is printed, and it is the computation
anyone can repeat with the ``evo_ape`` / ``evo_rpe`` tools on a bag's ``/odometry/filtered`` against
``/ground_truth/odom``.

Both trajectories must already be in the same frame: the map frame, which is the odometry frame at
start (REP-105), with the truth expressed in it by :func:`explorer.report.truth_in_map`. Nothing is
aligned (``align=False, correct_scale=False`` in evo's terms): an Umeyama fit would move the truth onto
the estimate and hide exactly the drift being measured, and the start pose is known exactly (it *is*
the map origin), so there is no unknown offset to fit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from evo.core import filters, metrics, sync
from evo.core.trajectory import PoseTrajectory3D

#: Largest time difference at which an estimate pose and a truth pose are compared (s): half a 10 Hz
#: period, so each estimate pose pairs with the truth of its own cycle and never a neighbour's. In
#: lockstep the two share the SIP stamp exactly; a faster truth (a simulator's 50 Hz
#: ``/ground_truth/odom``) always has a pose closer than this.
MAX_TIME_DIFF_S = 0.05
#: RPE segment length (m of true path): long enough to span several scans and a turn, short enough
#: that the figure is local drift rather than the accumulated error APE already reports.
RPE_DELTA_M = 1.0


@dataclass(frozen=True)
class TrajectoryError:
    """APE and RPE (translation parts, m) of an estimate against truth, over their time-associated poses.

    :ivar ape_rmse_m: RMSE of the position error.
    :ivar ape_max_m: largest position error.
    :ivar ape_final_m: position error at the last associated pose.
    :ivar rpe_rmse_m: RMSE of the translation error over consecutive 1 m segments of true path; NaN when
        the truth drove less than one segment (nothing to measure, which is not zero error).
    :ivar distance_m: path length of the truth over the associated poses.
    :ivar ape_rmse_pct: ``100 * ape_rmse_m / distance_m``, the figure comparable across run lengths; NaN
        when the truth did not move.
    :ivar poses: number of associated pose pairs the figures are computed from.
    """

    ape_rmse_m: float
    ape_max_m: float
    ape_final_m: float
    rpe_rmse_m: float
    distance_m: float
    ape_rmse_pct: float
    poses: int


def planar_trajectory(rows: np.ndarray) -> PoseTrajectory3D:
    """Rows ``t, x, y[, yaw]`` as an evo trajectory in SE(3): z = 0, a rotation about z by yaw (identity
    without a yaw column)."""
    a = np.asarray(rows, dtype=float)
    heading = a[:, 3] if a.shape[1] > 3 else np.zeros(len(a))
    zero = np.zeros(len(a))
    return PoseTrajectory3D(positions_xyz=np.column_stack((a[:, 1], a[:, 2], zero)),
                            orientations_quat_wxyz=np.column_stack((np.cos(heading / 2), zero, zero,
                                                                    np.sin(heading / 2))),
                            timestamps=a[:, 0])


def associate(estimate: np.ndarray, truth: np.ndarray) -> tuple[PoseTrajectory3D, PoseTrajectory3D] | None:
    """(truth, estimate) evo trajectories reduced to the poses matched in time, or None under two pairs.

    Matching is evo's nearest stamp within :data:`MAX_TIME_DIFF_S`. A side without a yaw column (the
    report accepts rows ``t, x, y``) takes the other side's heading at each matched pose: APE's
    translation part never reads orientation, and with equal orientations RPE's translation part
    reduces to ``|Δp_est - Δp_truth|``, the displacement error, so no heading error is invented (a
    heading from the direction of motion would be wrong whenever the robot turns on the spot).
    """
    est, tru = np.asarray(estimate, dtype=float), np.asarray(truth, dtype=float)
    if len(est) < 2 or len(tru) < 2:
        return None
    try:
        tru_t, est_t = sync.associate_trajectories(planar_trajectory(tru), planar_trajectory(est),
                                                   max_diff=MAX_TIME_DIFF_S)
    except sync.SyncException:
        return None
    if est_t.num_poses < 2:
        return None
    if tru.shape[1] < 4:
        tru_t = _with_orientations(tru_t, est_t)
    elif est.shape[1] < 4:
        est_t = _with_orientations(est_t, tru_t)
    return tru_t, est_t


def _with_orientations(positions: PoseTrajectory3D, orientations: PoseTrajectory3D) -> PoseTrajectory3D:
    """``positions``' positions and stamps with ``orientations``' orientations (same length)."""
    return PoseTrajectory3D(positions_xyz=positions.positions_xyz,
                            orientations_quat_wxyz=orientations.orientations_quat_wxyz,
                            timestamps=positions.timestamps)


def _rpe_rmse(truth: PoseTrajectory3D, estimate: PoseTrajectory3D) -> float:
    """RPE translation RMSE over consecutive :data:`RPE_DELTA_M` segments of the *true* path.

    Segments are cut on the truth (``pairs_from_reference``) because a scan-matched estimate jitters at
    rest, and its jitter would add path length and cut segments where the robot never moved.
    """
    rpe = metrics.RPE(metrics.PoseRelation.translation_part, delta=RPE_DELTA_M, delta_unit=metrics.Unit.meters,
                      all_pairs=False, pairs_from_reference=True)
    try:
        rpe.process_data((truth, estimate))
    except filters.FilterException:  # the truth never covered one segment
        return math.nan
    return float(rpe.get_statistic(metrics.StatisticsType.rmse))


def trajectory_error(estimate: np.ndarray, truth: np.ndarray) -> TrajectoryError | None:
    """APE and RPE of ``estimate`` against ``truth``, both rows ``t, x, y[, yaw]`` (see :func:`associate`).

    Both in the same frame and on the same clock (see the module docstring for why nothing is aligned).
    Returns None when fewer than two poses match in time: there is no trajectory to judge, and a
    record with numbers in it would read as a measurement.
    """
    pair = associate(estimate, truth)
    if pair is None:
        return None
    tru, est = pair
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((tru, est))
    rmse = float(ape.get_statistic(metrics.StatisticsType.rmse))
    distance = float(tru.path_length)
    return TrajectoryError(ape_rmse_m=rmse, ape_max_m=float(ape.get_statistic(metrics.StatisticsType.max)),
                           ape_final_m=float(ape.error[-1]), rpe_rmse_m=_rpe_rmse(tru, est), distance_m=distance,
                           ape_rmse_pct=100.0 * rmse / distance if distance > 0.0 else math.nan,
                           poses=est.num_poses)
