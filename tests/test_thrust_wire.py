"""Thrust → wire value: the conventions of mixers.curves, and every wire end that uses them.

Oracles: the published wire conventions, not the project's code. PWM: Blue Robotics' Basic ESC
(and ArduSub's motor outputs) take 1100–1900 µs, 1500 µs = stop, 1100/1900 µs = full reverse/forward.
DroneCAN: ``uavcan.equipment.esc.RawCommand`` carries ``int14 cmd`` per ESC, full scale 8191
(the DSDL's range is [-8192, 8191]), 0 = stop, negative = reverse. Integer pulse widths are what a
PWM wire carries, so rounding is checked on half-microsecond values whose correct result is known.
"""
from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from auv.config import load_vehicle
from auv.wire import dronecan_esc as dc
from auv.wire.can_transport import open_bus
from autopilot.io.can_output import CanThrusterOutput
from autopilot.routes.registry import make_route
from hil_plant.firmware.base import PwmOutputs
from hil_plant.link.can_escs import EmulatedEscBank
from hil_plant.physics.thrusters import ThrusterBank
from mixers.curves import (
    LinearCurve,
    curve_groups,
    curve_of,
    dronecan_raw_to_normalised,
    get_curve,
    normalised_to_dronecan_raw,
    normalised_to_pwm_us,
    pwm_us_to_normalised,
    rounded_pwm_us,
)

_names = itertools.count()


# ------------------------------------------------------------------------------ the conventions

def test_pwm_convention_end_points_and_midpoints():
    assert normalised_to_pwm_us(-1.0) == 1100.0 and normalised_to_pwm_us(0.0) == 1500.0
    assert normalised_to_pwm_us(1.0) == 1900.0
    np.testing.assert_array_equal(normalised_to_pwm_us([-0.5, 0.25, 0.5]), [1300.0, 1600.0, 1700.0])
    np.testing.assert_array_equal(pwm_us_to_normalised([1100, 1300, 1500, 1700, 1900]), [-1.0, -0.5, 0.0, 0.5, 1.0])
    # Not clamped: a firmware's output of 2000 µs (SERVOn_MAX raised) is u = 1.25; the curve clamps it.
    assert pwm_us_to_normalised(2000) == 1.25 and normalised_to_pwm_us(1.25) == 2000.0
    # Non-finite is stop on both sides; scalars stay Python floats.
    assert normalised_to_pwm_us(float("nan")) == 1500.0 and pwm_us_to_normalised(float("inf")) == 0.0
    assert type(normalised_to_pwm_us(0.1)) is float and type(pwm_us_to_normalised(1600)) is float


def test_every_integer_pulse_width_survives_the_round_trip():
    pwm = np.arange(1100, 1901)
    np.testing.assert_array_equal(rounded_pwm_us(normalised_to_pwm_us(pwm_us_to_normalised(pwm))), pwm)


def test_rounded_pwm_rounds_halves_to_even_and_clamps():
    np.testing.assert_array_equal(rounded_pwm_us([1500.5, 1501.5, 1600.49, 1600.51, 1099.0, 1950.0, np.nan]),
                                  [1500, 1502, 1600, 1601, 1100, 1900, 1500])
    assert rounded_pwm_us(1700.4) == 1700 and type(rounded_pwm_us(1700.4)) is int
    assert rounded_pwm_us(np.array([1600.0])).dtype.kind == "i"


def test_dronecan_convention():
    np.testing.assert_array_equal(normalised_to_dronecan_raw([-1.0, 0.0, 1.0, 2.0, -3.0, np.nan, np.inf]),
                                  [-8191, 0, 8191, 8191, -8191, 0, 0])
    # 0.5 · 8191 = 4095.5: halves go to even (numpy.rint), as the docstring says.
    assert normalised_to_dronecan_raw(0.5) == 4096 and normalised_to_dronecan_raw(-0.5) == -4096
    assert type(normalised_to_dronecan_raw(0.5)) is int and normalised_to_dronecan_raw(np.zeros(3)).dtype == np.int32
    # The DSDL admits −8192: it is full reverse, not beyond it.
    assert dronecan_raw_to_normalised(-8192) == -1.0 and dronecan_raw_to_normalised(8191) == 1.0
    raw = np.arange(-8191, 8192)  # every value the project sends
    np.testing.assert_array_equal(normalised_to_dronecan_raw(dronecan_raw_to_normalised(raw)), raw)


def test_linear_curve_agrees_with_a_vectorised_formulation_bit_for_bit():
    # The linear curve works on Python floats (speed on a handful of thrusters); the same map written
    # with numpy array operations must give the same bits, including −0.0, the limits and non-finite input.
    fwd, rev = 51.44, 39.9
    curve = LinearCurve(fwd, rev)
    rng = np.random.default_rng(3)
    f = np.concatenate([rng.uniform(-60.0, 60.0, 5000), [0.0, -0.0, fwd, -rev, np.nan, np.inf, -np.inf, 1e-300]])
    c = np.clip(np.where(np.isfinite(f), f, 0.0), -rev, fwd)
    u_ref = np.where(c >= 0.0, c / fwd, c / rev)
    u = curve.thrust_to_normalised(f)
    assert np.array_equal(u, u_ref) and np.array_equal(np.signbit(u), np.signbit(u_ref))
    x = np.concatenate([rng.uniform(-1.5, 1.5, 5000), [0.0, -0.0, 1.0, -1.0, np.nan, np.inf]])
    k = np.clip(np.where(np.isfinite(x), x, 0.0), -1.0, 1.0)
    t_ref = np.where(k >= 0.0, k * fwd, k * rev)
    assert np.array_equal(curve.normalised_to_thrust(x), t_ref)
    assert curve.thrust_to_normalised(f.reshape(2, -1)).shape == (2, f.size // 2)
    assert type(curve.thrust_to_normalised(np.float64(3.0))) is float


def test_curve_groups_gather_thrusters_by_curve_and_limits():
    veh = load_vehicle("bluerov")
    ts = list(veh.thrusters)
    ts[2] = dataclasses.replace(ts[2], curve="t200_12v", max_forward_N=30.0, max_reverse_N=25.0)
    ts[4] = dataclasses.replace(ts[4], max_forward_N=20.0)
    groups = curve_groups(ts)
    assert [g.index.tolist() for g in groups] == [[0, 1, 3, 5], [2], [4]]  # order of first appearance
    assert [g.curve.name for g in groups] == ["t200_16v", "t200_12v", "t200_16v"]
    assert groups[1].curve.max_forward_N == 30.0 and groups[2].curve.max_forward_N == 20.0
    assert curve_of(ts[2]).max_reverse_N == 25.0


# ------------------------------------------------------------------------------ the wire ends

@pytest.mark.parametrize("name", ["ardusub-rc", "ardusub-servo", "ardusub-lua"])
def test_route_pwm_carries_the_exact_pwm_on_average(name):
    # Sigma-delta (Route.pwm_of): each integer PWM is the floor or the ceiling of the exact 1500 + 400 u,
    # the residual stays within ±½ µs, so the sum over N periods is within ½ µs of N times the exact
    # value; at a limit nothing is carried; neutral (not armed) is exactly 1500 and resets the residual.
    route = make_route(name, load_vehicle("paper"))
    u = np.array([0.123456, -0.3333, 0.0, 1.0, -1.0, 0.0004])
    exact = 1500.0 + 400.0 * u
    n = 400
    sent = np.array([route.pwm_of(u, True) for _ in range(n)])
    assert sent.dtype.kind == "i"
    assert np.all((sent == np.floor(exact)) | (sent == np.ceil(exact)))
    assert np.all(np.abs(sent.sum(axis=0) - n * exact) <= 0.5)
    assert np.all(sent[:, 3] == 1900) and np.all(sent[:, 4] == 1100)
    np.testing.assert_array_equal(route.pwm_of(np.zeros(6), False), [1500] * 6)
    np.testing.assert_array_equal(route.pwm_of(u, True), rounded_pwm_us(exact))  # fresh after neutral


def test_pwm_firmware_outputs_reach_the_plant_through_the_convention():
    class Firmware:
        driven = True

        def __init__(self):
            self.out = {1: 1500, 2: 1500}

        def pwm_of(self, ch, now_s):
            return self.out[ch]

    fw = Firmware()
    outputs = PwmOutputs(fw, [1, 2], now=lambda: 0.0)
    assert outputs.target(0.0, True) is None  # never left neutral: the plant holds its start
    fw.out = {1: 1700, 2: 2000}
    np.testing.assert_array_equal(outputs.target(0.0, True), [0.5, 1.25])  # not clamped here: the curve clamps


def test_can_output_and_emulated_escs_use_the_raw_convention():
    ts = load_vehicle("bluerov").thrusters
    ch = f"virtual:test-thrust-wire-{next(_names)}"
    out = CanThrusterOutput.from_channel(ch, ts)
    peer = open_bus(ch)
    try:
        u = np.array([1.0, -1.0, 0.5, -0.5, 0.25, np.nan])
        raw = out.send_normalised(u, 0.0)
        np.testing.assert_array_equal(raw[[t.esc_index for t in ts]], [8191, -8191, 4096, -4096, 2048, 0])
        assert out.stats.nonfinite == 1
        thrust = np.array([10.0, -10.0, 51.4, -39.9, 0.0, 3.0])
        raw = out.send(thrust, 0.01)
        for j, t in enumerate(ts):
            assert raw[t.esc_index] == curve_of(t).thrust_to_dronecan_raw(thrust[j])
        bank = EmulatedEscBank(ts)
        while (m := peer.recv(0.0)) is not None:
            bank.receive(m, 0.01)
        got = bank.update(0.01)  # the last RawCommand, back to normalised at the ESC
        np.testing.assert_array_equal(got, dronecan_raw_to_normalised(np.array([raw[t.esc_index] for t in ts])))
    finally:
        out.close()
        peer.shutdown()


def test_plant_bank_converts_each_group_as_its_thrusters_curve_would():
    # Mixed curves (three groups, one a single thruster in the middle): the bank's target is what each
    # thruster's own curve gives, newtons → normalised → newtons, bit for bit.
    ts = list(load_vehicle("bluerov").thrusters)
    ts[2] = dataclasses.replace(ts[2], curve="linear", max_forward_N=40.0, max_reverse_N=30.0)
    ts[5] = dataclasses.replace(ts[5], curve="t200_12v", max_forward_N=36.0, max_reverse_N=28.0)
    bank = ThrusterBank(ts)
    f = np.array([12.0, -7.5, 41.0, 0.01, -39.0, 20.0])
    bank.set_thrust(f)
    expected = [curve_of(t).normalised_to_thrust(curve_of(t).thrust_to_normalised(x)) for t, x in zip(ts, f)]
    assert bank.target_N.tolist() == expected
    single = ThrusterBank(load_vehicle("paper").thrusters)  # one linear group: the whole-array path
    single.set_thrust(np.array([300.0, -1.0, 0.5, -250.0, np.nan, 0.0]))
    curve = get_curve("linear", max_forward_N=single.upper[0], max_reverse_N=-single.lower[0])
    assert single.target_N.tolist() == [curve.normalised_to_thrust(curve.thrust_to_normalised(x))
                                        for x in [300.0, -1.0, 0.5, -250.0, np.nan, 0.0]]
