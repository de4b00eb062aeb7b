"""On an emulator run with odometry error on, the fused pose stays within 1 % of distance; raw odometry does not."""

from __future__ import annotations

import numpy as np

from benchmarks.odometry_trial import run_trial
from p3dx_driver.sim.world import default_world


def test_fused_pose_beats_the_goal_where_raw_odometry_fails() -> None:
    world = default_world()
    m = world.static_map
    cells = np.argwhere(world.traversable(0.5))
    iy, ix = cells[len(cells) // 2]
    start = (m.origin[0] + (ix + 0.5) * m.resolution, m.origin[1] + (iy + 0.5) * m.resolution, 0.3)
    result = run_trial(world, start, 25.0, seed=2, beams=360)
    assert result.distance_m >= 24.0
    assert result.fused_ate_pct <= 1.0, result
    assert result.raw_ate_pct > 1.0, result
    assert result.matches_accepted > 0.9 * (result.matches_accepted + result.matches_rejected)
