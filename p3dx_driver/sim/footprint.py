"""The robot's body as a convex polygon, and the questions every layer asks of it.

One footprint serves the emulator's collision truth and bumpers, the training simulator, the planner's
configuration space and the safety supervisor, so what the policy learned to avoid, what the planner
leaves room for and what the emulator calls a collision are the same shape. It comes from the robot's
parameters (:meth:`Footprint.from_params`): ARIA's ``RobotWidth``, ``RobotLengthFront`` and
``RobotLengthRear`` (``params/p3dx-sh.p``: 425 mm wide, 210 mm ahead of the turning centre, 301 mm
behind it). The P3-DX's real outline has rounded corners inside that rectangle; the rectangle is the
conservative hull the parameters define.

Why not a disc: the turning centre sits forward of the body's middle, so the rear corners lie 0.37 m
from it while the front is 0.21 m away. A 0.25 m disc misses a rear corner that scrapes a wall when the
robot turns in place; a 0.37 m disc closes every door under 0.74 m.

All collision tests are exact for the polygon against the map's occupied cell squares (separating-axis
test), and touching counts as contact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from p3dx_driver.errors import ConfigError

#: How many discs :attr:`Footprint.covering_discs` uses. For the P3-DX, the free-move shortcut of the
#: emulator's physics clears 64 % of the steps of a building mission with one disc (the circumradius),
#: 91 % with two, 93 % with three and 92 % with four (the ray field's bound is coarse by up to a cell).
COVER_DISCS = 3


@dataclass(frozen=True, eq=False)
class Footprint:
    """A convex polygon in the robot frame (x ahead, y left, metres, turning centre at the origin).

    :ivar vertices: (K >= 3, 2), counter-clockwise.
    """

    vertices: np.ndarray

    def __post_init__(self) -> None:
        v = np.array(self.vertices, dtype=np.float64, copy=True)
        if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3 or not np.isfinite(v).all():
            raise ConfigError(f"a footprint needs at least 3 finite (x, y) vertices, got shape {v.shape}")
        area2 = float(np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1]))
        if area2 < 0:
            v = v[::-1].copy()
        edges = np.roll(v, -1, axis=0) - v
        cross = edges[:, 0] * np.roll(edges[:, 1], -1) - edges[:, 1] * np.roll(edges[:, 0], -1)
        if abs(area2) < 1e-12 or (cross < -1e-12).any():
            raise ConfigError("a footprint must be a convex polygon with a non-zero area")
        # Inside test of the origin: left of (or on) every CCW edge, strictly inside the polygon.
        side = edges[:, 0] * (0.0 - v[:, 1]) - edges[:, 1] * (0.0 - v[:, 0])
        if (side <= 1e-9).any():
            raise ConfigError("the footprint does not contain the turning centre (0, 0) strictly inside it")
        v.setflags(write=False)
        object.__setattr__(self, "vertices", v)
        lengths = np.hypot(edges[:, 0], edges[:, 1])
        normals = np.stack([edges[:, 1], -edges[:, 0]], axis=-1) / lengths[:, None]  # outward for CCW
        normals.setflags(write=False)
        object.__setattr__(self, "_normals", normals)
        object.__setattr__(self, "_edges", edges)
        # asked for at every physics step, so computed once
        object.__setattr__(self, "_circumradius", float(np.hypot(v[:, 0], v[:, 1]).max()))
        object.__setattr__(self, "_cover", _covering_discs(v, COVER_DISCS))

    @classmethod
    def rectangle(cls, width: float, length_front: float, length_rear: float) -> Footprint:
        """The rectangle ``length_front`` ahead of and ``length_rear`` behind the turning centre."""
        hw = 0.5 * width
        return cls(np.array([[length_front, -hw], [length_front, hw], [-length_rear, hw], [-length_rear, -hw]]))

    @classmethod
    def from_params(cls, params) -> Footprint:
        """The footprint of a :class:`p3dx_driver.params.RobotParams`.

        :raises ConfigError: when the parameters give no footprint (a subtype whose width or lengths are
            missing), naming the subtype, or when it does not contain the turning centre.
        """
        dims = (params.width_m, params.length_front_m, params.length_rear_m)
        if any(d is None or not math.isfinite(d) for d in dims) or params.width_m <= 0:
            raise ConfigError(f"robot subtype {params.subclass!r} has no footprint in its parameters "
                              f"(RobotWidth, RobotLengthFront, RobotLengthRear)")
        if params.length_front_m <= 0 or params.length_rear_m <= 0:
            raise ConfigError(f"robot subtype {params.subclass!r}: its footprint does not contain the turning centre")
        return cls.rectangle(*dims)

    def grown(self, margin: float) -> Footprint:
        """The polygon with every edge pushed ``margin`` (m) outward and the corners mitred: it contains
        every point within ``margin`` of the body (exactly that set along the edges, a little more at the
        corners), so a wall it touches is a wall the body comes within ``margin`` of, or nearly."""
        n_prev, n_next = np.roll(self._normals, 1, axis=0), self._normals
        mitre = (n_prev + n_next) / (1.0 + (n_prev * n_next).sum(axis=1))[:, None]
        return Footprint(self.vertices + margin * mitre)

    # ------------------------------------------------------------------ geometry
    @property
    def circumradius(self) -> float:
        """Distance (m) from the turning centre to the farthest vertex: the disc a turn in place sweeps."""
        return self._circumradius

    @property
    def covering_discs(self) -> tuple[tuple[float, float, float], ...]:
        """Discs ``(x, y, radius)`` (body frame, m) whose union covers the polygon.

        A clearance bound proves a move free when every disc, grown by how far its centre travels, is
        clear; :data:`COVER_DISCS` discs fit an oblong body far more tightly than the circumradius disc,
        so a robot driving along a wall is proved clear where that disc would already reach the wall.
        """
        return self._cover

    @property
    def half_width(self) -> float:
        """Half the body's extent across its heading (m): what a door must leave on each side of the
        centre line when the robot drives straight through it."""
        return float(np.abs(self.vertices[:, 1]).max())

    @property
    def front(self) -> float:
        """How far the body reaches ahead of the turning centre (m)."""
        return float(self.vertices[:, 0].max())

    @property
    def rear(self) -> float:
        """How far the body reaches behind the turning centre (m, positive)."""
        return float(-self.vertices[:, 0].min())

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """(N,) distance (m) from body-frame points (N, 2) to the polygon: positive outside, negative inside."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        v, e = self.vertices, self._edges
        rel = p[:, None, :] - v[None, :, :]  # (N, K, 2)
        t = np.clip((rel * e[None]).sum(-1) / (e * e).sum(-1)[None], 0.0, 1.0)
        closest = rel - t[..., None] * e[None]
        dist = np.sqrt((closest**2).sum(-1)).min(axis=1)
        inside = ((rel * self._normals[None]).sum(-1) <= 0.0).all(axis=1)
        return np.where(inside, -dist, dist)

    def world_vertices(self, poses: np.ndarray) -> np.ndarray:
        """(N, K, 2) world vertices of the footprint at poses (N, 3)."""
        q = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        c, s = np.cos(q[:, 2])[:, None], np.sin(q[:, 2])[:, None]
        vx, vy = self.vertices[None, :, 0], self.vertices[None, :, 1]
        return np.stack([q[:, :1] + c * vx - s * vy, q[:, 1:2] + s * vx + c * vy], axis=-1)

    def body_points(self, pose: np.ndarray, points: np.ndarray) -> np.ndarray:
        """World points (..., 2) expressed in the body frame of the robot at ``pose`` (3,)."""
        x, y, th = (float(a) for a in pose)
        d = np.asarray(points, dtype=np.float64) - (x, y)
        c, s = math.cos(th), math.sin(th)
        return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)

    def hits_squares(self, poses: np.ndarray, pose_index: np.ndarray, centres: np.ndarray,
                     half: float) -> np.ndarray:
        """Bool (P,): does the footprint at ``poses[pose_index[i]]`` touch the axis-aligned square of
        half-size ``half`` centred at ``centres[i]`` (P, 2)? Exact: separating-axis test over the two
        world axes and the polygon's edge normals (touching is contact)."""
        q = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        wv = self.world_vertices(q)  # (N, K, 2)
        c, s = np.cos(q[:, 2]), np.sin(q[:, 2])
        nx, ny = self._normals[:, 0], self._normals[:, 1]
        axes = np.concatenate([
            np.broadcast_to(np.array([[1.0, 0.0], [0.0, 1.0]]), (len(q), 2, 2)),
            np.stack([c[:, None] * nx - s[:, None] * ny, s[:, None] * nx + c[:, None] * ny], axis=-1),
        ], axis=1)  # (N, A, 2)
        proj = np.einsum("nak,nvk->nav", axes, wv)  # (N, A, K)
        lo, hi = proj.min(axis=2), proj.max(axis=2)
        reach = half * (np.abs(axes[..., 0]) + np.abs(axes[..., 1]))  # (N, A)
        k = np.asarray(pose_index)
        cp = np.einsum("pak,pk->pa", axes[k], np.asarray(centres, dtype=np.float64))
        separated = (hi[k] < cp - reach[k]) | (lo[k] > cp + reach[k])
        return ~separated.any(axis=1)


def _covering_discs(vertices: np.ndarray, n: int) -> tuple[tuple[float, float, float], ...]:
    """``n`` discs covering the polygon: its bounding box cut into ``n`` equal slabs across the longer
    side, each slab's circumscribed disc (every polygon point lies in some slab)."""
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    axis = 0 if hi[0] - lo[0] >= hi[1] - lo[1] else 1
    cuts = np.linspace(lo[axis], hi[axis], n + 1)
    half_across = 0.5 * (hi[1 - axis] - lo[1 - axis])
    across = 0.5 * (hi[1 - axis] + lo[1 - axis])
    radius = max(math.hypot(0.5 * float(d), half_across) for d in np.diff(cuts))  # equal, up to rounding
    discs = []
    for a in 0.5 * (cuts[:-1] + cuts[1:]):
        x, y = (a, across) if axis == 0 else (across, a)
        discs.append((float(x), float(y), radius))
    return tuple(discs)


def interpolate_motion(start: np.ndarray, end: np.ndarray, fractions: np.ndarray) -> np.ndarray:
    """Poses (N, F, 3) along the moves ``start`` -> ``end`` (N, 3): position linear, heading the short way."""
    a = np.asarray(start, dtype=np.float64).reshape(-1, 3)
    b = np.asarray(end, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(fractions, dtype=np.float64)[None, :, None]
    d = b - a
    d[:, 2] = (d[:, 2] + math.pi) % (2 * math.pi) - math.pi
    return a[:, None, :] + f * d[:, None, :]
