"""POI rules on hand-built scans: the gaps, far free space and openings they must find, and no more."""

from __future__ import annotations

import math

import numpy as np

from explorer.planning.poi import (PoiParams, extract_pois, far_free_space_pois, laser_gap_pois,
                                   opening_pois, path_poi)
from p3dx_driver.lasers.scan import Scan

ANGLES = np.deg2rad(np.arange(720) / 4.0 - 90.0)  # GDAE's fused scan: 720 beams, 0.25 deg
P = PoiParams()


def test_laser_gap_between_two_walls_at_different_depths():
    r = np.full(720, 2.0)
    r[400:] = 5.0  # a jump of 3 m at beam 400
    pois = laser_gap_pois(ANGLES, r, P)
    assert pois.shape == (1, 2)
    assert math.isclose(pois[0, 0], ANGLES[400]) and math.isclose(pois[0, 1], 3.5)


def test_small_jumps_and_far_or_missing_readings_make_no_gap():
    r = np.full(720, 2.0)
    r[100:] = 3.4  # 1.4 m: under the 1.5 m threshold
    r[300:] = 9.0  # beyond 8.5 m
    r[500:] = np.inf
    assert len(laser_gap_pois(ANGLES, r, P)) == 0


def test_far_free_space_run_gives_a_poi_at_4m_on_its_centre():
    r = np.full(720, 2.0)
    r[200:260] = 6.0  # 60 beams = 15 deg of far readings
    pois = far_free_space_pois(ANGLES, r, P)
    assert pois.shape == (1, 2)
    assert math.isclose(pois[0, 0], 0.5 * (ANGLES[200] + ANGLES[259]))
    assert pois[0, 1] == 4.0


def test_narrow_far_run_or_no_return_run_is_not_far_free_space():
    r = np.full(720, 2.0)
    r[200:230] = 6.0  # 30 beams: too narrow
    r[400:500] = np.inf  # no return breaks the rule
    assert len(far_free_space_pois(ANGLES, r, P)) == 0


def test_opening_seen_through_no_return_readings():
    r = np.full(720, 3.0)
    r[300:380] = np.inf  # 80 beams = 20 deg with no return
    r[299], r[380] = 2.5, 4.0
    pois = opening_pois(ANGLES, r, P)
    assert pois.shape == (1, 2)
    assert math.isclose(pois[0, 0], 0.5 * (ANGLES[299] + ANGLES[380]))
    assert pois[0, 1] == 2.5  # the nearer bounding hit


def test_opening_at_the_scan_edge_or_too_narrow_is_not_used():
    r = np.full(720, 3.0)
    r[:100] = np.inf  # touches the first beam: no bounding hit
    r[400:440] = np.inf  # 40 beams = 10 deg: under 12.5 deg
    assert len(opening_pois(ANGLES, r, P)) == 0


def test_extract_pois_places_points_in_the_map_frame():
    r = np.full(720, 2.0)
    r[360:] = 4.0  # a 2 m gap, not far enough for the far-free-space rule
    scan = Scan(0.0, ANGLES, r, 0.05, 10.0)
    pois = extract_pois(scan, (1.0, 2.0, math.pi / 2))
    assert pois.shape == (1, 2)
    # beam 360 points along the laser's x, which faces +y in the map
    assert np.allclose(pois[0], [1.0, 2.0 + 3.0], atol=1e-9)


def test_path_poi_is_the_first_point_past_the_lookahead():
    path = np.stack([np.arange(0, 10, 0.5), np.zeros(20)], -1)
    assert np.allclose(path_poi(path, np.array([0.0, 0.0])), [4.5, 0.0])
    short = path[:6]  # ends at 2.5 m: more than 1.5 m away, so the last point
    assert np.allclose(path_poi(short, np.array([0.0, 0.0])), [2.5, 0.0])
    assert path_poi(path[:3], np.array([0.0, 0.0])) is None  # ends within 1.5 m
