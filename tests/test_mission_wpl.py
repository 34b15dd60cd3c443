"""QGC WPL 110 files: our reader against pymavlink's ``mavwp.MAVWPLoader`` (MAVProxy's ``wp load``), the write → read
round trip, and errors that name the file, the line and the field."""
import math

import pytest
from pymavlink import mavwp

from auv.wire.mavlink import mavlink2 as M
from autopilot.mission.items import MissionItem, item_from_floats
from autopilot.mission.patterns import helix_mission
from autopilot.mission.wpl import WplError, format_wpl, load_wpl, parse_wpl, save_wpl

# As QGroundControl / Mission Planner export a survey for ArduSub: home (seq 0, AMSL), a speed, waypoints at
# depth (negative altitude relative to home), a loiter; the seq-0 "current" flag and a comment line.
QGC_TEXT = """QGC WPL 110
0\t1\t0\t16\t0\t0\t0\t0\t47.397742\t8.545594\t488.000000\t1
1\t0\t2\t178\t1\t0.5\t-1\t0\t0\t0\t0\t1
# first leg
2\t0\t3\t16\t0\t1.5\t0\tnan\t47.398100\t8.545600\t-5.000000\t1
3\t0\t3\t16\t10\t1.5\t0\t90\t47.398100\t8.546200\t-7.500000\t1
4\t0\t3\t19\t30\t0\t-4\t0\t47.397742\t8.546200\t-7.500000\t1
"""


def _mavwp_items(path):
    """MAVProxy's reading of ``path``, in our stored form."""
    loader = mavwp.MAVWPLoader()
    loader.load(str(path))
    return [item_from_floats(w.seq, w.frame, w.command, w.current, w.autocontinue, w.param1, w.param2, w.param3,
                             w.param4, w.x, w.y, w.z) for w in loader.wpoints]


def test_our_reader_agrees_with_mavproxys_on_a_qgc_file(tmp_path):
    path = tmp_path / "survey.waypoints"
    path.write_text(QGC_TEXT)
    ours = load_wpl(path)
    assert ours == _mavwp_items(path)
    assert len(ours) == 5 and ours[2].frame == M.MAV_FRAME_GLOBAL_RELATIVE_ALT and ours[2].x == 473981000
    assert math.isnan(ours[2].param4) and ours[4].command == M.MAV_CMD_NAV_LOITER_TIME and ours[4].param3 == -4.0


def test_our_reader_reads_what_mavproxy_writes(tmp_path):
    src, out = tmp_path / "in.waypoints", tmp_path / "mavproxy.waypoints"
    src.write_text(QGC_TEXT)
    loader = mavwp.MAVWPLoader()
    loader.load(str(src))
    loader.save(str(out))  # MAVProxy's 'wp save': %f, 6 decimals
    assert load_wpl(out) == _mavwp_items(out)


def test_mavproxy_reads_what_we_write_and_the_round_trip_is_exact(tmp_path):
    items = parse_wpl(QGC_TEXT) + [
        MissionItem(5, M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_WAYPOINT, param1=0.1, param2=1 / 3, param4=-45.5,
                    x=123_456_789, y=-98_765, z=12.345678),
        MissionItem(6, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_NAV_WAYPOINT, x=-337_856_123, y=1_512_345_678, z=-0.25)]
    path = tmp_path / "ours.waypoints"
    save_wpl(path, items)
    assert load_wpl(path) == items  # bit for bit (float32 params, 1e-7° and 1e-4 m x/y)
    assert _mavwp_items(path) == items
    helix = helix_mission()
    assert parse_wpl(format_wpl(helix)) == helix


def test_mission_planners_home_with_command_zero_is_a_waypoint():
    text = "QGC WPL 110\n0\t1\t0\t0\t0\t0\t0\t0\t47.0\t8.0\t400\t1\n"
    assert parse_wpl(text)[0].command == M.MAV_CMD_NAV_WAYPOINT


@pytest.mark.parametrize("text, line, words", [
    ("QGC WPL 100\n", 1, ["header", "QGC WPL 110"]),
    ("", 1, ["header"]),
    ("QGC WPL 110\n0\t0\t3\t16\t0\t0\t0\t0\t47.0\t8.0\t1\n", 2, ["11 fields", "expected 12"]),
    ("QGC WPL 110\n0\t0\t3\t16\t0\t0\t0\t0\t47.0\teight\t-5\t1\n", 2, ["field y", "'eight'", "a number"]),
    ("QGC WPL 110\n0\t0\t3.5\t16\t0\t0\t0\t0\t47.0\t8.0\t-5\t1\n", 2, ["field frame", "an integer"]),
    ("QGC WPL 110\n0\t0\t3\t16\t0\t0\t0\t0\t47.0\t8.0\t-5\t1\n\n2\t0\t3\t16\t0\t0\t0\t0\t47.0\t8.0\t-5\t1\n", 4,
     ["field seq", "expected 1", "number the items"]),
    ("QGC WPL 110\n0\t0\t3\t16\t0\t0\t0\t0\tnan\t8.0\t-5\t1\n", 2, ["field x", "degrees"]),
    ("QGC WPL 110\n0\t0\t1\t16\t0\t0\t0\t0\t1e9\t0\t5\t1\n", 2, ["field x", "int32", "metres"]),
    ("QGC WPL 110\n0\t0\t1\t16\t1e39\t0\t0\t0\t0\t0\t5\t1\n", 2, ["field param1", "float32"]),
])
def test_errors_name_the_file_the_line_and_the_field(tmp_path, text, line, words):
    path = tmp_path / "bad.waypoints"
    path.write_text(text)
    with pytest.raises(WplError) as e:
        load_wpl(path)
    msg = str(e.value)
    assert msg.startswith(f"{path}:{line}:"), msg
    for w in words:
        assert w in msg, msg


def test_a_missing_file_is_a_wpl_error(tmp_path):
    with pytest.raises(WplError, match="cannot read"):
        load_wpl(tmp_path / "none.waypoints")
