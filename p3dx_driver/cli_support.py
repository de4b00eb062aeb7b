"""What every command-line tool shares: logging set-up and turning our errors into one line.

Only CLIs configure logging handlers; library code just logs.
"""

from __future__ import annotations

import logging
import signal
import sys
from collections.abc import Iterator
from contextlib import contextmanager

from p3dx_driver.errors import P3dxError

#: Exit codes: 1 for an error of ours (bad input, a port that is not a robot), 130 for Ctrl-C.
EXIT_ERROR = 1
EXIT_INTERRUPTED = 130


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
