"""Protocol figures for the README: decoder throughput, connect time over a pty, lockstep speed.

Prints one JSON object; keys carry their units. Run: ``python benchmarks/protocol.py``.
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import time

from p3dx_driver.emulator.arcos_robot import ArcosEmulator, EmulatorConfig
from p3dx_driver.emulator.server import PtyServer
from p3dx_driver.protocol.framing import FrameDecoder
from p3dx_driver.protocol.sip import StandardSip, encode_sip, parse_sip
from p3dx_driver.robot import P3dxRobot
from p3dx_driver.transport.lockstep import LockstepLink


def decoder_throughput(n: int = 100_000) -> float:
    """SIPs per second through the stream decoder and the SIP parser, fed in 4 KiB reads."""
    sip = encode_sip(StandardSip(1000, 2000, 300, 237, 362, 127, 0, 0, 0x1F, 0, ((3, 1500), (4, 2200)),
                                 0, 0, 0, 0xFF, 0, 127, 0, 200, 0, moving=True))
    stream = sip * n
    chunks = [stream[i:i + 4096] for i in range(0, len(stream), 4096)]
    decoder = FrameDecoder()
    t0 = time.perf_counter()
    count = 0
    for chunk in chunks:
        for frame in decoder.feed(chunk):
            parse_sip(frame.type, frame.payload)
            count += 1
    elapsed = time.perf_counter() - t0
    assert count == n
    return n / elapsed


def connect_time_pty(repeats: int = 5) -> float:
    """Median seconds from opening the pty to a connected driver (sync, OPEN, CONFIG, baud switch, first SIP)."""
    times = []
    for _ in range(repeats):
        server = PtyServer(ArcosEmulator(EmulatorConfig()))
        server.start()
        try:
            t0 = time.perf_counter()
            robot = P3dxRobot.connect(server.port)
            times.append(time.perf_counter() - t0)
            robot.close()
        finally:
            server.stop()
    return statistics.median(times)


def lockstep_rate(sim_seconds: float = 120.0) -> float:
    """SIP cycles per wall second with the driver attached, reading every SIP and commanding each cycle."""
    link = LockstepLink(ArcosEmulator(EmulatorConfig()))
    with P3dxRobot(link) as robot:
        robot.handshake()
        robot.enable_motors(True)
        start_sips = robot.sips_received
        t0 = time.perf_counter()
        start = link.clock.now()
        k = 0
        while link.clock.now() - start < sim_seconds:
            robot.read_state()
            k += 1
            robot.drive(0.3, 0.2 if (k // 50) % 2 else -0.2)
        elapsed = time.perf_counter() - t0
        return (robot.sips_received - start_sips) / elapsed


def main() -> None:
    cycles = lockstep_rate()
    print(json.dumps({
        "decoder_sips_per_s": round(decoder_throughput()),
        "connect_time_pty_s": round(connect_time_pty(), 3),
        "lockstep_sip_cycles_per_s": round(cycles),
        "lockstep_realtime_factor": round(cycles * 0.1, 1),
        "machine": f"{platform.machine()} {os.cpu_count()} cores, Python {platform.python_version()}",
    }, indent=1))


if __name__ == "__main__":
    main()
