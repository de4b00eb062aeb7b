"""Bags whose writer was killed (SIGKILL, power loss) made readable again: every complete chunk copied
into a new bag beside the original, which is never modified. ``p3dx-bag-recover`` is the command."""

from __future__ import annotations

import logging
import shutil
import struct
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from rosbags.typesys import Stores, get_typestore, get_types_from_msg

from p3dx_driver.errors import BagError

log = logging.getLogger(__name__)


def _is_readable(path: Path) -> bool:
    try:
        if path.is_file() and path.suffix == ".bag":
            from rosbags.rosbag1 import Reader as Reader1

            with Reader1(path):
                return True
        from rosbags.rosbag2 import Reader

        with Reader(path):
            return True
    except Exception:  # any reader error means "not readable as it is"
        return False


def recover_bag(path: str | Path, dst: str | Path | None = None) -> Path:
    """Turn an unfinalised bag (writer killed, power lost) into a readable one; return its path.

    A bag that already opens is returned as it is. Otherwise every complete chunk is copied, in order,
    into a new bag next to it: ``<dir>_recovered/`` for a rosbag2 MCAP bag directory or bare ``.mcap``
    file, ``<name>_recovered.bag`` for ROS 1. Messages of the chunk that was open at the crash are lost
    (about ``flush_period_s`` of them with :class:`BagLogger`). The original is never modified.

    :param dst: where to write the recovered bag instead (must not exist).
    :raises BagError: nothing recoverable (no messages, not a bag), or ``dst`` exists.
    """
    src = Path(path)
    if not src.exists():
        raise BagError(f"{src}: no such bag")
    if _is_readable(src):
        return src
    if src.suffix == ".bag":
        out = Path(dst) if dst is not None else src.with_name(f"{src.stem}_recovered.bag")
        _check_dst(out)
        _recover_ros1(src, out)
    else:
        mcap = src if src.is_file() else _single_mcap(src)
        out = Path(dst) if dst is not None else src.with_name(f"{src.name if src.is_dir() else src.stem}_recovered")
        _check_dst(out)
        try:
            _recover_mcap(mcap, out)
        except BaseException:
            shutil.rmtree(out, ignore_errors=True)
            raise
    return out


def _check_dst(out: Path) -> None:
    if out.exists():
        raise BagError(f"{out}: already exists; remove it or pass another destination")


def _single_mcap(directory: Path) -> Path:
    files = sorted(directory.glob("*.mcap"))
    if len(files) != 1:
        raise BagError(f"{directory}: expected one .mcap file, found {len(files)}")
    return files[0]


def _recover_mcap(src: Path, out: Path) -> None:
    try:
        from mcap.exceptions import McapError
        from mcap.reader import NonSeekingReader
    except ImportError:
        raise BagError("recovering an MCAP bag needs the 'mcap' package (pip install mcap)") from None
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.metadata import parse_qos

    writer = Writer(out, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    conns: dict[int, Any] = {}
    count = 0
    try:
        with src.open("rb") as f:
            reader = NonSeekingReader(f, validate_crcs=True)
            try:
                for schema, channel, message in reader.iter_messages(log_time_order=False):
                    conn = conns.get(channel.id)
                    if conn is None:
                        if schema is None or channel.message_encoding != "cdr":
                            continue
                        text = schema.data.decode()
                        store = get_typestore(Stores.EMPTY)
                        store.register(get_types_from_msg(text, schema.name))
                        qos = channel.metadata.get("offered_qos_profiles", "")
                        conn = conns[channel.id] = writer.add_connection(
                            channel.topic, schema.name, msgdef=text, rihs01=store.hash_rihs01(schema.name),
                            offered_qos_profiles=parse_qos(qos) if qos else [])
                    writer.write(conn, message.log_time, message.data)
                    count += 1
            except (McapError, EOFError, ValueError, OSError, struct.error) as exc:  # the truncated tail
                # (a record cut inside its length field fails in struct.unpack, which is no ValueError)
                log.info("%s: stopped at the truncated tail after %d messages (%s)", src, count, exc)
    finally:
        writer.close()
    if count == 0:
        shutil.rmtree(out, ignore_errors=True)
        raise BagError(f"{src}: no complete chunk to recover")
    log.info("recovered %d messages from %s into %s", count, src, out)


def _recover_ros1(src: Path, out: Path) -> None:
    """Walk an unindexed ROS 1 bag chunk by chunk with rosbags' own record parser and re-write it."""
    import bz2
    from io import BytesIO

    import lz4.frame
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag1.reader import Header, ReaderError, RecordType, read_bytes, read_uint32
    from rosbags.typesys.msg import normalize_msgtype

    decompress = {"none": lambda b: b, "bz2": bz2.decompress, "lz4": lz4.frame.decompress}
    conn_defs: dict[int, dict[str, Any]] = {}
    msgs: list[tuple[int, int, bytes]] = []
    size = src.stat().st_size
    with src.open("rb") as f:
        if f.read(13) != b"#ROSBAG V2.0\n":
            raise BagError(f"{src}: not a ROS 1 (v2.0) bag")
        try:
            Header.read(f, RecordType.BAGHEADER)
            read_bytes(f, read_uint32(f))  # the header record's padding
            while f.tell() < size:
                header = Header.read(f)
                data = read_bytes(f, read_uint32(f))
                if header.get_uint8("op") != RecordType.CHUNK:
                    continue  # IDXDATA: the index is rebuilt by the writer
                data = decompress[header.get_string("compression")](data)
                chunk = BytesIO(data)
                while chunk.tell() < len(data):
                    inner = Header.read(chunk)
                    body = read_bytes(chunk, read_uint32(chunk))
                    op = inner.get_uint8("op")
                    if op == RecordType.CONNECTION:
                        info = Header.read(BytesIO(len(body).to_bytes(4, "little") + body))
                        conn_defs.setdefault(inner.get_uint32("conn"), {
                            "topic": inner.get_string("topic"), "type": info.get_string("type"),
                            "md5sum": info.get_string("md5sum"), "msgdef": info.get_string("message_definition"),
                            "latching": int(info["latching"]) if "latching" in info else None})
                    elif op == RecordType.MSGDATA:
                        msgs.append((inner.get_uint32("conn"), inner.get_time("time"), body))
        except ReaderError as exc:
            log.info("%s: stopped at the truncated tail (%s)", src, exc)
    if not msgs:
        raise BagError(f"{src}: no complete chunk to recover")
    writer = Writer1(out)
    writer.open()
    try:
        conns: dict[int, Any] = {}
        for cid, t_ns, body in msgs:
            conn = conns.get(cid)
            if conn is None:
                d = conn_defs[cid]
                conn = conns[cid] = writer.add_connection(d["topic"], normalize_msgtype(d["type"]), msgdef=d["msgdef"],
                                                          md5sum=d["md5sum"], latching=d["latching"])
            writer.write(conn, t_ns, body)
    finally:
        writer.close()
    log.info("recovered %d messages from %s into %s", len(msgs), src, out)


def iter_topics(path: str | Path) -> Iterable[tuple[str, int]]:
    """(topic, message count) of a readable bag, for a quick look (``p3dx-bag-recover --list``)."""
    from rosbags.highlevel import AnyReader

    with AnyReader([Path(path)]) as reader:
        counts: dict[str, int] = {}
        for c in reader.connections:
            counts[c.topic] = counts.get(c.topic, 0) + c.msgcount
    return sorted(counts.items())
