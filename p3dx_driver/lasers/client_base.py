"""What the RPLIDAR and Hokuyo clients share: life cycle, the read loop, stall detection and recovery.

A client sees only a :class:`~p3dx_driver.transport.link.Link` and that link's clock, so the same code
drives a scanner on ``/dev/ttyUSB1``, an emulated one on a pty, and one in lockstep on a fake clock. It is
single-threaded, like :class:`~p3dx_driver.robot.P3dxRobot`: bytes are read only inside
:meth:`LaserClient.read_scan` (and the setup calls), never on a background thread.

Life cycle::

    laser = RplidarClient(link)        # or HokuyoClient, or open_laser("rplidar:/dev/ttyUSB1")
    laser.connect()                    # identify the scanner (LaserError in one line if it is not one)
    laser.start()                      # motor on, streaming
    scan = laser.read_scan(timeout=1)  # one full revolution, stamped with the link clock
    laser.stop(); laser.close()        # or use ``with``

A scanner that goes quiet (unplugged, hung, motor stalled) is noticed after :attr:`stall_timeout_s` of
silence (the first data after a start or a recovery gets :attr:`startup_grace_s`, for the motor to spin up): :meth:`read_scan` raises :class:`ScannerStalled`. The next :meth:`read_scan` call tries to
:meth:`recover` (reopen the link, restart streaming); while the scanner is still gone, each attempt
fails within about :attr:`stall_timeout_s` with another :class:`ScannerStalled`, so a control loop hears
back promptly every time and can keep the robot stopped meanwhile.
"""

from __future__ import annotations

import logging
import math
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable
from types import TracebackType

from p3dx_driver.clock import Clock
from p3dx_driver.errors import LaserError, LinkError, ScannerStalled
from p3dx_driver.lasers.scan import Scan
from p3dx_driver.transport.link import Link

log = logging.getLogger(__name__)

#: No valid scan data for this long while streaming means the scanner has stopped (well inside 0.5 s,
#: and more than two revolutions of the slowest supported rate, 10 Hz Hokuyo / 5.5 Hz RPLIDAR bursts).
STALL_TIMEOUT_S = 0.3
#: Grace for the first data after start()/recover(): a spinning-up motor (RPLIDAR: until rotation is
#: stable; rplidar_ros allows 2 s for the first grab) sends nothing yet.
STARTUP_GRACE_S = 2.0
#: Complete scans kept for a slow reader; older ones are dropped (and counted) so a reader gets fresh data.
MAX_PENDING_SCANS = 4
#: How long the link must be quiet before a flush counts as done, and the longest a flush may take.
FLUSH_QUIET_S = 0.05
FLUSH_MAX_S = 0.5


class LaserClient(ABC):
    """Base of the scanner clients: one link, one clock, one stream of :class:`Scan` objects."""

    #: Human name of the scanner family, used in messages ("RPLIDAR", "Hokuyo").
    kind: str = "laser"

    def __init__(self, link: Link, *, stall_timeout_s: float = STALL_TIMEOUT_S, auto_recover: bool = True,
                 startup_grace_s: float = STARTUP_GRACE_S) -> None:
        self.link = link
        self.clock: Clock = link.clock
        self.stall_timeout_s = stall_timeout_s
        self.startup_grace_s = startup_grace_s
        self._awaiting_first = False  # no data yet since start()/recover(): the startup grace applies
        self.auto_recover = auto_recover
        self.connected = False
        #: The scanner's identity in one line, once :meth:`connect` has asked (model, firmware, serial).
        self.identity = ""
        #: True between :meth:`start` and :meth:`stop` (stays True while stalled: we still want data).
        self.streaming = False
        #: True after a stall until a :meth:`recover` succeeds.
        self.lost = False
        self.scans_received = 0
        self.scans_dropped = 0
        self.stalls = 0
        self.recoveries = 0
        self._pending: deque[Scan] = deque(maxlen=MAX_PENDING_SCANS)
        self._last_data = -math.inf
        self._closed = False

    # ------------------------------------------------------------------ public API
    @property
    def url(self) -> str:
        return self.link.url

    def connect(self) -> None:
        """Identify the scanner. :raises LaserError: (one line) it does not answer as the named scanner."""
        self._require_open()
        self.connected = False
        self._identify()
        self.connected = True

    def start(self) -> None:
        """Motor on and streaming. :raises LaserError: the scanner did not start streaming."""
        self._require_open()
        if not self.connected:
            self.connect()
        self._pending.clear()
        self._start_stream(timeout=1.0)
        self.streaming = True
        self.lost = False
        self._last_data = self.clock.now()
        self._awaiting_first = True

    def read_scan(self, timeout: float = 1.0) -> Scan:
        """The next complete scan, oldest first.

        :raises ScannerStalled: no valid data for :attr:`stall_timeout_s`, or a recovery attempt failed.
        :raises LaserError: data flows but no complete scan was assembled within ``timeout``.
        """
        self._ensure_streaming()
        deadline = self.clock.now() + timeout
        while not self._pending:
            now = self.clock.now()
            silent = now - self._last_data
            limit = self.startup_grace_s if self._awaiting_first else self.stall_timeout_s
            if silent >= limit:
                self._mark_lost()
                what = "sent no data since it was started" if self._awaiting_first else "stopped streaming"
                raise ScannerStalled(f"{self.kind} on {self.url} {what}: no data for {silent:.2f} s")
            if now >= deadline:
                raise LaserError(f"no complete scan from {self.kind} on {self.url} within {timeout:.2f} s")
            wait = min(deadline, self._last_data + limit) - now
            try:
                data = self._receive(max(0.0, wait) + 1e-6)
            except LinkError as exc:
                self._mark_lost()
                raise ScannerStalled(f"{self.kind} on {self.url} is gone: {exc}") from None
            if data:
                self._feed(data, self.clock.now())
        self.scans_received += 1
        return self._pending.popleft()

    def poll(self) -> Scan | None:
        """The newest complete scan received so far, without waiting; None if no new one.

        For a control loop driven by another clock (the SIP stream): older pending scans are dropped as
        stale (counted in :attr:`scans_dropped`). Stall detection and recovery work as in :meth:`read_scan`.

        :raises ScannerStalled: no valid data for :attr:`stall_timeout_s`, or a recovery attempt failed.
        """
        self._ensure_streaming()
        try:
            data = self._receive(0.0)
        except LinkError as exc:
            self._mark_lost()
            raise ScannerStalled(f"{self.kind} on {self.url} is gone: {exc}") from None
        now = self.clock.now()
        if data:
            self._feed(data, now)
        if not self._pending:
            limit = self.startup_grace_s if self._awaiting_first else self.stall_timeout_s
            if now - self._last_data >= limit:
                self._mark_lost()
                raise ScannerStalled(f"{self.kind} on {self.url} stopped streaming: no data for {now - self._last_data:.2f} s")
            return None
        while len(self._pending) > 1:
            self._pending.popleft()
            self.scans_dropped += 1
        self.scans_received += 1
        return self._pending.popleft()

    def _ensure_streaming(self) -> None:
        """Refuse when not started; recover first (or refuse) when the stream was lost."""
        self._require_open()
        if not self.streaming:
            raise LaserError(f"{self.kind} on {self.url} is not streaming; call start() first")
        if self.lost:
            if not self.auto_recover:
                raise ScannerStalled(f"{self.kind} on {self.url} stopped streaming; call recover()")
            self.recover()

    def _read_until(self, done: Callable[[], bool], timeout: float) -> bool:
        """Read and feed bytes until ``done()`` or ``timeout`` s pass; returns ``done()``."""
        deadline = self.clock.now() + timeout
        while not done():
            left = deadline - self.clock.now()
            if left <= 0:
                return False
            data = self._receive(left)
            if data:
                self._feed(data, self.clock.now())
        return True

    def recover(self) -> None:
        """Reopen the link and restart streaming (after a stall). :raises ScannerStalled: not back yet."""
        self._require_open()
        try:
            self._reopen()
        except LinkError as exc:
            raise ScannerStalled(f"{self.kind} on {self.url} is still gone: {exc}") from None
        self._pending.clear()
        try:
            self._start_stream(timeout=self.stall_timeout_s)
        except LinkError as exc:
            raise ScannerStalled(f"{self.kind} on {self.url} is still gone: {exc}") from None
        except LaserError as exc:
            raise ScannerStalled(f"{self.kind} on {self.url} is not streaming again yet: {exc}") from None
        self.lost = False
        self.recoveries += 1
        self._last_data = self.clock.now()
        self._awaiting_first = True
        log.info("%s on %s streams again (recovery #%d)", self.kind, self.url, self.recoveries)

    def stop(self) -> None:
        """Stop streaming and the motor/laser. Safe on a dead link (logs instead of raising)."""
        if self._closed:
            return
        self.streaming = False
        self.lost = False
        try:
            self._stop_stream()
        except LinkError as exc:
            log.warning("could not stop %s on %s: %s", self.kind, self.url, exc)

    def close(self) -> None:
        """Stop (if streaming) and release the link. Idempotent."""
        if self._closed:
            return
        if self.streaming:
            self.stop()
        self._closed = True
        self.connected = False
        self._release()

    def __enter__(self) -> LaserClient:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    # ------------------------------------------------------------------ for subclasses
    @abstractmethod
    def _identify(self) -> None:
        """Flush, ask who is there, check the answer. :raises LaserError: with one clear line."""

    @abstractmethod
    def _start_stream(self, timeout: float) -> None:
        """Flush, reset the assembly, start the motor and the stream; return once it is acknowledged."""

    @abstractmethod
    def _stop_stream(self) -> None:
        """Stop the stream and the motor/laser."""

    @abstractmethod
    def _feed(self, data: bytes, now: float) -> None:
        """Decode bytes that arrived at ``now``; call :meth:`_data_seen` on valid data and
        :meth:`_deliver` for each complete scan."""

    def _send_and_wait(self, request: bytes, awaiting: object, timeout: float):  # type: ignore[no-untyped-def]
        """Write ``request`` and read until :meth:`_feed` has stored the reply it recognises as
        ``awaiting`` in ``self._reply``; that reply, or None on timeout."""
        self._awaiting, self._reply = awaiting, None
        try:
            self.link.write(request)
            self._read_until(lambda: self._reply is not None, timeout)
            return self._reply
        finally:
            self._awaiting = None

    def _receive(self, timeout: float) -> bytes:
        """Bytes from the scanner within ``timeout`` s (returning early once any arrive). A client whose
        scans come inside another device's packets (the simulator's laser on the robot link) reads that
        device here and delivers its scans itself, returning no bytes."""
        return self.link.read(timeout)

    def _reopen(self) -> None:
        """Reopen the scanner's port for a recovery (:class:`LinkError` while it is still gone)."""
        self.link.reopen()

    def _release(self) -> None:
        """Let the port go at :meth:`close`."""
        self.link.close()

    def _data_seen(self, now: float) -> None:
        self._last_data = now
        self._awaiting_first = False

    def _deliver(self, scan: Scan) -> None:
        if len(self._pending) == self._pending.maxlen:
            self.scans_dropped += 1
        self._pending.append(scan)

    def _flush(self, quiet_s: float = FLUSH_QUIET_S, max_s: float = FLUSH_MAX_S) -> int:
        """Read and discard until the link has been quiet for ``quiet_s`` (at most ``max_s``); bytes dropped."""
        limit = self.clock.now() + max_s
        dropped = 0
        while self.clock.now() < limit:
            data = self._receive(min(quiet_s, max(0.0, limit - self.clock.now())))
            if not data:
                break
            dropped += len(data)
        return dropped

    def _mark_lost(self) -> None:
        if not self.lost:
            self.stalls += 1
            log.warning("%s on %s stopped streaming", self.kind, self.url)
        self.lost = True

    def _require_open(self) -> None:
        if self._closed:
            raise LaserError(f"the {self.kind} client for {self.url} is closed")


def set_dtr(link: Link, value: bool) -> bool:
    """Drive the link's DTR line where it has one (an RPLIDAR A1's motor enable); False where it has none
    (lockstep links, TCP, a pty)."""
    setter = getattr(link, "set_dtr", None)
    return bool(setter(value)) if callable(setter) else False
