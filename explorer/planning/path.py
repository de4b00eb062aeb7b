"""Grid path planning in place of GDAE's move_base global planner.

GDAE reads move_base's global plan to backtrack: a POI behind the robot or behind a wall is reached by
following the plan, not by pointing the local policy at it (fact sheet 3.8). We plan on our own map.

Why a coarse planning grid: a 100 m x 100 m map at 0.05 m has 4 M cells, and even a C A* needs about half
a second on it on a small CPU; at 0.2 m (250 k cells) it needs a few tens of milliseconds, and the path
is string-pulled afterwards anyway. The coarse grid is an exactly sampled *configuration space*: a coarse
cell is blocked when the centre of an occupied map cell lies closer than ``robot_radius`` to the coarse
cell's centre, so a door that fits the robot stays open (a max-pool followed by inflation would close an
0.8 m door at 0.2 m).

Clearance guarantee. Distances are to the centres of occupied map cells. Two free coarse centres at most
one diagonal step (0.28 m) apart both keep ``robot_radius`` (0.32 m) from every occupied centre, so the
straight step between them keeps sqrt(0.32^2 - 0.14^2) = 0.287 m; ``clearance`` (0.286 m, i.e. 0.25 m
from every point of an occupied 0.05 m cell) is what every leg must keep. String-pulled legs are accepted only after an exact test (:func:`segments_clear`): a fine
mask of the map cells within ``clearance`` + 0.048 m of an occupied centre finds the few samples where a
leg comes near a wall, and there the distance from each nearby occupied centre to the segment itself is
computed. A pulled path therefore keeps ``clearance`` along every leg except a first leg that starts at
the robot's own, off-lattice position.

The search is ``pyastar2d`` (C++ A*, 8-connected), but for the block lattice below, which is our own
weighted A* (numba). Its diagonal steps cost the same as straight ones, so
raw paths may zig-zag; string pulling removes that, and path lengths are measured on the pulled polyline
in metres, as far as it is pulled (``pull_horizon_m``): beyond it they include the raw cells' detour, up
to an eighth longer than the pulled path (21.75 m against 19.31 m for a 20 m open-room path).

Why the search is two-level. Unknown cells cost ``unknown_cost`` (2) but the heuristic counts 1 per
cell, so A* toward a target beyond unknown space floods most of the map, and a target that cannot be
reached floods all of it: measured in a 100 m x 100 m building, 95 ms a plan on average and the whole
cycle's p99 at 200 ms, growing with the building. So the search runs first on a block lattice
(``coarse_factor`` planning cells a side, each costing the cheapest of its cells: 16x fewer cells at 4),
then on the planning lattice inside a band of blocks around the block path. The block lattice is
optimistic: every planning path maps to a block path, so *no block path proves no planning path*, and an
unreachable target costs a block flood, not a full one. A reachable one should cost far less, but A* on
the blocks flooded too, for the same reason, so the block search inflates its heuristic by the unknown
cost (:func:`_block_route`): its route may be up to twice the cheapest, and the band search shapes the
path on the real costs. A band search that fails (the block route was
too optimistic: a wall crossing a block diagonally) falls back to the full search, so the planner
finds a path exactly when the single-level search does; it may be a little longer, as the band keeps
to the block route (``coarse_factor=0`` gives the single-level, shortest search: the benchmark tasks'
optimal lengths use it). Routes along the band are not the shortest, and that changed what IDLE did in
a dev world (see ``exact_search_cells``), so maps up to 50 m x 50 m are searched on one level, which
costs 10-30 ms there; the two levels are for the large buildings, where one level costs hundreds.

The costmap is cached on the grid and updated incrementally: only the cells near the boxes the mapper
logged since the last build are recomputed (:meth:`OccupancyGrid.changed_box`), with results identical
to a build from scratch.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, replace
from functools import cached_property

import numba
import numpy as np
import pyastar2d
from scipy import ndimage

from explorer.mapping.occupancy import OccupancyGrid
from p3dx_driver.errors import ConfigError
from p3dx_driver.sim.footprint import Footprint


#: Side margin (m) the planner keeps between the body and a wall, on top of half the footprint's width
#: and half a map cell (distances are to occupied cell centres). 0.0225 m: a 0.65 m door (0.1125 m
#: each side of a centred P3-DX) stays open even when the map, aligned to the start pose rather than the
#: building, shows it one cell narrower, at any angle to the 0.1 m planning lattice. Measured on
#: hospital_narrow: 0.32 m (the first wave's radius) closed every door under 0.8 m, and 0.275 m still
#: closed a 0.65 m door that the rotated map showed diagonally; the corners are eased toward more room
#: afterwards (``comfort_clearance``).
SIDE_MARGIN_M = 0.0225
#: Margin (m) on the footprint's circumradius within which a cell counts as tight (no room to turn).
TURN_MARGIN_M = 0.05
#: Side room (m) a path corner is eased to where there is space: a centred P3-DX's in a 0.65 m door.
COMFORT_SIDE_M = 0.1125
#: How far (m) a corner may be moved when it is eased.
EASE_MAX_M = 0.15


@dataclass(frozen=True)
class PlannerParams:
    """Planner settings. :meth:`for_footprint` derives the geometric ones from the robot's body.

    :ivar robot_radius: configuration-space radius (m): a planning cell is blocked when an occupied map
        cell's centre is closer than this to its centre. Half the footprint's width (the body drives
        through a passage along it) plus half a map cell plus :data:`SIDE_MARGIN_M`: the disc is what the
        robot needs to *pass*; turning needs more, which ``tight_radius`` prices.
    :ivar clearance: every planned leg keeps at least this from occupied map cell centres (m); the
        largest a straight or diagonal step between free cells guarantees,
        sqrt(robot_radius^2 - plan_resolution^2 / 2).
    :ivar plan_resolution: planning cell (m); a whole multiple of the map resolution. Ours: 0.1 m; at
        0.2 m a lattice cell may lie 0.1 m off a door's middle, which closes every door under 0.8 m.
    :ivar tight_radius: a free cell whose centre is closer than this to an occupied centre is tight: the
        footprint cannot turn in place there (its circumradius plus :data:`TURN_MARGIN_M`).
    :ivar tight_cost: extra step cost (on top of 1) of a tight cell, so paths keep to the middle of rooms
        and corridors where the robot can turn, and go through doors rather than along walls.
    :ivar comfort_clearance: where it can, a path corner is eased this far from occupied centres (m):
        string pulling puts corners right at wall ends with only ``clearance``, which leaves the body 3 cm
        from a door jamb, inside the supervisor's clearance band, so the robot would be stopped on the very
        line it was sent along (measured at a 1 m door of the embedded world). Half the footprint's width
        plus half a map cell plus 0.1125 m: the side room of a centred P3-DX in a 0.65 m door.
    :ivar unknown_cost: cost factor of crossing an unknown cell (free = 1). Ours: 2.0, so known corridors
        are preferred but a POI in unseen space is still reachable (move_base's ``allow_unknown`` default
        is true); ``math.inf`` makes unknown space impassable.
    :ivar unknown_tight_cost: a further step cost of an unknown cell that is tight (near an occupied one):
        the unseen continuation of a wall, where walls go on more often than they end. Ours: 2.0 (such a
        cell costs 2 + 1 + 2 = 5). Without it, a path slipped round the unseen end of a wall seen only at a
        grazing angle, as dotted cells, rather than through the open door beside the robot (measured:
        hospital_narrow task 0 drove past the goal room's door down the corridor and back, SPL 0.48; with
        it 0.85, and the dev set 0.791 to 0.803).
    :ivar snap_radius: how far a blocked start or goal is moved to the nearest free planning cell (m).
        Ours: 0.6 m; the robot brushing a wall, or a POI placed at a laser gap next to one, still plans.
    :ivar coarse_factor: planning cells a side of a block of the first search level (module notes); 0
        searches the planning lattice alone. Ours: 2. An inflated wall is at least 5 planning cells
        wide, so blocks of 2 (or 3) always leave a whole row of blocked blocks along a straight wall; at 4
        walls straddling block borders leak, and 15 of 40 band searches fell back to the full one.
    :ivar band_blocks: how many blocks either side of the block path the second level may use. Ours: 2.
    :ivar exact_search_cells: a planning grid of at most this many cells is searched on one level, the
        shortest path, whatever ``coarse_factor`` says. Ours: 250 000 (50 m x 50 m), every dev world and
        generalisation building: the band's route differs from the shortest, and in one hospital_narrow
        task that sent IDLE (and the oracle) to and fro for 600 s where the shortest routes reached in
        328 s. Above it, the two-level search keeps a plan to tens of milliseconds.
    :ivar pull_horizon_m: the path is string-pulled this far along (m) and left as raw cells beyond, which
        keep the clearance by construction. The robot replans before it drives past its look-ahead, so
        only the first legs are driven; pulling a 90 m path whole cost 64 ms of the 75 ms a plan took.
        Ours: 12 m, three look-aheads; ``math.inf`` pulls it all (the benchmark tasks' optimal lengths).
    """

    robot_radius: float = 0.26
    clearance: float = 0.2501
    plan_resolution: float = 0.1
    tight_radius: float = 0.4185
    tight_cost: float = 1.0
    comfort_clearance: float = 0.35
    unknown_cost: float = 2.0
    unknown_tight_cost: float = 2.0
    snap_radius: float = 0.6
    coarse_factor: int = 2
    band_blocks: int = 2
    exact_search_cells: int = 250_000
    pull_horizon_m: float = 12.0

    def __post_init__(self) -> None:
        if self.robot_radius < 0 or self.plan_resolution <= 0 or self.snap_radius < 0 or self.clearance < 0:
            raise ConfigError("robot_radius, clearance and snap_radius must be >= 0, plan_resolution > 0")
        if not self.unknown_cost >= 1.0:
            raise ConfigError(f"unknown_cost must be >= 1 (or inf), got {self.unknown_cost!r}")
        if self.tight_cost < 0 or self.tight_radius < 0 or self.unknown_tight_cost < 0:
            raise ConfigError("tight_cost, unknown_tight_cost and tight_radius must be >= 0")
        if self.coarse_factor < 0 or self.coarse_factor == 1 or self.band_blocks < 0 or not self.pull_horizon_m > 0:
            raise ConfigError("coarse_factor must be 0 or >= 2, band_blocks >= 0, pull_horizon_m > 0")
        if self.clearance**2 > self.robot_radius**2 - 0.5 * self.plan_resolution**2 + 1e-12:
            raise ConfigError(f"clearance {self.clearance} m is more than a diagonal step between free cells "
                              f"keeps with robot_radius {self.robot_radius} m at {self.plan_resolution} m")

    @classmethod
    def for_footprint(cls, footprint: Footprint, map_resolution: float = 0.05, **overrides) -> PlannerParams:
        """The planner for a robot of this body on a map of ``map_resolution`` cells (see the fields)."""
        res = overrides.get("plan_resolution", cls.plan_resolution)
        radius = overrides.get("robot_radius",
                               round(footprint.half_width + 0.5 * map_resolution + SIDE_MARGIN_M, 4))
        clearance = math.floor(math.sqrt(radius**2 - 0.5 * res**2) * 1e4) / 1e4
        derived = {"robot_radius": radius, "clearance": clearance,
                   "tight_radius": round(footprint.circumradius + TURN_MARGIN_M, 4),
                   "comfort_clearance": round(footprint.half_width + 0.5 * map_resolution + COMFORT_SIDE_M, 4)}
        return cls(**{**derived, **overrides})


@dataclass(frozen=True)
class Costmap:
    """The planning grid derived from one map snapshot (its arrays are never modified afterwards).

    :ivar blocked: bool (h, w), ``[iy, ix]`` row 0 at the bottom: centre closer than ``robot_radius`` to
        an occupied map cell's centre.
    :ivar occupied: bool (h, w): some map cell of the block is occupied (walls, not inflated).
    :ivar known: bool (h, w): some map cell of the block has been observed.
    :ivar weights: float32 (h, w) A* step costs: 1 free, ``unknown_cost`` unknown, inf blocked.
    :ivar resolution: planning cell (m).
    :ivar origin: world (x, y) of the lower-left corner of cell [0, 0] (also of fine cell [0, 0]).
    :ivar unknown_cost: the cost factor unknown cells were given.
    :ivar fine_occupied: bool (H, W) on the map grid: occupied map cells.
    :ivar fine_near: bool (H, W) on the map grid: cell centre within ``clearance`` + ``fine_margin`` of an
        occupied cell centre (where :func:`segments_clear` looks closer).
    :ivar fine_resolution: map cell (m).
    :ivar clearance: what :func:`segments_clear` demands (m).
    :ivar wall_near: bool (h, w): centre closer than ``clearance`` + half a cell diagonal + half the coarse
        sampling step to an occupied centre; a coarse sample outside it proves its stretch of segment clear.
    :ivar wall_deep: bool (h, w): centre closer than ``clearance`` - half a cell diagonal to an occupied
        centre; a segment through such a cell is not clear.
    """

    blocked: np.ndarray
    occupied: np.ndarray
    known: np.ndarray
    weights: np.ndarray
    resolution: float
    origin: tuple[float, float]
    unknown_cost: float
    fine_occupied: np.ndarray
    fine_near: np.ndarray
    fine_resolution: float
    clearance: float
    wall_near: np.ndarray
    wall_deep: np.ndarray
    #: (factor, :func:`block_min` of ``weights``) for the first search level, or None until needed.
    blocks: tuple[int, np.ndarray] | None = None

    def block_weights(self, factor: int) -> np.ndarray:
        """:func:`block_min` of ``weights``, kept up to date by the costmap layer when it was built with
        this factor, else computed (and kept) on first use."""
        if self.blocks is None or self.blocks[0] != factor:
            object.__setattr__(self, "blocks", (factor, block_min(self.weights, factor)))
        return self.blocks[1]

    @cached_property
    def sight_code(self) -> np.ndarray:
        """uint8 (h, w) for the coarse pass of :func:`segments_clear`: 1 deep, 2 near, 4 unknown. Computed
        once over the whole grid, then carried from snapshot to snapshot by the costmap layer, which
        recomputes only the changed box (2 ms a snapshot on a 100 m map otherwise)."""
        return _sight_code(self.wall_deep, self.wall_near, self.known)

    @property
    def fine_margin(self) -> float:
        """How far beyond ``clearance`` the fine mask reaches: half a cell diagonal plus half the
        segment sampling step, so a sample outside the mask proves the segment near it clear."""
        return self.fine_resolution * (math.sqrt(0.5) + 0.5 * _SAMPLE_STEP)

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


#: segment sampling step of :func:`segments_clear`, in map cells.
_SAMPLE_STEP = 0.5


@dataclass(frozen=True)
class Path:
    """A planned path.

    :ivar cells: world centres (N, 2) of the raw A* cells, start first.
    :ivar waypoints: world points (M, 2), string-pulled: start, corners, goal; every leg keeps
        ``clearance`` from occupied cells (a first leg from an off-lattice start excepted).
    :ivar length: length of the waypoint polyline (m); past ``pull_horizon_m`` the polyline is the raw
        cells, so the length of a long path is an over-estimate (module notes).
    """

    cells: np.ndarray
    waypoints: np.ndarray
    length: float


# ---------------------------------------------------------------------- disc dilation
def _disc_spans(radius_cells: float, factor: int, strict: bool) -> list[tuple[int, int, int]]:
    """Offsets of the map cells near a query point, as rows ``(v, lo, hi)``: cell (f*I + v, f*J + u) for
    lo <= u <= hi has its centre within ``radius_cells`` of the centre of block (I, J) of ``factor``
    cells (``<`` when ``strict``, else ``<=``)."""
    a = factor / 2.0 - 0.5
    r2 = radius_cells * radius_cells
    n = int(math.ceil(radius_cells)) + factor + 1
    spans = []
    for v in range(-n, n + 1):
        us = [u for u in range(-n, n + 1)
              if ((u - a) ** 2 + (v - a) ** 2 < r2 if strict else (u - a) ** 2 + (v - a) ** 2 <= r2)]
        if us:
            spans.append((v, min(us), max(us)))
    return spans


def _dilate(occ: np.ndarray, pad: int, factor: int, span_sets: list[list[tuple[int, int, int]]],
            out_shape: tuple[int, int]) -> list[np.ndarray]:
    """For each span set, ``out[I, J]`` = any ``occ[pad + f*I + v, pad + f*J + u]`` over its spans;
    ``occ`` must be padded enough that every index is valid. Windowed ORs along x by doubling (shared by
    the span sets), then ORs of strided rows."""
    hc, wc = out_shape
    outs = [np.zeros(out_shape, dtype=bool) for _ in span_sets]
    if hc == 0 or wc == 0:
        return outs
    max_len = max((hi - lo + 1 for spans in span_sets for _, lo, hi in spans), default=1)
    powers = {1: occ}
    p = 1
    while 2 * p <= max_len:
        prev = powers[p]
        powers[2 * p] = prev[:, :-p] | prev[:, p:]
        p *= 2
    rows: dict[tuple[int, int], np.ndarray] = {}
    for out, spans in zip(outs, span_sets):
        for v, lo, hi in spans:
            key = (lo, hi)
            if key not in rows:
                length = hi - lo + 1
                q = 1 << (length.bit_length() - 1)
                pw = powers[q]
                c0 = pad + lo
                a = pw[:, c0:c0 + factor * (wc - 1) + 1:factor]
                b = pw[:, c0 + length - q:c0 + length - q + factor * (wc - 1) + 1:factor]
                rows[key] = a | b if length != q else a
            r0 = pad + v
            out |= rows[key][r0:r0 + factor * (hc - 1) + 1:factor]
    return outs


def _region(a: np.ndarray, y0: int, y1: int, x0: int, x1: int, fill) -> np.ndarray:
    """``a[y0:y1, x0:x1]`` with indices outside ``a`` filled with ``fill``."""
    h, w = a.shape
    out = np.full((y1 - y0, x1 - x0), fill, dtype=a.dtype)
    sy0, sy1, sx0, sx1 = max(y0, 0), min(y1, h), max(x0, 0), min(x1, w)
    if sy1 > sy0 and sx1 > sx0:
        out[sy0 - y0:sy1 - y0, sx0 - x0:sx1 - x0] = a[sy0:sy1, sx0:sx1]
    return out


# ---------------------------------------------------------------------- costmap
class _CostmapLayer:
    """The costmap of one grid for one :class:`PlannerParams`, kept in step with the grid's change log."""

    def __init__(self, grid: OccupancyGrid, p: PlannerParams, factor: int) -> None:
        self.p, self.f = p, factor
        res = grid.resolution
        self.coarse_spans = _disc_spans(p.robot_radius / res, factor, strict=True)
        self.fine_radius = p.clearance + res * (math.sqrt(0.5) + 0.5 * _SAMPLE_STEP)
        self.fine_spans = _disc_spans(self.fine_radius / res, 1, strict=False)
        half_diag = math.sqrt(0.5) * p.plan_resolution
        self.near_spans = _disc_spans((p.clearance + half_diag + 0.5 * _SAMPLE_STEP * p.plan_resolution) / res,
                                      factor, strict=True)
        self.deep_spans = _disc_spans(max(p.clearance - half_diag, 0.0) / res, factor, strict=True)
        self.tight_spans = _disc_spans(p.tight_radius / res, factor, strict=True)
        self.coarse_pad = max(max(abs(v), abs(lo), abs(hi)) for spans in (self.near_spans, self.tight_spans)
                              for v, lo, hi in spans) + factor
        self.fine_pad = max(max(abs(v), abs(lo), abs(hi)) for v, lo, hi in self.fine_spans) + 1
        self.version = -1
        self.cell_origin: tuple[int, int] | None = None
        self.shape: tuple[int, int] | None = None
        self.costmap: Costmap | None = None
        self.fine_known: np.ndarray | None = None  # bool (H, W): observed map cells

    def sync(self, grid: OccupancyGrid) -> Costmap:
        h, w = grid.shape
        f = self.f
        if self.costmap is not None and (grid.cell_origin, grid.shape) != (self.cell_origin, self.shape):
            oy, ox = self.cell_origin[0] - grid.cell_origin[0], self.cell_origin[1] - grid.cell_origin[1]
            if oy % f or ox % f:
                self.costmap = None  # the lattice moved: rebuild
            else:
                self._grow(grid, oy, ox)
        if self.costmap is None:
            box = (0, h, 0, w)
        else:
            box = grid.changed_box(self.version)
        self.version, self.cell_origin, self.shape = grid.version, grid.cell_origin, grid.shape
        if box is None:
            return self.costmap
        if self.costmap is None:
            self.costmap = self._empty(grid)
            self.fine_known = np.zeros((h, w), dtype=bool)
        self.costmap = self._update(grid, self.costmap, box)
        return self.costmap

    def _empty(self, grid: OccupancyGrid) -> Costmap:
        h, w = grid.shape
        hc, wc = -(-h // self.f), -(-w // self.f)
        ox, oy = grid.origin
        return Costmap(blocked=np.zeros((hc, wc), bool), occupied=np.zeros((hc, wc), bool),
                       known=np.zeros((hc, wc), bool),
                       weights=np.full((hc, wc), self.p.unknown_cost, dtype=np.float32),
                       resolution=self.p.plan_resolution, origin=(ox, oy), unknown_cost=self.p.unknown_cost,
                       fine_occupied=np.zeros((h, w), bool), fine_near=np.zeros((h, w), bool),
                       fine_resolution=grid.resolution, clearance=self.p.clearance,
                       wall_near=np.zeros((hc, wc), bool), wall_deep=np.zeros((hc, wc), bool))

    def _grow(self, grid: OccupancyGrid, oy: int, ox: int) -> None:
        """Embed the old layer in the grown grid: new cells are unknown, which changes no old result."""
        old, new = self.costmap, self._empty(grid)
        assert old is not None
        f = self.f
        for name in ("fine_occupied", "fine_near"):
            a = getattr(old, name)
            getattr(new, name)[oy:oy + a.shape[0], ox:ox + a.shape[1]] = a
        known = np.zeros(grid.shape, dtype=bool)
        known[oy:oy + self.fine_known.shape[0], ox:ox + self.fine_known.shape[1]] = self.fine_known
        self.fine_known = known
        for name in ("blocked", "occupied", "known", "weights", "wall_near", "wall_deep"):
            a = getattr(old, name)
            getattr(new, name)[oy // f:oy // f + a.shape[0], ox // f:ox // f + a.shape[1]] = a
        self.costmap = new

    def _update(self, grid: OccupancyGrid, cm: Costmap, box: tuple[int, int, int, int]) -> Costmap:
        """A new Costmap equal to ``cm`` with everything depending on map cells in ``box`` recomputed."""
        f, p = self.f, self.p
        h, w = grid.shape
        hc, wc = cm.blocked.shape
        y0, y1, x0, x1 = box
        lo = grid.log_odds[y0:y1, x0:x1]
        new_occ = lo > grid.occupied_log_odds
        new_known = new_occ | (lo < grid.free_log_odds)
        # Everything derived depends on these two masks only: shrink the box to where they changed.
        changed = (new_occ != cm.fine_occupied[y0:y1, x0:x1]) | (new_known != self.fine_known[y0:y1, x0:x1])
        rows, cols = np.nonzero(changed.any(axis=1))[0], np.nonzero(changed.any(axis=0))[0]
        if len(rows) == 0:
            return cm
        self.fine_known[y0:y1, x0:x1] = new_known
        fine_occupied = cm.fine_occupied.copy()
        fine_occupied[y0:y1, x0:x1] = new_occ
        y0, y1, x0, x1 = y0 + int(rows[0]), y0 + int(rows[-1]) + 1, x0 + int(cols[0]), x0 + int(cols[-1]) + 1
        # Fine mask: cells within reach of the changed box.
        r = self.fine_pad
        ny0, ny1, nx0, nx1 = max(y0 - r, 0), min(y1 + r, h), max(x0 - r, 0), min(x1 + r, w)
        src = _region(fine_occupied, ny0 - r, ny1 + r, nx0 - r, nx1 + r, False)
        fine_near = cm.fine_near.copy()
        fine_near[ny0:ny1, nx0:nx1] = _dilate(src, r, 1, [self.fine_spans], (ny1 - ny0, nx1 - nx0))[0]
        # Coarse cells whose centre is within robot_radius of the changed box.
        r = self.coarse_pad
        cy0, cy1 = max((y0 - r) // f, 0), min(-(-(y1 + r) // f), hc)
        cx0, cx1 = max((x0 - r) // f, 0), min(-(-(x1 + r) // f), wc)
        src = _region(fine_occupied, f * cy0 - r, f * cy1 + r, f * cx0 - r, f * cx1 + r, False)
        b_sub, n_sub, d_sub, t_sub = _dilate(src, r, f, [self.coarse_spans, self.near_spans, self.deep_spans,
                                                         self.tight_spans], (cy1 - cy0, cx1 - cx0))
        blocked, wall_near, wall_deep = cm.blocked.copy(), cm.wall_near.copy(), cm.wall_deep.copy()
        blocked[cy0:cy1, cx0:cx1], wall_near[cy0:cy1, cx0:cx1], wall_deep[cy0:cy1, cx0:cx1] = b_sub, n_sub, d_sub
        occ_blocks = _region(fine_occupied, f * cy0, f * cy1, f * cx0, f * cx1, False)
        known_blocks = _region(self.fine_known, f * cy0, f * cy1, f * cx0, f * cx1, False)
        occupied = cm.occupied.copy()
        occupied[cy0:cy1, cx0:cx1] = _pool_any(occ_blocks, f)
        known = cm.known.copy()
        known[cy0:cy1, cx0:cx1] = _pool_any(known_blocks, f)
        weights = cm.weights.copy()
        wsub = np.where(known[cy0:cy1, cx0:cx1], np.float32(1.0), np.float32(p.unknown_cost)).astype(np.float32)
        wsub[t_sub] += np.float32(p.tight_cost)
        wsub[t_sub & ~known[cy0:cy1, cx0:cx1]] += np.float32(p.unknown_tight_cost)
        wsub[blocked[cy0:cy1, cx0:cx1]] = np.inf
        weights[cy0:cy1, cx0:cx1] = wsub
        new = Costmap(blocked=blocked, occupied=occupied, known=known, weights=weights,
                      resolution=cm.resolution, origin=cm.origin, unknown_cost=cm.unknown_cost,
                      fine_occupied=fine_occupied, fine_near=fine_near, fine_resolution=cm.fine_resolution,
                      clearance=cm.clearance, wall_near=wall_near, wall_deep=wall_deep,
                      blocks=_update_blocks(cm.blocks, weights, (cy0, cy1, cx0, cx1)))
        if "sight_code" in cm.__dict__:  # computed on the old snapshot: carry it over, the box recomputed
            code = cm.sight_code.copy()
            code[cy0:cy1, cx0:cx1] = _sight_code(wall_deep[cy0:cy1, cx0:cx1], wall_near[cy0:cy1, cx0:cx1],
                                                 known[cy0:cy1, cx0:cx1])
            new.__dict__["sight_code"] = code
        return new


def _sight_code(wall_deep: np.ndarray, wall_near: np.ndarray, known: np.ndarray) -> np.ndarray:
    return wall_deep.view(np.uint8) | (wall_near.view(np.uint8) << 1) | ((~known).view(np.uint8) << 2)


def _update_blocks(blocks: tuple[int, np.ndarray] | None, weights: np.ndarray,
                   box: tuple[int, int, int, int]) -> tuple[int, np.ndarray] | None:
    """The block lattice after ``weights`` changed in ``box`` (planning cells): only the blocks over the
    box are recomputed, so keeping it costs what the change costs, not what the map does."""
    if blocks is None:
        return None
    f, old = blocks
    y0, y1, x0, x1 = box
    by0, by1, bx0, bx1 = y0 // f, -(-y1 // f), x0 // f, -(-x1 // f)
    new = old.copy()
    new[by0:by1, bx0:bx1] = block_min(weights[by0 * f:by1 * f, bx0 * f:bx1 * f], f)
    return f, new


def build_costmap(grid: OccupancyGrid, params: PlannerParams | None = None, *,
                  incremental: bool = True) -> Costmap:
    """Sample the robot's configuration space of ``grid`` on the planning lattice.

    The result is cached on the grid; later calls recompute only what the map changes since the last
    call touched (``incremental=False`` builds from scratch; the result is the same either way).

    :raises ConfigError: when ``plan_resolution`` is not a whole multiple of the map resolution.
    """
    p = params if params is not None else PlannerParams()
    res = grid.resolution
    factor = round(p.plan_resolution / res)
    if factor < 1 or not math.isclose(factor * res, p.plan_resolution, rel_tol=1e-6):
        raise ConfigError(f"plan_resolution {p.plan_resolution} m is not a multiple of the map's {res} m")
    if not incremental:
        return _CostmapLayer(grid, p, factor).sync(grid)
    key = ("costmap", p)
    layer = grid.cache.get(key)
    if layer is None:
        layer = grid.cache[key] = _CostmapLayer(grid, p, factor)
    return layer.sync(grid)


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
    """Whether the robot can follow the straight segment a -> b (world, m): every point of it keeps at
    least :attr:`Costmap.clearance` from the centre of every occupied map cell (exact, see
    :func:`segments_clear`).

    With ``known_only`` it must also cross no unknown planning cell: that is "free line of sight on our
    map". Cells outside the costmap count as unknown.
    """
    return bool(segments_clear(costmap, np.asarray(a, float)[None], np.asarray(b, float)[None],
                               known_only=known_only)[0])


def segments_clear(costmap: Costmap, a: np.ndarray, b: np.ndarray, *, known_only: bool) -> np.ndarray:
    """Vectorised :func:`segment_clear` for segments ``a[i] -> b[i]`` ((N, 2) each); bool (N,).

    Exact, in three steps. Samples every half planning cell: one in a :attr:`Costmap.wall_deep` cell
    rejects its segment; one outside :attr:`Costmap.wall_near` proves its stretch clear. The remaining
    stretches are resampled every half map cell: a sample outside :attr:`Costmap.fine_near` has no
    occupied centre within ``clearance`` + half a step, so its stretch is clear; around the others the
    occupied centres are compared with the segment itself.
    """
    a = np.asarray(a, dtype=np.float64).reshape(-1, 2)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 2)
    n = len(a)
    if n == 0:
        return np.zeros(0, dtype=bool)
    d = b - a
    length = np.hypot(d[:, 0], d[:, 1])
    ok = np.ones(n, dtype=bool)
    # Coarse pass: one lookup per sample in the packed deep / near / unknown code, in growing chunks
    # from the segments' starts, so a segment rejected early (a wall) costs no samples beyond it.
    step = _SAMPLE_STEP * costmap.resolution
    counts = np.ceil(length / step).astype(np.int64) + 1
    h, w = costmap.blocked.shape
    inv = 1.0 / costmap.resolution
    code_map = costmap.sight_code.ravel()
    # Sample k of a segment, in planning-cell units: start + k * step_vector.
    ax, ay = (a[:, 0] - costmap.origin[0]) * inv, (a[:, 1] - costmap.origin[1]) * inv
    per = 1.0 / np.maximum(counts - 1, 1)
    sx, sy = d[:, 0] * inv * per, d[:, 1] * inv * per
    reject = 5 if known_only else 1
    near_seg, near_t = [], []
    k0, chunk = 0, 32
    while True:
        legs = np.nonzero(ok & (counts > k0))[0]
        if len(legs) == 0:
            break
        c = np.minimum(counts[legs] - k0, chunk)
        seg = np.repeat(legs, c)
        k = np.arange(len(seg)) - np.repeat(np.cumsum(c) - c - k0, c)
        cx = np.floor(ax[seg] + k * sx[seg]).astype(np.int64)
        cy = np.floor(ay[seg] + k * sy[seg]).astype(np.int64)
        inside = (cx.astype(np.uint64) < w) & (cy.astype(np.uint64) < h)
        code = np.where(inside, code_map[np.where(inside, cy * w + cx, 0)], np.uint8(4))  # outside: unknown
        ok[seg[(code & reject) != 0]] = False
        near = np.nonzero(code & 2)[0]
        near_seg.append(seg[near])
        near_t.append(k[near] * per[seg[near]])
        k0, chunk = k0 + chunk, chunk * 2
    seg_c, t_c = np.concatenate(near_seg), np.concatenate(near_t)
    keep = ok[seg_c]
    seg_c, t_c = seg_c[keep], t_c[keep]
    if len(seg_c) == 0:
        return ok
    # Fine pass over the stretches (+- half a coarse step) around the coarse samples near walls.
    fstep = _SAMPLE_STEP * costmap.fine_resolution
    k = int(math.ceil(0.5 * step / fstep))
    offs = np.arange(-k, k + 1) * fstep
    seg_f = np.repeat(seg_c, len(offs))
    t_f = (t_c[:, None] + offs[None, :] / np.maximum(length[seg_c], 1e-12)[:, None]).ravel()
    t_f = np.clip(t_f, 0.0, 1.0)
    pts = a[seg_f] + d[seg_f] * t_f[:, None]
    res = costmap.fine_resolution
    fh, fw = costmap.fine_near.shape
    fx = np.floor((pts[:, 0] - costmap.origin[0]) / res).astype(np.int64)
    fy = np.floor((pts[:, 1] - costmap.origin[1]) / res).astype(np.int64)
    inside = (fy >= 0) & (fy < fh) & (fx >= 0) & (fx < fw)
    idx = np.nonzero(inside)[0]
    idx = idx[costmap.fine_near[fy[idx], fx[idx]]]
    if len(idx) == 0:
        return ok
    # Unique (segment, cell) pairs; the occupied centres around each distinct cell are gathered once
    # (segments fanning out from one corner share most of their cells).
    key = np.unique(seg_f[idx] * (fh * fw) + fy[idx] * fw + fx[idx])
    sg, cell = key // (fh * fw), key % (fh * fw)
    ucell, inv = np.unique(cell, return_inverse=True)
    cy, cx = ucell // fw, ucell % fw
    oy, ox = _window_offsets((costmap.clearance + costmap.fine_margin) / res)
    r = int(max(np.abs(oy).max(), np.abs(ox).max()))
    interior = (cy >= r) & (cy < fh - r) & (cx >= r) & (cx < fw - r)
    occ = np.zeros((len(ucell), len(oy)), dtype=bool)
    flat_occ = costmap.fine_occupied.ravel()
    occ[interior] = flat_occ[ucell[interior, None] + (oy * fw + ox)[None, :]]
    edge = np.nonzero(~interior)[0]
    if len(edge):
        wy, wx = cy[edge, None] + oy[None, :], cx[edge, None] + ox[None, :]
        win_in = (wy >= 0) & (wy < fh) & (wx >= 0) & (wx < fw)
        sub = np.zeros(wy.shape, dtype=bool)
        sub[win_in] = costmap.fine_occupied[wy[win_in], wx[win_in]]
        occ[edge] = sub
    ui, wi = np.nonzero(occ)  # row-major: grouped by distinct cell
    if len(ui) == 0:
        return ok
    occ_x = costmap.origin[0] + (cx[ui] + ox[wi] + 0.5) * res
    occ_y = costmap.origin[1] + (cy[ui] + oy[wi] + 0.5) * res
    per_cell = np.bincount(ui, minlength=len(ucell))
    cell_start = np.cumsum(per_cell) - per_cell
    n_occ = per_cell[inv]
    pair = np.repeat(np.arange(len(sg)), n_occ)
    j = np.arange(len(pair)) - np.repeat(np.cumsum(n_occ) - n_occ, n_occ) + cell_start[inv][pair]
    s_id = sg[pair]
    o = np.stack([occ_x[j], occ_y[j]], -1)
    # Distance from each occupied centre to its segment.
    ab = d[s_id]
    l2 = np.maximum(length[s_id] ** 2, 1e-18)
    tt = np.clip(((o - a[s_id]) * ab).sum(axis=1) / l2, 0.0, 1.0)
    near = o - (a[s_id] + ab * tt[:, None])
    too_close = (near[:, 0] ** 2 + near[:, 1] ** 2) < costmap.clearance**2
    ok[np.unique(s_id[too_close])] = False
    return ok


_WINDOWS: dict[float, tuple[np.ndarray, np.ndarray]] = {}


def _window_offsets(radius_cells: float) -> tuple[np.ndarray, np.ndarray]:
    """Offsets (dy, dx) of the cells whose centres lie within ``radius_cells`` of a cell's centre (the
    same disc as :attr:`Costmap.fine_near`)."""
    if radius_cells not in _WINDOWS:
        r = int(math.ceil(radius_cells))
        dy, dx = np.mgrid[-r:r + 1, -r:r + 1]
        keep = dy * dy + dx * dx <= radius_cells * radius_cells
        _WINDOWS[radius_cells] = (dy[keep], dx[keep])
    return _WINDOWS[radius_cells]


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
    reachable from ``xy`` in a straight line without crossing a wall (never the far side of one), and
    not in a pocket (:func:`_pockets`) when a cell that qualifies outside one exists.

    Why pockets are passed over: a robot wedged between a pillar and a wall stands in the inflated
    obstacles, where a free cell or two may be left enclosed by blocked ones. Snapped there, every plan
    fails for the start's sake, not the targets': measured in a generalisation building, the robot stood
    in such a 1-cell pocket and the mission ended unreachable with frontiers all around, 3 m from its goal.
    """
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
    order = np.lexsort((d2, _pockets(costmap, c, r + _POCKET_MARGIN_CELLS, cand)))
    cand, d2 = cand[order], d2[order]
    if d2[0] == 0.0:
        return cand[0]
    own = costmap.occupied.copy()
    if costmap.inside(c):
        own[c[0], c[1]] = False  # the robot's own block may hold a wall cell it is brushing
    reach = _segments_avoid(costmap, own, np.repeat(p[None], len(cand), axis=0), costmap.to_world(cand),
                            known_only=False)
    return cand[int(np.argmax(reach))] if reach.any() else None


def with_robot_spot_free(costmap: Costmap, xy: np.ndarray, radius: float, tight_cost: float) -> Costmap:
    """``costmap`` with the planning cells whose centres lie within ``radius`` of the robot at ``xy``
    unblocked, save those holding a wall cell; the same costmap when the robot's own cell is free.

    Why: where the robot stands it fits, whatever the inflation says. A 0.65 m door at an angle to the
    grid is closed on the 0.1 m lattice (its wall cells' centres lie up to half a cell diagonal inside the
    true walls), and a robot the policy has driven into such a door stands in blocked cells. Snapped to
    the nearer side, every frontier beyond the door failed to plan: measured, a generalisation mission
    ended unreachable 23 s in, standing in the door to the corridor it needed (building_7000029). The
    freed cells are tight (``tight_cost`` extra), so no path is drawn through them for its own sake.
    """
    c = costmap.to_cell(np.asarray(xy, dtype=np.float64))
    if not costmap.inside(c) or not costmap.blocked[c[0], c[1]]:
        return costmap
    r = int(math.ceil(radius / costmap.resolution))
    h, w = costmap.blocked.shape
    y0, y1, x0, x1 = max(c[0] - r, 0), min(c[0] + r + 1, h), max(c[1] - r, 0), min(c[1] + r + 1, w)
    iy, ix = np.mgrid[y0:y1, x0:x1]
    centres = costmap.to_world(np.stack([iy, ix], axis=-1))
    near = np.hypot(centres[..., 0] - xy[0], centres[..., 1] - xy[1]) <= radius
    freed = near & costmap.blocked[y0:y1, x0:x1] & ~costmap.occupied[y0:y1, x0:x1]
    if not freed.any():
        return costmap
    blocked, weights = costmap.blocked.copy(), costmap.weights.copy()
    blocked[y0:y1, x0:x1] &= ~freed
    cost = np.where(costmap.known[y0:y1, x0:x1], 1.0 + tight_cost, costmap.unknown_cost).astype(np.float32)
    weights[y0:y1, x0:x1] = np.where(freed, cost, weights[y0:y1, x0:x1])
    freed_map = replace(costmap, blocked=blocked, weights=weights, blocks=None)
    if "sight_code" in costmap.__dict__:  # walls and knowledge unchanged: so is the sight code
        freed_map.__dict__["sight_code"] = costmap.sight_code
    return freed_map


#: Cells beyond the snap radius that :func:`_pockets` looks at: a free region that reaches this far out
#: of the snap disc is taken to lead on.
_POCKET_MARGIN_CELLS = 3


def _pockets(costmap: Costmap, centre: np.ndarray, half: int, cells: np.ndarray) -> np.ndarray:
    """Bool per cell of ``cells`` (free, within ``half`` of ``centre``): it lies in a pocket, a group of
    free planning cells (8-connected) that blocked cells enclose inside the square of half-side ``half``
    around ``centre``. A group that reaches the square's edge (or the costmap's) may lead anywhere."""
    h, w = costmap.blocked.shape
    y0, x0 = max(int(centre[0]) - half, 0), max(int(centre[1]) - half, 0)
    y1, x1 = min(int(centre[0]) + half + 1, h), min(int(centre[1]) + half + 1, w)
    labels, _ = ndimage.label(~costmap.blocked[y0:y1, x0:x1], structure=_EIGHT)
    edge = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    return ~np.isin(labels[cells[:, 0] - y0, cells[:, 1] - x0], edge)


_EIGHT = np.ones((3, 3), dtype=bool)


def string_pull(costmap: Costmap, points: np.ndarray) -> np.ndarray:
    """Shorten a cell path to the points where it must turn (greedy farthest clear leg).

    Only turning cells are candidates, which keeps this to a few vectorised tests per corner. A leg is
    accepted when it keeps ``clearance`` (:func:`segments_clear`); when none from a point does, the raw
    cells to the next turning cell are kept, and those keep it by construction (module notes). Unknown
    cells may be crossed only where ``unknown_cost`` made them as cheap as free ones (weights all 1);
    otherwise a pulled segment must stay in known space or on the raw path.
    """
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) <= 2:
        return pts.copy()
    d = np.diff(pts, axis=0)
    turn = np.any(np.abs(d[1:] - d[:-1]) > 1e-9, axis=1)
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
            ok = segments_clear(costmap, np.repeat(cand[i][None], len(js), axis=0), cand[js],
                                known_only=known_only)
            if not ok.any():
                break
            best = int(js[np.nonzero(ok)[0].max()])
            if best != js[-1]:
                break
            lo, span = js[-1] + 1, span * 2
        out.append(cand[best])
        i = best
    return np.array(out)


def ease_corners(costmap: Costmap, points: np.ndarray, comfort: float) -> np.ndarray:
    """Move each interior corner of a pulled path away from the walls near it, toward ``comfort``
    clearance (from occupied cell centres), by at most :data:`EASE_MAX_M`.

    A corner is pushed along the sum of the directions away from the occupied centres within
    ``comfort``, each weighted by how far inside it lies, and the move is kept only when the corner stays
    free and both legs into and out of it still keep the planner's clearance; else half the move is
    tried, else the corner stays. Both ends of the path are never moved.
    """
    pts = np.array(points, dtype=np.float64, copy=True)
    if len(pts) < 3 or comfort <= costmap.clearance:
        return pts
    res = costmap.fine_resolution
    oy, ox = _window_offsets(comfort / res + 1.0)
    fh, fw = costmap.fine_occupied.shape
    known_only = costmap.unknown_cost > 1.0
    for i in range(1, len(pts) - 1):
        c = pts[i]
        cy = int(math.floor((c[1] - costmap.origin[1]) / res))
        cx = int(math.floor((c[0] - costmap.origin[0]) / res))
        wy, wx = cy + oy, cx + ox
        inside = (wy >= 0) & (wy < fh) & (wx >= 0) & (wx < fw)
        wy, wx = wy[inside], wx[inside]
        occ = costmap.fine_occupied[wy, wx]
        if not occ.any():
            continue
        centres = np.stack([costmap.origin[0] + (wx[occ] + 0.5) * res, costmap.origin[1] + (wy[occ] + 0.5) * res], -1)
        away = c - centres
        d = np.hypot(away[:, 0], away[:, 1])
        close = (d < comfort) & (d > 1e-9)
        if not close.any():
            continue
        push = ((comfort - d[close])[:, None] * away[close] / d[close][:, None]).sum(axis=0)
        norm = float(np.hypot(*push))
        if norm < 1e-9:
            continue
        step = min(EASE_MAX_M, comfort - float(d.min()))
        for f in (1.0, 0.5):
            cand = c + push / norm * step * f
            if is_free(costmap, cand) and segments_clear(costmap, np.stack([pts[i - 1], cand]),
                                                         np.stack([cand, pts[i + 1]]), known_only=known_only).all():
                pts[i] = cand
                break
    return pts


def _pull(costmap: Costmap, cells: np.ndarray, p: PlannerParams) -> np.ndarray:
    """The raw cell path (world) string-pulled and eased up to ``pull_horizon_m`` along it, raw after."""
    if len(cells) > 2 and math.isfinite(p.pull_horizon_m):
        arc = np.cumsum(np.hypot(*np.diff(cells, axis=0).T))
        k = int(np.searchsorted(arc, p.pull_horizon_m)) + 1  # cells[:k + 1] span the horizon
        if k < len(cells) - 1:
            head = ease_corners(costmap, string_pull(costmap, cells[:k + 1]), p.comfort_clearance)
            return np.concatenate([head, cells[k + 1:]])
    return ease_corners(costmap, string_pull(costmap, cells), p.comfort_clearance)


def block_min(weights: np.ndarray, factor: int) -> np.ndarray:
    """float32 (ceil(h/f), ceil(w/f)): the cheapest step cost in each ``factor`` x ``factor`` block (a
    partial block at the edge over the cells it has): the optimistic lattice of the first search level."""
    h, w = weights.shape
    hb, wb = -(-h // factor), -(-w // factor)
    padded = np.full((hb * factor, wb * factor), np.inf, dtype=np.float32)
    padded[:h, :w] = weights
    return padded.reshape(hb, factor, wb, factor).min(axis=(1, 3))


def _block_route(blocks: np.ndarray, sy: int, sx: int, gy: int, gx: int, inflation: float) -> np.ndarray | None:
    """Blocks (N, 2) of a route start -> goal on the block lattice, or None when there is none: weighted
    A*, the heuristic (the Chebyshev distance) inflated by ``inflation``, the cost of an unknown block.

    Why not plain A*: toward a goal beyond unknown space every block costs 2 and the heuristic counts 1,
    so A* floods the lattice (measured: 29 ms a plan, the deferred work's p99, in a 100 m x 100 m
    building with the goal in its far corner). Inflated by the unknown cost it heads straight through
    unknown space, and its route is at most that factor dearer than the cheapest; the band search after
    it, on the real costs, is what shapes the path. It finds a route exactly when A* does."""
    cells = _weighted_astar(blocks, int(sy), int(sx), int(gy), int(gx), float(inflation))
    return None if len(cells) == 0 else cells


@numba.njit(cache=True, nogil=True)
def _weighted_astar(weights: np.ndarray, sy: int, sx: int, gy: int, gx: int,
                    inflation: float) -> np.ndarray:  # pragma: no cover - compiled
    """8-connected, a step costing the weight of the cell it enters (as pyastar2d's); (0, 2) if none."""
    h, w = weights.shape
    cost = np.full(h * w, np.inf)
    parent = np.full(h * w, -1, dtype=np.int64)
    closed = np.zeros(h * w, dtype=np.bool_)
    start, goal = sy * w + sx, gy * w + gx
    cost[start] = 0.0
    heap = [(inflation * max(abs(sy - gy), abs(sx - gx)), start)]
    while len(heap) > 0:
        _, cur = heapq.heappop(heap)
        if closed[cur]:
            continue
        if cur == goal:
            break
        closed[cur] = True
        cy, cx = cur // w, cur % w
        for dy in range(-1, 2):
            for dx in range(-1, 2):
                ny, nx = cy + dy, cx + dx
                if (dy == 0 and dx == 0) or ny < 0 or ny >= h or nx < 0 or nx >= w:
                    continue
                nb = ny * w + nx
                c = weights[ny, nx]
                if closed[nb] or not c < np.inf:
                    continue
                g = cost[cur] + c
                if g < cost[nb]:
                    cost[nb], parent[nb] = g, cur
                    heapq.heappush(heap, (g + inflation * max(abs(ny - gy), abs(nx - gx)), nb))
    if not cost[goal] < np.inf:
        return np.zeros((0, 2), dtype=np.int64)
    n, k = 1, goal
    while k != start:
        k = parent[k]
        n += 1
    out = np.empty((n, 2), dtype=np.int64)
    k = goal
    for i in range(n - 1, -1, -1):
        out[i, 0], out[i, 1] = k // w, k % w
        k = parent[k]
    return out


@numba.njit(cache=True, nogil=True)
def _band_weights(weights: np.ndarray, route: np.ndarray, b: int, f: int, y0: int, x0: int, y1: int,
                  x1: int) -> np.ndarray:  # pragma: no cover - compiled
    """The window [y0:y1, x0:x1] of ``weights`` with every cell outside the band (the blocks within ``b``
    of a route block, blocks of ``f`` cells) made impassable: the second level's lattice. Written block
    by block along the route, so it costs the band, not the window (a route across the building spans
    most of it)."""
    out = np.full((y1 - y0, x1 - x0), np.float32(np.inf), dtype=np.float32)
    for k in range(route.shape[0]):
        for dy in range(-b, b + 1):
            for dx in range(-b, b + 1):
                cy0, cx0 = (route[k, 0] + dy) * f, (route[k, 1] + dx) * f
                for cy in range(max(cy0, y0), min(cy0 + f, y1)):
                    for cx in range(max(cx0, x0), min(cx0 + f, x1)):
                        out[cy - y0, cx - x0] = weights[cy, cx]
    return out


def compile_kernels() -> None:
    """Compile (or load from numba's cache) the block search and the band lattice now, not in a cycle."""
    weights = np.ones((2, 2), dtype=np.float32)
    _weighted_astar(weights, 0, 0, 1, 1, 2.0)
    _band_weights(weights, np.zeros((1, 2), dtype=np.int64), 1, 1, 0, 0, 2, 2)


def _search(costmap: Costmap, start: tuple[int, int], goal: tuple[int, int], p: PlannerParams) -> np.ndarray | None:
    """Planning cells (N, 2) of a cheapest path start -> goal, or None when there is none. One level on a
    map of at most ``exact_search_cells``; beyond, a block search, then a band search around its route,
    then the full search only where the band failed (module notes)."""
    f = p.coarse_factor
    if f == 0 or costmap.weights.size <= p.exact_search_cells:
        return pyastar2d.astar_path(costmap.weights, start, goal, allow_diagonal=True)
    blocks = costmap.block_weights(f)
    inflation = costmap.unknown_cost if math.isfinite(costmap.unknown_cost) else 1.0
    route = _block_route(blocks, start[0] // f, start[1] // f, goal[0] // f, goal[1] // f, inflation)
    if route is None:
        return None  # optimistic lattice: no block path, no path
    b = p.band_blocks
    lo = np.maximum(route.min(axis=0) - b, 0)
    hi = np.minimum(route.max(axis=0) + b + 1, blocks.shape)
    y0, x0 = (int(v) for v in lo * f)
    y1, x1 = (int(v) for v in np.minimum(hi * f, costmap.weights.shape))
    band = _band_weights(costmap.weights, route, b, f, y0, x0, y1, x1)
    cells = pyastar2d.astar_path(band, (start[0] - y0, start[1] - x0), (goal[0] - y0, goal[1] - x0),
                                 allow_diagonal=True)
    if cells is not None:
        return cells + np.array([y0, x0], dtype=cells.dtype)
    return pyastar2d.astar_path(costmap.weights, start, goal, allow_diagonal=True)


def plan(costmap: Costmap, start: np.ndarray, goal: np.ndarray, params: PlannerParams | None = None) -> Path | None:
    """Shortest path start -> goal (world, m) on ``costmap``, or None when the goal is unreachable.

    A blocked start or goal is first moved to the nearest free cell within ``snap_radius``. The waypoints
    always begin at ``start`` (the robot is there), followed by the start cell's centre unless the leg
    from ``start`` onwards keeps the clearance; they end at ``goal`` when it is free and the
    last leg into it keeps the clearance, else at the centre of the goal's planning cell.
    """
    p = params if params is not None else PlannerParams()
    s = snap_to_free(costmap, start, p.snap_radius)
    g = snap_to_free(costmap, goal, p.snap_radius)
    if s is None or g is None:
        return None
    if s[0] == g[0] and s[1] == g[1]:
        cells = s[None, :]
    else:
        cells = _search(costmap, (int(s[0]), int(s[1])), (int(g[0]), int(g[1])), p)
        if cells is None:
            return None
    world = costmap.to_world(cells)
    pulled = _pull(costmap, world, p)
    start_xy, goal_xy = np.asarray(start, dtype=np.float64), np.asarray(goal, dtype=np.float64)
    known_only = costmap.unknown_cost > 1.0
    if is_free(costmap, goal_xy):
        if len(pulled) == 1:
            pulled = np.concatenate([pulled, goal_xy[None]])
        elif segment_clear(costmap, pulled[-2], goal_xy, known_only=known_only):
            pulled[-1] = goal_xy
    if is_free(costmap, start_xy) and len(pulled) > 1 and \
            segment_clear(costmap, start_xy, pulled[1], known_only=known_only):
        pulled[0] = start_xy
    elif not np.allclose(pulled[0], start_xy):
        pulled = np.concatenate([start_xy[None], pulled])  # first to the start cell's (snapped) centre
    length = float(np.sum(np.hypot(*np.diff(pulled, axis=0).T))) if len(pulled) > 1 else 0.0
    return Path(cells=world, waypoints=pulled, length=length)
