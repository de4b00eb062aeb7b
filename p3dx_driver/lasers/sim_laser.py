"""``--laser sim``: the laser MobileSim and AMRISim send on the robot link itself (firmware_protocol.md §9.1).

There is no second port: the scan arrives in SIM_LRF chunks (packets 0x60/0x61, at most 32 readings
each) among the SIPs, one scan per SIP cycle, right after the SIP of the simulator update that cast it.
So this client reads nothing itself. It listens on the :class:`~p3dx_driver.robot.P3dxRobot` (which reads
the link for both) and assembles chunks into :class:`Scan` objects; everything else, the life cycle,
stall detection and recovery, is :class:`LaserClient`'s.

* Configuration, as ARIA's ``ArSimulatedLaser`` asks for it: the field of view and resolution (by
  default the LMS200's 180 deg at 1 deg), then extended chunks (0x61).
* Stamp: a scan is stamped with the SIP that came just before its first chunk, the simulator update
  whose pose it was cast from, not with the moment its bytes were read.
* Angles: as Stage casts them, ``fov / readings`` apart (:func:`stage_beam_angles_deg`).
* A simulator that sends no chunk within :data:`FIRST_SCAN_TIMEOUT_S` of the request is not one:
  :class:`LaserError` with :data:`NO_SIM_LASER`.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from p3dx_driver.errors import ConnectionLost, LaserError, LinkError, PacketError
from p3dx_driver.lasers.client_base import STALL_TIMEOUT_S, LaserClient
from p3dx_driver.lasers.scan import Scan
from p3dx_driver.protocol.framing import Frame
from p3dx_driver.protocol.sim import (
    LRF_EXTENDED,
    LRF_OFF,
    NO_RETURN_MM,
    SIM_LASER_PACKETS,
    lrf_configure,
    lrf_enable,
    parse_sim_laser,
    stage_beam_angles_deg,
)
from p3dx_driver.robot import P3dxRobot

log = logging.getLogger(__name__)

#: How long a robot link may stay without laser chunks after the request before it is judged to carry none.
FIRST_SCAN_TIMEOUT_S = 3.0
#: The one line for a robot that carries no simulated laser.
NO_SIM_LASER = "the robot link carries no simulated laser (is this MobileSim/AMRISim?)"
#: Readings closer than this are discarded: Stage clamps a beam to its range_min, 0 for the LMS200 model.
SIM_RANGE_MIN_M = 0.02
#: Stage casts a scan's beams at one instant: no sweep, so the localiser matches it at its stamp.
SIM_SCAN_TIME_S = 0.0


class SimLaserClient(LaserClient):
    """The simulator's laser, read through the robot's own link.

    :param robot: a connected robot whose link is MobileSim/AMRISim (or our emulator, which speaks the same).
    :param fov_deg: (start, end) of the field of view, whole degrees, laser frame.
    :param resolution_deg: the step the simulator is asked for (1 or 0.5 for an LMS200).
    """

    kind = "simulated laser"

    def __init__(self, robot: P3dxRobot, *, fov_deg: tuple[int, int] = (-90, 90), resolution_deg: float = 1.0,
                 stall_timeout_s: float = STALL_TIMEOUT_S, auto_recover: bool = True) -> None:
        super().__init__(robot.link, stall_timeout_s=stall_timeout_s, auto_recover=auto_recover,
                         startup_grace_s=FIRST_SCAN_TIMEOUT_S)
        self.robot = robot
        self.fov_deg = fov_deg
        self.resolution_deg = resolution_deg
        #: Chunks that failed to parse, and scans dropped because a chunk of theirs went missing.
        self.corrupt_chunks = 0
        self.incomplete_scans = 0
        self._ranges: np.ndarray | None = None
        self._refl: np.ndarray | None = None
        self._expected_next = 0
        self._stamp = 0.0
        self._listening = False

    # ------------------------------------------------------------------ LaserClient hooks
    def _identify(self) -> None:
        """Nothing to ask before the stream: the robot's handshake has identified the simulator."""
        if not self.robot.connected:
            raise LaserError(f"the robot on {self.url} is not connected; no simulated laser to read")
        self.identity = "the simulator's laser on the robot link (an LMS200's 180 deg)"

    def _start_stream(self, timeout: float) -> None:
        if not self._listening:
            self.robot.add_listener(SIM_LASER_PACKETS, self._on_chunk)
            self._listening = True
        self._ranges = None
        seen = self.scans_received + len(self._pending)
        try:
            self.robot.send_raw(lrf_configure(*self.fov_deg, self.resolution_deg) + lrf_enable(LRF_EXTENDED))
        except ConnectionLost as exc:
            raise LinkError(str(exc)) from None
        got = self._read_until(lambda: self.scans_received + len(self._pending) > seen or self._ranges is not None,
                               timeout if self.scans_received else max(timeout, FIRST_SCAN_TIMEOUT_S))
        if not got:
            raise LaserError(NO_SIM_LASER)

    def _stop_stream(self) -> None:
        if self.robot.connected and not self.robot.lost:
            try:
                self.robot.send_raw(lrf_enable(LRF_OFF))
            except ConnectionLost:
                pass

    def _feed(self, data: bytes, now: float) -> None:
        """Never called with bytes: the chunks come through :meth:`_on_chunk`."""

    def _receive(self, timeout: float) -> bytes:
        self.robot.pump(timeout)
        return b""

    def _reopen(self) -> None:
        """The robot owns the link and reconnects it; the laser comes back with it."""
        if self.robot.lost or not self.robot.connected:
            raise LinkError(f"the robot link {self.url} is down")

    def _release(self) -> None:
        if self._listening:
            self.robot.remove_listener(self._on_chunk)
            self._listening = False

    # ------------------------------------------------------------------ assembly
    def _on_chunk(self, frame: Frame, now: float) -> None:
        try:
            chunk = parse_sim_laser(frame.type, frame.payload)
        except PacketError as exc:
            self.corrupt_chunks += 1
            log.debug("dropped a simulated laser chunk: %s", exc)
            return
        n = len(chunk.ranges_mm)
        if chunk.first == 0:
            if self._ranges is not None:
                self.incomplete_scans += 1  # the last scan never got its tail
            self._ranges = np.zeros(chunk.total)
            self._refl = np.zeros(chunk.total)
            self._expected_next = 0
            state = self.robot.state
            self._stamp = state.stamp if state is not None else now
        if self._ranges is None or self._refl is None or chunk.first != self._expected_next \
                or chunk.total != len(self._ranges):
            if self._ranges is not None:
                self.incomplete_scans += 1
            self._ranges = None  # a gap: wait for the next scan's first chunk
            return
        self._data_seen(now)
        self._ranges[chunk.first:chunk.first + n] = chunk.ranges_mm
        if chunk.reflectance:
            self._refl[chunk.first:chunk.first + n] = chunk.reflectance
        self._expected_next = chunk.first + n
        if self._expected_next >= chunk.total:
            self._deliver(self._scan(self._ranges, self._refl))
            self._ranges = self._refl = None

    def _scan(self, ranges_mm: np.ndarray, reflectance: np.ndarray) -> Scan:
        start, end = self.fov_deg
        angles = np.radians(np.asarray(stage_beam_angles_deg(start, end, len(ranges_mm))))
        ranges = ranges_mm / 1000.0
        ranges[ranges_mm >= NO_RETURN_MM] = math.inf
        return Scan(stamp=self._stamp, angles=angles, ranges=ranges, range_min=SIM_RANGE_MIN_M,
                    range_max=(NO_RETURN_MM - 1) / 1000.0, intensities=reflectance, scan_time=SIM_SCAN_TIME_S)
