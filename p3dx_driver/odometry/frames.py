"""Planar rigid transforms (x, y, yaw) for the REP-105 frame chain map -> odom -> base_link -> laser."""

from __future__ import annotations

import math

import numpy as np

Pose2 = tuple[float, float, float]


def compose(a: Pose2, b: Pose2) -> Pose2:
    """``a ⊕ b``: pose ``b``, given in frame ``a``, expressed in ``a``'s parent frame."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], _wrap(a[2] + b[2])


def inverse(a: Pose2) -> Pose2:
    """``⊖a``: the transform that undoes ``a``."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return -c * a[0] - s * a[1], s * a[0] - c * a[1], _wrap(-a[2])


def between(a: Pose2, b: Pose2) -> Pose2:
    """``⊖a ⊕ b``: pose ``b`` seen from pose ``a``."""
    return compose(inverse(a), b)


def interpolate_poses(t: np.ndarray, knot_t: np.ndarray, knot_pose: np.ndarray) -> np.ndarray:
    """Poses (N, 3) at times ``t`` (N,), linear between knots (K,) / (K, 3) with increasing times.

    Yaw turns the short way between neighbouring knots; times outside the knots get the end poses.
    """
    yaw = np.unwrap(knot_pose[:, 2])
    return np.stack([np.interp(t, knot_t, knot_pose[:, 0]), np.interp(t, knot_t, knot_pose[:, 1]),
                     (np.interp(t, knot_t, yaw) + math.pi) % (2.0 * math.pi) - math.pi], axis=1)


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi
