"""Run report: files, summary fields, the saved map reloading as map_server would, truth alignment."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from explorer.mapping.occupancy import OccupancyGrid
from explorer.mission import MissionResult
from explorer.report import RunRecord, cycle_stats_ms, summary_text, truth_in_map, write_report
from explorer.safety import SafetyEvent
from p3dx_driver.emulator.arcos_robot import TruthSample
from p3dx_driver.lasers.scan import Scan
from p3dx_driver.sim.map_file import load_map

ANGLES = np.linspace(-math.pi, math.pi, 360, endpoint=False)

FIELDS = {"success", "outcome", "reason", "distance_m", "time_s", "collisions", "min_clearance_m", "cycle_time",
          "goal", "start", "final_goal_distance_m", "safety_overrides"}


def _grid() -> OccupancyGrid:
    grid = OccupancyGrid()
    ranges = np.where(np.abs(ANGLES) < 1.0, 3.0, np.inf)
    grid.update(Scan(0.0, ANGLES, ranges, 0.02, 30.0), (0.0, 0.0, 0.0))
    return grid


def _result() -> MissionResult:
    t = np.arange(0.0, 10.0, 0.1)
    traj = [(ti, 0.2 * ti, 0.0, 0.0) for ti in t]
    return MissionResult(outcome="reached", reason="goal in sight", duration_s=10.0, distance_m=2.0, contacts=1,
                         min_clearance_m=0.42, cycle_compute_s=[0.010] * 98 + [0.030, 0.050], trajectory=traj,
                         waypoints=[(1.0, 0.0), (2.0, 0.0)],
                         safety_events=[SafetyEvent(3.0, "front_stop", (0.4, 0.0), (0.0, 0.0))], first_motion_s=0.3)


def test_report_files_and_summary(tmp_path: Path) -> None:
    grid = _grid()
    truth = np.array([(t, 0.2 * t + 0.03, 0.04, 0.0) for t in np.arange(0.0, 10.0, 0.1)])
    record = RunRecord.from_mission(_result(), (2.0, 0.0), truth=truth, collision_points=[(1.0, 0.3)],
                                    pois=np.array([[1.0, 1.0]]), extra={"seed": 7, "strategy": "idle"})
    files = write_report(tmp_path / "report", record, grid)

    assert files.png is not None and files.png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = json.loads(files.summary_json.read_text())
    assert FIELDS <= set(summary)
    assert summary["success"] is True and summary["outcome"] == "reached"
    assert summary["time_s"] == 10.0 and summary["distance_m"] == 2.0 and summary["min_clearance_m"] == 0.42
    assert summary["collisions"] == 1 and summary["collisions_source"] == "ground_truth"
    ct = summary["cycle_time"]
    assert ct["count"] == 100 and ct["median_ms"] == pytest.approx(10.0) and ct["max_ms"] == pytest.approx(50.0)
    assert 10.0 < ct["p99_ms"] <= 50.0
    assert summary["truth_rmse_m"] == pytest.approx(0.05) and summary["truth_final_error_m"] == pytest.approx(0.05)
    assert summary["truth_distance_m"] == pytest.approx(1.98)  # 0.2 m/s over the 9.9 s both cover
    assert summary["truth_ape_rmse_pct"] == pytest.approx(100.0 * 0.05 / 1.98)
    assert summary["truth_rpe_rmse_m"] == pytest.approx(0.0, abs=1e-9)  # a constant offset is no drift
    assert "APE rmse 0.050 m (2.53 % of 2.0 m)" in files.text and "RPE rmse 0.000 m per 1 m" in files.text
    assert summary["safety_rules"] == {"front_stop": 1} and summary["seed"] == 7 and summary["strategy"] == "idle"
    assert files.summary_txt.read_text().strip() == files.text
    assert "SUCCESS" in files.text and "p99" in files.text

    reloaded = load_map(files.map_yaml)  # type: ignore[arg-type]
    np.testing.assert_array_equal(reloaded.occupancy, grid.to_int8())
    assert reloaded.resolution == grid.resolution and reloaded.origin[:2] == pytest.approx(grid.origin)
    assert "free_thresh: 0.196" in files.map_yaml.read_text()  # type: ignore[union-attr]
    assert {-1, 0, 100} <= set(np.unique(reloaded.occupancy).tolist())


def test_failed_run_without_map_or_truth(tmp_path: Path) -> None:
    record = RunRecord("laser_failed", (5.0, 5.0), reason="no scan", min_clearance_m=math.inf)
    files = write_report(tmp_path, record, OccupancyGrid())  # empty grid: no map files
    summary = json.loads(files.summary_json.read_text())
    assert summary["success"] is False and summary["min_clearance_m"] is None  # inf -> null, valid JSON
    assert summary["collisions_source"] == "bumpers_and_stalls" and summary["cycle_time"]["median_ms"] is None
    assert files.map_yaml is None and not (tmp_path / "map.yaml").exists()
    assert "FAILED" in summary_text(summary) and "n/a" in summary_text(summary)


def test_localisation_health_in_the_text() -> None:
    summary = {
        "success": True, "outcome": "reached", "time_s": 1.0, "distance_m": 1.0, "collisions": 0,
        "collisions_source": "ground_truth", "min_clearance_m": 1.0, "safety_overrides": 0,
        "localisation": {"match_rate": 0.968, "matches_rejected": 12, "matches_gated": 5, "scans_skipped": 3,
                         "closures_applied": 2,
                         "final_pose_std_m": [0.018, 0.024, math.radians(0.6)], "lost_track": False}}
    text = summary_text(summary)
    assert ("  localisation: matches 97 % (12 rejected, 5 along a weak axis only, 3 skipped), closures 2, "
            "final pose std 0.03 m / 0.6 deg") in text
    assert "WARNING" not in text
    summary["localisation"] = {"lost_track": True, "final_pose_std_m": [None, None, None]}  # inf std -> null
    text = summary_text(summary)
    assert "matches n/a %" in text and "final pose std n/a m / n/a deg" in text
    assert text.endswith("  WARNING: the localiser lost track during this run; the pose above may be wrong")


def test_truth_is_expressed_in_the_start_frame() -> None:
    samples = [TruthSample(0.0, 2.0, 1.0, math.pi / 2, 0.0, 0.0, False),
               TruthSample(1.0, 2.0, 2.0, math.pi / 2, 1.0, 0.0, False)]  # drove 1 m "north" = straight ahead
    rows = truth_in_map(samples)
    np.testing.assert_allclose(rows[0, 1:], (0.0, 0.0, 0.0), atol=1e-12)
    np.testing.assert_allclose(rows[1], (1.0, 1.0, 0.0, 0.0), atol=1e-12)


def test_cycle_stats() -> None:
    stats = cycle_stats_ms([0.001 * i for i in range(1, 101)])
    assert stats["median_ms"] == pytest.approx(50.5) and stats["max_ms"] == pytest.approx(100.0)
    assert stats["p99_ms"] == pytest.approx(99.01)
