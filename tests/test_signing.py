"""MAVLink 2 signing: key files, the autopilot's link rejects unsigned input, the plant too."""
import os
import select
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from auv.wire import mavlink as codec
from auv.wire.mavlink import Parser, mavlink2, new_codec, pack
from autopilot.io.mavlink_link import FakeLink
from auv.wire.signing import SigningError, configure, enable_on_link, load_key, signing_stats
from hil_plant.firmware.personalities import load_signing_key

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=str(ROOT))
KEY = bytes(range(32))


def test_key_files_raw_hex_and_bad(tmp_path):
    (tmp_path / "raw").write_bytes(KEY)
    (tmp_path / "hex").write_text(KEY.hex() + "\n")
    (tmp_path / "bad").write_bytes(b"x" * 31)
    for name in ("raw", "hex"):
        assert load_key(tmp_path / name) == KEY == load_signing_key(tmp_path / name)  # the same format both sides
    with pytest.raises(SigningError, match="32 raw bytes"):
        load_key(tmp_path / "bad")
    with pytest.raises(SigningError):
        load_key(tmp_path / "missing")


def _signed_sender(key, system=1):
    mav = new_codec(system, 1)
    configure(mav, key)
    return mav


def test_autopilot_link_rejects_unsigned_and_wrongly_signed_input():
    link = FakeLink()
    enable_on_link(link, KEY)
    link.inject_msg(codec.vehicle_heartbeat(False))  # unsigned
    link.inject(pack(_signed_sender(bytes(32)), codec.vehicle_heartbeat(False)))  # another key
    assert link.read() == []
    st = signing_stats(link.parser.mav)
    assert st["rejected"] == 2 and st["bad"] == 1 and link.stats.parser.bad_frames == 2
    link.inject(pack(_signed_sender(KEY), codec.vehicle_heartbeat(False)))
    assert [m.get_type() for m in link.read()] == ["HEARTBEAT"]
    # what we send is signed with the key
    link.send(codec.heartbeat(mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, 0))
    rx = Parser()
    configure(rx.mav, KEY, sign_outgoing=False)
    assert rx.feed(pack(link.mav, codec.heartbeat(mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, 0)))
    assert signing_stats(rx.mav)["good"] == 1


def test_allow_unsigned_accepts_and_counts():
    link = FakeLink()
    enable_on_link(link, KEY, allow_unsigned=True)
    link.inject_msg(codec.vehicle_heartbeat(False))
    assert len(link.read()) == 1 and signing_stats(link.parser.mav)["unsigned_accepted"] == 1


def test_plant_with_a_key_rejects_unsigned_commands(tmp_path):
    keyfile = tmp_path / "k"
    keyfile.write_bytes(KEY)
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    p = subprocess.Popen([sys.executable, "-m", "hil_plant", "--url", f"udpout:127.0.0.1:{rx.getsockname()[1]}",
                          "--mode", "realtime", "--duration", "20", "--exit-with-parent", "--signing-key", str(keyfile)],
                         env=ENV, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    parser = Parser()
    configure(parser.mav, KEY, sign_outgoing=False)
    try:
        def collect(seconds):
            out, end = [], time.monotonic() + seconds
            while time.monotonic() < end:
                if select.select([rx], [], [], 0.05)[0]:
                    data, addr = rx.recvfrom(65535)
                    collect.addr = addr
                    out += parser.feed(data)
            return out

        # the plant's start-up (imports; a fresh clone compiles them first) before its first datagram
        start_by = time.monotonic() + 30.0
        while not select.select([rx], [], [], 0.1)[0]:
            assert time.monotonic() < start_by and p.poll() is None, "the plant sent nothing"
        first = collect(1.0)
        assert first and signing_stats(parser.mav)["good"] > 0  # the plant signs what it sends
        arm = codec.arm_disarm(1, 1, True)
        rx.sendto(pack(new_codec(255, 191), arm), collect.addr)  # unsigned
        assert not [m for m in collect(0.5) if m.get_type() == "COMMAND_ACK"]
        rx.sendto(pack(_signed_sender(KEY, 255), arm), collect.addr)
        acks = [m for m in collect(0.5) if m.get_type() == "COMMAND_ACK"]
        assert acks and acks[0].result == mavlink2.MAV_RESULT_ACCEPTED
    finally:
        p.terminate()
        p.wait(timeout=5)
        rx.close()
