"""An emulated SICK LMS200 / LMS291 at telegram level: bytes in, bytes out, its mirror and its line speed.

It powers up at 9600 baud in "values on request", answers the commands a driver sends (status, the baud
switch, the variant, the installation mode with its password, the configuration, stream on and off, one
scan, reset) and, streaming, sends each new scan as soon as the line is free: a 181-value telegram is
372 bytes, 97 ms at 38400 baud, so it streams at about 10 Hz there and 2.6 Hz at 9600, however fast the
mirror turns (75 Hz). Each value is measured at its own instant of the mirror's turn
(:func:`~p3dx_driver.lasers.lms2xx.protocol.beam_geometry`); a 0.5 deg scan is interlaced from two turns.

A baud switch is acknowledged at the old rate and takes effect once the acknowledgement is on the line.
``honour_baud_switch=False`` emulates a scanner that acknowledges and stays where it is (the client must
notice and come back); an LMS200 (RS-232) refuses 500000 baud, which only the RS-422 LMS291 can run.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from p3dx_driver.emulator.rplidar_device import RangeSampler, RangeSource
from p3dx_driver.errors import ConfigError
from p3dx_driver.lasers.lms2xx import protocol as lms

#: What the scanner prints after a reset (the power-on telegram 0x90), and how long a reset takes here.
POWER_ON_TEXT = b"LMS200;30106;V02.10 "
RESET_S = 0.05
#: How long after its acknowledgement has left the scanner changes its rate (s); the host waits longer.
BAUD_CHANGE_S = 0.001
#: The value sent for "no echo" in the 32 m mode: the top of the range, an error code.
NO_ECHO_MM = lms.DISTANCE_MASK_32M


@dataclass(frozen=True)
class Lms2xxConfig:
    """One emulated LMS2xx.

    :ivar model: "LMS200" (RS-232, up to 38400 baud) or "LMS291" (RS-422, also 500000).
    :ivar range_max_m: the farthest return (m); beyond it the value is the no-echo code.
    """

    model: str = "LMS200"
    range_max_m: float = 32.0
    noise_std_m: float = 0.0
    dropout_prob: float = 0.0
    seed: int = 0
    honour_baud_switch: bool = True

    def __post_init__(self) -> None:
        if self.model not in ("LMS200", "LMS291"):
            raise ConfigError(f"unknown SICK model {self.model!r}; known: LMS200, LMS291")


class Lms2xxDevice:
    """One emulated LMS2xx scanner (a :class:`~p3dx_driver.emulator.device.ByteDevice`)."""

    def __init__(self, range_source: RangeSource, config: Lms2xxConfig = Lms2xxConfig(), *, now: float = 0.0) -> None:
        self.config = config
        self.sampler = RangeSampler(range_source, noise_std_m=config.noise_std_m, dropout_prob=config.dropout_prob,
                                    rng=np.random.default_rng(config.seed))
        self._decoder = lms.TelegramDecoder(replies=False)
        self._out = bytearray()
        self._t = float(now)
        self._turn0 = float(now)
        self.commands_received = 0
        self.scans_sent = 0
        self._power_on()

    def _power_on(self) -> None:
        self.baud = lms.POWER_ON_BAUD
        self._pending_baud: tuple[int, float] | None = None  # (rate, when)
        self._banner_at: float | None = None
        self.streaming = False
        self.installation = False
        self.variant = (180, 1.0)
        self.units_mm = True
        self._line_free = self._t
        self._next_send = math.inf
        #: Replies on their way: (when the last byte is on the line, the bytes).
        self._replies: deque[tuple[float, bytes]] = deque()
        self._decoder.reset()

    # ------------------------------------------------------------------ fault controls (tests)
    def power_cycle(self) -> None:
        """Power lost and back: 9600 baud, values on request, nothing streaming."""
        self._out.clear()
        self._power_on()

    # ------------------------------------------------------------------ ByteDevice
    @property
    def now(self) -> float:
        return self._t

    def receive(self, data: bytes, now: float) -> None:
        self.advance(now)
        for telegram in self._decoder.feed(data):
            self.commands_received += 1
            self._handle(telegram)

    def take_output(self) -> bytes:
        out = bytes(self._out)
        self._out.clear()
        return out

    def next_event_time(self) -> float:
        events = [self._next_send]
        if self._replies:
            events.append(self._replies[0][0])
        if self._pending_baud is not None:
            events.append(self._pending_baud[1])
        if self._banner_at is not None:
            events.append(self._banner_at)
        return min(events)

    def advance(self, now: float) -> None:
        while True:
            t = self.next_event_time()
            if t > now + 1e-12:
                break
            self._t = max(self._t, t)
            if self._replies and self._replies[0][0] <= t:
                self._out += self._replies.popleft()[1]
            elif self._pending_baud is not None and self._pending_baud[1] <= t:
                self.baud, self._pending_baud = self._pending_baud[0], None
            elif self._banner_at is not None and self._banner_at <= t:
                self._banner_at = None
                self._send(lms.REPLY_POWER_ON, POWER_ON_TEXT)
            else:
                self._stream_scan()
        self._t = max(self._t, now)

    def rebase_time(self, t: float) -> None:
        shift = t - self._t
        self._t = t
        self._turn0 += shift
        self._line_free += shift
        self._next_send += shift
        if self._pending_baud is not None:
            self._pending_baud = (self._pending_baud[0], self._pending_baud[1] + shift)
        if self._banner_at is not None:
            self._banner_at += shift
        self._replies = deque((t + shift, b) for t, b in self._replies)

    # ------------------------------------------------------------------ commands
    def _send(self, code: int, data: bytes = b"", status: int = 0) -> None:
        """A reply, delivered once its last byte is on the line (a status reply takes 167 ms at 9600)."""
        telegram = lms.encode_reply(code, data, status)
        self._line_free = max(self._line_free, self._t) + lms.telegram_seconds(len(telegram), self.baud)
        self._replies.append((self._line_free, telegram))

    def _handle(self, t: lms.Telegram) -> None:
        code, data = t.code, t.data
        if code == lms.SET_MODE and data:
            self._set_mode(data[0], data[1:])
        elif code == lms.SET_VARIANT and len(data) >= 4:
            angle, res = int.from_bytes(data[0:2], "little"), int.from_bytes(data[2:4], "little")
            ok = (angle, res) in ((180, 100), (180, 50), (100, 100), (100, 50), (100, 25))
            if ok:
                self.variant = (angle, res / 100.0)
            self._send(lms.REPLY_VARIANT, bytes((1 if ok else 0,)) + data[0:4])
        elif code == lms.WRITE_CONFIG and len(data) >= 7:
            if not self.installation:
                self._send(lms.REPLY_BAD_COMMAND)
                return
            self.units_mm = data[6] == lms.UNITS_MM
            self._send(lms.REPLY_CONFIG, b"\x01" + data)
        elif code == lms.REQUEST_VALUES:
            self._send(lms.REPLY_VALUES, self._values(self._last_turn_done()))
        elif code == lms.REQUEST_STATUS:
            self._send(lms.REPLY_STATUS, POWER_ON_TEXT[:7] + bytes(145))
        elif code == lms.RESET:
            self._send(lms.REPLY_RESET)
            self._power_on()
            self._banner_at = self._t + RESET_S
        else:
            self._send(lms.REPLY_BAD_COMMAND)

    def _set_mode(self, mode: int, rest: bytes) -> None:
        if mode == lms.MODE_INSTALLATION:
            ok = rest[:8] == lms.PASSWORD
            self.installation = ok
            self._send(lms.REPLY_MODE, bytes((0 if ok else 1,)))
            return
        rates = {code: baud for baud, code in lms.BAUD_CODES.items()}
        if mode in rates:
            rate = rates[mode]
            if rate == 500000 and self.config.model == "LMS200":
                self._send(lms.REPLY_MODE, b"\x02")  # refused: RS-232 does not run at 500 kbaud
                return
            self._send(lms.REPLY_MODE, b"\x00")
            if self.config.honour_baud_switch:
                self._pending_baud = (rate, self._line_free + BAUD_CHANGE_S)  # once the acknowledgement is out
            return
        if mode == lms.MODE_STREAM:
            self._send(lms.REPLY_MODE, b"\x00")
            self.installation = False
            self.streaming = True
            self._next_send = self._emission_after(self._line_free)
        elif mode == lms.MODE_ON_REQUEST:
            self._send(lms.REPLY_MODE, b"\x00")
            self.installation = False
            self.streaming = False
            self._next_send = math.inf
        else:
            self._send(lms.REPLY_MODE, b"\x02")

    # ------------------------------------------------------------------ scans
    @property
    def _period(self) -> float:
        return 1.0 / lms.MIRROR_HZ

    def _turns_per_scan(self) -> int:
        return round(1.0 / self.variant[1])

    def _scan_span(self) -> float:
        """From a scan's first value to its last (s)."""
        return max(lms.beam_geometry(*self.variant)[1])

    def _scan_end(self, k: int) -> float:
        return self._turn0 + k * self._turns_per_scan() * self._period + self._scan_span()

    def _last_turn_done(self) -> int:
        span = self._turns_per_scan() * self._period
        return max(0, math.floor((self._t - self._turn0 - self._scan_span()) / span))

    def _telegram_bytes(self) -> int:
        return lms.telegram_length(2 + 2 * len(lms.beam_geometry(*self.variant)[0]))

    def _emission_after(self, t: float) -> float:
        """When the next streamed telegram is wholly on the line: the first scan done at or after ``t``,
        plus the time its bytes take."""
        span = self._turns_per_scan() * self._period
        k = max(0, math.ceil((t - self._turn0 - self._scan_span()) / span - 1e-9))
        return self._scan_end(k) + lms.telegram_seconds(self._telegram_bytes(), self.baud)

    def _stream_scan(self) -> None:
        tx = lms.telegram_seconds(self._telegram_bytes(), self.baud)
        span = self._turns_per_scan() * self._period
        k = round((self._t - tx - self._turn0 - self._scan_span()) / span)
        self._out += lms.encode_reply(lms.REPLY_VALUES, self._values(k))
        self.scans_sent += 1
        self._line_free = self._t
        self._next_send = self._emission_after(self._t)

    def _values(self, k: int) -> bytes:
        bearings, times = lms.beam_geometry(*self.variant)
        t0 = self._turn0 + k * self._turns_per_scan() * self._period
        r = self.sampler.measure(t0 + np.asarray(times), np.radians(np.asarray(bearings)), 0.0, self.config.range_max_m)
        scale = 1000.0 if self.units_mm else 100.0
        values = np.where(np.isfinite(r), np.minimum(np.round(r * scale), lms.FIRST_ERROR_CODE_32M - 1), NO_ECHO_MM)
        return lms.encode_values([int(v) for v in values], units_mm=self.units_mm)
