"""A campaign's figures: success, SPL, honesty counts and cycle figures per group of runs, the seed
paper's Table I rows (distance, time, success per strategy), and the files a campaign leaves: a Markdown
and a JSON summary, and a PNG of SPL by world and strategy.

Pure functions over the run records of :mod:`explorer.campaign`, plus :func:`write_summary` at the edge.
Failed runs (the run raised, or its worker died) count as not reached with SPL 0, and are counted apart.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path

import numpy as np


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


def markdown(groups: dict) -> str:
    """The summary as Markdown: a Table I block (distance, time, success per strategy) with SPL beside it,
    the honesty counts, and SPL per world."""
    lines = ["# Campaign summary", "",
             "| group | runs | reached | success | SPL | distance (m, reached) | time (s, reached) | collisions | false reached | unconfirmed | failed |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for key, s in groups.items():
        lines.append(f"| {key} | {s['runs']} | {s['reached']} | {s['success_rate']:.1%} | {s['spl_mean']:.3f} | "
                     f"{s['distance_m_mean_reached'] if s['distance_m_mean_reached'] is not None else '-'} | "
                     f"{s['time_s_mean_reached'] if s['time_s_mean_reached'] is not None else '-'} | "
                     f"{s['collisions_total']} | {s['false_reached']} | {s['unconfirmed']} | {s['failed']} |")
    lines += ["", "## SPL by world", ""]
    worlds = list(dict.fromkeys(w for s in groups.values() for w in s["spl_by_world"]))
    lines += ["| world | " + " | ".join(groups) + " |", "| --- |" + " --- |" * len(groups)]
    for w in worlds:
        lines.append(f"| {w} | " + " | ".join(f"{s['spl_by_world'].get(w, float('nan')):.3f}" for s in groups.values()) + " |")
    return "\n".join(lines) + "\n"


def plot_spl(groups: dict, path: Path) -> None:
    """Bars of SPL by world, one colour per group."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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


def write_summary(records: list[dict], out_dir: Path) -> dict:
    """summary.json, summary.md and spl_by_world.png in ``out_dir``; returns the summary."""
    groups = summary(records)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "summary.json").write_text(json.dumps(groups, indent=1) + "\n", encoding="utf-8")
    (out_dir / "summary.md").write_text(markdown(groups), encoding="utf-8")
    if groups:
        plot_spl(groups, out_dir / "spl_by_world.png")
    return groups
