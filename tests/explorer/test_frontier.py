"""The frontier search: what it reports beyond the nearest frontier, and that it keeps the one pursued."""

from __future__ import annotations

import math

import numpy as np

from explorer.mapping.occupancy import OccupancyGrid
from explorer.planning.frontier import FrontierParams, search_frontiers
from explorer.planning.path import PlannerParams, build_costmap
from p3dx_driver.sim.map_file import FREE, OCCUPIED, UNKNOWN, OccupancyMap

RES = 0.05


def _costmap(free, walls=(), planner: PlannerParams | None = None):
    """The planning grid of a 16 m x 6 m map: unknown but for the ``free`` and ``walls`` rectangles."""
    occ = np.full((int(6 / RES), int(16 / RES)), UNKNOWN, np.int8)
    for rects, value in ((free, FREE), (walls, OCCUPIED)):
        for x0, y0, x1, y1 in rects:
            occ[int(round(y0 / RES)):int(round(y1 / RES)), int(round(x0 / RES)):int(round(x1 / RES))] = value
    return build_costmap(OccupancyGrid.from_occupancy_map(OccupancyMap(occ, RES, (0.0, 0.0, 0.0))), planner)


# A known corridor 2..12 x 2..4 with unseen space at both open ends: frontiers at x = 2 and x = 12.
CORRIDOR = dict(free=[(2, 2, 12, 4)], walls=[(2, 1.9, 12, 2.0), (2, 4.0, 12, 4.1)])
ROBOT = np.array([5.0, 3.0])


def test_the_nearest_frontier_by_path_is_found():
    s = search_frontiers(_costmap(**CORRIDOR), ROBOT)
    assert s.best is not None and s.best.point[0] < 3.0 and s.untried == 0 and len(s.failed) == 0


def test_the_frontier_pursued_is_kept_while_a_path_reaches_it():
    s = search_frontiers(_costmap(**CORRIDOR), ROBOT, prefer=np.array([11.6, 3.1]))
    assert s.best is not None and s.best.point[0] > 11.0  # not the nearer one at x = 2


def test_frontiers_left_untried_when_the_queries_run_out_are_counted():
    s = search_frontiers(_costmap(**CORRIDOR), ROBOT, params=FrontierParams(max_queries=0))
    assert s.best is None and s.untried == 2


def test_frontiers_no_path_reaches_are_reported():
    # The corridor's left end is closed off by a wall just inside the known part, and paths keep to
    # known space (else they would go round through the unseen space outside).
    known_only = PlannerParams(unknown_cost=math.inf)
    cm = _costmap(free=CORRIDOR["free"], walls=CORRIDOR["walls"] + [(3.0, 2.0, 3.1, 4.0)], planner=known_only)
    s = search_frontiers(cm, ROBOT, planner=known_only, prefer=np.array([2.3, 3.0]))
    assert s.best is not None and s.best.point[0] > 11.0
    assert len(s.failed) == 1 and s.failed[0][0] < 3.0
