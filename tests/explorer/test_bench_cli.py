"""``p3dx-bench`` end to end on one short mission: ``--no-plots`` leaves no PNG, ``--keep-bags`` keeps the
bag the run was judged from, a rerun without it resumes
(no run repeated) and draws the per-world path overlay from the recorded truth path; the summary carries
Table I."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from explorer.building_tasks import write_world_set
from explorer.campaign import read_results
from tests.explorer.test_campaign import hall

BENCH = [sys.executable, "-m", "explorer.bench_cli"]


def test_no_plots_then_a_resumed_rerun_with_plots(tmp_path: Path) -> None:
    worlds = tmp_path / "worlds"
    write_world_set(worlds, [("hall", hall())], 1, seed=1)
    out = tmp_path / "campaign"
    args = [*BENCH, "--worlds", str(worlds), "--strategy", "idle", "--workers", "1", "--time-limit", "120",
            "--out", str(out)]
    bags = tmp_path / "bags"
    first = subprocess.run([*args, "--no-plots", "--keep-bags", str(bags)], capture_output=True, text=True, timeout=300)
    assert first.returncode == 0, first.stderr
    assert not list(out.glob("*.png"))
    (run,) = read_results(out / "results.jsonl")
    assert run["reached"] and len(run["truth_path"]) > 2
    assert run["bag"] is not None and Path(run["bag"]).parent == bags and Path(run["bag"]).exists()
    again = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0 and "[1/" not in again.stdout, again.stdout + again.stderr
    assert len(read_results(out / "results.jsonl")) == 1
    assert (out / "paths_worlds_hall.png").stat().st_size > 5_000 and (out / "spl_by_world.png").is_file()
    doc = json.loads((out / "summary.json").read_text())
    assert doc["table_i"]["idle"]["reached"] == 1 and "## Table I" in (out / "summary.md").read_text()
