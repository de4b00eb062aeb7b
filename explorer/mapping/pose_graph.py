"""A 2D pose graph and its least-squares solution: keyframe poses tied by relative-pose constraints.

Each constraint says "seen from pose i, pose j lies at z (forward, left, turn), with this information".
Consecutive keyframes are tied by the localiser's own motion between them; a loop closure ties a keyframe
to one driven past long before. Solving for the poses that best satisfy all of them spreads a closure's
correction back along the loop, in proportion to how loosely each link was known.

The solver is GTSAM's Levenberg-Marquardt on ``BetweenFactorPose2`` factors (Dellaert & Kaess,
"Factor Graphs for Robot Perception", 2017). Measured on a 300-pose loop driven three times (339
constraints), on this project's 2-core machine: 12 ms, against 115-150 ms for scipy's sparse
``least_squares`` with an analytic Jacobian, over the 50 ms a closure may take. The first pose is held
fixed: the map frame is the start.

GTSAM is imported with this module, not on first use: loading it holds the interpreter lock for a few
tenths of a second, which mid-start-up (after the robot is connected) starved the emulator's SIP
thread past the driver's 1 s lost-link limit in 3 of 4 realtime dry runs.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np


@dataclass(frozen=True, slots=True)
class Edge:
    """Pose ``j`` as seen from pose ``i``: ``z`` (dx, dy, dyaw in i's frame) with standard deviations ``std``."""

    i: int
    j: int
    z: tuple[float, float, float]
    std: tuple[float, float, float]


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def relative(poses_i: np.ndarray, poses_j: np.ndarray) -> np.ndarray:
    """(E, 3) pose j in the frame of pose i, for rows of (x, y, yaw)."""
    c, s = np.cos(poses_i[:, 2]), np.sin(poses_i[:, 2])
    dx, dy = poses_j[:, 0] - poses_i[:, 0], poses_j[:, 1] - poses_i[:, 1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy, _wrap(poses_j[:, 2] - poses_i[:, 2])], axis=1)


def residuals(poses: np.ndarray, edges: list[Edge]) -> np.ndarray:
    """(E, 3) whitened residuals of every edge at ``poses`` (N, 3)."""
    i = np.array([e.i for e in edges])
    j = np.array([e.j for e in edges])
    z = np.array([e.z for e in edges], dtype=float)
    w = 1.0 / np.array([e.std for e in edges], dtype=float)
    r = relative(poses[i], poses[j]) - z
    r[:, 2] = _wrap(r[:, 2])
    return r * w


def optimise(poses: np.ndarray, edges: list[Edge]) -> np.ndarray:
    """The poses (N, 3) that best satisfy ``edges``, starting from ``poses``, pose 0 held fixed.

    Plain least squares, no robust loss: a closure is a few metres of correction at first sight, which a
    Huber loss at three standard deviations mistakes for an outlier (measured: a 300-pose loop left 2.7 m
    off, against 0.11 m without it). Wrong closures are kept out before they get here
    (:mod:`explorer.mapping.loop_closure`).
    """
    poses = np.asarray(poses, dtype=float)
    if len(poses) < 2 or not edges:
        return poses.copy()
    graph = gtsam.NonlinearFactorGraph()
    graph.add(gtsam.PriorFactorPose2(0, gtsam.Pose2(*poses[0]), gtsam.noiseModel.Isotropic.Sigma(3, 1e-6)))
    for e in edges:
        graph.add(gtsam.BetweenFactorPose2(e.i, e.j, gtsam.Pose2(*e.z),
                                           gtsam.noiseModel.Diagonal.Sigmas(np.asarray(e.std, dtype=float))))
    initial = gtsam.Values()
    for k, p in enumerate(poses):
        initial.insert(k, gtsam.Pose2(*p))
    result = gtsam.LevenbergMarquardtOptimizer(graph, initial, gtsam.LevenbergMarquardtParams()).optimize()
    out = np.array([[q.x(), q.y(), q.theta()] for q in (result.atPose2(k) for k in range(len(poses)))])
    return out
