"""``p3dx-bench`` end to end on one short mission: ``--no-plots`` leaves no PNG, ``--keep-bags`` keeps the
bag the run was judged from, a rerun without it resumes
(no run repeated) and draws the per-world path overlay from the recorded truth path; the summary carries
Table I."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from explorer.building_tasks import write_world_set
from explorer.campaign import read_results
from tests.explorer.test_campaign import hall

BENCH = [sys.executable, "-m", "explorer.bench_cli"]


def test_no_plots_then_a_resumed_rerun_with_plots(tmp_path: Path) -> None:
    worlds = tmp_path / "worlds"
    write_world_set(worlds, [("hall", hall())], 1, seed=1)
    out = tmp_path / "campaign"
    args = [*BENCH, "--worlds", str(worlds), "--strategy", "idle", "--workers", "1", "--time-limit", "120",
            "--out", str(out)]
    bags = tmp_path / "bags"
    first = subprocess.run([*args, "--no-plots", "--keep-bags", str(bags)], capture_output=True, text=True, timeout=300)
    assert first.returncode == 0, first.stderr
    assert not list(out.glob("*.png"))
    (run,) = read_results(out / "results.jsonl")
    assert run["reached"] and len(run["truth_path"]) > 2
    assert run["bag"] is not None and Path(run["bag"]).parent == bags and Path(run["bag"]).exists()
    again = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0 and "[1/" not in again.stdout, again.stdout + again.stderr
    assert len(read_results(out / "results.jsonl")) == 1
    assert (out / "paths_worlds_hall.png").stat().st_size > 5_000 and (out / "spl_by_world.png").is_file()
    doc = json.loads((out / "summary.json").read_text())
    assert doc["table_i"]["idle"]["reached"] == 1 and "## Table I" in (out / "summary.md").read_text()


def _group_members(pgid: int) -> list[int]:
    """Live (not zombie) processes of the process group ``pgid``, from /proc."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            out.append(int(stat.parent.name))
    return out


def test_sigterm_stops_the_campaign_and_its_workers(tmp_path: Path) -> None:
    """A campaign whose command gets SIGTERM (systemd, a cluster's scheduler, ``kill PID``) ends at once,
    workers and all, rather than wait for the missions in flight."""
    import os
    import signal
    import time

    proc = subprocess.Popen([*BENCH, "--worlds", "dev", "--only", "hospital_section", "--tasks", "2", "--strategy",
                             "idle", "--workers", "2", "--no-plots", "--out", str(tmp_path / "c")],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while len(_group_members(proc.pid)) < 3 and time.monotonic() < deadline:  # the CLI and two workers
            assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
            time.sleep(0.2)
        assert len(_group_members(proc.pid)) >= 3, "the workers never started"
        time.sleep(2.0)  # into the missions
        proc.send_signal(signal.SIGTERM)  # the command alone, as `kill PID` does
        proc.wait(timeout=10)  # the missions in flight have tens of seconds to go
        assert proc.returncode != 0
        deadline = time.monotonic() + 10
        while _group_members(proc.pid) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not _group_members(proc.pid), "workers outlived the campaign"
    finally:
        if proc.poll() is None or _group_members(proc.pid):  # only the group this test started
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
