"""``p3dx-explore``: drive the robot to a goal.

This release steers by wheel odometry alone, in open space: the occupancy-grid mapping, IDLE waypoint
selection, the learned local policy and the safety supervisor join this command in later releases.
It already runs the whole byte path (handshake, SIP-driven cycle, keep-alive, clean stop) against a
real robot, MobileSim, or the in-process emulator.
"""

from __future__ import annotations

import math
import sys

import typer

from p3dx_driver.cli_support import one_line_errors, setup_logging
from p3dx_driver.errors import ConfigError
from p3dx_driver.robot import P3dxRobot
from p3dx_driver.sim.kinematics import wrap_angle

app = typer.Typer(add_completion=False, help=__doc__)

#: The goal a newcomer's first ``p3dx-explore --emulator`` drives to, in metres from the start.
DEFAULT_EMULATOR_GOAL = (2.0, 1.0)
#: Proportional gain on the heading error (rad/s per rad), and the heading error above which the robot
#: turns on the spot instead of driving an arc.
HEADING_GAIN = 1.5
TURN_IN_PLACE_RAD = math.radians(60)
#: Give up after this much robot time, s.
TIME_LIMIT_S = 600.0


def steer_to(dx: float, dy: float, yaw: float, vmax: float, wmax: float) -> tuple[float, float]:
    """(v, w) that turn toward a goal offset (dx, dy) in the odometry frame and slow down near it."""
    distance = math.hypot(dx, dy)
    error = float(wrap_angle(math.atan2(dy, dx) - yaw))
    w = max(-wmax, min(wmax, HEADING_GAIN * error))
    v = 0.0 if abs(error) > TURN_IN_PLACE_RAD else min(vmax, 0.6 * distance) * math.cos(error)
    return v, w


@app.command()
def explore(goal: tuple[float, float] | None = typer.Option(None, "--goal", help="Goal X Y in metres, in the odometry frame at start."),
            port: str | None = typer.Option(None, "--port", help="Serial device, tcp://HOST:PORT or lockstep://."),
            emulator: bool = typer.Option(False, "--emulator", help="Dry run against the in-process emulator (lockstep)."),
            vmax: float = typer.Option(0.5, "--vmax", min=0.05, max=1.2, help="Top speed, m/s."),
            goal_tolerance: float = typer.Option(0.5, "--goal-tolerance", min=0.05, help="Arrival radius, m."),
            verbose: bool = typer.Option(False, "--verbose", "-v")) -> None:
    """Reach GOAL and stop."""
    setup_logging(verbose)
    with one_line_errors("p3dx-explore"):
        if emulator == (port is not None):
            raise ConfigError("give exactly one of --port URL or --emulator")
        if goal is None:
            if not emulator:
                raise ConfigError("--goal X Y is required on a real robot")
            goal = DEFAULT_EMULATOR_GOAL
        if not all(math.isfinite(g) for g in goal):
            raise ConfigError(f"goal {goal} is not a pair of finite numbers")
        with P3dxRobot.connect(port or "lockstep://", max_vel_m_s=vmax) as robot:
            reached = _drive_to(robot, goal, vmax, goal_tolerance)
        if not reached:
            raise ConfigError(f"goal ({goal[0]:.2f}, {goal[1]:.2f}) not reached within {TIME_LIMIT_S:.0f} s")


def _drive_to(robot: P3dxRobot, goal: tuple[float, float], vmax: float, tolerance: float) -> bool:
    start = robot.read_state()
    robot.enable_motors(True)
    travelled = 0.0
    last = start
    wmax = min(robot.velocity_limits[1], 1.0)
    interactive = sys.stdout.isatty()
    while last.stamp - start.stamp < TIME_LIMIT_S:
        state = robot.read_state()
        travelled += math.hypot(state.x - last.x, state.y - last.y)
        last = state
        dx, dy = goal[0] - (state.x - start.x), goal[1] - (state.y - start.y)
        distance = math.hypot(dx, dy)
        if distance <= tolerance:
            robot.stop()
            robot.enable_motors(False)
            typer.echo(("\r" if interactive else "") + f"goal reached: {travelled:.2f} m travelled in {state.stamp - start.stamp:.1f} s" + " " * 20)
            return True
        robot.drive(*steer_to(dx, dy, state.yaw - start.yaw, vmax, wmax))
        line = f"to goal {distance:6.2f} m | travelled {travelled:6.2f} m | {state.stamp - start.stamp:6.1f} s"
        if interactive:
            typer.echo("\r" + line, nl=False)
        elif robot.sips_received % 50 == 0:  # a log-friendly line every 5 s of robot time
            typer.echo(line)
    robot.stop()
    return False


def main() -> None:
    app()


if __name__ == "__main__":
    main()
