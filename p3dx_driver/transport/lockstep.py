"""An in-process link to the emulator on a fake clock: the default for tests and benchmarks.

Time moves only when the host waits: :meth:`LockstepLink.read` advances the clock to the emulator's
next event (its next SIP) or to the read's timeout, whichever comes first. Nothing sleeps, runs are
deterministic for a seed, and they go as fast as the CPU allows, through the very same bytes a serial
port would carry. A baud mismatch between host and emulated robot garbles the line, as it would on a cable.
"""

from __future__ import annotations

import math
import time
from urllib.parse import parse_qs, urlparse

from p3dx_driver.clock import FakeClock
from p3dx_driver.emulator.arcos_robot import ArcosEmulator, EmulatorConfig
from p3dx_driver.emulator.device import ByteDevice
from p3dx_driver.errors import ConfigError, LinkError
from p3dx_driver.transport.faults import FaultInjector

LOCKSTEP_SCHEME = "lockstep://"


class LockstepLink:
    """A link whose far end is an emulated device (the robot, a laser) in the same process.

    Several links may share one :class:`FakeClock` (a robot and its scanner): each advances its own
    device to the shared time before exchanging bytes, so the devices never drift apart.
    """

    is_serial = True  # emulated devices have a UART rate, so baud switching is exercised

    def __init__(self, emulator: ByteDevice, clock: FakeClock | None = None, *,
                 to_robot: FaultInjector | None = None, to_host: FaultInjector | None = None,
                 url: str = LOCKSTEP_SCHEME, baud: int = 9600) -> None:
        self.url = url
        self._initial_baud = baud
        self.emulator = emulator
        self.clock = clock or FakeClock(emulator.now)
        self.to_robot = to_robot or FaultInjector()
        self.to_host = to_host or FaultInjector()
        self._baud = baud
        self._closed = False
        #: While True the device is unplugged: reads, writes and reopens fail as they do for a USB adapter
        #: that has vanished (a fault to inject; the device itself runs on).
        self.unplugged = False
        #: Wall seconds spent inside the emulated device (its physics, ray casting, encoding): what a real
        #: robot or scanner would spend on its own hardware, so cycle-time figures can leave it out.
        self.device_seconds = 0.0

    @property
    def baudrate(self) -> int:
        return self._baud

    def set_baudrate(self, baud: int) -> None:
        self._baud = baud

    def write(self, data: bytes) -> None:
        self._check_open()
        data = self.to_robot.apply(data)
        t0 = time.perf_counter()
        if data and self._baud == self.emulator.baud:
            self.emulator.receive(data, self.clock.now())
        else:
            self.emulator.advance(self.clock.now())
        self.device_seconds += time.perf_counter() - t0

    def read(self, timeout: float) -> bytes:
        self._check_open()
        deadline = self.clock.now() + max(0.0, timeout)
        while True:
            t0 = time.perf_counter()
            self.emulator.advance(self.clock.now())
            out = self.emulator.take_output()
            self.device_seconds += time.perf_counter() - t0
            if out:
                out = self.to_host.apply(out) if self._baud == self.emulator.baud else b""
                if out:
                    return out
            if self.clock.now() >= deadline:
                return b""
            nxt = self.emulator.next_event_time()
            self.clock.advance_to(min(deadline, nxt if math.isfinite(nxt) else deadline))

    def reopen(self) -> None:
        if self.unplugged:
            raise LinkError(f"{self.url}: no such device (unplugged)")
        self._closed = False
        self._baud = self._initial_baud

    def close(self) -> None:
        self._closed = True

    def _check_open(self) -> None:
        if self._closed:
            raise LinkError(f"{self.url} is closed")
        if self.unplugged:
            raise LinkError(f"{self.url}: device unplugged")


def open_lockstep(url: str, **options: object) -> LockstepLink:
    """``lockstep://?subclass=p3dx&seed=3``: a fresh emulated robot behind a lockstep link.

    :raises ConfigError: for unknown query keys or bad values.
    """
    query = {k: v[-1] for k, v in parse_qs(urlparse(url).query).items()}
    fields = {"subclass": str, "name": str, "seed": int, "sip_cycle_s": float, "watchdog_s": float}
    unknown = set(query) - set(fields)
    if unknown:
        raise ConfigError(f"unknown lockstep option(s) {sorted(unknown)}; known: {sorted(fields)}")
    try:
        kwargs = {k: fields[k](v) for k, v in query.items()}
    except ValueError as exc:
        raise ConfigError(f"bad lockstep option in {url!r}: {exc}") from None
    config = options.get("config") or EmulatorConfig(**kwargs)  # type: ignore[arg-type]
    return LockstepLink(ArcosEmulator(config), url=url)  # type: ignore[arg-type]
