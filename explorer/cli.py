"""``p3dx-explore``: reach a goal in an unknown building, mapping as it goes (GDAE).

On the robot: ``p3dx-explore --port /dev/ttyUSB0 --laser rplidar:/dev/ttyUSB1 --goal 12 -3``.
In MobileSim or AMRISim: ``p3dx-explore --port tcp://127.0.0.1:8101 --laser sim --goal 12 -3`` (the laser
and the simulator's true pose come on the robot link).
Dry run: ``p3dx-explore --emulator`` (an embedded world and goal), or with ``--world`` and ``--goal``.
On a robot or a simulator the goal is in metres in the frame of the robot's pose at start (x ahead, y to
the left). In the emulator it is in the world's frame, the frame of ``--start`` and of the map.
Everything is logged to a ROS 2 bag and summarised in a run report.
"""

from __future__ import annotations

import math
import signal
import sys
from datetime import datetime
from pathlib import Path

import typer

from dataclasses import dataclass, field
from typing import Any

from explorer.bag import BagLogger, GroundTruthFeed
from explorer.mission import CycleInfo, Mission, MissionConfig, MissionResult
from explorer.report import RunRecord, truth_in_map, write_report
from p3dx_driver.cli_support import one_line_errors, run_app, setup_logging
from p3dx_driver.clock import FakeClock
from p3dx_driver.errors import ConfigError
from p3dx_driver.lasers.open_laser import open_laser, parse_laser_spec
from p3dx_driver.lasers.sim_laser import SimLaserClient
from p3dx_driver.protocol.sim import SIM_LASER_MOUNT
from p3dx_driver.odometry.frames import between
from p3dx_driver.robot import P3dxRobot

app = typer.Typer(add_completion=False, help=__doc__)


def option_defaults(text: str, known: set[str], source: Path) -> dict[str, Any]:
    """The option defaults a ``--config`` TOML file sets (pure: ``source`` only names it).

    :raises ConfigError: not TOML, or a key that is no option.
    """
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib  # type: ignore[no-redef]
    try:
        values = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source} is not valid TOML: {exc}") from None
    unknown = sorted(set(values) - known)
    if unknown:
        raise ConfigError(f"{source}: unknown option(s) {', '.join(unknown)}")
    return values


def _load_config(ctx: typer.Context, path: Path | None) -> Path | None:
    """``--config FILE``: a TOML file whose keys are option names (``goal = [12, -3]``, ``goal_tolerance = 0.5``).

    Its values become the options' defaults, so anything given on the command line still wins, and each
    is checked as the option would be (its type and range).
    """
    if path is None:
        return None
    try:
        values = option_defaults(path.read_text(encoding="utf-8"), {p.name for p in ctx.command.params}, path)
    except OSError as exc:
        raise typer.BadParameter(f"cannot read {path}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise typer.BadParameter(f"{path} is not UTF-8 text") from None
    except ConfigError as exc:
        raise typer.BadParameter(str(exc)) from None
    ctx.default_map = {**(ctx.default_map or {}), **values}
    return path

def _list_worlds(value: bool) -> None:
    if value:
        from p3dx_driver.sim.world_spec import world_listing

        typer.echo(world_listing())
        raise typer.Exit(0)


#: The laser a dry run emulates unless told otherwise.
EMULATED_LASER = "rplidar"
#: Range the emulated scanner's truth is cast to (m): an RPLIDAR A1's 12 m.
EMULATED_RANGE_M = 12.0
#: ``--laser sim``: the simulator's laser on the robot link.
SIM_LASER = "sim"
#: How long to wait for the simulator's first SIMSTAT before a run goes without truth (s).
SIMSTAT_WAIT_S = 1.0
#: How often a run that is not on a terminal prints its progress line (s of the run's clock).
STATUS_LINE_PERIOD_S = 5.0


@dataclass
class _Truth:
    """Where a run's truth comes from: our emulator (poses and contacts), or a simulator's SIMSTAT (poses).

    :ivar source: an object with ``ground_truth`` (TruthSample list) and ``collision_events``.
    :ivar start: the true pose when the mission starts, in the truth's world.
    """

    source: Any
    start: tuple[float, float, float]
    collisions_known: bool = True


@dataclass
class _SimulatorTruth:
    """A simulator's SIMSTAT stream in the shape :class:`GroundTruthFeed` reads: poses, no contacts."""

    ground_truth: list = field(default_factory=list)
    collision_events: tuple = ()


@app.command()
def explore(goal: tuple[float, float] | None = typer.Option(None, "--goal", help="Goal X Y (m); repeat it for a route. On a robot: in the frame of its pose at start (x ahead, y left). With --emulator: in the world's frame, as --start."),
            more_goals: list[str] | None = typer.Option(None, "--more-goal", hidden=True, help="The second and later --goal (set by main())."),
            route: Path | None = typer.Option(None, "--route", help="A YAML route: goals: [[x, y], ...] (and return_home: true), after any --goal."),
            return_home: bool = typer.Option(False, "--return-home", help="Go back to the start pose after the last goal."),
            port: str | None = typer.Option(None, "--port", help="The robot: serial device, tcp://HOST:PORT or lockstep://."),
            laser: str | None = typer.Option(None, "--laser", help="The scanner: rplidar:/dev/ttyUSB1, hokuyo:/dev/ttyACM0, lms200:/dev/ttyUSB1, ..., or sim: MobileSim/AMRISim's laser on the robot link."),
            emulator: bool = typer.Option(False, "--emulator", help="Dry run against the emulated robot and scanner (lockstep)."),
            realtime: bool = typer.Option(False, "--realtime", help="With --emulator: serve robot and scanner on ptys in real time, as a robot would be."),
            laser_noise: float = typer.Option(0.0, "--laser-noise", min=0.0, help="With --emulator: scanner range noise, standard deviation (m)."),
            laser_dropout: float = typer.Option(0.0, "--laser-dropout", min=0.0, max=1.0, help="With --emulator: share of beams that return nothing."),
            world: str = typer.Option("default", "--world", help="With --emulator: 'default', 'procedural:SEED', a bundled map (simple_rooms, cave, autolab, hospital_section, hospital_narrow) or a map_server .yaml."),
            start: tuple[float, float, float] | None = typer.Option(None, "--start", help="With --emulator: start pose X Y THETA in the world."),
            model: Path | None = typer.Option(None, "--model", help="ONNX policy (default: the shipped models/td3_actor.onnx)."),
            strategy: str = typer.Option("idle", "--strategy", help="Waypoint selection: idle (GDAE) or nf (nearest frontier)."),
            vmax: float = typer.Option(0.5, "--vmax", min=0.05, max=0.5, help="Top speed, m/s (the policy's range is 0..0.5)."),
            goal_tolerance: float = typer.Option(0.5, "--goal-tolerance", min=0.1, help="Arrival radius, m."),
            time_limit: float = typer.Option(1200.0, "--time-limit", min=1.0, help="Give up after this much robot time, s."),
            estop_wait: float = typer.Option(120.0, "--estop-wait", min=0.0, max=3600.0, help="An e-stop pressed mid-run is waited on this long for its release, s; then the run ends 'estop'."),
            min_battery: float | None = typer.Option(None, "--min-battery", min=10.0, max=14.0, help="End the run 'battery_low' below this battery voltage, V (default: the controller's LowBattery alarm, 11.5 V)."),
            bag: Path | None = typer.Option(None, "--bag", help="Bag path (default: REPORT/bag, or REPORT/bag.bag for ros1)."),
            bag_format: str = typer.Option("mcap", "--bag-format", help="mcap (ROS 2) or ros1."),
            live: str | None = typer.Option(None, "--live", help="Serve the run live to Foxglove at [HOST:]PORT (e.g. 8765; HOST 127.0.0.1 unless given): the bag's topics, over the Foxglove WebSocket protocol."),
            report: Path | None = typer.Option(None, "--report", help="Report directory (default: runs/<timestamp>)."),
            verbose: bool = typer.Option(False, "--verbose", "-v"),
            list_worlds: bool = typer.Option(False, "--list-worlds", is_eager=True, callback=_list_worlds,
                                             help="List the bundled worlds (--world NAME) and exit."),
            config: Path | None = typer.Option(None, "--config", is_eager=True, callback=_load_config,
                                               help="TOML file of option defaults (keys as the options, with underscores).")) -> None:
    """Reach GOAL, then stop, disable the motors, save the map and write the report."""
    setup_logging(verbose)
    with one_line_errors("p3dx-explore"):
        if emulator == (port is not None):
            raise ConfigError("give exactly one of --port URL (with --laser) or --emulator")
        if port is not None and laser is None:
            raise ConfigError("--laser KIND:PORT is required on a real robot (e.g. rplidar:/dev/ttyUSB1)")
        if strategy not in ("idle", "nf"):
            raise ConfigError(f"--strategy must be idle or nf, not {strategy!r}")
        if bag_format not in ("mcap", "ros1"):
            raise ConfigError(f"--bag-format must be mcap or ros1, not {bag_format!r}")
        goals = ([goal] if goal is not None else []) + [_pair(g) for g in more_goals or ()]
        if route is not None:
            from explorer.route import load_route

            planned = load_route(route)
            goals += list(planned.goals)
            return_home = return_home or planned.return_home
        for g in goals:
            if not all(math.isfinite(v) for v in g):
                raise ConfigError(f"goal {g} is not a pair of finite numbers")
        from explorer.policy.onnx_policy import OnnxPolicy
        from explorer.mission import compile_kernels as compile_mission_kernels
        from p3dx_driver.odometry.scan_match import compile_kernels

        policy = OnnxPolicy(model) if model is not None else OnnxPolicy()
        compile_kernels()  # before the robot streams: not between its first SIP and the mission's start
        compile_mission_kernels()
        run_dir = report or Path("runs") / datetime.now().strftime("%Y%m%d-%H%M%S")
        run_dir.mkdir(parents=True, exist_ok=True)
        if realtime and not emulator:
            raise ConfigError("--realtime only applies to --emulator")
        servers: list = []
        view = None
        if live is not None:  # before the robot moves: a port in use is one line and exit 1
            from explorer.bag import make_typestore
            from explorer.bag.schemas import TOPICS
            from explorer.live import LiveView, parse_address

            if bag_format != "mcap":
                raise ConfigError("--live serves ROS 2 messages: use it with --bag-format mcap")
            view = LiveView(*parse_address(live), make_typestore(), TOPICS)
            typer.echo(f"live view: {view.url} (Foxglove: Open connection, Foxglove WebSocket)")
        if emulator:
            robot, scanner, site, goals, goals_world, servers = _emulated(world, start, goals, return_home, laser,
                                                                          realtime, laser_noise, laser_dropout)
        else:
            if not goals:
                raise ConfigError("--goal X Y is required on a real robot")
            goals, goals_world = goals + ([(0.0, 0.0)] if return_home else []), None
            assert port is not None and laser is not None
            site, robot = None, P3dxRobot.connect(port, max_vel_m_s=vmax,
                                                  laser_override=SIM_LASER_MOUNT if laser == SIM_LASER else None)
        try:
            with robot:  # from here on, every way out stops the robot, disables the motors and closes
                if not emulator:
                    scanner = SimLaserClient(robot) if laser == SIM_LASER else open_laser(laser)  # type: ignore[arg-type]
                with scanner:
                    if isinstance(scanner, SimLaserClient):
                        scanner.start()  # one line and exit 1 now if the link carries no laser
                    truth = _emulator_truth(site) if site is not None else \
                        _simulator_truth(robot) if laser == SIM_LASER else None
                    default_bag = run_dir / ("bag.bag" if bag_format == "ros1" else "bag")
                    result = _run(robot, scanner, policy, truth, goals, run_dir, bag or default_bag, bag_format,
                                  MissionConfig(goal=goals[0], strategy=strategy, vmax=vmax,
                                                goal_tolerance=goal_tolerance, time_limit_s=time_limit,
                                                estop_wait_s=estop_wait, min_battery_v=min_battery), site,
                                  goals_world=goals_world, live=view)
        finally:  # the emulator's servers outlive the robot's close, so its stop sequence reaches them
            for server in servers:
                server.stop()
            if view is not None:
                view.close()
        if not result.success:
            raise SystemExit(2)


def _pair(text: str) -> tuple[float, float]:
    """A repeated ``--goal``'s two numbers, as :func:`main` passes them on. :raises ConfigError: not numbers."""
    try:
        x, y = text.split()
        return float(x), float(y)
    except ValueError:
        raise ConfigError(f"--goal takes two numbers X Y, got {text!r}") from None


def _emulated(world_spec: str, start: tuple[float, float, float] | None, goals: list[tuple[float, float]],
              return_home: bool, laser: str | None, realtime: bool, noise: float, dropout: float):  # type: ignore[no-untyped-def]
    """The emulated robot and scanner in a world, in lockstep or served on ptys in real time, and the goals in
    the mission's frame (the start pose) and the world's. ``goals`` are in the world's frame, as ``start``;
    none means the embedded goal; ``return_home`` adds the start.

    :raises ConfigError: the start or a goal lies outside the world's map.
    """
    import threading

    from p3dx_driver.emulator.arcos_robot import EmulatorConfig
    from p3dx_driver.emulator.lasers import laser_device, lockstep_scanner
    from p3dx_driver.emulator.server import PtyServer
    from p3dx_driver.emulator.site import Site
    from p3dx_driver.sim.world_spec import default_goal, default_start, load_world
    from p3dx_driver.transport.lockstep import LockstepLink

    world = load_world(world_spec)
    pose = start or default_start(world)
    site = Site(world, EmulatorConfig(start_pose=pose))
    goals_world = list(goals) or [default_goal(world, pose)]
    goals_world += [(float(pose[0]), float(pose[1]))] if return_home else []
    m = world.static_map
    x0, y0 = m.origin[0], m.origin[1]
    x1, y1 = x0 + m.shape[1] * m.resolution, y0 + m.shape[0] * m.resolution
    for what, (x, y) in (("start", pose[:2]), *(("goal", g) for g in goals_world)):
        if not (x0 <= x <= x1 and y0 <= y <= y1):
            raise ConfigError(f"{what} ({x:g}, {y:g}) is outside the world's map ({x0:g}..{x1:g}, {y0:g}..{y1:g} m)")
    goals_map = [between(pose, (*g, 0.0))[:2] for g in goals_world]  # the mission's frame: the start pose
    kind = (laser or EMULATED_LASER).split(":", 1)[0]
    on_robot_link = kind == SIM_LASER
    if not on_robot_link:
        parse_laser_spec(f"{kind}:lockstep://")
    if realtime:  # the very path a robot takes: ptys, pyserial, real clock
        lock = threading.Lock()
        servers = [PtyServer(site.robot, lock=lock)]
        if not on_robot_link:
            servers.append(PtyServer(laser_device(kind, site, noise, dropout, 0), lock=lock))
        for server in servers:
            server.start()
        try:
            robot = P3dxRobot.connect(servers[0].port, laser_override=SIM_LASER_MOUNT if on_robot_link else None)
            scanner = SimLaserClient(robot) if on_robot_link else open_laser(f"{kind}:{servers[1].port}")
        except BaseException:
            for server in servers:
                server.stop()
            raise
        return robot, scanner, site, goals_map, goals_world, servers
    clock = FakeClock()
    robot = P3dxRobot(LockstepLink(site.robot, clock), laser_override=SIM_LASER_MOUNT if on_robot_link else None)
    robot.handshake()
    scanner = SimLaserClient(robot) if on_robot_link else lockstep_scanner(kind, site, clock, noise, dropout)
    return robot, scanner, site, goals_map, goals_world, []


class _Periodic:
    """True once a period, by the run's clock: at the first call (``at_start``, else a period after it),
    then at the first call a period or more after the last True.

    Not the cycle's stamp modulo the period: a loop slowed to every other scan, at an odd phase, never
    lands a stamp on a whole second, and a modulo test then never logged the map."""

    def __init__(self, period_s: float, *, at_start: bool = True) -> None:
        self.period_s, self._at_start = period_s, at_start
        self._next: float | None = None

    def __call__(self, t: float) -> bool:
        if self._next is None and not self._at_start:
            self._next = t + self.period_s
        if self._next is not None and t < self._next:
            return False
        self._next = t + self.period_s
        return True


def _emulator_truth(site) -> _Truth:  # type: ignore[no-untyped-def]
    return _Truth(site.robot, site.robot.true_pose)


def _simulator_truth(robot: P3dxRobot) -> _Truth | None:
    """The simulator's true pose from SIMSTAT, when it answers SIM_STAT within :data:`SIMSTAT_WAIT_S`;
    None (a run without truth, said in the report) when it does not."""
    robot.request_sim_stat()
    deadline = robot.clock.now() + SIMSTAT_WAIT_S
    while not robot.sim_truth and robot.clock.now() < deadline:
        robot.pump(deadline - robot.clock.now())
    if not robot.sim_truth:
        typer.echo("p3dx-explore: the simulator sends no SIMSTAT; this run has no ground truth", err=True)
        return None
    first = robot.sim_truth[-1]
    return _Truth(_SimulatorTruth(robot.sim_truth), (first.x, first.y, first.yaw), collisions_known=False)


def _run(robot: P3dxRobot, scanner, policy, truth: _Truth | None, goals, run_dir: Path, bag_path: Path,  # type: ignore[no-untyped-def]
         bag_format: str, config: MissionConfig, site=None,  # type: ignore[no-untyped-def]
         goals_world: list[tuple[float, float]] | None = None, live=None) -> MissionResult:  # type: ignore[no-untyped-def]
    """The mission, one leg per goal, with its bag, live line and report; the route's result (the caller sets
    the exit code; see :mod:`explorer.route`).

    ``goals`` are in the mission's frame (the start pose, the bag's ``map``); ``goals_world`` the same goals
    in the emulated world's frame, when there is one."""
    from explorer.route import combine, goes_on, leg_rows

    goal = goals[0]
    interactive = sys.stdout.isatty()
    # Flushed by the run's own clock: wall time on a robot, robot time in lockstep (so an emulated run's
    # bag is cut into the same chunks however fast the machine runs it).
    logger = BagLogger(bag_path, fmt=bag_format, wall_clock=robot.clock.now).open()  # type: ignore[arg-type]
    if live is not None:
        logger.sinks.append(live.publish)
    start_truth = truth.start if truth is not None else None
    truth_feed = GroundTruthFeed(logger, truth.source, truth.start) if truth is not None else None

    map_due, line_due = _Periodic(config.map_period_s), _Periodic(STATUS_LINE_PERIOD_S, at_start=False)

    def on_cycle(c: CycleInfo) -> None:  # the SIPs go to the bag as the mission reads them (on_state)
        if c.state.sonar:
            logger.sonar(c.stamp, c.state.sonar)
        loc = mission.localiser
        est = loc.estimate()
        if est is not None:
            logger.odometry(c.stamp, loc.odom_pose, velocity=(est.v, est.w), pose_covariance=est.pose_covariance,
                            twist_covariance=est.twist_covariance)
            logger.fused_pose(est)
        logger.tf(c.stamp, loc.odom_pose, loc.map_to_odom)
        logger.cmd_vel(c.stamp, c.command, c.policy_action)
        logger.cycle_time(c.stamp, c.compute_s, c.total_s, c.scan.stamp if c.new_scan and c.scan is not None else None)
        d = mission.last_decision
        logger.waypoint(c.stamp, None if d is None or d.waypoint is None else tuple(d.waypoint), robot_xy=c.pose[:2])
        if c.decision is not None and mission.memory is not None:  # a new choice: its path round the walls
            logger.plan(c.stamp, mission.memory.path)
        if c.safety is not None:
            logger.safety(c.safety)
        if map_due(c.stamp) and mission.memory is not None:
            logger.map(c.stamp, mission.grid)
            m = mission.memory
            logger.nodes(c.stamp, open_nodes=m.open, visited=m.visited, deleted=m.deleted, target=m.target)
        if truth_feed is not None:  # the emulator's truth is in its world; the bag's map frame is the start frame
            truth_feed.poses()
        goal = mission.goal
        line = (f"to goal {math.hypot(goal[0] - c.pose[0], goal[1] - c.pose[1]):6.2f} m | travelled {c.distance_m:6.2f} m"
                f" | {c.elapsed_s:6.1f} s | waypoint "
                + ("-" if d is None or d.waypoint is None else f"({d.waypoint[0]:.1f}, {d.waypoint[1]:.1f})"))
        if interactive:
            typer.echo("\r" + line + "   ", nl=False)
        elif line_due(c.stamp):
            typer.echo(line)

    mission = Mission(robot, scanner, policy, config, on_cycle=on_cycle, on_state=logger.sip,
                      on_scan=lambda scan, t: logger.scan(scan, received=t))
    # Ctrl-C, and a service manager's or a batch system's stop: end the mission, stop the robot, close the bag.
    previous = {sig: signal.signal(sig, lambda *_: mission.request_stop()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        assert robot.params is not None
        logger.static_tf(robot.clock.now(), mission.mount, sonar_poses=robot.params.sonar_poses)
        legs = []
        for k, goal in enumerate(goals):
            if len(goals) > 1:
                typer.echo(f"goal {k + 1} of {len(goals)}: ({goal[0]:.2f}, {goal[1]:.2f}) m in the start frame")
            logger.goal(robot.clock.now(), goal)
            legs.append(mission.run(goal))
            if not goes_on(legs[-1]) or mission.stop_requested:
                break
        result = combine(legs)
        if robot.connected and not robot.lost:  # else there is no one to tell: the watchdog has stopped it
            robot.enable_motors(False)
        logger.map(robot.clock.now(), mission.grid)
        if truth_feed is not None:
            truth_feed.collisions()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        logger.close()
    truth_xy = truth_in_map(truth.source.ground_truth, start_truth) if truth is not None else None
    collisions = [between(start_truth, (e.x, e.y, 0.0))[:2] for e in truth.source.collision_events] \
        if truth is not None else []
    last = len(legs) - 1
    extra = {"goal_frame": "map: the robot's pose at start (x ahead, y left); the bag's map frame",
             "goal_map_frame": list(goals[last]),
             "goal_world_frame": None if goals_world is None else list(goals_world[last]),
             "bag": str(bag_path), "strategy": config.strategy,
             "incidents": [list(i) for i in result.incidents], "bag_truncated": logger.truncated,
             "controller_resets": robot.controller_resets}
    if len(goals) > 1:
        extra["legs"] = leg_rows(legs, goals) + [{"leg": k + 1, "goal": list(g), "outcome": "not started"}
                                                 for k, g in enumerate(goals) if k > last]
        extra["goals_world_frame"] = None if goals_world is None else [list(g) for g in goals_world]
    if logger.truncated is not None:  # mission time of the bag's last message, and what it left out
        bag_end = logger.last_stamp_s
        extra["bag_truncated_at_s"] = None if bag_end is None else round(bag_end - result.started_at, 2)
        extra["bag_messages_dropped"] = logger.dropped
    if truth is not None:
        extra["truth_source"] = "emulator" if truth.collisions_known else "simulator SIMSTAT (pose only)"
    if site is not None:
        extra["emulator_collisions"] = site.robot.collisions
    if result.localisation is not None:
        extra["localisation"] = result.localisation.as_dict()
    if result.arrival is not None:
        extra["arrival_check"] = {"confident": result.arrival.confident, "reason": result.arrival.reason,
                                  "std_toward_goal_m": round(result.arrival.std_toward_goal_m, 4)}
    files = write_report(run_dir, RunRecord.from_mission(result, goals[last], memory=mission.memory, truth=truth_xy,
                                                         collision_points=collisions, extra=extra,
                                                         truth_knows_contacts=truth is None or truth.collisions_known),
                         grid=mission.grid)
    typer.echo(("\n" if interactive else "") + files.text)
    typer.echo(where_files_went(files, bag_path))
    return result


def where_files_went(files, bag_path: Path) -> str:  # type: ignore[no-untyped-def]
    """The closing lines of a run: where its report, summary and bag are."""
    written = [p.name for p in (files.summary_txt, files.summary_json, files.png, files.map_yaml) if p is not None]
    return f"report: {files.directory}/ ({', '.join(written)})\nbag:    {bag_path}"


def main() -> None:
    sys.argv[1:] = _repeated_goals(sys.argv[1:])
    run_app(app, "p3dx-explore")


def _repeated_goals(argv: list[str]) -> list[str]:
    """``--goal X Y`` given again: typer takes one pair per option, so the second and later pairs travel as
    the hidden ``--more-goal "X Y"``, in order. A ``--goal`` without two values is left for typer to refuse."""
    out, seen, i = [], False, 0
    while i < len(argv):
        if argv[i] == "--goal" and i + 2 < len(argv):
            if seen:
                out += ["--more-goal", f"{argv[i + 1]} {argv[i + 2]}"]
            else:
                out += argv[i:i + 3]
            seen, i = True, i + 3
            continue
        out.append(argv[i])
        i += 1
    return out


if __name__ == "__main__":
    main()
