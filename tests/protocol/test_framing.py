"""Framing, checksum and the stream decoder (p3dx_driver.protocol.framing).

Worked examples are the ones in firmware_protocol.md §2 (framing, checksum, checked pairs).
"""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from p3dx_driver.errors import ChecksumError, P3dxError, PacketError, ProtocolError
from p3dx_driver.protocol.framing import (
    HEADER,
    MAX_SEND_LENGTH,
    Frame,
    FrameDecoder,
    checksum,
    decode_frame,
    encode_frame,
)

# Modest, deadline-free settings: two slow cores run the whole suite.
FAST = settings(max_examples=60, deadline=None)
# Stream-recovery properties: a random byte string can, with probability about 2**-16 per candidate
# header, contain a *genuinely valid* frame that straddles a good one (an inherent property of the
# wire format, not a decoder bug). Derandomised examples keep such a one-in-65536 coincidence from
# making the suite flaky while still exercising hundreds of distinct streams.
STREAM = settings(max_examples=80, deadline=None, derandomize=True)

# Largest payload that still fits in MAX_SEND_LENGTH: header(2) + count(1) + type(1) + checksum(2).
MAX_SEND_PAYLOAD = MAX_SEND_LENGTH - 6


def h(text: str) -> bytes:
    return bytes.fromhex(text)


def wire(frame: Frame) -> bytes:
    """The bytes a received frame had on the wire, computed independently of encode_frame's send limit."""
    body = bytes((frame.type,)) + frame.payload
    c = checksum(body)
    return HEADER + bytes((len(body) + 2,)) + body + bytes((c >> 8, c & 0xFF))


# --------------------------------------------------------------------------------------------------
# Checksum and single-frame codec against the fact sheet's worked examples (§2, §11)
# --------------------------------------------------------------------------------------------------

CHECKSUM_EXAMPLES = [
    # (name, data bytes the checksum covers, expected checksum)
    ("SYNC0/PULSE", "00", 0x0000),
    ("STOP", "1D", 0x001D),
    ("ENABLE 1", "04 3B 01 00", 0x053B),
    ("VEL 300", "0B 3B 2C 01", 0x373C),
    ("TTY2 'Hi' no NUL (odd length)", "2A 2B 02 48 69", 0x2C1A),
    ("TTY2 'Hi' with NUL", "2A 2B 02 48 69 00", 0x9573),
]


@pytest.mark.parametrize(("name", "data", "expected"), CHECKSUM_EXAMPLES, ids=[e[0] for e in CHECKSUM_EXAMPLES])
def test_checksum_worked_examples(name: str, data: str, expected: int) -> None:
    assert checksum(h(data)) == expected


def test_checksum_steps_for_odd_length() -> None:
    # 2A2B + 0248 = 2C73, then the odd trailing 69 is XORed into the low byte.
    assert (0x2A2B + 0x0248) & 0xFFFF == 0x2C73
    assert 0x2C73 ^ 0x69 == 0x2C1A == checksum(h("2A 2B 02 48 69"))


def test_checksum_wraps_modulo_2_16() -> None:
    assert checksum(h("FF FF 00 02")) == 0x0001
    assert checksum(b"") == 0


# Every packet the fact sheet spells out, as (type, payload, wire bytes).
WIRE_EXAMPLES = [
    ("SYNC0", 0x00, "", "FA FB 03 00 00 00"),
    ("SYNC1", 0x01, "", "FA FB 03 01 00 01"),
    ("SYNC2", 0x02, "", "FA FB 03 02 00 02"),
    ("STOP", 0x1D, "", "FA FB 03 1D 00 1D"),
    ("ENABLE 1", 0x04, "3B 01 00", "FA FB 06 04 3B 01 00 05 3B"),
    ("VEL 300", 0x0B, "3B 2C 01", "FA FB 06 0B 3B 2C 01 37 3C"),
    ("TTY2 no NUL", 0x2A, "2B 02 48 69", "FA FB 07 2A 2B 02 48 69 2C 1A"),
    ("TTY2 with NUL", 0x2A, "2B 02 48 69 00", "FA FB 08 2A 2B 02 48 69 00 95 73"),
    ("RVEL -20", 0x15, "1B 14 00", "FA FB 06 15 1B 14 00 29 1B"),
    ("VEL2 L=-5 R=3", 0x20, "1B FD 04", "FA FB 06 20 1B FD 04 1D 1F"),
    ("SYNC2 reply", 0x02, "4D 79 50 33 44 58 00 50 69 6F 6E 65 65 72 00 70 33 64 78 2D 73 68 00",
     "FA FB 1A 02 4D 79 50 33 44 58 00 50 69 6F 6E 65 65 72 00 70 33 64 78 2D 73 68 00 08 3B"),
    ("example SIP", 0x33,
     "E8 03 00 00 00 00 ED 00 6A 01 7F 00 00 00 00 1F 00 00 02 03 DC 05 04 98 08 00 00 00 FF 00 7F 00 00 C8 00 00 00",
     "FA FB 28 33 E8 03 00 00 00 00 ED 00 6A 01 7F 00 00 00 00 1F 00 00 02 03 DC 05 04 98 08"
     " 00 00 00 FF 00 7F 00 00 C8 00 00 00 C3 26"),
]


@pytest.mark.parametrize(("name", "type_byte", "payload", "raw"), WIRE_EXAMPLES, ids=[e[0] for e in WIRE_EXAMPLES])
def test_encode_and_decode_worked_examples(name: str, type_byte: int, payload: str, raw: str) -> None:
    assert encode_frame(type_byte, h(payload)) == h(raw)
    frame = decode_frame(h(raw))
    assert frame == Frame(type_byte, h(payload))
    assert frame.encode() == h(raw)
    assert FrameDecoder().feed(h(raw)) == [frame]


def test_byte_count_counts_everything_after_itself() -> None:
    raw = encode_frame(0x0B, h("3B 2C 01"))
    assert raw[2] == len(raw) - 3 == 6


# --------------------------------------------------------------------------------------------------
# decode_frame errors
# --------------------------------------------------------------------------------------------------

def test_decode_frame_checksum_error_carries_both_sums() -> None:
    raw = h("FA FB 06 0B 3B 2C 01 37 3D")
    with pytest.raises(ChecksumError) as info:
        decode_frame(raw)
    assert info.value.expected == 0x373C
    assert info.value.actual == 0x373D
    assert info.value.raw == raw
    assert isinstance(info.value, ProtocolError)


@pytest.mark.parametrize(
    "raw",
    [
        "",
        "FA FB 03 00 00",  # too short
        "FB FA 03 00 00 00",  # header swapped
        "FA FA 03 00 00 00",
        "FA FB 04 00 00 00",  # count says one more byte than there is
        "FA FB 03 00 00 00 00",  # one byte too many
        "FA FB 02 00 00 00",  # count below the minimum of 3
    ],
)
def test_decode_frame_rejects_malformed(raw: str) -> None:
    with pytest.raises(ProtocolError):
        decode_frame(h(raw))


def test_encode_frame_enforces_the_200_byte_send_limit() -> None:
    assert len(encode_frame(0x42, bytes(MAX_SEND_PAYLOAD))) == MAX_SEND_LENGTH
    with pytest.raises(PacketError):
        encode_frame(0x42, bytes(MAX_SEND_PAYLOAD + 1))


def test_decode_frame_accepts_count_255() -> None:
    frame = Frame(0x90, bytes(range(252)))
    raw = wire(frame)
    assert len(raw) == 258 and raw[2] == 255
    assert decode_frame(raw) == frame
    assert FrameDecoder().feed(raw) == [frame]


def test_received_oversized_frame_re_encodes() -> None:
    frame = Frame(0x90, bytes(250))
    assert decode_frame(wire(frame)).encode() == wire(frame)


# --------------------------------------------------------------------------------------------------
# Round trips
# --------------------------------------------------------------------------------------------------

frames = st.builds(Frame, st.integers(0, 255), st.binary(max_size=MAX_SEND_PAYLOAD))
# Frames whose payload avoids nothing in particular but stays small, for multi-frame streams.
small_frames = st.builds(Frame, st.integers(0, 255), st.binary(max_size=40))


@FAST
@given(frames)
def test_frame_round_trip(frame: Frame) -> None:
    raw = encode_frame(frame.type, frame.payload)
    assert len(raw) == len(frame.payload) + 6 <= MAX_SEND_LENGTH
    assert raw[:2] == HEADER and raw[2] == len(raw) - 3
    assert decode_frame(raw) == frame
    assert frame.encode() == raw


@FAST
@given(st.integers(0, 255), st.binary(min_size=MAX_SEND_PAYLOAD + 1, max_size=300))
def test_frame_over_send_limit_refused(type_byte: int, payload: bytes) -> None:
    with pytest.raises(PacketError):
        encode_frame(type_byte, payload)


@FAST
@given(frames, st.data())
def test_any_single_bit_flip_is_detected(frame: Frame, data: st.DataObject) -> None:
    raw = bytearray(encode_frame(frame.type, frame.payload))
    # Flip one bit anywhere after the header (a header flip is a framing error, tested elsewhere).
    pos = data.draw(st.integers(3, len(raw) - 1))
    raw[pos] ^= 1 << data.draw(st.integers(0, 7))
    with pytest.raises(ProtocolError):
        decode_frame(bytes(raw))


# --------------------------------------------------------------------------------------------------
# Stream decoder: fixed cases
# --------------------------------------------------------------------------------------------------

SYNC0 = h("FA FB 03 00 00 00")
SIP = h(WIRE_EXAMPLES[-1][3])
VEL300 = h("FA FB 06 0B 3B 2C 01 37 3C")
#: Bytes with no FA in them: feeding these completes any pending (truncated) frame so it is rejected,
#: without ever starting a new candidate header.
FLUSH = bytes(260)


def feed_all(decoder: FrameDecoder, chunks: list[bytes]) -> list[Frame]:
    out: list[Frame] = []
    for chunk in chunks:
        out += decoder.feed(chunk)
    return out


def test_stream_skips_wms2_junk() -> None:
    dec = FrameDecoder()
    assert dec.feed(b"WMS2\r" + SYNC0) == [Frame(0, b"")]
    assert dec.junk_bytes == 5
    assert dec.rejected == 0


def test_stream_fa_fa_fb() -> None:
    # ARIA's receiver loses this packet; ours must not.
    assert FrameDecoder().feed(b"\xfa" + SYNC0) == [Frame(0, b"")]
    assert FrameDecoder().feed(b"\xfa\xfa\xfa" + VEL300) == [decode_frame(VEL300)]


def test_stream_packet_cut_short_by_next_packet() -> None:
    dec = FrameDecoder()
    # The first SIP loses its tail; the second, complete SIP must come out, with no flush needed.
    out = dec.feed(SIP[:17] + SIP)
    assert out == [decode_frame(SIP)]
    assert dec.rejected == 1
    assert isinstance(dec.recent_errors[-1], ChecksumError)


def test_stream_short_packet_cut_by_long_one_then_short_ones() -> None:
    # A cut VEL (count 6) swallowing the start of a SIP: the SIP is still recovered, as are the
    # PULSEs after it.
    out = FrameDecoder().feed(VEL300[:5] + SIP + SYNC0 + SYNC0)
    assert out == [decode_frame(SIP), Frame(0, b""), Frame(0, b"")]


def test_stream_truncated_long_count_holds_then_recovers() -> None:
    # A junk header announcing 255 bytes holds back the good packets until enough bytes arrive to
    # reject it (the decoder has no clock); then every one of them is recovered.
    dec = FrameDecoder()
    assert dec.feed(b"\xfa\xfb\xff" + SYNC0 + VEL300) == []
    assert dec.feed(FLUSH) == [Frame(0, b""), decode_frame(VEL300)]
    assert dec.rejected == 1


def test_stream_impossible_count_rejected() -> None:
    dec = FrameDecoder()
    assert dec.feed(h("FA FB 02 00") + SYNC0) == [Frame(0, b"")]
    assert dec.feed(h("FA FB 00") + SYNC0) == [Frame(0, b"")]
    assert dec.rejected == 2


def test_stream_bad_checksum_dropped_next_recovered() -> None:
    bad = bytearray(VEL300)
    bad[-1] ^= 0xFF
    dec = FrameDecoder()
    assert dec.feed(bytes(bad) + VEL300) == [decode_frame(VEL300)]
    assert dec.rejected == 1


def test_stream_one_byte_at_a_time() -> None:
    stream = b"WMS2\r" + SYNC0 + b"\xfa" + SIP + SIP[:20] + VEL300 + FLUSH + SYNC0
    dec = FrameDecoder()
    out = feed_all(dec, [stream[i : i + 1] for i in range(len(stream))])
    assert out == FrameDecoder().feed(stream)
    assert out == [Frame(0, b""), decode_frame(SIP), decode_frame(VEL300), Frame(0, b"")]


def test_stream_trailing_fa_kept_across_reads() -> None:
    dec = FrameDecoder()
    assert dec.feed(b"junk\xfa") == []
    assert dec.feed(SYNC0[1:]) == [Frame(0, b"")]


def test_stream_reset_forgets_partial_packet() -> None:
    dec = FrameDecoder()
    assert dec.feed(SIP[:30]) == []
    dec.reset()
    assert dec.feed(SIP[30:] + SYNC0) == [Frame(0, b"")]


def test_stream_frame_header_inside_payload_is_not_rescanned() -> None:
    inner = encode_frame(0x01, b"")
    outer = encode_frame(0x42, inner)  # a payload that happens to hold a whole packet
    assert FrameDecoder().feed(outer) == [Frame(0x42, inner)]


# --------------------------------------------------------------------------------------------------
# Stream decoder: properties
# --------------------------------------------------------------------------------------------------

def check_yielded(out: list[Frame], stream: bytes, good: list[Frame]) -> None:
    """Nothing that failed its checksum comes out: each frame is a good one or really was in the stream."""
    for frame in out:
        assert frame in good or wire(frame) in stream


def is_subsequence(needle: list[Frame], haystack: list[Frame]) -> bool:
    it = iter(haystack)
    return all(any(x == y for y in it) for x in needle)


#: Junk that looks like the start of packets: random bytes, bytes with headers planted in them,
#: prefixes of real packets (truncations) and ARIA's modem string.
def _planted(raw: bytes, at: int, count: int) -> bytes:
    at = min(at, len(raw))
    return raw[:at] + HEADER + bytes((count,)) + raw[at:]


junk = st.one_of(
    st.binary(max_size=60),
    st.builds(_planted, st.binary(max_size=40), st.integers(0, 40), st.integers(0, 255)),
    st.builds(lambda f, cut: f.encode()[:cut], small_frames, st.integers(0, 46)),
    st.just(b"WMS2\r"),
    st.just(b"\xfa"),
    st.just(b"\xfa\xfa"),
    st.just(b"\xfa\xfb"),
)


@STREAM
@given(st.binary(max_size=600), st.lists(st.integers(1, 64), max_size=20))
def test_stream_garbage_never_raises_and_yields_only_real_frames(stream: bytes, cuts: list[int]) -> None:
    dec = FrameDecoder()
    chunks, pos = [], 0
    for c in cuts:
        chunks.append(stream[pos : pos + c])
        pos += c
    chunks.append(stream[pos:])
    out = feed_all(dec, chunks)
    check_yielded(out, stream, [])
    assert out == FrameDecoder().feed(stream)


@STREAM
@given(st.lists(st.tuples(junk, small_frames), min_size=1, max_size=6), st.data())
def test_stream_resynchronises_after_junk_and_truncations(pairs: list[tuple[bytes, Frame]],
                                                          data: st.DataObject) -> None:
    stream = b"".join(j + f.encode() for j, f in pairs) + FLUSH
    good = [f for _, f in pairs]
    # Random read boundaries must not change the result.
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=12)))
    chunks = [stream[a:b] for a, b in zip([0, *cuts], [*cuts, len(stream)])]
    out = feed_all(FrameDecoder(), chunks)
    check_yielded(out, stream, good)
    assert is_subsequence(good, out), "a good frame after junk was not recovered"
    assert out == FrameDecoder().feed(stream)


@STREAM
@given(st.lists(small_frames, min_size=1, max_size=8), st.data())
def test_stream_bit_flips(good: list[Frame], data: st.DataObject) -> None:
    raws = [f.encode() for f in good]
    stream = bytearray(b"".join(raws))
    flips = data.draw(st.lists(st.tuples(st.integers(0, len(stream) - 1), st.integers(0, 7)), min_size=1,
                               max_size=4))
    for pos, bit in flips:
        stream[pos] ^= 1 << bit
    stream_b = bytes(stream) + FLUSH
    starts = [sum(map(len, raws[:k])) for k in range(len(raws))]
    untouched = [f for f, s, r in zip(good, starts, raws) if not any(s <= p < s + len(r) for p, _ in flips)]
    out = FrameDecoder().feed(stream_b)
    check_yielded(out, stream_b, untouched)
    assert is_subsequence(untouched, out), "a frame no flip touched was lost"


@STREAM
@given(st.lists(small_frames, max_size=8), st.integers(0, 400))
def test_stream_truncated_at_any_point(good: list[Frame], cut: int) -> None:
    # The link drops mid-stream: whole frames before the cut come out, nothing else, nothing raises.
    raws = [f.encode() for f in good]
    stream = b"".join(raws)
    cut = min(cut, len(stream))
    out = FrameDecoder().feed(stream[:cut])
    complete = 0
    while complete < len(raws) and sum(map(len, raws[: complete + 1])) <= cut:
        complete += 1
    assert out == good[:complete]


@STREAM
@given(st.lists(st.binary(max_size=80), max_size=30))
def test_decoder_only_ever_raises_protocol_errors(chunks: list[bytes]) -> None:
    dec = FrameDecoder()
    try:
        for chunk in chunks:
            dec.feed(chunk)
    except P3dxError as exc:  # the decoder is documented never to raise; if it must, only ProtocolError
        assert isinstance(exc, ProtocolError)
    assert all(isinstance(e, ProtocolError) for e in dec.recent_errors)
