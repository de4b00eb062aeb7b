"""The byte boundary: every layer above a :class:`Link` is the same for a robot, MobileSim or the emulator.

A URL is the only transport setting:

* ``/dev/ttyUSB0`` (any device path): a serial port through pyserial, 9600 8N1, raw;
* ``tcp://host:8101``: a TCP byte stream (MobileSim/AMRISim or ``p3dx-emulator --tcp``);
* ``lockstep://``: an in-process emulator on a fake clock (see :mod:`p3dx_driver.transport.lockstep`).
"""

from __future__ import annotations

from typing import Protocol

from p3dx_driver.clock import Clock


class Link(Protocol):
    """A bidirectional byte stream with its own clock."""

    #: The URL the link was opened from.
    url: str
    #: The clock that times this link: real for devices and sockets, fake for lockstep.
    clock: Clock
    #: True where the far end's UART rate matters (real serial ports and ptys); baud switching needs it.
    is_serial: bool

    def write(self, data: bytes) -> None:
        """Send ``data``. :raises LinkError: if the link is gone."""
        ...

    def read(self, timeout: float) -> bytes:
        """Wait up to ``timeout`` seconds for bytes; return what arrived (``b""`` on timeout).

        :raises LinkError: if the link is gone.
        """
        ...

    @property
    def baudrate(self) -> int:
        ...

    def set_baudrate(self, baud: int) -> None:
        """Change the host side's UART rate (a no-op on links without one)."""
        ...

    def reopen(self) -> None:
        """Close and open again (after a lost connection). :raises LinkError: if it cannot be opened."""
        ...

    def close(self) -> None:
        """Release the link; idempotent."""
        ...


def open_link(url: str, *, baud: int = 9600, **options: object) -> Link:
    """Open the link a URL names.

    :raises ConfigError: for a malformed URL.
    :raises LinkError: if the port cannot be opened (missing, permission denied, refused).
    """
    from p3dx_driver.transport.lockstep import LOCKSTEP_SCHEME, open_lockstep
    from p3dx_driver.transport.serial_link import SerialLink

    if url.startswith(LOCKSTEP_SCHEME):
        return open_lockstep(url, **options)  # type: ignore[arg-type]
    return SerialLink(url, baud=baud)
