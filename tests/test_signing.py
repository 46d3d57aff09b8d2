"""MAVLink 2 signing on the pilot links: accept, reject, replay, key files, re-signing that pymavlink accepts.

First the sans-IO core fed pymavlink frames, then the real proxy on UDP 127.0.0.1 with a
pymavlink vehicle that checks every signature (and timestamp) it receives, then the CLI.
"""

import socket
import time

import pytest
from mavlink_helpers import KEY, ProxyThread
from pymavlink.dialects.v20 import all as mavlink2

from copilot.cli import main
from copilot.mavlink.core import ProxyCore, Transmit
from copilot.mavlink.errors import SigningKeyError
from copilot.mavlink.framing import Frame, FrameParser
from copilot.mavlink.signing import COPILOT_LINK_ID, NEW_STREAM_WINDOW, load_key, mavlink_timestamp
from copilot.proxy import ProxyConfig
from copilot.rotations import quaternion_from_euler

from copilot.vehicle_defaults import MAX_THRUST
OTHER_KEY = bytes(range(100, 132))
UNIX = 1.8e9  # s, the core's wall clock in the sans-IO tests: now + UNIX


def signer(key=KEY, link_id=1, sysid=255, compid=190, unix_time=UNIX):
    """A pymavlink pilot that signs as ``mavutil.setup_signing`` does: timestamps from the wall clock."""
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.link_id = key, True, link_id
    mav.signing.timestamp = mavlink_timestamp(unix_time)
    return mav


def heartbeat(mav) -> bytes:
    raw = mav.heartbeat_encode(6, 8, 0, 0, 0).pack(mav)
    mav.seq = (mav.seq + 1) % 256
    return raw


def command(mav, thrust=0.5) -> bytes:
    raw = mav.set_attitude_target_encode(0, 1, 1, 0, quaternion_from_euler(0.1, 0, 0), 0, 0, 0, thrust).pack(mav)
    mav.seq = (mav.seq + 1) % 256
    return raw


def core(**options):
    return ProxyCore(["pilot"], "vehicle", max_thrust=MAX_THRUST, unix_offset=UNIX, **options)


def to_vehicle(out):
    return [item.data for item in out if isinstance(item, Transmit) and item.endpoint == "vehicle"]


def vehicle_checker(key, unix_time):
    """pymavlink's own receive path with signing on: ``decode`` raises on a bad signature or timestamp."""
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.signing.secret_key, mav.signing.timestamp = key, mavlink_timestamp(unix_time)
    return mav


# -- the core --------------------------------------------------------------------------------------
def test_good_signatures_pass_as_their_bytes_and_unsigned_ones_only_when_not_required():
    for require in (False, True):
        c, pilot = core(pilot_key=KEY, require_signing=require), signer()
        unsigned = heartbeat(mavlink2.MAVLink(None, srcSystem=255, srcComponent=190))
        signed = heartbeat(pilot)
        assert to_vehicle(c.receive("pilot", signed, 0.0)) == [signed]
        assert to_vehicle(c.receive("pilot", unsigned, 0.01)) == ([] if require else [unsigned])
        assert c.signing_drops == ({"unsigned": 1} if require else {})
        assert c.counters["pilot"].frames_in == 2


def test_bad_signatures_and_wrong_keys_are_dropped_and_counted():
    c, pilot, intruder = core(pilot_key=KEY), signer(), signer(OTHER_KEY)
    flipped = bytearray(heartbeat(pilot))
    flipped[-1] ^= 0x01  # the CRC does not cover the signature: only the signature check sees this
    assert to_vehicle(c.receive("pilot", bytes(flipped), 0.0)) == []
    assert to_vehicle(c.receive("pilot", heartbeat(intruder), 0.0)) == []
    assert c.signing_drops == {"bad_signature": 2}
    good = heartbeat(pilot)  # the stream was not touched by the refused frames
    assert to_vehicle(c.receive("pilot", good, 0.01)) == [good]


def test_replayed_and_older_timestamps_are_refused_per_stream():
    c, pilot = core(pilot_key=KEY), signer(link_id=1)
    first, second = heartbeat(pilot), heartbeat(pilot)
    assert to_vehicle(c.receive("pilot", second, 0.0)) == [second]
    assert to_vehicle(c.receive("pilot", second, 0.01)) == []  # the very frame again
    assert to_vehicle(c.receive("pilot", first, 0.02)) == []  # an older timestamp
    assert c.signing_drops == {"replay": 2}
    other_link = signer(link_id=2, unix_time=UNIX - 1.0)  # its own stream, so an earlier clock is fine
    hb = heartbeat(other_link)
    assert to_vehicle(c.receive("pilot", hb, 0.03)) == [hb]


def test_a_new_stream_may_start_at_most_a_minute_behind_the_local_timestamp():
    c = core(pilot_key=KEY)
    recent = heartbeat(signer(link_id=1, unix_time=UNIX - 59))
    old = heartbeat(signer(link_id=2, unix_time=UNIX - 61))  # e.g. a recording played back later
    assert to_vehicle(c.receive("pilot", recent, 0.0)) == [recent]
    assert to_vehicle(c.receive("pilot", old, 0.0)) == []
    assert c.signing_drops == {"stale_stream": 1}
    ahead = heartbeat(signer(link_id=3, unix_time=UNIX + 3600))  # a key holder's clock is ahead:
    c.receive("pilot", ahead, 0.0)  # the local timestamp follows it (the spec), so a minute behind
    late = heartbeat(signer(link_id=4, unix_time=UNIX + 3600 - 2 * NEW_STREAM_WINDOW / 1e5))  # that is stale
    assert to_vehicle(c.receive("pilot", late, 0.0)) == [] and c.signing_drops["stale_stream"] == 2


def test_without_a_pilot_key_nothing_is_checked_and_requiring_needs_one():
    c = core()
    intruder = heartbeat(signer(OTHER_KEY))
    assert to_vehicle(c.receive("pilot", intruder, 0.0)) == [intruder] and not c.signing_drops
    with pytest.raises(ValueError, match="pilot key"):
        core(require_signing=True)


def test_vehicle_frames_are_not_checked():
    c = core(pilot_key=KEY, require_signing=True)
    telemetry = heartbeat(mavlink2.MAVLink(None, srcSystem=1, srcComponent=1))
    out = c.receive("vehicle", telemetry, 0.0)
    assert [i.data for i in out if isinstance(i, Transmit)] == [telemetry] and not c.signing_drops


# -- the real proxy --------------------------------------------------------------------------------
class Assisting:
    """Changes every command, the pilot's and the timer's (so the timer adds frames between the pilot's)."""

    inline = True

    def command(self, tick):
        return tick.u_h * [1, 1, 1, 0.9]


def udp_socket():
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.3)
    return sock


def received(sock) -> list[bytes]:
    """Every frame that reaches ``sock`` until it has been quiet for its timeout."""
    frames, parser = [], FrameParser(datagram=True)
    try:
        while True:
            frames += [f.raw for f in parser.feed(sock.recv(65536)) if isinstance(f, Frame)]
    except TimeoutError:
        return frames


@pytest.mark.parametrize("vehicle_key", [None, OTHER_KEY], ids=["one key", "two keys"])
def test_through_the_proxy_only_good_frames_reach_the_vehicle_and_pymavlink_accepts_every_signature(vehicle_key):
    vehicle, pilot_sock = udp_socket(), udp_socket()
    config = ProxyConfig(vehicle=f"udpout:127.0.0.1:{vehicle.getsockname()[1]}", pilots=["udpin:127.0.0.1:0"], assume_defaults=True,
                         stats_every_s=0, pilot_key=KEY, vehicle_key=vehicle_key, require_signing=True)
    with vehicle, pilot_sock, ProxyThread(config, Assisting()) as proxy:
        address = ("127.0.0.1", proxy.port("pilot0"))
        pilot, intruder = signer(unix_time=time.time()), signer(OTHER_KEY, unix_time=time.time())
        replayed = None
        for k in range(10):  # 10 Hz for a second: the 50 Hz timer adds assisted commands between
            frame = command(pilot, 0.5 + k / 100)
            pilot_sock.sendto(frame, address)
            pilot_sock.sendto(heartbeat(pilot), address)
            if k == 3:
                replayed = frame
            if k == 6:  # the attacks: unsigned, wrongly signed, replayed
                pilot_sock.sendto(command(mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)), address)
                pilot_sock.sendto(command(intruder), address)
                pilot_sock.sendto(replayed, address)
            time.sleep(0.1)
        frames = received(vehicle)
        drops = dict(proxy.proxy.core.signing_drops)
    assert drops == {"unsigned": 1, "bad_signature": 1, "replay": 1}
    checker = vehicle_checker(vehicle_key or KEY, time.time())
    messages = [checker.decode(bytearray(raw)) for raw in frames]  # raises on any bad signature or replay
    assert checker.signing.goodsig_count == len(frames) and checker.signing.badsig_count == 0
    commands = [m for m in messages if m.get_type() == "SET_ATTITUDE_TARGET"]
    assert sum(1 for m in messages if m.get_type() == "HEARTBEAT") == 10
    assert len(commands) > 20  # the pilot's 10, assisted, and the timer's between them
    assert commands[0].thrust == pytest.approx(0.9 * 0.5, abs=1e-4)  # edited, then re-signed
    links = {raw[-13] for raw in frames}
    assert links == {1, COPILOT_LINK_ID}  # the pilot's stream and the co-pilot's own


# -- key files and the CLI -------------------------------------------------------------------------
def key_file(tmp_path, data: bytes, mode=0o600, name="key"):
    path = tmp_path / name
    path.write_bytes(data)
    path.chmod(mode)
    return path


def test_key_files_hold_64_hex_digits_or_32_raw_bytes(tmp_path):
    assert load_key(key_file(tmp_path, KEY.hex().encode() + b"\n")) == KEY
    assert load_key(key_file(tmp_path, KEY.hex().upper().encode(), name="upper")) == KEY
    assert load_key(key_file(tmp_path, KEY, name="raw")) == KEY
    for data in (b"", b"correct horse battery staple\n", KEY.hex()[:32].encode(), KEY[:31], KEY.hex()[:63].encode()):
        with pytest.raises(SigningKeyError, match="neither 64 hex digits nor 32 raw bytes.*sha256sum"):
            load_key(key_file(tmp_path, data, name="bad"))
    with pytest.raises(SigningKeyError, match="cannot read"):
        load_key(tmp_path / "missing")


def test_the_documented_passphrase_recipe_gives_mavproxys_key(tmp_path):
    import subprocess

    from MAVProxy.modules.mavproxy_signing import SigningModule

    path = tmp_path / "key"
    subprocess.run(f"(umask 077; printf %s 'my passphrase' | sha256sum | cut -c1-64 > {path})", shell=True, check=True)
    assert load_key(path) == SigningModule.passphrase_to_key(None, "my passphrase")  # `signing setup my passphrase`


@pytest.mark.parametrize("mode", [0o640, 0o604, 0o644, 0o660])
def test_a_key_file_others_may_read_is_refused(tmp_path, mode):
    with pytest.raises(SigningKeyError, match=f"permissions {mode:04o} .* too open.*chmod 600"):
        load_key(key_file(tmp_path, KEY.hex().encode(), mode))


def test_copilot_proxy_says_what_is_wrong_with_a_key_and_starts_nothing(tmp_path, capsys):
    loose = key_file(tmp_path, KEY.hex().encode(), 0o644)
    for argv, message in [
        (["proxy", "--pilot-key", str(loose)], "too open"),
        (["demo", "--vehicle-key", str(tmp_path / "none")], "cannot read signing key file"),
        (["proxy", "--require-signing"], "--require-signing needs --pilot-key"),
    ]:
        assert main([*argv, "--api", "127.0.0.1:0", "--mode", "nsc"]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"copilot {argv[0]}: error: ") and message in err and "Traceback" not in err


def test_health_and_metrics_show_the_drops_by_reason():
    from types import SimpleNamespace

    from copilot.api import CopilotState
    from copilot.skills.decision import DecisionConfig, DecisionCore

    c = core(pilot_key=KEY, require_signing=True)
    c.receive("pilot", heartbeat(mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)), 0.0)
    c.receive("pilot", heartbeat(signer(OTHER_KEY)), 0.0)
    state = CopilotState(DecisionCore(None, DecisionConfig(mode="nsc")), SimpleNamespace(core=c, urls={}))
    assert state.health()["signing"] == {"pilot_key": True, "required": True,
                                         "drops": {"unsigned": 1, "bad_signature": 1}}
    metrics = state.metrics()
    assert 'copilot_signing_drops_total{reason="unsigned"} 1' in metrics
    assert 'copilot_signing_drops_total{reason="bad_signature"} 1' in metrics


def test_the_banner_says_how_pilot_frames_are_checked():
    from copilot.service import CopilotOptions, banner

    def said(**signing):
        return banner(ProxyConfig(**signing), CopilotOptions(), "http://127.0.0.1:8000", False)

    assert "signing" not in said()
    assert "unsigned ones pass" in said(pilot_key=KEY)
    assert "unsigned ones too" in said(pilot_key=KEY, require_signing=True)
