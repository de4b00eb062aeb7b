"""Serve an :class:`ArcosEmulator` in real time on a pseudo-terminal or a TCP port.

The same emulator object as in lockstep; only the clock (real) and the byte pipe (a pty master or a
socket) differ. On a pty the host's UART rate is visible through termios, so a host talking at the wrong
baud gets nothing through, as on a cable. A TCP client that disconnects ends its session as CLOSE would.
"""

from __future__ import annotations

import os
import pty
import select
import socket
import termios
import threading
import tty
from pathlib import Path

from p3dx_driver.clock import RealClock
from p3dx_driver.emulator.arcos_robot import ArcosEmulator, SyncState
from p3dx_driver.emulator.device import ByteDevice
from p3dx_driver.errors import LinkError

#: Longest the serving loop blocks before looking at its stop flag and the SIP timer.
_POLL_S = 0.02

_SPEEDS = {getattr(termios, f"B{b}"): b for b in (9600, 19200, 38400, 57600, 115200) if hasattr(termios, f"B{b}")}


class _Server:
    """The serving loop shared by the pty and TCP servers."""

    def __init__(self, emulator: ByteDevice, lock: threading.Lock | None = None) -> None:
        self.emulator = emulator
        self.clock = RealClock()
        #: Hold this while reading the emulator's state from another thread. Servers of devices that share
        #: state (a robot and its scanner in one site) must share one lock.
        self.lock = lock or threading.Lock()
        self._stop = threading.Event()
        self._paused = threading.Event()
        self._thread: threading.Thread | None = None
        with self.lock:
            emulator.rebase_time(self.clock.now())

    def start(self) -> None:
        """Serve on a background thread (tests); :meth:`serve_forever` serves on the caller's."""
        self._thread = threading.Thread(target=self.serve_forever, name=type(self).__name__, daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        self._close()

    def pause(self, paused: bool = True) -> None:
        """Simulate a pulled cable: while paused, no byte passes in either direction."""
        if paused:
            self._paused.set()
        else:
            self._paused.clear()

    def serve_forever(self) -> None:
        raise NotImplementedError

    def _close(self) -> None:
        raise NotImplementedError

    def _host_baud(self) -> int | None:
        """The host's line rate now, or None where there is none (TCP)."""
        return None

    def _exchange(self, fd: int) -> bool:
        """One turn of the loop on ``fd``; False when the far end has gone.

        The host's rate is read after the wait, with the bytes: a host that switched rate while the loop
        waited (an LMS2xx client, 20 ms after the scanner's acknowledgement) is judged at its new rate."""
        with self.lock:
            nxt = self.emulator.next_event_time()
        wait = min(_POLL_S, max(0.0, nxt - self.clock.now()))
        readable, _, _ = select.select([fd], [], [], wait)
        data = b""
        if readable:
            try:
                data = os.read(fd, 4096)
            except OSError:
                return False
            if not data:
                return False
        now = self.clock.now()
        host_baud = self._host_baud()
        line_ok = not self._paused.is_set() and (host_baud is None or host_baud == self.emulator.baud)
        with self.lock:
            if data and line_ok:
                self.emulator.receive(data, now)
            self.emulator.advance(now)
            out = self.emulator.take_output()
        if out and line_ok:
            try:
                os.write(fd, out)
            except OSError:
                return False
        return True


class PtyServer(_Server):
    """An emulated device (robot or laser) on a pseudo-terminal; the host opens :attr:`path` as a serial port."""

    def __init__(self, emulator: ByteDevice, link: str | Path | None = None, *,
                 lock: threading.Lock | None = None) -> None:
        super().__init__(emulator, lock)
        self._master, self._slave = pty.openpty()
        tty.setraw(self._slave)
        self.path = os.ttyname(self._slave)
        self.link = Path(link) if link else None
        if self.link is not None:
            try:
                if self.link.is_symlink() or self.link.exists():
                    self.link.unlink()
                self.link.symlink_to(self.path)
            except OSError as exc:
                self._close()
                raise LinkError(f"cannot create the link {self.link}: {exc}") from None

    @property
    def port(self) -> str:
        """What a host should open: the symlink if there is one, else the pty itself."""
        return str(self.link) if self.link is not None else self.path

    def _host_baud(self) -> int | None:
        try:
            return _SPEEDS.get(termios.tcgetattr(self._master)[4])
        except termios.error:
            return None

    def serve_forever(self) -> None:
        while not self._stop.is_set():
            # We hold the slave open ourselves, so a host closing it never makes the master fail.
            if not self._exchange(self._master):
                break

    def _close(self) -> None:
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass
        self._master = self._slave = -1
        if self.link is not None and self.link.is_symlink():
            self.link.unlink()


class TcpServer(_Server):
    """The emulated robot on TCP (8101 is the simulator convention); one client at a time."""

    def __init__(self, emulator: ArcosEmulator, port: int = 8101, host: str = "127.0.0.1", *,
                 lock: threading.Lock | None = None) -> None:
        super().__init__(emulator, lock)
        try:
            self._listener = socket.create_server((host, port))
        except OSError as exc:  # in use, not an address of this machine, no permission
            raise LinkError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from None
        self._listener.settimeout(_POLL_S * 5)
        self.host, self.port = self._listener.getsockname()[:2]
        self.url = f"tcp://{self.host}:{self.port}"
        self._client: socket.socket | None = None

    def serve_forever(self) -> None:
        while not self._stop.is_set():
            try:
                client, _ = self._listener.accept()
            except (TimeoutError, socket.timeout):
                with self.lock:
                    self.emulator.advance(self.clock.now())
                continue
            except OSError:
                break
            self._client = client
            with client:
                while not self._stop.is_set() and self._exchange(client.fileno()):
                    pass
            self._client = None
            with self.lock:  # a vanished TCP client ends its session, as CLOSE would
                if self.emulator.state is not SyncState.WAIT0:
                    self.emulator.receive(b"", self.clock.now())
                    self.emulator.end_session()

    def _close(self) -> None:
        try:
            self._listener.close()
        except OSError:
            pass
