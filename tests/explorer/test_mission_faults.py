"""The whole mission through a bad cable: corrupted and lost bytes, and a pulled cable, in lockstep.

Nothing is mocked: the faults are injected at the byte boundary (:class:`FaultInjector`), the driver
resynchronises or reconnects, and the mission carries on to its goal without touching anything it could
have avoided (while the cable is out the firmware alone drives, on the last command, until its watchdog).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import pytest

from explorer.mission import Mission, MissionConfig
from explorer.policy.onnx_policy import OnnxPolicy
from p3dx_driver.clock import FakeClock
from p3dx_driver.emulator.arcos_robot import EmulatorConfig
from p3dx_driver.emulator.lasers import lockstep_scanner
from p3dx_driver.emulator.site import Site
from p3dx_driver.odometry.frames import between
from p3dx_driver.robot import P3dxRobot
from p3dx_driver.sim.world_spec import default_goal, default_start, load_world
from p3dx_driver.transport.faults import FaultInjector
from p3dx_driver.transport.lockstep import LockstepLink


@dataclass
class PulledCable(FaultInjector):
    """Loses every byte while the shared clock is inside [``out_at``, ``back_at``)."""

    clock: FakeClock | None = None
    out_at: float = 0.0
    back_at: float = 0.0

    def apply(self, data: bytes) -> bytes:
        assert self.clock is not None
        self.cut = self.out_at <= self.clock.now() < self.back_at
        return super().apply(data)


def _mission(to_robot: FaultInjector, to_host: FaultInjector, clock: FakeClock) -> tuple[Mission, Site, P3dxRobot]:
    world = load_world("default")
    start = default_start(world)
    goal = between(start, (*default_goal(world, start), 0.0))[:2]
    site = Site(world, EmulatorConfig(start_pose=start))
    robot = P3dxRobot(LockstepLink(site.robot, clock, to_robot=to_robot, to_host=to_host))
    robot.handshake()
    laser = lockstep_scanner("rplidar", site, clock)
    laser.start()
    return Mission(robot, laser, OnnxPolicy(), MissionConfig(goal=goal, time_limit_s=120.0)), site, robot


@pytest.mark.parametrize("fault", ["corrupted bytes", "pulled cable"])
def test_mission_reaches_its_goal_through_a_bad_cable(fault: str) -> None:
    clock = FakeClock()
    if fault == "corrupted bytes":
        to_robot = FaultInjector(flip_prob=2e-4, drop_prob=2e-4, junk_prob=0.01, seed=1)
        to_host = FaultInjector(flip_prob=2e-4, drop_prob=2e-4, junk_prob=0.01, seed=2)
    else:  # out for 6 s, 10 s into the run: well beyond the robot's 2 s watchdog
        to_robot = PulledCable(clock=clock, out_at=10.0, back_at=16.0)
        to_host = PulledCable(clock=clock, out_at=10.0, back_at=16.0)
    mission, site, robot = _mission(to_robot, to_host, clock)
    with robot:
        result = mission.run()
    assert result.outcome == "reached", result.reason
    # While the cable is out the firmware runs the last command until its 2 s watchdog stops it, and no
    # host can shorten that: a robot cut off while turning beside a wall may touch it (this run: cut
    # off at 10 s turning at 0.86 rad/s 0.3 m from a wall, a corner met it at 10.8 s). Every contact
    # the host could have prevented, before the cut and after the link is back, must be absent.
    blind = (10.0, 10.0 + 2.0 + 1.8) if fault == "pulled cable" else (math.inf, math.inf)
    assert not [e for e in site.robot.collision_events if not blind[0] <= e.t < blind[1]]
    if fault == "corrupted bytes":
        assert to_host.bytes_flipped > 0 and to_robot.bytes_flipped > 0
    else:
        assert to_host.bytes_dropped > 0
        # Nothing the host sends arrives while the cable is out, so the robot's own watchdog must stop it
        # (2 s, plus the deceleration from at most 0.5 m/s); it stays stopped until the link is back.
        down = [s for s in site.robot.ground_truth if 10.0 + 2.0 + 1.8 <= s.t < 16.0]
        assert down and all(abs(s.v) < 0.01 for s in down)
    assert not site.robot.motion.trans_target  # stopped at the end


def test_a_cable_that_never_comes_back_ends_the_mission_as_link_lost() -> None:
    """After the driver's reconnect window the mission ends with its result (so the report is written),
    and the robot, unreachable, has been stopped by its own watchdog."""
    clock = FakeClock()
    mission, site, robot = _mission(PulledCable(clock=clock, out_at=5.0, back_at=1e9),
                                    PulledCable(clock=clock, out_at=5.0, back_at=1e9), clock)
    robot.reconnect_timeout_s = 5.0
    with robot:
        result = mission.run()
    assert result.outcome == "link_lost" and "reconnect failed" in result.reason
    assert abs(site.robot.ground_truth[-1].v) < 0.01 and site.robot.collisions == 0


def test_ctrl_c_while_reconnecting_ends_the_mission_at_once() -> None:
    """A stop requested while the driver is retrying a dead link (what SIGINT does) ends the mission after
    the attempt under way, not at the end of the 30 s reconnect window."""
    clock = FakeClock()
    holder: dict[str, Mission] = {}

    @dataclass
    class PulledAndInterrupted(PulledCable):
        def apply(self, data: bytes) -> bytes:
            assert self.clock is not None
            if self.clock.now() > self.out_at + 3.0:
                holder["mission"].request_stop()  # the user presses Ctrl-C 3 s into the outage
            return super().apply(data)

    mission, site, robot = _mission(PulledAndInterrupted(clock=clock, out_at=5.0, back_at=1e9),
                                    PulledCable(clock=clock, out_at=5.0, back_at=1e9), clock)
    holder["mission"] = mission
    with robot:
        result = mission.run()
    assert result.outcome == "interrupted" and "cancelled" in result.reason
    assert clock.now() < 5.0 + 3.0 + 5.0  # one more attempt at most, far short of the 30 s window
