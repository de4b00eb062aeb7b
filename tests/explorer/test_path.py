"""Planner: doors stay open, walls are respected, paths are pulled tight; frontier on the same grid."""

from __future__ import annotations

import numpy as np

from explorer.mapping.occupancy import OccupancyGrid
from explorer.planning.frontier import nearest_frontier
from explorer.planning.path import (PlannerParams, block_min, build_costmap, plan, segment_clear, segments_clear,
                                    snap_to_free, with_robot_spot_free)


def _room_with_door(door: float) -> OccupancyGrid:
    """10 m x 6 m of known free space split at x = 5 by a wall with a door of ``door`` m at y in [3, 3+door]."""
    grid = OccupancyGrid()
    grid.ensure_contains(0, 0, 10, 6)
    cell = grid.world_to_cell
    a, b = cell(np.array([0.0, 0.0])), cell(np.array([10.0, 6.0]))
    grid.log_odds[a[0]:b[0], a[1]:b[1]] = -2.0
    grid.log_odds[a[0]:b[0], a[1]:a[1] + 2] = 3.0
    grid.log_odds[a[0]:b[0], b[1] - 2:b[1]] = 3.0
    grid.log_odds[a[0]:a[0] + 2, a[1]:b[1]] = 3.0
    grid.log_odds[b[0] - 2:b[0], a[1]:b[1]] = 3.0
    w = cell(np.array([5.0, 0.0]))[1]
    grid.log_odds[a[0]:b[0], w:w + 2] = 3.0
    d0, d1 = cell(np.array([0.0, 3.0]))[0], cell(np.array([0.0, 3.0 + door]))[0]
    grid.log_odds[d0:d1, w:w + 2] = -2.0
    return grid


def test_path_goes_through_a_door_the_robot_fits():
    cm = build_costmap(_room_with_door(0.8))
    path = plan(cm, np.array([2.0, 1.0]), np.array([8.0, 1.0]))
    assert path is not None
    assert np.allclose(path.waypoints[0], [2.0, 1.0]) and np.allclose(path.waypoints[-1], [8.0, 1.0])
    at_wall = path.cells[np.abs(path.cells[:, 0] - 5.05) < 0.15]
    assert np.all((at_wall[:, 1] > 3.0) & (at_wall[:, 1] < 3.8))
    assert 6.0 < path.length < 9.5  # pulled: near the straight-line detour, not a zig-zag
    assert len(path.waypoints) <= 8  # start, a few corners through the door, goal
    # Every leg keeps the clearance from the walls.
    legs = segments_clear(cm, path.waypoints[:-1], path.waypoints[1:], known_only=False)
    assert legs.all()


def test_a_door_narrower_than_the_robot_is_closed():
    cm = build_costmap(_room_with_door(0.40))  # narrower than the body: closed
    assert plan(cm, np.array([2.0, 1.0]), np.array([8.0, 1.0])) is None


def test_doors_of_065_m_are_open_wherever_they_fall_on_the_lattice():
    """A 0.65 m door is 13 map cells, but a map aligned to the start pose may show it as 12 (0.60 m) at
    any offset against the 0.1 m planning lattice: every such door stays open."""
    for door in (0.60, 0.65, 0.70):
        for shift in (0.0, 0.05):
            grid = _room_with_door(door)
            if shift:
                grid = _room_with_door(door)
                cell = grid.world_to_cell
                w = cell(np.array([5.0, 0.0]))[1]
                d0 = cell(np.array([0.0, 3.0]))[0]
                n = int(round(door / grid.resolution))
                grid.log_odds[d0:d0 + n + 1, w:w + 2] = -2.0  # the door one cell higher up
                grid.log_odds[d0, w:w + 2] = 3.0
            path = plan(build_costmap(grid), np.array([2.0, 1.0]), np.array([8.0, 1.0]))
            assert path is not None, (door, shift)


def test_default_planner_is_the_p3dx_footprint_planner():
    from p3dx_driver.params import KNOWN_ROBOTS

    derived = PlannerParams.for_footprint(KNOWN_ROBOTS["p3dx-sh"].footprint)
    assert derived == PlannerParams()
    assert derived.robot_radius - 0.025 - 0.2125 > 0.02  # the body's side keeps 2 cm from a wall cell
    assert derived.tight_radius > KNOWN_ROBOTS["p3dx-sh"].footprint.circumradius


def test_unknown_space_is_traversable_or_not_per_parameter():
    grid = OccupancyGrid()
    grid.ensure_contains(0, 0, 10, 6)  # all unknown
    assert plan(build_costmap(grid), np.array([1.0, 1.0]), np.array([8.0, 5.0])) is not None
    blocked = build_costmap(grid, PlannerParams(unknown_cost=float("inf")))
    assert plan(blocked, np.array([1.0, 1.0]), np.array([8.0, 5.0])) is None


def test_line_of_sight_on_known_space():
    grid = _room_with_door(0.8)
    cm = build_costmap(grid)
    assert segment_clear(cm, np.array([1.0, 1.0]), np.array([4.0, 5.0]), known_only=True)
    assert not segment_clear(cm, np.array([1.0, 1.0]), np.array([8.0, 1.0]), known_only=False)


def test_nearest_frontier_is_nearest_by_path_not_by_straight_line():
    grid = _room_with_door(0.8)
    a = grid.world_to_cell(np.array([0.0, 0.0]))
    # Open two holes into unknown space: one right behind the wall from the robot (2 m straight, long way
    # round), one farther in straight line but directly reachable.
    near_wall = grid.world_to_cell(np.array([6.0, 1.0]))
    grid.log_odds[near_wall[0] - 8:near_wall[0] + 8, near_wall[1]:near_wall[1] + 8] = 0.0
    open_side = grid.world_to_cell(np.array([1.5, 5.0]))
    grid.log_odds[open_side[0]:a[0] + 200, open_side[1] - 8:open_side[1] + 8] = 0.0
    cm = build_costmap(grid)
    f = nearest_frontier(cm, np.array([4.0, 1.0]))
    assert f is not None and f.point[0] < 5.0


# ---------------------------------------------------------------------- clearance and the incremental costmap
from scipy.spatial import cKDTree  # noqa: E402

from explorer.mapping.occupancy import MapperParams  # noqa: E402
from p3dx_driver.lasers.scan import Scan  # noqa: E402
from p3dx_driver.sim.map_file import OccupancyMap  # noqa: E402
from p3dx_driver.sim.world import World  # noqa: E402

CELL_HALF = 0.025  # half a 0.05 m map cell


def _corner_map() -> OccupancyGrid:
    """12 m x 8 m of known free space with sharp corners everywhere: thin wall ends, an L, a staircase
    diagonal wall, single-cell pillars and a narrow door."""
    grid = OccupancyGrid()
    grid.ensure_contains(0, 0, 12, 8)
    cell = grid.world_to_cell
    a, b = cell(np.array([0.0, 0.0])), cell(np.array([12.0, 8.0]))
    lo = grid.log_odds
    lo[a[0]:b[0], a[1]:b[1]] = -2.0

    def box(x0, y0, x1, y1):
        c0, c1 = cell(np.array([x0, y0])), cell(np.array([x1, y1]))
        lo[c0[0]:c1[0] + 1, c0[1]:c1[1] + 1] = 3.0

    box(0, 0, 12, 0.05), box(0, 7.95, 12, 8), box(0, 0, 0.05, 8), box(11.95, 0, 12, 8)
    box(3.0, 0, 3.05, 5.0)  # a thin wall with a sharp end at (3, 5)
    box(5.0, 3.0, 5.05, 8.0)  # one from the top, ending at (5, 3)
    box(7.0, 2.0, 9.0, 2.05), box(8.95, 2.0, 9.0, 4.0)  # an L
    for k in range(30):  # a staircase wall from (6.5, 5) to (8, 6.5): corners at every step
        x, y = 6.5 + 0.05 * k, 5.0 + 0.05 * k
        box(x, y, x, y)
    for x, y in [(10.0, 5.0), (10.4, 5.35), (9.8, 6.6), (1.5, 3.0)]:  # single-cell pillars
        box(x, y, x, y)
    box(9.5, 0.05, 9.55, 0.9), box(9.5, 1.75, 9.55, 2.0)  # a 0.85 m door near the L
    return grid


def _occupied_centres(grid: OccupancyGrid) -> np.ndarray:
    ij = np.argwhere(grid.occupied_mask())
    return grid.cell_to_world(ij)


def _min_clearance(points: np.ndarray, tree: cKDTree, centres: np.ndarray) -> tuple[float, float]:
    """(to occupied cell centres, to occupied cell squares) over ``points``."""
    d, _ = tree.query(points)
    near = tree.query_ball_point(points, d + 2 * CELL_HALF)
    to_square = min(float(np.min(np.hypot(np.maximum(np.abs(centres[n, 0] - p[0]) - CELL_HALF, 0.0),
                                           np.maximum(np.abs(centres[n, 1] - p[1]) - CELL_HALF, 0.0))))
                    for p, n in zip(points, near))
    return float(d.min()), to_square


def _dense(waypoints: np.ndarray, step: float = 0.005) -> np.ndarray:
    pts = [waypoints[:1]]
    for a, b in zip(waypoints[:-1], waypoints[1:]):
        n = max(int(np.ceil(np.hypot(*(b - a)) / step)), 1)
        pts.append(a + (b - a) * np.linspace(0.0, 1.0, n + 1)[1:, None])
    return np.concatenate(pts)


def test_planned_paths_keep_the_clearance_at_sharp_corners():
    grid = _corner_map()
    params = PlannerParams()
    cm = build_costmap(grid, params)
    centres = _occupied_centres(grid)
    tree = cKDTree(centres)
    rng = np.random.default_rng(3)
    free = np.argwhere(~cm.blocked & cm.known)
    worst_centre = worst_square = np.inf
    planned = 0
    # Pairs where the earlier planner (coarse line of sight) passed 0.245 m from a corner, then random ones.
    pairs = [((3.5, 5.3), (10.097, 4.764)), ((6.5, 6.1), (10.715, 5.139)), ((8.1, 1.7), (4.751, 3.711))]
    for _ in range(40):
        start = cm.to_world(free[rng.integers(len(free))])  # a free planning cell's centre
        pairs.append((start, cm.to_world(free[rng.integers(len(free))]) + rng.uniform(-0.1, 0.1, 2)))
    for start, goal in pairs:
        path = plan(cm, np.array(start), np.array(goal), params)
        if path is None or len(path.waypoints) < 2:
            continue
        planned += 1
        c, s = _min_clearance(_dense(path.waypoints), tree, centres)
        worst_centre, worst_square = min(worst_centre, c), min(worst_square, s)
    assert planned >= 35
    assert worst_centre >= params.clearance - 1e-9  # from occupied cell centres
    # ... hence at least clearance - half a cell diagonal from every point of every occupied cell, which
    # leaves the P3-DX's half width (0.2125 m) and a margin on each side
    assert worst_square >= params.clearance - 0.05 * np.sqrt(0.5) - 1e-9 > 0.2125


def test_segment_test_is_exact_against_brute_force():
    grid = _corner_map()
    cm = build_costmap(grid)
    centres = _occupied_centres(grid)
    tree = cKDTree(centres)
    rng = np.random.default_rng(4)
    a = rng.uniform([0.3, 0.3], [11.7, 7.7], (300, 2))
    b = a + rng.normal(0.0, 1.5, (300, 2))
    got = segments_clear(cm, a, b, known_only=False)
    for i in range(len(a)):
        d = tree.query(_dense(np.stack([a[i], b[i]]), 0.002))[0].min()
        if abs(d - cm.clearance) > 0.003:  # away from ties (the brute force samples every 2 mm)
            assert got[i] == (d >= cm.clearance), (a[i], b[i], d)
    assert 0 < got.sum() < len(got)


def _costmaps_equal(x, y) -> None:
    for name in ("blocked", "occupied", "known", "weights", "fine_occupied", "fine_near", "wall_near", "wall_deep"):
        assert np.array_equal(getattr(x, name), getattr(y, name)), name
    assert x.origin == y.origin


def test_incremental_costmap_equals_a_build_from_scratch():
    occ = np.zeros((int(16 / 0.05), int(24 / 0.05)), np.int8)
    for x0, y0, x1, y1 in [(0, 0, 24, 0.1), (0, 15.9, 24, 16), (0, 0, 0.1, 16), (23.9, 0, 24, 16),
                           (10, 5, 10.1, 11.1), (5, 5, 10.1, 5.1), (14, 2, 14.1, 9), (17, 10, 21, 10.1)]:
        occ[int(y0 / 0.05):int(np.ceil(y1 / 0.05)), int(x0 / 0.05):int(np.ceil(x1 / 0.05))] = 100
    world = World.from_map(OccupancyMap(occ, 0.05, (0.0, 0.0, 0.0)))
    angles = np.linspace(-np.pi / 2, np.pi / 2, 181)
    grid = OccupancyGrid(MapperParams(chunk_cells=64))  # small chunks: the grid grows often
    earlier = None
    for k, pose in enumerate([(2, 2, 0.3), (4, 3, 1.2), (7, 8, 0.0), (12, 8, -0.5), (16, 4, 2.0),
                              (20, 12, 3.0), (22, 14, -2.0), (8, 13, -1.0)]):
        r = np.asarray(world.ranges(np.array(pose, float), angles, 10.0), dtype=np.float64)
        grid.update(Scan(0.0, angles, r, 0.05, 10.0), pose)
        if k == 4:  # a direct write, announced
            grid.log_odds[40:60, 40:44] = 3.0
            grid.mark_dirty((40, 60, 40, 44))
        if k % 2:  # let changes pile up between some builds
            continue
        inc = build_costmap(grid)
        _costmaps_equal(inc, build_costmap(grid, incremental=False))
        # the block lattice and the sight codes are kept in step, never recomputed whole
        assert np.array_equal(inc.block_weights(4), block_min(inc.weights, 4))
        scratch = build_costmap(grid, incremental=False)
        assert np.array_equal(inc.sight_code, scratch.sight_code)
        if earlier is not None:
            assert earlier.blocked is not inc.blocked  # an earlier snapshot is never modified
        earlier = inc
    _costmaps_equal(build_costmap(grid), build_costmap(grid, incremental=False))
    assert build_costmap(grid) is build_costmap(grid)  # nothing changed: the cached costmap


def test_clearance_must_fit_a_diagonal_step():
    import pytest
    from p3dx_driver.errors import ConfigError
    with pytest.raises(ConfigError):
        PlannerParams(robot_radius=0.26, clearance=0.26)


def _half_known_building() -> OccupancyGrid:
    """A generated office building's true map with its upper half unknown again: paths through unknown
    space, doors of 0.65-0.8 m, and pairs that only the unknown half connects."""
    from explorer.building_tasks import true_grid
    from p3dx_driver.sim.buildings import training_building

    grid = true_grid(training_building(5))
    h = grid.log_odds.shape[0]
    grid.log_odds[h // 2:, :] = 0.0
    return grid


def test_the_two_level_search_finds_a_path_exactly_when_the_single_level_one_does():
    """Random pairs over a half-known building: the block lattice never loses a path (it is optimistic,
    and a failed band falls back to the full search), and the band keeps paths near the shortest."""
    grid = _half_known_building()
    two = PlannerParams(exact_search_cells=0)  # two levels however small the map
    one = PlannerParams(coarse_factor=0)
    cm = build_costmap(grid, two)
    rng = np.random.default_rng(4)
    free = np.argwhere(~cm.blocked)
    pairs = cm.to_world(free[rng.choice(len(free), size=(60, 2))])
    found = 0
    for a, b in pairs:
        p2, p1 = plan(cm, a, b, two), plan(build_costmap(grid, one), a, b, one)
        assert (p2 is None) == (p1 is None), (a, b)
        if p1 is not None:
            found += 1
            assert p2.length <= 1.1 * p1.length + 0.3, (a, b, p2.length, p1.length)
            assert segments_clear(cm, p2.waypoints[1:-1], p2.waypoints[2:], known_only=False).all()
    assert found >= 30


def test_a_small_map_is_searched_on_one_level():
    """Up to ``exact_search_cells`` the plan is the single-level search's, the shortest."""
    grid = _half_known_building()
    cm = build_costmap(grid)
    assert cm.weights.size <= PlannerParams().exact_search_cells
    one = PlannerParams(coarse_factor=0)
    rng = np.random.default_rng(9)
    free = np.argwhere(~cm.blocked)
    for a, b in cm.to_world(free[rng.choice(len(free), size=(10, 2))]):
        p_default, p_one = plan(cm, a, b), plan(build_costmap(grid, one), a, b, one)
        assert (p_default is None) == (p_one is None)
        if p_one is not None:
            np.testing.assert_array_equal(p_default.cells, p_one.cells)


def test_an_enclosed_target_is_refused_by_the_block_search():
    """A target walled in: the block lattice has no path, which proves the planning lattice has none."""
    grid = _room_with_door(0.8)
    cell = grid.world_to_cell
    a, b = cell(np.array([7.0, 1.0])), cell(np.array([9.0, 2.5]))
    grid.log_odds[a[0]:b[0], a[1]:b[1]] = 3.0
    grid.log_odds[a[0] + 4:b[0] - 4, a[1] + 4:b[1] - 4] = -2.0  # a sealed 1.6 m x 1.1 m box of free space
    grid.mark_dirty((a[0], b[0], a[1], b[1]))
    two = PlannerParams(exact_search_cells=0)
    cm = build_costmap(grid, two)
    assert plan(cm, np.array([2.0, 1.0]), np.array([8.0, 1.75]), two) is None
    assert plan(cm, np.array([2.0, 1.0]), np.array([8.0, 4.0]), two) is not None


def test_a_robot_standing_in_a_pocket_of_the_costmap_is_snapped_out_of_it():
    """Clutter in a ring 0.3 m round the robot, open over 60 deg on one side: inflation leaves the robot's
    own planning cell free but enclosed (a pocket, as beside a pillar it has squeezed past). Every plan
    from it would fail, so the start is snapped through the opening to the free space beyond, and the
    plan to the far corner of the room succeeds."""
    grid = _room_with_door(1.0)
    robot = np.array([2.55, 3.05])
    iy, ix = np.mgrid[0:grid.log_odds.shape[0], 0:grid.log_odds.shape[1]]
    res, (ox, oy) = grid.resolution, grid.origin
    centres = np.stack([ox + (ix + 0.5) * res, oy + (iy + 0.5) * res], -1)
    rel = centres - robot
    r, a = np.hypot(rel[..., 0], rel[..., 1]), np.arctan2(rel[..., 1], rel[..., 0])
    grid.log_odds[(r >= 0.28) & (r <= 0.33) & (np.abs(a) > np.radians(30))] = 3.0
    costmap = build_costmap(grid, PlannerParams())
    c = costmap.to_cell(robot)
    assert not costmap.blocked[c[0], c[1]]
    assert costmap.blocked[c[0] - 1:c[0] + 2, c[1] - 1:c[1] + 2].sum() == 8  # a one-cell pocket
    snapped = snap_to_free(costmap, robot, PlannerParams().snap_radius)
    assert snapped is not None and costmap.to_world(snapped[None])[0][0] > robot[0] + 0.3  # out through the opening
    assert plan(costmap, robot, np.array([0.5, 0.5])) is not None


def test_where_the_robot_stands_is_free_to_plans_from_there():
    """A 0.45 m door is closed on the costmap (its jambs' cell centres are 0.5 m apart, under twice the
    0.26 m radius), but a robot standing in it fits there: with its spot freed, it plans to either side,
    as it could not before; a robot on free ground gets the costmap back unchanged."""
    grid = _room_with_door(0.45)
    p = PlannerParams()
    base = build_costmap(grid, p)
    robot = np.array([5.05, 3.225])
    c = base.to_cell(robot)
    assert base.blocked[c[0], c[1]]
    sides = (np.array([2.0, 1.0]), np.array([8.0, 1.0]))
    assert not all(plan(base, robot, side, p) is not None for side in sides)
    freed = with_robot_spot_free(base, robot, p.robot_radius, p.tight_cost)
    assert all(plan(freed, robot, side, p) is not None for side in sides)
    assert not (freed.blocked & ~base.blocked).any()  # it only unblocks
    assert not (base.occupied & ~freed.blocked).any()  # never a cell holding a wall
    assert with_robot_spot_free(base, np.array([2.0, 1.0]), p.robot_radius, p.tight_cost) is base


def test_the_block_search_finds_a_route_exactly_when_a_star_does_and_within_its_inflation():
    """Weighted A* on random lattices of free (1), unknown (2) and blocked cells, against pyastar2d's
    plain A*: a route exactly when it finds one, and one at most the inflation (2) times dearer."""
    import pyastar2d

    from explorer.planning.path import _block_route

    rng = np.random.default_rng(12)
    found = 0
    for _ in range(40):
        weights = rng.choice(np.array([1.0, 2.0, np.inf], dtype=np.float32), size=(40, 50), p=[0.35, 0.4, 0.25])
        (sy, sx), (gy, gx) = rng.integers(0, 40, 2), rng.integers(0, 40, 2)
        weights[sy, sx] = weights[gy, gx] = 1.0
        best = pyastar2d.astar_path(weights, (int(sy), int(sx)), (int(gy), int(gx)), allow_diagonal=True)
        route = _block_route(weights, sy, sx, gy, gx, 2.0)
        assert (route is None) == (best is None)
        if best is None:
            continue
        found += 1
        assert tuple(route[0]) == (sy, sx) and tuple(route[-1]) == (gy, gx)
        assert np.all(np.abs(np.diff(route, axis=0)).max(axis=1) == 1)  # 8-connected steps
        cost = float(weights[route[1:, 0], route[1:, 1]].sum())
        assert np.isfinite(cost) and cost <= 2.0 * float(weights[best[1:, 0], best[1:, 1]].sum()) + 1e-6
    assert found >= 10


def test_the_unseen_continuation_of_a_wall_costs_more_than_open_unknown_space():
    """A wall seen up to y = 4.6 m; past its seen end the map is unknown. An unknown cell within the
    tight band of the seen end (where the wall most likely goes on) costs unknown + tight + the
    unknown-tight surcharge; open unknown space keeps the plain unknown cost; known cells are unchanged."""
    grid = _room_with_door(0.8)
    cell = grid.world_to_cell
    lo, hi = cell(np.array([4.4, 4.6])), cell(np.array([5.4, 6.0]))
    grid.log_odds[lo[0]:hi[0], lo[1]:hi[1]] = 0.0  # unknown: the wall's end was never seen
    probes = np.array([[5.05, 4.88],  # unknown, 0.3 m from the last seen wall cell: tight
                       [5.0, 5.5],  # unknown, open
                       [5.0, 3.4],  # known, in the door: tight
                       [3.0, 3.0]])  # known, open
    for extra in (0.0, 2.0):
        p = PlannerParams(unknown_tight_cost=extra)
        cm = build_costmap(grid, p)
        weights = [float(cm.weights[i, j]) for i, j in cm.to_cell(probes)]
        assert weights == [p.unknown_cost + p.tight_cost + extra, p.unknown_cost, 1 + p.tight_cost, 1.0]
    # the default charges it: a hospital_narrow plan slipped round such an end instead of taking a door
    assert PlannerParams().unknown_tight_cost == 2.0
