"""Signing across a restart: the stream table on disk, and `copilot pilot --key` signing its frames."""

import asyncio
import json
import socket
import time

import pytest
from mavlink_helpers import KEY, ProxyThread
from test_signing import heartbeat, signer

from copilot.cli import main
from copilot.mavlink.errors import SigningStateError
from copilot.mavlink.framing import parse_frame
from copilot.mavlink.signing import SignatureCheck
from copilot.proxy import ProxyConfig
from copilot.signing_state import StreamFile, default_path

UNIX = 1.8e9


def test_a_saved_table_keeps_a_captured_frame_a_replay_after_a_restart(tmp_path):
    mav, path = signer(unix_time=UNIX), tmp_path / "pilot.key.streams"
    captured = [parse_frame(heartbeat(mav)) for _ in range(3)]
    check = SignatureCheck(KEY)
    assert [check.check(f, UNIX) for f in captured] == [None] * 3
    assert StreamFile(path, check).save(0.0) and path.stat().st_mode & 0o777 == 0o600
    restarted = SignatureCheck(KEY)
    StreamFile(path, restarted).load()
    assert restarted.check(captured[1], UNIX + 5) == "replay"
    assert restarted.check(parse_frame(heartbeat(mav)), UNIX + 5) is None  # the stream goes on
    assert SignatureCheck(KEY).check(captured[1], UNIX + 5) is None  # in memory only, the replay passed


def test_the_table_is_written_only_when_changed_and_at_most_once_a_second(tmp_path):
    mav, check = signer(unix_time=UNIX), SignatureCheck(KEY)
    store = StreamFile(tmp_path / "streams", check)
    assert not store.save(0.0)  # nothing accepted yet
    check.check(parse_frame(heartbeat(mav)), UNIX)
    assert store.save(0.0)
    check.check(parse_frame(heartbeat(mav)), UNIX)
    assert not store.save(0.5) and store.save(1.0) and not store.save(5.0)
    check.check(parse_frame(heartbeat(mav)), UNIX)
    assert store.save(5.1, force=True)  # a clean stop writes what is left at once
    saved = json.loads((tmp_path / "streams").read_text())
    assert saved["streams"] == [[1, 255, 190, check.timestamp]] and list(tmp_path.iterdir()) == [tmp_path / "streams"]


@pytest.mark.parametrize("text", ["{", '{"version": 9, "timestamp": 1, "streams": []}',
                                  '{"version": 1, "timestamp": 1, "streams": [[0, 255, 190]]}',
                                  '{"version": 1, "timestamp": 1, "streams": [[0, 999, 190, 5]]}'])
def test_a_table_that_cannot_be_read_back_stops_the_start_with_the_reason(tmp_path, text):
    path = tmp_path / "streams"
    path.write_text(text)
    with pytest.raises(SigningStateError, match="not a stream table this version wrote; move it away"):
        StreamFile(path, SignatureCheck(KEY)).load()
    StreamFile(tmp_path / "none", SignatureCheck(KEY)).load()  # no file yet: a first start


def test_a_real_proxy_restarted_on_its_table_refuses_a_frame_captured_before(tmp_path):
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    vehicle.settimeout(2.0)
    config = ProxyConfig(vehicle=f"udpout:127.0.0.1:{vehicle.getsockname()[1]}", pilots=["udpin:127.0.0.1:0"],
                         stats_every_s=0, pilot_key=KEY, signing_state=default_path(tmp_path / "pilot.key"))
    mav, pilot = signer(unix_time=time.time()), socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    captured = heartbeat(mav)
    with vehicle, pilot:
        with ProxyThread(config) as proxy:
            pilot.sendto(captured, ("127.0.0.1", proxy.port("pilot0")))
            assert vehicle.recv(300) == captured
        with ProxyThread(config) as proxy:  # the same file: the stream's last timestamp survived
            pilot.sendto(captured, ("127.0.0.1", proxy.port("pilot0")))
            fresh = heartbeat(mav)
            pilot.sendto(fresh, ("127.0.0.1", proxy.port("pilot0")))
            assert vehicle.recv(300) == fresh
            assert dict(proxy.proxy.core.signing_drops) == {"replay": 1}


def test_copilot_pilot_key_signs_every_frame_through_a_proxy_that_requires_signing(tmp_path):
    from sim.pilot_endpoint import fly_session
    from sim.pilot_session import PilotSession
    from sim.profile_files import get_profile
    from sim.tasks import get_task

    config = ProxyConfig(vehicle="udpin:127.0.0.1:0", pilots=["udpin:127.0.0.1:0"], stats_every_s=0,
                         pilot_key=KEY, require_signing=True)
    with ProxyThread(config, vehicle_links=["udpout:127.0.0.1:{vehicle_port}"]) as proxy:
        session = PilotSession(get_profile("expert-1"), get_task("C"))
        asyncio.run(fly_session(session, f"udpout:127.0.0.1:{proxy.port('pilot0')}", key=KEY, timeout=4.0))
        core = proxy.proxy.core
        assert dict(core.signing_drops) == {} and core.counters["pilot0"].frames_in > 50
    assert session.report.error.endswith(("in takeoff", "in task")), session.report.error  # it armed and flew


def test_copilot_pilot_says_what_is_wrong_with_its_key(tmp_path, capsys):
    loose = tmp_path / "pilot.key"
    loose.write_text(KEY.hex())
    loose.chmod(0o644)
    assert main(["pilot", "--key", str(loose)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("copilot pilot: error: ") and "too open" in err
    assert main(["proxy", "--signing-state", str(tmp_path / "s"), "--api", "127.0.0.1:0", "--mode", "nsc"]) == 2
    assert "--signing-state keeps what --pilot-key checks" in capsys.readouterr().err
