"""A 30 m corridor with nothing along its axis, through the whole stack in lockstep with a real robot's
odometry, gyro and scanner: the walls fix the pose across the corridor and its heading, nothing fixes it
along; the estimate must not slide by more than the wheels' own error, and the mission must not claim an
arrival the truth does not back."""

from __future__ import annotations

import numpy as np
import pytest

from explorer.lockstep_run import run_task
from benchmarks.odometry_trial import run_trial
from explorer.policy.onnx_policy import OnnxPolicy
from p3dx_driver.sim.map_file import FREE, OCCUPIED, OccupancyMap
from p3dx_driver.sim.world import World

RES = 0.05


def corridor(length: float = 30.0, width: float = 2.0) -> World:
    grid = np.full((int(round((width + 0.4) / RES)), int(round((length + 0.4) / RES))), OCCUPIED, dtype=np.int8)
    grid[4:-4, 4:-4] = FREE  # 0.2 m walls all round
    return World.from_map(OccupancyMap(grid, RES, (-0.2, -0.2, 0.0)))


def test_the_estimate_does_not_slide_along_a_featureless_corridor() -> None:
    """Down the corridor and most of the way back: along its axis the fused pose is never off by more
    than the wheels' own along-track error, 1 % of the distance (their radii are off by -0.5 % and
    +1 %), plus 5 cm; nor by more than the raw wheel odometry, at any SIP."""
    world = corridor()
    route = [(1.5, 1.0), (28.0, 1.0), (4.0, 1.0)]
    res = run_trial(world, (1.5, 1.0, 0.0), 50.0, seed=4, route=route, range_noise_m=0.015, dropout=0.01)
    assert res.distance_m > 45.0
    fused_along = np.abs(res.fused[:, 1] - res.truth[:, 1])
    raw_along = np.abs(res.raw[:, 1] - res.truth[:, 1])
    assert fused_along.max() <= 0.01 * res.distance_m + 0.05, fused_along.max()
    assert (fused_along <= np.maximum.accumulate(raw_along) + 0.05).all(), (fused_along.max(), raw_along.max())


@pytest.mark.parametrize("goal_x", [20.0, 27.0], ids=["mid-corridor", "near-the-end"])
def test_a_featureless_corridor_fakes_no_arrival(goal_x: float) -> None:
    task = {"id": 3, "start": [1.5, 1.0], "start_yaw": 0.0, "goal": [goal_x, 1.0], "optimal_m": goal_x - 1.5}
    rec = run_task(corridor(), task, "idle", OnnxPolicy(), realistic=True, time_limit_s=200.0)
    assert rec["collisions"] == 0
    assert not rec["false_reached"], rec
    assert rec["outcome"] in ("reached", "unconfirmed"), rec
    if goal_x > 25.0:
        assert rec["reached"], rec  # the end wall is in sight from the goal: the pose is fixed there


def test_an_office_corridor_with_doors_fakes_no_arrival_and_holds_its_length() -> None:
    """A 43 m corridor lined with office doors in a 60 m procedural building, noise-free: the wheels are
    perfect, so any error is the matcher's. Its door jambs and the scan-built walls' cell steps make each
    match claim a fix along the corridor, and the fixes jump 5-15 cm from scan to scan, mostly backward.
    Fused as they came, they left the estimate 1.4 m behind over the corridor and the mission arrived
    1.34 m from its goal in truth (APE 1.7 %). Gated along their weak axis, they hold it to 0.1 m."""
    from explorer.building_tasks import make_tasks
    from p3dx_driver.sim.buildings import BuildingParams, generate_building

    world = generate_building(22, BuildingParams(size_m=(60.0, 60.0), plan="office", people=0)).world
    task = make_tasks(world, 2, 22, min_length_m=35.0, max_length_m=70.0)[1]
    rec = run_task(world, task, "idle", OnnxPolicy(), time_limit_s=300.0)
    assert rec["reached"] and not rec["false_reached"], rec
    assert rec["truth_to_goal_m"] < 0.5 and rec["ape_rmse_pct"] < 0.5, rec
