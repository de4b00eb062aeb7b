"""The state contract: shapes, normalisation, no-return handling, sector min-pooling, batch == single path."""

from __future__ import annotations

import math

import numpy as np
import pytest

from explorer.policy import state as sc
from p3dx_driver.errors import PolicyError
from p3dx_driver.lasers.scan import Scan

ANGLES = np.radians(np.arange(-90, 91, 1.0))  # 181 beams, 1 deg, like the simulator


def scan_of(ranges: np.ndarray, angles: np.ndarray = ANGLES) -> Scan:
    return Scan(stamp=0.0, angles=angles, ranges=np.asarray(ranges, dtype=np.float64), range_min=0.15, range_max=12.0)


def test_layout_and_shapes() -> None:
    assert sc.STATE_DIM == 25 == len(sc.STATE_LAYOUT)
    pooler = sc.SectorPooler(ANGLES)
    sectors = pooler(np.full((7, ANGLES.size), 3.0))
    assert sectors.shape == (7, sc.N_SECTORS) and sectors.dtype == np.float32
    s = sc.build_state(sectors, np.ones(7), np.zeros(7), np.zeros((7, 2)))
    assert s.shape == (7, sc.STATE_DIM) and s.dtype == np.float32
    one = sc.state_from_scan(scan_of(np.full(ANGLES.size, 3.0)), np.zeros(3), np.array([1.0, 0.0]), np.zeros(2))
    assert one.shape == (sc.STATE_DIM,)


def test_normalisation() -> None:
    s = sc.build_state(np.full(sc.N_SECTORS, 3.5), np.array(2.5), np.array(math.pi / 2), np.array([0.25, -0.5]))
    np.testing.assert_allclose(s[: sc.N_SECTORS], 0.5)
    assert s[20] == pytest.approx(0.5)  # 2.5 m / 5 m
    assert s[21] == pytest.approx(0.0, abs=1e-7) and s[22] == pytest.approx(1.0)
    assert s[23] == pytest.approx(0.5) and s[24] == pytest.approx(-0.5)
    far = sc.build_state(np.full(sc.N_SECTORS, 50.0), np.array(40.0), np.array(0.0), np.array([9.0, -9.0]))
    assert far[:20].max() == 1.0 and far[20] == 1.0 and far[23] == 1.0 and far[24] == -1.0


def test_no_return_becomes_max_range() -> None:
    r = np.full(ANGLES.size, np.inf)
    r[::3] = np.nan
    s = sc.state_from_scan(scan_of(r), np.zeros(3), np.array([1.0, 0.0]), np.zeros(2))
    np.testing.assert_array_equal(s[: sc.N_SECTORS], 1.0)
    np.testing.assert_array_equal(sc.clean_ranges(np.array([np.inf, -np.inf, np.nan, 9.0, 2.0])), [7, 7, 7, 7, 2])


def test_sector_min_pooling_on_hand_built_scan() -> None:
    r = np.full(ANGLES.size, 6.0)
    r[0] = 0.7  # -90 deg: sector 0
    r[45 + 4] = 1.4  # -41 deg: sector 5 (-45..-36 deg)
    r[90] = 2.1  # 0 deg, on the boundary: the sector to its left (10)
    r[89] = np.inf  # -1 deg: no return, cannot hide anything
    r[180] = 3.5  # +90 deg: the last sector
    sectors = sc.SectorPooler(ANGLES)(r)
    want = np.full(sc.N_SECTORS, 6.0)
    want[[0, 5, 10, 19]] = [0.7, 1.4, 2.1, 3.5]
    np.testing.assert_allclose(sectors, want, rtol=1e-6)
    # beams behind the robot are ignored
    wide = np.radians(np.arange(-180, 180, 1.0))
    rw = np.full(wide.size, 5.0)
    rw[(wide < -math.pi / 2 - 1e-9) | (wide > math.pi / 2 + 1e-9)] = 0.3
    np.testing.assert_allclose(sc.SectorPooler(wide)(rw), 5.0)


def test_denser_scanner_same_contract() -> None:
    dense = np.radians(np.arange(-90, 90.001, 0.5))  # 720 beams/rev
    r = np.where(np.abs(np.degrees(dense) - 30) < 0.3, 1.0, 6.0)
    sectors = sc.SectorPooler(dense)(r)
    assert sectors[13] == pytest.approx(1.0) and np.sum(sectors < 6) == 1  # 30 deg is sector 13 (27..36)


def test_batch_and_single_paths_agree() -> None:
    rng = np.random.default_rng(3)
    pooler = sc.SectorPooler(ANGLES)
    for _ in range(20):
        r = rng.uniform(0.2, 9.0, ANGLES.size)
        r[rng.random(ANGLES.size) < 0.1] = np.inf
        pose = np.array([rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-np.pi, np.pi)])
        wp = rng.uniform(-5, 5, 2)
        prev = np.array([rng.uniform(0, 0.5), rng.uniform(-1, 1)])
        single = sc.state_from_scan(scan_of(r), pose, wp, prev)
        d, b = sc.waypoint_in_robot_frame(pose[None], wp[None])
        batch = sc.build_state(pooler(r[None]), d, b, prev[None])[0]
        np.testing.assert_array_equal(single, batch)
        # the bearing really is in the robot frame
        dx, dy = wp - pose[:2]
        ahead = math.cos(pose[2]) * dx + math.sin(pose[2]) * dy
        left = -math.sin(pose[2]) * dx + math.cos(pose[2]) * dy
        assert single[21] == pytest.approx(ahead / math.hypot(dx, dy), abs=1e-6)
        assert single[22] == pytest.approx(left / math.hypot(dx, dy), abs=1e-6)


def test_scan_not_covering_front_is_refused() -> None:
    with pytest.raises(PolicyError, match="empty"):
        sc.SectorPooler(np.radians(np.arange(-45, 45, 1.0)))
    with pytest.raises(PolicyError, match="increasing"):
        sc.SectorPooler(ANGLES[::-1])
