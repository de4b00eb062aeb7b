"""IDLE: the information-based, distance-limited score that picks the next waypoint (lowest wins).

Equation (1) of the paper scores a candidate c seen from robot position p with global goal g as

    h(c) = tanh( exp((d(p, c) / l1)^2) / exp((l2 / l1)^2) ) * l2  +  d(c, g)  +  exp(I(c))

The first term is the reason the heuristic is "distance limited": the local policy was trained on goals a
few metres away, so candidates within about l1 cost almost nothing and ones beyond l2 cost l2. The second
pulls towards the goal. The third is the map information of equation (2), the mean cell value over a
k x k window centred on c, with unknown 0, free 1, obstacle 5: all-unknown surroundings give exp(0) = 1,
all-free e, obstacles up to the cap, so candidates that border unexplored space and keep off walls win.

The window sums over our own occupancy grid; cells outside the grid are unknown (0), which is what they
are. Normalising by k^2 (the paper's window size) therefore equals counting them as unknown. The released
IDLE.py divides by 1 + (number of in-map cells) and loops over offsets -k/2 .. k/2-1 (a 14 x 14 window
for k = 15); we use the centred k x k window the equation describes.

Speed: a window is summed by counting its free and occupied cells (two comparisons per gathered cell)
rather than building a value per cell; nothing is cached, so a score never lags the map.
:func:`map_information_direct` is the plain computation it must equal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from explorer.mapping.occupancy import OccupancyGrid
from p3dx_driver.errors import ConfigError


@dataclass(frozen=True)
class IdleParams:
    """IDLE parameters, defaults from reiniscimurs/IDLE-heuristic ``IDLE.py``.

    :ivar l1: inner distance limit (m): candidates nearer than this are nearly free. 5 m.
    :ivar l2: outer distance limit (m): the distance term saturates at l2 beyond it. 10 m.
    :ivar kernel_cells: window edge k in cells of our grid (odd). IDLE's 15 px; on our 0.05 m grid the
        window is 0.75 m across (IDLE's example map had 0.1 m cells, 1.5 m).
    :ivar unknown_value: value of an unknown cell. 0.
    :ivar free_value: value of a known free cell. 1.
    :ivar obstacle_value: value of an occupied cell. 5.
    :ivar information_cap: upper bound on exp(I). 50 (``min(50, exp(...))`` in IDLE.py).
    :ivar map_term: include exp(I) (off: the score without the map, a baseline).
    """

    l1: float = 5.0
    l2: float = 10.0
    kernel_cells: int = 15
    unknown_value: float = 0.0
    free_value: float = 1.0
    obstacle_value: float = 5.0
    information_cap: float = 50.0
    #: Whether the score has the map-information term exp(I): off, it is GDAE's released heuristic
    #: (distance term and distance to goal only), a campaign baseline.
    map_term: bool = True

    def __post_init__(self) -> None:
        if not (self.l1 > 0 and self.l2 > 0):
            raise ConfigError("l1 and l2 must be positive")
        if self.kernel_cells < 1 or self.kernel_cells % 2 == 0:
            raise ConfigError(f"kernel_cells must be a positive odd number, got {self.kernel_cells!r}")


#: exp() argument above which tanh(exp(.)) is 1.0 in float64: keeps far candidates from overflowing.
_EXP_ARG_LIMIT = 40.0


def distance_term(d_robot: np.ndarray, params: IdleParams | None = None) -> np.ndarray:
    """tanh(exp((d/l1)^2) / exp((l2/l1)^2)) * l2 for robot-to-candidate distances ``d_robot`` (m)."""
    p = params if params is not None else IdleParams()
    d = np.asarray(d_robot, dtype=np.float64)
    arg = np.minimum((d / p.l1) ** 2 - (p.l2 / p.l1) ** 2, _EXP_ARG_LIMIT)
    return np.tanh(np.exp(arg)) * p.l2


def map_information(grid: OccupancyGrid, points: np.ndarray, params: IdleParams | None = None) -> np.ndarray:
    """Equation (2): mean cell value over the k x k window centred on each point (K, 2) -> (K,).

    Equal to :func:`map_information_direct`: windows inside the grid are gathered as flat indices and
    valued with arithmetic on the two exclusive masks; windows reaching past the grid edge go the
    direct way."""
    p = params if params is not None else IdleParams()
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    half = p.kernel_cells // 2
    h, w = grid.shape
    ij = grid.world_to_cell(pts)
    inside = (ij[:, 0] >= half) & (ij[:, 0] < h - half) & (ij[:, 1] >= half) & (ij[:, 1] < w - half)
    out = np.empty(len(pts), dtype=np.float64)
    if inside.any():
        off = np.arange(-half, half + 1)
        flat_off = (off[:, None] * w + off[None, :]).ravel()
        centre = ij[inside, 0] * w + ij[inside, 1]
        lo = np.take(grid.log_odds.ravel(), centre[:, None] + flat_off[None, :])
        n_free = (lo < grid.free_log_odds).view(np.uint8).sum(axis=1, dtype=np.int64)
        n_occ = (lo > grid.occupied_log_odds).view(np.uint8).sum(axis=1, dtype=np.int64)
        n_unknown = p.kernel_cells**2 - n_free - n_occ
        total = n_free * p.free_value + n_occ * p.obstacle_value + n_unknown * p.unknown_value
        out[inside] = total / float(p.kernel_cells**2)
    if not inside.all():
        out[~inside] = map_information_direct(grid, pts[~inside], p)
    return out


def map_information_direct(grid: OccupancyGrid, points: np.ndarray,
                           params: IdleParams | None = None) -> np.ndarray:
    """Equation (2) computed directly from the log-odds: the reference :func:`map_information` equals."""
    p = params if params is not None else IdleParams()
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    half = p.kernel_cells // 2
    off = np.arange(-half, half + 1)
    ij = grid.world_to_cell(pts)
    h, w = grid.shape
    iy = ij[:, 0, None] + off[None, :]  # (K, k)
    ix = ij[:, 1, None] + off[None, :]
    y_in, x_in = (iy >= 0) & (iy < h), (ix >= 0) & (ix < w)
    flat = (np.clip(iy, 0, max(h - 1, 0)) * w)[:, :, None] + np.clip(ix, 0, max(w - 1, 0))[:, None, :]
    lo = grid.log_odds.ravel()[flat] if grid.log_odds.size else np.zeros(flat.shape, dtype=np.float32)
    values = (np.where(lo > grid.occupied_log_odds, p.obstacle_value, p.unknown_value)
              + np.where(lo < grid.free_log_odds, p.free_value - p.unknown_value, 0.0))
    inside = y_in[:, :, None] & x_in[:, None, :]
    total = np.where(inside, values, p.unknown_value).sum(axis=(1, 2))
    return total / float(p.kernel_cells**2)


def idle_scores(candidates: np.ndarray, robot_xy: np.ndarray, goal_xy: np.ndarray, grid: OccupancyGrid,
                params: IdleParams | None = None) -> np.ndarray:
    """Equation (1) for each candidate (K, 2): distance term + distance to goal + exp(information)."""
    p = params if params is not None else IdleParams()
    c = np.asarray(candidates, dtype=np.float64).reshape(-1, 2)
    d_robot = np.hypot(c[:, 0] - robot_xy[0], c[:, 1] - robot_xy[1])
    d_goal = np.hypot(c[:, 0] - goal_xy[0], c[:, 1] - goal_xy[1])
    if not p.map_term:
        return distance_term(d_robot, p) + d_goal
    info = np.minimum(np.exp(map_information(grid, c, p)), p.information_cap)
    return distance_term(d_robot, p) + d_goal + info


def best_candidate(scores: np.ndarray) -> int | None:
    """Index of the lowest score (first on ties), or None when there are no candidates."""
    return int(np.argmin(scores)) if len(scores) else None

