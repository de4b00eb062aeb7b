"""Do two campaigns agree run for run? ``python benchmarks/compare_results.py A/results.jsonl B/results.jsonl``
matches the runs by key and compares reached, SPL and path length
(:data:`explorer.campaign_summary.SAME_RUN_FIELDS`); CI runs it on the same two missions on local workers
and on a local Ray instance. Prints one JSON object (``runs``, ``same``, ``differences``); exit code 0 when
they agree, 1 when they do not or a file cannot be read (one line on stderr).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from explorer.campaign import read_results
from explorer.campaign_summary import compare_runs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("first", type=Path)
    ap.add_argument("second", type=Path)
    args = ap.parse_args()
    runs = []
    for path in (args.first, args.second):
        if not path.is_file():
            print(f"compare_results.py: error: {path}: no such results file", file=sys.stderr)
            sys.exit(1)
        runs.append(read_results(path))
    differences = compare_runs(*runs)
    print(json.dumps({"runs": [len(r) for r in runs], "same": not differences, "differences": differences}, indent=1))
    sys.exit(1 if differences else 0)


if __name__ == "__main__":
    main()
