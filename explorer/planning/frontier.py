"""Nearest-frontier exploration, the classic baseline (Yamauchi 1997), on the same planning grid.

A frontier cell is a free planning cell next to an unknown one. Frontier cells are grouped into
8-connected clusters; clusters smaller than the robot are noise at wall ends and are skipped. The chosen
frontier is the one with the shortest *path* (not straight-line) distance from the robot. Straight-line
distance is a lower bound on path length, so clusters are planned to in order of straight-line distance
and the search stops as soon as the next lower bound exceeds the best path found: exact, with few A*
calls when the nearest frontier is nearby.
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
    """The reachable frontier with the shortest path from ``robot_xy``, or None when none is left."""
    p = params if params is not None else FrontierParams()
    min_cells = max(1, int(round(p.min_cluster_size / costmap.resolution)))
    h, w = costmap.blocked.shape
    cy, cx = costmap.to_cell(np.asarray(robot_xy, dtype=np.float64))
    yy, xx = np.ogrid[:h, :w]
    near = ((yy - cy) ** 2 + (xx - cx) ** 2) * costmap.resolution**2 < p.min_distance**2
    clusters = frontier_clusters(costmap, min_cells, near)
    if not clusters:
        return None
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
    bound = np.hypot(points[:, 0] - robot_xy[0], points[:, 1] - robot_xy[1])
    best: Frontier | None = None
    for i in np.argsort(bound, kind="stable")[:p.max_queries]:
        if best is not None and bound[i] >= best.path.length:
            break
        path = plan(costmap, robot_xy, points[i], planner)
        if path is not None and (best is None or path.length < best.path.length):
            best = Frontier(point=points[i], path=path, size=int(sizes[i]))
    return best
