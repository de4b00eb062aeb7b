"""What every command-line tool shares: logging set-up and turning our errors into one line.

Only CLIs configure logging handlers; library code just logs.
"""

from __future__ import annotations

import logging
import signal
import sys
from collections.abc import Iterator
from contextlib import contextmanager

import typer

from p3dx_driver.errors import P3dxError

#: Exit codes: 1 for bad input (a malformed command line included) or a port that is not a robot, 130 for
#: Ctrl-C. (p3dx-explore uses 2 for a mission that ended without reaching its goal.)
EXIT_ERROR = 1
EXIT_INTERRUPTED = 130

#: The base of every command-line error (click's, or the click typer vendors), reached through a public
#: class so it holds across typer versions.
_CLICK_ERROR = next(c for c in typer.BadParameter.__mro__ if c.__name__ == "ClickException")


def run_app(app: typer.Typer, tool: str) -> None:
    """Run a typer app with command-line mistakes (a missing argument, a bad value, a bad ``--config``)
    reported as one ``tool: error: ...`` line and exit code 1, instead of click's boxed usage panel."""
    try:
        code = app(standalone_mode=False)
    except _CLICK_ERROR as exc:
        if type(exc).__name__ == "NoArgsIsHelpError":  # no arguments: the help has been shown, nothing else
            sys.exit(exc.exit_code)
        print(f"{tool}: error: {exc.format_message()} (see {tool} --help)", file=sys.stderr)
        sys.exit(EXIT_ERROR)
    except typer.Abort:
        print(f"{tool}: interrupted", file=sys.stderr)
        sys.exit(EXIT_INTERRUPTED)
    sys.exit(code if isinstance(code, int) else 0)


def setup_logging(verbose: bool = False) -> None:
    logging.basicConfig(level=logging.DEBUG if verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)


@contextmanager
def one_line_errors(tool: str) -> Iterator[None]:
    """Run the body; print any project error as ``tool: error: ...`` and exit non-zero, never a traceback.

    SIGTERM is turned into KeyboardInterrupt so that ``with robot:`` blocks stop the robot on either signal.
    """
    def _terminate(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        yield
    except P3dxError as exc:
        print(f"{tool}: error: {exc}", file=sys.stderr)
        sys.exit(EXIT_ERROR)
    except KeyboardInterrupt:
        print(f"{tool}: interrupted; robot stopped", file=sys.stderr)
        sys.exit(EXIT_INTERRUPTED)
    finally:
        signal.signal(signal.SIGTERM, previous)
