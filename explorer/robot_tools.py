"""``p3dx-robot``: the bring-up tool, run first on a real robot. The driver's own commands (``info``,
``drive``: :mod:`p3dx_driver.robot_cli`) plus the two that need more than the driver:

- ``teleop``: keyboard driving with the mission's safety supervisor between the keys and the wheels,
  speeds capped by ``--vmax``, and a dead-man timeout (no key for ``--deadman`` seconds and the robot
  stops, as the firmware's watchdog would if this process died);
- ``scan``: the scanner's identity, its scan rate, and a one-screen text view of a scan.

Keys (one byte each, so a script can drive it through a pipe): ``w``/``s`` forward/back, ``a``/``d`` turn
left/right, ``x`` or space stop, ``q`` quit. On a terminal they are read raw, without Enter.
"""

from __future__ import annotations

import math
import os
import select
import sys
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
import typer

from p3dx_driver.cli_support import one_line_errors, run_app, setup_logging
from p3dx_driver.errors import ConfigError, ScannerStalled
from p3dx_driver.robot_cli import PORT_HELP, app

LASER_HELP = "The scanner: rplidar:/dev/ttyUSB1, hokuyo:/dev/ttyACM0, lms200:/dev/ttyUSB1, ... (see p3dx-explore --help)."


@dataclass(frozen=True)
class KeyCommand:
    """What one key asks for, as fractions of the speed caps; None fields keep the current value."""

    v: float | None = None
    w: float | None = None
    quit: bool = False


#: The key map (see the module's docstring).
KEYS: dict[str, KeyCommand] = {
    "w": KeyCommand(v=1.0), "s": KeyCommand(v=-0.5), "a": KeyCommand(w=1.0), "d": KeyCommand(w=-1.0),
    "x": KeyCommand(v=0.0, w=0.0), " ": KeyCommand(v=0.0, w=0.0), "q": KeyCommand(v=0.0, w=0.0, quit=True),
}


class Teleop:
    """Keys in, a (v, w) request out, with the dead-man: pure, so its rules are tested without a robot.

    A drive key sets its axis and leaves the other as it was (``w`` then ``a``: a left arc); each key press
    renews the dead-man; when it runs out, both axes fall to zero.
    """

    def __init__(self, vmax: float, wmax: float, deadman_s: float) -> None:
        self.vmax, self.wmax, self.deadman_s = vmax, wmax, deadman_s
        self._v = self._w = 0.0
        self._last_key = -math.inf
        self.quit = False

    def key(self, ch: str, now: float) -> None:
        cmd = KEYS.get(ch.lower())
        if cmd is None:
            return
        self._last_key = now
        self._v = self._v if cmd.v is None else cmd.v * self.vmax
        self._w = self._w if cmd.w is None else cmd.w * self.wmax
        self.quit = self.quit or cmd.quit

    def request(self, now: float) -> tuple[float, float]:
        if now - self._last_key > self.deadman_s:
            self._v = self._w = 0.0
        return self._v, self._w


@contextmanager
def _raw_keys():  # type: ignore[no-untyped-def]
    """stdin unbuffered, without echo or Enter, when it is a terminal (restored after); a pipe as it is."""
    fd = sys.stdin.fileno()
    if not os.isatty(fd):
        yield fd
        return
    import termios
    import tty

    old = termios.tcgetattr(fd)
    try:
        tty.setcbreak(fd)
        yield fd
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, old)


def _keys_ready(fd: int) -> str:
    """The keys typed since the last call, without waiting; '' at the end of a piped script as well."""
    out = ""
    while select.select([fd], [], [], 0.0)[0]:
        data = os.read(fd, 64)
        if not data:
            return out + "q"  # the script ended: stop and quit, as a released key would stop
        out += data.decode("ascii", errors="ignore")
    return out


@app.command()
def teleop(port: str = typer.Option(..., "--port", help=PORT_HELP),
           laser: str = typer.Option(..., "--laser", help=LASER_HELP),
           vmax: float = typer.Option(0.3, "--vmax", min=0.05, max=0.5, help="Top speed, m/s."),
           wmax: float = typer.Option(40.0, "--wmax", min=5.0, max=100.0, help="Top turn rate, deg/s."),
           deadman: float = typer.Option(0.5, "--deadman", min=0.1, max=5.0, help="Stop when no key came for this long, s."),
           verbose: bool = typer.Option(False, "--verbose", "-v")) -> None:
    """Drive with the keyboard (w/s/a/d, x or space to stop, q to quit), the safety supervisor on."""
    from explorer.safety import SafetyParams, SafetySupervisor
    from p3dx_driver.lasers.open_laser import open_laser
    from p3dx_driver.robot import P3dxRobot

    setup_logging(verbose)
    with one_line_errors("p3dx-robot"), P3dxRobot.connect(port, max_vel_m_s=vmax) as robot, \
            open_laser(laser) as scanner, _raw_keys() as fd:
        p = robot.params
        assert p is not None
        supervisor = SafetySupervisor(SafetyParams(v_max=vmax, footprint=p.footprint),
                                      laser_mount=(p.laser_x_m, p.laser_y_m, p.laser_th_rad))
        pilot = Teleop(vmax, math.radians(wmax), deadman)
        scanner.start()
        robot.enable_motors(True)
        typer.echo(f"teleop on {port} with {scanner.identity}: w/s/a/d to drive, x or space to stop, q to quit "
                   f"(top speed {vmax:.2f} m/s, {wmax:.0f} deg/s; stops {deadman:.1f} s after the last key)")
        scan, overrides, sent = None, 0, (0.0, 0.0)
        while not pilot.quit:
            state = robot.read_state()
            for ch in _keys_ready(fd):
                pilot.key(ch, state.stamp)
            try:
                scan = scanner.poll() or scan
            except ScannerStalled as exc:
                scan = None
                typer.echo(f"\nlaser lost ({exc}); stopped until it streams again", err=True)
            request = pilot.request(state.stamp)
            if scan is None:  # blind: no motion but stopping
                request = (0.0, 0.0)
            command, event = supervisor.filter(state.stamp, request, state, scan, (state.x, state.y, state.yaw))
            overrides += event is not None
            sent = robot.drive(*command)
            typer.echo(f"\rasked {request[0]:+.2f} m/s {math.degrees(request[1]):+4.0f} deg/s | sent {sent[0]:+.2f} "
                       f"{math.degrees(sent[1]):+4.0f} | overrides {overrides}"
                       + (f" ({event.rule})" if event is not None else "") + "      ", nl=False)
        robot.stop()
        typer.echo(f"\nstopped at x={state.x:.2f} m y={state.y:.2f} m yaw={math.degrees(state.yaw):.0f} deg; "
                   f"{overrides} supervisor overrides")


def render_scan(ranges: np.ndarray, angles: np.ndarray, *, width: int = 61, height: int = 25,
                span_m: float = 6.0) -> str:
    """A top view of a scan in text: ``@`` the scanner, ``#`` returns within ``span_m`` either side, x up."""
    grid = [[" "] * width for _ in range(height)]
    ok = np.isfinite(ranges)
    x, y = ranges[ok] * np.cos(angles[ok]), ranges[ok] * np.sin(angles[ok])
    col = np.round((1.0 - y / span_m) * (width - 1) / 2.0).astype(int)  # y left of the scanner: left
    row = np.round((1.0 - x / span_m) * (height - 1) / 2.0).astype(int)  # x ahead: up
    inside = (col >= 0) & (col < width) & (row >= 0) & (row < height)
    for r, c in zip(row[inside], col[inside]):
        grid[r][c] = "#"
    grid[(height - 1) // 2][(width - 1) // 2] = "@"
    return "\n".join("".join(line).rstrip() for line in grid)


@app.command()
def scan(laser: str = typer.Option(..., "--laser", help=LASER_HELP),
         seconds: float = typer.Option(2.0, "--seconds", min=0.5, max=60.0, help="How long to measure the scan rate."),
         verbose: bool = typer.Option(False, "--verbose", "-v")) -> None:
    """Identify the scanner, measure its scan rate, and draw its last scan (6 m around it)."""
    from p3dx_driver.lasers.open_laser import open_laser

    setup_logging(verbose)
    with one_line_errors("p3dx-robot"), open_laser(laser) as scanner:
        scanner.start()
        first = scanner.read_scan(timeout=3.0)
        last, n = first, 0
        while last.stamp - first.stamp < seconds:
            last = scanner.read_scan(timeout=3.0)
            n += 1
        if n == 0 or last.stamp <= first.stamp:
            raise ConfigError(f"{scanner.identity or laser}: scans carry no usable time stamps")
        rate = n / (last.stamp - first.stamp)
        valid = np.isfinite(last.ranges)
        typer.echo(f"scanner    {scanner.identity or laser}")
        typer.echo(f"rate       {rate:.1f} scans/s over {last.stamp - first.stamp:.1f} s")
        typer.echo(f"last scan  {last.ranges.size} beams, {int(valid.sum())} returns, "
                   f"{math.degrees(float(last.angles.min())):.0f}..{math.degrees(float(last.angles.max())):.0f} deg, "
                   f"nearest {float(last.ranges[valid].min()) if valid.any() else float('nan'):.2f} m")
        typer.echo(render_scan(last.ranges, last.angles))


def main() -> None:
    run_app(app, "p3dx-robot")


if __name__ == "__main__":
    main()
