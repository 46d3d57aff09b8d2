"""Header-only framing, the dialect tables, signing and tlogs, against real pymavlink frames."""

import random

import pytest
from mavlink_helpers import KEY, mutate, random_frame, sender
from pymavlink import mavutil
from pymavlink.generator.mavcrc import x25crc_slow

from copilot.mavlink.dialect import CRC_EXTRA, TARGET_OFFSETS, msgid_of, read_fields, spec
from copilot.mavlink.errors import CrcError, FrameError, UnknownMessageError
from copilot.mavlink.framing import Frame, FrameDropped, FrameParser, frame_crc, parse_frame
from copilot.mavlink.signing import resign, signature_ok
from copilot.mavlink.tlog import TlogWriter, read_tlog


def frames_of(items):
    return [item.raw for item in items if isinstance(item, Frame)]


def test_header_fields_of_v1_v2_and_signed_frames():
    v1 = sender(1, 7, 8).heartbeat_encode(2, 3, 4, 5, 6)
    v2 = sender(2, 9, 10, signed=True)
    raw1 = v1.pack(sender(1, 7, 8))
    raw2 = v2.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(v2)
    f1, f2 = parse_frame(raw1), parse_frame(raw2)
    assert (f1.version, f1.msgid, f1.sysid, f1.compid, f1.signed, f1.checked) == (1, 0, 7, 8, False, True)
    assert (f2.version, f2.msgid, f2.sysid, f2.compid, f2.signed) == (2, 76, 9, 10, True)
    assert len(raw2) == 10 + f2.payload_len + 2 + 13


def test_crc_matches_pymavlink_x25():
    rng = random.Random(3)
    for _ in range(200):
        raw = random_frame(rng, sender(rng.choice((1, 2))))
        f = parse_frame(raw)
        crc = x25crc_slow(raw[1 : f.header_len + f.payload_len])
        crc.accumulate(bytes([CRC_EXTRA[f.msgid]]))
        assert frame_crc(raw, f.header_len, f.payload_len, CRC_EXTRA[f.msgid]) == crc.crc
        assert raw[f.header_len + f.payload_len : f.header_len + f.payload_len + 2] == crc.crc.to_bytes(2, "little")


def test_dialect_offsets_and_fields():
    assert CRC_EXTRA[msgid_of("SET_ATTITUDE_TARGET")] == 49
    assert TARGET_OFFSETS[msgid_of("COMMAND_LONG")] == (30, 31)
    assert msgid_of("HEARTBEAT") not in TARGET_OFFSETS
    mav = sender(2, 1, 1)
    frame = parse_frame(mav.local_position_ned_encode(10, 1.5, -2.0, -3.0, 0.25, 0, 0).pack(mav))
    # v2 truncates the trailing zero velocities; the reader pads them back
    assert frame.payload_len < spec(frame.msgid).length
    assert read_fields(frame.msgid, frame.payload, ("x", "z", "vz")) == (1.5, -3.0, 0.0)
    with pytest.raises(UnknownMessageError):
        spec(9_999_999)


def test_one_shot_parse_errors():
    raw = bytearray(sender().heartbeat_encode(6, 8, 0, 0, 0).pack(sender()))
    with pytest.raises(FrameError, match="starts with"):
        parse_frame(b"hello")
    with pytest.raises(FrameError, match="header says"):
        parse_frame(bytes(raw[:-1]))
    raw[-1] ^= 0xFF
    with pytest.raises(CrcError):
        parse_frame(bytes(raw))


def test_stream_split_at_every_byte():
    rng = random.Random(5)
    frames = [random_frame(rng, sender(v, signed=s)) for v, s in [(1, False), (2, False), (2, True)] * 3]
    data = b"".join(frames)
    for cut in range(len(data)):
        parser = FrameParser()
        assert frames_of(parser.feed(data[:cut]) + parser.feed(data[cut:])) == frames


def test_garbage_skipped_counted_and_frames_kept():
    mav = sender()
    hb = mav.heartbeat_encode(6, 8, 0, 0, 0).pack(mav)
    cmd = mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav)
    bad = bytearray(cmd)
    bad[-1] ^= 0x55
    data = b"\x00junk\xfe\x05" + hb + bytes(bad) + b"\xfd\x09\x40" + cmd + b"tail"
    parser = FrameParser(datagram=True)
    items = parser.feed(data)
    assert frames_of(items) == [hb, cmd]
    reasons = [item.reason for item in items if isinstance(item, FrameDropped)]
    assert "bad_crc" in reasons and "bad_flags" in reasons and "garbage" in reasons
    assert parser.errors >= 2 and parser.garbage_bytes >= len(bad) + 4


def test_cut_off_datagram_dropped_but_stream_waits():
    mav = sender()
    raw = mav.heartbeat_encode(6, 8, 0, 0, 0).pack(mav)
    assert FrameParser(datagram=True).feed(raw[:-3]) == [FrameDropped("garbage", len(raw) - 3)]
    stream = FrameParser()
    assert stream.feed(raw[:-3]) == []
    assert frames_of(stream.feed(raw[-3:])) == [raw]


@pytest.mark.parametrize("stream", [False, True])
def test_valid_frames_after_corrupt_ones_are_still_found(stream):
    """Every other frame bit-flipped or cut short: >= 99% of the valid ones between are still found.

    A signed frame cut short inside its signature still has a good CRC (the signature is not
    covered); it must not swallow the start of the frame behind it (before that fix: 2.3% of
    the valid frames lost in datagrams, 3.1% in a stream; now 0% and 0.07%).
    """
    rng = random.Random(11)
    senders = [sender(v, signed=s) for v, s in [(1, False), (2, False), (2, True)]]
    items = [random_frame(rng, rng.choice(senders)) for _ in range(3000)]
    valid = list(items)
    for k in range(0, len(items), 2):
        items[k] = mutate(rng, items[k])
    valid = [raw for k, raw in enumerate(valid) if items[k] is raw]
    parser, found, k = FrameParser(datagram=not stream), [], 0
    data = b"".join(items)
    while k < len(items):  # TCP chunks of any size, or datagrams of one to five frames
        if stream:
            chunk, cut = data[:rng.randint(1, 600)], None
            data = data[len(chunk):]
            k = len(items) if not data else k
        else:
            cut = rng.randint(1, 5)
            chunk, k = b"".join(items[k : k + cut]), k + cut
        found += frames_of(parser.feed(chunk))
    got = set(found)
    assert sum(raw in got for raw in valid) >= 0.99 * len(valid)


def _unknown_frame(mav) -> bytes:
    """A well-formed v2 frame of a message id no dialect defines (CRC unverifiable)."""
    raw = bytearray(mav.heartbeat_encode(6, 8, 0, 0, 0).pack(mav))
    raw[7:10] = (0x123456).to_bytes(3, "little")
    return bytes(raw)


def test_unknown_message_forwarded_in_sync_only():
    mav = sender()
    hb = mav.heartbeat_encode(6, 8, 0, 0, 0).pack(mav)
    unknown = _unknown_frame(mav)
    items = FrameParser(datagram=True).feed(hb + unknown + hb)
    assert frames_of(items) == [hb, unknown, hb] and not items[1].checked
    # after noise the parser resynchronises only on a checked frame
    assert frames_of(FrameParser(datagram=True).feed(b"xx" + unknown + hb)) == [hb]
    # an unknown-looking header inside garbage must not swallow the frame behind it
    fake = b"\xfd\x40\x00\x00\x00\x01\x01\x56\x34\x12"
    assert frames_of(FrameParser(datagram=True).feed(hb + fake + hb)) == [hb, hb]
    assert frames_of(FrameParser().feed(hb + fake + hb + hb)) == [hb, hb, hb]


def test_signing_round_trip():
    mav = sender(2, 3, 4, signed=True, link_id=2)
    raw = mav.heartbeat_encode(6, 8, 0, 0, 0).pack(mav)
    assert signature_ok(raw, KEY) and not signature_ok(raw, bytes(32))
    assert bytes(resign(bytearray(raw), KEY)) == raw


def _write_tlog(path, frames):
    with TlogWriter(path) as tlog:
        for k, raw in enumerate(frames):
            tlog.write(raw, 1_700_000_000.0 + k * 0.01)


def test_tlog_round_trip(tmp_path):
    rng = random.Random(9)
    senders = [sender(1), sender(2), sender(2, signed=True)]
    frames = [random_frame(rng, rng.choice(senders)) for _ in range(300)]
    _write_tlog(tmp_path / "session.tlog", frames)
    back = list(read_tlog(tmp_path / "session.tlog"))
    assert [f.raw for _, f in back] == frames
    assert back[5][0] == pytest.approx(1_700_000_000.05)


def test_pymavlink_reads_our_tlog(tmp_path):
    # (pymavlink's own tlog reader loses sync where a v1 frame is followed by a v2 one, so
    # this uses MAVLink 2 traffic, which is what sessions carry.)
    rng = random.Random(10)
    senders = [sender(2), sender(2, 1, 1, signed=True)]
    frames = [random_frame(rng, rng.choice(senders)) for _ in range(300)]
    path = tmp_path / "session.tlog"
    _write_tlog(path, frames)
    log = mavutil.mavlink_connection(str(path))
    got = []
    while (msg := log.recv_msg()) is not None:
        got.append(msg)
    log.close()
    assert [bytes(m.get_msgbuf()) for m in got] == frames
    assert got[7]._timestamp == pytest.approx(1_700_000_000.07)
