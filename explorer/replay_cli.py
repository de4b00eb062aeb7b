"""``p3dx-replay BAG``: run the localiser and the global layer again on a recorded run (see
:mod:`explorer.replay`), write a new report, and name the first cycle whose decision differs."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from explorer.replay import read_recording, replay
from explorer.report import RunRecord, write_report
from explorer.route import combine
from p3dx_driver.cli_support import one_line_errors, run_app, setup_logging

app = typer.Typer(add_completion=False, help=__doc__)


@app.command()
def main_command(bag: Path = typer.Argument(..., help="A bag written by p3dx-explore (robot, emulator or AMRISim run)."),
                 report: Path | None = typer.Option(None, "--report", help="Where the replay's report goes (default: BAG's folder/replay)."),
                 subclass: str = typer.Option("p3dx-sh", "--subclass", help="The robot's SYNC2 subclass (its footprint and parameters)."),
                 verbose: bool = typer.Option(False, "--verbose", "-v")) -> None:
    """Replay BAG's SIPs and scans through the mission (recorded commands ignored) and compare its decisions."""
    setup_logging(verbose)
    with one_line_errors("p3dx-replay"):
        rec = read_recording(bag)
        mission, legs, diff = replay(rec, subclass)
        result = combine(legs)
        if result.outcome == "link_lost" and "the bag ends" in result.reason:
            result.outcome, result.reason = "bag_ended", "the bag ends before the mission did"
        out = report or bag.parent / f"{bag.name}-replay"
        comparison = {"cycles": diff.cycles, "compared": diff.compared, "first_difference": diff.first_difference,
                      "goals": [list(g) for g in rec.goals]}
        files = write_report(out, RunRecord.from_mission(result, rec.goals[len(legs) - 1], memory=mission.memory,
                                                         extra={"replay_of": str(bag), "replay": comparison}),
                             grid=mission.grid)
        (out / "replay.json").write_text(json.dumps(comparison, indent=2) + "\n", encoding="utf-8")
        typer.echo(files.text)
        d = diff.first_difference
        typer.echo(f"replayed {diff.cycles} cycles; decisions compared in {diff.compared}: "
                   + ("the same throughout" if d is None else
                      f"first differ at cycle {d['cycle']} ({d['t_s']:.1f} s): recorded waypoint "
                      f"{_xy(d['recorded'])}, replayed {_xy(d['replayed'])}"))
        typer.echo(f"report: {out}/ (summary.txt, summary.json, replay.json)")


def _xy(p) -> str:  # type: ignore[no-untyped-def]
    return "none" if p is None else f"({p[0]:.2f}, {p[1]:.2f})"


def main() -> None:
    run_app(app, "p3dx-replay")


if __name__ == "__main__":
    main()
