"""An emulated Slamtec RPLIDAR (A1/A2/A3/S1) at protocol level: a :class:`ByteDevice`, no I/O, no clock.

It decodes requests and encodes answers with :mod:`p3dx_driver.lasers.rplidar.protocol`, so the device
and the driver share one codec. What it answers:

* GET_INFO, GET_HEALTH, GET_SAMPLERATE, GET_ACC_BOARD_FLAG (PWM support on A2/A3);
* SCAN / FORCE_SCAN: standard 5-byte nodes, ``samples_per_rev`` per revolution at ``scan_rate_hz``,
  spread evenly over time, the first node of each revolution with the start flag;
* EXPRESS_SCAN (legacy mode only): 84-byte capsules of 32 samples, the first capsule of a session
  with its start bit set;
* STOP (back to idle); RESET (idle, motor commands forgotten, a short boot banner ~2 ms later: the
  real A-series prints one, the exact text is not reproduced);
* SET_MOTOR_PWM (A2/A3) and MOTOR_SPEED_CTRL (S1). A real A1 motor follows the adapter's DTR line,
  which a pty cannot carry, so here "scanning requested" means "motor on" unless a PWM/rpm command
  set the motor to 0 (then the stream is silent, as a stopped motor gives no samples).

Any other request (GET_INFO while streaming, for example) ends a running scan first, as the firmware
does. In the protection-stop state (health ERROR) SCAN requests are ignored until RESET.

Bytes leave in bursts every ``chunk_s`` (a USB-serial adapter's latency timer), so a lockstep run needs
about 100 reads per second of fake time rather than one per sample. The configured sample rate must fit
the UART (5 bytes per standard sample, 84 per 32 express samples, 10 bits per byte): a real A1 at
115200 cannot stream 360 standard samples at 10 Hz, and neither will this one.

Which samples a burst carries is fixed when the burst leaves; their ranges are measured later, in one
batch, when the host takes the bytes (or once a batch spans ``measure_s``), because a ray cast of a few
beams costs nearly as much as one of hundreds. Each sample is measured at its own time (sample ``j`` of
a stream at ``start + j / sample rate``), so batching changes no byte the host can see for a given truth.

Truth comes from ``range_source(t, angles)`` (laser frame, REP-103 CCW radians in [-pi, pi) -> metres,
+inf for no return; ``t`` is each beam's measurement time, an array like ``angles``, or one time for
all). The emulated scanner adds Gaussian noise, drops returns with ``dropout_prob`` (sent as the
protocol's no-return code, distance 0), and sends 0 for anything outside [range_min, range_max] or
beyond what the wire can carry (16.38 m). The helpers shared with the Hokuyo device live here too.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from p3dx_driver.errors import ConfigError
from p3dx_driver.lasers.rplidar import protocol as rp

#: Truth for an emulated scanner: (time s, one per beam or one for all; beam angles in the laser frame,
#: REP-103 rad) -> metres, +inf = nothing.
RangeSource = Callable[[float | np.ndarray, np.ndarray], np.ndarray]

#: Seconds after RESET before the device answers again (and prints its banner).
RESET_S = 0.002
#: Boot text after RESET (real A-series firmware prints something similar; the exact text is unverified).
BOOT_BANNER = b"RP LIDAR System.\r\nFirmware Ver 1.29 - rc4, HW Ver 5\r\nModel: 18\r\n"
#: Quality reported for a valid standard sample.
NODE_QUALITY = 47


def circular_room(radius_m: float = 3.0) -> RangeSource:
    """A laser at the centre of a round room: every beam sees the wall at ``radius_m``."""

    def ranges(t: float, angles: np.ndarray) -> np.ndarray:
        return np.full(np.shape(angles), float(radius_m))

    return ranges


class RangeSampler:
    """Truth -> what a scanner measures: Gaussian noise, random dropouts and range limits (seeded).

    :meth:`measure` returns metres with ``+inf`` wherever the scanner gets no return; each device turns
    that into its own wire code. Noise and dropouts come from two streams split off ``rng``, so the k-th
    sample's noise is the same however the samples are batched into calls.
    """

    def __init__(self, source: RangeSource, *, noise_std_m: float = 0.0, dropout_prob: float = 0.0,
                 rng: np.random.Generator | None = None) -> None:
        if noise_std_m < 0 or not 0.0 <= dropout_prob <= 1.0:
            raise ConfigError(f"bad laser noise settings: noise_std_m={noise_std_m}, dropout_prob={dropout_prob}")
        self.source = source
        self.noise_std_m = noise_std_m
        self.dropout_prob = dropout_prob
        self._noise_rng, self._dropout_rng = (rng if rng is not None else np.random.default_rng(0)).spawn(2)

    def measure(self, t: float | np.ndarray, angles: np.ndarray, range_min: float, range_max: float) -> np.ndarray:
        """Measured metres for beams at ``angles`` taken at time(s) ``t`` (one per beam, or one for all)."""
        truth = np.asarray(self.source(t, angles), dtype=np.float64)
        if truth.shape != np.shape(angles):
            raise ConfigError(f"range_source returned shape {truth.shape} for {np.shape(angles)} angles")
        r = truth.copy()
        if self.noise_std_m > 0:
            r = r + self._noise_rng.normal(0.0, self.noise_std_m, r.shape)
        ok = np.isfinite(r) & (r >= range_min) & (r <= range_max)
        if self.dropout_prob > 0:
            ok &= self._dropout_rng.random(r.shape) >= self.dropout_prob
        return np.where(ok, r, np.inf)


@dataclass(frozen=True)
class _Identity:
    model: int
    firmware: tuple[int, int]
    hardware: int
    pwm_board: bool


#: Identity per series. Hardware versions follow the SDK's native-baud rule (A-series: >= 6 -> 256000).
IDENTITIES: dict[str, _Identity] = {
    "A1": _Identity(0x18, (1, 29), 5, False),
    "A2": _Identity(0x28, (1, 29), 5, True),
    "A3": _Identity(0x31, (1, 29), 6, True),
    "S1": _Identity(0x61, (1, 29), 18, False),
}


@dataclass(frozen=True)
class RplidarConfig:
    """Everything that distinguishes one emulated RPLIDAR from another.

    :ivar model: a key of :data:`p3dx_driver.lasers.rplidar.protocol.MODELS` (A1, A2, A3, S1).
    :ivar samples_per_rev: standard-mode samples per revolution (2 kS/s at 10 Hz, as an A1/A2 streams).
    :ivar express_samples_per_rev: express-mode samples per revolution (4 kS/s at 10 Hz).
    :ivar baud: UART rate; None = the model's (115200 for A1/A2, 256000 for A3/S1).
    :ivar chunk_s: bytes leave in bursts this often.
    :ivar measure_s: the longest stretch of samples measured in one batch (one ray cast) when the host
        does not take the bytes sooner, so that a batch stays within the robot's recent pose history
        (:meth:`p3dx_driver.emulator.arcos_robot.ArcosEmulator.pose_track`) when the device runs ahead.
    """

    model: str = "A1"
    scan_rate_hz: float = 10.0
    samples_per_rev: int = 200
    express_samples_per_rev: int = 400
    noise_std_m: float = 0.0
    dropout_prob: float = 0.0
    seed: int = 0
    baud: int | None = None
    chunk_s: float = 0.01
    measure_s: float = 0.1
    serial: bytes = b"P3DX-EMU-RPLIDAR"
    health_status: int = rp.HealthStatus.OK
    health_error: int = 0

    def __post_init__(self) -> None:
        if self.model not in rp.MODELS or self.model not in IDENTITIES:
            raise ConfigError(f"unknown RPLIDAR model {self.model!r}; known: {sorted(IDENTITIES)}")
        if not 0.5 <= self.scan_rate_hz <= 20.0:
            raise ConfigError(f"RPLIDAR scan rate {self.scan_rate_hz} Hz outside 0.5..20")
        if self.samples_per_rev < 8 or self.express_samples_per_rev < 32:
            raise ConfigError("an emulated RPLIDAR needs >= 8 standard and >= 32 express samples per revolution")
        if len(self.serial) != 16:
            raise ConfigError("an RPLIDAR serial number is 16 bytes")
        if not 0 < self.chunk_s <= 0.05:
            raise ConfigError(f"chunk_s {self.chunk_s} outside (0, 0.05] s")
        if not 0 < self.measure_s <= 1.0:
            raise ConfigError(f"measure_s {self.measure_s} outside (0, 1] s")
        line = self.uart_baud / 10.0  # bytes/s, 8N1
        std = self.scan_rate_hz * self.samples_per_rev * rp.NODE_LEN
        exp = self.scan_rate_hz * self.express_samples_per_rev * rp.CAPSULE_LEN / 32.0
        for name, need in (("standard", std), ("express", exp)):
            if need > line:
                raise ConfigError(f"{name} scan needs {need:.0f} B/s, more than {self.uart_baud} baud carries "
                                  f"({line:.0f} B/s): lower the samples per revolution or the scan rate")

    @property
    def uart_baud(self) -> int:
        return self.baud if self.baud is not None else rp.MODELS[self.model].baudrate

    @property
    def limits(self) -> rp.ModelLimits:
        return rp.MODELS[self.model]


class RplidarDevice:
    """One emulated RPLIDAR: bytes in with their arrival time, time passing, bytes out."""

    def __init__(self, range_source: RangeSource, config: RplidarConfig = RplidarConfig(), *,
                 now: float = 0.0) -> None:
        self.config = config
        self.identity = IDENTITIES[config.model]
        self.baud = config.uart_baud
        self.sampler = RangeSampler(range_source, noise_std_m=config.noise_std_m, dropout_prob=config.dropout_prob,
                                    rng=np.random.default_rng(config.seed))
        self.health = rp.DeviceHealth(config.health_status, config.health_error)
        self._decoder = rp.RequestDecoder()
        self._out = bytearray()
        self._t = float(now)
        #: None (idle), "scan" (standard nodes) or "express" (capsules).
        self.mode: str | None = None
        #: Last SET_MOTOR_PWM value (A2/A3), None if never sent since power-up/RESET.
        self.motor_pwm: int | None = None
        #: Last MOTOR_SPEED_CTRL value (S1), None if never sent since power-up/RESET.
        self.motor_rpm: int | None = None
        self._stream_t0 = 0.0
        self._next_sample = 0  # index (since the stream began) of the next sample to send
        self._next_chunk = math.inf
        #: Sent but not yet measured: (first, end) sample index ranges (standard) or capsule index ranges
        #: (express) of the current mode, in order; :meth:`_measure_pending` turns them into bytes.
        self._pending: list[tuple[int, int]] = []
        self._boot_at: float | None = None
        self._stalled = False
        self.requests_received = 0
        self.requests_ignored = 0
        self.revolutions_sent = 0

    # ------------------------------------------------------------------ status
    @property
    def now(self) -> float:
        return self._t

    @property
    def scanning(self) -> bool:
        return self.mode is not None

    @property
    def stream_start(self) -> float:
        """When the running scan began (its revolutions start then, every 1/scan_rate_hz); nan when idle."""
        return self._stream_t0 if self.mode is not None else math.nan

    @property
    def motor_running(self) -> bool:
        """Whether the motor spins: by the PWM/rpm command if one was sent, else while scanning (DTR)."""
        cmd = self.motor_pwm if self.identity.pwm_board else self.motor_rpm if self.config.model == "S1" else None
        if cmd is not None:
            return cmd > 0
        return self.scanning

    @property
    def samples_per_s(self) -> float:
        return self.config.scan_rate_hz * self._samples_per_rev

    @property
    def _samples_per_rev(self) -> int:
        return self.config.express_samples_per_rev if self.mode == "express" else self.config.samples_per_rev

    # ------------------------------------------------------------------ fault controls (tests)
    def stop_streaming(self) -> None:
        """The scanner hangs: it sends nothing and ignores requests until :meth:`resume_streaming`.
        The head keeps turning meanwhile, so samples of that time are simply lost."""
        self._stalled = True

    def resume_streaming(self) -> None:
        """Undo :meth:`stop_streaming`: a scan that was running goes on from the current time."""
        self._stalled = False

    def power_cycle(self) -> None:
        """Power lost and back (a replugged USB cable): idle, motor commands forgotten, nothing pending."""
        self._pending.clear()
        self._idle()
        self.motor_pwm = self.motor_rpm = None
        self._boot_at = None
        self._decoder = rp.RequestDecoder()
        self._out.clear()

    def set_health(self, status: int, error_code: int = 0) -> None:
        """Enter a health state (ERROR = protection stop: SCAN ignored until RESET)."""
        self.health = rp.DeviceHealth(status, error_code)
        if status == rp.HealthStatus.ERROR:
            self._idle()

    # ------------------------------------------------------------------ ByteDevice
    def receive(self, data: bytes, now: float) -> None:
        self.advance(now)
        self._measure_pending()  # answers queue behind the samples already sent
        if self._stalled:
            return
        for request in self._decoder.feed(data):
            self.requests_received += 1
            self._handle(request)

    def take_output(self) -> bytes:
        self._measure_pending()
        out = bytes(self._out)
        self._out.clear()
        return out

    def next_event_time(self) -> float:
        t = self._next_chunk if self.mode is not None else math.inf
        if self._boot_at is not None:
            t = min(t, self._boot_at)
        return t

    def advance(self, now: float) -> None:
        while True:
            t = self.next_event_time()
            if t > now + 1e-12:
                break
            self._t = max(self._t, t)
            if self._boot_at is not None and self._boot_at <= t:
                self._boot_at = None
                if not self._stalled:
                    self._out += BOOT_BANNER
            if self.mode is not None and self._next_chunk <= t:
                self._emit_chunk(self._next_chunk)
                self._next_chunk += self.config.chunk_s
        self._t = max(self._t, now)

    def rebase_time(self, t: float) -> None:
        self._measure_pending()  # on the old time base, where those samples were taken
        shift = t - self._t
        self._t = t
        self._stream_t0 += shift
        if self.mode is not None:
            self._next_chunk += shift
        if self._boot_at is not None:
            self._boot_at += shift

    # ------------------------------------------------------------------ requests
    def _handle(self, req: rp.Request) -> None:
        c = req.command
        if self._boot_at is not None:  # still rebooting
            self.requests_ignored += 1
            return
        if c == rp.Command.SET_MOTOR_PWM:
            if self.identity.pwm_board and len(req.payload) == 2:
                self.motor_pwm = min(struct.unpack("<H", req.payload)[0], rp.MAX_MOTOR_PWM)
            else:
                self.requests_ignored += 1
            return
        if c == rp.Command.MOTOR_SPEED_CTRL:
            if self.config.model == "S1" and len(req.payload) == 2:
                self.motor_rpm = struct.unpack("<H", req.payload)[0]
            else:
                self.requests_ignored += 1
            return
        self._idle()  # every other request ends a running scan
        if c == rp.Command.STOP:
            return
        if c == rp.Command.RESET:
            self.motor_pwm = self.motor_rpm = None
            # a fault raised at run time (set_health) clears; a configured one (a broken unit) stays
            self.health = rp.DeviceHealth(self.config.health_status, self.config.health_error)
            self._boot_at = self._t + RESET_S
            return
        if c == rp.Command.GET_INFO:
            ident = self.identity
            info = rp.DeviceInfo(ident.model, ident.firmware[0], ident.firmware[1], ident.hardware, self.config.serial)
            self._answer(c, info.encode())
        elif c == rp.Command.GET_HEALTH:
            self._answer(c, self.health.encode())
        elif c == rp.Command.GET_SAMPLERATE:
            cfg = self.config
            rate = rp.SampleRate(round(1e6 / (cfg.scan_rate_hz * cfg.samples_per_rev)),
                                 round(1e6 / (cfg.scan_rate_hz * cfg.express_samples_per_rev)))
            self._answer(c, rate.encode())
        elif c == rp.Command.GET_ACC_BOARD_FLAG:
            self._answer(c, struct.pack("<I", 1 if self.identity.pwm_board else 0))
        elif c in (rp.Command.SCAN, rp.Command.FORCE_SCAN):
            self._begin_stream("scan", c)
        elif c == rp.Command.EXPRESS_SCAN:
            if req.payload[:1] not in (b"", b"\x00"):  # only the legacy express mode is emulated
                self.requests_ignored += 1
                return
            self._begin_stream("express", c)
        else:
            self.requests_ignored += 1

    def _answer(self, command: int, payload: bytes) -> None:
        self._out += rp.DESCRIPTORS[command].encode() + payload

    def _begin_stream(self, mode: str, command: int) -> None:
        if self.health.status == rp.HealthStatus.ERROR:
            self.requests_ignored += 1  # protection stop: scanning refused until RESET
            return
        self._out += rp.DESCRIPTORS[command].encode()
        self.mode = mode
        self._stream_t0 = self._t
        self._next_sample = 0
        self._next_chunk = self._t + self.config.chunk_s

    def _idle(self) -> None:
        self._measure_pending()  # the pending samples belong to the mode being left
        self.mode = None
        self._next_chunk = math.inf

    # ------------------------------------------------------------------ the stream
    def _emit_chunk(self, tc: float) -> None:
        """Send every sample (standard) or complete capsule (express) measured by ``tc``."""
        sps = self.samples_per_s
        measured = int(math.floor((tc - self._stream_t0) * sps + 1e-9)) + 1  # samples 0..measured-1 done
        if self.mode == "express":
            measured -= measured % 32  # whole capsules only
        first, self._next_sample = self._next_sample, max(self._next_sample, measured)
        if self._next_sample <= first or self._stalled or not self.motor_running:
            return  # nothing new, or lost: a hung scanner or a stopped motor sends nothing
        end, n = self._next_sample, self._samples_per_rev
        self._pending.append((first, end) if self.mode == "scan" else (first // 32, end // 32))
        self.revolutions_sent += -(-end // n) - -(-first // n)  # sample indices in [first, end) that start one
        oldest = self._pending[0][0] * (1 if self.mode == "scan" else 32)
        if tc - (self._stream_t0 + oldest / sps) >= self.config.measure_s - 1e-9:
            self._measure_pending()

    def _measure_pending(self) -> None:
        """Measure the samples already sent, in one batch, and append their bytes."""
        if not self._pending:
            return
        idx = np.concatenate([np.arange(a, b, dtype=np.int64) for a, b in self._pending])
        self._pending.clear()
        self._out += self._nodes(idx) if self.mode == "scan" else self._capsules(idx)

    def _angle_q6(self, j: np.ndarray, n: int) -> np.ndarray:
        """Raw (clockwise) angle of sample index ``j``, degrees x 64, in [0, 360 x 64)."""
        return np.round((j % n) * (360.0 * 64.0 / n)).astype(np.int64) % (360 * 64)

    def _measure_mm(self, t: np.ndarray, raw_deg: np.ndarray, limit_mm: int) -> np.ndarray:
        """Millimetres the scanner reports at raw angles measured at times ``t`` (0 = no return)."""
        lim = self.config.limits
        theta = np.mod(math.pi - np.radians(raw_deg), 2 * math.pi) - math.pi  # REP-103, in [-pi, pi)
        r = self.sampler.measure(t, theta, lim.range_min, lim.range_max)
        mm = np.where(np.isfinite(r), np.round(r * 1000.0), 0.0)
        return np.where(mm < limit_mm, mm, 0.0)

    def _sample_time(self, j: np.ndarray) -> np.ndarray:
        """When sample ``j`` (index since the stream began) is measured."""
        return self._stream_t0 + j / self.samples_per_s

    def _nodes(self, j: np.ndarray) -> bytes:
        """Standard nodes for sample indices ``j``."""
        n = self.config.samples_per_rev
        a = self._angle_q6(j, n)
        mm = self._measure_mm(self._sample_time(j), a / 64.0, 1 << 14)
        start = (j % n) == 0
        return rp.encode_nodes(start, np.where(mm > 0, NODE_QUALITY, 0), a, (mm * 4).astype(np.int64))

    def _capsules(self, caps: np.ndarray) -> bytes:
        """Express capsules for capsule indices ``caps``."""
        n = self.config.express_samples_per_rev
        starts = self._angle_q6(caps * 32, n)
        following = self._angle_q6((caps + 1) * 32, n)
        i = np.arange(32)
        # The angles a client decodes (SDK rule: start + i * delta / 32, offsets 0), so truth is exact.
        a0 = starts / 64.0
        delta = (following / 64.0 - a0) % 360.0
        raw = (a0[:, None] + i[None, :] * delta[:, None] / 32.0) % 360.0
        mm = self._measure_mm(self._sample_time(caps[:, None] * 32 + i[None, :]), raw, 1 << 14).astype(np.int64)
        zeros = np.zeros(32, dtype=np.int64)
        return b"".join(rp.Capsule(int(s), int(c) == 0, mm[k] << 2, zeros).encode()
                        for k, (s, c) in enumerate(zip(starts, caps)))
