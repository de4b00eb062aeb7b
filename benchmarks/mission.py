"""Mission figures: a ``p3dx-bench`` campaign with this script's older flags, printed as one JSON object.

The runs are :func:`explorer.campaign.run_spec` (the whole stack in lockstep, judged on the emulator's
ground truth), chosen by :func:`explorer.bench_cli.campaign_specs` and summarised by
:func:`explorer.bench_cli.summarise_campaign`, so a figure printed here is the figure ``p3dx-bench``
writes for the same runs. The flags map onto ``p3dx-bench``'s:

- ``--set dev|gen|all``: ``--worlds dev``, ``--worlds gen`` (the 40 generalisation buildings) or both;
- ``--worlds a,b``: ``--only a --only b``; ``--tasks N``; ``--strategies idle,nf``: ``--strategy`` each;
- ``--realistic``: ``--realistic on``; ``--workers N``; ``--ray ADDRESS``;
- ``--out DIR``: keep ``results.jsonl``, the summary and the PNGs there (and resume from them); without
  it the campaign runs in a temporary directory and only the JSON remains.

Prints ``runs`` (every record), one entry per group (``source/strategy[/realistic]``, as in
``summary.json``), ``table_i`` and ``spl_ratios``, ``realistic``, ``wall_s`` and ``machine``. Bad input is
one line on stderr and exit 1.

Run: ``python benchmarks/mission.py [--set dev|gen|all] [--worlds simple_rooms,cave] [--tasks 2]
[--strategies idle,nf] [--realistic] [--workers 2] [--out DIR]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

from explorer.bench_cli import campaign_specs, summarise_campaign
from explorer.campaign import run_campaign
from explorer.campaign_summary import spl_ratios, table_i
from p3dx_driver.cli_support import one_line_errors

#: ``--set`` as ``p3dx-bench --worlds`` values.
SETS = {"dev": ["dev"], "gen": ["gen"], "all": ["dev", "gen"]}


def _positive(text: str) -> int:
    """argparse type: an int >= 1 (``--tasks 0`` would otherwise mean every task)."""
    if not text.isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 1, not {text!r}")
    return int(text)


def _args() -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("--set", choices=tuple(SETS), default="dev")
    ap.add_argument("--worlds", default=None, help="comma-separated world names of the set (default: all)")
    ap.add_argument("--tasks", type=_positive, default=None, help="at most this many tasks per world")
    ap.add_argument("--strategies", default="idle,nf")
    ap.add_argument("--realistic", action="store_true",
                    help="scanner noise and dropouts, wheel odometry error and slip, a biased gyro")
    ap.add_argument("--workers", type=_positive, default=os.cpu_count() or 1)
    ap.add_argument("--ray", default=None, help="run as Ray tasks at this address ('local' starts one here)")
    ap.add_argument("--out", type=Path, default=None, help="keep the campaign's files here (default: none kept)")
    return ap.parse_args()


def _campaign(args: argparse.Namespace, out: Path) -> dict:
    """Run the campaign into ``out`` and return the JSON this script prints."""
    specs = campaign_specs(SETS[args.set], args.worlds.split(",") if args.worlds else [], args.strategies.split(","),
                           1, "on" if args.realistic else "off", args.tasks, 600.0)
    t0 = time.perf_counter()
    records = run_campaign(specs, out / "results.jsonl", workers=args.workers, ray_address=args.ray)
    groups = summarise_campaign(records, out, plots=args.out is not None)
    rows = table_i(records)
    return {"runs": records, **groups, "table_i": rows, "spl_ratios": spl_ratios(rows), "realistic": args.realistic,
            "wall_s": round(time.perf_counter() - t0, 1),
            "machine": f"{platform.machine()} {os.cpu_count()} cores, Python {platform.python_version()}"}


def main() -> None:
    args = _args()
    with one_line_errors("mission.py"):
        if args.out is not None:
            out = _campaign(args, args.out)
        else:
            with tempfile.TemporaryDirectory(prefix="mission-") as tmp:
                out = _campaign(args, Path(tmp))
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
