"""What the lockstep link and the real-time servers need from an emulated device.

The ARCOS microcontroller and the emulated laser scanners all satisfy this protocol, so one lockstep
link and one pty server serve any of them: bytes in with their arrival time, time passing, bytes out.
"""

from __future__ import annotations

from typing import Protocol


class ByteDevice(Protocol):
    """An emulated device at protocol level, with no I/O and no clock of its own."""

    #: The device UART's current rate; a host at another rate gets nothing through.
    baud: int

    @property
    def now(self) -> float:
        """The device's current time, s."""
        ...

    def receive(self, data: bytes, now: float) -> None:
        """Bytes from the host arrived at ``now`` (advance to ``now`` first)."""
        ...

    def advance(self, now: float) -> None:
        """Let time pass up to ``now``, producing whatever the device sends meanwhile."""
        ...

    def take_output(self) -> bytes:
        """Bytes sent since the last call."""
        ...

    def next_event_time(self) -> float:
        """When the device next sends something on its own, or +inf."""
        ...

    def rebase_time(self, t: float) -> None:
        """Adopt ``t`` as the current time without simulating the gap (a server switching to a real clock)."""
        ...
