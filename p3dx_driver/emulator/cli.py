"""``p3dx-emulator``: serve an emulated P3-DX, and optionally its laser, until SIGINT or SIGTERM."""

from __future__ import annotations

import signal
import sys
import threading
from pathlib import Path

import typer

from p3dx_driver.cli_support import one_line_errors, run_app, setup_logging
from p3dx_driver.emulator.arcos_robot import EmulatorConfig, OdometryError
from p3dx_driver.emulator.lasers import laser_device
from p3dx_driver.emulator.server import PtyServer, TcpServer
from p3dx_driver.emulator.site import Site
from p3dx_driver.errors import ConfigError
from p3dx_driver.params import params_for
from p3dx_driver.sim.world_spec import default_start, load_world

app = typer.Typer(add_completion=False, help=__doc__)


@app.command()
def serve(tcp: int | None = typer.Option(None, "--tcp", min=0, max=65535, help="Serve the robot on this TCP port (8101 is the simulator convention)."),
          bind: str = typer.Option("127.0.0.1", "--bind", help="With --tcp: the address to listen on (loopback unless told; 0.0.0.0 for every interface)."),
          use_pty: bool = typer.Option(False, "--pty", help="Serve the robot on a new pseudo-terminal and print its path."),
          link: Path | None = typer.Option(None, "--link", help="With --pty: also create this symlink to the robot's pty."),
          world: str = typer.Option("default", "--world", help="'default', 'procedural:SEED', a bundled map (simple_rooms, cave, autolab, hospital_section, hospital_narrow), or a map_server .yaml file."),
          start: tuple[float, float, float] | None = typer.Option(None, "--start", help="Start pose X Y THETA (m, m, rad) in the world; default: a free spot near the map's lower-left corner."),
          laser: str | None = typer.Option(None, "--laser", help="Also serve a scanner on a pty: rplidar, rplidar-a2, hokuyo, hokuyo-utm-30lx, lms200, lms291, ..."),
          laser_link: Path | None = typer.Option(None, "--laser-link", help="With --laser: a symlink to the scanner's pty."),
          laser_noise: float = typer.Option(0.01, min=0.0, help="Scanner range noise, standard deviation (m)."),
          laser_dropout: float = typer.Option(0.01, min=0.0, max=1.0, help="Probability that a beam returns nothing."),
          subclass: str = typer.Option("p3dx-sh", help="SYNC2 subclass to report (p3dx-sh or the legacy p3dx)."),
          name: str = typer.Option("P3DX-EMU", help="Robot name to report."),
          wheel_error: float = typer.Option(0.0, help="Right wheel radius mismatch as a fraction (0.01 = 1 %)."),
          slip: float = typer.Option(0.0, help="Wheel slip noise per 0.1 s of travel, standard deviation as a fraction."),
          seed: int = typer.Option(0, help="Seed for the odometry and laser noise."),
          verbose: bool = typer.Option(False, "--verbose", "-v")) -> None:
    """Serve one emulated robot in a world (and its scanner) until interrupted."""
    setup_logging(verbose)
    with one_line_errors("p3dx-emulator"):
        if (tcp is None) == (not use_pty):
            raise ConfigError("choose exactly one of --tcp PORT or --pty")
        if link is not None and not use_pty:
            raise ConfigError("--link only applies to --pty")
        if laser_link is not None and laser is None:
            raise ConfigError("--laser-link needs --laser")
        params_for("Pioneer", subclass)
        the_world = load_world(world)
        config = EmulatorConfig(name=name, subclass=subclass, seed=seed, start_pose=start or default_start(the_world),
                                odometry_error=OdometryError(right_scale=1.0 + wheel_error, slip_std=slip))
        site = Site(the_world, config)
        lock = threading.Lock()
        servers: list[PtyServer | TcpServer] = [
            PtyServer(site.robot, link, lock=lock) if use_pty
            else TcpServer(site.robot, port=tcp or 0, host=bind, lock=lock)]
        if laser is not None:
            servers.append(PtyServer(laser_device(laser, site, laser_noise, laser_dropout, seed), laser_link, lock=lock))
        stop = threading.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
        for server in servers:
            server.start()
        robot_server = servers[0]
        where = robot_server.port if isinstance(robot_server, PtyServer) else robot_server.url
        x, y, th = config.start_pose
        print(f"p3dx-emulator: serving {subclass} {name!r} in world {world!r} at ({x:.2f}, {y:.2f}, {th:.2f}) on {where}",
              flush=True)
        if isinstance(robot_server, PtyServer) and link is not None:
            print(f"p3dx-emulator: pty {robot_server.path}", flush=True)
        if laser is not None:
            print(f"p3dx-emulator: {laser} scanner on {servers[1].port}", flush=True)  # type: ignore[union-attr]
        while not stop.wait(0.2):
            pass
        for server in servers:
            server.stop()
        print("p3dx-emulator: stopped", file=sys.stderr)


def main() -> None:
    run_app(app, "p3dx-emulator")


if __name__ == "__main__":
    main()
