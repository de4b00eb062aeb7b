"""The EKF is consistent (NEES) on synthetic data drawn from its own noise model, and fuses what it is fed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from p3dx_driver.odometry.ekf import EkfNoise, PoseEkf, odometry_rates
from p3dx_driver.odometry.frames import between, compose, inverse
from p3dx_driver.sim.kinematics import integrate_pose

DT = 0.1


def simulate(rng: np.random.Generator, noise: EkfNoise, steps: int):
    """Truth from the filter's own process model (white accelerations), with odometry and pose measurements."""
    x = np.array([0.0, 0.0, 0.0, 0.3, 0.0])
    truth, odom, fixes = [], [], []
    for k in range(steps):
        a = rng.normal(0, noise.accel_std)
        alpha = rng.normal(0, noise.yaw_accel_std)
        # integrate the Wiener-acceleration model over one step (same discretisation as the filter)
        v0, w0 = x[3], x[4]
        nx, ny, nth = integrate_pose(x[0], x[1], x[2], v0, w0, DT)
        mid = x[2] + 0.5 * w0 * DT
        x = np.array([float(nx) + 0.5 * DT * DT * a * math.cos(mid), float(ny) + 0.5 * DT * DT * a * math.sin(mid),
                      float(nth) + 0.5 * DT * DT * alpha, v0 + a * DT, w0 + alpha * DT])
        truth.append(x.copy())
        sv = noise.odom_v_std + noise.odom_v_std_per_m_s * abs(x[3])
        sw = noise.odom_w_std + noise.odom_w_std_per_m_s * abs(x[3]) + noise.odom_w_std_per_rad_s * abs(x[4])
        odom.append((x[3] + rng.normal(0, sv), x[4] + rng.normal(0, sw)))
        fixes.append(x[:3] + rng.normal(0, [0.05, 0.05, 0.02]) if k % 10 == 9 else None)
    return truth, odom, fixes


def test_filter_is_consistent_nees() -> None:
    """Average normalised estimation error squared of the pose (3 dof) must sit in its chi-square band."""
    noise = EkfNoise()
    rng = np.random.default_rng(42)
    runs, steps = 40, 150
    nees = np.zeros((runs, steps))
    for run in range(runs):
        truth, odom, fixes = simulate(rng, noise, steps)
        f = PoseEkf(noise=EkfNoise(initial_xy_std=1e-6, initial_yaw_std=1e-6))
        f._f.x[3, 0] = 0.3
        for k in range(steps):
            f.predict((k + 1) * DT)
            f.update_odometry(*odom[k])
            if fixes[k] is not None:
                f.update_pose(tuple(fixes[k]), np.diag([0.05**2, 0.05**2, 0.02**2]))
            err = f.state[:3] - truth[k][:3]
            err[2] = (err[2] + math.pi) % (2 * math.pi) - math.pi
            nees[run, k] = err @ np.linalg.solve(f.covariance[:3, :3], err)
    mean = nees[:, 20:].mean()
    # for 40 runs, the 99 % band of the run-averaged NEES of a 3-dof state is about [2.1, 4.0]
    assert 2.0 < mean < 4.2, mean


def test_pose_fix_pulls_the_estimate_and_shrinks_covariance() -> None:
    f = PoseEkf()
    for k in range(50):
        f.predict((k + 1) * DT)
        f.update_odometry(0.5, 0.0)
    before = f.covariance[0, 0]
    f.update_pose((2.4, 0.05, 0.02), np.diag([1e-6, 1e-6, 1e-6]))
    x, y, yaw = f.pose
    assert x == pytest.approx(2.4, abs=0.01) and y == pytest.approx(0.05, abs=0.01) and yaw == pytest.approx(0.02, abs=0.005)
    assert f.covariance[0, 0] < before


def test_yaw_fix_across_the_pi_wrap() -> None:
    f = PoseEkf(pose=(0.0, 0.0, math.pi - 0.01))
    f.update_pose((0.0, 0.0, -math.pi + 0.01), np.diag([1e-4, 1e-4, 1e-6]))
    assert abs(abs(f.pose[2]) - math.pi) < 0.015  # moved across the wrap, not the long way round


def test_gyro_update_corrects_yaw_rate() -> None:
    f = PoseEkf()
    f.predict(0.1)
    f.update_odometry(0.3, 0.2)
    for _ in range(20):
        f.update_gyro(0.1)
    assert f.state[4] == pytest.approx(0.1, abs=0.01)


def test_estimate_layout_matches_nav_msgs_odometry() -> None:
    f = PoseEkf()
    f.predict(1.0)
    e = f.estimate()
    pose_cov = np.array(e.pose_covariance).reshape(6, 6)
    assert pose_cov.shape == (6, 6) and pose_cov[2, 2] > 1e3 and pose_cov[5, 5] == f.covariance[2, 2]
    assert np.allclose(pose_cov, pose_cov.T)


def test_odometry_rates_and_frames() -> None:
    v, w = odometry_rates((1.0, 2.0, 0.5), tuple(float(q) for q in integrate_pose(1.0, 2.0, 0.5, 0.4, 0.3, DT)), DT)
    assert v == pytest.approx(0.4, abs=1e-9) and w == pytest.approx(0.3, abs=1e-9)
    a, b = (1.0, -2.0, 0.7), (0.3, 0.4, -1.2)
    assert np.allclose(compose(a, between(a, b)), b)
    assert np.allclose(compose(a, inverse(a)), (0, 0, 0), atol=1e-12)


def test_odometry_increment_prediction_is_consistent_nees() -> None:
    """The motion model the localiser uses: odometry increments composed, noise as documented, pose fixes."""
    from p3dx_driver.odometry.frames import compose as comp

    noise = EkfNoise()
    rng = np.random.default_rng(7)
    runs, steps = 40, 150
    nees = np.zeros((runs, steps))
    for run in range(runs):
        f = PoseEkf(noise=EkfNoise(initial_xy_std=1e-6, initial_yaw_std=1e-6))
        truth = (0.0, 0.0, 0.0)
        for k in range(steps):
            v, w = 0.4 + 0.1 * math.sin(0.05 * k + run), 0.6 * math.sin(0.03 * k + 2 * run)
            true_inc = tuple(float(q) for q in integrate_pose(0.0, 0.0, 0.0, v, w, DT))
            truth = comp(truth, true_inc)
            ds = math.hypot(true_inc[0], true_inc[1])
            s_dx = noise.odom_v_std * DT + noise.odom_v_std_per_m_s * ds
            s_dth = noise.odom_w_std * DT + noise.odom_w_std_per_m_s * ds + noise.odom_w_std_per_rad_s * abs(true_inc[2])
            measured = (true_inc[0] + rng.normal(0, s_dx), true_inc[1] + rng.normal(0, 0.1 * s_dx),
                        true_inc[2] + rng.normal(0, s_dth))
            f.predict_odometry(measured, DT)
            if k % 10 == 9:
                fix = np.array(truth) + rng.normal(0, [0.05, 0.05, 0.02])
                f.update_pose(tuple(fix), np.diag([0.05**2, 0.05**2, 0.02**2]))
            err = f.state[:3] - np.array(truth)
            err[2] = (err[2] + math.pi) % (2 * math.pi) - math.pi
            nees[run, k] = err @ np.linalg.solve(f.covariance[:3, :3], err)
    mean = nees[:, 20:].mean()
    assert 2.0 < mean < 4.2, mean
