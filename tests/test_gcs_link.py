"""The ground station's endpoint (autopilot/io/gcs_link.py) with pymavlink as the ground station, on loopback.

Oracle: pymavlink's own mavutil connection (an independent MAVLink stack) must receive what we send and we must
parse what it sends; every socket is closed by the test."""
import time

import pytest
from pymavlink import mavutil

from auv.wire.mavlink import mavlink2
from autopilot.gcs.telemetry import CustomMode, heartbeat
from autopilot.io.gcs_link import GcsLink, installed_version
from tests.procs import free_udp_port


def _read_until(link, kind, timeout_s=2.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if link.poll(0.05):
            for m in link.read():
                if m.get_type() == kind:
                    return m
    return None


def _gcs_recv(conn, kind, timeout_s=2.0):
    return conn.recv_match(type=kind, blocking=True, timeout=timeout_s)


def test_udpin_learns_every_ground_station_and_answers_each():
    port = free_udp_port()
    link = GcsLink(f"udpin:127.0.0.1:{port}", 1, 191)
    a = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
    b = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=254, source_component=230)
    try:
        assert not link.send(heartbeat(CustomMode.HOLD, "ACTIVE"))  # nobody heard yet: dropped, counted
        assert link.stats.send_dropped == 1
        a.mav.heartbeat_send(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        b.mav.heartbeat_send(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        seen = set()
        end = time.monotonic() + 2.0
        while len(seen) < 2 and time.monotonic() < end:  # no vehicle-system filter: systems 255 and 254 pass
            if link.poll(0.05):
                seen |= {(m.get_srcSystem(), m.get_srcComponent()) for m in link.read()}
        assert seen == {(255, 190), (254, 230)}
        assert len(link.clients) == 2 and link.stats.clients_added == 2
        assert link.send(heartbeat(CustomMode.GUIDED, "ACTIVE"))
        for conn in (a, b):
            hb = _gcs_recv(conn, "HEARTBEAT")
            assert hb is not None and (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 191)
            assert hb.custom_mode == 4 and hb.type == mavlink2.MAV_TYPE_ONBOARD_CONTROLLER
        # one packing for both: the same sequence number reaches each client (no false packet loss)
        assert link.stats.messages_out == 1
    finally:
        for c in (a, b):
            c.close()
        link.close()


def test_allowed_sysids_drop_the_others_and_silent_clients_expire():
    port = free_udp_port()
    now = [0.0]
    link = GcsLink(f"udpin:127.0.0.1:{port}", 1, 191, allowed_sysids=[255], clock=lambda: now[0],
                   client_timeout_s=10.0)
    good = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
    bad = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=42, source_component=190)
    try:
        bad.mav.heartbeat_send(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        good.mav.heartbeat_send(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        assert _read_until(link, "HEARTBEAT").get_srcSystem() == 255
        end = time.monotonic() + 0.5
        while link.stats.foreign_dropped == 0 and time.monotonic() < end:
            if link.poll(0.05):
                link.read()
        assert link.stats.foreign_dropped == 1  # system 42's heartbeat
        assert len(link.clients) == 1  # system 42's address did not become a client
        now[0] = 10.5  # silent for more than 10 s: forgotten
        assert link.clients == [] and link.stats.clients_expired == 1
        assert not link.send(heartbeat(CustomMode.HOLD, "WAIT_SENSORS"))
    finally:
        good.close()
        bad.close()
        link.close()


def test_udpout_sends_to_a_listening_ground_station():
    port = free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
    link = GcsLink(f"udpout:127.0.0.1:{port}", 1, 191)
    try:
        assert link.send(heartbeat(CustomMode.AUTO, "ACTIVE"))
        hb = _gcs_recv(gcs, "HEARTBEAT")
        assert hb is not None and hb.custom_mode == 3
        gcs.mav.command_long_send(1, 191, mavlink2.MAV_CMD_DO_SET_MODE, 0,
                                  mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 16, 0, 0, 0, 0, 0)
        cmd = _read_until(link, "COMMAND_LONG")
        assert cmd is not None and cmd.param2 == 16 and cmd.get_srcSystem() == 255
    finally:
        gcs.close()
        link.close()


def test_installed_version_is_the_package_version():
    import tomllib
    from pathlib import Path
    want = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())["project"]["version"]
    assert installed_version() == want
    assert installed_version("no-such-distribution-here") == "0.0.0"
