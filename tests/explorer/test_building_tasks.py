"""Building tasks: optimal lengths from our planner on the true map, collision-free paths, endpoints with
room to turn and away from people, the blocked quota, and world sets on disk in the bundled worlds' layout."""

from __future__ import annotations

import json
from functools import lru_cache

import numpy as np
import pytest

from explorer.building_tasks import (
    GENERALISATION_SEED_BASE,
    TaskParams,
    generalisation_set,
    length_window,
    make_tasks,
    task_seed,
    write_world_set,
)
from explorer.train.config import EVAL_SEED_BASE, VAL_SEED_BASE
from p3dx_driver.sim.buildings import generalisation_building, training_building
from p3dx_driver.sim.map_file import load_map
from p3dx_driver.sim.world import World, centre_clearance

KEYS = {"id", "start", "start_yaw", "goal", "straight_m", "optimal_m", "ratio", "blocked", "path"}


@lru_cache(maxsize=None)
def _world(kind: str) -> World:
    return training_building(4) if kind == "training" else generalisation_building(GENERALISATION_SEED_BASE + 1)


@lru_cache(maxsize=None)
def _tasks(kind: str) -> tuple[dict, ...]:
    world = _world(kind)
    lo, hi = length_window(world)
    return tuple(make_tasks(world, 6, 3, min_length_m=lo, max_length_m=hi))


@pytest.mark.parametrize("kind", ["training", "generalisation"])
def test_tasks_are_planned_collision_free_paths(kind: str) -> None:
    world, tasks = _world(kind), _tasks(kind)
    lo, hi = length_window(world)
    assert len(tasks) == 6
    assert [t["id"] for t in tasks] == list(range(6))
    for t in tasks:
        assert set(t) == KEYS
        path = np.array(t["path"])
        assert np.allclose(path[0], t["start"]) and np.allclose(path[-1], t["goal"])
        assert t["optimal_m"] >= t["straight_m"] > 0
        assert t["optimal_m"] == pytest.approx(np.hypot(*np.diff(path, axis=0).T).sum(), abs=2e-3)
        assert t["straight_m"] == pytest.approx(np.hypot(*np.subtract(t["goal"], t["start"])), abs=2e-3)
        assert lo <= t["optimal_m"] <= hi
        assert t["ratio"] == pytest.approx(t["optimal_m"] / t["straight_m"], abs=1e-3)
        assert t["blocked"] == (t["ratio"] >= 1.3)
        assert -np.pi <= t["start_yaw"] <= np.pi
        # the P3-DX's width (0.425 m) passes along every leg without touching a wall
        assert (world.sweep(path[:-1], path[1:], 0.2125, dynamic=False) == 1.0).all()


@pytest.mark.parametrize("kind", ["training", "generalisation"])
def test_endpoints_have_room_to_turn_and_keep_away_from_people(kind: str) -> None:
    world, tasks = _world(kind), _tasks(kind)
    m = world.static_map
    clearance = centre_clearance(m.occupied_mask) * m.resolution
    for t in tasks:
        for xy in (t["start"], t["goal"]):
            iy, ix = m.world_to_cell(np.array(xy))
            assert clearance[iy, ix] >= 0.45
            for person in world.people:
                a, b = person.path[0], person.path[-1]  # world.py's walkers walk straight
                s = np.clip(np.dot(np.subtract(xy, a), b - a) / max(np.dot(b - a, b - a), 1e-12), 0.0, 1.0)
                assert np.hypot(*(np.subtract(xy, a) - s * (b - a))) - person.radius >= 0.5 - 1e-9


def test_about_two_thirds_are_blocked_where_the_building_allows() -> None:
    assert sum(t["blocked"] for t in _tasks("generalisation")) == 4
    assert sum(not t["blocked"] for t in _tasks("generalisation")) == 2


def test_tasks_are_deterministic() -> None:
    world = _world("training")
    lo, hi = length_window(world)
    assert make_tasks(world, 6, 3, min_length_m=lo, max_length_m=hi) == list(_tasks("training"))
    assert make_tasks(world, 6, 4, min_length_m=lo, max_length_m=hi) != list(_tasks("training"))


def test_an_impossible_window_gives_no_tasks() -> None:
    assert make_tasks(_world("training"), 3, 0, min_length_m=500.0, max_length_m=600.0,
                      params=TaskParams(tries_per_task=5)) == []


def test_world_set_round_trips_through_the_shared_layout(tmp_path) -> None:
    worlds = [("office_a", training_building(1)), ("office_b", training_building(2))]
    index = write_world_set(tmp_path, worlds, 3, seed=5)
    doc = json.loads(index.read_text())
    assert [w["name"] for w in doc["worlds"]] == ["office_a", "office_b"]
    for (name, world), entry in zip(worlds, doc["worlds"]):
        loaded = load_map(tmp_path / entry["yaml"])
        np.testing.assert_array_equal(loaded.occupancy, world.static_map.occupancy)
        assert loaded.origin == world.static_map.origin
        assert (tmp_path / entry["pgm"]).read_bytes()[:2] == b"P5"
        tasks = json.loads((tmp_path / entry["tasks"]).read_text())
        assert tasks["world"] == name and tasks["yaml"] == f"{name}.yaml"
        lo, hi = length_window(world)
        assert tasks["tasks"] == make_tasks(world, 3, task_seed(5, name), min_length_m=lo, max_length_m=hi)
        assert len(entry["people"]) == len(world.people)
        for p, q in zip(entry["people"], world.people):
            np.testing.assert_allclose(p["path"], q.path, atol=1e-3)
    with pytest.raises(ValueError):
        write_world_set(tmp_path, [("../escape", training_building(1))], 1, seed=0)


def test_generalisation_set_uses_unused_seeds_and_matches_what_is_written(tmp_path) -> None:
    # training: seed * 100_000 + k for seeds < 10; validation VAL_SEED_BASE + seed * 1000 + k; evaluation above
    assert 10 * 100_000 <= VAL_SEED_BASE + 10 * 1000 <= GENERALISATION_SEED_BASE
    assert GENERALISATION_SEED_BASE + 40 <= EVAL_SEED_BASE
    (name, world, tasks), = list(generalisation_set(1, 2))
    assert name == f"building_{GENERALISATION_SEED_BASE}"
    assert len(tasks) == 2
    write_world_set(tmp_path, [(name, world)], 2, seed=0)
    assert json.loads((tmp_path / f"{name}.tasks.json").read_text())["tasks"] == tasks
