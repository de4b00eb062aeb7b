"""Differential-drive kinematics under the P3-DX firmware's velocity and acceleration limits.

Written over numpy arrays so that the same functions step one emulated robot or N training
environments at once: the emulator and the batch simulator cannot drift apart.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class MotionLimits:
    """Firmware motion limits in SI units (the CONFIG packet's working values by default)."""

    max_vel_m_s: float = 1.2
    max_rotvel_rad_s: float = np.radians(300.0)
    trans_accel_m_s2: float = 0.3
    trans_decel_m_s2: float = 0.3
    rot_accel_rad_s2: float = np.radians(100.0)
    rot_decel_rad_s2: float = np.radians(100.0)


def ramp(current, target, accel, decel, dt):
    """Move ``current`` toward ``target`` by at most accel*dt (speeding up) or decel*dt (slowing down).

    Slowing down includes crossing zero: the part of the change that reduces ``|current|`` uses ``decel``.
    """
    current = np.asarray(current, dtype=float)
    target = np.asarray(target, dtype=float)
    speeding_up = (np.abs(target) > np.abs(current)) & (np.sign(target) * np.sign(current) >= 0)
    rate = np.where(speeding_up, accel, decel) * dt
    return current + np.clip(target - current, -rate, rate)


def integrate_pose(x, y, th, v, w, dt):
    """Exact pose after driving at constant (v, w) for ``dt`` (arc integration; straight line as w -> 0)."""
    x = np.asarray(x, dtype=float)
    w = np.asarray(w, dtype=float)
    th_new = th + w * dt
    small = np.abs(w) < 1e-9
    w_safe = np.where(small, 1.0, w)
    dx = np.where(small, v * dt * np.cos(th), v / w_safe * (np.sin(th_new) - np.sin(th)))
    dy = np.where(small, v * dt * np.sin(th), -v / w_safe * (np.cos(th_new) - np.cos(th)))
    return x + dx, y + dy, wrap_angle(th_new)


def wrap_angle(a):
    """Angle(s) into [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def wheel_speeds(v, w, track_m):
    """(left, right) wheel speeds in m/s for body velocities (v, w)."""
    half = 0.5 * track_m * np.asarray(w)
    return v - half, v + half


def body_velocity(left, right, track_m):
    """(v, w) from wheel speeds in m/s."""
    return 0.5 * (left + right), (np.asarray(right) - left) / track_m
