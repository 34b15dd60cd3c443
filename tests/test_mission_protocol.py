"""The mission protocol's server driven message by message by a pymavlink ground station on a simulated clock.

Every message crosses a real MAVLink 2 encode/decode (pymavlink ``pack`` then ``decode``) in both directions, so
the replies are valid on the wire and the server sees the sender's system/component from the header. The
oracle of each transfer is the protocol itself (https://mavlink.io/en/services/mission.html): which message
comes next, with which seq and which MAV_MISSION_RESULT, and the items the ground station sent.
"""
import math

import pytest

from auv.wire.mavlink import mavlink2 as M
from autopilot.mission.convert import Home
from autopilot.mission.items import MissionItem, item_from_message, item_int_message
from autopilot.mission.protocol import MissionServer

SYS, COMP = 1, 191  # the autopilot's component (MAV_COMP_ID_ONBOARD_COMPUTER on the vehicle's system id)
GCS = (255, 190)
HOME = Home(47.3977419, 8.5455938, 488.0)


class Station:
    """A ground station: builds messages from (sysid, compid) and delivers them to the server through the wire."""

    def __init__(self, server, sysid=GCS[0], compid=GCS[1]):
        self.server = server
        self.mav = M.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.vehicle = M.MAVLink(None, srcSystem=SYS, srcComponent=COMP)
        self.rx = M.MAVLink(None)

    def _wire(self, msg, mav):
        return self.rx.decode(bytearray(msg.pack(mav)))

    def send(self, msg, now_s):
        """Deliver ``msg`` to the server at ``now_s``; the replies as the station decodes them."""
        return [self._wire(r, self.vehicle) for r in self.server.handle(self._wire(msg, self.mav), now_s)]

    def tick(self, now_s):
        return [self._wire(r, self.vehicle) for r in self.server.tick(now_s)]

    def count(self, n, now_s, mission_type=M.MAV_MISSION_TYPE_MISSION):
        return self.send(M.MAVLink_mission_count_message(SYS, COMP, n, mission_type), now_s)

    def item(self, item, now_s):
        return self.send(item_int_message(item, SYS, COMP), now_s)

    def upload(self, items, t0=0.0, dt=0.01):
        """Answer every request in order; returns (final replies, number of requests seen, end time)."""
        t = t0
        out = self.count(len(items), t)
        requests = 0
        while out and out[0].get_type() == "MISSION_REQUEST_INT":
            requests += 1
            t += dt
            out = self.item(items[out[0].seq], t)
        return out, requests, t


def wp(seq, n=0.0, e=0.0, d=5.0, hold=0.0, acc=1.0, yaw=math.nan, frame=M.MAV_FRAME_LOCAL_NED):
    return MissionItem(seq, frame, M.MAV_CMD_NAV_WAYPOINT, param1=hold, param2=acc, param4=yaw,
                       x=round(n * 1e4), y=round(e * 1e4), z=d)


def mission(n_wp=4, offset=0.0):
    """Home at 0 and ``n_wp`` waypoints."""
    return [wp(0, d=0.0)] + [wp(i, n=10.0 * i + offset, e=-5.0 * i, d=2.0 + i) for i in range(1, n_wp + 1)]


def acks(replies):
    return [r.type for r in replies if r.get_type() == "MISSION_ACK"]


def texts(replies):
    return [r.text for r in replies if r.get_type() == "STATUSTEXT"]


@pytest.fixture
def server():
    return MissionServer(SYS, COMP, home=HOME)


def test_upload_then_download_returns_the_items_bit_for_bit(server):
    gcs = Station(server)
    items = mission(4)
    out, requests, _ = gcs.upload(items)
    assert requests == 5 and acks(out) == [M.MAV_MISSION_ACCEPTED]
    assert out[0].target_system == GCS[0] and out[0].target_component == GCS[1]
    assert server.items == tuple(items) and server.version == 1
    assert server.pop_events() == [("mission_replaced", 5)]
    assert [leg.seq for leg in server.legs] == [1, 2, 3, 4]  # item 0 is home, not flown
    assert server.legs[1].pos_ned_m == (20.0, -10.0, 4.0)

    (cnt,) = gcs.send(M.MAVLink_mission_request_list_message(SYS, COMP, M.MAV_MISSION_TYPE_MISSION), 1.0)
    assert cnt.get_type() == "MISSION_COUNT" and cnt.count == 5
    got = []
    for s in range(cnt.count):
        (it,) = gcs.send(M.MAVLink_mission_request_int_message(SYS, COMP, s, M.MAV_MISSION_TYPE_MISSION), 1.1)
        assert it.get_type() == "MISSION_ITEM_INT" and it.seq == s
        got.append(item_from_message(it))
    assert got == items  # NaN yaws compare as float32 bit patterns
    assert gcs.send(M.MAVLink_mission_ack_message(SYS, COMP, M.MAV_MISSION_ACCEPTED, 0), 1.2) == []


def test_legacy_mission_request_gets_a_float_item(server):
    gcs = Station(server)
    items = [wp(0), MissionItem(1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT,
                           x=473978000, y=85456000, z=-5.0)]
    gcs.upload(items)
    (it,) = gcs.send(M.MAVLink_mission_request_message(SYS, COMP, 1, M.MAV_MISSION_TYPE_MISSION), 1.0)
    assert it.get_type() == "MISSION_ITEM"
    # float32 latitude: one ulp at 47° is 2^-18 deg = 3.8e-6 deg
    assert abs(it.x - 47.3978) < 4e-6 and abs(it.y - 8.5456) < 1e-6 and it.z == -5.0


def test_clear_all_empties_the_mission(server):
    gcs = Station(server)
    gcs.upload(mission(2))
    server.pop_events()
    out = gcs.send(M.MAVLink_mission_clear_all_message(SYS, COMP, M.MAV_MISSION_TYPE_MISSION), 1.0)
    assert acks(out) == [M.MAV_MISSION_ACCEPTED]
    assert server.items == () and server.legs == () and server.version == 2
    assert server.pop_events() == [("cleared",)]
    (cnt,) = gcs.send(M.MAVLink_mission_request_list_message(SYS, COMP, M.MAV_MISSION_TYPE_MISSION), 1.1)
    assert cnt.count == 0


def test_a_lost_item_is_requested_again_after_the_timeout(server):
    gcs = Station(server)
    items = mission(4)
    (req,) = gcs.count(5, 0.0)
    for s in range(2):
        (req,) = gcs.item(items[s], 0.1 + 0.1 * s)
    assert req.seq == 2
    # the station's item 2 is lost: nothing arrives. No re-request before 1.0 s after the request (sent at 0.2 s)
    assert gcs.tick(1.19) == []
    (again,) = gcs.tick(1.2)
    assert again.get_type() == "MISSION_REQUEST_INT" and again.seq == 2
    t = 1.3
    while again.get_type() == "MISSION_REQUEST_INT":
        (again, *rest) = gcs.item(items[again.seq], t)
        t += 0.1
    assert again.type == M.MAV_MISSION_ACCEPTED and server.items == tuple(items)


def test_a_lost_request_answered_late_twice_gives_a_duplicate_that_is_ignored(server):
    gcs = Station(server)
    items = mission(3)
    (req,) = gcs.count(4, 0.0)
    (req,) = gcs.item(items[0], 0.1)
    assert req.seq == 1
    (retry,) = gcs.tick(1.1)  # the station was slow: the request is repeated
    assert retry.seq == 1
    (nxt,) = gcs.item(items[1], 1.15)  # answer to the first request
    assert nxt.seq == 2
    assert gcs.item(items[1], 1.16) == []  # answer to the retry: a duplicate, ignored
    (nxt,) = gcs.item(items[2], 1.2)
    out = gcs.item(items[3], 1.3)
    assert acks(out) == [M.MAV_MISSION_ACCEPTED] and server.items == tuple(items)


def test_an_item_ahead_of_the_request_is_answered_by_the_request_again(server):
    gcs = Station(server)
    items = mission(3)
    gcs.count(4, 0.0)
    (req,) = gcs.item(items[0], 0.1)
    (again,) = gcs.item(items[2], 0.2)  # item 1 skipped
    assert again.get_type() == "MISSION_REQUEST_INT" and again.seq == 1
    for s in (1, 2):
        gcs.item(items[s], 0.3 + 0.1 * s)
    out = gcs.item(items[3], 0.6)
    assert acks(out) == [M.MAV_MISSION_ACCEPTED] and server.items == tuple(items)


def test_retries_run_out_the_upload_is_cancelled_and_the_old_mission_kept(server):
    gcs = Station(server)
    old = mission(2)
    gcs.upload(old)
    server.pop_events()
    gcs.count(4, 10.0)
    gcs.item(old[0], 10.1)  # request 1 sent at 10.1, then silence
    resent = []
    t = 10.1
    while True:
        t = round(t + 0.25, 6)
        out = gcs.tick(t)
        if acks(out):
            break
        resent += [r.seq for r in out]
    assert resent == [1] * 5  # retries = 5, every 1.0 s
    assert acks(out) == [M.MAV_MISSION_OPERATION_CANCELLED] and t == pytest.approx(16.1)
    assert server.items == tuple(old) and server.version == 1 and not server.uploading
    (ev,) = server.pop_events()
    assert ev[0] == "upload_failed" and ev[2] == M.MAV_MISSION_OPERATION_CANCELLED


def _bad(kind):
    """A mission whose item 2 is bad in one way, with the MAV_MISSION_RESULT the protocol prescribes."""
    items = mission(3, offset=100.0)
    if kind == "nan hold":
        items[2] = wp(2, hold=math.nan)
        return items, M.MAV_MISSION_INVALID_PARAM1
    if kind == "negative acceptance":
        items[2] = wp(2, acc=-1.0)
        return items, M.MAV_MISSION_INVALID_PARAM2
    if kind == "inf yaw":
        items[2] = wp(2, yaw=math.inf)
        return items, M.MAV_MISSION_INVALID_PARAM4
    if kind == "nan z":
        items[2] = wp(2, d=math.nan)
        return items, M.MAV_MISSION_INVALID_PARAM7
    if kind == "unknown command":
        items[2] = MissionItem(2, M.MAV_FRAME_LOCAL_NED, 31000)  # MAV_CMD_WAYPOINT_USER_1
        return items, M.MAV_MISSION_UNSUPPORTED
    if kind == "takeoff":
        items[2] = MissionItem(2, M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_TAKEOFF)
        return items, M.MAV_MISSION_UNSUPPORTED
    if kind == "terrain frame":
        items[2] = wp(2, frame=M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT)
        return items, M.MAV_MISSION_UNSUPPORTED_FRAME
    if kind == "body frame":
        items[2] = wp(2, frame=M.MAV_FRAME_BODY_FRD)
        return items, M.MAV_MISSION_UNSUPPORTED_FRAME
    if kind == "speed type climb":
        items[2] = MissionItem(2, M.MAV_FRAME_MISSION, M.MAV_CMD_DO_CHANGE_SPEED, param1=2.0, param2=0.5)
        return items, M.MAV_MISSION_INVALID_PARAM1
    if kind == "zero speed":
        items[2] = MissionItem(2, M.MAV_FRAME_MISSION, M.MAV_CMD_DO_CHANGE_SPEED, param1=1.0, param2=0.0)
        return items, M.MAV_MISSION_INVALID_PARAM2
    if kind == "latitude beyond 90":
        items[2] = MissionItem(2, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_NAV_WAYPOINT, x=950_000_000, y=0, z=480.0)
        return items, M.MAV_MISSION_INVALID_PARAM5_X
    if kind == "too far from home":
        items[2] = MissionItem(2, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT,
                               x=round((HOME.lat_deg + 0.1) * 1e7), y=round(HOME.lon_deg * 1e7), z=-5.0)
        return items, M.MAV_MISSION_INVALID_PARAM5_X  # 0.1° of latitude: 11.1 km > 5 km
    raise KeyError(kind)


BAD = ["nan hold", "negative acceptance", "inf yaw", "nan z", "unknown command", "takeoff", "terrain frame",
       "body frame", "speed type climb", "zero speed", "latitude beyond 90", "too far from home"]


@pytest.mark.parametrize("kind", BAD)
def test_a_bad_item_is_refused_with_its_code_and_the_old_mission_kept(server, kind):
    gcs = Station(server)
    old = mission(2)
    gcs.upload(old)
    legs_before = server.legs
    server.pop_events()
    items, code = _bad(kind)
    out, requests, _ = gcs.upload(items, t0=5.0)
    assert requests == 3  # items 0 and 1 accepted, item 2 refused on arrival
    assert acks(out) == [code]
    assert texts(out) and texts(out)[0].startswith("Mission item 2")
    assert server.items == tuple(old) and server.legs == legs_before and server.version == 1
    assert not server.uploading
    (ev,) = server.pop_events()
    assert ev[:3] == ("upload_failed", 2, code)


def test_a_global_item_without_home_is_refused_with_the_reason():
    server = MissionServer(SYS, COMP)  # no home
    gcs = Station(server)
    items = [wp(0), MissionItem(1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT,
                                x=473978000, y=85456000, z=-5.0)]
    out, _, _ = gcs.upload(items)
    assert acks(out) == [M.MAV_MISSION_UNSUPPORTED_FRAME]
    (ev,) = server.pop_events()
    assert "no home position" in ev[3] and server.items == ()
    server.set_home(HOME)  # the vehicle's HOME_POSITION arrived: the same upload is accepted
    out, _, _ = gcs.upload(items, t0=1.0)
    assert acks(out) == [M.MAV_MISSION_ACCEPTED]


def test_a_legacy_float_item_with_a_nan_position_is_refused(server):
    gcs = Station(server)
    gcs.count(2, 0.0)
    gcs.item(wp(0), 0.1)
    bad = M.MAVLink_mission_item_message(SYS, COMP, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_WAYPOINT,
                                         0, 1, 0, 1, 0, math.nan, math.nan, 8.5, -5.0, 0)
    out = gcs.send(bad, 0.2)
    assert acks(out) == [M.MAV_MISSION_INVALID_PARAM5_X] and server.items == ()


def test_count_mismatch_an_item_beyond_the_count_is_an_invalid_sequence(server):
    gcs = Station(server)
    old = mission(1)
    gcs.upload(old)
    items = mission(3)
    gcs.count(2, 1.0)  # the station announces 2 but holds 4
    gcs.item(items[0], 1.1)
    out = gcs.item(items[3], 1.2)  # an item the count does not have
    assert acks(out) == [M.MAV_MISSION_INVALID_SEQUENCE]
    assert server.items == tuple(old)


def test_more_items_than_the_capacity_is_no_space():
    server = MissionServer(SYS, COMP, capacity=500)
    gcs = Station(server)
    out = gcs.count(501, 0.0)
    assert acks(out) == [M.MAV_MISSION_NO_SPACE] and not server.uploading
    out = gcs.count(500, 1.0)
    assert out[0].get_type() == "MISSION_REQUEST_INT" and out[0].seq == 0


def test_a_count_of_zero_is_an_empty_mission_at_once(server):
    gcs = Station(server)
    gcs.upload(mission(2))
    out = gcs.count(0, 1.0)
    assert acks(out) == [M.MAV_MISSION_ACCEPTED] and server.items == () and server.version == 2


def test_a_second_partner_is_denied_during_an_upload(server):
    a, b = Station(server), Station(server, sysid=254, compid=190)
    items = mission(2)
    (req,) = a.count(3, 0.0)
    assert acks(b.count(2, 0.1)) == [M.MAV_MISSION_DENIED]
    assert acks(b.item(items[0], 0.15)) == [M.MAV_MISSION_DENIED]
    assert acks(b.send(M.MAVLink_mission_request_list_message(SYS, COMP, 0), 0.2)) == [M.MAV_MISSION_DENIED]
    assert acks(b.send(M.MAVLink_mission_clear_all_message(SYS, COMP, 0), 0.25)) == [M.MAV_MISSION_DENIED]
    for s in range(2):
        (req,) = a.item(items[s], 0.3 + 0.1 * s)
    out = a.item(items[2], 0.6)
    assert acks(out) == [M.MAV_MISSION_ACCEPTED] and server.items == tuple(items)
    out, _, _ = b.upload(mission(1), t0=1.0)  # free again
    assert acks(out) == [M.MAV_MISSION_ACCEPTED]


def test_an_upload_is_denied_while_another_partner_downloads_until_it_acks(server):
    a, b = Station(server), Station(server, sysid=254, compid=190)
    a.upload(mission(2))
    a.send(M.MAVLink_mission_request_list_message(SYS, COMP, 0), 1.0)
    a.send(M.MAVLink_mission_request_int_message(SYS, COMP, 0, 0), 1.1)
    assert acks(b.count(1, 1.2)) == [M.MAV_MISSION_DENIED]
    a.send(M.MAVLink_mission_ack_message(SYS, COMP, M.MAV_MISSION_ACCEPTED, 0), 1.3)
    assert b.count(1, 1.4)[0].get_type() == "MISSION_REQUEST_INT"


def test_a_silent_downloader_stops_holding_the_mission_after_six_seconds(server):
    a, b = Station(server), Station(server, sysid=254, compid=190)
    a.upload(mission(2))
    a.send(M.MAVLink_mission_request_list_message(SYS, COMP, 0), 1.0)  # and never requests an item
    assert acks(b.count(1, 6.9)) == [M.MAV_MISSION_DENIED]
    assert b.count(1, 7.0)[0].get_type() == "MISSION_REQUEST_INT"  # 1.0 s × (5 retries + 1)


def test_the_partner_may_restart_or_cancel_its_upload(server):
    gcs = Station(server)
    old = mission(1)
    gcs.upload(old)
    gcs.count(3, 1.0)
    gcs.item(old[0], 1.1)
    (req,) = gcs.count(2, 1.2)  # restart with another count
    assert req.seq == 0
    gcs.item(old[0], 1.3)
    assert gcs.send(M.MAVLink_mission_ack_message(SYS, COMP, M.MAV_MISSION_OPERATION_CANCELLED, 0), 1.4) == []
    assert not server.uploading and server.items == tuple(old) and gcs.tick(5.0) == []


def test_the_final_ack_is_sent_again_when_the_last_item_is_repeated(server):
    gcs = Station(server)
    items = mission(2)
    gcs.upload(items)
    assert acks(gcs.item(items[-1], 2.0)) == [M.MAV_MISSION_ACCEPTED]
    assert server.version == 1  # not a second replacement
    assert gcs.item(items[0], 2.1) == []


def test_set_current_in_range_is_echoed_out_of_range_refused(server):
    gcs = Station(server)
    gcs.upload(mission(3))
    server.pop_events()
    (cur,) = gcs.send(M.MAVLink_mission_set_current_message(SYS, COMP, 2), 1.0)
    assert cur.get_type() == "MISSION_CURRENT" and cur.seq == 2 and cur.total == 3  # home not counted
    assert server.pop_events() == [("set_current", 2)]
    out = gcs.send(M.MAVLink_mission_set_current_message(SYS, COMP, 4), 1.1)
    assert [r.get_type() for r in out] == ["STATUSTEXT"] and "no item 4" in out[0].text
    assert server.pop_events() == []


def test_fence_and_rally_are_unsupported(server):
    gcs = Station(server)
    for mt in (M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY):
        out = gcs.count(3, 0.0, mission_type=mt)
        ack = [r for r in out if r.get_type() == "MISSION_ACK"][0]
        assert ack.type == M.MAV_MISSION_UNSUPPORTED and ack.mission_type == mt
        out = gcs.send(M.MAVLink_mission_request_list_message(SYS, COMP, mt), 0.1)
        assert acks(out) == [M.MAV_MISSION_UNSUPPORTED]
    assert not server.uploading
    out = gcs.send(M.MAVLink_mission_clear_all_message(SYS, COMP, M.MAV_MISSION_TYPE_ALL), 0.2)
    assert acks(out) == [M.MAV_MISSION_ACCEPTED]


def test_only_messages_addressed_to_us_are_answered(server):
    gcs = Station(server)
    assert gcs.send(M.MAVLink_mission_request_list_message(SYS, 1, 0), 0.0) == []  # the vehicle's autopilot
    assert gcs.send(M.MAVLink_mission_request_list_message(2, COMP, 0), 0.0) == []  # another system
    (cnt,) = gcs.send(M.MAVLink_mission_request_list_message(SYS, 0, 0), 0.0)  # component broadcast
    assert cnt.get_type() == "MISSION_COUNT"
    assert server.handle(M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3), 0.0) == []


def test_the_same_messages_at_the_same_times_give_the_same_replies():
    """What replay relies on: the server is a function of (messages, times)."""
    def run():
        server = MissionServer(SYS, COMP, home=HOME)
        gcs = Station(server)
        wire = []
        items = mission(3)
        for msg, t in [(M.MAVLink_mission_count_message(SYS, COMP, 4, 0), 0.0)] + [
                (item_int_message(items[s], SYS, COMP), 0.1 * (s + 1)) for s in (0, 1, 1, 3)]:
            wire += [r.pack(gcs.vehicle) for r in server.handle(gcs._wire(msg, gcs.mav), t)]
        for t in (1.0, 1.5, 2.5):
            wire += [r.pack(gcs.vehicle) for r in server.tick(t)]
        wire += [r.pack(gcs.vehicle) for r in server.handle(gcs._wire(item_int_message(items[2], SYS, COMP),
                                                                       gcs.mav), 2.6)]
        wire += [r.pack(gcs.vehicle) for r in server.handle(gcs._wire(item_int_message(items[3], SYS, COMP),
                                                                       gcs.mav), 2.7)]
        return wire, server.items, server.pop_events()

    assert run() == run()
    wire, items, events = run()
    assert events == [("mission_replaced", 4)]
