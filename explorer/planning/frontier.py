"""Nearest-frontier exploration, the classic baseline (Yamauchi 1997), on the same planning grid.

A frontier cell is a free planning cell next to an unknown one. Frontier cells are grouped into
8-connected clusters; clusters smaller than the robot are noise at wall ends and are skipped. The chosen
frontier is the one with the shortest *path* (not straight-line) distance from the robot. Straight-line
distance is a lower bound on path length, so clusters are planned to in order of straight-line distance
and the search stops as soon as the next lower bound exceeds the best path found: exact, with few A*
calls when the nearest frontier is nearby.

A frontier the planner finds no path to is not the end of exploration, and neither is running out of A*
calls (``max_queries``) before a reachable one is found: :func:`search_frontiers` reports both, the
frontiers that failed (the caller parks them until the map near them changes, and excludes them
meanwhile) and how many were left untried (a later selection tries those). No reachable frontier is
left only when a search finds none and leaves none untried.

The frontier being pursued is kept while it is still a frontier the planner reaches (``prefer``), as
Yamauchi's robot drives to its frontier until it gets there. Choosing afresh at every re-plan lets two
frontiers at about the same distance take turns for ever: each leg driven towards one makes the other
the nearer by path (path lengths are measured on the pulled path, A* minimises weighted costs; past the
planner's pull horizon, 12 m, on the raw cells, which reads long), and the
robot shuttles between them without reaching either (measured: a generated office, seed 2, 1400 such
switches in 6000 cycles).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from explorer.planning.path import Costmap, Path, PlannerParams, plan


@dataclass(frozen=True)
class FrontierParams:
    """Nearest-frontier settings (ours).

    :ivar min_cluster_size: a frontier narrower than this is ignored (m). 0.6 m: about the P3-DX width
        (0.425 m) plus margin; narrower gaps into unknown space cannot take the robot anyway.
    :ivar exclude_radius: frontiers within this of an excluded point (a frontier already reached or given
        up) are skipped (m). 1.0 m, the waypoint-reached radius.
    :ivar min_distance: frontier cells nearer the robot than this are ignored (m). 1.0 m, the target
        reached radius: a nearer frontier would count as reached the moment it is chosen. The unknown
        arc right behind a robot with a 180 deg scanner then shows as a frontier 1 m behind it.
    :ivar max_queries: at most this many A* calls per selection; the rest keep their straight-line order.
    """

    min_cluster_size: float = 0.6
    exclude_radius: float = 1.0
    min_distance: float = 1.0
    max_queries: int = 20


@dataclass(frozen=True)
class Frontier:
    """The chosen frontier.

    :ivar point: world (x, y) of the cluster's cell nearest to its centroid.
    :ivar path: the planned path from the robot to it.
    :ivar size: number of planning cells in the cluster.
    """

    point: np.ndarray
    path: Path
    size: int


@dataclass(frozen=True)
class FrontierSearch:
    """What one frontier search found.

    :ivar best: the reachable frontier with the shortest path, or None.
    :ivar failed: (F, 2) frontier points the planner found no path to.
    :ivar untried: frontiers not planned to because ``max_queries`` ran out first (0 when the search
        ended on the distance bound or tried them all).
    """

    best: Frontier | None
    failed: np.ndarray
    untried: int


def frontier_clusters(costmap: Costmap, min_cells: int = 1, ignore: np.ndarray | None = None) -> list[np.ndarray]:
    """Frontier clusters as arrays (K_i, 2) of planning cells ``(iy, ix)``, each of >= ``min_cells`` cells.

    :param ignore: bool (h, w) of cells that may not be frontier cells.
    """
    free = costmap.known & ~costmap.blocked
    if ignore is not None:
        free &= ~ignore
    unknown = ~costmap.known
    pad = np.pad(unknown, 1, constant_values=True)
    touches = pad[:-2, 1:-1] | pad[2:, 1:-1] | pad[1:-1, :-2] | pad[1:-1, 2:]
    frontier = free & touches
    labels, n = ndimage.label(frontier, structure=np.ones((3, 3), dtype=bool))
    if n == 0:
        return []
    iy, ix = np.nonzero(labels)
    lab = labels[iy, ix]
    order = np.argsort(lab, kind="stable")
    iy, ix, lab = iy[order], ix[order], lab[order]
    bounds = np.searchsorted(lab, np.arange(1, n + 2))
    out = []
    for k in range(n):
        a, b = bounds[k], bounds[k + 1]
        if b - a >= min_cells:
            out.append(np.stack([iy[a:b], ix[a:b]], axis=-1))
    return out


def nearest_frontier(costmap: Costmap, robot_xy: np.ndarray, exclude: np.ndarray | None = None,
                     params: FrontierParams | None = None,
                     planner: PlannerParams | None = None) -> Frontier | None:
    """The reachable frontier with the shortest path from ``robot_xy`` among the ``max_queries`` nearest,
    or None (see :func:`search_frontiers` for whether that means none is left)."""
    return search_frontiers(costmap, robot_xy, exclude, params, planner).best


def search_frontiers(costmap: Costmap, robot_xy: np.ndarray, exclude: np.ndarray | None = None,
                     params: FrontierParams | None = None, planner: PlannerParams | None = None,
                     prefer: np.ndarray | None = None) -> FrontierSearch:
    """Search for the nearest reachable frontier from ``robot_xy``, skipping those within
    ``exclude_radius`` of a point of ``exclude``; see :class:`FrontierSearch` for what it reports.

    :param prefer: the frontier pursued so far: the frontier within ``exclude_radius`` of it is chosen
        whenever a path reaches it, however near the others are (see the module notes).
    """
    p = params if params is not None else FrontierParams()
    min_cells = max(1, int(round(p.min_cluster_size / costmap.resolution)))
    h, w = costmap.blocked.shape
    cy, cx = costmap.to_cell(np.asarray(robot_xy, dtype=np.float64))
    yy, xx = np.ogrid[:h, :w]
    near = ((yy - cy) ** 2 + (xx - cx) ** 2) * costmap.resolution**2 < p.min_distance**2
    clusters = frontier_clusters(costmap, min_cells, near)
    if not clusters:
        return FrontierSearch(None, np.zeros((0, 2)), 0)
    reps = []
    for cells in clusters:
        centroid = cells.mean(axis=0)
        reps.append(cells[np.argmin(((cells - centroid) ** 2).sum(axis=1))])
    points = costmap.to_world(np.array(reps))
    sizes = np.array([len(c) for c in clusters])
    if exclude is not None and len(exclude):
        ex = np.asarray(exclude, dtype=np.float64).reshape(-1, 2)
        d2 = ((points[:, None, :] - ex[None, :, :]) ** 2).sum(axis=-1)
        keep = ~(d2 <= p.exclude_radius**2).any(axis=1)
        points, sizes = points[keep], sizes[keep]
    failed = []
    if prefer is not None and len(points):
        d = np.hypot(points[:, 0] - prefer[0], points[:, 1] - prefer[1])
        j = int(np.argmin(d))
        if d[j] <= p.exclude_radius:
            path = plan(costmap, robot_xy, points[j], planner)
            if path is not None:
                return FrontierSearch(Frontier(point=points[j], path=path, size=int(sizes[j])), np.zeros((0, 2)), 0)
            failed.append(points[j])
            points, sizes = np.delete(points, j, axis=0), np.delete(sizes, j)
    bound = np.hypot(points[:, 0] - robot_xy[0], points[:, 1] - robot_xy[1])
    best: Frontier | None = None
    order = np.argsort(bound, kind="stable")
    untried = 0
    for k, i in enumerate(order):
        if best is not None and bound[i] >= best.path.length:
            break
        if k == p.max_queries:
            untried = len(order) - k
            break
        path = plan(costmap, robot_xy, points[i], planner)
        if path is None:
            failed.append(points[i])
        elif best is None or path.length < best.path.length:
            best = Frontier(point=points[i], path=path, size=int(sizes[i]))
    return FrontierSearch(best, np.array(failed).reshape(-1, 2), untried)
