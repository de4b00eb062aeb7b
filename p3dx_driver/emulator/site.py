"""The emulated robot placed in a world: walls and walkers it collides with, and what its laser sees.

A :class:`Site` joins the ARCOS emulator and the world model on one timeline. The robot's footprint
(the polygon of its parameters, :class:`~p3dx_driver.sim.footprint.Footprint`) is swept against the
world at the robot's own time, turns included, so it stops at contact and stalls, never tunnelling
through a thin wall, and a rear corner that scrapes a wall in a turn is a contact; an emulated scanner asks a :meth:`Site.laser_source` for the truth at the moment
of each beam. Both run unchanged under lockstep and under the real-time servers.

A scanner measures in batches (a burst of beams per ray cast, because one cast of many beams costs
hardly more than one of a few), each beam at its own instant, so each beam's pose is interpolated
along the robot's recent physics steps (:meth:`ArcosEmulator.pose_track`) and walkers are placed where
they were at that beam. Walkers make way: one that would walk into the robot waits in front of it
until the way is clear (``walkers_yield``; off, they walk on regardless, as the training simulator's do).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from p3dx_driver.emulator.arcos_robot import ArcosEmulator, Contact, EmulatorConfig
from p3dx_driver.emulator.rplidar_device import RangeSource
from p3dx_driver.errors import ConfigError
from p3dx_driver.params import RobotParams
from p3dx_driver.protocol.sim import NO_RETURN_MM, SIM_LASER_MOUNT
from p3dx_driver.sonar import SONAR_CONE_RAD, SONAR_MAX_RANGE_M, SONAR_MIN_RANGE_M
from p3dx_driver.odometry.frames import interpolate_poses
from p3dx_driver.sim.kinematics import wrap_angle
from p3dx_driver.sim.raycast import compile_kernels
from p3dx_driver.sim.footprint import Footprint
from p3dx_driver.sim.world import World

#: A walker waits while the robot's disc is within this gap (m) in front of it, and within its path's
#: width, as people make way for a robot instead of walking into it.
WALKER_YIELD_GAP_M = 0.4

#: The sonar beam model: rays cast over each transducer's cone, and the largest angle from a surface's
#: normal at which a ray still echoes back (so a wall within about 25 deg of square-on to the transducer
#: is heard, one met at a shallower angle is not: its echo goes off elsewhere).
SONAR_RAYS = 7
SONAR_MAX_INCIDENCE_RAD = math.radians(10.0)

#: Slack (m) on the free-move shortcut, far above float rounding, so it never clears a move the sweep
#: would call a touch.
_CLEAR_MARGIN_M = 1e-6


class Site:
    """One emulated robot in one world."""

    def __init__(self, world: World, config: EmulatorConfig = EmulatorConfig(), *, now: float = 0.0,
                 walkers_yield: bool = True) -> None:
        compile_kernels()  # before anything is served: not a stall in the first scan
        self._world = world
        self._t0 = now - world.time
        #: Walkers pause for the robot (see :data:`WALKER_YIELD_GAP_M`); off, they walk into it.
        self.walkers_yield = walkers_yield
        self._walkers_t = now
        self.robot = ArcosEmulator(config, collision=self._free_fraction, now=now)
        # The simulator's laser on the robot link (SIM_LRF_*), an LMS200 as AMRISim models it: range 32.767 m.
        self.robot.sim_laser = self.laser_source(NO_RETURN_MM / 1000.0, mount=SIM_LASER_MOUNT)
        self.robot.sonar = self.sonar_ranges
        #: The body the world is tested against.
        self.footprint = self.robot.params.footprint
        self._cover = tuple((x, y, r, math.hypot(x, y)) for x, y, r in self.footprint.covering_discs)
        x, y, th = config.start_pose
        if bool(self.world_at(now).collides_footprint(np.array([x, y, th]), self.footprint)):
            raise ConfigError(f"start pose ({x:.2f}, {y:.2f}, {th:.2f}) puts the robot inside an obstacle")

    def world_at(self, t: float) -> World:
        """The world at emulator time ``t`` (only the walkers move)."""
        if self.walkers_yield and t > self._walkers_t:
            self._yield_walkers(t)
        return replace(self._world, time=t - self._t0)

    def _yield_walkers(self, t: float) -> None:
        """Hold back, for the time since the last look, every walker the robot stands in front of.

        A walker's position is a pure function of time and its phase, so waiting is walking less: its
        phase drops by the distance it would have covered.
        """
        dt, self._walkers_t = t - self._walkers_t, t
        if not self._world.people:
            return
        rx, ry, _ = self.robot.true_pose
        r_robot = self.footprint.circumradius
        wt = self._walkers_t - dt - self._t0
        people, changed = [], False
        for person in self._world.people:
            here = person.position(wt)
            heading = person.position(wt + 0.05) - here
            norm = float(np.hypot(*heading))
            if norm > 0:
                ux, uy = heading / norm
                dx, dy = rx - here[0], ry - here[1]
                along, across = dx * ux + dy * uy, abs(dx * uy - dy * ux)
                reach = person.radius + r_robot
                if 0.0 < along < reach + WALKER_YIELD_GAP_M and across < reach:
                    person = replace(person, phase=person.phase - person.speed * dt,
                                     waits=_add_wait(person.waits, wt, wt + dt))
                    changed = True
            people.append(person)
        if changed:
            self._world = replace(self._world, people=tuple(people))

    @property
    def world(self) -> World:
        """The world now, at the robot's time."""
        return self.world_at(self.robot.now)

    def _free_fraction(self, start: tuple[float, float, float],
                       end: tuple[float, float, float]) -> tuple[float, Contact]:
        world = self.world_at(self.robot.now)
        fp = self.footprint
        dth = abs(float(wrap_angle(end[2] - start[2])))
        if self._provably_free(world, start, math.hypot(end[0] - start[0], end[1] - start[1]), dth):
            return 1.0, None  # nothing within reach of any point of the move: what the sweep would say, unsampled
        a, b = np.asarray(start, dtype=np.float64), np.asarray(end, dtype=np.float64)
        free = float(world.sweep_footprint(a, b, fp))
        if free == 0.0 and bool(world.collides_footprint(a, fp)):
            # Already in contact (a walker ran into us): allow moves that end clear, refuse the rest.
            # (A sweep from a clear start is never 0 unless the first step is blocked, so only then ask.)
            return (0.0, _contact_point(world, fp, b)) if bool(world.collides_footprint(b, fp)) else (1.0, None)
        if free >= 1.0:
            return 1.0, None
        # The body touches just past the free fraction: find where, for the bumpers.
        step = fp.circumradius * dth + math.hypot(*(b[:2] - a[:2]))
        nudge = min(1.0, free + (world.static_map.resolution / 4) / max(step, 1e-9))
        touch = a + nudge * np.r_[b[:2] - a[:2], wrap_angle(b[2] - a[2])]
        return free, _contact_point(world, fp, touch)

    def _provably_free(self, world: World, start: tuple[float, float, float], moved: float, dth: float) -> bool:
        """Whether the ray field's clearance bound alone proves the move from ``start`` (the turning centre
        moving ``moved`` m and turning ``dth`` rad) touches nothing, so the sampled sweep is not needed.

        First the circumradius disc, grown by the move; failing that, each of the footprint's covering
        discs (:attr:`Footprint.covering_discs`), grown by how far its own centre can travel (the move
        plus its lever arm times the turn). The covering discs hug the oblong body, so a robot driving
        beside a wall, whose circumradius disc already reaches the wall, is still proved clear.
        """
        x, y, th = start
        if world.clearance_at(x, y) > self.footprint.circumradius + moved + _CLEAR_MARGIN_M:
            return True
        c, s = math.cos(th), math.sin(th)
        for bx, by, radius, arm in self._cover:
            need = radius + moved + arm * dth + _CLEAR_MARGIN_M
            if not world.clearance_at(x + c * bx - s * by, y + s * bx + c * by) > need:
                return False
        return True

    def laser_source(self, max_range: float, mount: tuple[float, float, float] | None = None) -> RangeSource:
        """A range source for an emulated scanner of range ``max_range`` mounted on this robot (where its
        parameters put the laser, or at ``mount``: x m, y m, yaw rad).

        It takes every beam's own measurement time (or one time for all) and sees each beam from the laser
        pose at that time, interpolated between the robot's physics steps.
        """

        params = self.robot.params if mount is None else replace(self.robot.params, laser_x_m=mount[0],
                                                                        laser_y_m=mount[1], laser_th_rad=mount[2])

        def ranges(t: float | np.ndarray, angles: np.ndarray) -> np.ndarray:
            angles = np.asarray(angles, dtype=np.float64)
            times = np.broadcast_to(np.asarray(t, dtype=np.float64), angles.shape).ravel()
            if times.size == 0:
                return np.zeros(angles.shape)
            if self.robot.now < times.max():
                self.robot.advance(float(times.max()))
            now = self.robot.now
            poses = laser_poses(interpolate_poses(times, *self.robot.pose_track(float(times.min()))), params)
            out = self.world_at(now).beam_ranges(poses[:, :2], poses[:, 2] + angles.ravel(), max_range,
                                                 dt=times - now)
            return out.astype(np.float64).reshape(angles.shape)

        return ranges

    def sonar_ranges(self, times: np.ndarray, numbers: np.ndarray) -> np.ndarray:
        """What the robot's transducers ``numbers`` hear, each fired at its own time (m, +inf: no echo).

        Each transducer sits where the robot's parameters put it, at the true pose of its firing
        (interpolated between physics steps); the beam model is :meth:`World.sonar_ranges` with
        :data:`SONAR_RAYS` rays over the cone."""
        times = np.asarray(times, dtype=np.float64).ravel()
        if times.size == 0:
            return np.zeros(0)
        robot_poses = interpolate_poses(times, *self.robot.pose_track(float(times.min())))
        units = np.asarray(self.robot.params.sonar_poses, dtype=np.float64)[np.asarray(numbers, dtype=np.int64)]
        c, s_ = np.cos(robot_poses[:, 2]), np.sin(robot_poses[:, 2])
        poses = np.stack([robot_poses[:, 0] + c * units[:, 0] - s_ * units[:, 1],
                          robot_poses[:, 1] + s_ * units[:, 0] + c * units[:, 1], robot_poses[:, 2] + units[:, 2]], axis=1)
        offsets = np.linspace(-0.5 * SONAR_CONE_RAD, 0.5 * SONAR_CONE_RAD, SONAR_RAYS)
        r = self.world_at(self.robot.now).sonar_ranges(poses, offsets, SONAR_MAX_RANGE_M, SONAR_MAX_INCIDENCE_RAD)
        return np.where(np.isfinite(r), np.maximum(r, SONAR_MIN_RANGE_M), np.inf)

    def laser_ranges(self, t: float, angles: np.ndarray, max_range: float) -> np.ndarray:
        """True ranges (m, +inf for no return within ``max_range``) for beams at ``angles`` in the laser frame,
        all from the laser pose at ``t`` (or now, if the robot is already past ``t``)."""
        if self.robot.now < t:
            self.robot.advance(t)
        return self.world_at(t).ranges(self._laser_pose(), np.asarray(angles, dtype=np.float64),
                                       max_range).astype(np.float64)

    def _laser_pose(self) -> np.ndarray:
        """The laser's true pose (x, y, yaw) in the world now."""
        return laser_poses(np.array([self.robot.true_pose]), self.robot.params)[0]


#: Waits older than this (s) are forgotten: no beam is looked up that far back (a sweep spans 0.1 s).
WAIT_MEMORY_S = 2.0


def _add_wait(waits: tuple[tuple[float, float], ...], start: float, end: float) -> tuple[tuple[float, float], ...]:
    """``waits`` with the interval (start, end) added, merged into the last one when they meet, and the
    intervals that ended more than :data:`WAIT_MEMORY_S` before ``end`` dropped."""
    kept = [w for w in waits if w[1] >= end - WAIT_MEMORY_S]
    if kept and abs(kept[-1][1] - start) < 1e-9:
        kept[-1] = (kept[-1][0], end)
    else:
        kept.append((start, end))
    return tuple(kept)


def laser_poses(robot_poses: np.ndarray, params: RobotParams) -> np.ndarray:
    """World poses (N, 3) of the laser mounted per ``params`` on a robot at ``robot_poses`` (N, 3)."""
    x, y, yaw = robot_poses.T
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([x + c * params.laser_x_m - s * params.laser_y_m, y + s * params.laser_x_m + c * params.laser_y_m,
                     wrap_angle(yaw + params.laser_th_rad)], axis=1)


def _contact_point(world: World, footprint: Footprint, pose: np.ndarray) -> Contact:
    """Where (robot frame) the body at ``pose`` is nearest to a wall cell or a walker: the bumper side."""
    grid = world.static_map
    reach = footprint.circumradius + grid.resolution
    centre = grid.world_to_cell(pose[:2])
    k = math.ceil(reach / grid.resolution) + 1
    oy, ox = np.mgrid[-k:k + 1, -k:k + 1]
    cells = np.stack([oy.ravel(), ox.ravel()], axis=-1) + centre
    cells = cells[grid.in_bounds(cells)]
    points = grid.cell_to_world(cells[world.field.occupied[cells[:, 0], cells[:, 1]]])
    if world.people:
        points = np.concatenate([points, world.people_xy])
    if len(points) == 0:
        return None
    body = footprint.body_points(pose, points)
    x, y = body[int(np.argmin(footprint.signed_distance(body)))]
    return float(x), float(y)

