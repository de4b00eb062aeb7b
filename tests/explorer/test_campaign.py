"""``p3dx-bench`` campaigns: worlds read from a directory (bad ones reported and skipped), runs on local
workers (and on a local Ray instance when the extra is installed) through the whole stack in lockstep,
one JSON line per run, resumed without repeating a run, summarised."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from explorer.building_tasks import write_world_set
from explorer.campaign import RunSpec, discover, plan, read_results, run_campaign
from explorer.campaign_summary import write_summary
from p3dx_driver.sim.map_file import FREE, OCCUPIED, OccupancyMap
from p3dx_driver.sim.world import World

RES = 0.05
BENCH = [sys.executable, "-m", "explorer.bench_cli"]


def hall() -> World:
    """7 m x 4 m, one pillar: a mission across it takes a few seconds in lockstep."""
    grid = np.full((int(4.0 / RES), int(7.0 / RES)), FREE, dtype=np.int8)
    grid[:2, :] = grid[-2:, :] = OCCUPIED
    grid[:, :2] = grid[:, -2:] = OCCUPIED
    grid[int(1.5 / RES):int(2.1 / RES), int(3.2 / RES):int(3.8 / RES)] = OCCUPIED
    return World.from_map(OccupancyMap(grid, RES, (0.0, 0.0, 0.0)))


@pytest.fixture(scope="module")
def worlds_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A worlds directory in the bundled layout: one good world, one whose tasks file is malformed and
    one whose yaml points at no image."""
    out = tmp_path_factory.mktemp("worlds")
    write_world_set(out, [("hall", hall()), ("broken_tasks", hall()), ("no_image", hall())], 2, seed=1)
    (out / "broken_tasks.tasks.json").write_text("{ not json", encoding="utf-8")
    (out / "no_image.pgm").unlink()
    return out


def test_bad_worlds_are_reported_by_name_and_skipped(worlds_dir: Path) -> None:
    found, problems = discover([str(worlds_dir)])
    assert [w.name for w in found] == ["hall"]
    assert any("broken_tasks" in p for p in problems) and any("no_image" in p for p in problems)
    assert len(problems) == 2


def test_a_campaign_runs_resumes_and_summarises(worlds_dir: Path, tmp_path: Path) -> None:
    found, _ = discover([str(worlds_dir)])
    specs = plan(found, ["idle", "nf"], [0], [False], time_limit_s=120.0)
    specs.append(RunSpec(str(worlds_dir), "not_a_world", 0, "idle", time_limit_s=120.0))  # raises in the run
    results = tmp_path / "results.jsonl"
    seen: list[dict] = []
    records = run_campaign(specs, results, workers=2, on_record=lambda r, k, n: seen.append(r))
    assert len(seen) == len(specs) == 5 and len(records) == 5
    by_key = {r["key"]: r for r in records}
    failed = by_key[specs[-1].key]
    assert failed["failed"] and "not_a_world" in failed["error"]
    good = [r for r in records if not r["failed"]]
    assert len(good) == 4 and all(r["reached"] and r["collisions"] == 0 for r in good), good
    assert all(0.5 < r["spl"] <= 1.0 for r in good)
    # Resumed: nothing is run again, and the file still holds each run once.
    again: list[dict] = []
    assert len(run_campaign(specs, results, workers=2, on_record=lambda r, k, n: again.append(r))) == 5
    assert again == [] and len(read_results(results)) == 5
    groups = write_summary(records, tmp_path)
    key = f"{worlds_dir}/idle"
    assert (groups[key]["reached"], groups[key]["runs"], groups[key]["failed"]) == (2, 3, 1)
    assert (tmp_path / "summary.md").read_text().count("|") > 20
    assert json.loads((tmp_path / "summary.json").read_text())[key]["spl_by_world"]["hall"] > 0.5
    assert (tmp_path / "spl_by_world.png").stat().st_size > 5_000


def test_ray_gives_the_same_results_run_for_run(worlds_dir: Path, tmp_path: Path) -> None:
    pytest.importorskip("ray")
    found, _ = discover([str(worlds_dir)])
    specs = plan(found, ["idle"], [0], [False], time_limit_s=120.0)
    local = run_campaign(specs, tmp_path / "local.jsonl", workers=2)
    on_ray = run_campaign(specs, tmp_path / "ray.jsonl", ray_address="local")
    pick = lambda rs: sorted((r["key"], r["reached"], r["spl"], r["path_m"], r["outcome"]) for r in rs)  # noqa: E731
    assert pick(local) == pick(on_ray)


def test_bad_input_is_one_line_and_exit_1(tmp_path: Path) -> None:
    proc = subprocess.run([*BENCH, "--worlds", str(tmp_path / "nowhere"), "--out", str(tmp_path / "c")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1 and proc.stderr.strip().count("\n") == 0, proc.stderr
    assert "no such worlds directory" in proc.stderr and "Traceback" not in proc.stderr
    proc = subprocess.run([*BENCH, "--worlds", "dev", "--tasks", "1", "--ray", "127.0.0.1:9", "--out", str(tmp_path / "c")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert "Ray" in proc.stderr.strip().splitlines()[-1]
    proc = subprocess.run([*BENCH, "--strategy", "bogus", "--out", str(tmp_path / "c")], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 1 and "unknown strategy" in proc.stderr
