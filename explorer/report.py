"""The run report: one directory a person can open after a mission to see what happened.

``write_report(report_dir, record, grid)`` writes::

    report_dir/
      report.png      the map (grey unknown, white free, black occupied), the fused trajectory (blue),
                      ground truth when given (green, dashed), waypoints (orange), open / visited /
                      deleted nodes (green / blue / red), POIs, collisions (red stars), start and goal
      summary.json    success, outcome, reason, distance, time, collisions, minimum clearance,
                      cycle-time statistics (median / p99 / max, ms), plus any extra fields (the
                      localiser's health under ``localisation``); with truth, evo's figures for the
                      fused pose (:mod:`explorer.trajectory_error`): ``truth_rmse_m``,
                      ``truth_max_error_m``, ``truth_final_error_m`` (APE, m), ``truth_ape_rmse_pct``
                      (APE RMSE as % of the true distance), ``truth_rpe_rmse_m`` (RPE per 1 m, m) and
                      ``truth_distance_m``
      summary.txt     the short text summary the CLI prints
      map.yaml/.pgm   the final map in map_server format (trinary, free_thresh 0.196, so unknown stays
                      unknown when nav2 or ROS 1 map_server reloads it)

The PNG needs matplotlib (drawn with the Agg canvas directly, so no GUI backend and no pyplot state);
without it the other files are still written and a warning is logged. Non-finite numbers (an infinite
clearance when no beam ever returned) are written to JSON as ``null``.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from explorer.trajectory_error import RPE_DELTA_M, trajectory_error
from p3dx_driver.errors import ConfigError
from p3dx_driver.odometry.frames import Pose2, between
from p3dx_driver.sim.map_file import OccupancyMap, save_map

log = logging.getLogger(__name__)


@dataclass
class RunRecord:
    """Everything the report shows, as plain data (map frame, SI units).

    :ivar outcome: how the run ended (``reached``, ``unreachable``, ``timeout``, ``interrupted``, ...).
    :ivar goal: the goal (x, y).
    :ivar trajectory: (N, >=3) rows ``t, x, y[, yaw]`` of the fused pose.
    :ivar truth: (M, >=3) rows ``t, x, y[, yaw]`` of the emulator's true pose, already in the map frame
        (:func:`truth_in_map`), or None on a real robot.
    :ivar collision_points: (x, y) where ground-truth contacts began (emulator); their number is the
        report's ``collisions`` when truth is given, else ``contacts`` (bumper/stall onsets) is.
    :ivar truth_knows_contacts: False for a truth of poses alone (a simulator's SIMSTAT): the report then
        counts the robot's own bumper and stall onsets, as on a real robot.
    :ivar cycle_times_s: control-path compute of every cycle, SIP in to command out (s).
    :ivar cycle_totals_s: every cycle's whole compute, with the work run after the command (s).
    :ivar extra: more fields for summary.json (JSON-serialisable).
    """

    outcome: str
    goal: tuple[float, float]
    reason: str = ""
    duration_s: float = 0.0
    distance_m: float = 0.0
    contacts: int = 0
    min_clearance_m: float = math.inf
    cycle_times_s: Sequence[float] = ()
    cycle_totals_s: Sequence[float] = ()
    trajectory: Any = None
    start: tuple[float, float] | None = None
    waypoints: Sequence[Sequence[float]] = ()
    truth: Any = None
    collision_points: Sequence[Sequence[float]] = ()
    truth_knows_contacts: bool = True
    open_nodes: Any = None
    visited_nodes: Any = None
    deleted_nodes: Any = None
    pois: Any = None
    safety_rules: Sequence[str] = ()
    first_motion_s: float | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)

    @property
    def success(self) -> bool:
        return self.outcome == "reached"

    @classmethod
    def from_mission(cls, result: Any, goal: tuple[float, float], *, memory: Any = None, truth: Any = None,
                     collision_points: Sequence[Sequence[float]] = (), pois: Any = None,
                     extra: Mapping[str, Any] | None = None, truth_knows_contacts: bool = True) -> RunRecord:
        """Build from an :class:`explorer.mission.MissionResult` (and the node memory, if any)."""
        return cls(
            outcome=result.outcome, goal=(float(goal[0]), float(goal[1])), reason=result.reason,
            duration_s=result.duration_s, distance_m=result.distance_m, contacts=result.contacts,
            min_clearance_m=result.min_clearance_m, cycle_times_s=list(result.cycle_compute_s),
            cycle_totals_s=list(getattr(result, "cycle_total_s", ())),
            trajectory=np.asarray(result.trajectory, dtype=float).reshape(-1, 4) if result.trajectory else None,
            waypoints=list(result.waypoints), truth=truth, collision_points=list(collision_points),
            truth_knows_contacts=truth_knows_contacts, open_nodes=getattr(memory, "open", None), visited_nodes=getattr(memory, "visited", None),
            deleted_nodes=getattr(memory, "deleted", None), pois=pois,
            safety_rules=[e.rule for e in getattr(result, "safety_events", ())],
            first_motion_s=getattr(result, "first_motion_s", None), extra=dict(extra or {}))


@dataclass(frozen=True)
class ReportFiles:
    """What :func:`write_report` wrote (``png`` is None without matplotlib; the map paths without a map)."""

    directory: Path
    summary_json: Path
    summary_txt: Path
    text: str
    png: Path | None
    map_yaml: Path | None
    map_pgm: Path | None


def truth_in_map(samples: Sequence[Any], origin: Pose2 | None = None) -> np.ndarray:
    """Emulator :class:`TruthSample` s as (N, 4) rows ``t, x, y, yaw`` in the map frame.

    The map frame is the odometry frame at start (REP-105), so a world pose becomes ``origin⁻¹ ⊕ pose``
    where ``origin`` is the robot's true pose when the mission started (default: the first sample).
    """
    if not samples:
        return np.zeros((0, 4))
    o = origin if origin is not None else (samples[0].x, samples[0].y, samples[0].yaw)
    return np.array([(s.t, *between(o, (s.x, s.y, s.yaw))) for s in samples], dtype=float)


def cycle_stats_ms(cycle_times_s: Sequence[float]) -> dict[str, float | int | None]:
    """Median, 99th percentile, max and mean of the cycle compute times, in ms."""
    a = np.asarray(cycle_times_s, dtype=float) * 1000.0
    if a.size == 0:
        return {"count": 0, "median_ms": None, "p99_ms": None, "max_ms": None, "mean_ms": None}
    return {"count": int(a.size), "median_ms": float(np.median(a)), "p99_ms": float(np.percentile(a, 99)),
            "max_ms": float(a.max()), "mean_ms": float(a.mean())}


def _finite(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    if isinstance(x, np.generic):
        return _finite(x.item())
    return x


def _truth_errors(traj: np.ndarray | None, truth: np.ndarray | None) -> dict[str, float]:
    """summary.json's truth fields, from evo's APE and RPE (:mod:`explorer.trajectory_error`); none
    without truth or without two poses matched in time."""
    err = None if traj is None or truth is None else trajectory_error(traj, truth)
    if err is None:
        return {}
    return {"truth_rmse_m": err.ape_rmse_m, "truth_max_error_m": err.ape_max_m,
            "truth_final_error_m": err.ape_final_m, "truth_distance_m": err.distance_m,
            "truth_ape_rmse_pct": err.ape_rmse_pct, "truth_rpe_rmse_m": err.rpe_rmse_m}


def summarise(record: RunRecord) -> dict[str, Any]:
    """summary.json's content."""
    traj = None if record.trajectory is None else np.asarray(record.trajectory, dtype=float)
    truth = None if record.truth is None else np.asarray(record.truth, dtype=float)
    contacts_truth = truth is not None and record.truth_knows_contacts
    collisions = len(record.collision_points) if contacts_truth else record.contacts
    start = record.start
    if start is None and traj is not None and len(traj):
        start = (float(traj[0, 1]), float(traj[0, 2]))
    final = (float(traj[-1, 1]), float(traj[-1, 2])) if traj is not None and len(traj) else None
    rules: dict[str, int] = {}
    for r in record.safety_rules:
        rules[r] = rules.get(r, 0) + 1
    out: dict[str, Any] = {
        "success": record.success,
        "outcome": record.outcome,
        "reason": record.reason,
        "goal": list(record.goal),
        "start": None if start is None else list(start),
        "final_position": None if final is None else list(final),
        "final_goal_distance_m": None if final is None else math.hypot(final[0] - record.goal[0],
                                                                        final[1] - record.goal[1]),
        "time_s": float(record.duration_s),
        "first_motion_s": record.first_motion_s,
        "distance_m": float(record.distance_m),
        "collisions": int(collisions),
        "collisions_source": "ground_truth" if contacts_truth else "bumpers_and_stalls",
        "contacts": int(record.contacts),
        "min_clearance_m": float(record.min_clearance_m),
        "cycle_time": cycle_stats_ms(record.cycle_times_s),
        "cycle_time_total": cycle_stats_ms(record.cycle_totals_s),
        "safety_overrides": len(record.safety_rules),
        "safety_rules": rules,
        "waypoints": len(record.waypoints),
    }
    out.update(_truth_errors(traj, truth))
    for key, value in record.extra.items():
        out[key] = value
    return _finite(out)


def _num(v: Any, fmt: str) -> str:
    """``v`` formatted, or ``n/a`` for a missing figure (JSON ``null``, such as an infinite clearance)."""
    return "n/a" if v is None else format(v, fmt)


#: Incidents (faults ridden out) printed at the end of a run; the rest are in summary.json.
MAX_INCIDENT_LINES = 8


def summary_text(summary: Mapping[str, Any]) -> str:
    """The few lines the CLI prints at the end of a run."""
    ct = summary.get("cycle_time") or {}
    lines = [
        f"{'SUCCESS' if summary['success'] else 'FAILED'}: {summary['outcome']}"
        + (f" ({summary['reason']})" if summary.get("reason") else ""),
        f"  time {_num(summary['time_s'], '.1f')} s, distance {_num(summary['distance_m'], '.2f')} m, "
        f"final distance to goal {_num(summary.get('final_goal_distance_m'), '.2f')} m",
        f"  collisions {summary['collisions']} ({summary['collisions_source'].replace('_', ' ')}), "
        f"min clearance {_num(summary['min_clearance_m'], '.2f')} m, safety overrides {summary['safety_overrides']}",
        f"  cycle time median {_num(ct.get('median_ms'), '.1f')} ms, p99 {_num(ct.get('p99_ms'), '.1f')} ms, "
        f"max {_num(ct.get('max_ms'), '.1f')} ms over {ct.get('count', 0)} cycles (SIP to command)",
    ]
    tt = summary.get("cycle_time_total") or {}
    if tt.get("count"):
        lines.append(f"  whole cycle with mapping and planning: median {_num(tt.get('median_ms'), '.1f')} ms, "
                     f"p99 {_num(tt.get('p99_ms'), '.1f')} ms, max {_num(tt.get('max_ms'), '.1f')} ms")
    if "truth_rmse_m" in summary:
        lines.append(f"  pose error vs truth: APE rmse {summary['truth_rmse_m']:.3f} m "
                     f"({_num(summary.get('truth_ape_rmse_pct'), '.2f')} % of {summary['truth_distance_m']:.1f} m), "
                     f"final {summary['truth_final_error_m']:.3f} m, RPE rmse "
                     f"{_num(summary.get('truth_rpe_rmse_m'), '.3f')} m per {RPE_DELTA_M:g} m")
    loc = summary.get("localisation")
    if isinstance(loc, Mapping):
        lines += _localisation_lines(loc)
    for leg in summary.get("legs") or ():
        g = leg.get("goal") or (math.nan, math.nan)
        lines.append(f"  goal {leg['leg']}: ({g[0]:.2f}, {g[1]:.2f}) {leg['outcome']}"
                     + (f" in {leg['time_s']:.1f} s, {leg['distance_m']:.1f} m" if "time_s" in leg else "")
                     + (f" ({leg['reason']})" if leg.get("reason") and leg["outcome"] != "reached" else ""))
    incidents = list(summary.get("incidents") or ())
    for t, what in incidents[:MAX_INCIDENT_LINES]:
        lines.append(f"  at {t:.1f} s: {what}")
    if len(incidents) > MAX_INCIDENT_LINES:
        lines.append(f"  ... and {len(incidents) - MAX_INCIDENT_LINES} more incidents (summary.json)")
    if summary.get("bag_truncated"):
        at = summary.get("bag_truncated_at_s")
        lines.append(f"  WARNING: the bag stops at {_num(at, '.1f')} s: {summary['bag_truncated']}; "
                     "run p3dx-bag-recover on it if it will not open")
    return "\n".join(lines)


def _localisation_lines(loc: Mapping[str, Any]) -> list[str]:
    """The localiser's health in one line, and a warning when it lost track: on a real robot there is no
    truth to show a wrong pose, so the person reading the summary must be told.

    The position std is ``sqrt(std_x² + std_y²)``, the spread of the position as a distance.
    """
    rate = loc.get("match_rate")
    std = list(loc.get("final_pose_std_m") or ())
    xy = std[:2] if len(std) >= 2 and None not in std[:2] else None
    yaw = std[2] if len(std) >= 3 else None
    lines = [f"  localisation: matches {_num(None if rate is None else 100.0 * rate, '.0f')} % "
             f"({loc.get('matches_rejected', 'n/a')} rejected, {loc.get('matches_gated', 'n/a')} along a weak axis "
             f"only, {loc.get('scans_skipped', 'n/a')} skipped), "
             f"closures {loc.get('closures_applied', 'n/a')}, "
             f"final pose std {_num(None if xy is None else math.hypot(*xy), '.2f')} m / "
             f"{_num(None if yaw is None else math.degrees(yaw), '.1f')} deg"]
    if loc.get("lost_track"):
        lines.append("  WARNING: the localiser lost track during this run; the pose above may be wrong")
    return lines


def _as_map(grid: Any) -> OccupancyMap | None:
    if grid is None:
        return None
    if isinstance(grid, OccupancyMap):
        return grid
    if getattr(grid, "log_odds", np.zeros(0)).size == 0:
        return None
    return grid.to_occupancy_map()


def write_report(report_dir: str | Path, record: RunRecord, grid: Any = None) -> ReportFiles:
    """Write the report directory (created if needed; files in it are overwritten).

    :param grid: the final :class:`~explorer.mapping.occupancy.OccupancyGrid` or an ``OccupancyMap``.
    :raises ConfigError: the directory cannot be created or written.
    """
    out = Path(report_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
        summary = summarise(record)
        text = summary_text(summary)
        summary_json = out / "summary.json"
        summary_json.write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
        summary_txt = out / "summary.txt"
        summary_txt.write_text(text + "\n", encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{out}: cannot write the report ({exc.strerror or exc})") from None
    # The map and the plot are the large files, written after the summary: on a full disk the summary
    # (what happened, and that the bag is truncated) is what must get through.
    occ = _as_map(grid)
    map_yaml = map_pgm = png = None
    try:
        if occ is not None:
            map_yaml, map_pgm = save_map(out / "map", occ)
        png = _plot(out / "report.png", record, occ, summary)
    except OSError as exc:
        why = f"the map and plot were not all written ({exc.strerror or exc})"
        log.error("%s: %s", out, why)
        text += f"\n  WARNING: {why}"
        try:
            summary_json.write_text(json.dumps({**summary, "report_incomplete": why}, indent=2) + "\n", encoding="utf-8")
        except OSError:
            pass  # the summary written above stands
    return ReportFiles(out, summary_json, summary_txt, text, png, map_yaml, map_pgm)


def _xy(points: Any) -> np.ndarray:
    if points is None:
        return np.zeros((0, 2))
    a = np.asarray(points, dtype=float)
    return a.reshape(-1, a.shape[-1])[:, :2] if a.size else np.zeros((0, 2))


def _plot(path: Path, record: RunRecord, occ: OccupancyMap | None, summary: Mapping[str, Any]) -> Path | None:
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        log.warning("matplotlib is not installed: %s not drawn", path.name)
        return None
    fig = Figure(figsize=(9, 8), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    if occ is not None:
        shade = np.full(occ.shape, 0.75)
        shade[occ.free_mask] = 1.0
        shade[occ.occupied_mask] = 0.0
        h, w = occ.shape
        ox, oy, _ = occ.origin
        ax.imshow(shade, cmap="gray", vmin=0.0, vmax=1.0, origin="lower", interpolation="nearest",
                  extent=(ox, ox + w * occ.resolution, oy, oy + h * occ.resolution))
    for pts, style, label in ((record.visited_nodes, dict(c="tab:blue", marker="o", s=14), "visited nodes"),
                              (record.open_nodes, dict(c="tab:green", marker="o", s=18), "open nodes"),
                              (record.deleted_nodes, dict(c="tab:red", marker="x", s=18), "deleted nodes"),
                              (record.pois, dict(c="tab:orange", marker=".", s=10), "POIs")):
        xy = _xy(pts)
        if len(xy):
            ax.scatter(xy[:, 0], xy[:, 1], label=label, zorder=3, **style)
    truth = _xy(None if record.truth is None else np.asarray(record.truth, dtype=float)[:, 1:3])
    if len(truth):
        ax.plot(truth[:, 0], truth[:, 1], "--", c="tab:green", lw=1.2, label="ground truth", zorder=4)
    traj = _xy(None if record.trajectory is None else np.asarray(record.trajectory, dtype=float)[:, 1:3])
    if len(traj):
        ax.plot(traj[:, 0], traj[:, 1], "-", c="tab:blue", lw=1.5, label="fused trajectory", zorder=5)
    wps = _xy(record.waypoints)
    if len(wps):
        ax.plot(wps[:, 0], wps[:, 1], "x", c="darkorange", ms=7, mew=1.5, label="waypoints", zorder=6)
    col = _xy(record.collision_points)
    if len(col):
        ax.scatter(col[:, 0], col[:, 1], marker="*", c="red", s=120, label="collisions", zorder=7)
    start = summary.get("start")
    if start is not None:
        ax.plot(*start, "^", c="limegreen", mec="k", ms=11, label="start", zorder=8)
    ax.plot(*record.goal, "*", c="gold", mec="k", ms=16, label="goal", zorder=8)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, map frame)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{summary['outcome']}: {summary['distance_m']:.1f} m in {summary['time_s']:.0f} s, "
                 f"{summary['collisions']} collisions")
    ax.legend(loc="best", fontsize=8, framealpha=0.8)
    ax.grid(True, lw=0.3, alpha=0.5)
    fig.tight_layout()
    fig.savefig(path)
    return path
