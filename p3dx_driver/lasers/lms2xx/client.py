"""The SICK LMS200 / LMS291 client: find the scanner's baud rate, switch it up, configure it, stream.

Over any :class:`~p3dx_driver.transport.link.Link` (an RS-232 or RS-422 adapter such as ``/dev/ttyUSB1``,
an emulated scanner on a pty or in lockstep). Wire decoding is :mod:`p3dx_driver.lasers.lms2xx.protocol`.

* :meth:`connect` finds the rate the scanner talks at. It powers up at 9600 baud, but a scanner that a
  crashed client left at 38400 is still there. At each rate in turn, the current one first, the client
  stops any stream and asks for the status. A scanner that answers at no rate is named as such.
* :meth:`start` does ARIA's set-up, in its order:
  - the baud switch (acknowledged at the old rate, then both change; if the scanner no longer answers at
    the new rate, the client goes back to the old one, which it then streams at, and counts a fallback);
  - the variant (180 deg at 1 or 0.5 deg);
  - the installation mode with its password, and the configuration (mm, the 32 m range mode);
  - continuous output.
  A recovery after a power cycle runs the same steps, so a scanner that came back at 9600 is found again.
* A telegram with a bad CRC is dropped and counted (:attr:`Lms2xxClient.corrupt_telegrams`); the decoder
  resynchronises on the next STX.
* Stamp: a streamed telegram arrives once its last byte is on the line, so the scan began the line time
  and the scan's own span earlier. Each value carries its own measurement time (``beam_times``).
"""

from __future__ import annotations

import logging
import math

import numpy as np

from p3dx_driver.errors import LaserError, LinkError, PacketError
from p3dx_driver.lasers.client_base import STALL_TIMEOUT_S, STARTUP_GRACE_S, LaserClient
from p3dx_driver.lasers.lms2xx import protocol as lms
from p3dx_driver.lasers.scan import Scan
from p3dx_driver.transport.link import Link

log = logging.getLogger(__name__)

#: Seconds to wait for a reply to one command (gearbox: at most 60 ms; a mode switch can take longer).
REPLY_TIMEOUT_S = 0.5
#: Rates tried, in this order after the current one, when looking for the scanner.
PROBE_BAUDS = (9600, 38400, 19200, 500000)
#: After the scanner acknowledges a baud switch, wait this long before the host changes (ARIA: 20 ms).
BAUD_SETTLE_S = 0.02
#: The nearest valid return (m): values of 0 are no measurement.
RANGE_MIN_M = 0.01


class Lms2xxClient(LaserClient):
    """An LMS200 or LMS291 on a link.

    :param baud: the rate to stream at (38400; 500000 on an LMS291 over RS-422; 9600 or 19200 also work).
    :param resolution_deg: 1 (181 values) or 0.5 (361 values, two interlaced turns of the mirror).
    """

    kind = "SICK LMS2xx"

    def __init__(self, link: Link, *, baud: int = 38400, resolution_deg: float = 1.0,
                 stall_timeout_s: float = STALL_TIMEOUT_S, auto_recover: bool = True,
                 startup_grace_s: float = STARTUP_GRACE_S) -> None:
        super().__init__(link, stall_timeout_s=max(stall_timeout_s, 0.5), auto_recover=auto_recover,
                         startup_grace_s=startup_grace_s)
        lms.switch_baud(baud)  # refuses a rate the scanner has no code for
        lms.set_variant(180, resolution_deg)
        self.baud, self.resolution_deg = baud, resolution_deg
        self.corrupt_telegrams = 0
        self.baud_fallbacks = 0
        self._decoder = lms.TelegramDecoder()
        self._awaiting: int | None = None
        self._reply: lms.Telegram | None = None
        bearings, times = lms.beam_geometry(180, resolution_deg)
        self._angles = np.radians(np.asarray(bearings))
        self._beam_times = np.asarray(times)

    # ------------------------------------------------------------------ identification
    def _identify(self) -> None:
        self._find_baud()

    def _find_baud(self) -> None:
        """Put the host at the rate the scanner answers at. :raises LaserError: none answers."""
        current = self.link.baudrate
        for rate in (current, *[b for b in PROBE_BAUDS if b != current]):
            self._set_host_baud(rate)
            self.link.write(lms.set_mode(lms.MODE_ON_REQUEST))  # a stream left running would drown replies
            self._flush(max_s=0.2)
            if self._command(lms.request_status(), lms.REPLY_STATUS) is not None:
                self.identity = f"SICK LMS2xx (answers at {rate} baud)"
                log.info("SICK LMS2xx on %s answers at %d baud", self.url, rate)
                return
        self._set_host_baud(current)
        raise LaserError(f"no SICK LMS2xx answers on {self.url} at any of 9600, 19200, 38400 or 500000 baud "
                         "(no power, unplugged, or not an LMS2xx?)")

    def _set_host_baud(self, rate: int) -> None:
        try:
            self.link.set_baudrate(rate)
        except LinkError as exc:
            raise LaserError(f"{self.url} cannot run at {rate} baud: {exc}") from None
        self._decoder.reset()

    # ------------------------------------------------------------------ streaming
    def _start_stream(self, timeout: float) -> None:
        self._find_baud()
        self._switch_baud()
        steps = ((lms.set_variant(180, self.resolution_deg), lms.REPLY_VARIANT, "the 180 deg variant"),
                 (lms.installation_mode(), lms.REPLY_MODE, "the installation mode"),
                 (lms.write_config(), lms.REPLY_CONFIG, "the configuration (mm, 32 m)"),
                 (lms.set_mode(lms.MODE_STREAM), lms.REPLY_MODE, "continuous output"))
        for request, reply, what in steps:
            got = self._command(request, reply)
            if got is None:
                raise LaserError(f"the SICK LMS2xx on {self.url} did not acknowledge {what}")
            if not got.data or got.data[0] != (1 if reply in (lms.REPLY_VARIANT, lms.REPLY_CONFIG) else 0):
                raise LaserError(f"the SICK LMS2xx on {self.url} refused {what} (reply {got.data[:1].hex()})")

    def _switch_baud(self) -> None:
        """To :attr:`baud`, or back to where it was when the scanner does not follow."""
        old = self.link.baudrate
        if old == self.baud:
            return
        ack = self._command(lms.switch_baud(self.baud), lms.REPLY_MODE)
        if ack is not None and ack.data[:1] == b"\x00":
            self._read_until(lambda: False, BAUD_SETTLE_S)  # the scanner changes once its reply is out
            self._set_host_baud(self.baud)
            if self._command(lms.request_status(), lms.REPLY_STATUS) is not None:
                return
            self._set_host_baud(old)
            if self._command(lms.request_status(), lms.REPLY_STATUS) is None:
                raise LaserError(f"the SICK LMS2xx on {self.url} answers neither at {self.baud} nor at {old} "
                                 "baud after a baud switch")
        self.baud_fallbacks += 1
        log.warning("SICK LMS2xx on %s did not switch to %d baud; streaming at %d", self.url, self.baud, old)

    def _stop_stream(self) -> None:
        self.link.write(lms.set_mode(lms.MODE_ON_REQUEST))
        self._flush(max_s=0.1)

    def _feed(self, data: bytes, now: float) -> None:
        before = self._decoder.corrupt
        telegrams = self._decoder.feed(data)
        self.corrupt_telegrams += self._decoder.corrupt - before
        for t in telegrams:
            if self._awaiting is not None and t.code == self._awaiting:
                self._reply = t
                continue
            if t.code != lms.REPLY_VALUES or not self.streaming:
                continue
            try:
                values = lms.parse_values(t.data)
            except PacketError as exc:  # well framed, but malformed
                self.corrupt_telegrams += 1
                log.debug("dropped an LMS telegram: %s", exc)
                continue
            if len(values.values) != len(self._angles) or values.partial:
                continue  # a scan of another variant, or a partial scan: not ours
            self._data_seen(now)
            self._deliver(self._scan(values, now, lms.telegram_length(len(t.data))))

    def _scan(self, values: lms.MeasuredValues, now: float, n_bytes: int) -> Scan:
        mm = values.distances_mm()
        ranges = np.array([math.inf if d is None else d / 1000.0 for d in mm])
        span = float(self._beam_times.max())
        stamp = now - lms.telegram_seconds(n_bytes, self.link.baudrate) - span
        return Scan(stamp=stamp, angles=self._angles, ranges=ranges, range_min=RANGE_MIN_M,
                    range_max=(lms.FIRST_ERROR_CODE_32M - 1) / 1000.0, scan_time=span,
                    beam_times=self._beam_times)

    # ------------------------------------------------------------------ commands
    def _command(self, request: bytes, reply_code: int, timeout: float = REPLY_TIMEOUT_S) -> lms.Telegram | None:
        """Send one request and wait for the telegram with ``reply_code`` (None on timeout)."""
        return self._send_and_wait(request, reply_code, timeout)
