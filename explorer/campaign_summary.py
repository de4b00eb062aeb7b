"""A campaign's figures: success, SPL, honesty counts and cycle figures per group of runs, the seed
paper's Table I rows (distance, time, success per strategy, with SPL beside them), and the files a
campaign leaves: a Markdown and a JSON summary, a PNG of SPL by world and strategy, and one PNG per world
with every task's optimal path and the paths the strategies drove.

Pure functions over the run records of :mod:`explorer.campaign`, plus the writers at the edge
(:func:`write_summary`, :func:`write_overlays`). Failed runs (the run raised, or its worker died) count as
not reached with SPL 0, and are counted apart.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from explorer.campaign import STRATEGIES

#: Fields that must agree, run for run, between two campaigns of the same specs (local and Ray, say).
SAME_RUN_FIELDS = ("reached", "spl", "path_m")


def _mean(values: Iterable[float]) -> float | None:
    v = [float(x) for x in values if x is not None]
    return round(float(np.mean(v)), 3) if v else None


def summarise(rs: list[dict]) -> dict:
    """Success, SPL, collisions, honesty counts and cycle figures over a list of runs."""
    ok = [r for r in rs if not r.get("failed")]
    reached = [r for r in ok if r["reached"]]
    cycles = [r["cycle_p99_ms"] for r in ok if r.get("cycle_p99_ms") is not None]
    speeds = [r["robot_time_s"] / r["wall_s"] for r in ok if r.get("wall_s")]
    return {
        "runs": len(rs),
        "failed": len(rs) - len(ok),
        "reached": len(reached),
        "success_rate": round(len(reached) / len(rs), 3) if rs else None,
        "spl_mean": round(float(np.mean([r["spl"] for r in rs])), 3) if rs else None,
        "collisions_total": int(sum(r.get("collisions", 0) for r in ok)),
        "false_reached": int(sum(bool(r.get("false_reached")) for r in ok)),
        "unconfirmed": int(sum(r.get("outcome") == "unconfirmed" for r in ok)),
        "unreachable_with_frontier_left": int(sum(bool(r.get("unreachable_with_frontier_left")) for r in ok)),
        # Table I of the seed paper: distance and time of the runs that reached, beside the success
        "distance_m_mean_reached": _mean(r["path_m"] for r in reached),
        "time_s_mean_reached": _mean(r["robot_time_s"] for r in reached),
        "ape_rmse_pct_max": max((r["ape_rmse_pct"] for r in ok if r.get("ape_rmse_pct") is not None), default=None),
        "cycle_median_ms_median": round(float(np.median([r["cycle_median_ms"] for r in ok if r.get("cycle_median_ms")])), 3)
        if any(r.get("cycle_median_ms") for r in ok) else None,
        "cycle_p99_ms_worst": round(float(max(cycles)), 3) if cycles else None,
        "cycle_total_p99_ms_worst": round(float(max((r.get("cycle_total_p99_ms") or 0.0) for r in ok)), 3) if ok else None,
        "realtime_factor_median": round(float(np.median(speeds)), 1) if speeds else None,
    }


def group_key(r: dict) -> str:
    return f"{r['source']}/{r['strategy']}" + ("/realistic" if r.get("realistic") else "")


def summary(records: list[dict]) -> dict:
    """Per group (source, strategy, noise): :func:`summarise` plus SPL by world; IDLE's SPL over NF's."""
    out: dict[str, dict] = {}
    for key in sorted({group_key(r) for r in records}):
        rs = [r for r in records if group_key(r) == key]
        s = summarise(rs)
        s["spl_by_world"] = {w: round(float(np.mean([r["spl"] for r in rs if r["world"] == w])), 3)
                             for w in dict.fromkeys(r["world"] for r in rs)}
        out[key] = s
    for key in list(out):
        if "/idle" in key and "/idle_nomap" not in key:
            nf = out.get(key.replace("/idle", "/nf"))
            if nf and nf["spl_mean"]:
                out[key]["idle_over_nf_spl"] = round(out[key]["spl_mean"] / nf["spl_mean"], 2)
    return out


def _table_key(r: dict) -> str:
    """A Table I row: strategy and noise only, so dev, gen and directories pool as the paper's one table."""
    return r["strategy"] + ("/realistic" if r.get("realistic") else "")


def _strategy_order(key: str) -> tuple:
    """Noise-free rows first, then the campaign's strategy order (unknown strategies last, by name)."""
    strategy, _, noise = key.partition("/")
    known = STRATEGIES.index(strategy) if strategy in STRATEGIES else len(STRATEGIES)
    return bool(noise), known, strategy


def table_i(records: list[dict]) -> dict[str, dict]:
    """The seed paper's Table I (GDAE, Cimurs et al., RA-L 2022): per strategy and noise setting, pooled
    over every source and world, the mean distance and time of the runs that reached, the success count
    and rate, and SPL beside them (the paper has none; it is what the campaign is judged on)."""
    rows: dict[str, dict] = {}
    for key in sorted({_table_key(r) for r in records}, key=_strategy_order):
        rs = [r for r in records if _table_key(r) == key]
        s = summarise(rs)
        rows[key] = {"strategy": rs[0]["strategy"], "realistic": bool(rs[0].get("realistic")), "runs": s["runs"],
                     "distance_m_mean_reached": s["distance_m_mean_reached"],
                     "time_s_mean_reached": s["time_s_mean_reached"], "reached": s["reached"],
                     "success_rate": s["success_rate"], "spl_mean": s["spl_mean"]}
    return rows


def spl_ratios(rows: dict[str, dict]) -> dict[str, float]:
    """IDLE's SPL over NF's and over the oracle's, per noise setting, where both rows are there and the
    denominator is not 0 (an oracle ratio near 1 says the exploration costs little over knowing the map)."""
    out = {}
    for noise in ("", "/realistic"):
        idle = rows.get("idle" + noise)
        for other in ("nf", "oracle"):
            base = rows.get(other + noise)
            if idle and base and base["spl_mean"]:
                out[f"idle_over_{other}{noise}"] = round(idle["spl_mean"] / base["spl_mean"], 2)
    return out


def _cell(value: float | None) -> str:
    """A table cell; "-" where no run reached, so there is no distance or time to average."""
    return "-" if value is None else str(value)


def table_i_markdown(rows: dict[str, dict], ratios: dict[str, float]) -> list[str]:
    """Table I as Markdown lines, then the SPL ratios as one line."""
    lines = ["## Table I (Cimurs et al., RA-L 2022), with SPL", "",
             "Distance and time are means over the runs that reached the goal.", "",
             "| strategy | noise | runs | avg. distance (m) | avg. time (s) | success | SPL |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for row in rows.values():
        lines.append(f"| {row['strategy']} | {'realistic' if row['realistic'] else 'off'} | {row['runs']} | "
                     f"{_cell(row['distance_m_mean_reached'])} | {_cell(row['time_s_mean_reached'])} | "
                     f"{row['reached']}/{row['runs']} ({row['success_rate']:.1%}) | {row['spl_mean']:.3f} |")
    if ratios:
        lines += ["", "SPL ratio: " + ", ".join(f"{_ratio_label(k)} {v:.2f}x" for k, v in ratios.items())]
    return lines + [""]


def _ratio_label(key: str) -> str:
    """``idle_over_nf/realistic`` -> ``IDLE / NF (realistic)``."""
    other, _, noise = key.removeprefix("idle_over_").partition("/")
    return f"IDLE / {'NF' if other == 'nf' else other}" + (" (realistic)" if noise else "")


def markdown(groups: dict, rows: dict[str, dict], ratios: dict[str, float]) -> str:
    """The summary as Markdown: Table I (distance, time, success per strategy, SPL beside it), then per
    group the honesty counts, and SPL per world."""
    lines = ["# Campaign summary", "", *table_i_markdown(rows, ratios), "## Per group", "",
             "| group | runs | reached | success | SPL | distance (m, reached) | time (s, reached) | collisions | false reached | unconfirmed | failed |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for key, s in groups.items():
        lines.append(f"| {key} | {s['runs']} | {s['reached']} | {s['success_rate']:.1%} | {s['spl_mean']:.3f} | "
                     f"{_cell(s['distance_m_mean_reached'])} | {_cell(s['time_s_mean_reached'])} | "
                     f"{s['collisions_total']} | {s['false_reached']} | {s['unconfirmed']} | {s['failed']} |")
    lines += ["", "## SPL by world", ""]
    worlds = list(dict.fromkeys(w for s in groups.values() for w in s["spl_by_world"]))
    lines += ["| world | " + " | ".join(groups) + " |", "| --- |" + " --- |" * len(groups)]
    for w in worlds:
        lines.append(f"| {w} | " + " | ".join(f"{s['spl_by_world'].get(w, float('nan')):.3f}" for s in groups.values()) + " |")
    return "\n".join(lines) + "\n"


def _pyplot():  # type: ignore[no-untyped-def]
    """matplotlib's pyplot on the Agg backend: campaigns run headless (CI, cluster heads, ssh)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_spl(groups: dict, path: Path) -> None:
    """Bars of SPL by world, one colour per group."""
    plt = _pyplot()
    worlds = list(dict.fromkeys(w for s in groups.values() for w in s["spl_by_world"]))
    fig, ax = plt.subplots(figsize=(max(6.0, 0.45 * len(worlds) * max(1, len(groups))), 4.0))
    width = 0.8 / max(1, len(groups))
    for k, (key, s) in enumerate(groups.items()):
        ax.bar(np.arange(len(worlds)) + k * width, [s["spl_by_world"].get(w, 0.0) for w in worlds], width, label=key)
    ax.set_xticks(np.arange(len(worlds)) + 0.4 - width / 2, worlds, rotation=60, ha="right", fontsize=7)
    ax.set_ylabel("SPL")
    ax.set_ylim(0, 1)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


# --------------------------------------------------------------------------------------------- path overlays
def optimal_paths(world, tasks: list[dict]) -> list[np.ndarray | None]:  # type: ignore[no-untyped-def]
    """Per task, the path (N, 2) that measured its ``optimal_m``: the task's own ``path`` when it has one
    (the bundled dev tasks' came from a finer any-angle planner; generated tasks store our planner's),
    else the path our planner finds on the true map with every cell known, start to goal, as
    :mod:`explorer.building_tasks` measures ``optimal_m``; None where it finds none."""
    from explorer.building_tasks import reference_planner, true_grid
    from explorer.planning.path import build_costmap, plan

    out: list[np.ndarray | None] = []
    costmap = params = None
    for task in tasks:
        if "path" in task:
            out.append(np.asarray(task["path"], dtype=float))
            continue
        if costmap is None:
            params = reference_planner()
            costmap = build_costmap(true_grid(world), params)
        goal = np.asarray(task["goal"], dtype=float)
        path = plan(costmap, np.asarray(task["start"], dtype=float), goal, params)
        if path is None:
            out.append(None)
            continue
        # the planner may stop at the goal's planning cell centre: close the path with the hop to the goal
        pts = path.waypoints if np.allclose(path.waypoints[-1], goal) else np.vstack([path.waypoints, goal])
        out.append(pts)
    return out


def path_length(points: np.ndarray) -> float:
    """Length (m) of a polyline (N, 2): the optimal path's, to set beside the task's ``optimal_m``."""
    return float(np.hypot(*np.diff(np.asarray(points, dtype=float), axis=0).T).sum()) if len(points) > 1 else 0.0


def plot_paths(world, tasks: list[dict], runs: list[dict], path: Path) -> None:  # type: ignore[no-untyped-def]
    """One world's figure: per task that has runs, the true map, the optimal path (dashed black), each
    strategy's driven paths (every seed, one colour per strategy; dotted with the realistic emulator), start
    and goal."""
    plt = _pyplot()
    m = world.static_map
    h, w = m.shape
    extent = (m.origin[0], m.origin[0] + w * m.resolution, m.origin[1], m.origin[1] + h * m.resolution)
    task_ids = sorted({r["task"] for r in runs})
    strategies = sorted({r["strategy"] for r in runs}, key=_strategy_order)
    colours = {s: plt.get_cmap("tab10")(k % 10) for k, s in enumerate(strategies)}
    optimal = optimal_paths(world, [tasks[t] for t in task_ids])
    cols = min(3, len(task_ids))
    rows = -(-len(task_ids) // cols)
    aspect = h / w
    fig, axes = plt.subplots(rows, cols, figsize=(4.5 * cols, 4.5 * aspect * rows + 0.6), squeeze=False)
    for ax in axes.flat[len(task_ids):]:
        ax.axis("off")
    for ax, t, best in zip(axes.flat, task_ids, optimal):
        task = tasks[t]
        ax.imshow(m.occupied_mask, cmap="gray_r", origin="lower", extent=extent, vmin=0, vmax=1.4,
                  interpolation="nearest")
        if best is not None:
            ax.plot(*best.T, "k--", lw=1.2, label=f"optimal {path_length(best):.1f} m")
        for strategy in strategies:
            mine = [r for r in runs if r["task"] == t and r["strategy"] == strategy]
            for k, r in enumerate(mine):
                ax.plot(*np.asarray(r["truth_path"], dtype=float).T, color=colours[strategy], lw=1.0, alpha=0.8,
                        ls=":" if r.get("realistic") else "-",
                        label=f"{strategy} ({sum(bool(x['reached']) for x in mine)}/{len(mine)} reached)"
                        if k == 0 else None)
        ax.plot(*task["start"], "o", color="tab:green", ms=7, mec="k", label="start")
        ax.plot(*task["goal"], "*", color="tab:red", ms=12, mec="k", label="goal")
        ax.set_title(f"task {t} (optimal_m {task['optimal_m']:.1f} m)", fontsize=8)
        ax.tick_params(labelsize=6)
        ax.legend(fontsize=6, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _slug(text: str) -> str:
    """``text`` as a safe file-name part (a worlds directory's name may hold anything)."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "world"


def overlay_name(source: str, world: str) -> str:
    """``paths_<source>_<world>.png``: a directory source by its folder name, so dev, gen and a directory
    holding a world of the same name do not overwrite each other."""
    return f"paths_{_slug(Path(source).name if source not in ('dev', 'gen') else source)}_{_slug(world)}.png"


def write_overlays(records: list[dict], out_dir: Path) -> tuple[list[Path], list[str]]:
    """One PNG per world in ``out_dir`` (:func:`plot_paths`) from the records that carry a ``truth_path``
    (older records, and failed runs, have none and are left out); returns the files written and one line
    per world left out because it could not be loaded."""
    from explorer.campaign import load_world
    from p3dx_driver.errors import ConfigError

    with_path = [r for r in records if r.get("truth_path") and not r.get("failed")]
    written, problems = [], []
    for source, name in dict.fromkeys((r["source"], r["world"]) for r in with_path):
        try:
            world, tasks = load_world(source, name)
        except (ValueError, ConfigError, OSError) as exc:
            problems.append(f"no path overlay for world {name}: {exc}")
            continue
        runs = [r for r in with_path if (r["source"], r["world"]) == (source, name) and r["task"] < len(tasks)]
        if runs:
            out_dir.mkdir(parents=True, exist_ok=True)
            written.append(out_dir / overlay_name(source, name))
            plot_paths(world, tasks, runs, written[-1])
    return written, problems


# --------------------------------------------------------------------------------------------- comparing
def compare_runs(a: list[dict], b: list[dict], fields: Iterable[str] = SAME_RUN_FIELDS) -> list[str]:
    """One line per difference between two campaigns' records, matched by run key: a run only one holds,
    or a field in ``fields`` that differs. Empty when they agree run for run (the same specs on local
    workers and on Ray must)."""
    fields = list(fields)
    by_a, by_b = {r["key"]: r for r in a}, {r["key"]: r for r in b}
    lines = [f"{k}: only in the first" for k in by_a if k not in by_b]
    lines += [f"{k}: only in the second" for k in by_b if k not in by_a]
    for k in by_a.keys() & by_b.keys():
        lines += [f"{k}: {f} {by_a[k].get(f)!r} != {by_b[k].get(f)!r}" for f in fields if by_a[k].get(f) != by_b[k].get(f)]
    return sorted(lines)


def write_summary(records: list[dict], out_dir: Path, *, plots: bool = True) -> dict:
    """summary.json, summary.md and (with ``plots``) spl_by_world.png in ``out_dir``; returns the groups.

    summary.json holds the groups (keys ``source/strategy[/realistic]``, always with a slash) and, beside
    them, ``table_i`` (:func:`table_i`) and ``spl_ratios`` (:func:`spl_ratios`)."""
    groups = summary(records)
    rows = table_i(records)
    ratios = spl_ratios(rows)
    out_dir.mkdir(parents=True, exist_ok=True)
    doc = {**groups, "table_i": rows, "spl_ratios": ratios}
    (out_dir / "summary.json").write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    (out_dir / "summary.md").write_text(markdown(groups, rows, ratios), encoding="utf-8")
    if groups and plots:
        plot_spl(groups, out_dir / "spl_by_world.png")
    return groups
