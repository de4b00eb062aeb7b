"""Loop closure: the pose graph's solution, a closure found and one refused, and a loop driven twice
through the emulator (realistic odometry, gyro and scanner), judged against the truth."""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest

from explorer.localisation import LocaliserParams
from explorer.mapping.loop_closure import ClosureParams, LoopCloser
from explorer.mapping.occupancy import MapperParams
from explorer.mapping.pose_graph import Edge, optimise, relative
from benchmarks.odometry_trial import run_trial
from p3dx_driver.lasers.scan import Scan
from p3dx_driver.sim.buildings import corridor_loop


def _square_loop(laps: int) -> np.ndarray:
    poses, x, y, th = [], 0.0, 0.0, 0.0
    for _ in range(laps):
        for _ in range(4):
            for _ in range(10):
                poses.append((x, y, th))
                x, y = x + math.cos(th), y + math.sin(th)
            th += math.pi / 2
    return np.array(poses)


def test_the_graph_spreads_a_closure_back_along_the_loop() -> None:
    """A 40-pose square driven twice with a heading bias in every link: the chain alone ends metres off;
    closures from the second lap to the first bring every pose within 0.2 m (a bias in every link is
    not noise the graph can average away, only spread)."""
    true = _square_loop(2)
    rel = relative(true[:-1], true[1:])
    drifted = [true[0]]
    for d in rel + np.array([0.0, 0.0, 0.004]):
        p = drifted[-1]
        c, s = math.cos(p[2]), math.sin(p[2])
        drifted.append(np.array([p[0] + c * d[0] - s * d[1], p[1] + s * d[0] + c * d[1], p[2] + d[2]]))
    drifted = np.array(drifted)
    links = [Edge(k, k + 1, tuple(relative(drifted[k:k + 1], drifted[k + 1:k + 2])[0]), (0.02, 0.02, 0.005))
             for k in range(len(true) - 1)]
    closures = [Edge(k - 40, k, tuple(relative(true[k - 40:k - 39], true[k:k + 1])[0]), (0.03, 0.03, 0.01))
                for k in range(40, 80, 4)]
    before = np.hypot(*(drifted[:, :2] - true[:, :2]).T).max()
    assert before > 1.0
    solved = optimise(drifted, links + closures)
    assert np.hypot(*(solved[:, :2] - true[:, :2]).T).max() < min(0.2, before / 10)
    assert np.allclose(solved[0], drifted[0], atol=1e-9)  # the map frame stays the start


def _scan(world, pose, mount=(0.0, 0.0, 0.0)) -> Scan:
    angles = np.linspace(-math.pi, math.pi, 360, endpoint=False)
    return Scan(0.0, angles, world.ranges(np.array(pose), angles, 10.0), 0.1, 10.0)


def test_a_revisit_is_recognised_and_an_implausible_closure_refused(caplog: pytest.LogCaptureFixture) -> None:
    """Scans along a 24 m x 14 m ring corridor at their true poses, then the start again with the estimate
    0.5 m off: recognised, and pulled back. With a 0.3 m bound on corrections the same closure is refused,
    counted and logged, and nothing moves."""
    world, route = corridor_loop(24.0, 14.0, seed=1)
    start = np.array(route[0])
    lap = [start + (t, 0.0) for t in np.arange(0.0, 11.0, 1.0)] + \
          [np.array((23.0, 1.0)) + (0.0, t) for t in np.arange(0.0, 12.0, 1.0)] + \
          [np.array((23.0, 13.0)) - (t, 0.0) for t in np.arange(0.0, 22.0, 1.0)] + \
          [np.array((1.0, 13.0)) - (0.0, t) for t in np.arange(0.0, 12.0, 1.0)] + \
          [np.array((1.0, 1.0)) + (t, 0.0) for t in np.arange(0.0, 10.0, 1.0)]

    def drive(params: ClosureParams) -> LoopCloser:
        closer = LoopCloser((0.0, 0.0, 0.0), MapperParams(), params)
        for k, xy in enumerate(lap):
            closer.observe(_scan(world, (*xy, 0.0)), (*(xy - start), 0.0), float(k))
        offset = (0.4, 0.3, 0.0)
        closer.observe(_scan(world, (*start, 0.0)), offset, float(len(lap)) + 1.0)
        return closer

    closer = drive(ClosureParams())
    assert (closer.applied, closer.rejected) == (1, 0)
    assert np.hypot(*closer.keyframes[-1].pose[:2]) < 0.05  # back where the truth is
    while (correction := closer.step()) is None:
        pass
    assert math.hypot(correction.delta[0] + 0.4, correction.delta[1] + 0.3) < 0.05
    with caplog.at_level(logging.WARNING, logger="explorer.mapping.loop_closure"):
        strict = drive(ClosureParams(max_correction_m=0.3))
    assert (strict.applied, strict.rejected) == (0, 1)
    assert "rejected" in caplog.text
    assert np.allclose(strict.keyframes[-1].pose, (0.4, 0.3, 0.0))


def _wall_doubling(grid) -> int:
    """Columns, every 0.25 m along the south leg's outer wall, where the map shows two walls."""
    occ = grid.occupied_mask()
    doubled = 0
    for xm in np.arange(-9.0, 9.0, 0.25):  # the map frame is the start: mid-south leg, 1 m off its wall
        iy0, ix = grid.world_to_cell(np.array([xm, -1.6]))
        iy1, _ = grid.world_to_cell(np.array([xm, -0.4]))
        column = occ[iy0:iy1, ix].astype(int)
        doubled += int((np.diff(np.concatenate([[0], column, [0]])) == 1).sum() >= 2)
    return doubled


@pytest.mark.parametrize("closure", [True, False], ids=["closure", "no-closure"])
def test_a_loop_driven_twice(closure: bool) -> None:
    """Twice round a 24 m x 14 m ring corridor (133 m) with a real robot's odometry, gyro and scanner.
    With loop closure the error where the loop began is under 0.1 m on the second pass and the south
    wall is one wall; without it the error there is over 0.15 m (0.25 m measured). Before the matcher's
    weak-axis gate the run without closure also showed the south wall twice in places (3 or more
    columns); it drifts too little for that now, so the wall count is asserted with the closure only.

    The run without closure stops once it is back at the start (one lap and 5 m): the error it is
    judged on is the error on return, which a second lap would only add to, and the lap it saves is
    half the suite's slowest test."""
    world, route = corridor_loop(24.0, 14.0, seed=1)
    params = LocaliserParams() if closure else LocaliserParams(closure=None)
    laps = 2 if closure else 1
    res = run_trial(world, (*route[0], 0.0), laps * 68.0 + 5.0, seed=1, route=[route[0]] + route[1:] * laps,
                    range_noise_m=0.015, dropout=0.01, localiser_params=params)
    assert res.distance_m > laps * 62.5
    error = np.hypot(*(res.fused[:, 1:3] - res.truth[:, 1:3]).T)
    travelled = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(res.truth[:, 1:3], axis=0).T))])
    second_pass = (np.hypot(*res.truth[:, 1:3].T) < 0.5) & (travelled > 60.0)
    assert second_pass.any()
    doubled = _wall_doubling(res.localiser.grid)
    if closure:
        assert res.localiser.closures_applied >= 1
        assert error[second_pass].max() < 0.1, error[second_pass].max()
        assert doubled == 0, doubled
    else:
        assert error[second_pass].max() > 0.15, error[second_pass].max()  # what the closure removes
