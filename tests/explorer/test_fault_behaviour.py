"""The faults a mission must ride out or end on, each injected where it enters on a robot, through the very
path ``p3dx-explore`` takes (the bag, the report, the signal handlers): a controller reset, a scanner that
stalls, unplugs or babbles, a frozen host, the e-stop button, a failing battery, a full disk. The emulated
robot's truth judges what the robot did; the report says what the mission claims.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from explorer.campaign import load_world
from explorer.fault_campaign import CommandAudit, FaultClass, fault_class, run_fault
from explorer.mission import Mission, MissionConfig
from explorer.policy.onnx_policy import OnnxPolicy
from p3dx_driver.clock import FakeClock
from p3dx_driver.emulator.arcos_robot import EmulatorConfig
from p3dx_driver.emulator.lasers import lockstep_scanner
from p3dx_driver.emulator.site import Site
from p3dx_driver.odometry.frames import between
from p3dx_driver.protocol import commands as cmd
from p3dx_driver.robot import P3dxRobot
from p3dx_driver.transport.lockstep import LockstepLink

WORLD, TASK = load_world("dev", "simple_rooms")
TASK1 = {**TASK[1], "world": "simple_rooms"}


@pytest.fixture(scope="module")
def policy() -> OnnxPolicy:
    return OnnxPolicy()


def _fault(kind: str, **changes: object) -> FaultClass:
    f = fault_class(kind)
    return FaultClass(**{**f.__dict__, **changes})


# ----------------------------------------------------------------------------------------- controller reset
class _ResetAt:
    """Resets the emulated controller at ``at`` (clock s), from the host's own traffic."""

    def __init__(self, clock: FakeClock, site: Site, at: float, announce: bool) -> None:
        self.clock, self.site, self.at, self.announce = clock, site, at, announce

    def __call__(self, data: bytes) -> bytes:
        if self.at is not None and self.clock.now() >= self.at:
            self.at = None  # type: ignore[assignment]
            self.site.robot.reset_controller(announce=self.announce)
        return data


@pytest.mark.parametrize("announce", [True, False], ids=["reset packet", "silent brown-out"])
def test_a_controller_reset_re_anchors_the_odometry_without_a_jump_in_the_map_pose(announce: bool, policy) -> None:
    from p3dx_driver.transport.faults import FaultInjector

    start = (TASK1["start"][0], TASK1["start"][1], TASK1["start_yaw"])
    goal = between(start, (*TASK1["goal"], 0.0))[:2]
    site, clock = Site(WORLD, EmulatorConfig(start_pose=start)), FakeClock()
    reset = _ResetAt(clock, site, 6.0, announce)
    injector = FaultInjector()
    injector.apply = reset  # type: ignore[method-assign]
    robot = P3dxRobot(LockstepLink(site.robot, clock, to_robot=injector))
    robot.handshake()
    laser = lockstep_scanner("rplidar", site, clock)
    errors: list[tuple[float, float]] = []

    def on_cycle(c) -> None:  # type: ignore[no-untyped-def]
        truth = between(start, site.robot.true_pose)
        errors.append((c.stamp, math.hypot(c.pose[0] - truth[0], c.pose[1] - truth[1])))

    mission = Mission(robot, laser, policy, MissionConfig(goal=goal, time_limit_s=120.0), on_cycle=on_cycle)
    with robot:
        result = mission.run()
    assert site.robot.controller_resets == 1 and robot.controller_resets == 1
    assert result.localisation is not None and result.localisation.odometry_resets == 1
    assert result.outcome == "reached", result.reason
    assert any("controller was reset" in what for _, what in result.incidents)
    # The odometry fell back to zero under the localiser; the map pose it gives must not follow it.
    assert max(e for t, e in errors if t > 6.0) < 0.25
    assert site.robot.collisions == 0


def test_a_pulled_cable_is_not_taken_for_a_controller_reset(policy) -> None:
    record = run_fault(_fault("cable", param=5.0), WORLD, TASK1, 7, policy=policy)
    assert record["outcome"] == "reached" and record["controller_resets"] == 0
    assert any("reconnected" in what for _, what in record["incidents"])


# ----------------------------------------------------------------------------------------- the scanner
@pytest.mark.parametrize("kind", ["laser_stall", "laser_unplug", "laser_garbage"])
def test_a_scanner_that_stalls_unplugs_or_babbles_stops_the_robot_and_the_mission_resumes(kind: str, policy) -> None:
    record = run_fault(fault_class(kind), WORLD, TASK1, 3, policy=policy)
    assert record["outcome"] == "reached", record["reason"]
    assert record["collisions"] == 0 and record["wrong_commands"] == 0
    assert record["brake_s"] is not None and record["brake_s"] < 1.0  # stopped driving within a second
    assert record["incidents"], "the report must say what happened"


def test_a_scanner_that_never_comes_back_ends_the_mission_as_laser_failed_with_its_report(policy) -> None:
    record = run_fault(_fault("laser_unplug", param=1e6, expected=("laser_failed",)), WORLD, TASK1, 3, policy=policy)
    assert record["outcome"] == "laser_failed" and "not back within 15 s" in record["reason"]
    assert record["stop_s"] is not None and record["stop_s"] < 2.0  # stood still, braked at once
    assert record["collisions"] == 0


# ----------------------------------------------------------------------------------------- the host
def test_a_host_frozen_past_the_watchdog_is_stopped_by_the_robot_and_resumes_on_fresh_data(policy) -> None:
    record = run_fault(fault_class("freeze"), WORLD, TASK1, 5, policy=policy)  # the 1 s row
    assert record["outcome"] == "reached"
    record = run_fault(fault_class("host frozen 3 s"), WORLD, TASK1, 5, policy=policy)
    assert record["outcome"] == "reached", record["reason"]
    # The watchdog (2 s) cut the motors while the host was away: braking began before the thaw.
    assert record["brake_s"] is not None and 1.9 <= record["brake_s"] <= 2.2
    assert any("the host was away" in what for _, what in record["incidents"])
    assert record["wrong_commands"] == 0
    # While the host is frozen nothing can steer: the robot drives on its last command until the watchdog
    # (this run: a wall met 2.06 s into the freeze). Once the host is back, no contact.
    assert not [t for t in record["collisions_at_s"] if t > record["fault_at_s"] + 3.0]


def test_sigterm_through_the_cli_ends_the_mission_with_the_robot_stopped_and_the_bag_finalised(tmp_path: Path) -> None:
    proc = subprocess.Popen([sys.executable, "-m", "explorer.cli", "--emulator", "--world", "simple_rooms",
                             "--report", str(tmp_path / "run")], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    assert proc.stdout is not None
    for line in proc.stdout:  # the first progress line: the mission is driving
        if "travelled" in line:
            proc.send_signal(signal.SIGTERM)
            break
    out = proc.communicate(timeout=120)[0]
    assert proc.returncode == 2, out
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["outcome"] == "interrupted"
    from rosbags.highlevel import AnyReader

    with AnyReader([tmp_path / "run" / "bag"]) as reader:  # finalised: it opens without recovery
        assert reader.message_count > 100


# ----------------------------------------------------------------------------------------- the robot
def test_an_e_stop_is_waited_on_and_the_mission_resumes_after_its_release(policy) -> None:
    record = run_fault(fault_class("estop"), WORLD, TASK1, 3, policy=policy)
    assert record["outcome"] == "reached", record["reason"]
    whats = [what for _, what in record["incidents"]]
    assert any("e-stop pressed" in w for w in whats) and any("e-stop released" in w for w in whats)
    assert record["stop_s"] is not None and record["stop_s"] < 2.0


def test_an_e_stop_held_past_its_wait_ends_the_mission_as_estop(policy) -> None:
    record = run_fault(_fault("estop", param=1e6, expected=("estop",)), WORLD, TASK1, 3, policy=policy)
    assert record["outcome"] == "estop" and "held for more than 120 s" in record["reason"]


def test_a_failing_battery_ends_the_mission_before_the_controller_switches_off(policy) -> None:
    record = run_fault(fault_class("battery"), WORLD, TASK1, 3, policy=policy)
    assert record["outcome"] == "battery_low" and "below 11.5 V" in record["reason"]
    assert record["stop_s"] is not None  # it stood still after the mission let it go


def test_a_full_disk_truncates_the_bag_and_the_mission_goes_on(policy) -> None:
    """In a process of its own: the file-size limit (the full disk) would reach this one's files too."""
    with ProcessPoolExecutor(1) as pool:
        record = pool.submit(run_fault, fault_class("disk_full"), WORLD, TASK1, 3, bag_limit_bytes=150_000).result()
    assert record["outcome"] == "reached", record["reason"]
    assert record["bag_truncated"] and "File too large" in record["bag_truncated"]
    assert record["bag_lost_s"] is not None and record["bag_lost_s"] > 1.0  # the bag stops early, readably


# ----------------------------------------------------------------------------------------- the audit
def test_the_command_audit_counts_an_executed_command_the_host_never_sent() -> None:
    audit = CommandAudit()
    audit.host_sent(cmd.vel(200) + cmd.rvel(10) + cmd.vel(0))
    for n, a in [(11, 200), (11, 0)]:  # one frame lost on the way: no wrong command
        audit.controller_executed(0.0, n, a)
    assert audit.wrong() == 0
    audit.controller_executed(0.0, 11, 201)  # a frame altered in flight that still passed its checksum
    assert audit.wrong() == 1
