"""The oracle baseline: the same planner, global layer and policy on a map that starts as the true map,
so it bounds what exploration can reach. Its prior is the world's map moved into the mission's map frame
(the start pose), walls closed; on a small world with a dead end it reaches the goal on a true path no
longer than IDLE's, both judged from their bags; campaigns accept it, ``p3dx-explore`` does not."""

from __future__ import annotations

import math

import numpy as np
import pytest

from explorer.campaign import CampaignError, WorldEntry, plan
from explorer.lockstep_run import ORACLE, oracle_prior, run_task
from explorer.planning.step import StepParams
from explorer.policy.onnx_policy import OnnxPolicy
from p3dx_driver.errors import ConfigError
from p3dx_driver.odometry.frames import between
from p3dx_driver.sim.map_file import FREE, OCCUPIED, OccupancyMap
from p3dx_driver.sim.world import World

RES = 0.05
#: Start pose in the world, turned so the map frame is neither the world's nor a right-angle turn of it.
START = (1.0, 3.0, 1.2)
GOAL = (7.0, 3.0)


def trap() -> World:
    """8 m x 6 m, a U-shaped cul-de-sac between start and goal, its mouth toward the start (the
    ``p3dx-explore`` end-to-end test's trap)."""
    def c(m: float) -> int:
        return int(round(m / RES))

    grid = np.full((c(6.0), c(8.0)), FREE, dtype=np.int8)
    grid[[0, -1], :] = grid[:, [0, -1]] = OCCUPIED
    t, x0, x1, y0, y1 = c(0.1), c(2.5), c(5.0), c(1.9), c(4.1)
    grid[y0:y0 + t, x0:x1 + t] = grid[y1 - t:y1, x0:x1 + t] = OCCUPIED
    grid[y0:y1, x1:x1 + t] = OCCUPIED
    return World.from_map(OccupancyMap(grid, RES, (0.0, 0.0, 0.0)))


def _in_prior(prior: OccupancyMap, world_xy: np.ndarray) -> np.ndarray:
    """The prior's cells under world points."""
    local = np.array([between(START, (x, y, 0.0))[:2] for x, y in world_xy])
    ij = prior.world_to_cell(local)
    assert prior.in_bounds(ij).all()
    return prior.occupancy[ij[:, 0], ij[:, 1]]


def test_the_prior_is_the_true_map_in_the_start_frame() -> None:
    world = trap().static_map
    prior = oracle_prior(world, START)
    assert prior.resolution == RES and prior.origin[2] == 0.0
    walls = world.cell_to_world(np.argwhere(world.occupied_mask))
    assert (_in_prior(prior, walls) == OCCUPIED).all()  # no wall opens
    # free space two and a half cells from any wall stays free
    from scipy import ndimage

    far = ndimage.distance_transform_edt(~world.occupied_mask) > 2.5
    assert (_in_prior(prior, world.cell_to_world(np.argwhere(far))) == FREE).all()
    # the start is the map frame's origin
    assert prior.occupancy[tuple(prior.world_to_cell(np.zeros(2)))] == FREE


def test_the_oracle_reaches_the_goal_no_longer_than_idle() -> None:
    policy = OnnxPolicy()
    task = {"id": 0, "start": list(START[:2]), "start_yaw": START[2], "goal": list(GOAL), "optimal_m": 6.0}
    idle = run_task(trap(), task, "idle", policy, time_limit_s=120.0)
    oracle = run_task(trap(), task, ORACLE, policy, time_limit_s=120.0)
    assert oracle["reached"] and oracle["collisions"] == 0, oracle
    assert oracle["path_m"] <= idle["path_m"] + 0.3, (oracle["path_m"], idle["path_m"])
    assert math.dist(oracle["truth_path"][-1], GOAL) <= 0.75


def test_campaigns_take_the_oracle_and_the_mission_layer_does_not() -> None:
    world = [WorldEntry("dev", "simple_rooms", 6)]
    assert {s.strategy for s in plan(world, ["idle", ORACLE], [0], [False], max_tasks=1)} == {"idle", ORACLE}
    with pytest.raises(CampaignError):
        plan(world, ["bogus"], [0], [False])
    with pytest.raises(ConfigError):
        StepParams(strategy=ORACLE)  # the oracle is IDLE with a prior, never a strategy of its own
