"""An emulated Hokuyo SCIP 2.0 scanner (URG-04LX, UTM-30LX) at protocol level: a :class:`ByteDevice`.

No I/O, no clock: the lockstep link or the pty server drives it. Commands are decoded and replies
encoded with :mod:`p3dx_driver.lasers.hokuyo.protocol`, so device and driver share one codec.

What it answers (fact sheet section 2): ``SCIP2.0``; ``VV``/``PP``/``II`` info blocks; ``BM`` (laser on,
``02`` if already on); ``QT`` (laser off, ends MD/MS); ``RS`` (QT + sensor timer reset); ``MD``/``MS``
continuous scanning (ack ``00``, then per scan an echo with the remaining count, ``99``, a timestamp and
64-character blocks; interval and count honoured; MD/MS switch the laser on); ``GD``/``GS`` one scan (the
next complete one; ``10`` while the laser is off); parameter errors with the spec's status codes; ``0E``
for anything else. A tag (``;xyz``) is echoed.

Timing: the mirror turns at SCAN rpm from power-up; a scan covers steps AMIN..AMAX of one turn and its
message leaves when step AMAX has been measured (step k at turn start + k/ARES of a turn). A stream
starts with the first turn that begins after the MD command. The sensor clock (ms, 24 bit) starts at
power-up and at RS.

Truth comes from ``range_source(t, angles)`` (see :mod:`p3dx_driver.emulator.rplidar_device`), each step
at the time the mirror passes it, with Gaussian noise and dropouts. A missing return is sent as the
model's error code below DMIN: UTM-30LX ``1`` ("no object in range"), URG-04LX ``0`` ("possibly 22 m");
a target nearer than DMIN as ``2`` (UTM, "too near") or ``1`` (URG, low intensity). Over USB the bit
rate is moot; ``baud`` only has to match the host's setting in lockstep or on a pty.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from p3dx_driver.emulator.rplidar_device import RangeSampler, RangeSource
from p3dx_driver.errors import ConfigError, PacketError
from p3dx_driver.lasers.hokuyo import protocol as scip

#: The emulated models, by a short name.
MODELS: dict[str, scip.SensorParams] = {"URG-04LX": scip.URG_04LX, "UTM-30LX": scip.UTM_30LX}

_VERSION = {
    "URG-04LX": {"VEND": "Hokuyo Automatic Co.,Ltd.", "PROD": "SOKUIKI Sensor URG-04LX",
                 "FIRM": "3.4.03(17/Dec./2007)", "PROT": "SCIP 2.0", "SERI": "H0614967"},
    "UTM-30LX": {"VEND": "Hokuyo Automatic Co.,Ltd.", "PROD": "SOKUIKI Sensor TOP-URG UTM-30LX",
                 "FIRM": "1.19.01(16/Nov./2009)", "PROT": "SCIP 2.0", "SERI": "H0905123"},
}
#: (no return, nearer than DMIN) error codes per family.
_CODES = {"URG-04LX": (0, 1), "UTM-30LX": (1, 2)}


@dataclass(frozen=True)
class HokuyoConfig:
    """Everything that distinguishes one emulated Hokuyo from another.

    :ivar model: a key of :data:`MODELS`.
    :ivar scan_rate_hz: None = the model's (10 Hz URG-04LX, 40 Hz UTM-30LX); PP's SCAN reports it.
    """

    model: str = "URG-04LX"
    scan_rate_hz: float | None = None
    noise_std_m: float = 0.0
    dropout_prob: float = 0.0
    seed: int = 0
    baud: int = 115200

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ConfigError(f"unknown Hokuyo model {self.model!r}; known: {sorted(MODELS)}")
        if self.scan_rate_hz is not None and not 1.0 <= self.scan_rate_hz <= 50.0:
            raise ConfigError(f"Hokuyo scan rate {self.scan_rate_hz} Hz outside 1..50")

    @property
    def params(self) -> scip.SensorParams:
        p = MODELS[self.model]
        return p if self.scan_rate_hz is None else replace(p, scan_rpm=round(self.scan_rate_hz * 60))


@dataclass
class _Stream:
    """A running MD/MS request (or a pending GD/GS, with ``single``)."""

    command: scip.Command
    request: scip.ScanRequest
    next_turn: int
    remaining: int  # scans still to send; 0 = unlimited (MD/MS count 00)
    single: bool = False


class HokuyoDevice:
    """One emulated SCIP 2.0 scanner."""

    def __init__(self, range_source: RangeSource, config: HokuyoConfig = HokuyoConfig(), *,
                 now: float = 0.0) -> None:
        self.config = config
        self.params = config.params
        self.baud = config.baud
        self.sampler = RangeSampler(range_source, noise_std_m=config.noise_std_m, dropout_prob=config.dropout_prob,
                                    rng=np.random.default_rng(config.seed))
        self._no_return, self._too_near = _CODES[config.model]
        self._decoder = scip.CommandDecoder()
        self._out = bytearray()
        self._t = float(now)
        self._turn0 = float(now)  # the mirror's phase: turn k starts at _turn0 + k * period
        self._timer0 = float(now)  # the sensor clock's zero
        self.laser_on = False
        self._streams: list[_Stream] = []
        self._stalled = False
        self.commands_received = 0
        self.scans_sent = 0

    # ------------------------------------------------------------------ status
    @property
    def now(self) -> float:
        return self._t

    @property
    def period(self) -> float:
        return self.params.scan_time

    @property
    def streaming(self) -> bool:
        return any(not s.single for s in self._streams)

    # ------------------------------------------------------------------ fault controls (tests)
    def stop_streaming(self) -> None:
        """The scanner hangs: nothing out, commands ignored, until :meth:`resume_streaming`."""
        self._stalled = True

    def resume_streaming(self) -> None:
        """Undo :meth:`stop_streaming`; a running MD stream goes on with the current turn."""
        self._stalled = False

    def power_cycle(self) -> None:
        """Power lost and back: laser off, no stream, sensor clock restarts."""
        self.laser_on = False
        self._streams.clear()
        self._decoder = scip.CommandDecoder()
        self._out.clear()
        self._timer0 = self._t

    # ------------------------------------------------------------------ ByteDevice
    def receive(self, data: bytes, now: float) -> None:
        self.advance(now)
        if self._stalled:
            return
        for command in self._decoder.feed(data):
            self.commands_received += 1
            self._handle(command)

    def take_output(self) -> bytes:
        out = bytes(self._out)
        self._out.clear()
        return out

    def next_event_time(self) -> float:
        return min((self._turn_done(s.next_turn) for s in self._streams), default=math.inf)

    def advance(self, now: float) -> None:
        while self._streams:
            stream = min(self._streams, key=lambda s: s.next_turn)
            done = self._turn_done(stream.next_turn)
            if done > now + 1e-12:
                break
            self._t = max(self._t, done)
            self._scan(stream, stream.next_turn)
        self._t = max(self._t, now)

    def rebase_time(self, t: float) -> None:
        shift = t - self._t
        self._t = t
        self._turn0 += shift
        self._timer0 += shift

    # ------------------------------------------------------------------ timing
    def _turn_start(self, k: int) -> float:
        return self._turn0 + k * self.period

    def _turn_done(self, k: int) -> float:
        return self._turn_start(k) + (self.params.amax + 1) / self.params.ares * self.period

    def _first_turn_after(self, t: float) -> int:
        return max(0, math.ceil((t - self._turn0) / self.period - 1e-9))

    # ------------------------------------------------------------------ commands
    def _handle(self, c: scip.Command) -> None:
        echo = c.encode()[:-1]
        name = c.name
        if name == "VV":
            self._out += scip.info_reply(echo, _VERSION[self.config.model])
        elif name == "PP":
            self._out += scip.info_reply(echo, self.params.pp_fields())
        elif name == "II":
            self._out += scip.info_reply(echo, self._status_fields())
        elif name == "BM":
            self._status(echo, "02" if self.laser_on else "00")
            self.laser_on = True
        elif name == "QT":
            self._quit()
            self._status(echo, "00")
        elif name == "RS":
            self._quit()
            self._timer0 = self._t
            self._status(echo, "00")
        elif name.startswith("SCIP"):
            self._status(echo, "0E" if name == "SCIP2.0" else "0D")  # already in SCIP 2.0
        elif name in ("MD", "MS", "GD", "GS"):
            self._scan_command(c, echo)
        else:
            self._status(echo, "0E")

    def _status(self, echo: bytes, status: str) -> None:
        self._out += scip.Reply(echo, status).encode()

    def _quit(self) -> None:
        self.laser_on = False
        self._streams.clear()

    def _status_fields(self) -> dict[str, str]:
        p = self.params
        return {
            "MODL": p.model,
            "LASR": "ON" if self.laser_on else "OFF",
            "SCSP": f"Initial({p.scan_rpm}[rpm])",
            "MESM": "Measuring by Normal Mode" if self.streaming else "Idle",
            "SBPS": f"{self.baud}[bps]",
            "TIME": f"{self._timestamp_ms():06X}",
            "STAT": "Stable 000 no error.",
        }

    def _scan_command(self, c: scip.Command, echo: bytes) -> None:
        p = c.params
        single = c.name in ("GD", "GS")
        fields = (("01", 0, 4), ("02", 4, 8), ("03", 8, 10), ("06", 10, 11), ("07", 11, 13))[: 3 if single else 5]
        if len(p) != fields[-1][2]:
            self._status(echo, "0C")  # too few (or too many) parameter characters
            return
        bad = next((code for code, lo, hi in fields if not p[lo:hi].isdigit()), None)
        if bad is not None:
            self._status(echo, bad)
            return
        try:
            req = scip.ScanRequest.from_command(c)
        except PacketError:
            self._status(echo, "0C")
            return
        prm = self.params
        if req.start < prm.amin or req.start > prm.amax:
            self._status(echo, "01")
        elif req.end > prm.amax:
            self._status(echo, "04")
        elif req.end < req.start:
            self._status(echo, "05")
        elif req.cluster > 99:
            self._status(echo, "03")
        elif single and not self.laser_on:
            self._status(echo, "10")
        else:
            turn = self._first_turn_after(self._t)
            if single:
                self._streams.append(_Stream(c, req, turn, 1, single=True))
                return
            self._status(echo, "00")  # the ack; data messages follow
            self.laser_on = True
            self._streams = [s for s in self._streams if s.single]  # a new MD replaces a running one
            self._streams.append(_Stream(c, req, turn, req.count))

    # ------------------------------------------------------------------ scans
    def _timestamp_ms(self) -> int:
        return int(math.floor((self._t - self._timer0) * 1000.0)) & 0xFFFFFF

    def _scan(self, stream: _Stream, turn: int) -> None:
        """Send the scan of ``turn`` for ``stream`` (if its interval selects it) and schedule the next."""
        req = stream.request
        stream.next_turn = turn + 1 + (0 if stream.single else req.interval)
        if self._stalled or not self.laser_on:
            if stream.single or not self.laser_on:
                self._streams.remove(stream)
            return
        prm = self.params
        steps = req.start + np.arange(req.n_values) * max(req.cluster, 1)
        t_step = self._turn_start(turn) + steps / prm.ares * self.period  # the mirror reaches each step in turn
        r = self.sampler.measure(t_step, prm.step_angle(steps), 0.0, prm.dmax_mm / 1000.0)
        mm = np.where(np.isfinite(r), np.round(r * 1000.0), self._no_return).astype(np.int64)
        mm = np.where(np.isfinite(r) & (mm < prm.dmin_mm), self._too_near, mm)
        if req.width == 2:
            mm = np.where(mm > 4095, self._no_return, mm)
        if stream.single:
            status, echo = "00", stream.command.encode()[:-1]
            self._streams.remove(stream)
        else:
            status = "99"
            left = 0
            if stream.remaining:
                stream.remaining -= 1
                left = stream.remaining
            params = stream.command.params[:11] + f"{left:02d}"
            echo = scip.Command(stream.command.name, params, stream.command.tag).encode()[:-1]
            if stream.request.count and left == 0:
                self._streams.remove(stream)
        self._out += scip.scan_reply(req, echo, status, self._timestamp_ms(), mm)
        self.scans_sent += 1
