"""The RPLIDAR client: identify, start the motor and the scan, assemble revolutions, stop, recover.

Over any :class:`~p3dx_driver.transport.link.Link`: a real scanner via
``open_link("/dev/ttyUSB1", baud=115200)``, the emulated one on a pty or in lockstep. Wire decoding is
:mod:`p3dx_driver.lasers.rplidar.protocol`; this module adds the session and the revolution assembly.

* :meth:`connect` sends STOP (a scanner left streaming by a dead client), flushes, then GET_INFO and
  GET_HEALTH (and GET_SAMPLERATE, optional, for stamping). A port that is silent or answers with
  something else gives one :class:`LaserError` line within about 3 s. Health ERROR (protection stop) is
  cured once with RESET, as the SDK suggests; if it stays, :class:`LaserError`.
* :meth:`start`: motor on -- DTR de-asserted where the link has the line (A1, and A2/A3 without the PWM
  board), SET_MOTOR_PWM on A2/A3 that report the accessory board, MOTOR_SPEED_CTRL on S1 -- then SCAN
  (standard nodes) or EXPRESS_SCAN (capsules, ``express=True``).
* A revolution is complete when the next one begins (start flag on a standard node; the raw angle
  falling back by more than half a turn in express mode). A lost capsule costs its 32 samples, never
  the angles of its neighbours: the last capsule step is used across the gap. Its stamp is the link-clock time of its first sample: arrival time of the read that
  brought it, minus the samples that followed it in that read times the sample period.
* :meth:`stop`: STOP, then motor off (PWM/rpm 0, DTR asserted).
"""

from __future__ import annotations

import logging
import math
from dataclasses import replace

import numpy as np

from p3dx_driver.errors import LaserError
from p3dx_driver.lasers.client_base import STALL_TIMEOUT_S, STARTUP_GRACE_S, LaserClient, set_dtr
from p3dx_driver.lasers.rplidar import protocol as rp
from p3dx_driver.transport.link import Link

log = logging.getLogger(__name__)

#: Seconds to wait for each identification answer, and how many tries (3 s in all with the flush).
QUERY_TIMEOUT_S = 1.0
QUERY_TRIES = 2
#: Optional queries (sample rate, accessory board) get this long.
OPTIONAL_QUERY_S = 0.2
#: After RESET the core reboots and prints a banner (SDK waits similarly).
RESET_WAIT_S = 0.5


class RplidarClient(LaserClient):
    """A Slamtec RPLIDAR (A1/A2/A3/S1) on a link.

    :param model: series the user named ("A1", "A2", "A3", "S1"); None accepts any RPLIDAR.
    :param express: use EXPRESS_SCAN (capsules, twice the sample rate) instead of SCAN.
    :param scan_rate_hz: nominal revolution rate: the S1 motor rpm command and the first scan_time.
    :param motor_pwm: SET_MOTOR_PWM value for A2/A3 with the accessory board (660 = SDK default).
    """

    kind = "RPLIDAR"

    def __init__(self, link: Link, *, model: str | None = None, express: bool = False, scan_rate_hz: float = 10.0,
                 motor_pwm: int = rp.DEFAULT_MOTOR_PWM, stall_timeout_s: float = STALL_TIMEOUT_S,
                 auto_recover: bool = True, startup_grace_s: float = STARTUP_GRACE_S) -> None:
        super().__init__(link, stall_timeout_s=stall_timeout_s, auto_recover=auto_recover,
                         startup_grace_s=startup_grace_s)
        if model is not None and model.upper() not in rp.MODELS:
            raise LaserError(f"unknown RPLIDAR model {model!r}; known: {', '.join(rp.MODELS)}")
        self.model = model.upper() if model else None
        self.express = express
        self.scan_rate_hz = scan_rate_hz
        self.motor_pwm = motor_pwm
        self.info: rp.DeviceInfo | None = None
        self.health: rp.DeviceHealth | None = None
        self.sample_rate: rp.SampleRate | None = None
        self.limits: rp.ModelLimits = rp.MODELS[self.model or "A1"]
        self.pwm_board = False
        self._decoder = rp.ResponseDecoder()
        self._descriptor: rp.Descriptor | None = None
        self._received = 0  # bytes received during the current query
        self._pending_answer: type | None = None  # the answer class _query waits for
        self._answer: object | None = None
        self._reset_assembly()

    # ------------------------------------------------------------------ identification
    @property
    def series(self) -> str:
        """The connected scanner's series ("A1" ...), or "" before connect()."""
        return self.info.model_name[:2] if self.info else ""

    def _identify(self) -> None:
        self._stop_and_flush()
        info = None
        for _ in range(QUERY_TRIES):
            info = self._query(rp.Request(rp.Command.GET_INFO), rp.DeviceInfo, QUERY_TIMEOUT_S)
            if info is not None:
                break
        if info is None:
            raise LaserError(self._no_answer("GET_INFO"))
        self.info = info
        if self.model is not None and self.series != self.model:
            raise LaserError(f"{self.url} is an RPLIDAR {info.model_name}, not the {self.model} that was named")
        limits = info.limits
        if limits is None:
            log.warning("RPLIDAR %s on %s is not in the model table; using A1 limits", info.model_name, self.url)
        self.limits = limits or rp.MODELS["A1"]
        health = self._query(rp.Request(rp.Command.GET_HEALTH), rp.DeviceHealth, QUERY_TIMEOUT_S)
        if health is None:
            raise LaserError(self._no_answer("GET_HEALTH"))
        if health.status == rp.HealthStatus.ERROR:
            log.warning("RPLIDAR on %s in protection stop (error 0x%04X); resetting", self.url, health.error_code)
            self._write(rp.Request(rp.Command.RESET))
            self._flush(quiet_s=0.1, max_s=RESET_WAIT_S)  # the reboot banner
            health = self._query(rp.Request(rp.Command.GET_HEALTH), rp.DeviceHealth, QUERY_TIMEOUT_S)
            if health is None or health.status == rp.HealthStatus.ERROR:
                code = f"0x{health.error_code:04X}" if health else "unknown"
                raise LaserError(f"RPLIDAR on {self.url} reports health ERROR (code {code}) even after RESET")
        elif health.status == rp.HealthStatus.WARNING:
            log.warning("RPLIDAR on %s reports health WARNING (code 0x%04X)", self.url, health.error_code)
        self.health = health
        self.sample_rate = self._query(rp.Request(rp.Command.GET_SAMPLERATE), rp.SampleRate, OPTIONAL_QUERY_S)
        fw = f"{info.firmware_major}.{info.firmware_minor:02d}"
        self.identity = f"RPLIDAR {info.model_name} (firmware {fw}, hardware {info.hardware})"
        log.info("%s on %s", self.identity, self.url)

    def _no_answer(self, what: str) -> str:
        if self._received:
            return (f"{self.url} answers, but not as an RPLIDAR ({self._received} bytes that are no RPLIDAR "
                    f"answer to {what}: wrong device or baud rate?)")
        return f"no answer from {self.url} to RPLIDAR {what} (unplugged, wrong port, or not an RPLIDAR?)"

    # ------------------------------------------------------------------ streaming
    def _start_stream(self, timeout: float) -> None:
        self._stop_and_flush(max_s=min(0.1, timeout / 3))
        self._motor(True)
        if self.express:
            request, answer = rp.express_scan_request(), rp.AnswerType.MEASUREMENT_CAPSULED
        else:
            request, answer = rp.Request(rp.Command.SCAN), rp.AnswerType.MEASUREMENT
        self._reset_assembly()
        self._descriptor = None
        self._write(request)
        deadline = self.clock.now() + timeout
        while self._descriptor is None or self._descriptor.data_type != answer:
            left = deadline - self.clock.now()
            if left <= 0:
                raise LaserError(f"RPLIDAR on {self.url} did not start scanning within {timeout:.2f} s")
            data = self.link.read(left)
            if data:
                self._feed(data, self.clock.now())

    def _stop_stream(self) -> None:
        self._write(rp.Request(rp.Command.STOP))
        self.clock.sleep(0.002)
        self._motor(False)
        self._flush(max_s=0.1)

    def _motor(self, on: bool) -> None:
        """DTR where the link has the line (A1 motor enable, active low); PWM/rpm where the model takes one."""
        set_dtr(self.link, not on)
        series = self.series
        if series in ("A2", "A3"):
            if on and not self.pwm_board:
                flag = self._query(rp.acc_board_flag_request(), rp.RawAnswer, OPTIONAL_QUERY_S)
                self.pwm_board = bool(flag and flag.data_type == rp.AnswerType.ACC_BOARD_FLAG
                                      and flag.payload[:1] and flag.payload[0] & 1)
            if self.pwm_board:
                self._write(rp.motor_pwm_request(self.motor_pwm if on else 0))
        elif series == "S1":
            self._write(rp.motor_speed_request(round(self.scan_rate_hz * 60) if on else 0))

    # ------------------------------------------------------------------ assembly
    def _reset_assembly(self) -> None:
        self._decoder = rp.ResponseDecoder()
        self._rev_angle: list[np.ndarray] = []
        self._rev_dist: list[np.ndarray] = []
        self._rev_quality: list[np.ndarray] = []
        self._rev_stamp: float | None = None
        self._last_stamp: float | None = None
        self._prev_capsule: rp.Capsule | None = None
        self._capsule_step = 0  # last start-angle step between consecutive capsules, q6
        self._last_angle = -math.inf  # raw angle of the last express sample

    def _sample_period(self) -> float:
        if self.sample_rate is not None:
            us = self.sample_rate.express_us if self.express else self.sample_rate.standard_us
            if us > 0:
                return us * 1e-6
        return 0.0

    def _feed(self, data: bytes, now: float) -> None:
        self._received += len(data)
        answers = self._decoder.feed(data)
        samples: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        for a in answers:
            if isinstance(a, rp.Descriptor):
                self._descriptor = a
            elif isinstance(a, rp.NodeBatch):
                samples.append((a.angle_q6 / 64.0, a.distance_q2 / 4.0, a.quality.astype(np.float64), a.start))
            elif isinstance(a, rp.Capsule):
                if a.start:
                    self._prev_capsule = None  # a new express session: do not pair across it
                if self._prev_capsule is not None:
                    angle, dist = self._capsule_samples(self._prev_capsule, a)
                    samples.append((angle, dist, np.where(dist > 0, rp.EXPRESS_QUALITY, 0.0), self._wraps(angle)))
                self._prev_capsule = a
            elif self._pending_answer is not None and isinstance(a, self._pending_answer):
                self._answer = a
        if not samples:
            return
        self._data_seen(now)
        angle = np.concatenate([s[0] for s in samples])
        dist = np.concatenate([s[1] for s in samples])
        quality = np.concatenate([s[2] for s in samples])
        start = np.concatenate([s[3] for s in samples])
        dt = self._sample_period()
        n = angle.size
        if self.express:
            n += 32  # capsule N is decoded when capsule N+1 arrives: 32 newer samples came with it
        cuts = np.flatnonzero(start).tolist()
        # Samples before the first start flag close the open revolution (if any is open).
        self._append_samples(angle, dist, quality, 0, cuts[0] if cuts else angle.size)
        for k, lo in enumerate(cuts):
            self._finish_revolution()
            self._rev_stamp = now - (n - 1 - lo) * dt
            self._append_samples(angle, dist, quality, lo, cuts[k + 1] if k + 1 < len(cuts) else angle.size)

    def _capsule_samples(self, capsule: rp.Capsule, following: rp.Capsule) -> tuple[np.ndarray, np.ndarray]:
        """Angles (raw degrees) and mm of ``capsule``'s samples. If capsules were lost in between (the step
        to ``following`` is far above the last one seen), the last step is used instead of spreading the
        samples over the gap."""
        full = 360 * 64
        step = (following.start_angle_q6 - capsule.start_angle_q6) % full
        if self._capsule_step and step > 1.5 * self._capsule_step:
            following = replace(following, start_angle_q6=(capsule.start_angle_q6 + self._capsule_step) % full)
        elif step > 0:
            self._capsule_step = step
        angle, dist, _ = rp.express_samples(capsule, following)
        return angle, dist

    def _wraps(self, angle: np.ndarray) -> np.ndarray:
        """New-revolution flags: where the raw angle falls back by more than half a turn (across calls, so
        a wrap inside a lost capsule is still seen at the next sample)."""
        before = np.concatenate(([self._last_angle], angle[:-1]))
        self._last_angle = float(angle[-1])
        return angle < before - 180.0

    def _append_samples(self, angle: np.ndarray, dist: np.ndarray, quality: np.ndarray, lo: int, hi: int) -> None:
        if self._rev_stamp is not None and hi > lo:
            self._rev_angle.append(angle[lo:hi])
            self._rev_dist.append(dist[lo:hi])
            self._rev_quality.append(quality[lo:hi])

    def _finish_revolution(self) -> None:
        if self._rev_stamp is None or not self._rev_angle:
            return
        stamp = self._rev_stamp
        scan_time = 1.0 / self.scan_rate_hz
        if self._last_stamp is not None and 0.0 < stamp - self._last_stamp < 2.0:
            scan_time = stamp - self._last_stamp
        self._last_stamp = stamp
        scan = rp.to_scan(np.concatenate(self._rev_angle), np.concatenate(self._rev_dist), stamp=stamp,
                          limits=self.limits, quality=np.concatenate(self._rev_quality), scan_time=scan_time)
        self._rev_angle, self._rev_dist, self._rev_quality = [], [], []
        self._deliver(scan)

    # ------------------------------------------------------------------ requests
    def _write(self, request: rp.Request) -> None:
        self.link.write(request.encode())

    def _query(self, request: rp.Request, answer: type, timeout: float):  # type: ignore[no-untyped-def]
        """Send a single-answer request and wait for its answer of class ``answer`` (None on timeout)."""
        self._decoder = rp.ResponseDecoder()
        self._received = 0
        self._pending_answer, self._answer = answer, None
        try:
            self._write(request)
            self._read_until(lambda: self._answer is not None, timeout)
            return self._answer
        finally:
            self._pending_answer = None

    def _stop_and_flush(self, max_s: float = 0.5) -> None:
        self._write(rp.Request(rp.Command.STOP))
        self.clock.sleep(0.002)
        self._flush(max_s=max_s)
        self._decoder = rp.ResponseDecoder()

