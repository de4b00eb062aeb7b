"""Throughput of the ray caster and the two laser decoders; prints one JSON object (units in the keys).

Run: ``python benchmarks/lasers.py`` (the hospital map is the bundled ``hospital_section``).
"""

from __future__ import annotations

import json
import os
import time

import numpy as np

from p3dx_driver.lasers.hokuyo import protocol as scip
from p3dx_driver.lasers.rplidar import protocol as rp
from p3dx_driver.sim.map_file import load_map
from p3dx_driver.sim.raycast import RayField, cast
from p3dx_driver.sim.world_spec import BUNDLED_WORLDS
from p3dx_driver.sim.world import default_world

HOSPITAL = BUNDLED_WORLDS / "hospital_section.yaml"


def _best_of(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def raycast_figure(poses: int = 64, beams: int = 720, max_range: float = 10.0) -> tuple[float, str]:
    if HOSPITAL.is_file():
        grid, name = load_map(HOSPITAL), "hospital_section"
    else:
        grid, name = default_world().static_map, "default_world"
    field = RayField.from_map(grid)
    rng = np.random.default_rng(0)
    # poses where a P3-DX (radius ~0.26 m) can stand: at least 5 cells from any wall
    free = np.argwhere(grid.free_mask & (field.clearance >= 5))
    xy = grid.cell_to_world(free[rng.integers(len(free), size=poses)])
    angles = rng.uniform(-np.pi, np.pi, (poses, 1)) + np.linspace(-np.pi, np.pi, beams, endpoint=False)
    cast(field, xy, angles, max_range)
    seconds = _best_of(lambda: cast(field, xy, angles, max_range), 7)
    return poses * beams / seconds, name


def rplidar_figure(beams: int = 720) -> float:
    rng = np.random.default_rng(1)
    wire = rp.encode_nodes(
        np.arange(beams) == 0,
        np.full(beams, 47),
        (np.arange(beams) * 360 * 64 // beams),
        rng.integers(0, 12000 * 4, beams),
    )

    def decode() -> None:
        answers = rp.ResponseDecoder().feed(rp.DESCRIPTORS[rp.Command.SCAN].encode() + wire)
        (nodes,) = [a for a in answers if isinstance(a, rp.NodeBatch)]
        rp.nodes_to_scan(nodes, stamp=0.0, limits=rp.MODELS["A3"])

    return _best_of(decode, 50) * 1e3


def scip_figure() -> float:
    req = scip.ScanRequest.from_command(scip.continuous_scan(0, 1080))
    values = np.random.default_rng(2).integers(0, 30000, req.n_values)
    wire = scip.scan_reply(req, b"MD0000108001000", "99", 1234, values)

    def decode() -> None:
        (reply,) = scip.ReplyDecoder().feed(wire)
        scip.to_scan(scip.parse_scan(reply), scip.UTM_30LX, stamp=0.0)

    return _best_of(decode, 50) * 1e3


def lms_figure(resolution_deg: float) -> float:
    """ms to decode one LMS2xx measured-values telegram (CRC, framing, values) into a Scan."""
    from p3dx_driver.lasers.lms2xx import protocol as lms
    from p3dx_driver.lasers.lms2xx.client import Lms2xxClient

    bearings, _ = lms.beam_geometry(180, resolution_deg)
    values = np.random.default_rng(3).integers(100, 30000, len(bearings))
    wire = lms.encode_reply(lms.REPLY_VALUES, lms.encode_values([int(v) for v in values]))
    client = Lms2xxClient(_NullLink(), resolution_deg=resolution_deg)
    client.streaming = True

    def decode() -> None:
        client._feed(wire, 1.0)
        client._pending.clear()

    return _best_of(decode, 50) * 1e3


class _NullLink:
    """Enough of a link for a client whose bytes are handed to it directly (the decode figure)."""

    url, baudrate = "bench://", 38400

    def __init__(self) -> None:
        from p3dx_driver.clock import FakeClock

        self.clock = FakeClock()


def _client_assembly_ms(kind: str, **config) -> float:
    """ms per complete scan for a client decoding and assembling a recorded device stream, fed in the
    device's own bursts (10 ms for the RPLIDAR, one message per scan for the Hokuyo)."""
    from p3dx_driver.clock import FakeClock
    from p3dx_driver.emulator.hokuyo_device import HokuyoConfig, HokuyoDevice
    from p3dx_driver.emulator.rplidar_device import RplidarConfig, RplidarDevice, circular_room
    from p3dx_driver.lasers.hokuyo.client import HokuyoClient
    from p3dx_driver.lasers.rplidar.client import RplidarClient
    from p3dx_driver.transport.lockstep import LockstepLink

    express = bool(config.pop("express", False))
    if kind == "rplidar":
        device = RplidarDevice(circular_room(3.0), RplidarConfig(**config))
        make = lambda link: RplidarClient(link, express=express)  # noqa: E731
    else:
        device = HokuyoDevice(circular_room(3.0), HokuyoConfig(**config))
        make = lambda link: HokuyoClient(link)  # noqa: E731
    client = make(LockstepLink(device, FakeClock(), baud=device.baud))
    client.connect()
    client.start()
    t = t0 = device.now
    bursts = []
    if kind == "rplidar":  # a fresh decoder needs the descriptor the stream began with
        command = rp.Command.EXPRESS_SCAN if express else rp.Command.SCAN
        bursts.append((rp.DESCRIPTORS[command].encode(), t))
    while t < t0 + 5.0:  # 5 s of stream
        t = device.next_event_time()
        device.advance(t)
        bursts.append((device.take_output(), t))

    def run() -> int:
        if kind == "rplidar":
            client._reset_assembly()
        client._pending.clear()
        n = 0
        for data, at in bursts:
            client._feed(data, at)
            n += len(client._pending)
            client._pending.clear()
        return n

    scans = run()
    assert scans > 0, "the recorded stream assembled no scan"
    return _best_of(run, 5) * 1e3 / scans


def _lockstep_scans_per_s(kind: str, n: int = 100, **config) -> float:
    """Complete scans per wall-clock second through LockstepLink (emulated device + client)."""
    from p3dx_driver.lasers.open_laser import open_laser

    laser = open_laser(f"{kind}:lockstep://")
    laser.start()
    t0 = time.perf_counter()
    for _ in range(n):
        laser.read_scan()
    return n / (time.perf_counter() - t0)


def main() -> None:
    rays, world = raycast_figure()
    print(
        json.dumps(
            {
                "raycast_rays_per_s": round(rays),
                "raycast_world": world,
                "raycast_grid_m": 0.05,
                "raycast_max_range_m": 10.0,
                "raycast_batch_poses_x_beams": [64, 720],
                "rplidar_decode_ms_per_720_beam_scan": round(rplidar_figure(), 4),
                "scip_decode_ms_per_1081_step_scan": round(scip_figure(), 4),
                "rplidar_client_scan_assembly_ms_per_720_sample_standard_scan": round(
                    _client_assembly_ms("rplidar", model="A3", samples_per_rev=720, scan_rate_hz=5.0), 4),
                "rplidar_client_scan_assembly_ms_per_720_sample_express_scan": round(
                    _client_assembly_ms("rplidar", model="A3", express_samples_per_rev=720, express=True), 4),
                "hokuyo_client_scan_ms_per_1081_step_scan": round(_client_assembly_ms("hokuyo", model="UTM-30LX"), 4),
                "lms2xx_decode_ms_per_181_value_scan": round(lms_figure(1.0), 4),
                "lms2xx_decode_ms_per_361_value_scan": round(lms_figure(0.5), 4),
                "rplidar_lockstep_scans_per_s_a1_200_samples": round(_lockstep_scans_per_s("rplidar")),
                "hokuyo_lockstep_scans_per_s_urg04lx_682_steps": round(_lockstep_scans_per_s("hokuyo")),
                "nproc": os.cpu_count(),
            }
        )
    )


if __name__ == "__main__":
    main()
