"""What the live view costs a cycle: the same lockstep mission through ``p3dx-explore``'s own path, with the
Foxglove server on and a client subscribed to every topic, and with it off, alternately. Prints one JSON
object.

Run: ``python benchmarks/live.py [--repeats 3] [--world simple_rooms] [--task 1]``.

Publishing runs after the command is sent (the cycle's deferred side), so the control path (SIP to
command) should not move; the figure of the issue is the per-cycle publishing time (goal: at most 0.3 ms),
timed around every message handed to the server, summed per cycle.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import multiprocessing
import socket
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np


def _subscriber(port: int, stop, results) -> None:  # type: ignore[no-untyped-def]
    """A Foxglove client, in a process of its own as a viewer would be, that subscribes to every channel
    it is told of and puts the counts of what it received on ``results`` once ``stop`` is set.

    In a thread of the benchmark's own process (as it first was) its decoding of 10 MB of frames
    competed with the mission for the interpreter and doubled the control path's median (4.6 ms
    against 2.2 ms with the view off), which is the benchmark's cost, not the view's."""
    counts: dict = {}
    try:
        _receive(port, stop, counts)
    finally:
        results.put(counts)


def _receive(port: int, stop, counts: dict) -> None:  # type: ignore[no-untyped-def]
    from websockets.sync.client import connect

    deadline = time.monotonic() + 30
    while True:
        try:
            ws = connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"], open_timeout=5)
            break
        except OSError:
            if time.monotonic() > deadline:
                return
            time.sleep(0.05)
    with ws:
        while not stop.is_set():
            try:
                message = ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            except Exception:  # the server went away at the end of the run
                return
            if isinstance(message, str):
                doc = json.loads(message)
                if doc.get("op") == "advertise":
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                        {"id": c["id"], "channelId": c["id"]} for c in doc["channels"]]}))
            else:
                counts["messages"] = counts.get("messages", 0) + 1
                counts["bytes"] = counts.get("bytes", 0) + len(message)


def one_run(world, task: dict, live: bool) -> dict:  # type: ignore[no-untyped-def]
    from explorer import cli
    from explorer.bag import make_typestore
    from explorer.bag.schemas import TOPICS
    from explorer.live import LiveView
    from explorer.mission import MissionConfig
    from explorer.policy.onnx_policy import OnnxPolicy
    from p3dx_driver.clock import FakeClock
    from p3dx_driver.emulator.arcos_robot import EmulatorConfig
    from p3dx_driver.emulator.lasers import lockstep_scanner
    from p3dx_driver.emulator.site import Site
    from p3dx_driver.odometry.frames import between
    from p3dx_driver.robot import P3dxRobot
    from p3dx_driver.transport.lockstep import LockstepLink

    start = (task["start"][0], task["start"][1], task["start_yaw"])
    goal = between(start, (task["goal"][0], task["goal"][1], 0.0))[:2]
    site, clock = Site(world, EmulatorConfig(start_pose=start)), FakeClock()
    robot = P3dxRobot(LockstepLink(site.robot, clock))
    robot.handshake()
    scanner = lockstep_scanner("rplidar", site, clock)
    view, client, per_cycle = None, None, {}
    if live:
        spawn = multiprocessing.get_context("spawn")
        stop, results = spawn.Event(), spawn.Queue()
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        view = LiveView("127.0.0.1", port, make_typestore(), TOPICS)
        publish = view.publish

        def timed(topic: str, typename: str, t_ns: int, data: bytes) -> None:
            t0 = time.perf_counter()
            publish(topic, typename, t_ns, data)
            key = round(clock.now(), 2)
            per_cycle[key] = per_cycle.get(key, 0.0) + time.perf_counter() - t0

        view.publish = timed  # type: ignore[method-assign]
        client = spawn.Process(target=_subscriber, args=(port, stop, results), daemon=True)
        client.start()
        time.sleep(3.0)  # started, connected and subscribed before the mission starts
    with tempfile.TemporaryDirectory() as tmp, contextlib.redirect_stdout(io.StringIO()):
        with robot, scanner:
            result = cli._run(robot, scanner, OnnxPolicy(), cli._emulator_truth(site), [goal], Path(tmp),
                              Path(tmp) / "bag", "mcap", MissionConfig(goal=goal, time_limit_s=120.0), site,
                              live=view)
    counts: dict = {}
    if client is not None:
        stop.set()
        counts = results.get(timeout=30)
        client.join(5)
    if view is not None:
        view.close()
    ms = np.array(result.cycle_compute_s) * 1e3
    live_ms = np.array(list(per_cycle.values())) * 1e3 if per_cycle else np.zeros(1)
    return {"live": live, "outcome": result.outcome, "cycles": len(ms),
            "control_median_ms": round(float(np.median(ms)), 3), "control_p99_ms": round(float(np.percentile(ms, 99)), 3),
            "publish_ms_per_cycle_median": round(float(np.median(live_ms)), 3) if live else None,
            "publish_ms_per_cycle_p99": round(float(np.percentile(live_ms, 99)), 3) if live else None,
            "publish_ms_per_cycle_mean": round(float(live_ms.mean()), 3) if live else None,
            "client_messages": counts.get("messages"), "client_bytes": counts.get("bytes")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--world", default="simple_rooms")
    ap.add_argument("--task", type=int, default=1)
    args = ap.parse_args()
    from explorer.campaign import load_world

    world, tasks = load_world("dev", args.world)
    runs = []
    for _ in range(args.repeats):
        for live in (True, False):
            runs.append(one_run(world, tasks[args.task], live))
    on = [r for r in runs if r["live"]]
    off = [r for r in runs if not r["live"]]
    print(json.dumps({
        "world": args.world, "task": args.task, "repeats": args.repeats,
        "publish_ms_per_cycle_median": [r["publish_ms_per_cycle_median"] for r in on],
        "publish_ms_per_cycle_p99": [r["publish_ms_per_cycle_p99"] for r in on],
        "control_median_ms_live_on": [r["control_median_ms"] for r in on],
        "control_median_ms_live_off": [r["control_median_ms"] for r in off],
        "control_median_ratio_on_over_off": round(statistics.median(r["control_median_ms"] for r in on)
                                                  / statistics.median(r["control_median_ms"] for r in off), 3),
        "client_messages": [r["client_messages"] for r in on], "runs": runs}, indent=1))


if __name__ == "__main__":
    main()
