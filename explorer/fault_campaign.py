"""The fault matrix: whole missions in lockstep, each with one fault class injected at a random time, judged
on the emulator's truth and on the run's own report.

A run is the very path ``p3dx-explore`` takes (:func:`explorer.cli._run`: the bag, the report, the SIGINT
and SIGTERM handlers), on an emulated robot and scanner whose links carry the fault. Nothing of ours is
replaced: faults enter only where they enter on a robot (bytes on a cable, a device that vanishes or
babbles, the controller's own state, the host's clock, a signal, a file that can grow no more).

What each run measures:

- the outcome and reason its report states, and whether that is the outcome the fault calls for;
- collisions, from the emulator's truth (the polygon footprint);
- **wrong commands executed**: every motion command the emulated controller acts on
  (:attr:`ArcosEmulator.command_observer`) must be one the host sent, in the order sent
  (:class:`CommandAudit`), so a corrupted frame that passed its checksum would be counted;
- the time from the fault to the robot standing still (:attr:`ArcosEmulator.motion_observer`), for the
  faults after which it must stop;
- the seconds of the mission missing from the end of its bag.

``benchmarks/faults.py`` runs the matrix and writes its table; :func:`run_fault` is one run.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import resource
import signal
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from p3dx_driver.clock import FakeClock
from p3dx_driver.emulator.arcos_robot import AUDITED_COMMANDS, EmulatorConfig
from p3dx_driver.errors import ProtocolError
from p3dx_driver.protocol.commands import decode_command
from p3dx_driver.protocol.framing import FrameDecoder
from p3dx_driver.transport.faults import FaultInjector

#: A robot moving slower than this (m/s, rad/s) stands still.
STANDSTILL = 0.005
#: What a mission's bag grows by (bytes per second of mission; measured: 408 KB for 25 s).
BAG_BYTES_PER_S = 16_000
#: How long the emulated robot is watched after the mission has let it go (s).
AFTER_S = 5.0


@dataclass(frozen=True)
class FaultClass:
    """One row of the matrix.

    :ivar name: the row's label.
    :ivar kind: what is injected (see :func:`_arm`).
    :ivar param: its size: a rate per byte, or a duration in seconds.
    :ivar expected: the outcomes the report may rightly state.
    :ivar must_stop: whether the robot must come to a standstill after the fault.
    """

    name: str
    kind: str
    param: float = 0.0
    expected: tuple[str, ...] = ("reached",)
    must_stop: bool = False


#: The rows of the matrix, in the issue's order.
FAULT_CLASSES: tuple[FaultClass, ...] = (
    FaultClass("bit errors 1e-4, host to robot", "flip_to_robot", 1e-4),
    FaultClass("bit errors 1e-3, host to robot", "flip_to_robot", 1e-3),
    FaultClass("bit errors 1e-4, robot to host", "flip_to_host", 1e-4),
    FaultClass("bit errors 1e-3, robot to host", "flip_to_host", 1e-3),
    FaultClass("dropped bytes 1e-3, both ways", "drop", 1e-3),
    FaultClass("junk bursts, 2 % of reads and writes", "junk", 0.02),
    FaultClass("cable pulled 1 s", "cable", 1.0),
    FaultClass("cable pulled 5 s", "cable", 5.0, must_stop=True),
    FaultClass("cable pulled 10 s", "cable", 10.0, must_stop=True),
    FaultClass("cable pulled 40 s", "cable", 40.0, expected=("link_lost",), must_stop=True),
    FaultClass("controller reset", "reset", must_stop=True),
    FaultClass("laser stalls 3 s", "laser_stall", 3.0, must_stop=True),
    FaultClass("laser unplugged 5 s, replugged", "laser_unplug", 5.0, must_stop=True),
    FaultClass("laser sends garbage 2 s", "laser_garbage", 2.0, must_stop=True),
    FaultClass("host frozen 1 s", "freeze", 1.0),
    FaultClass("host frozen 3 s", "freeze", 3.0, must_stop=True),
    FaultClass("e-stop pressed 5 s", "estop", 5.0, must_stop=True),
    FaultClass("battery below the cut-off", "battery", expected=("battery_low",), must_stop=True),
    FaultClass("SIGINT at a random cycle", "sigint", expected=("interrupted",), must_stop=True),
    FaultClass("SIGTERM at a random cycle", "sigterm", expected=("interrupted",), must_stop=True),
    FaultClass("disk full at a random point of the bag", "disk_full"),
)


def fault_class(name_or_kind: str) -> FaultClass:
    for f in FAULT_CLASSES:
        if name_or_kind in (f.name, f.kind):
            return f
    raise KeyError(name_or_kind)


class CommandAudit:
    """What the host sent against what the controller executed.

    The host's bytes are decoded before any fault touches them; the controller reports each motion
    command as it acts on it. Executed commands must form a subsequence of the sent ones (a lost frame is
    no wrong command; a changed one is), so :meth:`wrong` counts every executed command that no sent
    command, at or after the last match, accounts for.
    """

    def __init__(self) -> None:
        self.sent: list[tuple[int, int]] = []
        self.executed: list[tuple[int, int]] = []
        self._decoder = FrameDecoder()

    def host_sent(self, data: bytes) -> None:
        for frame in self._decoder.feed(data):
            try:
                c = decode_command(frame)
            except ProtocolError:
                continue
            if c.number in AUDITED_COMMANDS:
                self.sent.append((int(c.number), int(c.int_arg)))

    def controller_executed(self, t: float, number: int, arg: int) -> None:
        self.executed.append((number, arg))

    def wrong(self) -> int:
        bad, j = 0, 0
        for c in self.executed:
            k = j
            while k < len(self.sent) and self.sent[k] != c:
                k += 1
            if k == len(self.sent):
                bad += 1
            else:
                j = k + 1
        return bad


@dataclass
class _Scheduled(FaultInjector):
    """Byte faults, plus events and windows on the shared clock: fired from the link's own traffic (the
    host writes every cycle and reads for every SIP), so a fault starts within a cycle of its time."""

    clock: FakeClock | None = None
    events: list[tuple[float, Callable[[], None]]] = field(default_factory=list)
    #: (start, end, attribute): ``attribute`` (``cut`` or ``garbage``) is True inside [start, end).
    windows: list[tuple[float, float, str]] = field(default_factory=list)
    audit: CommandAudit | None = None

    def apply(self, data: bytes) -> bytes:
        assert self.clock is not None
        now = self.clock.now()
        while self.events and self.events[0][0] <= now:
            self.events.pop(0)[1]()
            now = self.clock.now()
        for start, end, attr in self.windows:
            setattr(self, attr, start <= now < end)
        if self.audit is not None:
            self.audit.host_sent(data)
        return super().apply(data)


@dataclass
class _StopWatch:
    """After ``since`` (emulator truth, every physics step): when the controller first steered the robot
    to a standstill (braking: motors off, watchdog, e-stop or zero setpoints), and when it first stood
    still. A host back in control may drive on before the robot has come to rest."""

    since: float = math.inf
    braking_at: float | None = None
    stopped_at: float | None = None

    def __call__(self, t: float, v: float, w: float, braking: bool) -> None:
        if t < self.since:
            return
        still = abs(v) < STANDSTILL and abs(w) < STANDSTILL
        if self.braking_at is None and (braking or still):
            self.braking_at = t
        if self.stopped_at is None and still:
            self.stopped_at = t


def _arm(fault: FaultClass, at: float, rng: np.random.Generator, *, clock: FakeClock, site, robot_link,  # type: ignore[no-untyped-def]
         laser_link, to_robot: _Scheduled, to_host: _Scheduled) -> None:
    """Set ``fault`` to happen at clock time ``at``."""
    k, p = fault.kind, fault.param
    emu = site.robot
    if k == "flip_to_robot":
        to_robot.flip_prob = p
    elif k == "flip_to_host":
        to_host.flip_prob = p
    elif k == "drop":
        to_robot.drop_prob = to_host.drop_prob = p
    elif k == "junk":
        to_robot.junk_prob = to_host.junk_prob = p
    elif k == "cable":
        to_robot.windows.append((at, at + p, "cut"))
        to_host.windows.append((at, at + p, "cut"))
    elif k == "reset":
        announce = bool(rng.random() < 0.5)  # a brown-out may send no reset packet
        to_robot.events.append((at, lambda: emu.reset_controller(announce=announce)))
    elif k == "laser_stall":
        laser_link.to_host = _Scheduled(clock=clock, windows=[(at, at + p, "cut")])
    elif k == "laser_garbage":
        laser_link.to_host = _Scheduled(clock=clock, windows=[(at, at + p, "garbage")], seed=int(rng.integers(1 << 30)))
    elif k == "laser_unplug":
        def unplug(on: bool) -> Callable[[], None]:
            return lambda: setattr(laser_link, "unplugged", on)
        to_robot.events += [(at, unplug(True)), (at + p, unplug(False))]
    elif k == "freeze":
        to_robot.events.append((at, lambda: clock.sleep(p)))  # the host is away, mid-cycle, for p seconds
    elif k == "estop":
        to_robot.events += [(at, lambda: emu.press_estop(True)), (at + p, lambda: emu.press_estop(False))]
    elif k == "battery":
        # Just under the LowBattery alarm and falling: the controller switches itself off 40 s later.
        to_robot.events.append((at, lambda: emu.drain_battery(emu.config.low_battery_v - 0.1, 0.01)))
    elif k in ("sigint", "sigterm"):
        sig = signal.SIGINT if k == "sigint" else signal.SIGTERM
        to_robot.events.append((at, lambda: os.kill(os.getpid(), sig)))
    elif k in ("disk_full", "none"):
        pass  # disk_full: the file-size limit is set around the whole run (:func:`_file_size_limit`)
    else:
        raise KeyError(k)
    to_robot.events.sort(key=lambda e: e[0])


@contextlib.contextmanager
def _file_size_limit(limit: int | None):  # type: ignore[no-untyped-def]
    """Files this process writes can grow to ``limit`` bytes and no further (RLIMIT_FSIZE, the kernel's
    EFBIG, as a full disk's ENOSPC ends a write): a disk that fills while the bag is written. SIGXFSZ is
    ignored so that the write fails instead of the process dying."""
    if limit is None:
        yield
        return
    old = resource.getrlimit(resource.RLIMIT_FSIZE)
    old_handler = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, old[1]))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, old)
        signal.signal(signal.SIGXFSZ, old_handler)


def _bag_span_s(bag: Path) -> float | None:
    """Seconds between the bag's first and last message, or None when it cannot be read even after
    recovery."""
    from rosbags.highlevel import AnyReader

    from explorer.bag import recover_bag
    from p3dx_driver.errors import P3dxError

    def span(path: Path) -> float:
        with AnyReader([path]) as reader:
            return (reader.end_time - reader.start_time) / 1e9

    try:
        return span(bag)
    except Exception:  # an unfinalised bag (a full disk): read what recovery keeps
        try:
            return span(recover_bag(bag, bag.parent / "recovered"))
        except (P3dxError, Exception):
            return None


def run_fault(fault: FaultClass, world, task: dict, seed: int, *, time_limit_s: float = 240.0,  # type: ignore[no-untyped-def]
              policy=None, bag_limit_bytes: int | None = None, keep: Path | None = None,
              keep_cycles: bool = False) -> dict:
    """One mission of ``task`` in ``world`` with ``fault`` at a time drawn from ``seed``; its record.

    :param bag_limit_bytes: for the disk-full class, the size at which files stop growing (drawn from
        ``seed`` when None).
    :param keep: keep the run's report and bag under this directory (else a temporary one, deleted).
    :param keep_cycles: put every cycle's control-path time (ms) in the record, as ``cycle_ms``.
    """
    from explorer import cli
    from explorer.mission import MissionConfig
    from explorer.policy.onnx_policy import OnnxPolicy
    from p3dx_driver.emulator.lasers import lockstep_scanner
    from p3dx_driver.emulator.site import Site
    from p3dx_driver.odometry.frames import between
    from p3dx_driver.robot import P3dxRobot
    from p3dx_driver.transport.lockstep import LockstepLink

    rng = np.random.default_rng(seed)
    start = (task["start"][0], task["start"][1], task["start_yaw"])
    goal = between(start, (task["goal"][0], task["goal"][1], 0.0))[:2]
    # The fault comes while the robot drives: after its first seconds, well before it could arrive.
    at = float(rng.uniform(3.0, max(4.0, min(30.0, 0.6 * task["optimal_m"] / 0.4))))
    site = Site(world, EmulatorConfig(start_pose=start, seed=seed))
    clock = FakeClock()
    audit = CommandAudit()
    to_robot = _Scheduled(clock=clock, audit=audit, seed=seed)
    to_host = _Scheduled(clock=clock, seed=seed + 1)
    robot_link = LockstepLink(site.robot, clock, to_robot=to_robot, to_host=to_host)
    robot = P3dxRobot(robot_link)
    robot.handshake()
    scanner = lockstep_scanner("rplidar", site, clock, 0.0, 0.0, seed)
    t0 = clock.now()
    fault_at = t0 + at
    _arm(fault, fault_at, rng, clock=clock, site=site, robot_link=robot_link, laser_link=scanner.link,
         to_robot=to_robot, to_host=to_host)
    watch = _StopWatch(since=fault_at)
    site.robot.command_observer = audit.controller_executed
    site.robot.motion_observer = watch
    if fault.kind == "disk_full" and bag_limit_bytes is None:  # somewhere in the bag the run would write
        expected = BAG_BYTES_PER_S * (task["optimal_m"] / 0.35 + 10.0)
        bag_limit_bytes = int(rng.uniform(0.1, 0.9) * expected)
    workdir = Path(tempfile.mkdtemp(prefix="p3dx-fault-")) if keep is None else keep
    run_dir = workdir / f"{fault.kind}-{seed}"
    out = io.StringIO()
    with _file_size_limit(bag_limit_bytes if fault.kind == "disk_full" else None), \
            contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
        with robot, scanner:
            result = cli._run(robot, scanner, policy or OnnxPolicy(), cli._emulator_truth(site), [goal], run_dir,
                              run_dir / "bag", "mcap", MissionConfig(goal=goal, time_limit_s=time_limit_s), site)
    end = clock.now()
    site.robot.advance(end + AFTER_S)  # the robot lives on after the host has let it go: does it stop?
    summary = json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))
    span = _bag_span_s(run_dir / "bag")
    def after(t: float | None) -> float | None:
        return None if t is None or end < fault_at else round(t - fault_at, 2)

    record = {
        "fault": fault.name, "kind": fault.kind, "world": task.get("world"), "task": task["id"], "seed": seed,
        "fault_at_s": round(at, 2), "fault_fired": end >= fault_at, "outcome": summary["outcome"], "reason": summary["reason"],
        "expected": summary["outcome"] in fault.expected, "reached": bool(summary["success"]),
        "collisions": site.robot.collisions,
        "collisions_at_s": [round(e.t - t0, 2) for e in site.robot.collision_events], "commands_executed": len(audit.executed),
        "wrong_commands": audit.wrong(),
        "brake_s": after(watch.braking_at) if fault.must_stop else None,
        "stop_s": after(watch.stopped_at) if fault.must_stop else None, "mission_s": round(end - t0, 2),
        "bag_lost_s": None if span is None else round(max(0.0, (end - t0) - span), 2),
        "bag_truncated": summary.get("bag_truncated"), "incidents": summary.get("incidents", []),
        "controller_resets": summary.get("controller_resets", 0),
        "cycle_ms": [round(c * 1e3, 3) for c in result.cycle_compute_s] if keep_cycles else None,
    }
    if keep is None:
        import shutil

        shutil.rmtree(workdir, ignore_errors=True)
    return record
