"""Fixtures that put a real emulator behind each kind of link: lockstep, pty and TCP loopback."""

from __future__ import annotations

import os
import pty
import threading
import tty
from collections.abc import Callable, Iterator

import pytest

from p3dx_driver.emulator.arcos_robot import ArcosEmulator, EmulatorConfig
from p3dx_driver.emulator.server import PtyServer, TcpServer
from p3dx_driver.transport.lockstep import LockstepLink


def wait_until(predicate: Callable[[], bool], timeout: float = 2.0) -> bool:
    """Poll a condition that another thread makes true (real-time servers only); False if it never does."""
    import time

    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


@pytest.fixture
def lockstep() -> Callable[..., LockstepLink]:
    """Factory: a lockstep link to a fresh emulator built from EmulatorConfig keyword arguments."""
    def make(**config: object) -> LockstepLink:
        return LockstepLink(ArcosEmulator(EmulatorConfig(**config)))  # type: ignore[arg-type]
    return make


@pytest.fixture(params=["pty", "tcp"])
def served(request: pytest.FixtureRequest) -> Iterator[tuple[str, PtyServer | TcpServer]]:
    """An emulator served in real time on a pty or TCP loopback: (url, server)."""
    emulator = ArcosEmulator(EmulatorConfig())
    server: PtyServer | TcpServer
    if request.param == "pty":
        server = PtyServer(emulator)
        url = server.port
    else:
        server = TcpServer(emulator, port=0)
        url = server.url
    server.start()
    yield url, server
    server.stop()


class ScriptedDevice:
    """A device on a pty that answers each write with ``respond(bytes_received)``: for ports that are not robots."""

    def __init__(self, respond: Callable[[bytes], bytes]) -> None:
        self._master, self._slave = pty.openpty()
        tty.setraw(self._slave)
        self.path = os.ttyname(self._slave)
        self._respond = respond
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        import select

        while not self._stop.is_set():
            r, _, _ = select.select([self._master], [], [], 0.05)
            if r:
                try:
                    data = os.read(self._master, 4096)
                    reply = self._respond(data)
                    if reply:
                        os.write(self._master, reply)
                except OSError:
                    return

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        for fd in (self._master, self._slave):
            os.close(fd)


@pytest.fixture
def scripted_device() -> Iterator[Callable[[Callable[[bytes], bytes]], ScriptedDevice]]:
    devices: list[ScriptedDevice] = []

    def make(respond: Callable[[bytes], bytes]) -> ScriptedDevice:
        devices.append(ScriptedDevice(respond))
        return devices[-1]

    yield make
    for d in devices:
        d.close()
