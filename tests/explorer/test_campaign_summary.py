"""The campaign summary's Table I rows (pooled per strategy and noise, SPL ratios beside them), the per-world
path overlays over a real dev world, and the run-for-run comparison of two campaigns."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from explorer.campaign import load_world
from explorer.campaign_summary import (compare_runs, markdown, optimal_paths, path_length, spl_ratios, summary,
                                       table_i, write_overlays, write_summary)


def record(source: str, world: str, task: int, strategy: str, *, realistic: bool = False, reached: bool = True,
           spl: float = 0.8, path_m: float = 20.0, time_s: float = 60.0, failed: bool = False, **extra) -> dict:
    """A run record with the fields the summary reads (a real run's record carries more)."""
    key = f"{source}|{world}|{task}|{strategy}|0|{int(realistic)}"
    return {"key": key, "source": source, "world": world, "task": task, "strategy": strategy, "seed": 0,
            "realistic": realistic, "reached": reached and not failed, "spl": spl if reached and not failed else 0.0,
            "path_m": path_m, "robot_time_s": time_s, "failed": failed, **extra}


@pytest.fixture
def records() -> list[dict]:
    """IDLE, NF and the oracle over two sources; IDLE also with the realistic emulator, one run failed."""
    return [record("dev", "cave", 0, "idle", spl=0.9, path_m=18.0, time_s=50.0),
            record("gen", "building_1", 0, "idle", spl=0.7, path_m=22.0, time_s=70.0),
            record("dev", "cave", 0, "nf", spl=0.4, path_m=40.0, time_s=150.0),
            record("gen", "building_1", 0, "nf", reached=False, path_m=90.0, time_s=600.0),
            record("dev", "cave", 0, "oracle", spl=1.0, path_m=16.0, time_s=40.0),
            record("gen", "building_1", 0, "oracle", spl=1.0, path_m=20.0, time_s=55.0),
            record("dev", "cave", 0, "idle", realistic=True, spl=0.6, path_m=24.0, time_s=80.0),
            record("gen", "building_1", 0, "idle", realistic=True, failed=True)]


def test_table_i_pools_sources_and_worlds_per_strategy_and_noise(records: list[dict]) -> None:
    rows = table_i(records)
    assert list(rows) == ["idle", "nf", "oracle", "idle/realistic"]
    idle = rows["idle"]
    assert (idle["runs"], idle["reached"], idle["success_rate"], idle["spl_mean"]) == (2, 2, 1.0, 0.8)
    assert (idle["distance_m_mean_reached"], idle["time_s_mean_reached"]) == (20.0, 60.0)
    # distance and time are over the runs that reached only, as in the paper's table
    nf = rows["nf"]
    assert (nf["reached"], nf["success_rate"], nf["distance_m_mean_reached"], nf["time_s_mean_reached"]) == \
        (1, 0.5, 40.0, 150.0)
    noisy = rows["idle/realistic"]
    assert noisy["realistic"] and (noisy["runs"], noisy["reached"], noisy["spl_mean"]) == (2, 1, 0.3)
    assert spl_ratios(rows) == {"idle_over_nf": 4.0, "idle_over_oracle": 0.8}


def test_table_i_is_in_the_markdown_and_the_json(records: list[dict], tmp_path: Path) -> None:
    groups = write_summary(records, tmp_path, plots=False)
    doc = json.loads((tmp_path / "summary.json").read_text())
    assert doc["table_i"] == table_i(records) and doc["spl_ratios"] == spl_ratios(table_i(records))
    assert {k: v for k, v in doc.items() if "/" in k} == groups == summary(records)
    md = (tmp_path / "summary.md").read_text()
    assert md == markdown(groups, table_i(records), spl_ratios(table_i(records)))
    assert "| idle | off | 2 | 20.0 | 60.0 | 2/2 (100.0%) | 0.800 |" in md
    assert "| idle | realistic | 2 | 24.0 | 80.0 | 1/2 (50.0%) | 0.300 |" in md
    assert "SPL ratio: IDLE / NF 4.00x, IDLE / oracle 0.80x" in md
    assert not list(tmp_path.glob("*.png"))


def test_a_strategy_with_no_reached_run_has_no_distance_or_time() -> None:
    rows = table_i([record("dev", "cave", 0, "nf", reached=False)])
    assert rows["nf"]["distance_m_mean_reached"] is None and spl_ratios(rows) == {}
    assert "| nf | off | 1 | - | - | 0/1 (0.0%) | 0.000 |" in markdown(summary([]), rows, {})


def test_the_optimal_path_is_the_tasks_optimal_length() -> None:
    """Our planner on the true map against the tasks file's optimal_m (a finer any-angle planner's, with a
    0.30 m disc against our 0.26 m, and our corners eased away from door jambs: within 10 per cent)."""
    world, tasks = load_world("dev", "simple_rooms")
    paths = optimal_paths(world, [{k: v for k, v in t.items() if k != "path"} for t in tasks])  # re-planned
    for task, path in zip(tasks, paths):
        assert path is not None
        assert np.allclose(path[0], task["start"]) and np.allclose(path[-1], task["goal"])
        assert abs(path_length(path) / task["optimal_m"] - 1.0) < 0.10, (task["id"], path_length(path))


def test_overlays_are_written_per_world_from_the_runs_with_a_truth_path(tmp_path: Path) -> None:
    _, tasks = load_world("dev", "simple_rooms")
    drove = lambda t, dx: [[x + dx, y] for x, y in tasks[t]["path"]]  # noqa: E731 - a path near the optimal one
    runs = [record("dev", "simple_rooms", 0, "idle", truth_path=drove(0, 0.0)),
            record("dev", "simple_rooms", 0, "nf", reached=False, truth_path=drove(0, 0.3)),
            record("dev", "simple_rooms", 1, "idle", realistic=True, truth_path=drove(1, -0.2)),
            record("dev", "simple_rooms", 2, "idle"),  # an older record, no truth_path: left out
            record("dev", "not_a_world", 0, "idle", truth_path=[[0.0, 0.0], [1.0, 0.0]]),
            record("dev", "cave", 0, "idle", failed=True)]
    written, problems = write_overlays(runs, tmp_path)
    assert written == [tmp_path / "paths_dev_simple_rooms.png"]
    assert written[0].stat().st_size > 20_000
    assert len(problems) == 1 and "not_a_world" in problems[0]


def test_compare_runs_names_every_difference() -> None:
    a = [record("dev", "cave", 0, "idle"), record("dev", "cave", 1, "idle")]
    assert compare_runs(a, [dict(r) for r in reversed(a)]) == []
    b = [dict(a[0], spl=0.5), record("dev", "cave", 2, "idle")]
    assert compare_runs(a, b) == ["dev|cave|0|idle|0|0: spl 0.8 != 0.5", "dev|cave|1|idle|0|0: only in the first",
                                  "dev|cave|2|idle|0|0: only in the second"]


def test_a_task_that_stores_its_optimal_path_is_drawn_with_that_path() -> None:
    """The overlay's dashed "optimal" line is the path that measured ``optimal_m`` (re-planning it gave
    autolab task 2 a 16.7 m line beside its 15.2 m optimal length)."""
    world, tasks = load_world("dev", "autolab")
    for task, path in zip(tasks, optimal_paths(world, tasks)):
        assert np.array_equal(path, np.asarray(task["path"], dtype=float))
        assert abs(path_length(path) - task["optimal_m"]) < 0.01
