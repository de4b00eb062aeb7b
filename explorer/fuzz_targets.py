"""Every decoder of outside bytes in the stack, as one function of ``bytes``, for fuzzing.

The contract each must keep, whatever it is fed: return, or raise one of the project's own errors
(:class:`~p3dx_driver.errors.P3dxError`); never another exception, never a hang. A target feeds the
decoder as the stack does (stream decoders across two reads, split where the input's first byte says)
and hands what it decodes to the parsers the clients apply next.

:data:`TARGETS` maps a name to a :class:`Target`: the function and a few valid inputs to start mutating
from. ``benchmarks/fuzz.py`` drives them with atheris (coverage-guided, 10^6 inputs each);
``tests/fuzz/test_decoders_fuzz.py`` gives each a short hypothesis run in CI.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from p3dx_driver.errors import P3dxError

#: Where decoders that name a file say it came from.
FUZZ_PATH = Path("fuzz-input")


@dataclass(frozen=True)
class Target:
    fn: Callable[[bytes], None]
    seeds: Callable[[], list[bytes]]


def _split(data: bytes) -> tuple[bytes, bytes]:
    """Two reads of a stream, cut where the first byte says: decoders must carry state across reads."""
    if not data:
        return b"", b""
    cut = data[0] % (len(data) + 1)
    return data[1:cut + 1], data[cut + 1:]


# ----------------------------------------------------------------------------------------- ARCOS
def arcos_stream(data: bytes) -> None:
    """The robot link as the driver reads it: frames, then each by its type to its parser."""
    from p3dx_driver.protocol import sim
    from p3dx_driver.protocol.config import parse_config
    from p3dx_driver.protocol.framing import FrameDecoder
    from p3dx_driver.protocol.sip import (CONFIG_PACKET, ENCODER_PACKET, GYRO_PACKET, parse_encoder, parse_gyro,
                                          parse_identity, parse_sip)

    decoder = FrameDecoder()
    for part in _split(data):
        for frame in decoder.feed(part):
            t, payload = frame.type, frame.payload
            if t & 0xF0 == 0x30:
                parse_sip(t, payload)
            elif t == CONFIG_PACKET:
                parse_config(payload)
            elif t == ENCODER_PACKET:
                parse_encoder(payload)
            elif t == GYRO_PACKET:
                parse_gyro(payload)
            elif t == sim.SIMSTAT_PACKET:
                sim.parse_simstat(payload)
            elif t in sim.SIM_LASER_PACKETS:
                sim.parse_sim_laser(t, payload)
            elif t == 2:
                parse_identity(payload)


def config(data: bytes) -> None:
    from p3dx_driver.protocol.config import parse_config

    parse_config(data)


def encoder(data: bytes) -> None:
    from p3dx_driver.protocol.sip import parse_encoder

    parse_encoder(data)


def gyro(data: bytes) -> None:
    from p3dx_driver.protocol.sip import parse_gyro

    parse_gyro(data)


def sip(data: bytes) -> None:
    """A SIP's payload under a type byte the input chooses (0x32 stopped, 0x33 moving)."""
    from p3dx_driver.protocol.sip import parse_sip

    if data:
        parse_sip(0x32 | (data[0] & 1), data[1:])


def host_commands(data: bytes) -> None:
    """The robot side of the link (the emulator, and what a simulator reads): frames to commands."""
    from p3dx_driver.protocol.commands import decode_command
    from p3dx_driver.protocol.framing import FrameDecoder

    decoder = FrameDecoder()
    for part in _split(data):
        for frame in decoder.feed(part):
            decode_command(frame)


def _arcos_seeds() -> list[bytes]:
    from p3dx_driver.clock import FakeClock
    from p3dx_driver.emulator.arcos_robot import ArcosEmulator, EmulatorConfig, GyroError
    from p3dx_driver.robot import P3dxRobot
    from p3dx_driver.transport.lockstep import LockstepLink

    emu = ArcosEmulator(EmulatorConfig(gyro=GyroError()))
    link = LockstepLink(emu, FakeClock())
    robot = P3dxRobot(link)
    robot.handshake()
    robot.enable_motors(True)
    robot.drive(0.3, 0.2)
    out = []
    for _ in range(3):
        link.clock.advance_to(link.clock.now() + 0.1)
        emu.advance(link.clock.now())
        out.append(emu.take_output())
    robot.close()
    return [b"\x00" + b"".join(out), b"\x40" + out[0]]


def _sip_seeds() -> list[bytes]:
    from p3dx_driver.protocol.framing import FrameDecoder

    frames = FrameDecoder().feed(_arcos_seeds()[0][1:])
    return [b"\x01" + f.payload for f in frames if f.type & 0xF0 == 0x30][:2]


def _payload_seeds(packet_type: int) -> Callable[[], list[bytes]]:
    def seeds() -> list[bytes]:
        from p3dx_driver.protocol.framing import FrameDecoder

        frames = FrameDecoder().feed(_arcos_seeds()[0][1:])
        found = [f.payload for f in frames if f.type == packet_type][:2]
        return found or [b"\x00" * 8]
    return seeds


def _config_seeds() -> list[bytes]:
    from p3dx_driver.emulator.arcos_robot import ArcosEmulator
    from p3dx_driver.protocol.config import encode_config
    from p3dx_driver.protocol.framing import FrameDecoder

    return [FrameDecoder().feed(encode_config(ArcosEmulator().config_packet()))[0].payload]


def _encoder_seeds() -> list[bytes]:
    from p3dx_driver.protocol.framing import FrameDecoder
    from p3dx_driver.protocol.sip import EncoderPacket, encode_encoder

    return [FrameDecoder().feed(encode_encoder(EncoderPacket(123456, -98765)))[0].payload]


def _command_seeds() -> list[bytes]:
    from p3dx_driver.protocol import commands as cmd
    from p3dx_driver.protocol import sim

    return [b"\x00" + cmd.sync(0) + cmd.open_connection() + cmd.vel(300) + cmd.rvel(-20) + cmd.vel2(10, -10)
            + cmd.enable_motors(True) + sim.sim_set_pose(1.0, 2.0, 0.5) + cmd.close_connection()]


# ----------------------------------------------------------------------------------------- lasers
def rplidar(data: bytes) -> None:
    """RPLIDAR device bytes, standard nodes and express capsules, as the client assembles them."""
    from p3dx_driver.lasers.rplidar import protocol as rp

    decoder = rp.ResponseDecoder()
    capsules = []
    for part in _split(data):
        for answer in decoder.feed(part):
            if isinstance(answer, rp.Capsule):
                capsules.append(answer)
            elif isinstance(answer, rp.NodeBatch):
                rp.nodes_to_scan(answer, stamp=0.0, limits=rp.MODELS["A1"])
    for a, b in zip(capsules, capsules[1:]):
        angle, dist, _ = rp.express_samples(a, b)
        rp.to_scan(angle, dist, stamp=0.0, limits=rp.MODELS["A1"])


def _rplidar_seeds(express: bool) -> Callable[[], list[bytes]]:
    def seeds() -> list[bytes]:
        from p3dx_driver.emulator.rplidar_device import RplidarDevice
        from p3dx_driver.lasers.rplidar import protocol as rp

        dev = RplidarDevice(lambda t, a: np.full(np.shape(a), 3.0))
        request = rp.express_scan_request() if express else rp.Request(rp.Command.SCAN)
        dev.receive(request.encode(), 0.0)
        dev.advance(0.3)
        return [b"\x00" + dev.take_output()[:600 if express else 1200]]
    return seeds


def scip(data: bytes) -> None:
    """Hokuyo SCIP 2.0 replies: lines to replies, then the info and scan parsers the client applies."""
    from p3dx_driver.lasers.hokuyo import protocol as sp

    decoder = sp.ReplyDecoder()
    for part in _split(data):
        for reply in decoder.feed(part):
            if reply.echo[:2] in (b"VV", b"PP", b"II"):
                sp.parse_info(reply)
            elif reply.echo[:1] in (b"M", b"G"):
                sp.to_scan(sp.parse_scan(reply), sp.URG_04LX, stamp=0.0)


def _scip_seeds() -> list[bytes]:
    from p3dx_driver.lasers.hokuyo import protocol as sp

    command = sp.single_scan(44, 725)
    values = np.full(725 - 44 + 1, 1500)
    return [b"\x00" + sp.info_reply(b"VV", {"VEND": "Hokuyo", "PROD": "URG-04LX"})
            + sp.scan_reply(sp.ScanRequest.from_command(command), command.encode().rstrip(b"\n"), "00", 1234, values)]


def lms(data: bytes) -> None:
    """SICK LMS2xx telegrams, and the measured values in those that carry them."""
    from p3dx_driver.lasers.lms2xx import protocol as lp

    decoder = lp.TelegramDecoder()
    for part in _split(data):
        for t in decoder.feed(part):
            if t.code == lp.REPLY_VALUES:
                lp.parse_values(t.data)


def _lms_seeds() -> list[bytes]:
    from p3dx_driver.lasers.lms2xx import protocol as lp

    return [b"\x00" + lp.encode_reply(lp.REPLY_VALUES, lp.encode_values(list(range(1000, 1181)))),
            b"\x00" + lp.encode_reply(lp.REPLY_MODE, b"\x00")]


# ----------------------------------------------------------------------------------------- files
def map_yaml(data: bytes) -> None:
    """A map_server YAML (the loader refuses text that is not UTF-8 before parsing)."""
    from p3dx_driver.sim.map_file import parse_map_yaml

    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        return
    parse_map_yaml(text, FUZZ_PATH)


def pgm(data: bytes) -> None:
    """A map image, and its cells (the loader's next step)."""
    from p3dx_driver.sim.map_file import _pixels_to_occupancy, decode_pgm

    pixels = decode_pgm(data, FUZZ_PATH)
    _pixels_to_occupancy(pixels, negate=False, occ_th=0.65, free_th=0.196, mode="trinary")


def toml_config(data: bytes) -> None:
    """``p3dx-explore --config FILE``'s TOML."""
    from explorer.cli import option_defaults

    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        return
    option_defaults(text, {"goal", "vmax", "strategy", "time_limit"}, FUZZ_PATH)


def model_card(data: bytes) -> None:
    """A policy's model card."""
    from explorer.policy.onnx_policy import parse_card

    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        return
    parse_card(text, FUZZ_PATH)


def _map_yaml_seeds() -> list[bytes]:
    return [b"image: map.pgm\nresolution: 0.05\norigin: [-10.0, -5.0, 0.0]\nnegate: 0\n"
            b"occupied_thresh: 0.65\nfree_thresh: 0.196\nmode: trinary  # comment\n"]


def _pgm_seeds() -> list[bytes]:
    return [b"P5\n# map\n4 3\n255\n" + bytes(range(0, 240, 20)), b"P2\n3 2\n15\n0 5 10\n15 3 7\n"]


def _toml_seeds() -> list[bytes]:
    return [b'goal = [12.0, -3.0]\nvmax = 0.3\nstrategy = "idle"\n[section]\nkey = 1\n']


def _card_seeds() -> list[bytes]:
    from explorer.policy.onnx_policy import DEFAULT_MODEL

    return [DEFAULT_MODEL.with_suffix(".json").read_bytes()]


TARGETS: dict[str, Target] = {
    "arcos stream (frames, SIP, CONFIG, ENCODER, gyro, simulator packets)": Target(arcos_stream, _arcos_seeds),
    "SIP payload": Target(sip, _sip_seeds),
    "CONFIG payload": Target(config, _config_seeds),
    "ENCODER payload": Target(encoder, _encoder_seeds),
    "gyro payload": Target(gyro, _payload_seeds(0x98)),
    "host commands (the robot side)": Target(host_commands, _command_seeds),
    "RPLIDAR standard": Target(rplidar, _rplidar_seeds(express=False)),
    "RPLIDAR express": Target(rplidar, _rplidar_seeds(express=True)),
    "Hokuyo SCIP 2.0": Target(scip, _scip_seeds),
    "SICK LMS2xx telegrams": Target(lms, _lms_seeds),
    "map YAML": Target(map_yaml, _map_yaml_seeds),
    "map PGM": Target(pgm, _pgm_seeds),
    "TOML config": Target(toml_config, _toml_seeds),
    "model card": Target(model_card, _card_seeds),
}


def run_one(target: Target, data: bytes) -> None:
    """Call ``target`` on ``data``; the project's own errors are the decoders' answer to bad input."""
    try:
        target.fn(data)
    except P3dxError:
        pass
