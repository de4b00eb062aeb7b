"""``p3dx-robot``: the bring-up tool to run first on a real robot (and on the emulator)."""

from __future__ import annotations

import json
import math
from dataclasses import asdict

import typer

from p3dx_driver.cli_support import one_line_errors, run_app, setup_logging
from p3dx_driver.robot import P3dxRobot

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Talk to a Pioneer P3-DX over ARCOS: identify it, or drive it briefly.")

PORT_HELP = "Serial device (/dev/ttyUSB0), tcp://HOST:PORT (MobileSim or p3dx-emulator --tcp), or lockstep:// (in-process emulator)."


@app.command()
def info(port: str = typer.Option(..., "--port", help=PORT_HELP),
         as_json: bool = typer.Option(False, "--json", help="Print one JSON object instead of text."),
         verbose: bool = typer.Option(False, "--verbose", "-v")) -> None:
    """Print the robot's identity, parameters, battery, pose, motor state, SIP rate and firmware CONFIG."""
    setup_logging(verbose)
    with one_line_errors("p3dx-robot"), P3dxRobot.connect(port) as robot:
        for _ in range(10):  # one second of SIPs to measure their rate
            state = robot.read_state()
        assert robot.identity is not None and robot.params is not None
        report = {
            "port": port,
            "identity": asdict(robot.identity),
            "baud": robot.link.baudrate,
            "params": asdict(robot.params),
            "battery_v": state.battery_v,
            "pose": {"x_m": state.x, "y_m": state.y, "yaw_rad": state.yaw},
            "motors_enabled": state.motors_enabled,
            "estop": state.estop,
            "stalled": state.stalled,
            "sip_rate_hz": round(robot.sip_rate_hz, 2),
            "config": asdict(robot.config) if robot.config is not None else None,
        }
    if as_json:
        typer.echo(json.dumps(report, indent=2))
        return
    ident = robot.identity
    typer.echo(f"robot      {ident.name!r}: {ident.robot_class} {ident.subclass} on {port} at {report['baud']} baud")
    typer.echo(f"battery    {state.battery_v:.1f} V")
    typer.echo(f"pose       x={state.x:.3f} m  y={state.y:.3f} m  yaw={math.degrees(state.yaw):.1f} deg")
    typer.echo(f"motors     {'enabled' if state.motors_enabled else 'disabled'}"
               f"{'  E-STOP PRESSED' if state.estop else ''}{'  STALLED' if state.stalled else ''}")
    typer.echo(f"SIP rate   {report['sip_rate_hz']:.1f} Hz")
    if robot.config is not None:
        c = robot.config
        typer.echo(f"firmware   {c.firmware_version or '?'}  SipCycle {c.sip_cycle_ms} ms  watchdog {c.watchdog_ms} ms  "
                   f"max {c.trans_vel_max_mm_s} mm/s, {c.rot_vel_max_deg_s} deg/s  AutoBaud {c.auto_baud}")
    else:
        typer.echo("firmware   no CONFIG packet received")


@app.command()
def drive(port: str = typer.Option(..., "--port", help=PORT_HELP),
          vel: float = typer.Option(0.2, "--vel", help="Translational velocity, m/s (+ forward)."),
          rotvel: float = typer.Option(0.0, "--rotvel", help="Rotational velocity, deg/s (+ counter-clockwise)."),
          seconds: float = typer.Option(2.0, "--seconds", min=0.0, max=60.0, help="How long to drive."),
          verbose: bool = typer.Option(False, "--verbose", "-v")) -> None:
    """Enable the motors, drive at (vel, rotvel) for a while, stop, and print the pose before and after."""
    setup_logging(verbose)
    with one_line_errors("p3dx-robot"), P3dxRobot.connect(port) as robot:
        before = robot.read_state()
        robot.enable_motors(True)
        sent = robot.drive(vel, math.radians(rotvel))
        t_end = before.stamp + seconds
        state = before
        while state.stamp < t_end:
            state = robot.read_state()
        robot.stop()
        stop_by = state.stamp + 3.0
        while (abs(state.v) > 1e-3 or abs(state.w) > 1e-3) and state.stamp < stop_by:
            state = robot.read_state()
        robot.enable_motors(False)
        typer.echo(f"sent       {sent[0]:.3f} m/s, {math.degrees(sent[1]):.1f} deg/s for {seconds:.1f} s")
        typer.echo(f"before     x={before.x:.3f} m  y={before.y:.3f} m  yaw={math.degrees(before.yaw):.1f} deg")
        typer.echo(f"after      x={state.x:.3f} m  y={state.y:.3f} m  yaw={math.degrees(state.yaw):.1f} deg")


def main() -> None:
    run_app(app, "p3dx-robot")


if __name__ == "__main__":
    main()
