"""``p3dx-explore --live``: a real WebSocket client on the Foxglove protocol subscribes to a running mission's
``/scan`` and ``/map`` and decodes what it receives with the bag's own message definitions."""

from __future__ import annotations

import json
import signal
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("foxglove", reason="the live view needs foxglove-sdk (the 'live' or 'dev' extra)")
from websockets.exceptions import ConnectionClosed  # noqa: E402
from websockets.sync.client import connect  # noqa: E402

from explorer.bag import make_typestore  # noqa: E402
from explorer.live import parse_address  # noqa: E402
from p3dx_driver.errors import ConfigError  # noqa: E402

CLI = [sys.executable, "-c", "from explorer.cli import main; main()"]
#: The Foxglove WebSocket subprotocol foxglove-sdk speaks.
SUBPROTOCOL = "foxglove.sdk.v1"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_client_subscribes_to_scan_and_map_and_decodes_them(tmp_path: Path) -> None:
    port = _free_port()
    proc = subprocess.Popen([*CLI, "--emulator", "--realtime", "--world", "simple_rooms", "--live", str(port),
                             "--report", str(tmp_path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ts = make_typestore()
    got: dict[str, list] = {"/scan": [], "/map": []}
    closes: list[str] = []
    try:
        assert proc.stdout is not None
        assert f"ws://127.0.0.1:{port}" in proc.stdout.readline()
        deadline = time.monotonic() + 90
        # A server may drop a client that falls behind (this machine may be loaded): connect again. The
        # map is one message of width x height bytes; it grows by 256-cell chunks, and at 4 x 4 chunks it
        # passes the 1 MiB that websockets accepts by default, so the client takes messages of any size,
        # as Foxglove's own does.
        while time.monotonic() < deadline and not (len(got["/scan"]) >= 5 and got["/map"]):
            try:
                ws = connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], open_timeout=5, max_size=None)
            except OSError:
                time.sleep(0.2)
                continue
            with ws:
                try:
                    _receive(ws, ts, got, deadline)
                except ConnectionClosed as closed:
                    closes.append(str(closed))
                    continue
    finally:
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    assert len(got["/scan"]) >= 5 and got["/map"], (
        f"in 90 s: {len(got['/scan'])} /scan and {len(got['/map'])} /map received, connections closed: {closes}; "
        f"the mission's stderr:\n{err[-3000:]}")
    scan, grid = got["/scan"][-1], got["/map"][-1]
    assert scan.header.frame_id == "laser" and len(scan.ranges) > 100 and scan.range_max > 1.0
    assert grid.header.frame_id == "map" and grid.info.width * grid.info.height == len(grid.data) > 0
    assert (tmp_path / "summary.json").exists()  # the run went on to its end, report and all


def _receive(ws, ts, got: dict[str, list], deadline: float) -> None:  # type: ignore[no-untyped-def]
    """Subscribe to the wanted topics as they are advertised, and decode what comes, until enough or the
    deadline."""
    channels: dict[int, dict] = {}
    while time.monotonic() < deadline and not (len(got["/scan"]) >= 5 and got["/map"]):
        message = ws.recv(timeout=10)
        if isinstance(message, str):
            doc = json.loads(message)
            if doc.get("op") == "advertise":
                for c in doc["channels"]:
                    if c["topic"] in got:
                        channels[c["id"]] = c
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": c["id"], "channelId": c["id"]}]}))
            continue
        opcode, sub, _ = struct.unpack_from("<BIQ", message)
        assert opcode == 1
        c = channels[sub]
        assert c["encoding"] == "cdr" and c["schemaEncoding"] == "ros2msg"
        got[c["topic"]].append(ts.deserialize_cdr(message[13:], c["schemaName"]))


def test_live_on_a_port_in_use_is_one_line_before_the_robot_moves(tmp_path: Path) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        proc = subprocess.run([*CLI, "--emulator", "--live", str(port), "--report", str(tmp_path / "run")],
                              capture_output=True, text=True, timeout=60)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 1 and len(lines) == 1 and f"cannot listen on 127.0.0.1:{port}" in lines[0], proc.stderr
    assert not (tmp_path / "run" / "summary.json").exists()


@pytest.mark.parametrize("text, want", [("8765", ("127.0.0.1", 8765)), ("0.0.0.0:9000", ("0.0.0.0", 9000))])
def test_the_address_is_host_and_port_with_loopback_by_default(text: str, want: tuple[str, int]) -> None:
    assert parse_address(text) == want


@pytest.mark.parametrize("text", ["nine", "127.0.0.1:", "70000"])
def test_a_bad_address_is_refused(text: str) -> None:
    with pytest.raises(ConfigError):
        parse_address(text)
