"""Campaigns: many missions (worlds x tasks x strategies x seeds x noise), run on local processes or on a
Ray cluster, one JSON line per run, resumable.

A run is :func:`explorer.lockstep_run.run_task`, the whole stack in lockstep, bagged, and judged on the
emulator's truth as read back from its bag, so the same :class:`RunSpec` gives the same record in a test,
in a local worker or in a Ray task. The bags are deleted after scoring unless ``keep_bags`` names a
directory to keep them in (on the machine that ran them: a Ray worker's own disk).
Worlds come from a directory in the bundled worlds' layout (``worlds.json`` and ``NAME.tasks.json`` beside
``NAME.yaml``), or from the two named sets: ``dev`` (the bundled dev maps) and ``gen[:N]`` (the first N
procedural generalisation buildings, 40 by default). A world that cannot be read (a malformed tasks file,
a yaml with no image) is reported by name and left out; the campaign goes on.

Resuming: the JSON-lines file is read first and every spec whose key it already holds is skipped, so an
interrupted campaign continues where it stopped. A run that raises is recorded as failed, with its error;
a worker process that dies takes its pool with it, so the runs it held are tried once more in a new pool,
and a run that kills a second pool is recorded as failed ("worker died"): never a hang.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import closing
from dataclasses import asdict, dataclass
from pathlib import Path

from explorer.process_memory import release_freed_memory
from p3dx_driver.errors import ConfigError

#: Strategies a campaign may cross: the global layer's own (IDLE, nearest frontier), GDAE's released
#: heuristic (IDLE without the map-information term) and the oracle (IDLE on the true map: the bound on
#: what exploration can reach, :data:`explorer.lockstep_run.ORACLE`).
STRATEGIES = ("idle", "nf", "idle_nomap", "oracle")


class CampaignError(ConfigError):
    """A campaign that cannot start (no world left, a Ray address that does not answer): one line."""


@dataclass(frozen=True, slots=True)
class RunSpec:
    """One mission of a campaign. ``source`` is ``dev``, ``gen`` or a worlds directory's path."""

    source: str
    world: str
    task: int
    strategy: str
    seed: int = 0
    realistic: bool = False
    time_limit_s: float = 600.0

    @property
    def bag_name(self) -> str:
        """The run's bag's name when a campaign keeps bags: source (a directory by its last part), world,
        task, strategy, seed and noise, so no two runs of a campaign share one."""
        return (f"{Path(self.source).name}-{self.world}-task{self.task}-{self.strategy}-seed{self.seed}"
                f"{'-realistic' if self.realistic else ''}")

    @property
    def key(self) -> str:
        """What identifies the run in the results file (the time limit does not: a rerun with another
        limit is the same run)."""
        return f"{self.source}|{self.world}|{self.task}|{self.strategy}|{self.seed}|{int(self.realistic)}"


@dataclass(frozen=True, slots=True)
class WorldEntry:
    source: str
    name: str
    n_tasks: int


# --------------------------------------------------------------------------------------------- worlds
def _dev_dir() -> Path:
    from p3dx_driver.sim.world_spec import BUNDLED_WORLDS

    return BUNDLED_WORLDS


def _tasks_from_file(path: Path) -> list[dict]:
    """The tasks of a ``NAME.tasks.json``; ValueError (with what is wrong) for a malformed one."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path.name}: {exc}") from None
    tasks = doc.get("tasks") if isinstance(doc, dict) else None
    if not isinstance(tasks, list) or not tasks:
        raise ValueError(f"{path.name}: no 'tasks' list")
    for k, t in enumerate(tasks):
        try:
            ok = (len(t["start"]) == 2 and len(t["goal"]) == 2 and float(t["start_yaw"]) == float(t["start_yaw"])
                  and float(t["optimal_m"]) > 0)
        except (KeyError, TypeError, ValueError):
            ok = False
        if not ok:
            raise ValueError(f"{path.name}: task {k} lacks start [x, y], start_yaw, goal [x, y] or a positive optimal_m")
    return [{**t, "id": int(t.get("id", k))} for k, t in enumerate(tasks)]


def _world_dir_entries(directory: Path) -> tuple[list[tuple[str, Path, Path]], list[str]]:
    """(name, yaml, tasks file) of every world a directory's ``worlds.json`` lists, and the problems."""
    index = directory / "worlds.json"
    try:
        doc = json.loads(index.read_text(encoding="utf-8"))
        listed = doc["worlds"]
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError) as exc:
        raise CampaignError(f"{index}: not a worlds index ({exc})") from None
    out, problems = [], []
    for entry in listed:
        name = entry.get("name") if isinstance(entry, dict) else None
        if not isinstance(name, str):
            problems.append(f"{index.name}: an entry without a name, skipped")
            continue
        yaml = directory / entry.get("yaml", f"{name}.yaml")
        tasks = directory / entry.get("tasks", f"{name}.tasks.json")
        out.append((name, yaml, tasks))
    return out, problems


def load_world(source: str, name: str, seed: int = 0):  # type: ignore[no-untyped-def]
    """(World, tasks) of world ``name`` of ``source``; ValueError / ConfigError for one that cannot be read."""
    from explorer.building_tasks import generalisation_world
    from p3dx_driver.sim.map_file import load_map
    from p3dx_driver.sim.world import World

    if source.split(":")[0] == "gen":
        return generalisation_world(name, seed=seed)
    directory = _dev_dir() if source == "dev" else Path(source)
    for entry_name, yaml, tasks in _world_dir_entries(directory)[0]:
        if entry_name == name:
            return World.from_map(load_map(yaml)), _tasks_from_file(tasks)
    raise ValueError(f"{name}: not in {directory / 'worlds.json'}")


def discover(sources: Iterable[str]) -> tuple[list[WorldEntry], list[str]]:
    """Every readable world of ``sources``, and one line for each that is not (left out of the campaign)."""
    from explorer.building_tasks import generalisation_names

    worlds: list[WorldEntry] = []
    problems: list[str] = []
    for source in sources:
        kind, _, count = source.partition(":")
        if kind == "gen":
            n = int(count) if count.isdigit() else 40
            worlds += [WorldEntry("gen", name, 6) for name in generalisation_names(n)]
            continue
        directory = _dev_dir() if source == "dev" else Path(source)
        if not directory.is_dir():
            raise CampaignError(f"{source}: no such worlds directory")
        entries, bad = _world_dir_entries(directory)
        problems += bad
        for name, yaml, tasks_file in entries:
            try:
                if not yaml.is_file():
                    raise ValueError(f"{yaml.name} not found")
                from p3dx_driver.sim.map_file import load_map

                load_map(yaml)  # the image the yaml points at must be there and readable
                tasks = _tasks_from_file(tasks_file)
            except (ValueError, ConfigError, OSError) as exc:
                problems.append(f"world {name} skipped: {exc}")
                continue
            worlds.append(WorldEntry(source, name, len(tasks)))
    return worlds, problems


def plan(worlds: Iterable[WorldEntry], strategies: Iterable[str], seeds: Iterable[int], realistic: Iterable[bool],
         max_tasks: int | None = None, time_limit_s: float = 600.0) -> list[RunSpec]:
    """The cross product, in a stable order (world, task, strategy, seed, noise)."""
    strategies, seeds, realistic = list(strategies), list(seeds), list(realistic)
    bad = [s for s in strategies if s not in STRATEGIES]
    if bad:
        raise CampaignError(f"unknown strategy {bad[0]!r} (known: {', '.join(STRATEGIES)})")
    specs = []
    for w in worlds:
        for task in range(min(w.n_tasks, max_tasks or w.n_tasks)):
            for strategy in strategies:
                for seed in seeds:
                    for noisy in realistic:
                        specs.append(RunSpec(w.source, w.name, task, strategy, seed, noisy, time_limit_s))
    return specs


# --------------------------------------------------------------------------------------------- one run
_CACHE: dict[tuple[str, str, int], tuple] = {}
_POLICY = None


def run_spec(spec: RunSpec, keep_bags: Path | None = None) -> dict:
    """One run's record: the spec's fields and :func:`run_task`'s, or ``failed`` with the error. Never
    raises: whatever goes wrong in a run is that run's result.

    :param keep_bags: keep the run's bag there, as ``keep_bags/<spec.bag_name>``; None deletes it after
        scoring. Not part of the spec: keeping a bag does not change the run.
    """
    global _POLICY
    t0 = time.perf_counter()
    base = {"key": spec.key, **asdict(spec)}
    try:
        from explorer.lockstep_run import run_task
        from explorer.policy.onnx_policy import OnnxPolicy

        if _POLICY is None:
            _POLICY = OnnxPolicy()
        cache_key = (spec.source, spec.world, 0)
        if cache_key not in _CACHE:
            _CACHE.clear()  # one world at a time per worker: a building's ray field is large
            _CACHE[cache_key] = load_world(spec.source, spec.world)
        world, tasks = _CACHE[cache_key]
        task = dict(tasks[spec.task])
        if spec.seed:  # the seed draws the noise: the task id seeds the realistic emulator's streams
            task["id"] = int(task["id"]) + 1_000_003 * spec.seed
        rec = run_task(world, task, spec.strategy, _POLICY, realistic=spec.realistic, time_limit_s=spec.time_limit_s,
                       bag_dir=keep_bags, run_name=spec.bag_name)
        rec.pop("result", None)
        rec["task"] = spec.task
        return {**base, **rec, "failed": False}
    except Exception as exc:  # noqa: BLE001 - a run's failure is its record, never the campaign's end
        return {**base, "failed": True, "error": f"{type(exc).__name__}: {exc}", "reached": False, "spl": 0.0,
                "wall_s": round(time.perf_counter() - t0, 1)}
    finally:
        release_freed_memory()  # a worker runs mission after mission (explorer.process_memory)


# --------------------------------------------------------------------------------------------- running
def done_keys(results: Path) -> set[str]:
    """Keys of the runs a results file already holds (a torn last line, from a kill, is ignored)."""
    keys: set[str] = set()
    if results.exists():
        for line in results.read_text(encoding="utf-8").splitlines():
            try:
                keys.add(json.loads(line)["key"])
            except (json.JSONDecodeError, KeyError, TypeError):
                continue
    return keys


def read_results(results: Path) -> list[dict]:
    out = []
    if results.exists():
        for line in results.read_text(encoding="utf-8").splitlines():
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                continue
    return out


def _worker_init() -> None:
    """A pool worker dies on SIGTERM, as a process should. Forked from a CLI whose SIGTERM handler raises
    KeyboardInterrupt (:func:`p3dx_driver.cli_support.one_line_errors`), it would otherwise catch that in
    the run and carry on, and a stopped campaign would leave its workers running."""
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _local(specs: list[RunSpec], workers: int, keep_bags: Path | None) -> Iterator[dict]:
    """Records as runs finish, on ``workers`` processes; a pool a worker's death broke is replaced."""
    tries = {s.key: 0 for s in specs}
    todo = list(specs)
    while todo:
        with ProcessPoolExecutor(max_workers=max(1, workers), initializer=_worker_init) as pool:
            pending = {pool.submit(run_spec, s, keep_bags): s for s in todo}
            todo = []
            try:
                while pending:
                    finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                    for fut in finished:
                        spec = pending.pop(fut)
                        try:
                            yield fut.result()
                        except BrokenProcessPool:
                            tries[spec.key] += 1
                            if tries[spec.key] >= 2:
                                yield {"key": spec.key, **asdict(spec), "failed": True, "reached": False,
                                       "spl": 0.0, "error": "worker died (its process ended without a result, twice)"}
                            else:
                                todo.append(spec)
            except BaseException:  # stopped (SIGTERM, Ctrl-C) or abandoned: the runs in flight go too
                _stop_workers(pool)
                raise


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """Cancel the queued runs and terminate the workers: leaving the pool's block would otherwise wait for
    every run in flight, up to its full time limit. The executor offers no public way before Python 3.14
    (``terminate_workers``), hence its ``_processes``."""
    workers = list((getattr(pool, "_processes", None) or {}).values())  # shutdown() forgets them
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in workers:
        proc.terminate()


def _probe(address: str) -> None:
    """Fail in seconds, with one line, on a ``host:port`` (or ``ray://host:port``) nobody answers at:
    ``ray.init`` itself retries for minutes."""
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if address in ("local", "auto") or not sep or not port.isdigit():
        return
    try:
        socket.create_connection((host or "127.0.0.1", int(port)), timeout=3.0).close()
    except OSError as exc:
        raise CampaignError(f"Ray cluster at {address} does not answer: {exc.strerror or exc}") from None


def _ray(specs: list[RunSpec], address: str, keep_bags: Path | None, local_cpus: int) -> Iterator[dict]:
    """Records as runs finish, as Ray tasks on the cluster at ``address`` (``local`` starts one here with
    ``local_cpus`` CPUs: as many runs at once as the local pool's workers, so the two compare)."""
    try:
        import ray
    except ImportError:
        raise CampaignError("--ray needs Ray: pip install 'p3dx-explore[cluster]'") from None
    _probe(address)
    try:
        if address == "local":
            ray.init(num_cpus=local_cpus, include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=address, include_dashboard=False, log_to_driver=False)
    except Exception as exc:  # noqa: BLE001 - ray raises ConnectionError, RuntimeError, ...: all one line
        raise CampaignError(f"Ray cluster at {address} does not answer: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None
    try:
        remote = ray.remote(max_retries=1)(run_spec)
        refs = {remote.remote(s, keep_bags): s for s in specs}
        while refs:
            ready, _ = ray.wait(list(refs), num_returns=1)
            for ref in ready:
                spec = refs.pop(ref)
                try:
                    yield ray.get(ref)
                except Exception as exc:  # noqa: BLE001 - a worker that died: a failed run
                    yield {"key": spec.key, **asdict(spec), "failed": True, "reached": False, "spl": 0.0,
                           "error": f"worker died: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"}
    finally:
        ray.shutdown()


def run_campaign(specs: list[RunSpec], results: Path, *, workers: int | None = None, ray_address: str | None = None,
                 on_record: Callable[[dict, int, int], None] | None = None,
                 keep_bags: Path | None = None) -> list[dict]:
    """Run every spec not already in ``results`` and append one JSON line per run as it finishes (flushed,
    so a kill loses only the runs in flight); returns every record in the file.

    :param keep_bags: keep every run's bag in this directory (see :func:`run_spec`); None keeps none.
    """
    done = done_keys(results)
    todo = [s for s in specs if s.key not in done]
    results.parent.mkdir(parents=True, exist_ok=True)
    workers = workers or os.cpu_count() or 1
    stream = _ray(todo, ray_address, keep_bags, workers) if ray_address else _local(todo, workers, keep_bags)
    with results.open("a", encoding="utf-8") as out, closing(stream):  # a failed write stops the workers too
        for k, rec in enumerate(stream, 1):
            out.write(json.dumps(rec) + "\n")
            out.flush()
            if on_record is not None:
                on_record(rec, k, len(todo))
    wanted = {s.key for s in specs}
    return [r for r in read_results(results) if r.get("key") in wanted]
