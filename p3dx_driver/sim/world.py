"""The world model: a static map, people walking in it, and the geometric queries robots and scanners ask.

One world serves the byte-level emulator and the batch training simulator, so both see the same walls
and the same people. The world knows no robot: kinematics live elsewhere and ask :meth:`World.sweep`
whether a move is free. A :class:`World` is immutable; :meth:`World.step` returns the world ``dt`` later,
which keeps lockstep runs reproducible (a world is a value, and the same seed gives the same run).

Conventions: SI units, world frame (REP-103). Grid cells outside the map count as free, as in the ray
caster; every map this stack builds or ships has an obstacle frame, so a robot never gets there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np
from scipy.ndimage import distance_transform_edt, label

from p3dx_driver.sim.footprint import Footprint, interpolate_motion
from p3dx_driver.sim.map_file import FREE, OCCUPIED, OccupancyMap
from p3dx_driver.sim.raycast import RayField, cast

#: The seed of :func:`default_world`: a small office, the embedded world every tool can start from.
DEFAULT_SEED = 3
#: Person disc radius (m), roughly shoulder half-width.
PERSON_RADIUS = 0.25


@dataclass(frozen=True, eq=False)
class Person:
    """A disc walking back and forth along a polyline at constant speed.

    Position is a pure function of time, so stepping a world by many small or one large ``dt`` agrees.

    :ivar path: waypoints (K >= 2, 2) in metres; the walker goes first to last and back.
    :ivar speed: m/s along the path.
    :ivar radius: disc radius (m).
    :ivar phase: arc length (m) already walked at time 0, on the out-and-back loop of length 2 L.
    :ivar waits: recent intervals (start, end) of world time, oldest first, in which the walker stood still
        (made way for a robot); ``phase`` already has them taken off. Kept so that a time before a wait
        (a beam measured earlier in a sweep) finds the walker where it really was, not back along its
        path as a phase lowered after the fact would put it.
    """

    path: np.ndarray
    speed: float
    radius: float = PERSON_RADIUS
    phase: float = 0.0
    waits: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        path = np.array(self.path, dtype=np.float64, copy=True)
        if path.ndim != 2 or path.shape[0] < 2 or path.shape[1] != 2:
            raise ValueError(f"path must be (K >= 2, 2) waypoints, got shape {path.shape}")
        if self.speed < 0 or self.radius <= 0:
            raise ValueError("speed must be >= 0 and radius > 0")
        path.setflags(write=False)
        object.__setattr__(self, "path", path)
        # the path's arc lengths, asked for at every physics step and beam batch
        seg = np.hypot(*np.diff(path, axis=0).T)
        object.__setattr__(self, "_seg", np.where(seg > 0, seg, np.inf))  # a repeated waypoint: f = 0
        object.__setattr__(self, "_cum", np.concatenate([[0.0], np.cumsum(seg)]))
        object.__setattr__(self, "_length", float(seg.sum()))

    def position(self, t: float | np.ndarray) -> np.ndarray:
        """Centre (x, y) in metres at world time(s) ``t`` (s): shape (2,) for a scalar, (..., 2) for an array.

        Vectorised over time so a scanner whose beams are measured at different instants sees the walker
        where it was at each beam.
        """
        t = np.asarray(t, dtype=np.float64)
        length = self._length
        if length == 0:
            return np.broadcast_to(self.path[0], t.shape + (2,)).copy()
        s = self.phase + self.speed * t
        if self.waits:
            # Waits that ended after t had not yet been taken off the phase at t.
            a, b = np.array(self.waits, dtype=np.float64).T
            s = s + self.speed * np.clip(b - np.maximum(a, t[..., None]), 0.0, None).sum(axis=-1)
        s = s % (2 * length)
        s = np.where(s > length, 2 * length - s, s)
        k = np.minimum(np.searchsorted(self._cum, s, side="right") - 1, len(self._seg) - 1)
        f = (s - self._cum[k]) / self._seg[k]
        return self.path[k] + f[..., None] * (self.path[k + 1] - self.path[k])


@dataclass(frozen=True, eq=False)
class World:
    """Static map plus moving discs at one instant.

    :ivar static_map: the occupancy map (unknown cells count as free).
    :ivar field: the ray caster's precomputed field for ``static_map``.
    :ivar people: moving obstacles.
    :ivar time: world time (s) of this snapshot.
    :ivar laser_field: what the laser casts against where it differs from ``field``: the map without the
        obstacles a laser does not see (glass it passes through, clutter below its scan plane), which the
        body still hits and the sonar still hears. None: the laser sees every obstacle.
    """

    static_map: OccupancyMap
    field: RayField
    people: tuple[Person, ...] = ()
    time: float = 0.0
    laser_field: RayField | None = None
    #: What is worked out once per map and shared by every snapshot of it (:meth:`step` and
    #: ``replace`` hand the same dict on): the surface normals.
    shared: dict = field(default_factory=dict, repr=False)

    @classmethod
    def from_map(cls, occupancy_map: OccupancyMap, people: tuple[Person, ...] = (),
                 laser_invisible: np.ndarray | None = None) -> World:
        """Wrap a loaded or generated map; builds the distance fields once.

        :param laser_invisible: bool mask of the map's occupied cells the laser does not see (glass, low
            clutter); they stay obstacles for collisions and the sonar.
        """
        laser_field = None
        if laser_invisible is not None and bool(np.any(laser_invisible)):
            grid = np.where(np.asarray(laser_invisible, dtype=bool), FREE, occupancy_map.occupancy).astype(np.int8)
            laser_field = RayField.from_map(replace(occupancy_map, occupancy=grid))
        return cls(occupancy_map, RayField.from_map(occupancy_map), tuple(people), 0.0, laser_field)

    @property
    def laser_view(self) -> RayField:
        """The field the laser casts against."""
        return self.field if self.laser_field is None else self.laser_field

    def step(self, dt: float) -> World:
        """The same world ``dt`` seconds later (only the people move)."""
        return replace(self, time=self.time + float(dt))

    @cached_property
    def people_xy(self) -> np.ndarray:
        """(K, 2) centres of the people now (a world is one instant, so computed once per snapshot)."""
        xy = np.stack([p.position(self.time) for p in self.people]) if self.people else np.zeros((0, 2))
        xy.setflags(write=False)  # shared by every caller of this snapshot
        return xy

    @property
    def people_radius(self) -> np.ndarray:
        """(K,) radii of the people."""
        return np.array([p.radius for p in self.people], dtype=np.float64)

    def ranges(
        self,
        poses: np.ndarray,
        beam_angles: np.ndarray,
        max_range: float,
        *,
        miss: float = np.inf,
        dynamic: bool = True,
    ) -> np.ndarray:
        """What a scanner at each pose sees: ranges (m, float32) of shape (N, B), or (B,) for one pose.

        :param poses: sensor poses (x, y, yaw) in the world, (N, 3) or (3,).
        :param beam_angles: beam directions in the sensor frame (rad, CCW), (B,).
        :param miss: value for beams that meet nothing within ``max_range``.
        :param dynamic: include the people.
        """
        pose = np.asarray(poses, dtype=np.float64)
        single = pose.ndim == 1
        pose = pose.reshape(-1, 3)
        theta = pose[:, 2:3] + np.asarray(beam_angles, dtype=np.float64)[None, :]
        out = cast(self.laser_view, pose[:, :2], theta, max_range, miss=miss)
        if dynamic and self.people:
            t_disc = _ray_disc_hits(pose[:, :2], theta, self.people_xy, self.people_radius)
            closer = (t_disc <= max_range) & ((t_disc < out) | (out == np.float32(miss)))
            out = np.where(closer, t_disc.astype(np.float32), out)
        return out[0] if single else out

    def beam_ranges(
        self,
        origins_xy: np.ndarray,
        theta: np.ndarray,
        max_range: float,
        *,
        dt: np.ndarray | None = None,
        miss: float = np.inf,
    ) -> np.ndarray:
        """Ranges (m, float32, (N,)) of single beams, each from its own origin (N, 2) along world angle ``theta`` (N,).

        For a scanner that sweeps while the robot moves: every beam has its own pose, and ``dt`` (N,), the
        seconds after this snapshot at which it is measured, places the people where they are at that beam.
        """
        origins = np.asarray(origins_xy, dtype=np.float64).reshape(-1, 2)
        th = np.asarray(theta, dtype=np.float64).reshape(-1, 1)
        out = cast(self.laser_view, origins, th, max_range, miss=miss)
        if self.people:
            at = self.time + (np.zeros(len(origins)) if dt is None else np.asarray(dt, dtype=np.float64).ravel())
            centres = np.stack([p.position(at) for p in self.people], axis=1)  # (N, K, 2)
            t_disc = _ray_disc_hits(origins, th, centres, self.people_radius)
            closer = (t_disc <= max_range) & ((t_disc < out) | (out == np.float32(miss)))
            out = np.where(closer, t_disc.astype(np.float32), out)
        return out[:, 0]

    @property
    def surface_normals(self) -> np.ndarray:
        """(H, W, 2) unit normals of the map's obstacle surfaces, pointing out into free space (0 where the
        occupancy is flat: inside walls, in open space, and at sharp corners where the smoothed gradient
        cancels). What a sonar's specular echo depends on. Computed once per map, shared by snapshots."""
        if "normals" in self.shared:
            return self.shared["normals"]
        from scipy.ndimage import uniform_filter

        occ = uniform_filter(self.static_map.occupied_mask.astype(np.float64), size=3, mode="nearest")
        gy, gx = np.gradient(occ)
        norm = np.hypot(gx, gy)
        ok = norm > 0.05
        out = np.zeros(occ.shape + (2,))
        out[ok, 0], out[ok, 1] = -gx[ok] / norm[ok], -gy[ok] / norm[ok]
        self.shared["normals"] = out
        return out

    def sonar_ranges(self, poses: np.ndarray, ray_offsets: np.ndarray, max_range: float,
                     max_incidence_rad: float) -> np.ndarray:
        """What sonar transducers at ``poses`` (K, 3) hear: the nearest echo (m) among rays spread over the
        cone (``ray_offsets``, rad from the axis), or +inf when none comes back.

        The sonar hears every obstacle, glass and low clutter included (``field``, not the laser's). A
        ray echoes off a wall only when it meets the surface within ``max_incidence_rad`` of its normal
        (the echo of a smooth surface met at a shallow angle goes off elsewhere); corners, where the
        normal is undefined, and people always echo.
        """
        pose = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        theta = pose[:, 2:3] + np.asarray(ray_offsets, dtype=np.float64)[None, :]
        r = cast(self.field, pose[:, :2], theta, max_range, miss=np.inf).astype(np.float64)
        hit = np.isfinite(r)
        dx, dy = np.cos(theta), np.sin(theta)
        grid = self.static_map
        # the normal is read just in front of the surface: inside a thin wall the smoothed occupancy peaks
        # and its gradient vanishes
        before = np.maximum(np.where(hit, r, 0.0) - 0.5 * grid.resolution, 0.0)
        px = pose[:, 0:1] + dx * before
        py = pose[:, 1:2] + dy * before
        ix = np.clip(np.floor((px - grid.origin[0]) / grid.resolution).astype(np.int64), 0, grid.occupancy.shape[1] - 1)
        iy = np.clip(np.floor((py - grid.origin[1]) / grid.resolution).astype(np.int64), 0, grid.occupancy.shape[0] - 1)
        n = self.surface_normals[iy, ix]
        facing = -(dx * n[..., 0] + dy * n[..., 1])  # cos of the incidence; 0 where no normal
        flat = (n[..., 0] == 0) & (n[..., 1] == 0)
        echo = hit & (flat | (facing >= math.cos(max_incidence_rad)))
        out = np.where(echo, r, np.inf)
        if self.people:
            t_disc = _ray_disc_hits(pose[:, :2], theta, self.people_xy, self.people_radius).astype(np.float64)
            out = np.where((t_disc <= max_range) & (t_disc < out), t_disc, out)
        return out.min(axis=1)

    def collides(self, xy: np.ndarray, radius: float, *, dynamic: bool = True) -> np.ndarray:
        """Bool (...,): does a disc of ``radius`` (m) centred at ``xy`` (..., 2) touch a wall or a person.

        Exact against the grid's cell squares (touching counts).
        """
        p = np.asarray(xy, dtype=np.float64)
        flat = p.reshape(-1, 2)
        hit = _disc_hits_cells(self.static_map, self.field, flat, float(radius))
        if dynamic and self.people:
            gap = np.hypot(*(flat[:, None, :] - self.people_xy[None, :, :]).transpose(2, 0, 1))
            hit |= (gap <= radius + self.people_radius[None, :]).any(axis=1)
        return hit.reshape(p.shape[:-1])

    def sweep(self, from_xy: np.ndarray, to_xy: np.ndarray, radius: float, *, dynamic: bool = True) -> np.ndarray:
        """Fraction (...,) in [0, 1] of the straight move ``from_xy -> to_xy`` a disc can make before contact.

        1.0 means the whole move is free; 0.0 means the start already touches something. The disc is
        tested at sub-cell spacing (at most a quarter cell, and at most half the radius), so it cannot
        jump across a one-cell wall; the fraction returned is that of the last free sample.
        """
        a = np.asarray(from_xy, dtype=np.float64)
        b = np.broadcast_to(np.asarray(to_xy, dtype=np.float64), a.shape)
        a2, b2 = a.reshape(-1, 2), b.reshape(-1, 2)
        spacing = self.static_map.resolution / 4
        if radius > 0:
            spacing = min(spacing, radius / 2)
        longest = float(np.hypot(*(b2 - a2).T).max()) if a2.size else 0.0
        n = max(2, math.ceil(longest / spacing) + 1)
        f = np.linspace(0.0, 1.0, n)
        samples = a2[:, None, :] + f[None, :, None] * (b2 - a2)[:, None, :]
        blocked = self.collides(samples, radius, dynamic=dynamic)
        first = np.argmax(blocked, axis=1)
        fraction = np.where(blocked.any(axis=1), f[np.maximum(first - 1, 0)], 1.0)
        fraction[blocked[:, 0]] = 0.0
        return fraction.reshape(a.shape[:-1])

    def collides_footprint(self, poses: np.ndarray, footprint: Footprint, *, dynamic: bool = True) -> np.ndarray:
        """Bool (...,): does the robot's ``footprint`` at ``poses`` (..., 3) touch a wall or a person.

        Exact against the grid's cell squares (see :meth:`Footprint.hits_squares`); poses whose cell the
        ray field proves farther than the footprint's circumradius from every wall are cleared unsampled.
        """
        q = np.asarray(poses, dtype=np.float64)
        flat = q.reshape(-1, 3)
        hit = _footprint_hits_cells(self.static_map, self.field, flat, footprint)
        if dynamic and self.people:
            hit |= self._footprint_hits_people(flat, footprint)
        return hit.reshape(q.shape[:-1])

    def sweep_footprint(self, start: np.ndarray, end: np.ndarray, footprint: Footprint, *,
                        dynamic: bool = True) -> np.ndarray:
        """Fraction (...,) in [0, 1] of the move ``start -> end`` (poses (..., 3); position linear, heading
        the short way) the footprint can make before contact; 0.0 when the start already touches.

        Sampled so that no point of the body moves more than a quarter cell between samples, so a
        corner cannot jump across a one-cell wall while the robot turns. The samples of one move lie
        within a few cells of each other, so the occupied cells near them are gathered once per move
        (:func:`_footprint_sweep_hits`), the same exact test as :meth:`collides_footprint` at a fraction
        of its cost.
        """
        a = np.asarray(start, dtype=np.float64)
        b = np.broadcast_to(np.asarray(end, dtype=np.float64), a.shape)
        a2, b2 = a.reshape(-1, 3), b.reshape(-1, 3)
        dth = np.abs((b2[:, 2] - a2[:, 2] + math.pi) % (2 * math.pi) - math.pi)
        travel = np.hypot(*(b2[:, :2] - a2[:, :2]).T) + footprint.circumradius * dth
        longest = float(travel.max()) if len(a2) else 0.0
        n = max(2, math.ceil(longest / (self.static_map.resolution / 4)) + 1)
        f = np.linspace(0.0, 1.0, n)
        poses = interpolate_motion(a2, b2, f)  # (N, n, 3)
        blocked = np.zeros(poses.shape[:2], dtype=bool)
        for i in range(len(poses)):
            blocked[i] = _footprint_sweep_hits(self.static_map, self.field, poses[i], footprint)
        if dynamic and self.people:
            blocked |= self._footprint_hits_people(poses.reshape(-1, 3), footprint).reshape(blocked.shape)
        first = np.argmax(blocked, axis=1)
        fraction = np.where(blocked.any(axis=1), f[np.maximum(first - 1, 0)], 1.0)
        fraction[blocked[:, 0]] = 0.0
        return fraction.reshape(a.shape[:-1])

    def _footprint_hits_people(self, poses: np.ndarray, footprint: Footprint) -> np.ndarray:
        """Bool (N,): does the footprint at poses (N, 3) touch a person's disc."""
        hit = np.zeros(len(poses), dtype=bool)
        c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        for k, centre in enumerate(self.people_xy):
            rel = centre - poses[:, :2]
            body = np.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]], axis=-1)
            hit |= footprint.signed_distance(body) <= self.people[k].radius
        return hit

    def clearance_at(self, x: float, y: float, *, dynamic: bool = True) -> float:
        """A lower bound (m) on the distance from the point (x, y) to any wall (and person): the ray field's
        bound for the point's cell, -inf outside the grid (no bound is stored there).

        Scalar, for the one question a robot asks every physics step: a move shorter than this minus the
        disc's radius cannot touch anything, so it needs no :meth:`sweep`.
        """
        grid = self.static_map
        ix = math.floor((x - grid.origin[0]) / grid.resolution)  # OccupancyMap.world_to_cell's arithmetic
        iy = math.floor((y - grid.origin[1]) / grid.resolution)
        h, w = grid.shape
        if not (0 <= ix < w and 0 <= iy < h):
            return -math.inf
        bound = float(self.field.clearance[iy, ix]) * grid.resolution
        if dynamic and self.people:
            gap = np.hypot(*(self.people_xy - (x, y)).T) - self.people_radius
            bound = min(bound, float(gap.min()))
        return bound

    def traversable(self, radius: float) -> np.ndarray:
        """Bool (H, W): cells whose centre a disc of ``radius`` (m) can occupy without touching a wall."""
        return centre_clearance(self.static_map.occupied_mask) * self.static_map.resolution > radius


def centre_clearance(occupied: np.ndarray) -> np.ndarray:
    """Exact distance (cells) from each cell centre to the nearest occupied cell *square*.

    The closest point of a square to a cell centre always lies on the half-cell lattice (centres, edge
    midpoints, corners), so an EDT on that lattice, with each occupied square as its 3x3 lattice block,
    is exact. ``inf`` everywhere when nothing is occupied.
    """
    h, w = occupied.shape
    if not occupied.any():
        return np.full((h, w), np.inf)
    lattice = np.zeros((2 * h + 1, 2 * w + 1), dtype=bool)
    iy, ix = np.nonzero(occupied)
    for oy in range(3):
        for ox in range(3):
            lattice[2 * iy + oy, 2 * ix + ox] = True
    return distance_transform_edt(~lattice)[1::2, 1::2] / 2.0


def _occupied_near(grid: OccupancyMap, field: RayField, xy: np.ndarray,
                   reach: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The occupied cells within ``reach`` (m, plus a cell) of the points ``xy`` (N, 2) that the ray
    field does not prove clear: ``(near, point, centre)``, the indices of those points, and for every
    such cell the index into ``near`` of its point and the cell's centre (P, 2).

    Cells are read from the field's own occupied mask, which is built once with the world."""
    res = grid.resolution
    cells = grid.world_to_cell(xy)
    inside = grid.in_bounds(cells)
    safe = np.zeros(len(xy), dtype=bool)
    ij = cells[inside]
    safe[inside] = field.clearance[ij[:, 0], ij[:, 1]] * res > reach
    near = np.flatnonzero(~safe)
    if near.size == 0:
        return near, np.zeros(0, dtype=np.int64), np.zeros((0, 2))
    k = math.ceil(reach / res) + 1
    oy, ox = np.mgrid[-k : k + 1, -k : k + 1]
    cand = cells[near][:, None, :] + np.stack([oy.ravel(), ox.ravel()], axis=-1)[None, :, :]
    valid = grid.in_bounds(cand)
    cy = np.clip(cand[..., 0], 0, grid.shape[0] - 1)
    cx = np.clip(cand[..., 1], 0, grid.shape[1] - 1)
    point, cand_k = np.nonzero(valid & field.occupied[cy, cx])
    return near, point, grid.cell_to_world(cand[point, cand_k])


def _disc_hits_cells(grid: OccupancyMap, field: RayField, xy: np.ndarray, radius: float) -> np.ndarray:
    """Exact disc-versus-occupied-squares test; cells far from walls are cleared by the field's bound."""
    hit = np.zeros(len(xy), dtype=bool)
    near, point, centre = _occupied_near(grid, field, xy, radius)
    if point.size == 0:
        return hit
    gap = np.abs(xy[near][point] - centre) - grid.resolution / 2
    touching = np.hypot(np.maximum(gap[:, 0], 0), np.maximum(gap[:, 1], 0)) <= radius
    hit[near[np.unique(point[touching])]] = True
    return hit


def _footprint_hits_cells(grid: OccupancyMap, field: RayField, poses: np.ndarray, footprint: Footprint) -> np.ndarray:
    """Exact footprint-versus-occupied-squares test for poses (N, 3); far poses cleared by the field's bound."""
    res = grid.resolution
    reach = footprint.circumradius
    hit = np.zeros(len(poses), dtype=bool)
    near, point, centres = _occupied_near(grid, field, poses[:, :2], reach)
    if point.size == 0:
        return hit
    # a square farther than the circumradius (plus its half diagonal) from the centre cannot touch
    close = np.hypot(*(centres - poses[near][point, :2]).T) <= reach + res * math.sqrt(0.5)
    point, centres = point[close], centres[close]
    touching = footprint.hits_squares(poses[near], point, centres, 0.5 * res)
    hit[near[np.unique(point[touching])]] = True
    return hit


def _footprint_sweep_hits(grid: OccupancyMap, field: RayField, poses: np.ndarray, footprint: Footprint) -> np.ndarray:
    """Bool (F,): :func:`_footprint_hits_cells` for the poses (F, 3) of one short move, by one gather.

    The occupied cells whose squares could reach any of the poses' circumradius discs lie in one small
    window around the move; they are found there once, and each pose is tested exactly against those
    whose centre is within its circumradius plus a half diagonal (the same cut and the same
    separating-axis test as the per-pose path, so the same answer).
    """
    res = grid.resolution
    h, w = grid.shape
    ox, oy = grid.origin[0], grid.origin[1]
    hit = np.zeros(len(poses), dtype=bool)
    reach = footprint.circumradius + res * math.sqrt(0.5)
    xs, ys = poses[:, 0], poses[:, 1]
    # one cell of slack on each side of the window keeps floor rounding from ever cutting a candidate
    ix0 = max(math.floor((float(xs.min()) - reach - ox) / res) - 1, 0)
    ix1 = min(math.floor((float(xs.max()) + reach - ox) / res) + 2, w)
    iy0 = max(math.floor((float(ys.min()) - reach - oy) / res) - 1, 0)
    iy1 = min(math.floor((float(ys.max()) + reach - oy) / res) + 2, h)
    if ix0 >= ix1 or iy0 >= iy1:
        return hit
    cy, cx = np.nonzero(field.occupied[iy0:iy1, ix0:ix1])
    if cy.size == 0:
        return hit
    centres = grid.cell_to_world(np.stack([cy + iy0, cx + ix0], axis=-1))
    gap = np.hypot(centres[None, :, 0] - xs[:, None], centres[None, :, 1] - ys[:, None])  # (F, P)
    point, cell = np.nonzero(gap <= reach)
    if point.size == 0:
        return hit
    touching = footprint.hits_squares(poses, point, centres[cell], 0.5 * res)
    hit[point[touching]] = True
    return hit


def _ray_disc_hits(origins: np.ndarray, theta: np.ndarray, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """(N, B) distance along each ray to the first disc it meets (0 if it starts inside one), else inf.

    ``centres`` is (K, 2), the same discs for every origin, or (N, K, 2), where they are per origin.
    """
    d = np.stack([np.cos(theta), np.sin(theta)], axis=-1)  # (N, B, 2)
    m = origins[:, None, :] - centres  # (N, K, 2)
    b = np.einsum("nbi,nki->nbk", d, m)
    c = (m**2).sum(-1)[:, None, :] - radii[None, None, :] ** 2  # (N, 1, K)
    disc = b * b - c
    root = np.sqrt(np.maximum(disc, 0))
    near, far = -b - root, -b + root
    t = np.where(c <= 0, 0.0, near)
    ok = (disc >= 0) & (far >= 0) & (t >= 0)
    return np.where(ok, t, np.inf).min(axis=-1)


def generate_world(
    seed: int,
    *,
    size_m: tuple[float, float] = (12.0, 10.0),
    resolution: float = 0.05,
    n_clutter: int = 8,
    n_people: int = 3,
    robot_radius: float = 0.3,
) -> World:
    """A procedural office: rooms split by walls with doors, corridors, clutter, people; deterministic.

    ``size_m`` is the free interior; a 1 m solid frame surrounds it. Doors are 0.9-1.2 m wide, corridors
    1.6-2.0 m, walls 0.1 m. Every cell a disc of ``robot_radius`` fits on is reachable from every other
    such cell (4-connected), which the generator guarantees by construction and checks at the end.
    """
    rng = np.random.default_rng(seed)
    border = _cells(1.0, resolution)
    w_in, h_in = _cells(size_m[0], resolution), _cells(size_m[1], resolution)
    occ = np.ones((h_in + 2 * border, w_in + 2 * border), dtype=bool)
    occ[border:-border, border:-border] = False
    plan = _Planner(rng, occ, resolution)
    plan.split((border, border, border + w_in, border + h_in))
    plan.clutter(n_clutter, robot_radius)
    occ = _keep_largest_component(plan.occ, resolution, robot_radius)
    grid = np.where(occ, OCCUPIED, FREE).astype(np.int8)
    ox = oy = -border * resolution
    world = World.from_map(OccupancyMap(grid, resolution, (ox, oy, 0.0)))
    return replace(world, people=_walkers(rng, world, n_people))


def default_world() -> World:
    """The embedded default world: :func:`generate_world` at :data:`DEFAULT_SEED`."""
    return generate_world(DEFAULT_SEED)


def _cells(metres: float, resolution: float) -> int:
    return int(round(metres / resolution))


class _Planner:
    """Binary space partition of the interior into rooms; each cut wall gets a door (or two, via a corridor).

    Doors leave keep-out zones that later walls and clutter avoid, so a door is never blocked: each cut
    joins two connected halves through a door, hence the whole plan is connected.
    """

    def __init__(self, rng: np.random.Generator, occ: np.ndarray, resolution: float) -> None:
        self.rng, self.occ, self.resolution = rng, occ, resolution
        self.keepout = np.zeros_like(occ)
        self.wall = self.cells(0.1)
        self.min_room = self.cells(2.4)

    def cells(self, metres: float) -> int:
        return _cells(metres, self.resolution)

    def split(self, region: tuple[int, int, int, int]) -> None:
        x0, y0, x1, y1 = region
        vertical = (x1 - x0) >= (y1 - y0)  # cut across the longer side
        span = (x1 - x0) if vertical else (y1 - y0)
        corridor = self.cells(self.rng.uniform(1.6, 2.0)) if span > 3 * self.min_room else 0
        lo = self.min_room
        hi = span - self.min_room - self.wall - (corridor + self.wall if corridor else 0)
        if hi < lo or (span < 2.5 * self.min_room and self.rng.random() < 0.15):
            return
        for _ in range(12):
            at = int(self.rng.integers(lo, hi + 1))
            walls = [at] + ([at + self.wall + corridor] if corridor else [])
            rects = [self._wall_rect(region, vertical, a) for a in walls]
            if not any(self.keepout[r].any() for r in rects):
                break
        else:
            return
        for rect in rects:
            self.occ[rect] = True
            self._door(region, vertical, rect)
        first, after = walls[0], walls[-1] + self.wall
        if vertical:
            self.split((x0, y0, x0 + first, y1))
            self.split((x0 + after, y0, x1, y1))
        else:
            self.split((x0, y0, x1, y0 + first))
            self.split((x0, y0 + after, x1, y1))

    def _wall_rect(self, region: tuple[int, int, int, int], vertical: bool, at: int) -> tuple[slice, slice]:
        x0, y0, x1, y1 = region
        if vertical:
            return slice(y0, y1), slice(x0 + at, x0 + at + self.wall)
        return slice(y0 + at, y0 + at + self.wall), slice(x0, x1)

    def _door(self, region: tuple[int, int, int, int], vertical: bool, rect: tuple[slice, slice]) -> None:
        """Open a 0.9-1.2 m door in a wall and reserve 0.8 m in front of and behind it."""
        x0, y0, x1, y1 = region
        length = (y1 - y0) if vertical else (x1 - x0)
        door, margin = self.cells(self.rng.uniform(0.9, 1.2)), self.cells(0.3)
        start = int(self.rng.integers(margin, max(margin, length - door - margin) + 1))
        approach, along = self.cells(0.8), self.cells(0.2)
        if vertical:
            ys, xs = slice(y0 + start, y0 + start + door), rect[1]
            self.occ[ys, xs] = False
            self.keepout[max(ys.start - along, 0) : ys.stop + along, max(xs.start - approach, 0) : xs.stop + approach] = True
        else:
            ys, xs = rect[0], slice(x0 + start, x0 + start + door)
            self.occ[ys, xs] = False
            self.keepout[max(ys.start - approach, 0) : ys.stop + approach, max(xs.start - along, 0) : xs.stop + along] = True

    def clutter(self, count: int, robot_radius: float) -> None:
        """Drop up to ``count`` boxes (0.3-0.8 m) where they block no door and cut off no free space."""
        h, w = self.occ.shape
        pieces = _n_components(self.occ, self.resolution, robot_radius)
        for _ in range(3 * count):
            if count <= 0:
                return
            bw, bh = self.cells(self.rng.uniform(0.3, 0.8)), self.cells(self.rng.uniform(0.3, 0.8))
            x, y = int(self.rng.integers(0, w - bw)), int(self.rng.integers(0, h - bh))
            box = (slice(y, y + bh), slice(x, x + bw))
            if self.keepout[box].any() or self.occ[box].all():
                continue
            trial = self.occ.copy()
            trial[box] = True
            if _n_components(trial, self.resolution, robot_radius) <= pieces:
                self.occ = trial
                count -= 1


def _components(occ: np.ndarray, resolution: float, radius: float) -> tuple[np.ndarray, int]:
    fits = centre_clearance(occ) * resolution > radius
    return label(fits)  # 4-connected


def _n_components(occ: np.ndarray, resolution: float, radius: float) -> int:
    return int(_components(occ, resolution, radius)[1])


def _keep_largest_component(occ: np.ndarray, resolution: float, radius: float) -> np.ndarray:
    """Fill the traversable cells of all but the largest component (a guard; the planner avoids them)."""
    labels, n = _components(occ, resolution, radius)
    if n <= 1:
        return occ
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    out = occ.copy()
    out[(labels > 0) & (labels != int(np.argmax(sizes)))] = True
    return out


def _walkers(rng: np.random.Generator, world: World, n: int) -> tuple[Person, ...]:
    """People on straight out-and-back paths of 1-6 m through free space, 0.4-1.2 m/s."""
    fits = np.argwhere(world.traversable(PERSON_RADIUS + 0.1))
    people: list[Person] = []
    for _ in range(50 * n):
        if len(people) >= n or fits.size == 0:
            break
        start = world.static_map.cell_to_world(fits[rng.integers(len(fits))])
        heading = rng.uniform(-np.pi, np.pi)
        length = rng.uniform(1.0, 6.0)
        end = start + length * np.array([np.cos(heading), np.sin(heading)])
        free = float(world.sweep(start, end, PERSON_RADIUS, dynamic=False))
        if free * length < 1.0:
            continue
        end = start + (free * length - 0.05) * np.array([np.cos(heading), np.sin(heading)])
        speed = rng.uniform(0.4, 1.2)
        people.append(Person(np.stack([start, end]), speed, PERSON_RADIUS, rng.uniform(0, 2 * length)))
    return tuple(people)
