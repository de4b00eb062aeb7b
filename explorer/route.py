"""Routes: several goals in one run (``--goal`` repeated, ``--route FILE``, ``--return-home``), and the one
result a route's legs make for the report.

A route file is YAML::

    # goals in the frame --goal uses: the start pose on a robot, the world's in the emulator
    goals:
      - [12.0, -3.0]
      - [20.0, 4.0]
    return_home: true      # optional: the start as the last goal

Legs run in order with the map and the node memory carried over (:meth:`Mission.run`). A leg that ends
``unreachable``, ``timeout`` or ``unconfirmed`` is recorded and the route goes on to the next goal (the
place may be closed off; the others may not); any other ending (a stop, a lost link or laser, the e-stop,
the battery) ends the route there, since the robot itself can go no further.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from pathlib import Path

from explorer.mission import MissionResult
from p3dx_driver.errors import ConfigError

#: Leg endings after which the route goes on to its next goal.
SKIPPABLE = frozenset({"unreachable", "timeout", "unconfirmed"})


@dataclass(frozen=True)
class Route:
    goals: tuple[tuple[float, float], ...]
    return_home: bool = False


def parse_route(text: str, source: Path) -> Route:
    """A route file's goals (pure: ``source`` only names it in messages).

    :raises ConfigError: not YAML, no ``goals`` list, or a goal that is not two finite numbers (its line
        named).
    """
    import yaml

    try:
        root = yaml.compose(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{source}:{where} not valid YAML ({getattr(exc, 'problem', None) or exc})") from None
    if not isinstance(root, yaml.MappingNode):
        raise ConfigError(f"{source}: a route is a mapping with a 'goals' list")
    entries = {k.value: v for k, v in root.value if isinstance(k, yaml.ScalarNode)}
    unknown = sorted(set(entries) - {"goals", "return_home"})
    if unknown:
        raise ConfigError(f"{source}: unknown key(s) {', '.join(unknown)}; a route has goals and return_home")
    node = entries.get("goals")
    if not isinstance(node, yaml.SequenceNode) or not node.value:
        raise ConfigError(f"{source}: no 'goals' list (each goal [x, y] in metres)")
    goals = []
    for item in node.value:
        line = item.start_mark.line + 1
        values = item.value if isinstance(item, yaml.SequenceNode) else None
        try:
            goal = tuple(float(v.value) for v in values) if values is not None and all(
                isinstance(v, yaml.ScalarNode) for v in values) else ()
        except ValueError:
            goal = ()
        if len(goal) != 2 or not all(math.isfinite(g) for g in goal):
            raise ConfigError(f"{source}: line {line}: a goal is [x, y], two finite numbers in metres")
        goals.append(goal)
    home = entries.get("return_home")
    back = False
    if home is not None:
        if not isinstance(home, yaml.ScalarNode) or home.value.lower() not in ("true", "false", "yes", "no"):
            raise ConfigError(f"{source}: line {home.start_mark.line + 1}: return_home is true or false")
        back = home.value.lower() in ("true", "yes")
    return Route(tuple(goals), back)  # type: ignore[arg-type]


def load_route(path: Path) -> Route:
    """:func:`parse_route` of a file. :raises ConfigError: unreadable, or as :func:`parse_route`."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read the route {path}: {getattr(exc, 'strerror', None) or exc}") from None
    return parse_route(text, path)


def goes_on(leg: MissionResult) -> bool:
    """Does the route go on to its next goal after this leg?"""
    return leg.success or leg.outcome in SKIPPABLE


def combine(legs: list[MissionResult]) -> MissionResult:
    """One result for the whole route: reached only if every leg was; otherwise the first leg that was
    not gives the outcome and its reason (numbered). Times, distances, contacts and the cycle records add
    up; the localiser's health and the last arrival check are the last leg's."""
    if len(legs) == 1:
        return legs[0]
    failed = next((k for k, leg in enumerate(legs) if not leg.success), None)
    outcome, reason = ("reached", f"all {len(legs)} goals reached") if failed is None else \
        (legs[failed].outcome, f"goal {failed + 1} of {len(legs)}: {legs[failed].reason}")
    lists = {f.name: [x for leg in legs for x in getattr(leg, f.name)] for f in fields(MissionResult)
             if isinstance(getattr(legs[0], f.name), list)}
    lists["incidents"] = [(round(leg.started_at - legs[0].started_at + t, 2), what)
                          for leg in legs for t, what in leg.incidents]
    first_motion = next((leg.started_at - legs[0].started_at + leg.first_motion_s for leg in legs
                         if leg.first_motion_s is not None), None)
    return replace(legs[-1], outcome=outcome, reason=reason, duration_s=sum(leg.duration_s for leg in legs),
                   distance_m=sum(leg.distance_m for leg in legs), contacts=sum(leg.contacts for leg in legs),
                   min_clearance_m=min(leg.min_clearance_m for leg in legs), first_motion_s=first_motion,
                   started_at=legs[0].started_at, **lists)


def leg_rows(legs: list[MissionResult], goals: list[tuple[float, float]]) -> list[dict]:
    """The report's row per leg: its goal (the mission's frame), outcome, reason, time and distance."""
    return [{"leg": k + 1, "goal": [round(g[0], 3), round(g[1], 3)], "outcome": leg.outcome, "reason": leg.reason,
             "time_s": round(leg.duration_s, 1), "distance_m": round(leg.distance_m, 2)}
            for k, (leg, g) in enumerate(zip(legs, goals))]
