"""``p3dx-bench``: run a campaign of missions and summarise it (see :mod:`explorer.campaign`).

Example: ``p3dx-bench --worlds dev --worlds gen:40 --strategy idle --strategy nf --seeds 3 --realistic both
--out runs/campaign`` writes ``runs/campaign/results.jsonl`` (one line per run; rerun the same command to
resume), ``summary.md``, ``summary.json``, ``spl_by_world.png`` and one ``paths_<source>_<world>.png`` per
world (``--no-plots`` for none).

:func:`campaign_specs` and :func:`summarise_campaign` are the command's two halves around
:func:`explorer.campaign.run_campaign`, so ``benchmarks/mission.py`` runs exactly this command's campaign.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Iterable
from pathlib import Path

import typer

from explorer.campaign import STRATEGIES, CampaignError, RunSpec, discover, plan, run_campaign
from explorer.campaign_summary import write_overlays, write_summary
from p3dx_driver.cli_support import one_line_errors, run_app, setup_logging

app = typer.Typer(add_completion=False, help=__doc__.splitlines()[0] if __doc__ else None)

#: ``--realistic`` values: the noise settings each crosses.
NOISE = {"off": [False], "on": [True], "both": [False, True]}


def _warn(line: str) -> None:
    print(f"p3dx-bench: {line}", file=sys.stderr)


def campaign_specs(worlds: Iterable[str], only: Iterable[str], strategies: Iterable[str], seeds: int, realistic: str,
                   max_tasks: int | None, time_limit_s: float) -> list[RunSpec]:
    """The runs the options name; worlds that cannot be read are one line each on stderr and left out.
    CampaignError (one line) for a bad ``realistic``, an unknown strategy, or no world left."""
    worlds, only = list(worlds), list(only)
    noise = NOISE.get(realistic)
    if noise is None:
        raise CampaignError(f"--realistic must be off, on or both, not {realistic!r}")
    found, problems = discover(worlds)
    for line in problems:
        _warn(line)
    if only:
        found = [w for w in found if w.name in only]
    if not found:
        raise CampaignError("no readable world in " + ", ".join(worlds) + (f" named {', '.join(only)}" if only else ""))
    return plan(found, strategies, range(seeds), noise, max_tasks, time_limit_s)


def summarise_campaign(records: list[dict], out: Path, *, plots: bool = True) -> dict:
    """summary.md, summary.json and, with ``plots``, spl_by_world.png and the per-world path overlays in
    ``out``; a world whose overlay cannot be drawn is one line on stderr. Returns the summary's groups."""
    groups = write_summary(records, out, plots=plots)
    if plots:
        for line in write_overlays(records, out)[1]:
            _warn(line)
    return groups


@app.command()
def bench(worlds: list[str] = typer.Option(["dev"], "--worlds", help="'dev' (the bundled maps), 'gen' or 'gen:N' (procedural buildings), or a worlds directory (worlds.json + NAME.tasks.json); repeat for several."),
          only: list[str] = typer.Option([], "--only", help="Only the worlds of this name; repeat for several."),
          strategy: list[str] = typer.Option(["idle", "nf"], "--strategy", help=f"One of {', '.join(STRATEGIES)} (idle_nomap: GDAE's released heuristic); repeat for several."),
          seeds: int = typer.Option(1, min=1, help="Seeds per task (the realistic emulator's noise streams)."),
          realistic: str = typer.Option("off", help="Emulator imperfections: off, on or both."),
          max_tasks: int | None = typer.Option(None, "--tasks", min=1, help="At most this many tasks per world."),
          time_limit: float = typer.Option(600.0, min=1.0, help="Seconds of robot time per run."),
          workers: int = typer.Option(os.cpu_count() or 1, min=1, help="Local worker processes."),
          ray: str | None = typer.Option(None, "--ray", help="Run as Ray tasks on the cluster at this address ('local' starts one here with --workers CPUs); needs the 'cluster' extra."),
          out: Path = typer.Option(Path("runs/campaign"), help="Where results.jsonl and the summary go."),
          no_plots: bool = typer.Option(False, "--no-plots", help="No PNGs: neither spl_by_world.png nor the per-world path overlays."),
          keep_bags: Path | None = typer.Option(None, "--keep-bags", help="Keep every run's bag (judged from it either way) in this directory."),
          verbose: bool = typer.Option(False, "--verbose", "-v")) -> None:
    """Run every (world, task, strategy, seed, noise) not yet in OUT/results.jsonl, then summarise them all."""
    setup_logging(verbose)
    with one_line_errors("p3dx-bench"):
        specs = campaign_specs(worlds, only, strategy, seeds, realistic, max_tasks, time_limit)
        t0 = time.perf_counter()

        def progress(rec: dict, k: int, n: int) -> None:
            status = "FAILED " + rec.get("error", "") if rec.get("failed") else (
                "reached" if rec["reached"] else rec.get("outcome", "?"))
            typer.echo(f"[{k}/{n}] {rec['world']} task {rec['task']} {rec['strategy']} seed {rec['seed']}"
                       f"{' realistic' if rec['realistic'] else ''}: {status}")

        records = run_campaign(specs, out / "results.jsonl", workers=workers, ray_address=ray, on_record=progress,
                               keep_bags=keep_bags)
        groups = summarise_campaign(records, out, plots=not no_plots)
        wall = time.perf_counter() - t0
        typer.echo(f"{len(records)} runs in {out / 'results.jsonl'} ({wall:.0f} s this time); summary in {out / 'summary.md'}")
        for key, s in groups.items():
            typer.echo(f"  {key}: {s['reached']}/{s['runs']} reached, SPL {s['spl_mean']:.3f}, "
                       f"{s['collisions_total']} collisions, {s['false_reached']} false reached, {s['failed']} failed")


def main() -> None:
    run_app(app, "p3dx-bench")


if __name__ == "__main__":
    main()
