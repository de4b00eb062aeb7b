"""The one 2D ray caster: batches of poses x beams against an occupancy grid, vectorised in numpy.

Emulated scanners, the world model and the batch training simulator all call :func:`cast`, so what a
policy learns to read on the fast path is what the bytes path reports.

Algorithm: sphere tracing on a distance field, finished by exact grid traversal near walls. The field
(:class:`RayField`, built once per map) stores for every free cell a lower bound, in cells, on the distance
from *any point of that cell* to *any occupied cell*: the Euclidean distance transform of the occupied mask
dilated by one cell (for cell offset (dx, dy) the distance between squares is at least
``hypot(max(|dx|-1, 0), max(|dy|-1, 0))``, which is the centre distance to the dilated set). A ray may
therefore jump that far without meeting a wall. Where the bound is 0 (the cell touches a wall) the ray
takes one exact Amanatides-Woo step to the next cell boundary instead, so a hit is reported at the boundary
of the first occupied cell the ray enters: the same answer as exact traversal, but with open space crossed
in a few jumps. Each ray is marched on its own in one compiled loop (:func:`_march`, numba, float32
throughout): a scan of a few hundred beams costs a round of numpy calls per step otherwise, 1.6-2.6 ms a
scan in a 100 m building against 0.15 ms compiled. A ray's range never depends on the batch it was cast in.

Conventions: ranges in metres from the ray origin; the hit point is where the ray enters the first
occupied cell (an origin inside an occupied cell gives 0). Space outside the grid is free. A ray that meets
nothing within ``max_range`` returns ``miss`` (``+inf`` by default, REP-117's "no return"; pass
``miss=max_range`` for simulators that clip).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from scipy.ndimage import distance_transform_edt

from p3dx_driver.sim.map_file import OccupancyMap

#: Clearance value stored for occupied cells.
_OCCUPIED = np.float32(-1.0)
#: Clearance value of the one-cell frame around the grid: a ray that reaches it has left the map.
_OUTSIDE = np.float32(-2.0)
#: Stand-in for a zero direction component, so 1/d stays finite and the axis is never chosen.
_TINY = 1e-20


@dataclass(frozen=True, eq=False)
class RayField:
    """Per-map data the caster needs, built once by :meth:`from_map` or :meth:`from_mask`.

    :ivar occupied: bool (H, W), ``[iy, ix]`` with row 0 at the bottom, True where beams stop.
    :ivar clearance: float32 (H, W): -1 on occupied cells, else a lower bound (cells) on the distance from
        any point of the cell to any occupied cell.
    :ivar padded: float32 (H + 2, W + 2), flattened: the clearance capped by the distance to the grid's
        edge (so a jump never leaves the grid) inside a one-cell frame of -2 (left the map). This is the
        caster's lookup table; the frame replaces per-step bounds checks.
    :ivar resolution: cell edge (m).
    :ivar origin_xy: world position (m) of the lower-left corner of cell [0, 0].
    """

    occupied: np.ndarray
    clearance: np.ndarray
    padded: np.ndarray
    resolution: float
    origin_xy: tuple[float, float]

    @classmethod
    def from_mask(cls, occupied: np.ndarray, resolution: float, origin_xy: tuple[float, float]) -> RayField:
        """Build the field for a bool obstacle mask (row 0 = bottom)."""
        mask = np.array(occupied, dtype=bool, copy=True)
        if mask.ndim != 2 or mask.size == 0:
            raise ValueError(f"occupied must be a non-empty 2D mask, got shape {mask.shape}")
        if not mask.any():
            clearance = np.full(mask.shape, float(sum(mask.shape)), dtype=np.float32)
        else:
            clearance = distance_transform_edt(~_dilate3(mask)).astype(np.float32)
            clearance[mask] = _OCCUPIED
        h, w = mask.shape
        iy, ix = np.mgrid[0:h, 0:w]
        to_edge = np.minimum(np.minimum(ix, w - 1 - ix), np.minimum(iy, h - 1 - iy)).astype(np.float32)
        padded = np.full((h + 2, w + 2), _OUTSIDE, dtype=np.float32)
        padded[1:-1, 1:-1] = np.where(mask, _OCCUPIED, np.minimum(clearance, to_edge))
        padded = padded.ravel()
        for array in (mask, clearance, padded):
            array.setflags(write=False)
        return cls(mask, clearance, padded, float(resolution), (float(origin_xy[0]), float(origin_xy[1])))

    @classmethod
    def from_map(cls, occupancy_map: OccupancyMap) -> RayField:
        """Build the field for a map; unknown cells let beams through, like free ones."""
        ox, oy, _ = occupancy_map.origin
        return cls.from_mask(occupancy_map.occupied_mask, occupancy_map.resolution, (ox, oy))


def _dilate3(mask: np.ndarray) -> np.ndarray:
    """3x3 binary dilation (8-neighbourhood), by shifted ORs."""
    out = mask.copy()
    out[1:, :] |= mask[:-1, :]
    out[:-1, :] |= mask[1:, :]
    rows = out.copy()
    out[:, 1:] |= rows[:, :-1]
    out[:, :-1] |= rows[:, 1:]
    return out


def cast(
    field: RayField,
    origins_xy: np.ndarray,
    angles: np.ndarray,
    max_range: float,
    *,
    miss: float = np.inf,
) -> np.ndarray:
    """Ranges (m, float32, shape (N, B)) of rays from ``origins_xy`` (N, 2) along world-frame ``angles``.

    ``angles`` (rad, CCW from world +x) must broadcast to (N, B): pass (B,) for one beam fan shared by all
    origins, or (N, B) when each pose has its own heading added. Rays with nothing within ``max_range``
    give ``miss``.
    """
    origins = np.asarray(origins_xy, dtype=np.float64).reshape(-1, 2)
    n = origins.shape[0]
    theta = np.broadcast_to(np.asarray(angles, dtype=np.float64), (n, np.shape(angles)[-1]))
    shape = theta.shape
    res = field.resolution
    height, width = field.occupied.shape
    out = np.full(shape[0] * shape[1], np.float32(miss), dtype=np.float32)
    if out.size == 0:
        return out.reshape(shape)

    dx = np.cos(theta).astype(np.float32).ravel()
    dy = np.sin(theta).astype(np.float32).ravel()
    dx[dx == 0] = _TINY
    dy[dy == 0] = _TINY
    px = np.repeat(((origins[:, 0] - field.origin_xy[0]) / res).astype(np.float32), shape[1])
    py = np.repeat(((origins[:, 1] - field.origin_xy[1]) / res).astype(np.float32), shape[1])
    _march(field.padded, width, height, px, py, dx, dy, np.float32(max_range / res), np.float32(res), out)
    return out.reshape(shape)


@numba.njit(cache=True)
def _march(table: np.ndarray, width: int, height: int, px: np.ndarray, py: np.ndarray, dx: np.ndarray,
           dy: np.ndarray, t_max: np.float32, res: np.float32, out: np.ndarray) -> None:
    """March every ray (origin ``px, py`` and direction ``dx, dy`` in cells, float32) through the field's
    lookup table, writing ``t * res`` into ``out`` where it enters an occupied cell.

    Every constant is float32 and nothing is fused (no fastmath), so this is the IEEE float32 arithmetic
    the vectorised numpy march did, in the same order, and gives the same ranges bit for bit. Cell indices
    are integral float32 for the same reason.
    """
    w32, h32 = np.float32(width), np.float32(height)
    zero, one = np.float32(0.0), np.float32(1.0)
    row, offset, last = width + 2, width + 3, table.size - 1
    budget = 4 * (width + height) + 8  # steps; no ray needs more
    for i in range(px.size):
        x0, y0, ddx, ddy = px[i], py[i], dx[i], dy[i]
        inv_x, inv_y = one / ddx, one / ddy
        # Enter the grid box [0, W] x [0, H] (slab method) if the origin lies outside it.
        tx0, tx1 = -x0 * inv_x, (w32 - x0) * inv_x
        ty0, ty1 = -y0 * inv_y, (h32 - y0) * inv_y
        t = max(max(min(tx0, tx1), min(ty0, ty1)), zero)
        if not (t <= min(max(tx0, tx1), max(ty0, ty1)) and t <= t_max):
            continue
        ix = min(max(np.floor(x0 + t * ddx), zero), w32 - one)
        iy = min(max(np.floor(y0 + t * ddy), zero), h32 - one)
        step_x = one if ddx > 0 else -one
        step_y = one if ddy > 0 else -one
        # The next x boundary is at ix + (dx > 0): tx = (ix + edge_x) / dx with edge_x folding in -px.
        edge_x = (one if ddx > 0 else zero) - x0
        edge_y = (one if ddy > 0 else zero) - y0
        for _ in range(budget):
            c = table[min(max(int(iy) * row + int(ix) + offset, 0), last)]
            if c < 0:
                if c == _OCCUPIED:
                    out[i] = t * res
                break
            if c > 0:
                t = t + c
                ix, iy = np.floor(x0 + t * ddx), np.floor(y0 + t * ddy)
            else:
                tx = (ix + edge_x) * inv_x
                ty = (iy + edge_y) * inv_y
                if tx < ty:
                    t, ix = tx, ix + step_x
                else:
                    t, iy = ty, iy + step_y
            if not t <= t_max:
                break


def compile_kernels() -> None:
    """Compile (or load from numba's cache) the caster's loop now, on a tiny field: an emulator serving in
    real time calls this before it serves, since a first compile holds the interpreter for about 2 s, and
    in one process with the robot's client that is a 2 s hole in the SIP stream (seen as a 1.95 s gap
    between the first two scans of a ``--realtime`` run)."""
    mask = np.zeros((4, 4), dtype=bool)
    mask[0, :] = True
    cast(RayField.from_mask(mask, 1.0, (0.0, 0.0)), np.array([[2.0, 2.0]]), np.array([-1.0, 1.0]), 3.0)


def cast_reference(
    field: RayField,
    origins_xy: np.ndarray,
    angles: np.ndarray,
    max_range: float,
    *,
    miss: float = np.inf,
) -> np.ndarray:
    """The same contract as :func:`cast`, by plain exact cell traversal per ray in float64.

    Slow and obviously correct: the yardstick :func:`cast` is tested against.
    """
    origins = np.asarray(origins_xy, dtype=np.float64).reshape(-1, 2)
    theta = np.broadcast_to(np.asarray(angles, dtype=np.float64), (origins.shape[0], np.shape(angles)[-1]))
    out = np.full(theta.shape, miss, dtype=np.float64)
    for i, j in np.ndindex(*theta.shape):
        x = (origins[i, 0] - field.origin_xy[0]) / field.resolution
        y = (origins[i, 1] - field.origin_xy[1]) / field.resolution
        t = _traverse(field.occupied, x, y, float(theta[i, j]), max_range / field.resolution)
        if t is not None:
            out[i, j] = t * field.resolution
    return out


def _traverse(occupied: np.ndarray, x: float, y: float, theta: float, t_max: float) -> float | None:
    """Amanatides-Woo traversal in cell units; the ray parameter where it enters an occupied cell."""
    height, width = occupied.shape
    dx, dy = np.cos(theta), np.sin(theta)
    dx = dx if dx != 0 else _TINY
    dy = dy if dy != 0 else _TINY
    tx0, tx1 = -x / dx, (width - x) / dx
    ty0, ty1 = -y / dy, (height - y) / dy
    t = max(min(tx0, tx1), min(ty0, ty1), 0.0)
    if t > min(max(tx0, tx1), max(ty0, ty1)) or t > t_max:
        return None
    ix = min(max(int(np.floor(x + t * dx)), 0), width - 1)
    iy = min(max(int(np.floor(y + t * dy)), 0), height - 1)
    while 0 <= ix < width and 0 <= iy < height and t <= t_max:
        if occupied[iy, ix]:
            return t
        tx = (ix + (dx > 0) - x) / dx
        ty = (iy + (dy > 0) - y) / dy
        if tx < ty:
            t, ix = tx, ix + (1 if dx > 0 else -1)
        else:
            t, iy = ty, iy + (1 if dy > 0 else -1)
    return None
