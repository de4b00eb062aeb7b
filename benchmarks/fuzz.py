"""Fuzzing every decoder of outside bytes (:mod:`explorer.fuzz_targets`) with atheris, coverage-guided.

Run: ``pip install -e '.[fuzz]'``, then ``python benchmarks/fuzz.py [--runs 1000000] [--workers 2]
[--only NAME]``. Each target runs in a process of its own (libFuzzer's, through atheris), started from its
valid seed inputs, for ``--runs`` inputs of up to ``--max-len`` bytes, with a per-input time limit (a hang
is a failure too). Prints one JSON object: per target the inputs run, the seconds, the rate, and any
input that raised something other than the project's own errors (with the exception), and writes it to
``--out`` as well.

CI runs a short hypothesis version of the same targets (``tests/fuzz/test_decoders_fuzz.py``).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path


def _worker(name: str, runs: int, max_len: int, timeout_s: int, rss_limit_mb: int) -> None:
    """In the child: libFuzzer over one target."""
    import atheris

    # Coverage from our own code only (numpy's would cost far more than it finds): every module of ours a
    # target reaches is imported, by its seeds and one run of each, inside the instrumenting context.
    with atheris.instrument_imports(include=["p3dx_driver", "explorer"]):
        from explorer.fuzz_targets import TARGETS, run_one

        target = TARGETS[name]
        seeds = target.seeds()
        for seed in seeds:
            run_one(target, seed)
    corpus = Path(tempfile.mkdtemp(prefix="p3dx-fuzz-corpus-"))
    for k, seed in enumerate(seeds):
        (corpus / f"seed{k}").write_bytes(seed)

    def one(data: bytes) -> None:
        run_one(target, data)

    atheris.Setup([sys.argv[0], f"-runs={runs}", f"-max_len={max_len}", f"-timeout={timeout_s}",
                   f"-rss_limit_mb={rss_limit_mb}",
                   "-print_final_stats=1", f"-artifact_prefix={corpus}/", str(corpus)], one)
    atheris.Fuzz()


#: Input lengths capped lower where one input costs more: express capsules are decoded and assembled into
#: scans with numpy, about 0.2 ms a capsule.
MAX_LEN = {"RPLIDAR express": 400, "RPLIDAR standard": 1024}


def fuzz(name: str, runs: int, max_len: int, timeout_s: int, rss_limit_mb: int = 6144) -> dict:
    """One target in a child process; what libFuzzer reported."""
    max_len = min(max_len, MAX_LEN.get(name, max_len))
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, __file__, "--worker", name, "--runs", str(runs), "--max-len", str(max_len),
                           "--timeout", str(timeout_s), "--rss-limit-mb", str(rss_limit_mb)],
                          capture_output=True, text=True)
    wall = time.perf_counter() - t0
    log = proc.stderr
    done = re.search(r"Done (\d+) runs in (\d+) second", log)
    executed = int(done.group(1)) if done else None
    stat = re.search(r"stat::number_of_executed_units: (\d+)", log)
    if executed is None and stat:
        executed = int(stat.group(1))
    failure = None
    if proc.returncode != 0:
        tail = [line for line in log.splitlines() if line.strip()][-12:]
        failure = "\n".join(tail)
    cov = re.findall(r"cov: (\d+)", log)
    return {"target": name, "inputs": executed, "max_len": max_len, "seconds": round(wall, 1),
            "per_s": round(executed / wall) if executed else None, "coverage_edges": int(cov[-1]) if cov else None,
            "rc": proc.returncode, "failure": failure}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=1_000_000)
    ap.add_argument("--max-len", type=int, default=2048)
    ap.add_argument("--timeout", type=int, default=10, help="seconds one input may take")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    # libFuzzer's own default, 2 GB, stopped RPLIDAR express at 795,967 inputs: the fuzzing process grows
    # (3.0 GB at 10^6 inputs), while one input decodes alone in 36 MB and replays show no growth.
    ap.add_argument("--rss-limit-mb", type=int, default=6144, help="libFuzzer's memory limit for a target's process")
    ap.add_argument("--only", action="append", default=[])
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/fuzz.json"))
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        _worker(args.worker, args.runs, args.max_len, args.timeout, args.rss_limit_mb)
        return
    from explorer.fuzz_targets import TARGETS

    names = [n for n in TARGETS if not args.only or any(o.lower() in n.lower() for o in args.only)]
    t0 = time.perf_counter()
    with ThreadPoolExecutor(max(1, args.workers)) as pool:
        results = list(pool.map(lambda n: fuzz(n, args.runs, args.max_len, args.timeout, args.rss_limit_mb), names))
    doc = {"runs_asked": args.runs, "max_len": args.max_len, "wall_s": round(time.perf_counter() - t0, 1),
           "failures": sum(r["rc"] != 0 for r in results), "targets": results}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    print(json.dumps(doc, indent=1))


if __name__ == "__main__":
    main()
