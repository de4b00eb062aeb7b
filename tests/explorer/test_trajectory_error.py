"""evo's APE and RPE through :mod:`explorer.trajectory_error`: known answers, time association, edge cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from explorer.trajectory_error import trajectory_error

SPEED = 0.5  # m/s


def _straight(t: np.ndarray, yaw: bool = True) -> np.ndarray:
    """Rows t, x, y[, yaw] of a robot driving along +x at SPEED."""
    cols = [t, SPEED * t, np.zeros_like(t)] + ([np.zeros_like(t)] if yaw else [])
    return np.column_stack(cols)


def test_constant_offset_is_all_ape_and_no_rpe() -> None:
    truth = _straight(np.arange(0.0, 20.0, 0.1))
    est = truth + [0.0, 0.06, 0.08, 0.0]  # 0.1 m off, the same heading: no drift at all
    err = trajectory_error(est, truth)
    assert err is not None and err.poses == 200
    assert err.ape_rmse_m == pytest.approx(0.1) and err.ape_max_m == pytest.approx(0.1)
    assert err.ape_final_m == pytest.approx(0.1)
    assert err.rpe_rmse_m == pytest.approx(0.0, abs=1e-9)
    assert err.distance_m == pytest.approx(SPEED * 19.9)
    assert err.ape_rmse_pct == pytest.approx(100.0 * 0.1 / (SPEED * 19.9))


def test_linear_drift_gives_the_rms_of_a_ramp_and_a_constant_rpe() -> None:
    t = np.arange(0.0, 20.0, 0.1)
    truth = _straight(t)
    est = truth.copy()
    est[:, 2] += 0.01 * t  # sideways drift 1 cm/s, i.e. 2 cm per metre driven
    err = trajectory_error(est, truth)
    assert err is not None
    assert err.ape_rmse_m == pytest.approx(0.01 * math.sqrt(np.mean(t**2)))
    assert err.ape_max_m == pytest.approx(0.01 * t[-1]) and err.ape_final_m == pytest.approx(0.01 * t[-1])
    assert err.rpe_rmse_m == pytest.approx(0.02)


def test_heading_error_shows_in_rpe_not_in_ape() -> None:
    truth = _straight(np.arange(0.0, 20.0, 0.1))
    est = truth + [0.0, 0.0, 0.0, 0.05]  # right position, wrong heading: each 1 m step lands 5 cm off
    err = trajectory_error(est, truth)
    assert err is not None
    assert err.ape_rmse_m == pytest.approx(0.0, abs=1e-12)
    assert err.rpe_rmse_m == pytest.approx(2.0 * math.sin(0.025), rel=1e-6)  # |R(0.05) d - d| for |d| = 1 m


def test_a_faster_truth_is_matched_to_the_estimate_stamps() -> None:
    t_est = np.arange(0.0, 20.0, 0.1)
    est = _straight(t_est) + [0.0, 0.0, 0.1, 0.0]
    truth = _straight(np.arange(0.0, 20.0, 0.02) + 0.004)  # 50 Hz, stamps 4 ms off the estimate's
    err = trajectory_error(est, truth)
    assert err is not None and err.poses == len(t_est)
    # nearest truth pose is 4 ms (2 mm of travel along x) from each estimate stamp
    assert err.ape_rmse_m == pytest.approx(math.hypot(0.1, SPEED * 0.004), rel=1e-6)


def test_estimate_outside_the_truth_span_is_not_compared() -> None:
    truth = _straight(np.arange(0.0, 10.0, 0.1))
    est = _straight(np.arange(0.0, 20.0, 0.1))
    est[100:, 2] = 5.0  # a wild estimate after the truth stops: not judged against nothing
    err = trajectory_error(est, truth)
    assert err is not None and err.poses == 100 and err.ape_max_m == pytest.approx(0.0, abs=1e-12)


def test_truth_without_yaw_borrows_the_estimate_heading() -> None:
    t = np.arange(0.0, 20.0, 0.1)
    est = _straight(t)
    est[:, 3] = 0.3  # a heading the truth cannot contradict
    est[:, 2] += 0.01 * t
    err = trajectory_error(est, _straight(t, yaw=False))
    assert err is not None
    assert err.rpe_rmse_m == pytest.approx(0.02)  # the displacement error alone, no invented heading error


def test_degenerate_inputs() -> None:
    t = np.arange(0.0, 5.0, 0.1)
    truth = _straight(t)
    assert trajectory_error(truth[:1], truth) is None
    assert trajectory_error(truth, truth[:1]) is None
    assert trajectory_error(_straight(t + 100.0), truth) is None  # no stamps in common
    standing = np.column_stack((t, np.zeros_like(t), np.zeros_like(t), np.zeros_like(t)))
    err = trajectory_error(standing + [0.0, 0.1, 0.0, 0.0], standing)
    assert err is not None and err.ape_rmse_m == pytest.approx(0.1) and err.distance_m == 0.0
    assert math.isnan(err.ape_rmse_pct) and math.isnan(err.rpe_rmse_m)
    short = trajectory_error(truth, truth)  # 2.45 m: RPE has segments
    assert short is not None and short.rpe_rmse_m == pytest.approx(0.0, abs=1e-9)
