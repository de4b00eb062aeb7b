"""IDLE equations (1) and (2) against hand-computed values, and monotonic in each distance."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from explorer.mapping.occupancy import OccupancyGrid
from explorer.planning.idle import IdleParams, distance_term, idle_scores, map_information


def _hand_distance_term(d: float, l1: float = 5.0, l2: float = 10.0) -> float:
    return math.tanh(math.exp((d / l1) ** 2) / math.exp((l2 / l1) ** 2)) * l2


def test_distance_term_matches_the_formula_and_the_fact_sheet_shape():
    for d, expected in [(0.0, 0.18), (5.0, 0.50), (7.0, 1.3), (8.0, 2.3), (9.0, 4.4), (10.0, 7.6), (11.0, 9.8)]:
        got = float(distance_term(np.array([d]))[0])
        assert math.isclose(got, _hand_distance_term(d), rel_tol=1e-12)
        assert abs(got - expected) < 0.06
    assert math.isclose(float(distance_term(np.array([500.0]))[0]), 10.0)  # saturates, no overflow


def test_information_is_the_window_mean_of_0_1_5_values():
    p = IdleParams(kernel_cells=3)
    grid = OccupancyGrid()
    grid.ensure_contains(-5, -5, 5, 5)
    c = grid.world_to_cell(np.array([0.01, 0.01]))
    grid.log_odds[c[0] - 1:c[0] + 2, c[1] - 1:c[1] + 2] = -2.0  # 9 free cells
    grid.log_odds[c[0], c[1]] = 3.0  # centre occupied
    info = map_information(grid, np.array([[0.01, 0.01]]), p)
    assert math.isclose(float(info[0]), (8 * 1 + 5) / 9)
    assert float(map_information(grid, np.array([[3.0, 3.0]]), p)[0]) == 0.0  # all unknown
    # Outside the grid counts as unknown.
    assert float(map_information(grid, np.array([[100.0, 100.0]]), p)[0]) == 0.0


def test_score_is_the_sum_of_the_three_terms():
    grid = OccupancyGrid()
    grid.ensure_contains(-5, -5, 5, 5)
    cand = np.array([[3.0, 4.0]])
    score = idle_scores(cand, np.array([0.0, 0.0]), np.array([3.0, 10.0]), grid)
    assert math.isclose(float(score[0]), _hand_distance_term(5.0) + 6.0 + 1.0)  # unknown -> exp(0)


def test_information_is_capped_at_50():
    grid = OccupancyGrid()
    grid.ensure_contains(-5, -5, 5, 5)
    grid.log_odds[:] = 3.0  # all obstacles: exp(5) > 50
    score = idle_scores(np.array([[0.0, 0.0]]), np.array([0.0, 0.0]), np.array([0.0, 0.0]), grid)
    assert math.isclose(float(score[0]), _hand_distance_term(0.0) + 50.0)


_GRID = OccupancyGrid()
_GRID.ensure_contains(-20, -20, 20, 20)


@given(st.floats(0, 30), st.floats(0, 30), st.floats(-3.1, 3.1), st.floats(-10, 10), st.floats(-10, 10))
def test_score_grows_with_each_distance(d_small, extra, bearing, gx, gy):
    """Moving the robot away (fixed goal, candidate) or the goal away (fixed robot) never lowers the score."""
    cand = np.array([[1.0, 2.0]])
    u = np.array([math.cos(bearing), math.sin(bearing)])
    goal = np.array([gx, gy])
    near_robot, far_robot = cand[0] + d_small * u, cand[0] + (d_small + extra) * u
    s_near = idle_scores(cand, near_robot, goal, _GRID)[0]
    s_far = idle_scores(cand, far_robot, goal, _GRID)[0]
    assert s_far >= s_near - 1e-9
    robot = np.array([0.0, 0.0])
    g_near, g_far = cand[0] + d_small * u, cand[0] + (d_small + extra) * u
    assert idle_scores(cand, robot, g_far, _GRID)[0] >= idle_scores(cand, robot, g_near, _GRID)[0] - 1e-9


def _random_grid(seed: int) -> OccupancyGrid:
    grid = OccupancyGrid()
    grid.ensure_contains(-3, -3, 3, 3)
    rng = np.random.default_rng(seed)
    grid.log_odds[:] = rng.choice(np.array([-2.0, -0.3, 0.0, 0.3, 0.62, 0.7, 3.0], np.float32), grid.shape)
    return grid


def test_fast_information_equals_the_direct_window_sum():
    from explorer.planning.idle import map_information_direct
    for seed in range(3):
        grid = _random_grid(seed)
        rng = np.random.default_rng(10 + seed)
        ox, oy = grid.origin
        h, w = grid.shape
        # Points all over the grid, at its edges (windows cut by the border) and outside it.
        pts = np.concatenate([rng.uniform([ox, oy], [ox + w * 0.05, oy + h * 0.05], (500, 2)),
                              rng.uniform([ox - 1, oy - 1], [ox + 0.5, oy + w * 0.05 + 1], (100, 2))])
        for k in (1, 7, 15, 21):
            p = IdleParams(kernel_cells=k)
            assert np.array_equal(map_information(grid, pts, p), map_information_direct(grid, pts, p))
        odd = IdleParams(unknown_value=0.3, free_value=1.7, obstacle_value=4.2)
        assert np.allclose(map_information(grid, pts, odd), map_information_direct(grid, pts, odd), rtol=1e-12)
