"""A log-odds occupancy grid that grows as the robot explores.

GDAE plans on a SLAM occupancy grid (IDLE's information term, the planner that backtracks). We build our
own: each scan is ray traced at the laser's pose, beams that returned clear the cells they crossed and
mark the cell they hit; beams with no return (``+inf``) clear space up to a bounded range but mark
nothing, because "no echo" also happens on glass and black surfaces. The disc the robot stands on is
free by construction, which also wipes a person who walked away from where the robot now is.

The grid has no fixed bounds: it grows in whole chunks whenever a scan would reach past its edge, so a
goal 100 m away needs no map size up front. Cells are indexed ``[iy, ix]`` with row 0 at the bottom
(smallest world y), as :class:`p3dx_driver.sim.map_file.OccupancyMap` is, and the grid origin always sits
on a multiple of the chunk size, so a cell's world position never changes when the grid grows.

Ray tracing is vectorised: every beam is sampled once per cell length along its whole length at once
(samples past a beam's end collapse onto its end point), the touched cells are flagged in a scratch
window around the sensor and each flagged cell gets exactly one update per scan, however many beams
crossed it.

Derived layers (the planner's costmap, IDLE's cell values) are kept up to date incrementally: every change
to the grid is logged as a bounding box of cells with a version number, and a layer recomputes only the
boxes logged since it last looked (:meth:`OccupancyGrid.changed_box`). Code that writes ``log_odds``
directly must call :meth:`OccupancyGrid.mark_dirty` afterwards, or derived layers go stale.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from p3dx_driver.errors import ConfigError
from p3dx_driver.lasers.scan import Scan
from p3dx_driver.sim.map_file import FREE, OCCUPIED, UNKNOWN, OccupancyMap

Pose2D = tuple[float, float, float]


def _logit(p: float) -> float:
    return math.log(p / (1.0 - p))


@dataclass(frozen=True)
class MapperParams:
    """Mapper settings; every one is a named threshold with its source.

    :ivar resolution: cell edge (m). Ours (project brief), twice as fine as IDLE's 0.1 m example map.
    :ivar chunk_cells: the grid grows by whole chunks of this many cells (ours: 256 cells = 12.8 m), so
        growth is rare and a cell's index offset stays an integer number of chunks.
    :ivar hit_log_odds: log-odds added to the cell a beam hit. Ours: logit(0.7), the usual inverse
        sensor model of a lidar hit (gmapping/cartographer-like).
    :ivar miss_log_odds: log-odds added to each cell a beam crossed. Ours: logit(0.4).
    :ivar min_log_odds: lower clamp. Ours: logit(0.12); a long-free cell turns occupied after 4 hits,
        so a person stepping into a corridor appears within 0.4 s at 10 Hz.
    :ivar max_log_odds: upper clamp. Ours: logit(0.97); a wall seen for long clears after ~9 misses.
    :ivar occupied_probability: above it a cell exports as 100. map_server's ``occupied_thresh`` 0.65.
    :ivar free_probability: below it a cell exports as 0. Ours: 0.45, so one miss on an unknown cell
        makes it free (a single sweep shows the free space it crossed), while a wall cell at the upper
        clamp needs about 9 misses to clear.
    :ivar max_range: a finite reading above it is treated as no return. GDAE caps readings at 10 m
        (G/env: inf or > 10 m becomes 10 m); the scanner's own ``range_max`` also applies.
    :ivar free_space_clearing_range: how far a no-return beam clears free space (m). Ours: half of the
        10 m cap, because a missing echo is weak evidence (glass, black cloth, sunlight).
    :ivar min_no_return_run: a no-return beam clears free space only inside a run of at least this many
        consecutive no-return beams. Ours: an isolated no-return between returns is a dropout (glass, a dark
        surface, a missed echo), and letting it clear 5 m would punch holes through walls the planner then uses.
    :ivar robot_radius: the disc cleared under the robot at every update (m). P3-DX footprint radius
        250 mm (AriaCoda ``params/p3dx-sh.p``).
    :ivar settled_free_probability: below it a cell counts as long seen free (:meth:`OccupancyGrid.settled_free_around`).
        Ours: 0.3, reached after about four misses from unknown, and still held by a cell at the lower
        clamp after one hit (0.12 -> 0.24): so the cell a person has just stepped into, this very scan,
        still counts, while a cell seen free once or twice does not.
    """

    resolution: float = 0.05
    chunk_cells: int = 256
    hit_log_odds: float = _logit(0.7)
    miss_log_odds: float = _logit(0.4)
    min_log_odds: float = _logit(0.12)
    max_log_odds: float = _logit(0.97)
    occupied_probability: float = 0.65
    free_probability: float = 0.45
    max_range: float = 10.0
    free_space_clearing_range: float = 5.0
    min_no_return_run: int = 3
    robot_radius: float = 0.25
    settled_free_probability: float = 0.3

    def __post_init__(self) -> None:
        if not (self.resolution > 0 and math.isfinite(self.resolution)):
            raise ConfigError(f"resolution must be positive, got {self.resolution!r}")
        if self.chunk_cells < 1:
            raise ConfigError(f"chunk_cells must be >= 1, got {self.chunk_cells!r}")
        if not (self.hit_log_odds > 0 > self.miss_log_odds):
            raise ConfigError("hit_log_odds must be > 0 and miss_log_odds < 0")
        if not (self.min_log_odds < _logit(self.free_probability) < 0 < _logit(self.occupied_probability)
                < self.max_log_odds):
            raise ConfigError("need min_log_odds < logit(free_probability) < 0 < logit(occupied_probability) "
                              "< max_log_odds")
        if self.max_range <= 0 or self.free_space_clearing_range < 0 or self.robot_radius < 0:
            raise ConfigError("max_range must be > 0, free_space_clearing_range and robot_radius >= 0")


class OccupancyGrid:
    """A growing log-odds grid; :meth:`update` folds in one scan.

    The grid is the one mutable object of the global layer: it is updated in place because copying a
    100 m x 100 m map (4 M cells) every 100 ms would cost more than the update itself.

    :ivar params: the :class:`MapperParams` it was made with.
    :ivar log_odds: float32 array (H, W) indexed ``[iy, ix]``, row 0 at the bottom; 0 means unknown.
    """

    def __init__(self, params: MapperParams | None = None) -> None:
        self.params = params if params is not None else MapperParams()
        self.log_odds = np.zeros((0, 0), dtype=np.float32)
        # World cell index of column 0 / row 0; always a multiple of chunk_cells.
        self._ix0 = 0
        self._iy0 = 0
        self._occ_lo = np.float32(_logit(self.params.occupied_probability))
        self._free_lo = np.float32(_logit(self.params.free_probability))
        r = int(math.ceil(self.params.robot_radius / self.params.resolution))
        dy, dx = np.mgrid[-r:r + 1, -r:r + 1]
        keep = (dx * dx + dy * dy) * self.params.resolution**2 <= self.params.robot_radius**2
        self._disc = (dy[keep], dx[keep])
        # Change log for derived layers: (version, iy0, iy1, ix0, ix1) in world cell indices, half-open.
        self._version = 0
        self._log: list[tuple[int, int, int, int, int]] = []
        self._cache: dict = {}

    # ------------------------------------------------------------------ geometry
    @property
    def resolution(self) -> float:
        """Cell edge (m)."""
        return self.params.resolution

    @property
    def origin(self) -> tuple[float, float]:
        """World (x, y) of the lower-left corner of cell [0, 0] (m)."""
        return self._ix0 * self.params.resolution, self._iy0 * self.params.resolution

    @property
    def occupied_log_odds(self) -> np.float32:
        """Log-odds above which a cell counts as occupied (logit of ``occupied_probability``)."""
        return self._occ_lo

    @property
    def free_log_odds(self) -> np.float32:
        """Log-odds below which a cell counts as free (logit of ``free_probability``)."""
        return self._free_lo

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) in cells."""
        return self.log_odds.shape  # type: ignore[return-value]

    def world_to_cell(self, xy: np.ndarray) -> np.ndarray:
        """Cell indices ``(iy, ix)`` (int64, (..., 2)) of world points (..., 2); not clipped."""
        p = np.asarray(xy, dtype=np.float64)
        ix = np.floor(p[..., 0] / self.params.resolution).astype(np.int64) - self._ix0
        iy = np.floor(p[..., 1] / self.params.resolution).astype(np.int64) - self._iy0
        return np.stack([iy, ix], axis=-1)

    def cell_to_world(self, ij: np.ndarray) -> np.ndarray:
        """World centres (x, y) (..., 2) of cells ``(iy, ix)`` (..., 2)."""
        c = np.asarray(ij, dtype=np.float64)
        res = self.params.resolution
        return np.stack([(c[..., 1] + self._ix0 + 0.5) * res, (c[..., 0] + self._iy0 + 0.5) * res], axis=-1)

    def ensure_contains(self, x_min: float, y_min: float, x_max: float, y_max: float) -> None:
        """Grow the grid, in whole chunks, so the world box lies inside it (new cells unknown)."""
        res, chunk = self.params.resolution, self.params.chunk_cells
        cx0 = math.floor(math.floor(x_min / res) / chunk) * chunk
        cy0 = math.floor(math.floor(y_min / res) / chunk) * chunk
        cx1 = (math.floor(math.floor(x_max / res) / chunk) + 1) * chunk
        cy1 = (math.floor(math.floor(y_max / res) / chunk) + 1) * chunk
        h, w = self.log_odds.shape
        if h and w:
            cx0, cy0 = min(cx0, self._ix0), min(cy0, self._iy0)
            cx1, cy1 = max(cx1, self._ix0 + w), max(cy1, self._iy0 + h)
            if (cx0, cy0, cx1, cy1) == (self._ix0, self._iy0, self._ix0 + w, self._iy0 + h):
                return
        grown = np.zeros((cy1 - cy0, cx1 - cx0), dtype=np.float32)
        if h and w:
            oy, ox = self._iy0 - cy0, self._ix0 - cx0
            grown[oy:oy + h, ox:ox + w] = self.log_odds
        self.log_odds, self._ix0, self._iy0 = grown, cx0, cy0

    # ------------------------------------------------------------------ change tracking
    #: log entries kept; a layer that looks less often than this rebuilds from scratch.
    LOG_LENGTH = 512

    @property
    def version(self) -> int:
        """Bumped by every change to the cells (and by :meth:`mark_dirty`)."""
        return self._version

    @property
    def cache(self) -> dict:
        """Per-grid store for derived layers (keyed by their owners); dropped with the grid."""
        return self._cache

    def mark_dirty(self, box: tuple[int, int, int, int] | None = None) -> None:
        """Record that cells changed: ``box`` = (iy0, iy1, ix0, ix1) array indices, half-open, or the whole
        grid when None. Call it after writing ``log_odds`` directly."""
        h, w = self.log_odds.shape
        y0, y1, x0, x1 = (0, h, 0, w) if box is None else box
        y0, x0, y1, x1 = max(int(y0), 0), max(int(x0), 0), min(int(y1), h), min(int(x1), w)
        if y1 <= y0 or x1 <= x0:
            return
        self._version += 1
        self._log.append((self._version, y0 + self._iy0, y1 + self._iy0, x0 + self._ix0, x1 + self._ix0))
        if len(self._log) > 2 * self.LOG_LENGTH:
            del self._log[:-self.LOG_LENGTH]

    def changed_box(self, since: int) -> tuple[int, int, int, int] | None:
        """Array-index box (iy0, iy1, ix0, ix1), half-open, holding every cell changed after version
        ``since``; None when nothing changed. When the log no longer reaches back that far, the whole grid."""
        if since >= self._version:
            return None
        h, w = self.log_odds.shape
        if not self._log or self._log[0][0] > since + 1:
            return 0, h, 0, w
        y0 = x0 = math.inf
        y1 = x1 = -math.inf
        for version, ey0, ey1, ex0, ex1 in reversed(self._log):  # newest first; versions increase
            if version <= since:
                break
            y0, y1, x0, x1 = min(y0, ey0), max(y1, ey1), min(x0, ex0), max(x1, ex1)
        y0, y1, x0, x1 = int(y0) - self._iy0, int(y1) - self._iy0, int(x0) - self._ix0, int(x1) - self._ix0
        return max(y0, 0), min(y1, h), max(x0, 0), min(x1, w)

    @property
    def cell_origin(self) -> tuple[int, int]:
        """World cell index (iy, ix) of array cell [0, 0]; a multiple of ``chunk_cells``."""
        return self._iy0, self._ix0

    # ------------------------------------------------------------------ update
    def update(self, scan: Scan, pose: Pose2D, laser_mount: Pose2D = (0.0, 0.0, 0.0)) -> None:
        """Fold one scan taken at robot ``pose`` (x m, y m, yaw rad, map frame) into the grid.

        :param laser_mount: the laser's pose in the robot frame (x, y, yaw), REP-105 ``base_link -> laser``.
        Readings that are NaN, ``-inf`` or below ``range_min`` carry no information and change nothing.
        """
        p = self.params
        x, y, yaw = pose
        mx, my, myaw = laser_mount
        c, s = math.cos(yaw), math.sin(yaw)
        sx, sy = x + c * mx - s * my, y + s * mx + c * my
        ranges = np.asarray(scan.ranges, dtype=np.float64)
        with np.errstate(invalid="ignore"):
            usable = ranges >= scan.range_min  # False for NaN and -inf
            hit = usable & (ranges <= min(scan.range_max, p.max_range))
            no_return = usable & ~hit  # +inf, or finite beyond what we trust
        no_return &= _in_runs(no_return, p.min_no_return_run)
        length = np.where(hit, ranges, np.where(no_return, p.free_space_clearing_range, 0.0))
        reach = float(length.max(initial=0.0)) + p.resolution
        self.ensure_contains(min(sx - reach, x - p.robot_radius), min(sy - reach, y - p.robot_radius),
                             max(sx + reach, x + p.robot_radius), max(sy + reach, y + p.robot_radius))
        res = p.resolution
        # Scratch window (cells) around the sensor that every sample lands in.
        cx, cy = sx / res - self._ix0, sy / res - self._iy0
        nr = int(math.ceil(reach / res)) + 1
        h, w = self.log_odds.shape
        wx0, wy0 = max(int(math.floor(cx)) - nr, 0), max(int(math.floor(cy)) - nr, 0)
        wx1, wy1 = min(int(math.floor(cx)) + nr + 1, w), min(int(math.floor(cy)) + nr + 1, h)
        ww = wx1 - wx0
        window = self.log_odds[wy0:wy1, wx0:wx1]
        window_size = window.size
        if window_size >= 2**24:  # cell indices are computed in float32, exact below 2^24 (~200 m range)
            raise ConfigError(f"a {reach:.0f} m scan reach is too large for the mapper; lower max_range")

        angles = np.asarray(scan.angles, dtype=np.float64) + (yaw + myaw)
        lcells = (length / res).astype(np.float32)
        steps = np.arange(int(math.ceil(float(lcells.max(initial=0.0)))) + 1, dtype=np.float32)
        t = np.minimum(steps[None, :], lcells[:, None])  # past a beam's end, samples sit on its end
        # flat = int(py) * ww + int(px), computed in place in float32 (exact: integers below 2^24).
        flat = np.sin(angles).astype(np.float32)[:, None] * t
        flat += np.float32(cy - wy0)
        np.trunc(flat, out=flat)
        flat *= np.float32(ww)
        t *= np.cos(angles).astype(np.float32)[:, None]
        t += np.float32(cx - wx0)
        np.trunc(t, out=t)
        flat += t
        flat = flat.astype(np.int32)

        crossed = np.zeros(window.size, dtype=bool)
        crossed[flat.ravel()] = True
        hit_flat = flat[hit, -1]
        crossed[hit_flat] = False
        crossed = crossed.reshape(window.shape)
        window[crossed] = np.maximum(window[crossed] + np.float32(p.miss_log_odds), np.float32(p.min_log_odds))
        hit_cells = np.zeros(window.size, dtype=bool)
        hit_cells[hit_flat] = True
        hit_cells = hit_cells.reshape(window.shape)
        window[hit_cells] = np.minimum(window[hit_cells] + np.float32(p.hit_log_odds),
                                       np.float32(p.max_log_odds))
        self.mark_dirty((wy0, wy1, wx0, wx1))
        self.clear_footprint(x, y)

    def assign(self, other: OccupancyGrid) -> None:
        """Take ``other``'s cells in place (a map rendered again on corrected poses), so that everything
        holding this grid sees the new map; derived layers in :attr:`cache` start over."""
        self.log_odds, self._ix0, self._iy0 = other.log_odds, other._ix0, other._iy0
        self._cache.clear()
        self.mark_dirty(None)

    def clear_footprint(self, x: float, y: float) -> None:
        """Mark the robot's disc at (x, y) certainly free: the robot is standing there."""
        iy, ix = self.world_to_cell(np.array([x, y]))
        ys, xs = self._disc[0] + iy, self._disc[1] + ix
        h, w = self.log_odds.shape
        ok = (ys >= 0) & (ys < h) & (xs >= 0) & (xs < w)
        self.log_odds[ys[ok], xs[ok]] = np.float32(self.params.min_log_odds)
        r = int(self._disc[0].max(initial=0))
        self.mark_dirty((iy - r, iy + r + 1, ix - r, ix + r + 1))

    # ------------------------------------------------------------------ views
    def occupied_mask(self) -> np.ndarray:
        """Bool (H, W): cells whose occupancy probability exceeds ``occupied_probability``."""
        return self.log_odds > self._occ_lo

    def free_mask(self) -> np.ndarray:
        """Bool (H, W): cells whose occupancy probability is below ``free_probability``."""
        return self.log_odds < self._free_lo

    def settled_free_around(self, xy: np.ndarray, radius_m: float) -> np.ndarray:
        """Bool (...,): is every cell within ``radius_m`` (a square of that half-side) of each world point
        (..., 2) long seen free (below ``settled_free_probability``)? Outside the grid is not.

        Why: a return there comes from something that moved into space the scans had crossed again and
        again, a person walking, and not from a wall seen a little off (a wall cell is within the radius).
        Cost: one lookup per point and neighbour cell, whatever the size of the map; compiled
        (:func:`_all_below_around`), as it runs on the control path for every return near the robot.
        """
        pts = np.asarray(xy, dtype=np.float64)
        ij = self.world_to_cell(pts.reshape(-1, 2))
        n = int(math.ceil(radius_m / self.params.resolution))
        below = np.float32(_logit(self.params.settled_free_probability))
        return _all_below_around(self.log_odds, ij, n, below).reshape(pts.shape[:-1])

    def all_free_at(self, origin: np.ndarray, direction: np.ndarray, t: np.ndarray) -> bool:
        """Is every world point ``origin + direction * t[k]`` on a free cell (outside the grid is not)?
        Walked in the order of ``t``, stopping at the first that is not: a line of sight tested on the
        control path costs the cells up to its first obstacle, not its length."""
        ox, oy = float(origin[0]), float(origin[1])
        dx, dy = float(direction[0]), float(direction[1])
        return bool(_all_free_along(self.log_odds, ox, oy, dx, dy, np.asarray(t, dtype=np.float64),
                                    float(self.params.resolution), int(self._ix0), int(self._iy0), self._free_lo))

    def states_at(self, xy: np.ndarray) -> np.ndarray:
        """int8 (...,) -1/0/100 of the cells under world points (..., 2); outside the grid is unknown."""
        ij = self.world_to_cell(xy)
        h, w = self.log_odds.shape
        ok = (ij[..., 0] >= 0) & (ij[..., 0] < h) & (ij[..., 1] >= 0) & (ij[..., 1] < w)
        lo = np.zeros(ok.shape, dtype=np.float32)
        lo[ok] = self.log_odds[ij[..., 0][ok], ij[..., 1][ok]]
        return np.where(lo > self._occ_lo, OCCUPIED, np.where(lo < self._free_lo, FREE, UNKNOWN)).astype(np.int8)

    def to_int8(self) -> np.ndarray:
        """The grid as ``nav_msgs/OccupancyGrid`` data: int8 (H, W), -1 unknown, 0 free, 100 occupied."""
        out = np.full(self.log_odds.shape, UNKNOWN, dtype=np.int8)
        out[self.log_odds < self._free_lo] = FREE
        out[self.log_odds > self._occ_lo] = OCCUPIED
        return out

    def to_occupancy_map(self) -> OccupancyMap:
        """The grid as the map-file type, ready for :func:`p3dx_driver.sim.map_file.save_map`."""
        if self.log_odds.size == 0:
            raise ConfigError("the map is empty: no scan has been added yet")
        ox, oy = self.origin
        return OccupancyMap(occupancy=self.to_int8(), resolution=self.params.resolution, origin=(ox, oy, 0.0))

    @classmethod
    def from_occupancy_map(cls, occupancy_map: OccupancyMap, params: MapperParams | None = None) -> OccupancyGrid:
        """A grid holding a loaded map: occupied at the upper clamp, free at the lower, unknown at 0.

        The loaded map keeps its cells exactly, so :meth:`to_int8` gives the trinary map back. The origin
        must lie on our chunk lattice and yaw must be 0; other maps are refused rather than resampled.
        """
        base = params if params is not None else MapperParams()
        if not math.isclose(occupancy_map.resolution, base.resolution, rel_tol=1e-9):
            raise ConfigError(f"map resolution {occupancy_map.resolution} m differs from the mapper's "
                              f"{base.resolution} m")
        ox, oy, oyaw = occupancy_map.origin
        if oyaw != 0.0:
            raise ConfigError(f"a rotated map origin (yaw {oyaw} rad) is not supported")
        ix0, iy0 = round(ox / base.resolution), round(oy / base.resolution)
        if not (math.isclose(ix0 * base.resolution, ox, abs_tol=1e-9) and
                math.isclose(iy0 * base.resolution, oy, abs_tol=1e-9)):
            raise ConfigError(f"map origin ({ox}, {oy}) is not on the {base.resolution} m cell lattice")
        grid = cls(base)
        h, w = occupancy_map.shape
        grid.ensure_contains(ox, oy, ox + (w - 0.5) * base.resolution, oy + (h - 0.5) * base.resolution)
        lo = np.where(occupancy_map.occupied_mask, base.max_log_odds,
                      np.where(occupancy_map.free_mask, base.min_log_odds, 0.0)).astype(np.float32)
        y0, x0 = iy0 - grid._iy0, ix0 - grid._ix0
        grid.log_odds[y0:y0 + h, x0:x0 + w] = lo
        grid.mark_dirty((y0, y0 + h, x0, x0 + w))
        return grid


def _in_runs(mask: np.ndarray, n: int) -> np.ndarray:
    """True where ``mask`` is part of a run of at least ``n`` consecutive True values (in beam order)."""
    if n <= 1 or mask.size < n:
        return mask.copy() if n <= 1 else np.zeros_like(mask)
    full = np.ones(mask.size - n + 1, dtype=bool)
    for k in range(n):
        full &= mask[k : mask.size - n + 1 + k]
    out = np.zeros_like(mask)
    for k in range(n):
        out[k : mask.size - n + 1 + k] |= full
    return out


@numba.njit(cache=True, nogil=True)
def _all_below_around(values: np.ndarray, ij: np.ndarray, n: int, below: np.float32) -> np.ndarray:  # pragma: no cover - compiled
    """Bool (K,): is every cell of ``values`` within ``n`` cells (a square) of each cell ``ij`` (K, 2) below
    ``below``? A square that reaches past the grid is not."""
    h, w = values.shape
    out = np.zeros(ij.shape[0], dtype=np.bool_)
    for k in range(ij.shape[0]):
        y0, x0 = ij[k, 0] - n, ij[k, 1] - n
        if y0 < 0 or x0 < 0 or ij[k, 0] + n >= h or ij[k, 1] + n >= w:
            continue
        ok = True
        for y in range(y0, y0 + 2 * n + 1):
            for x in range(x0, x0 + 2 * n + 1):
                if not values[y, x] < below:
                    ok = False
                    break
            if not ok:
                break
        out[k] = ok
    return out


@numba.njit(cache=True, nogil=True)
def _all_free_along(values: np.ndarray, ox: float, oy: float, dx: float, dy: float, t: np.ndarray, res: float,
                    ix0: int, iy0: int, free_below: np.float32) -> bool:  # pragma: no cover - compiled
    h, w = values.shape
    for k in range(t.shape[0]):
        ix = int(math.floor((ox + dx * t[k]) / res)) - ix0
        iy = int(math.floor((oy + dy * t[k]) / res)) - iy0
        if iy < 0 or iy >= h or ix < 0 or ix >= w or not values[iy, ix] < free_below:
            return False
    return True


def compile_kernels() -> None:
    """Compile (or load from numba's cache) the grid's kernels now, not in a control cycle."""
    values = np.zeros((3, 3), dtype=np.float32)
    _all_below_around(values, np.ones((1, 2), dtype=np.int64), 1, np.float32(0.0))
    _all_free_along(values, 0.0, 0.0, 1.0, 1.0, np.zeros(1), 1.0, 0, 0, np.float32(0.0))
