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
in a few jumps. Every iteration runs over all still-active rays at once, until only a few (long rays down
corridors) are left: those finish one by one on numpy scalars, by the same float32 operations in the same
order, because a round of array operations costs the same for 5 rays as for 500. So a ray's range never
depends on the batch it was cast in.

Conventions: ranges in metres from the ray origin; the hit point is where the ray enters the first
occupied cell (an origin inside an occupied cell gives 0). Space outside the grid is free. A ray that meets
nothing within ``max_range`` returns ``miss`` (``+inf`` by default, REP-117's "no return"; pass
``miss=max_range`` for simulators that clip).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import distance_transform_edt

from p3dx_driver.sim.map_file import OccupancyMap

#: Clearance value stored for occupied cells.
_OCCUPIED = np.float32(-1.0)
#: Clearance value of the one-cell frame around the grid: a ray that reaches it has left the map.
_OUTSIDE = np.float32(-2.0)
#: Stand-in for a zero direction component, so 1/d stays finite and the axis is never chosen.
_TINY = 1e-20
#: Compact the active-ray arrays once this fraction of them has finished.
_COMPACT_AT = 0.25
#: Finish the rays one by one (:func:`_finish_ray`) once this few are left.
_SCALAR_AT = 24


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
    inv_x, inv_y = np.float32(1) / dx, np.float32(1) / dy
    t_max = np.float32(max_range / res)

    # Enter the grid box [0, W] x [0, H] (slab method) if the origin lies outside it.
    tx0, tx1 = -px * inv_x, (width - px) * inv_x
    ty0, ty1 = -py * inv_y, (height - py) * inv_y
    t_in = np.maximum(np.maximum(np.minimum(tx0, tx1), np.minimum(ty0, ty1)), np.float32(0))
    t_out = np.minimum(np.maximum(tx0, tx1), np.maximum(ty0, ty1))
    ray = np.flatnonzero((t_in <= t_out) & (t_in <= t_max))
    px, py, dx, dy, inv_x, inv_y, t = px[ray], py[ray], dx[ray], dy[ray], inv_x[ray], inv_y[ray], t_in[ray]
    # Cell indices are kept as integral float32 so every operation below stays in float32.
    ix = np.clip(np.floor(px + t * dx), 0, width - 1)
    iy = np.clip(np.floor(py + t * dy), 0, height - 1)
    step_x = np.where(dx > 0, 1, -1).astype(np.float32)
    step_y = np.where(dy > 0, 1, -1).astype(np.float32)
    # The next x boundary is at ix + (dx > 0): tx = (ix + edge_x) / dx with edge_x folding in -px.
    edge_x = (dx > 0).astype(np.float32) - px
    edge_y = (dy > 0).astype(np.float32) - py

    table, row = field.padded, np.float32(width + 2)
    offset = np.float32(width + 3)
    live = np.ones(ray.size, dtype=bool)
    n_live = ray.size
    budget = 4 * (width + height) + 8  # iterations; no ray needs more
    while n_live > _SCALAR_AT and budget > 0:
        budget -= 1
        # Finished rays keep drifting until the next compaction; ``clip`` keeps their lookups in range.
        c = table.take((iy * row + ix + offset).astype(np.intp), mode="clip")
        stop = live & (c < 0)
        if stop.any():
            hit = stop & (c == _OCCUPIED)
            out[ray[hit]] = t[hit] * np.float32(res)
            live &= ~stop
        # Both moves for every ray; the right one per ray is picked with ``jump``.
        tx = (ix + edge_x) * inv_x
        ty = (iy + edge_y) * inv_y
        along_x = tx < ty
        jump = c > 0
        t = np.where(jump, t + c, np.minimum(tx, ty))
        ix = np.where(jump, np.floor(px + t * dx), ix + step_x * along_x)
        iy = np.where(jump, np.floor(py + t * dy), iy + step_y * ~along_x)
        live &= t <= t_max
        alive = int(np.count_nonzero(live))
        if alive < (1 - _COMPACT_AT) * n_live:
            keep = np.flatnonzero(live)
            ray, px, py, dx, dy = ray[keep], px[keep], py[keep], dx[keep], dy[keep]
            inv_x, inv_y, t, ix, iy = inv_x[keep], inv_y[keep], t[keep], ix[keep], iy[keep]
            step_x, step_y, edge_x, edge_y = step_x[keep], step_y[keep], edge_x[keep], edge_y[keep]
            live = np.ones(keep.size, dtype=bool)
            n_live = keep.size
    for k in np.flatnonzero(live):
        hit_t = _finish_ray(table, width, int(ix[k]), int(iy[k]), t[k], px[k], py[k], dx[k], dy[k],
                            inv_x[k], inv_y[k], step_x[k], step_y[k], edge_x[k], edge_y[k], t_max, budget)
        if hit_t is not None:
            out[ray[k]] = hit_t * np.float32(res)
    return out.reshape(shape)


def _finish_ray(table: np.ndarray, width: int, ix: int, iy: int, t: np.float32, px: np.float32,
                py: np.float32, dx: np.float32, dy: np.float32, inv_x: np.float32, inv_y: np.float32,
                step_x: np.float32, step_y: np.float32, edge_x: np.float32, edge_y: np.float32,
                t_max: np.float32, budget: int) -> np.float32 | None:
    """One ray of :func:`cast`'s loop, continued alone: the same float32 operations in the same order, so
    a ray ends exactly where the vectorised loop would have ended it.

    The last few rays of a batch (long ones down corridors) would otherwise cost a whole round of array
    operations per step each; on numpy scalars a step costs a small fraction of that.
    """
    sx, sy = int(step_x), int(step_y)
    row, offset, last = width + 2, width + 3, table.size - 1
    for _ in range(budget):
        c = table[min(max(iy * row + ix + offset, 0), last)]
        if c < 0:
            return t if c == _OCCUPIED else None
        if c > 0:
            t = t + c
            ix, iy = math.floor(px + t * dx), math.floor(py + t * dy)
        else:
            tx = (ix + edge_x) * inv_x
            ty = (iy + edge_y) * inv_y
            if tx < ty:
                t, ix = tx, ix + sx
            else:
                t, iy = ty, iy + sy
        if not t <= t_max:
            return None
    return None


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
