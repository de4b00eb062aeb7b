"""Throughput of the ray caster and the two laser decoders; prints one JSON object (units in the keys).

Run: ``python benchmarks/lasers.py`` from the repository root (with ../shared/worlds beside it for the
hospital map; otherwise the embedded default world is used and named in the output).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from p3dx_driver.lasers.hokuyo import protocol as scip
from p3dx_driver.lasers.rplidar import protocol as rp
from p3dx_driver.sim.map_file import load_map
from p3dx_driver.sim.raycast import RayField, cast
from p3dx_driver.sim.world import default_world

HOSPITAL = Path(__file__).resolve().parents[1] / "../shared/worlds/hospital_section.yaml"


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
                "nproc": os.cpu_count(),
            }
        )
    )


if __name__ == "__main__":
    main()
