"""One clock object for every timestamp, real or fake.

Code below the CLI never calls :func:`time.sleep` or :func:`time.monotonic` directly: it asks a clock.
A :class:`RealClock` is used with real links (serial, pty, TCP); a :class:`FakeClock` is used in lockstep,
where time only moves when something waits, so runs are deterministic and as fast as the CPU allows.
"""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    """Monotonic seconds plus a way to wait."""

    def now(self) -> float:
        """Monotonic time in seconds."""
        ...

    def sleep(self, seconds: float) -> None:
        """Let ``seconds`` pass."""
        ...


class RealClock:
    """Wall-clock time from :func:`time.monotonic`."""

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds)


class FakeClock:
    """A clock that moves only when told to: sleeping advances it instantly."""

    def __init__(self, start: float = 0.0) -> None:
        self._t = float(start)

    def now(self) -> float:
        return self._t

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            self._t += seconds

    def advance_to(self, t: float) -> None:
        """Move forward to ``t`` (never backwards)."""
        self._t = max(self._t, float(t))
