"""``p3dx-emulator``: serve an emulated P3-DX on a pty or a TCP port until SIGINT or SIGTERM."""

from __future__ import annotations

import signal
import sys
import threading
from pathlib import Path

import typer

from p3dx_driver.cli_support import one_line_errors, setup_logging
from p3dx_driver.emulator.arcos_robot import ArcosEmulator, EmulatorConfig, OdometryError
from p3dx_driver.emulator.server import PtyServer, TcpServer
from p3dx_driver.errors import ConfigError
from p3dx_driver.params import params_for

app = typer.Typer(add_completion=False, help=__doc__)


@app.command()
def serve(tcp: int | None = typer.Option(None, "--tcp", min=0, max=65535, help="Serve on this TCP port (8101 is the simulator convention)."),
          use_pty: bool = typer.Option(False, "--pty", help="Serve on a new pseudo-terminal and print its path."),
          link: Path | None = typer.Option(None, "--link", help="With --pty: also create this symlink to the pty."),
          subclass: str = typer.Option("p3dx-sh", help="SYNC2 subclass to report (p3dx-sh or the legacy p3dx)."),
          name: str = typer.Option("P3DX-EMU", help="Robot name to report."),
          wheel_error: float = typer.Option(0.0, help="Right wheel radius mismatch as a fraction (0.01 = 1 %)."),
          slip: float = typer.Option(0.0, help="Per-step wheel slip noise, standard deviation as a fraction."),
          seed: int = typer.Option(0, help="Seed for the odometry noise."),
          verbose: bool = typer.Option(False, "--verbose", "-v")) -> None:
    """Serve one emulated robot (empty world) until interrupted."""
    setup_logging(verbose)
    with one_line_errors("p3dx-emulator"):
        if (tcp is None) == (not use_pty):
            raise ConfigError("choose exactly one of --tcp PORT or --pty")
        if link is not None and not use_pty:
            raise ConfigError("--link only applies to --pty")
        params_for("Pioneer", subclass)
        config = EmulatorConfig(name=name, subclass=subclass, seed=seed,
                                odometry_error=OdometryError(right_scale=1.0 + wheel_error, slip_std=slip))
        emulator = ArcosEmulator(config)
        server = PtyServer(emulator, link) if use_pty else TcpServer(emulator, port=tcp or 0)
        stop = threading.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
        server.start()
        where = server.port if isinstance(server, PtyServer) else server.url
        print(f"p3dx-emulator: serving {subclass} {name!r} on {where}", flush=True)
        if isinstance(server, PtyServer) and link is not None:
            print(f"p3dx-emulator: pty {server.path}", flush=True)
        while not stop.wait(0.2):
            pass
        server.stop()
        print("p3dx-emulator: stopped", file=sys.stderr)


def main() -> None:
    app()


if __name__ == "__main__":
    main()
