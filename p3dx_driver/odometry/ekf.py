"""An extended Kalman filter for the P3-DX's planar pose and velocity, built on filterpy.

State ``[x, y, yaw, v, w]``: position (m) and heading (rad) in the filter's world frame, forward
velocity (m/s) and yaw rate (rad/s). Prediction is the differential-drive (constant turn rate and
velocity) model with white acceleration noise. Measurements:

* wheel odometry: the forward speed and yaw rate implied by two consecutive SIPs' pose increments,
  with noise growing with speed (slip);
* the gyro's yaw rate, where the robot has one;
* an absolute pose from laser scan matching, with the matcher's covariance.

Why an EKF and not filterpy's UKF: the motion model is smooth at 10 Hz (turn per step well under a
radian), so linearisation error is negligible, and the EKF update is several times cheaper.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from p3dx_driver.sim.kinematics import integrate_pose

_H_ODOM = np.array([[0.0, 0, 0, 1, 0], [0, 0, 0, 0, 1]])
_H_GYRO = np.array([[0.0, 0, 0, 0, 1]])
_H_POSE = np.array([[1.0, 0, 0, 0, 0], [0, 1, 0, 0, 0], [0, 0, 1, 0, 0]])


@dataclass(frozen=True, slots=True)
class EkfNoise:
    """Process and measurement noise, with defaults for a P3-DX on indoor floors (standard deviations)."""

    #: White forward acceleration driving v, m/s^2: the firmware ramps at 0.3 m/s^2, so 0.5 covers it.
    accel_std: float = 0.5
    #: White yaw acceleration driving w, rad/s^2 (firmware ramp 100 deg/s^2 = 1.75 rad/s^2).
    yaw_accel_std: float = 1.5
    #: Wheel odometry forward speed: a floor (encoder quantisation) plus a fraction of speed (slip).
    odom_v_std: float = 0.005
    odom_v_std_per_m_s: float = 0.03
    #: Wheel odometry yaw rate: a floor, plus a share of forward speed (a differential wheel error turns
    #: the robot in proportion to distance) and of yaw rate (track-width error).
    odom_w_std: float = 0.005
    odom_w_std_per_m_s: float = 0.03
    odom_w_std_per_rad_s: float = 0.03
    #: Gyro yaw rate noise, rad/s.
    gyro_std: float = 0.01
    #: Initial pose uncertainty.
    initial_xy_std: float = 0.01
    initial_yaw_std: float = 0.01


@dataclass(frozen=True, slots=True)
class PoseEstimate:
    """Pose, twist and their covariances in the layout nav_msgs/Odometry needs (6x6, row-major x y z r p yaw)."""

    stamp: float
    x: float
    y: float
    yaw: float
    v: float
    w: float
    pose_covariance: tuple[float, ...]
    twist_covariance: tuple[float, ...]


def _yaw_residual(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = a - b
    d[2] = (d[2] + math.pi) % (2.0 * math.pi) - math.pi
    return d


class PoseEkf:
    """The filter. Call :meth:`predict` to each measurement's time, then the matching ``update_*``."""

    def __init__(self, pose: tuple[float, float, float] = (0.0, 0.0, 0.0), t: float = 0.0,
                 noise: EkfNoise = EkfNoise()) -> None:
        self.noise = noise
        self.t = t
        self._f = ExtendedKalmanFilter(dim_x=5, dim_z=3)
        self._f.x = np.array([[pose[0]], [pose[1]], [pose[2]], [0.0], [0.0]])
        self._f.P = np.diag([noise.initial_xy_std**2, noise.initial_xy_std**2, noise.initial_yaw_std**2, 0.01, 0.01])

    # ------------------------------------------------------------------ prediction
    def predict(self, t: float) -> None:
        """Propagate the state to time ``t`` with the differential-drive model."""
        dt = t - self.t
        if dt <= 0:
            return
        self.t = t
        f = self._f
        x, y, th, v, w = f.x[:, 0]
        nx, ny, nth = integrate_pose(x, y, th, v, w, dt)
        # Jacobian of the exact arc update, evaluated with the mid-step heading (accurate for |w dt| << 1).
        mid = th + 0.5 * w * dt
        c, s = math.cos(mid), math.sin(mid)
        F = np.eye(5)
        F[0, 2], F[1, 2] = -v * dt * s, v * dt * c
        F[0, 3], F[1, 3] = dt * c, dt * s
        F[0, 4], F[1, 4] = -0.5 * v * dt * dt * s, 0.5 * v * dt * dt * c
        F[2, 4] = dt
        f.F = F
        qa, qw = self.noise.accel_std**2, self.noise.yaw_accel_std**2
        # white acceleration on v and w, integrated into position and heading (discrete Wiener model)
        G = np.array([[0.5 * dt * dt * c, 0.0], [0.5 * dt * dt * s, 0.0], [0.0, 0.5 * dt * dt], [dt, 0.0], [0.0, dt]])
        f.Q = G @ np.diag([qa, qw]) @ G.T
        f.x = np.array([[float(nx)], [float(ny)], [float(nth)], [v], [w]])
        f.P = F @ f.P @ F.T + f.Q

    def predict_odometry(self, delta: tuple[float, float, float], dt: float, gyro_rad_s: float | None = None) -> None:
        """Propagate by one SIP's wheel-odometry increment (odometry as the motion model's input).

        ``delta`` is the controller's pose change over the last ``dt`` s, in the robot frame at its start
        (forward, left, turn). Composing it keeps the heading exactly on the odometry's integral between scan
        matches, where a constant-velocity prediction lags every change of turn rate. A gyro rate, where the
        robot has one, is blended into the turn by inverse variance before composing.
        """
        if dt <= 0:
            return
        n = self.noise
        dx, dy, dth = delta
        ds = math.hypot(dx, dy)
        s_dx = n.odom_v_std * dt + n.odom_v_std_per_m_s * ds
        s_dth = n.odom_w_std * dt + n.odom_w_std_per_m_s * ds + n.odom_w_std_per_rad_s * abs(dth)
        if gyro_rad_s is not None:
            s_g = n.gyro_std * dt
            wo, wg = 1.0 / s_dth**2, 1.0 / s_g**2
            dth = (wo * dth + wg * gyro_rad_s * dt) / (wo + wg)
            s_dth = math.sqrt(1.0 / (wo + wg))
        f = self._f
        x, y, th = f.x[0, 0], f.x[1, 0], f.x[2, 0]
        c, s = math.cos(th), math.sin(th)
        F = np.eye(5)
        F[0, 2], F[1, 2] = -s * dx - c * dy, c * dx - s * dy
        F[3, 3] = F[4, 4] = 0.0  # the new velocities come from this increment alone
        G = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0], [1.0 / dt, 0.0, 0.0], [0.0, 0.0, 1.0 / dt]])
        Q = G @ np.diag([s_dx**2, (0.1 * s_dx) ** 2, s_dth**2]) @ G.T
        f.x = np.array([[x + c * dx - s * dy], [y + s * dx + c * dy], [(th + dth + math.pi) % (2 * math.pi) - math.pi],
                        [math.copysign(ds, dx) / dt], [dth / dt]])
        f.P = F @ f.P @ F.T + Q
        self.t += dt

    # ------------------------------------------------------------------ measurements
    def inflate(self, xy_std: float, yaw_std: float) -> None:
        """Add independent uncertainty to the pose (motion no sensor saw: a gap in the odometry)."""
        self._f.P[:3, :3] += np.diag([xy_std**2, xy_std**2, yaw_std**2])

    def update_odometry(self, v: float, w: float) -> None:
        """Wheel odometry: forward speed and yaw rate over the last SIP interval."""
        n = self.noise
        sv = n.odom_v_std + n.odom_v_std_per_m_s * abs(v)
        sw = n.odom_w_std + n.odom_w_std_per_m_s * abs(v) + n.odom_w_std_per_rad_s * abs(w)
        self._f.update(np.array([[v], [w]]), lambda x: _H_ODOM, lambda x: _H_ODOM @ x, R=np.diag([sv * sv, sw * sw]))

    def update_gyro(self, w: float) -> None:
        """The gyro's yaw rate, rad/s."""
        self._f.update(np.array([[w]]), lambda x: _H_GYRO, lambda x: _H_GYRO @ x, R=np.array([[self.noise.gyro_std**2]]))

    def update_pose(self, pose: tuple[float, float, float], covariance: np.ndarray) -> None:
        """An absolute pose (scan matching) with its 3x3 covariance."""
        z = np.array([[pose[0]], [pose[1]], [pose[2]]])
        self._f.update(z, lambda x: _H_POSE, lambda x: _H_POSE @ x, R=np.asarray(covariance, dtype=float),
                       residual=_yaw_residual)
        self._f.x[2, 0] = (self._f.x[2, 0] + math.pi) % (2.0 * math.pi) - math.pi

    def transform(self, delta: tuple[float, float, float]) -> None:
        """Move the estimate by a rigid transform of the map frame (a loop closure's correction): the pose
        is composed with ``delta`` and its covariance rotated with it; the velocities, in the robot's own
        frame, are unchanged."""
        dx, dy, dth = delta
        c, s = math.cos(dth), math.sin(dth)
        f = self._f
        x, y, th = f.x[0, 0], f.x[1, 0], f.x[2, 0]
        f.x[0, 0], f.x[1, 0] = dx + c * x - s * y, dy + s * x + c * y
        f.x[2, 0] = (th + dth + math.pi) % (2 * math.pi) - math.pi
        rot = np.eye(5)
        rot[:2, :2] = [[c, -s], [s, c]]
        f.P = rot @ f.P @ rot.T

    # ------------------------------------------------------------------ results
    @property
    def state(self) -> np.ndarray:
        """[x, y, yaw, v, w] (a copy)."""
        return self._f.x[:, 0].copy()

    @property
    def covariance(self) -> np.ndarray:
        """5x5 state covariance (a copy)."""
        return self._f.P.copy()

    @property
    def pose(self) -> tuple[float, float, float]:
        x = self._f.x[:, 0]
        return float(x[0]), float(x[1]), float(x[2])

    def estimate(self) -> PoseEstimate:
        """The state in nav_msgs/Odometry form; z, roll and pitch get a large variance (unobserved)."""
        x, P = self._f.x[:, 0], self._f.P
        pose_cov = np.diag([0.0, 0.0, 1e6, 1e6, 1e6, 0.0])
        idx = [0, 1, 5]
        for i, a in enumerate(idx):
            for j, b in enumerate(idx):
                pose_cov[a, b] = P[i, j]
        twist_cov = np.diag([0.0, 1e6, 1e6, 1e6, 1e6, 0.0])
        twist_cov[0, 0], twist_cov[0, 5], twist_cov[5, 0], twist_cov[5, 5] = P[3, 3], P[3, 4], P[4, 3], P[4, 4]
        return PoseEstimate(self.t, float(x[0]), float(x[1]), float(x[2]), float(x[3]), float(x[4]),
                            tuple(pose_cov.ravel()), tuple(twist_cov.ravel()))


def odometry_rates(prev: tuple[float, float, float], curr: tuple[float, float, float], dt: float) -> tuple[float, float]:
    """(v, w) implied by two consecutive odometric poses ``dt`` apart (signed forward distance / dt)."""
    dth = (curr[2] - prev[2] + math.pi) % (2.0 * math.pi) - math.pi
    mid = prev[2] + 0.5 * dth
    ds = (curr[0] - prev[0]) * math.cos(mid) + (curr[1] - prev[1]) * math.sin(mid)
    if abs(dth) > 1e-9:  # chord -> arc length
        ds *= (0.5 * dth) / math.sin(0.5 * dth)
    return ds / dt, dth / dt
