"""Serial ports and TCP streams through pyserial (``serial_for_url``), with errors in our own tree."""

from __future__ import annotations

import errno
import logging
import os
import re
import termios

import serial

from p3dx_driver.clock import RealClock
from p3dx_driver.errors import ConfigError, LinkError

log = logging.getLogger(__name__)

#: Baud rate every Pioneer controller listens at after power-up and after CLOSE.
DEFAULT_BAUD = 9600

_TCP = re.compile(r"^tcp://(?P<host>[^:/]+):(?P<port>\d+)/?$")


def _pyserial_url(url: str) -> tuple[str, bool]:
    """Map our URL onto pyserial's and say whether the link is a real UART."""
    if url.startswith("tcp://"):
        m = _TCP.match(url)
        if not m:
            raise ConfigError(f"malformed TCP URL {url!r}: expected tcp://HOST:PORT")
        return f"socket://{m['host']}:{m['port']}", False
    if "://" in url:
        raise ConfigError(f"unsupported port URL {url!r}: use a device path, tcp://HOST:PORT or lockstep://")
    return url, True


class SerialLink:
    """A device path or ``tcp://`` URL, opened raw 8N1 with no flow control (9600 baud unless told)."""

    def __init__(self, url: str, baud: int = DEFAULT_BAUD) -> None:
        self.url = url
        self._initial_baud = baud
        self.clock = RealClock()
        self._target, self.is_serial = _pyserial_url(url)
        self._port: serial.SerialBase | None = None
        self._open()

    def _open(self) -> None:
        if self.is_serial and not os.path.exists(self._target):
            raise LinkError(f"no such port {self._target}")
        try:
            self._port = serial.serial_for_url(self._target, baudrate=self._initial_baud, timeout=0,
                                               write_timeout=1.0, exclusive=True if self.is_serial else None)
        except serial.SerialException as exc:
            raise LinkError(_describe_open_error(self.url, exc)) from None
        except (OSError, ValueError) as exc:
            raise LinkError(f"cannot open {self.url}: {exc}") from None

    @property
    def baudrate(self) -> int:
        return int(self._port.baudrate) if self._port is not None else self._initial_baud

    def set_baudrate(self, baud: int) -> None:
        if self.is_serial and self._port is not None:
            self._port.baudrate = baud

    def set_dtr(self, value: bool) -> bool:
        """Drive the DTR modem line (an RPLIDAR A1's motor enable); False where the port has none (TCP, a pty)."""
        if not self.is_serial or self._port is None:
            return False
        try:
            self._port.dtr = value
            return True
        except (serial.SerialException, OSError, termios.error) as exc:
            log.debug("cannot set DTR on %s: %s", self.url, exc)
            return False

    def write(self, data: bytes) -> None:
        port = self._require()
        try:
            port.write(data)
        except (serial.SerialException, OSError) as exc:
            raise LinkError(f"write to {self.url} failed: {exc}") from None

    def read(self, timeout: float) -> bytes:
        port = self._require()
        try:
            port.timeout = max(0.0, timeout)
            first = port.read(1)
            if not first:
                return b""
            waiting = port.in_waiting
            return first + (port.read(waiting) if waiting else b"")
        except (serial.SerialException, OSError) as exc:
            raise LinkError(f"read from {self.url} failed: {exc}") from None

    def reopen(self) -> None:
        self.close()
        self._open()

    def close(self) -> None:
        if self._port is not None:
            try:
                self._port.close()
            except (serial.SerialException, OSError):
                pass
            self._port = None

    def _require(self) -> serial.SerialBase:
        if self._port is None:
            raise LinkError(f"{self.url} is closed")
        return self._port


def _describe_open_error(url: str, exc: serial.SerialException) -> str:
    """One clear line for the ways opening a port fails."""
    code = getattr(exc, "errno", None)
    text = str(exc)
    if code == errno.EACCES or "Permission denied" in text:
        return f"permission denied on {url} (add your user to the 'dialout' group, then log in again)"
    if code == errno.ECONNREFUSED or "refused" in text:
        return f"connection refused at {url} (is the simulator or emulator running?)"
    if code == errno.EBUSY or "busy" in text.lower() or "lock" in text.lower():
        return f"{url} is in use by another program"
    if code == errno.ENOENT:
        return f"no such port {url}"
    return f"cannot open {url}: {text}"
