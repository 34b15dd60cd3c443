"""Eight thrusters (a BlueROV2 Heavy's count) through every output route, against each route's firmware side.

Each test drives a test-local 8-thruster vehicle (the paper vehicle's six thrusters and two more, on outputs
7 and 8) through a route's own encoding and the firmware emulation of the plant personality that route
flies against (in process, on a simulated clock), and compares what reaches each output with ``1500 + 400 u``
/ ``u`` / ``rint(8191 u)`` computed here, per output channel. The routes that cannot drive eight are refused
with an error that names the route to use (the reasons, from the firmware source, are in their module
docstrings). One lockstep demo flight (the paper helix with the 8-thruster vehicle) compares ``ardusub-lua``
with ``hil``.
"""
from __future__ import annotations

import dataclasses
import itertools
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from auv.config import load_vehicle
from auv.wire import dronecan_esc as dc
from auv.wire import mavlink as codec
from auv.wire.can_transport import open_bus
from auv.wire.mavlink import Parser, mavlink2, new_codec, pack
from autopilot.io.can_output import CanThrusterOutput
from autopilot.routes.ardusub_lua import decode_slots, encode_slots
from autopilot.routes.registry import ROUTES, make_route
from hil_plant.firmware.ardusub import ArduSubFirmware
from hil_plant.firmware.base import PWM_NEUTRAL, PwmOutputs
from hil_plant.firmware.params import ParamTable
from hil_plant.firmware.px4 import Px4Firmware
from hil_plant.truth_log import load_truth

ROOT = Path(__file__).resolve().parents[1]
CH8 = (1, 2, 3, 4, 5, 6, 7, 8)
U8 = np.array([0.5, -0.5, 0.25, -0.25, 0.1, -0.1, 0.75, -0.75])
PWM8 = (1700, 1300, 1600, 1400, 1540, 1460, 1800, 1200)  #: 1500 + 400 U8, written out
MIX = 1580  #: ArduSub's mixer thrusting on its own (DEPTH_HOLD, STABILIZE)


def vehicle_with_channels(channels=CH8):
    """The paper vehicle with ``len(channels)`` thrusters (its six, then copies of its surge pair mirrored
    inboard), thruster ``i`` on output ``channels[i]`` and ESC index ``i``."""
    veh = load_vehicle("paper")
    base = list(veh.thrusters)
    thr = []
    for i, ch in enumerate(channels):
        t = base[i % len(base)]
        if i >= len(base):
            t = dataclasses.replace(t, name=f"{t.name}_{i}", position_m=t.position_m * 0.5)
        thr.append(dataclasses.replace(t, channel=int(ch), esc_index=i))
    return dataclasses.replace(veh, thrusters=tuple(thr))


VEH8 = vehicle_with_channels()


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


class Link:  # the parts of the plant's VehicleLink a firmware uses
    def __init__(self, armed=False):
        self.armed, self.system_id = armed, 1


def wire(msgs, sysid=255):
    mav, parser = new_codec(sysid, 191), Parser()
    return [m2 for m in msgs for m2 in parser.feed(pack(mav, m))]


def firmware(cls, personality, channels=CH8, armed=True, **params):
    clock, link = Clock(), Link(armed)
    fw = cls(ParamTable(personality, params), link, clock, lambda s: None)
    return fw, PwmOutputs(fw, channels, clock), clock


def send(fw, clock, msgs):
    out = []
    for m in wire(msgs):
        out += fw.handle(m, clock()) or []
    return out + fw.tick(clock())


# ---------------------------------------------------------------- the routes that drive eight

def test_every_route_drives_eight_or_says_which_route_does():
    drives = {name: cls.max_thrusters for name, cls in ROUTES.items()}
    assert {n for n, m in drives.items() if m >= 8} == {"hil", "ardusub-servo", "ardusub-lua", "can"}
    with pytest.raises(ValueError, match="drives at most 6 thrusters .*RC 1-6 only.*--output ardusub-lua"):
        make_route("ardusub-rc", VEH8)
    with pytest.raises(ValueError, match="drives at most 6 thrusters .*index other than 0.*--output can"):
        make_route("px4-actuator", VEH8)
    with pytest.raises(ValueError, match="ardusub-lua drives at most 12 thrusters"):
        make_route("ardusub-lua", vehicle_with_channels(range(1, 14)))


@pytest.mark.parametrize("channels", [CH8, (8, 7, 1, 2, 3, 4, 5, 6), (9, 10, 11, 12, 13, 14, 15, 16)])
def test_ardusub_lua_eight_outputs_one_command_through_the_emulation(channels):
    veh = vehicle_with_channels(channels)
    mask = sum(1 << (c - 1) for c in channels)
    fw, out, clock = firmware(ArduSubFirmware, "ardusub", channels, SCR_ENABLE=1.0, NNT_CHMASK=float(mask),
                              **{f"SERVO{c}_FUNCTION": 32.0 + i for i, c in enumerate(CH8, 1)})
    route = make_route("ardusub-lua", veh)
    msgs = route.command(U8, True, 0.0)
    assert len(msgs) == 1 and msgs[0].param7 == mask  # one message per period for all eight
    assert send(fw, clock, msgs) == []  # not acknowledged
    assert {ch: fw.pwm_of(ch, clock()) for ch in channels} == dict(zip(channels, PWM8))
    assert out.target(0, True) == pytest.approx(U8)
    assert fw.lua_applied == 1


def test_ardusub_lua_default_holds_neutral_after_the_timeout_even_with_a_thrusting_mixer():
    for fallback, after in ((None, PWM_NEUTRAL), (0.0, PWM_NEUTRAL), (1.0, MIX)):
        extra = {} if fallback is None else {"NNT_FALLBACK": fallback}
        fw, out, clock = firmware(ArduSubFirmware, "ardusub", SCR_ENABLE=1.0, NNT_CHMASK=255.0, **extra,
                                  **{f"SERVO{c}_FUNCTION": 32.0 + c for c in CH8})
        fw.mixer_pwm = lambda ch, now_s: MIX  # armed, in a mode that thrusts on its own
        send(fw, clock, make_route("ardusub-lua", VEH8).command(U8, True, 0.0))
        clock.t += 0.299
        assert [fw.pwm_of(c, clock()) for c in CH8] == list(PWM8)
        clock.t += 0.002  # NNT_TIMEOUT 300 ms passed (to the script's run at 300 ms)
        assert [fw.pwm_of(c, clock()) for c in CH8] == [after] * 8, f"NNT_FALLBACK {fallback}"
        clock.t += 600.0
        assert [fw.pwm_of(c, clock()) for c in CH8] == [after] * 8, f"NNT_FALLBACK {fallback}"


def test_ardusub_lua_message_round_trip_and_float32_exact():
    chans = [16, 9, 1, 12, 3, 7, 2, 4]
    pwms = [1100, 1900, 1500, 1501, 1234, 1999, 1000, 1750]
    params, outputs = encode_slots(chans, pwms)
    f32 = [float(np.float32(p)) for p in params]
    assert f32[:4] == params[:4] and float(np.float32(outputs)) == outputs  # exact on the wire
    # slots in output order 1, 2, 3, 4, 7, 9, 12, 16: by hand
    assert params[:4] == [500000.0, 234750.0, 999900.0, 501100.0] and np.isnan(params[4:]).all()
    assert decode_slots(f32, outputs) == {16: 1100, 9: 1900, 1: 1500, 12: 1501, 3: 1234, 7: 1900, 2: 1100,
                                          4: 1750}  # 1999 and 1000 clamped
    assert decode_slots(f32, outputs, chmask=0x7FFF) is None  # output 16 not allowed: the whole command


def test_ardusub_servo_eight_outputs_through_the_emulation():
    fw, out, clock = firmware(ArduSubFirmware, "ardusub", armed=False, **{f"SERVO{c}_FUNCTION": 0.0 for c in CH8})
    r = send(fw, clock, make_route("ardusub-servo", VEH8).command(U8, True, 0.0))
    assert [m.result for m in r if m.get_type() == "COMMAND_ACK"] == [mavlink2.MAV_RESULT_ACCEPTED] * 8
    assert [fw.pwm_of(c, clock()) for c in CH8] == list(PWM8)
    assert out.target(0, False) == pytest.approx(U8)


def test_hil_eight_controls_by_channel():
    veh = vehicle_with_channels((3, 1, 2, 16, 5, 6, 7, 8))
    (m,) = make_route("hil", veh).command(U8, True, 1.0)
    c = codec.decode_actuator_controls(wire([m])[0])
    want = np.zeros(16)
    for ch, u in zip((3, 1, 2, 16, 5, 6, 7, 8), U8):
        want[ch - 1] = u
    assert c.armed and np.allclose(c.controls, want, atol=1e-7)


_can_names = itertools.count()


def test_can_eight_escs_in_one_raw_command():
    ch = f"virtual:test-routes-8-{next(_can_names)}"
    out = CanThrusterOutput.from_channel(ch, VEH8.thrusters)
    peer = open_bus(ch)
    try:
        route = make_route("can", VEH8)
        route.attach(out)
        route.command(U8, True, 0.0)
        rx = dc.Reassembler([dc.RAW_COMMAND_DTID, dc.NODE_STATUS_DTID])
        cmds = []
        while (f := peer.recv(0.0)) is not None:
            t = rx.push(f, 0.0)
            if t is not None and t.data_type_id == dc.RAW_COMMAND_DTID:
                cmds.append(t.payload.cmd)
        assert cmds == [tuple(int(np.rint(8191 * u)) for u in U8)]  # esc_index i = thruster i
    finally:
        out.close()
        peer.shutdown()


def test_px4_ignores_a_second_actuator_set_index_which_is_why_px4_actuator_stops_at_six():
    fw, out, clock = firmware(Px4Firmware, "px4", **{f"PWM_MAIN_FUNC{c}": 300.0 + c for c in range(1, 7)})
    first = mavlink2.MAVLink_command_long_message(1, 1, mavlink2.MAV_CMD_DO_SET_ACTUATOR, 0, *[0.5] * 6, 0.0)
    second = mavlink2.MAVLink_command_long_message(1, 1, mavlink2.MAV_CMD_DO_SET_ACTUATOR, 0, *[-0.5] * 6, 1.0)
    send(fw, clock, [first, second])
    assert [fw.pwm_of(c, clock()) for c in range(1, 7)] == [1700.0] * 6  # index 1 changed nothing


# ---------------------------------------------------------------- a lockstep flight with eight thrusters

def _vehicle_toml(path: Path) -> Path:
    """paper.toml with two more surge thrusters (outputs 7 and 8, ESC indices 6 and 7), half as far out."""
    text = (ROOT / "auv/config/vehicles/paper.toml").read_text().replace('name = "paper"', 'name = "paper-8"')
    for i, (y, ch) in enumerate(((-0.15, 7), (0.15, 8))):
        text += (f'\n[[thrusters]]\nname = "surge_inner_{i}"\nposition_m = [0.0, {y}, 0.0]\naxis = [1.0, 0.0, 0.0]\n'
                 f'max_forward_N = 250.0\nmax_reverse_N = 250.0\nchannel = {ch}\nesc_index = {ch - 1}\n'
                 f'curve = "linear"\ntime_constant_s = 0.05\n')
    out = path / "paper-8.toml"
    out.write_text(text)
    assert len(load_vehicle(str(out)).thrusters) == 8
    return out


def _demo(tmp_path, output, vehicle, duration):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    r = subprocess.run([sys.executable, "-m", "autopilot", "demo", "--duration", duration, "--json", "--output",
                        output, "--vehicle", str(vehicle), "--run-dir", str(tmp_path / output)], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode in (0, 1, 4), r.stderr[-3000:]
    return json.loads(r.stdout), r.stderr


def test_ardusub_lua_flies_an_eight_thruster_vehicle_in_lockstep_like_hil(tmp_path):
    veh = _vehicle_toml(tmp_path)
    ref, _ = _demo(tmp_path, "hil", veh, "10")
    s, err = _demo(tmp_path, "ardusub-lua", veh, "10")
    assert s["mode"] == ref["mode"] == "lockstep"
    assert s["diverged_at_s"] is None and ref["diverged_at_s"] is None, err[-2000:]
    pairs = {"UB e1": (s["ub"][0], ref["ub"][0]), "RMSE e1": (s["rmse"][0], ref["rmse"][0]),
             "UB e2": (s["ub"][1], ref["ub"][1]), "RMSE e2": (s["rmse"][1], ref["rmse"][1]),
             "position": (s["max_pos_err_last_half_m"], ref["max_pos_err_last_half_m"])}
    print("\n8 thrusters, ardusub-lua lockstep: " + ", ".join(f"{k} {a:.5g} (hil {b:.5g})"
                                                               for k, (a, b) in pairs.items()))
    for what, (a, b) in pairs.items():  # the 6-thruster flights agree within 5 % (test_routes_flight)
        assert abs(a - b) <= 0.05 * b, f"{what} {a:.6g} vs hil {b:.6g}"
    # what the plant's ESCs received: all eight commanded, outputs 7 and 8 as through the hil route (measured
    # max |lua - hil| 0.0074 on 7 and 8: whole-µs PWM and its dither; bound 0.02)
    lua, hil_ = (load_truth(tmp_path / name / "truth.npz")[0]["command"] for name in ("ardusub-lua", "hil"))
    n = min(len(lua), len(hil_))
    diff = np.abs(lua[:n] - hil_[:n]).max(axis=0)
    print(f"command on each thruster: max |u| {np.abs(lua).max(axis=0).round(3)}, max |lua - hil| {diff.round(4)}")
    assert lua.shape[1] == 8 and (np.abs(lua[:, 6:]).max(axis=0) > 0.1).all()
    assert (diff[6:] <= 0.02).all()
