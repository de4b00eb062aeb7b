"""Does a campaign scale with its workers, and does Ray give the same runs as the local pool?

The same runs (by default the six tasks of autolab and hospital_section, IDLE: twelve runs of 2-10 s
of wall time) go three times through :func:`explorer.campaign.run_campaign`: on one local worker, on
``--workers`` local workers, and as Ray tasks on a local Ray instance with that many CPUs (``--no-ray``
skips it; Ray needs the ``cluster`` extra). Throughput is runs per hour of wall time, process starts and Ray's own start included; the Ray
runs are compared with the local pool's run for run (reached, SPL, path length). Prints one JSON object.

Run: ``python benchmarks/campaign_throughput.py [--workers 2] [--tasks 6] [--only autolab --only
hospital_section]``. A campaign of a few short runs measures process and Ray start-up more than the runs:
six runs of 2-6 s gave 1.4x and Ray at 0.65-0.8 of the pool.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

from explorer.bench_cli import campaign_specs
from explorer.campaign import run_campaign
from explorer.campaign_summary import compare_runs


def _timed(specs, out: Path, **where) -> tuple[list[dict], float]:  # type: ignore[no-untyped-def]
    t0 = time.perf_counter()
    records = run_campaign(specs, out / "results.jsonl", **where)
    return records, time.perf_counter() - t0


def _figures(records: list[dict], wall_s: float) -> dict:
    return {"runs": len(records), "failed": sum(bool(r.get("failed")) for r in records),
            "reached": sum(bool(r.get("reached")) for r in records), "wall_s": round(wall_s, 1),
            "runs_per_hour": round(3600.0 * len(records) / wall_s, 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--tasks", type=int, default=6, help="tasks per world")
    ap.add_argument("--only", action="append", default=None, help="dev worlds to use (repeat)")
    ap.add_argument("--no-ray", action="store_true")
    args = ap.parse_args()
    only = args.only or ["autolab", "hospital_section"]
    specs = campaign_specs(["dev"], only, ["idle"], 1, "off", args.tasks, 600.0)
    out: dict = {"specs": len(specs), "worlds": only, "workers": args.workers}
    with tempfile.TemporaryDirectory(prefix="p3dx-throughput-") as tmp:
        root = Path(tmp)
        one, one_s = _timed(specs, root / "one", workers=1)
        many, many_s = _timed(specs, root / "many", workers=args.workers)
        out["one_worker"] = _figures(one, one_s)
        out[f"{args.workers}_workers"] = _figures(many, many_s)
        out["speedup"] = round(one_s / many_s, 2)
        out["local_differences"] = compare_runs(one, many)
        if not args.no_ray:
            ray, ray_s = _timed(specs, root / "ray", workers=args.workers, ray_address="local")
            out[f"ray_local_{args.workers}_cpus"] = _figures(ray, ray_s)
            out["ray_over_pool_throughput"] = round(many_s / ray_s, 3)
            out["ray_differences"] = compare_runs(many, ray)
    out["machine"] = f"{platform.machine()} {os.cpu_count()} cores, Python {platform.python_version()}"
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
