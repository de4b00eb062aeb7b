"""Grid path planning in place of GDAE's move_base global planner.

GDAE reads move_base's global plan to backtrack: a POI behind the robot or behind a wall is reached by
following the plan, not by pointing the local policy at it (fact sheet 3.8). We plan on our own map.

Why a coarse planning grid: a 100 m x 100 m map at 0.05 m has 4 M cells, and even a C A* needs about half
a second on it on a small CPU; at 0.2 m (250 k cells) it needs a few tens of milliseconds, and the path
is string-pulled afterwards anyway. The coarse grid is a *sampled configuration space*: a coarse cell is
blocked when an occupied fine cell lies within the robot radius of the coarse cell's centre, so a door
that fits the robot stays open (a max-pool followed by inflation would close an 0.8 m door at 0.2 m).

The search is ``pyastar2d`` (C++ A*, 8-connected). Its diagonal steps cost the same as straight ones, so
raw paths may zig-zag; string pulling with a line-of-sight test on the same blocked grid removes that,
and path lengths are measured on the pulled polyline in metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pyastar2d

from explorer.mapping.occupancy import OccupancyGrid
from p3dx_driver.errors import ConfigError


@dataclass(frozen=True)
class PlannerParams:
    """Planner settings.

    :ivar robot_radius: inflation radius (m). P3-DX footprint radius 250 mm (AriaCoda ``p3dx-sh.p``) plus
        5 cm (ours) for the sampling error of the coarse configuration space (<= 0.035 m) and half a map cell.
    :ivar plan_resolution: planning cell (m); a whole multiple of the map resolution. Ours: 0.2 m, the
        coarsest grid that still resolves a 0.8 m door for a 0.3 m radius, chosen by measurement.
    :ivar unknown_cost: cost factor of crossing an unknown cell (free = 1). Ours: 2.0, so known corridors
        are preferred but a POI in unseen space is still reachable (move_base's ``allow_unknown`` default
        is true); ``math.inf`` makes unknown space impassable.
    :ivar snap_radius: how far a blocked start or goal is moved to the nearest free planning cell (m).
        Ours: 0.6 m; the robot brushing a wall, or a POI placed at a laser gap next to one, still plans.
    """

    robot_radius: float = 0.30
    plan_resolution: float = 0.2
    unknown_cost: float = 2.0
    snap_radius: float = 0.6

    def __post_init__(self) -> None:
        if self.robot_radius < 0 or self.plan_resolution <= 0 or self.snap_radius < 0:
            raise ConfigError("robot_radius and snap_radius must be >= 0, plan_resolution > 0")
        if not self.unknown_cost >= 1.0:
            raise ConfigError(f"unknown_cost must be >= 1 (or inf), got {self.unknown_cost!r}")


@dataclass(frozen=True)
class Costmap:
    """The planning grid derived from one map snapshot.

    :ivar blocked: bool (h, w), ``[iy, ix]`` row 0 at the bottom: centre within the robot radius of an
        occupied map cell.
    :ivar sight_blocked: bool (h, w): centre within robot radius + half a cell diagonal of an occupied
        cell. Line-of-sight tests use it, so any point of a clear segment keeps the full robot radius.
    :ivar occupied: bool (h, w): some map cell of the block is occupied (walls, not inflated).
    :ivar known: bool (h, w): some map cell of the block has been observed.
    :ivar weights: float32 (h, w) A* step costs: 1 free, ``unknown_cost`` unknown, inf blocked.
    :ivar resolution: planning cell (m).
    :ivar origin: world (x, y) of the lower-left corner of cell [0, 0].
    :ivar unknown_cost: the cost factor unknown cells were given.
    """

    blocked: np.ndarray
    sight_blocked: np.ndarray
    occupied: np.ndarray
    known: np.ndarray
    weights: np.ndarray
    resolution: float
    origin: tuple[float, float]
    unknown_cost: float

    def to_cell(self, xy: np.ndarray) -> np.ndarray:
        """Planning cells ``(iy, ix)`` (int64, (..., 2)) of world points (..., 2); not clipped."""
        p = np.asarray(xy, dtype=np.float64)
        ix = np.floor((p[..., 0] - self.origin[0]) / self.resolution)
        iy = np.floor((p[..., 1] - self.origin[1]) / self.resolution)
        return np.stack([iy, ix], axis=-1).astype(np.int64)

    def to_world(self, ij: np.ndarray) -> np.ndarray:
        """World centres (x, y) of planning cells ``(iy, ix)`` (..., 2)."""
        c = np.asarray(ij, dtype=np.float64)
        return np.stack([self.origin[0] + (c[..., 1] + 0.5) * self.resolution,
                         self.origin[1] + (c[..., 0] + 0.5) * self.resolution], axis=-1)

    def inside(self, ij: np.ndarray) -> np.ndarray:
        """Bool (...,): planning cells inside the grid."""
        c = np.asarray(ij)
        h, w = self.blocked.shape
        return (c[..., 0] >= 0) & (c[..., 0] < h) & (c[..., 1] >= 0) & (c[..., 1] < w)


@dataclass(frozen=True)
class Path:
    """A planned path.

    :ivar cells: world centres (N, 2) of the raw A* cells, start first.
    :ivar waypoints: world points (M, 2), string-pulled: start, corners, goal; consecutive ones are in
        line of sight on the costmap.
    :ivar length: length of the waypoint polyline (m).
    """

    cells: np.ndarray
    waypoints: np.ndarray
    length: float


def build_costmap(grid: OccupancyGrid, params: PlannerParams | None = None) -> Costmap:
    """Sample the robot's configuration space of ``grid`` on the planning lattice.

    :raises ConfigError: when ``plan_resolution`` is not a whole multiple of the map resolution.
    """
    p = params if params is not None else PlannerParams()
    res = grid.resolution
    factor = round(p.plan_resolution / res)
    if factor < 1 or not math.isclose(factor * res, p.plan_resolution, rel_tol=1e-6):
        raise ConfigError(f"plan_resolution {p.plan_resolution} m is not a multiple of the map's {res} m")
    occupied = grid.occupied_mask()
    known = grid.free_mask() | occupied
    h, w = occupied.shape
    hc, wc = -(-h // factor), -(-w // factor)
    if (hc * factor, wc * factor) != (h, w):
        occupied = np.pad(occupied, ((0, hc * factor - h), (0, wc * factor - w)))
        known = np.pad(known, ((0, hc * factor - h), (0, wc * factor - w)))
    # Pool occupancy into sub-cells of half a planning cell, then test the sub-cells whose centres lie
    # within the robot radius of each planning cell's centre: 4x fewer offsets than on the fine grid, at a
    # position error of at most half a sub-cell diagonal (0.035 m at 0.05 m / 0.2 m).
    sub = factor // 2 if factor % 2 == 0 else 1
    pooled = _pool_any(occupied, sub)
    k = factor // sub  # sub-cells per planning cell edge
    sub_res = sub * res
    sight_radius = p.robot_radius + p.plan_resolution / math.sqrt(2.0)
    reach = int(math.ceil(sight_radius / sub_res)) + 1
    padded = np.pad(pooled, reach)
    blocked = np.zeros((hc, wc), dtype=bool)
    ring = np.zeros((hc, wc), dtype=bool)
    for u in range(-reach, k + reach):
        du = (u + 0.5 - k / 2) * sub_res
        for v in range(-reach, k + reach):
            dv = (v + 0.5 - k / 2) * sub_res
            d2 = du * du + dv * dv
            if d2 <= p.robot_radius**2:
                blocked |= padded[reach + u: reach + u + hc * k: k, reach + v: reach + v + wc * k: k]
            elif d2 <= sight_radius**2:
                ring |= padded[reach + u: reach + u + hc * k: k, reach + v: reach + v + wc * k: k]
    known_c = _pool_any(known, factor)
    occupied_c = _pool_any(pooled, k)
    weights = np.where(known_c, np.float32(1.0), np.float32(p.unknown_cost)).astype(np.float32)
    weights[blocked] = np.inf
    ox, oy = grid.origin
    return Costmap(blocked=blocked, sight_blocked=blocked | ring, occupied=occupied_c, known=known_c, weights=weights, resolution=p.plan_resolution, origin=(ox, oy),
                   unknown_cost=p.unknown_cost)


def _pool_any(mask: np.ndarray, factor: int) -> np.ndarray:
    """Block-wise OR by ``factor`` (shape must divide), by ORing strided views: far cheaper than
    ``reshape(...).any(axis=(1, 3))`` on a 4 M-cell grid. Powers of two go in 2x2 steps."""
    out = mask
    while factor > 1:
        f = 2 if factor % 2 == 0 else factor
        nxt = out[0::f, 0::f].copy()
        for a in range(f):
            for b in range(f):
                if a or b:
                    nxt |= out[a::f, b::f]
        out, factor = nxt, factor // f
    return out


def segment_clear(costmap: Costmap, a: np.ndarray, b: np.ndarray, *, known_only: bool) -> bool:
    """Whether the robot can follow the straight segment a -> b (world, m): no cell on it is within the
    robot radius of a wall (:attr:`Costmap.sight_blocked`).

    With ``known_only`` it must also cross no unknown cell: that is "free line of sight on our map".
    Cells outside the costmap count as unknown. Sampled every half cell; a corner clipped between samples lies inside the inflation margin.
    """
    return bool(segments_clear(costmap, np.asarray(a, float)[None], np.asarray(b, float)[None],
                               known_only=known_only)[0])


def segments_clear(costmap: Costmap, a: np.ndarray, b: np.ndarray, *, known_only: bool) -> np.ndarray:
    """Vectorised :func:`segment_clear` for segments ``a[i] -> b[i]`` ((N, 2) each); bool (N,)."""
    return _segments_avoid(costmap, costmap.sight_blocked, a, b, known_only=known_only)


def _segments_avoid(costmap: Costmap, mask: np.ndarray, a: np.ndarray, b: np.ndarray, *,
                    known_only: bool) -> np.ndarray:
    """Bool (N,): segments ``a[i] -> b[i]`` that cross no True cell of ``mask`` (and, with
    ``known_only``, no unknown or outside cell)."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 2)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 2)
    if len(a) == 0:
        return np.zeros(0, dtype=bool)
    n = int(math.ceil(float(np.max(np.hypot(*(b - a).T))) / (0.5 * costmap.resolution))) + 1
    t = np.linspace(0.0, 1.0, n + 1)
    pts = a[:, None, :] + (b - a)[:, None, :] * t[None, :, None]
    ij = costmap.to_cell(pts)
    inside = costmap.inside(ij)
    iy, ix = np.where(inside, ij[..., 0], 0), np.where(inside, ij[..., 1], 0)
    bad = mask[iy, ix] & inside
    if known_only:
        bad |= ~inside | ~costmap.known[iy, ix]
    return ~bad.any(axis=1)


def is_free(costmap: Costmap, xy: np.ndarray) -> bool:
    """Whether world point ``xy`` lies in a planning cell inside the grid that is not blocked."""
    c = costmap.to_cell(np.asarray(xy, dtype=np.float64))
    return bool(costmap.inside(c)) and not bool(costmap.blocked[c[0], c[1]])


def snap_to_free(costmap: Costmap, xy: np.ndarray, radius: float) -> np.ndarray | None:
    """The planning cell ``(iy, ix)`` nearest to ``xy`` that is inside, not blocked, within ``radius``,
    and reachable from ``xy`` in a straight line without crossing a wall (never the far side of one)."""
    p = np.asarray(xy, dtype=np.float64)
    c = costmap.to_cell(p)
    r = int(math.ceil(radius / costmap.resolution))
    dy, dx = np.mgrid[-r:r + 1, -r:r + 1]
    cand = np.stack([dy.ravel() + c[0], dx.ravel() + c[1]], axis=-1)
    d2 = (dy.ravel() ** 2 + dx.ravel() ** 2).astype(float)
    ok = costmap.inside(cand) & (d2 * costmap.resolution**2 <= max(radius, 0.0) ** 2)
    cand, d2 = cand[ok], d2[ok]
    ok = ~costmap.blocked[cand[:, 0], cand[:, 1]]
    cand, d2 = cand[ok], d2[ok]
    if len(cand) == 0:
        return None
    if d2.min() == 0.0:
        return cand[np.argmin(d2)]
    order = np.argsort(d2, kind="stable")
    cand = cand[order]
    own = costmap.occupied.copy()
    if costmap.inside(c):
        own[c[0], c[1]] = False  # the robot's own block may hold a wall cell it is brushing
    reach = _segments_avoid(costmap, own, np.repeat(p[None], len(cand), axis=0), costmap.to_world(cand),
                            known_only=False)
    return cand[int(np.argmax(reach))] if reach.any() else None


def string_pull(costmap: Costmap, points: np.ndarray) -> np.ndarray:
    """Shorten a cell path to the points where it must turn (greedy farthest line of sight).

    Only turning cells are candidates, which keeps this to a few vectorised tests per corner. Legs are
    tested against the same configuration space A* searched (:attr:`Costmap.blocked`), so a leg is as
    safe as the cells it replaces; the stricter sight mask is for choosing what the robot aims at. Unknown
    cells may be crossed only where ``unknown_cost`` made them as cheap as free ones (weights all 1);
    otherwise a pulled segment must stay in known space or on the raw path.
    """
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) <= 2:
        return pts.copy()
    d = np.diff(pts, axis=0)
    turn = np.any(d[1:] != d[:-1], axis=1)
    keys = np.concatenate([[0], np.nonzero(turn)[0] + 1, [len(pts) - 1]])
    cand = pts[keys]
    known_only = costmap.unknown_cost > 1.0
    out = [cand[0]]
    i = 0
    while i < len(cand) - 1:
        # Look ahead in growing windows: a long straight corridor costs a few tests, not one per corner.
        best, lo, span = i + 1, i + 2, 8
        while lo < len(cand):
            js = np.arange(lo, min(lo + span, len(cand)))
            ok = _segments_avoid(costmap, costmap.blocked, np.repeat(cand[i][None], len(js), axis=0),
                                 cand[js], known_only=known_only)
            if not ok.any():
                break
            best = int(js[np.nonzero(ok)[0].max()])
            if best != js[-1]:
                break
            lo, span = js[-1] + 1, span * 2
        out.append(cand[best])
        i = best
    return np.array(out)


def plan(costmap: Costmap, start: np.ndarray, goal: np.ndarray, params: PlannerParams | None = None) -> Path | None:
    """Shortest path start -> goal (world, m) on ``costmap``, or None when the goal is unreachable.

    A blocked start or goal is first moved to the nearest free cell within ``snap_radius``; the path still
    begins at ``start`` and ends at ``goal`` in the returned waypoints only when those are free.
    """
    p = params if params is not None else PlannerParams()
    s = snap_to_free(costmap, start, p.snap_radius)
    g = snap_to_free(costmap, goal, p.snap_radius)
    if s is None or g is None:
        return None
    if s[0] == g[0] and s[1] == g[1]:
        cells = s[None, :]
    else:
        cells = pyastar2d.astar_path(costmap.weights, (int(s[0]), int(s[1])), (int(g[0]), int(g[1])),
                                     allow_diagonal=True)
        if cells is None:
            return None
    world = costmap.to_world(cells)
    pulled = string_pull(costmap, world)
    start_xy, goal_xy = np.asarray(start, dtype=np.float64), np.asarray(goal, dtype=np.float64)
    if is_free(costmap, start_xy):
        pulled[0] = start_xy
    if is_free(costmap, goal_xy):
        pulled[-1] = goal_xy
    length = float(np.sum(np.hypot(*np.diff(pulled, axis=0).T))) if len(pulled) > 1 else 0.0
    return Path(cells=world, waypoints=pulled, length=length)
