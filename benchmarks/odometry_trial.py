"""An emulator run that measures localisation error against the ground truth.

The robot follows a route of random reachable goals through a world, steered from the emulator's true
pose (the harness, not the estimator, does the driving), while the estimator sees only what the robot
would: SIPs through the real protocol, and laser scans with noise and dropouts. Used by
``benchmarks/odometry.py`` (beside which it lives: it serves the benchmark, not the product) and by the
localiser's tests.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pyastar2d
from scipy import ndimage

from explorer.localisation import Localiser, LocaliserParams
from explorer.mapping.occupancy import OccupancyGrid
from p3dx_driver.emulator.arcos_robot import (REALISTIC_GYRO, REALISTIC_ODOMETRY_ERROR, EmulatorConfig, GyroError,
                                              OdometryError)
from p3dx_driver.emulator.site import Site
from p3dx_driver.lasers.scan import Scan
from p3dx_driver.odometry.frames import between
from p3dx_driver.robot import P3dxRobot
from p3dx_driver.sim.world import World
from p3dx_driver.transport.lockstep import LockstepLink

#: Seconds at rest after connecting, for the driver to learn the gyro's still reading (ARIA waits 2-3 s).
GYRO_SETTLE_S = 3.0


@dataclass(frozen=True)
class TrialResult:
    distance_m: float
    duration_s: float
    fused_ate_m: float
    raw_ate_m: float
    fused_final_error_m: float
    raw_final_error_m: float
    matches_accepted: int
    matches_rejected: int
    collisions: int
    #: Rows ``t, x, y, yaw`` in the start frame, one per SIP: the fused pose, raw odometry and the truth.
    fused: np.ndarray
    raw: np.ndarray
    truth: np.ndarray
    #: The localiser at the end (its map, health and loop closer).
    localiser: Localiser

    @property
    def fused_ate_pct(self) -> float:
        return 100.0 * self.fused_ate_m / self.distance_m

    @property
    def raw_ate_pct(self) -> float:
        return 100.0 * self.raw_ate_m / self.distance_m


def _route(world: World, start_xy: tuple[float, float], n_goals: int, rng: np.random.Generator,
           cell: float = 0.2, radius: float = 0.45) -> list[tuple[float, float]]:
    """Waypoints through ``n_goals`` random reachable places, via A* on a coarse clearance grid."""
    m = world.static_map
    k = max(1, int(round(cell / m.resolution)))
    free = world.traversable(radius)
    h, w = free.shape[0] // k, free.shape[1] // k
    coarse = free[: h * k, : w * k].reshape(h, k, w, k).all(axis=(1, 3))
    weights = np.where(coarse, 1.0, np.inf).astype(np.float32)
    to_cell = lambda xy: (int((xy[1] - m.origin[1]) / (m.resolution * k)), int((xy[0] - m.origin[0]) / (m.resolution * k)))
    to_xy = lambda ij: (m.origin[0] + (ij[1] + 0.5) * m.resolution * k, m.origin[1] + (ij[0] + 0.5) * m.resolution * k)
    labels, _ = ndimage.label(coarse)
    here = to_cell(start_xy)
    if not (0 <= here[0] < h and 0 <= here[1] < w) or not coarse[here]:
        free_cells = np.argwhere(coarse)
        here = tuple(free_cells[np.argmin(np.hypot(*(free_cells - np.array(here)).T))])
    cells = np.argwhere(labels == labels[here])  # goals only where the start can reach
    if len(cells) < 50:
        raise ValueError("the start pose's free region is too small for a route")
    route: list[tuple[float, float]] = []
    for _ in range(20 * n_goals):
        if n_goals == 0:
            break
        goal = tuple(cells[rng.integers(len(cells))])
        path = pyastar2d.astar_path(weights, here, goal, allow_diagonal=True)
        if path is None or len(path) < 10:
            continue
        route += [to_xy(p) for p in path[::3]]
        here, n_goals = goal, n_goals - 1
    return route


def run_trial(world: World, start: tuple[float, float, float], distance_m: float, *, seed: int = 0,
              odometry_error: OdometryError = REALISTIC_ODOMETRY_ERROR, gyro: GyroError | None = REALISTIC_GYRO,
              beams: int = 720,
              range_noise_m: float = 0.01, dropout: float = 0.02, speed: float = 0.4,
              route: list[tuple[float, float]] | None = None,
              localiser_params: LocaliserParams = LocaliserParams()) -> TrialResult:
    """Drive ``distance_m`` through ``world`` and compare fused and raw odometry with the truth.

    The route is ``route`` (world waypoints, followed in order) or, by default, one through random
    reachable places.
    """
    rng = np.random.default_rng(seed)
    # The trial's pure-pursuit driver avoids nothing, so walkers must not wait for it: they walk on.
    site = Site(world, EmulatorConfig(start_pose=start, odometry_error=odometry_error, gyro=gyro, seed=seed),
                walkers_yield=False)
    link = LockstepLink(site.robot)
    angles = np.linspace(-math.pi, math.pi, beams, endpoint=False)
    route = list(route) if route is not None else _route(world, start[:2], 40, rng)
    fused_track, raw_track, truth_track = [], [], []
    travelled = 0.0
    with P3dxRobot(link) as robot:
        robot.handshake()
        p = robot.params
        assert p is not None
        localiser = Localiser(OccupancyGrid(), (p.laser_x_m, p.laser_y_m, p.laser_th_rad), localiser_params)
        settle_until = robot.clock.now() + (GYRO_SETTLE_S if gyro is not None else 0.0)
        while robot.clock.now() < settle_until:
            robot.read_state()
        robot.enable_motors(True)
        last = site.robot.true_pose
        t_start = robot.clock.now()
        time_limit = 3.0 * distance_m / speed
        i = 0
        while travelled < distance_m and i < len(route) and robot.clock.now() - t_start < time_limit:
            state = robot.read_state()
            localiser.on_state(state)
            ranges = site.laser_ranges(state.stamp, angles, 10.0)
            ranges = ranges + rng.normal(0, range_noise_m, beams)
            ranges[rng.random(beams) < dropout] = np.inf
            localiser.on_scan(Scan(state.stamp, angles, ranges, 0.1, 10.0))
            truth = site.robot.true_pose
            travelled += math.hypot(truth[0] - last[0], truth[1] - last[1])
            last = truth
            fused_track.append((state.stamp, *localiser.pose))
            raw_track.append((state.stamp, *localiser.odom_pose))
            truth_track.append((state.stamp, *between(start, truth)))
            # pure pursuit on the truth, toward the first route point at least 0.6 m away
            while i < len(route) - 1 and math.hypot(route[i][0] - truth[0], route[i][1] - truth[1]) < 0.6:
                i += 1
            gx, gy = route[i]
            err = (math.atan2(gy - truth[1], gx - truth[0]) - truth[2] + math.pi) % (2 * math.pi) - math.pi
            robot.drive(speed * max(0.0, math.cos(err)) if abs(err) < 1.0 else 0.0, max(-1.0, min(1.0, 1.5 * err)))
            if i == len(route) - 1 and math.hypot(gx - truth[0], gy - truth[1]) < 0.3:
                break
        duration = robot.clock.now() - t_start
    fused_a, raw_a, truth_a = np.array(fused_track), np.array(raw_track), np.array(truth_track)
    fe = np.hypot(*(fused_a[:, 1:3] - truth_a[:, 1:3]).T)
    re_ = np.hypot(*(raw_a[:, 1:3] - truth_a[:, 1:3]).T)
    return TrialResult(travelled, duration, float(np.sqrt(np.mean(fe**2))), float(np.sqrt(np.mean(re_**2))),
                       float(fe[-1]), float(re_[-1]), localiser.matches_accepted, localiser.matches_rejected,
                       site.robot.collisions, fused_a, raw_a, truth_a, localiser)
