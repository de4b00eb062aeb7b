"""The live view (``p3dx-explore --live [HOST:]PORT``): the run's topics, as the bag has them, served over
the Foxglove WebSocket protocol while the robot drives.

Every message the :class:`~explorer.bag.BagLogger` writes goes out here too, the very CDR bytes with the
very ROS 2 message definitions (``ros2msg`` schemas from the logger's typestore): what Foxglove shows live
is what the bag will hold, and its 3D panel finds the map, the scan, the robot's frames, the plan, the
nodes and the waypoint on the same topics and frames. A client that connects mid-run is sent the latest
``/tf_static``, ``/map`` and ``/goal_pose`` when it subscribes, so it sees the frames and the map at once.

Every topic of the bag's layout is a channel before the server listens, so a client learns them all as it
connects. Channels created later, while a client is connected, were advertised to it in a race: on a loaded
machine a client's subscription to ``/scan`` came back "unknown channel" and it never got a scan.

It uses ``foxglove-sdk`` (the maintained Python SDK of Foxglove; MIT licence; the ``live`` extra). The
server binds loopback unless told a host. A cycle only queues its messages (after the command is sent);
the server's own thread serialises nothing more, copies only what a client subscribed to, and sends it.
"""

from __future__ import annotations

import logging
import queue
import threading
from typing import Any

from p3dx_driver.errors import ConfigError

log = logging.getLogger(__name__)

#: Where ``--live PORT`` listens unless a host is given.
DEFAULT_HOST = "127.0.0.1"
#: Messages the server keeps queued for a slow client before it drops it (a viewer on a loaded laptop).
BACKLOG = 4096
#: Messages queued for the server's thread at most (a few seconds of a run's topics).
QUEUE_MESSAGES = 2000
#: Topics whose latest message a newly subscribed client is sent (they are logged once, or seldom).
LATCHED = ("/tf_static", "/map", "/goal_pose")


def parse_address(text: str) -> tuple[str, int]:
    """``[HOST:]PORT`` to (host, port). :raises ConfigError: not that form, or a port out of range."""
    host, _, port = text.rpartition(":")
    try:
        number = int(port)
    except ValueError:
        raise ConfigError(f"--live takes [HOST:]PORT, not {text!r}") from None
    if not 0 < number < 65536:
        raise ConfigError(f"--live port {number} is outside 1..65535")
    return host or DEFAULT_HOST, number


class LiveView:
    """A Foxglove WebSocket server fed by a bag logger (:meth:`publish` is a :attr:`BagLogger.sinks` entry).

    :param topics: topic -> ROS 2 message type of every topic the logger may write (the bag's layout).
    :raises ConfigError: the address cannot be listened on (in use, not this machine's), or
        ``foxglove-sdk`` is not installed.
    """

    def __init__(self, host: str, port: int, typestore: Any, topics: dict[str, str]) -> None:
        try:
            import foxglove
        except ImportError:
            raise ConfigError("--live needs foxglove-sdk: pip install 'p3dx-explore[live]'") from None
        self._context = foxglove.Context()
        self._channels: dict[str, Any] = {}
        for topic, typename in topics.items():
            text, _ = typestore.generate_msgdef(typename, ros_version=2)
            schema = foxglove.Schema(name=typename, encoding="ros2msg", data=text.encode())
            self._channels[topic] = foxglove.Channel(topic, schema=schema, message_encoding="cdr",
                                                     context=self._context)
        self._latest: dict[str, tuple[bytes, int]] = {}
        self._lock = threading.Lock()
        view = self

        class _Listener(foxglove.ServerListener):  # type: ignore[misc, name-defined]
            def on_subscribe(self, client: Any, channel: Any) -> None:
                view._resend(channel.topic)

        try:
            self._server = foxglove.start_server(name="p3dx-explore", host=host, port=port, context=self._context,
                                                 server_listener=_Listener(), message_backlog_size=BACKLOG)
        except Exception as exc:  # the SDK raises its own error types for a bind that fails
            raise ConfigError(f"--live cannot listen on {host}:{port}: {str(exc).strip().splitlines()[0]}") from None
        self.host, self.port = host, self._server.port
        #: Messages not served because the queue to the server's thread was full.
        self.dropped = 0
        self._queue: queue.Queue = queue.Queue(maxsize=QUEUE_MESSAGES)
        self._thread = threading.Thread(target=self._pump, name="live-view", daemon=True)
        self._thread.start()
        log.info("live view on ws://%s:%d (Foxglove: open connection, Foxglove WebSocket)", host, self.port)

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def publish(self, topic: str, typename: str, t_ns: int, data: bytes) -> None:
        """One message, as the bag writes it: its topic, ROS 2 type, bag time (ns) and CDR bytes. Queued
        for the server's thread and never waited on: a slow or stalled client costs dropped live messages
        (:attr:`dropped`), never a late cycle."""
        try:
            self._queue.put_nowait((topic, typename, t_ns, data))
        except queue.Full:
            self.dropped += 1

    def _pump(self) -> None:
        while (item := self._queue.get()) is not None:
            topic, _, t_ns, data = item
            channel = self._channels[topic]
            if topic in LATCHED:
                with self._lock:
                    self._latest[topic] = (bytes(data), t_ns)
            if channel.has_sinks():  # the SDK takes bytes, not views: a copy only for what a client asked for
                channel.log(bytes(data), log_time=t_ns)

    def _resend(self, topic: str) -> None:
        with self._lock:
            latest = self._latest.get(topic)
        if latest is not None:
            self._channels[topic].log(latest[0], log_time=latest[1])

    def close(self) -> None:
        self._queue.put(None)
        self._thread.join(5.0)
        try:
            self._server.stop()
        except Exception as exc:  # stopping is best effort at the end of a run
            log.debug("live view stop: %s", exc)
