"""``p3dx-bench``: run a campaign of missions and summarise it (see :mod:`explorer.campaign`).

Example: ``p3dx-bench --worlds dev --worlds gen:40 --strategy idle --strategy nf --seeds 3 --realistic both
--out runs/campaign`` writes ``runs/campaign/results.jsonl`` (one line per run; rerun the same command to
resume), ``summary.md``, ``summary.json`` and ``spl_by_world.png``.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import typer

from explorer.campaign import CampaignError, discover, plan, run_campaign
from explorer.campaign_summary import write_summary
from p3dx_driver.cli_support import one_line_errors, run_app, setup_logging

app = typer.Typer(add_completion=False, help=__doc__.splitlines()[0] if __doc__ else None)


@app.command()
def bench(worlds: list[str] = typer.Option(["dev"], "--worlds", help="'dev' (the bundled maps), 'gen' or 'gen:N' (procedural buildings), or a worlds directory (worlds.json + NAME.tasks.json); repeat for several."),
          only: list[str] = typer.Option([], "--only", help="Only the worlds of this name; repeat for several."),
          strategy: list[str] = typer.Option(["idle", "nf"], "--strategy", help="idle, nf or idle_nomap (GDAE's released heuristic); repeat for several."),
          seeds: int = typer.Option(1, min=1, help="Seeds per task (the realistic emulator's noise streams)."),
          realistic: str = typer.Option("off", help="Emulator imperfections: off, on or both."),
          max_tasks: int | None = typer.Option(None, "--tasks", min=1, help="At most this many tasks per world."),
          time_limit: float = typer.Option(600.0, min=1.0, help="Seconds of robot time per run."),
          workers: int = typer.Option(os.cpu_count() or 1, min=1, help="Local worker processes."),
          ray: str | None = typer.Option(None, "--ray", help="Run as Ray tasks on the cluster at this address ('local' starts one here); needs the 'cluster' extra."),
          out: Path = typer.Option(Path("runs/campaign"), help="Where results.jsonl and the summary go."),
          verbose: bool = typer.Option(False, "--verbose", "-v")) -> None:
    """Run every (world, task, strategy, seed, noise) not yet in OUT/results.jsonl, then summarise them all."""
    setup_logging(verbose)
    with one_line_errors("p3dx-bench"):
        noise = {"off": [False], "on": [True], "both": [False, True]}.get(realistic)
        if noise is None:
            raise CampaignError(f"--realistic must be off, on or both, not {realistic!r}")
        found, problems = discover(worlds)
        for line in problems:
            typer.echo(f"p3dx-bench: {line}", err=True)
        if only:
            found = [w for w in found if w.name in only]
        if not found:
            raise CampaignError("no readable world in " + ", ".join(worlds) + (f" named {', '.join(only)}" if only else ""))
        specs = plan(found, strategy, range(seeds), noise, max_tasks, time_limit)
        t0 = time.perf_counter()

        def progress(rec: dict, k: int, n: int) -> None:
            status = "FAILED " + rec.get("error", "") if rec.get("failed") else (
                "reached" if rec["reached"] else rec.get("outcome", "?"))
            typer.echo(f"[{k}/{n}] {rec['world']} task {rec['task']} {rec['strategy']} seed {rec['seed']}"
                       f"{' realistic' if rec['realistic'] else ''}: {status}")

        records = run_campaign(specs, out / "results.jsonl", workers=workers, ray_address=ray, on_record=progress)
        groups = write_summary(records, out)
        wall = time.perf_counter() - t0
        typer.echo(f"{len(records)} runs in {out / 'results.jsonl'} ({wall:.0f} s this time); summary in {out / 'summary.md'}")
        for key, s in groups.items():
            typer.echo(f"  {key}: {s['reached']}/{s['runs']} reached, SPL {s['spl_mean']:.3f}, "
                       f"{s['collisions_total']} collisions, {s['false_reached']} false reached, {s['failed']} failed")


def main() -> None:
    run_app(app, "p3dx-bench")


if __name__ == "__main__":
    main()
