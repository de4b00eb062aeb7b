"""Navigation tasks for a world, in the ``NAME.tasks.json`` format of the bundled dev worlds (``p3dx_driver/sim/worlds``), and world sets on disk.

A task is a start pose and a goal. Its ``optimal_m`` is the length of the path *our* planner
(:func:`explorer.planning.path.plan`, default :class:`PlannerParams` but for the single-level, shortest
search pulled whole, ``coarse_factor=0, pull_horizon_m=inf``) finds on the true map with every cell known, so a mission's SPL is measured against what this stack's own planner could do with perfect
knowledge; the planner's defaults are read at call time, never copied, so tasks follow the planner when its
resolution or radius change. Endpoints keep 0.45 m from walls, so the P3-DX fits at any heading (the
footprint's rear corners are 0.37 m from the turning centre), and 0.5 m from the area a person walks, so a
task never starts or ends in a collision. About two thirds of the tasks are "blocked" (the straight line is
at least 1.3 times shorter than the path) where the world allows, as in the bundled dev worlds.

The generalisation set (:func:`generalisation_set`) uses building seeds from 7 000 000, a range no training
run uses (training: ``seed * 100_000 + k`` for seeds < 10; validation from 5 000 000, evaluation from
9 000 000). To put it on disk::

    write_world_set(out, [(name, world) for name, world, _ in generalisation_set()], 6, seed=0)
"""

from __future__ import annotations

import json
import math
import re
import zlib
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from scipy.ndimage import label

from explorer.mapping.occupancy import MapperParams, OccupancyGrid
from explorer.planning.path import Costmap, PlannerParams, build_costmap, plan, segments_clear
from p3dx_driver.sim.buildings import generalisation_building
from p3dx_driver.sim.map_file import save_map
from p3dx_driver.sim.world import World, centre_clearance

#: First building seed of the generalisation set; disjoint from training, validation and evaluation seeds.
GENERALISATION_SEED_BASE = 7_000_000
_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")


@dataclass(frozen=True)
class TaskParams:
    """Task selection.

    :ivar endpoint_clearance_m: start and goal keep this from every wall (m): the P3-DX's rear corners are
        0.37 m from its turning centre, plus a margin, so it can turn in place there.
    :ivar person_gap_m: start and goal keep this from the area a person's disc sweeps (m).
    :ivar blocked_ratio: a task is blocked when optimal / straight >= this (the bundled dev worlds: 1.3).
    :ivar blocked_share: wanted share of blocked tasks (the bundled dev worlds: 4 of 6).
    :ivar tries_per_task: candidate starts drawn per wanted task before giving up on the quota.
    :ivar goals_per_try: goals drawn per start; the first of the wanted kind is planned.
    """

    endpoint_clearance_m: float = 0.45
    person_gap_m: float = 0.5
    blocked_ratio: float = 1.3
    blocked_share: float = 2.0 / 3.0
    tries_per_task: int = 40
    goals_per_try: int = 64


def reference_planner() -> PlannerParams:
    """The planner that measures ``optimal_m``: today's defaults, but the single-level search pulled whole
    (the mission's two-level search and pull horizon trade a little length for bounded time)."""
    return PlannerParams(coarse_factor=0, pull_horizon_m=math.inf)


def true_grid(world: World) -> OccupancyGrid:
    """The world's static map as a fully known mapper grid (occupied and free at their clamps)."""
    m = world.static_map
    return OccupancyGrid.from_occupancy_map(m, MapperParams(resolution=m.resolution))


def length_window(world: World) -> tuple[float, float]:
    """The default task length window (m): the bundled dev worlds' 15-60 m, shrunk for a small world to 0.3-1.5
    times the diagonal of its free space's bounding box."""
    m = world.static_map
    cells = np.argwhere(m.free_mask)
    diagonal = float(np.hypot(*(cells.max(axis=0) - cells.min(axis=0) + 1))) * m.resolution
    return min(15.0, 0.3 * diagonal), min(60.0, 1.5 * diagonal)


def endpoints(world: World, params: TaskParams = TaskParams()) -> np.ndarray:
    """World centres (N, 2) of the cells a task may start or end on: wall clearance and people gap kept."""
    m = world.static_map
    clear = centre_clearance(m.occupied_mask) * m.resolution >= params.endpoint_clearance_m
    xy = m.cell_to_world(np.argwhere(clear))
    keep = np.ones(len(xy), dtype=bool)
    for person in world.people:
        a, b = person.path[:-1], person.path[1:]
        d = b - a
        t = np.clip(((xy[:, None, :] - a) * d).sum(-1) / np.maximum((d * d).sum(-1), 1e-12), 0.0, 1.0)
        gap = np.hypot(*(xy[:, None, :] - (a + t[..., None] * d)).transpose(2, 0, 1)).min(axis=1)
        keep &= gap - person.radius >= params.person_gap_m
    return xy[keep]


def make_tasks(world: World, n: int, seed: int, *, min_length_m: float, max_length_m: float,
               params: TaskParams = TaskParams()) -> list[dict]:
    """Up to ``n`` tasks whose planned length lies in [min_length_m, max_length_m], as the bundled tasks files hold them:
    id, start [x, y], start_yaw, goal [x, y], straight_m, optimal_m, ratio, blocked, path (corners, start
    and goal included). Deterministic for a world and seed.

    Blocked candidates are drawn among goals the straight line does not reach, open ones among goals it
    does (a robot-wide segment test), so the quota is met without planning every pair; a kind the world
    cannot supply is made up with the other. Fewer than ``n`` only when the world has too few pairs in the
    window that the planner connects.
    """
    rng = np.random.default_rng(seed)
    planner = reference_planner()
    costmap = build_costmap(true_grid(world), planner)
    pool = endpoints(world, params)
    cells = costmap.to_cell(pool)
    inside = costmap.inside(cells)
    pool, cells = pool[inside], cells[inside]
    free = ~costmap.blocked[cells[:, 0], cells[:, 1]]
    pool, cells = pool[free], cells[free]
    # the planner's own connected pieces (8-connected, as its A*): no search between two of them
    piece = label(~costmap.blocked, structure=np.ones((3, 3), dtype=bool))[0][cells[:, 0], cells[:, 1]]
    want_blocked = round(n * params.blocked_share)
    found: dict[bool, list[dict]] = {True: [], False: []}
    tried: set[tuple[int, int]] = set()
    for attempt in range(params.tries_per_task * n):
        if len(pool) < 2 or (len(found[True]) >= want_blocked and len(found[False]) >= n - want_blocked):
            break
        want_open = len(found[False]) < n - want_blocked and (attempt % 2 or len(found[True]) >= want_blocked)
        i = int(rng.integers(len(pool)))
        js = rng.integers(len(pool), size=params.goals_per_try)
        straight = np.hypot(*(pool[js] - pool[i]).T)
        # a blocked task's straight line may be far shorter than its path (two rooms either side of a wall)
        low = min_length_m if want_open else max(2.0, 0.25 * min_length_m)
        js = js[(piece[js] == piece[i]) & (straight >= low) & (straight <= max_length_m)]
        if len(js) == 0:
            continue
        sight = segments_clear(costmap, np.repeat(pool[i][None], len(js), axis=0), pool[js], known_only=False)
        js = js[sight == want_open]
        if len(js) == 0 or (i, int(js[0])) in tried:
            continue
        j = int(js[0])
        tried.add((i, j))
        task = _task(costmap, planner, pool[i], pool[j], float(rng.uniform(-math.pi, math.pi)), params)
        if task is not None and min_length_m <= task["optimal_m"] <= max_length_m:
            found[task["blocked"]].append(task)
    blocked = found[True][:want_blocked]
    chosen = blocked + found[False][:n - len(blocked)]
    chosen += found[True][len(blocked):len(blocked) + n - len(chosen)]
    order = rng.permutation(len(chosen))
    return [{"id": k, **chosen[int(o)]} for k, o in enumerate(order)]


def _task(costmap: Costmap, planner: PlannerParams, start: np.ndarray, goal: np.ndarray, yaw: float,
          params: TaskParams) -> dict | None:
    """One task dict (without id) from a planned path, or None when the planner finds none.

    The planner may end at the goal's planning cell centre; the path is then closed with a hop to the
    goal (it has ``endpoint_clearance_m``), so every path runs start to goal and optimal >= straight.
    """
    path = plan(costmap, start, goal, planner)
    if path is None:
        return None
    corners = path.waypoints
    if not np.allclose(corners[-1], goal):
        corners = np.concatenate([corners, goal[None]])
    corners = np.round(corners, 3)
    straight = round(float(np.hypot(*(corners[-1] - corners[0]))), 3)
    # a straight path's legs can sum a float ulp short of the direct distance
    optimal = max(round(float(np.hypot(*np.diff(corners, axis=0).T).sum()), 3), straight)
    ratio = round(optimal / straight, 3)
    return {"start": [round(float(v), 3) for v in start], "start_yaw": round(yaw, 4),
            "goal": [round(float(v), 3) for v in goal], "straight_m": straight, "optimal_m": optimal,
            "ratio": ratio, "blocked": ratio >= params.blocked_ratio, "path": corners.tolist()}


def task_seed(seed: int, name: str) -> int:
    """The task seed of world ``name`` in a set drawn with ``seed``: by name, so a world's tasks do not
    depend on where it stands in the list."""
    return int(np.random.SeedSequence([seed, zlib.crc32(name.encode())]).generate_state(1)[0])


def write_world_set(out_dir: str | Path, worlds: list[tuple[str, World]], tasks_per_world: int, seed: int, *,
                    set_name: str = "generalisation", params: TaskParams = TaskParams()) -> Path:
    """Write each world as ``NAME.yaml`` + ``NAME.pgm`` (map_server, trinary) + ``NAME.tasks.json``, and a
    ``worlds.json`` index, in the layout of the bundled dev worlds; returns the index's path.

    Task lengths follow :func:`length_window`. The people, which a map file cannot hold, are listed in the
    index entry (path, speed, radius, phase) so a loader can put them back.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    planner = reference_planner()
    entries = []
    for name, world in worlds:
        if not _NAME.match(name):
            raise ValueError(f"world name {name!r} is not a plain file stem")
        m = world.static_map
        yaml_path, pgm_path = save_map(out / name, m)
        lo, hi = length_window(world)
        tasks = make_tasks(world, tasks_per_world, task_seed(seed, name), min_length_m=lo, max_length_m=hi,
                           params=params)
        doc = {"world": name, "yaml": yaml_path.name, "robot_radius_m": planner.robot_radius,
               "endpoint_clearance_m": params.endpoint_clearance_m,
               "planner": "explorer.planning.path.plan on the true map, every cell known",
               "planner_params": asdict(planner),
               "selection": {"seed": task_seed(seed, name), "length_window_m": [round(lo, 3), round(hi, 3)],
                             **asdict(params)},
               "tasks": tasks}
        tasks_name = f"{name}.tasks.json"
        (out / tasks_name).write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
        h, w = m.shape
        entries.append({
            "name": name, "set": set_name,
            "world_size_m": [round(w * m.resolution, 3), round(h * m.resolution, 3)], "cells": [w, h],
            "resolution": m.resolution, "origin": list(m.origin),
            "free_area_m2": round(float(m.free_mask.sum()) * m.resolution**2, 2),
            "yaml": yaml_path.name, "pgm": pgm_path.name, "tasks": tasks_name,
            "people": [{"path": np.round(p.path, 3).tolist(), "speed": round(p.speed, 3), "radius": p.radius,
                        "phase": round(p.phase, 3)} for p in world.people],
        })
    index = out / "worlds.json"
    index.write_text(json.dumps({"resolution": entries[0]["resolution"] if entries else None,
                                 "robot_radius_m": planner.robot_radius, "worlds": entries}, indent=1) + "\n",
                     encoding="utf-8")
    return index


def generalisation_names(n: int = 40) -> list[str]:
    """Names of the first ``n`` buildings of the generalisation set (seeds ``GENERALISATION_SEED_BASE + k``)."""
    return [f"building_{GENERALISATION_SEED_BASE + k}" for k in range(n)]


def generalisation_world(name: str, tasks_per_world: int = 6, *, seed: int = 0) -> tuple[World, list[dict]]:
    """The building ``name`` of :func:`generalisation_names` and its tasks, as :func:`write_world_set`
    writes them for the same ``seed``; one building alone, so a worker needs only its own.

    :raises ValueError: for a name that is not ``building_SEED``.
    """
    prefix = "building_"
    if not name.startswith(prefix) or not name[len(prefix):].isdigit():
        raise ValueError(f"{name!r} is not a generalisation building (building_SEED)")
    world = generalisation_building(int(name[len(prefix):]))
    lo, hi = length_window(world)
    return world, make_tasks(world, tasks_per_world, task_seed(seed, name), min_length_m=lo, max_length_m=hi)


def generalisation_set(n: int = 40, tasks_per_world: int = 6, *,
                       seed: int = 0) -> Iterator[tuple[str, World, list[dict]]]:
    """``(name, world, tasks)`` for the buildings at seeds ``GENERALISATION_SEED_BASE + k``, k < n; the
    tasks are the ones :func:`write_world_set` writes for the same ``seed``."""
    for name in generalisation_names(n):
        yield (name, *generalisation_world(name, tasks_per_world, seed=seed))
