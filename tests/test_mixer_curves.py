"""Thrust curves: newtons ↔ normalised, PWM µs and DroneCAN raw.

Conventions: PWM 1500 µs = stop, 1900 µs = full forward, 1100 µs = full reverse;
u = (pwm − 1500) / 400; DroneCAN raw = rint(8191 u).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from mixers import curves
from mixers.curves import CURVE_NAMES, TABLE_CURVE_NAMES, CurveError, TableCurve, get_curve, table_path

T200 = ["t200_12v", "t200_16v"]
KGF_N = 9.80665  #: standard gravity, N per kgf (the workbook gives force in kgf)

# Oracle for the shipped tables: Blue Robotics' published T200 values at 100 µs steps (and the
# first point outside each dead-band edge), rounded and typed by hand: the values of their
# performance workbook "T200-Public-Performance-Data-10-20V-September-2019.xlsx" (sheets "12 V"
# and "16 V", the source mixers/data/README.md names), PWM µs → (force kgf to 4 decimals, rpm to 1,
# current A to 2). The test holds them, not the file, so a replaced or corrupted table fails here.
PUBLISHED_T200 = {
    "t200_12v": {
        1100: (-2.9037, 2976, 17.03), 1200: (-1.9459, 2457, 8.90), 1300: (-1.0206, 1815, 3.30),
        1400: (-0.3175, 1023, 0.50), 1452: (-0.0590, 448, 0.05), 1500: (0.0, 0, 0.00),
        1552: (0.0953, 494, 0.10), 1600: (0.3946, 1009, 0.50), 1700: (1.2791, 1796, 3.30),
        1800: (2.4630, 2456, 8.90), 1900: (3.7142, 2995, 16.91),
    },
    "t200_16v": {
        1100: (-4.0695, 3465, 24.30), 1200: (-2.7079, 2865, 11.93), 1300: (-1.4379, 2140, 4.40),
        1400: (-0.4808, 1246, 0.70), 1452: (-0.1043, 578, 0.10), 1500: (0.0, 0, 0.00),
        1552: (0.1542, 630, 0.10), 1600: (0.6033, 1237, 0.80), 1700: (1.8234, 2129, 4.58),
        1800: (3.4201, 2888, 11.93), 1900: (5.2450, 3533, 23.83),
    },
}
#: Where the monotone fit differs from the measurement (12 V, 1100 µs pooled with 1104 µs, see
#: test_t200_table_values): the curve is checked against the published force elsewhere only.
POOLED = {("t200_12v", 1100)}


def test_unknown_curve_lists_known_names():
    with pytest.raises(CurveError) as info:
        get_curve("t100")
    for name in CURVE_NAMES:
        assert name in str(info.value)


def test_linear_curve_is_asymmetric():
    # u = F / max_forward for F >= 0 and F / max_reverse for F < 0: full forward and full
    # reverse both reach |u| = 1 although the thruster pushes harder forward.
    curve = get_curve("linear", max_forward_N=250.0, max_reverse_N=200.0)
    np.testing.assert_allclose(curve.thrust_to_normalised([250.0, 125.0, 0.0, -100.0, -200.0]),
                               [1.0, 0.5, 0.0, -0.5, -1.0])
    np.testing.assert_allclose(curve.thrust_to_pwm_us([250.0, 0.0, -200.0]), [1900.0, 1500.0, 1100.0])
    assert curve.thrust_to_dronecan_raw(250.0) == 8191 and curve.thrust_to_dronecan_raw(-200.0) == -8191
    assert curve.normalised_to_thrust(-0.5) == pytest.approx(-100.0)
    assert curve.pwm_us_to_thrust(1700.0) == pytest.approx(125.0)
    with pytest.raises(CurveError, match="max_forward_N"):
        get_curve("linear")


@pytest.mark.parametrize("name", T200)
def test_t200_limits_map_to_pwm_ends(name):
    # The largest forward thrust is produced at 1900 µs and the largest reverse at
    # 1100 µs (the table's ends), i.e. u = ±1 and raw = ±8191.
    curve = get_curve(name)
    assert curve.thrust_to_pwm_us(curve.max_forward_N) == pytest.approx(1900.0, abs=1e-9)
    assert curve.thrust_to_pwm_us(-curve.max_reverse_N) == pytest.approx(1100.0, abs=1e-9)
    assert curve.thrust_to_normalised(curve.max_forward_N) == pytest.approx(1.0)
    assert curve.thrust_to_dronecan_raw(-curve.max_reverse_N) == -8191
    assert curve.pwm_us_to_thrust(1900.0) == pytest.approx(curve.max_forward_N)
    # Beyond the limits the command is clamped, not extrapolated.
    assert curve.thrust_to_pwm_us(1e6) == pytest.approx(1900.0)
    assert curve.thrust_to_pwm_us(-1e6) == pytest.approx(1100.0)
    assert curve.pwm_us_to_thrust(2500.0) == pytest.approx(curve.max_forward_N)


def test_t200_table_values():
    # Table extremes from the README: 12 V 36.42 N / −28.48 N (−28.60 N at 1104 µs),
    # 16 V 51.44 N / −39.91 N. The 12 V reverse end is the monotone fit's pooled mean of
    # the 1100 and 1104 µs points, (28.476 + 28.602) / 2 = 28.539 N.
    c12, c16 = get_curve("t200_12v"), get_curve("t200_16v")
    assert (c12.max_forward_N, c12.max_reverse_N) == pytest.approx((36.423, 28.539), abs=1e-3)
    assert (c16.max_forward_N, c16.max_reverse_N) == pytest.approx((51.436, 39.908), abs=1e-3)
    assert c12.deadband_us == (1464.0, 1536.0) and c16.deadband_us == (1472.0, 1528.0)


@pytest.mark.parametrize("name", T200)
def test_dead_band(name):
    # 0 N is exactly stop (1500 µs, u = 0, raw 0); any PWM inside the dead band gives 0 N;
    # a tiny non-zero thrust is sent just beyond the dead-band edge, where the thruster
    # starts to turn, instead of inside the band where it would not be produced.
    curve = get_curve(name)
    low, high = curve.deadband_us
    assert curve.thrust_to_pwm_us(0.0) == 1500.0
    assert curve.thrust_to_normalised(0.0) == 0.0 and curve.thrust_to_dronecan_raw(0.0) == 0
    np.testing.assert_array_equal(curve.pwm_us_to_thrust(np.linspace(low, high, 29)), 0.0)
    assert high < curve.thrust_to_pwm_us(1e-6) < high + 1e-3
    assert low - 1e-3 < curve.thrust_to_pwm_us(-1e-6) < low


@pytest.mark.parametrize("name", T200)
def test_inverse_is_monotone(name):
    # More thrust asked must never give a smaller command: thrust → PWM strictly
    # increasing over the whole range (jumping over the dead band at 0 N), and
    # PWM → thrust non-decreasing (flat only in the dead band).
    curve = get_curve(name)
    thrust = np.linspace(-curve.max_reverse_N, curve.max_forward_N, 20001)
    assert np.all(np.diff(curve.thrust_to_pwm_us(thrust)) > 0)
    pwm = np.linspace(1100.0, 1900.0, 8001)
    produced = curve.pwm_us_to_thrust(pwm)
    assert np.all(np.diff(produced) >= 0)
    low, high = curve.deadband_us
    outside = (pwm[1:] <= low) | (pwm[:-1] >= high)
    assert np.all(np.diff(produced)[outside] > 0)


@pytest.mark.parametrize("name", T200)
def test_round_trips(name):
    # Both directions interpolate the same strictly monotone fit, so N → PWM → N is exact
    # (1e-9 N: float round-off) over the whole range, and PWM → N → PWM is exact outside
    # the dead band (inside it every PWM means 0 N, which maps back to 1500 µs).
    curve = get_curve(name)
    thrust = np.linspace(-curve.max_reverse_N, curve.max_forward_N, 4001)
    np.testing.assert_allclose(curve.pwm_us_to_thrust(curve.thrust_to_pwm_us(thrust)), thrust, atol=1e-9)
    np.testing.assert_allclose(curve.normalised_to_thrust(curve.thrust_to_normalised(thrust)), thrust, atol=1e-9)
    low, high = curve.deadband_us
    pwm = np.concatenate([np.linspace(1100.0, low - 1e-3, 997), np.linspace(high + 1e-3, 1900.0, 997)])
    np.testing.assert_allclose(curve.thrust_to_pwm_us(curve.pwm_us_to_thrust(pwm)), pwm, atol=1e-6)
    assert curve.thrust_to_pwm_us(curve.pwm_us_to_thrust(1500.0)) == 1500.0


@pytest.mark.parametrize("name, bound", [("t200_12v", 0.0668), ("t200_16v", 0.0)])
def test_fit_stays_within_measurement_resolution(name, bound):
    # The isotonic fit pools each 12 V dip (0.126 N at 1104 µs, 0.133 N at 1896 µs, about
    # three force-sensor counts of 0.045 N) with its neighbour to their mean, so no fitted
    # value is farther than half the largest dip (0.0667 N) from a measurement; the 16 V
    # table is already monotone and is kept as measured (up to POOLED_SLOPE_N).
    curve = get_curve(name)
    assert isinstance(curve, TableCurve)
    error = np.abs(curve.pwm_us_to_thrust(curve.measured_pwm_us) - curve.measured_thrust_N)
    assert error.max() <= bound + 2 * curves.POOLED_SLOPE_N
    assert curve.fit_pwm_us[0] == 1100.0 and curve.fit_pwm_us[-1] == 1900.0


@pytest.mark.parametrize("name", ["linear", *T200])
def test_dronecan_raw_range_and_round_trip(name):
    # DroneCAN raw is an int in [−8191, 8191], 0 = stop; raw → N → raw is exact
    # outside the dead band (raw ↔ u is linear, u ↔ N is the exact monotone fit).
    curve = get_curve(name, max_forward_N=50.0, max_reverse_N=39.0) if name == "linear" else get_curve(name)
    rng = np.random.default_rng(7)
    thrust = rng.uniform(-3 * curve.max_reverse_N, 3 * curve.max_forward_N, 5000)
    raw = curve.thrust_to_dronecan_raw(thrust)
    assert raw.dtype.kind == "i" and raw.min() >= -8191 and raw.max() <= 8191
    assert raw.max() == 8191 and raw.min() == -8191  # clamped requests reach full scale
    counts = np.arange(-8191, 8192, 7)
    back = curve.thrust_to_dronecan_raw(curve.dronecan_raw_to_thrust(counts))
    low, high = getattr(curve, "deadband_us", (1500.0, 1500.0))
    outside = (1500 + 400 * counts / 8191 < low) | (1500 + 400 * counts / 8191 > high)
    np.testing.assert_array_equal(back[outside], counts[outside])
    np.testing.assert_array_equal(back[~outside], 0)


@pytest.mark.parametrize("name", ["linear", *T200])
def test_non_finite_maps_to_stop_and_scalars_stay_scalars(name):
    # NaN never reaches a wire: a non-finite thrust is sent as stop.
    curve = get_curve(name, max_forward_N=30.0, max_reverse_N=20.0)
    assert curve.thrust_to_pwm_us(float("nan")) == 1500.0
    assert curve.thrust_to_dronecan_raw(float("inf")) == 0
    assert curve.pwm_us_to_thrust(float("nan")) == 0.0
    assert isinstance(curve.thrust_to_pwm_us(1.0), float)
    assert isinstance(curve.thrust_to_dronecan_raw(1.0), int)
    assert curve.thrust_to_pwm_us(np.zeros((2, 3))).shape == (2, 3)


def test_thruster_limits_on_measured_curve():
    # A limit a little above the table's maximum (rounded, within the sensor's
    # resolution) is accepted and clamped to what the table produces; a limit the
    # thruster cannot reach is an error; a lower limit clamps commands below 1900 µs.
    curve = get_curve("t200_16v", max_forward_N=51.44, max_reverse_N=39.9)
    assert curve.max_forward_N == pytest.approx(51.436, abs=1e-3)
    with pytest.raises(CurveError, match="at most 51.436"):
        get_curve("t200_16v", max_forward_N=55.0)
    limited = get_curve("t200_16v", max_forward_N=20.0, max_reverse_N=10.0)
    assert limited.pwm_us_to_thrust(limited.thrust_to_pwm_us(100.0)) == pytest.approx(20.0)
    assert limited.pwm_us_to_thrust(limited.thrust_to_pwm_us(-100.0)) == pytest.approx(-10.0)


def _shipped_rows(name: str) -> dict[int, dict[str, float]]:
    with open(table_path(name), newline="", encoding="utf-8") as handle:
        return {int(float(r["pwm_us"])): {k: float(v) for k, v in r.items()} for r in csv.DictReader(handle)}


@pytest.mark.parametrize("name", T200)
def test_shipped_tables_hold_the_published_values(name):
    # Every column the project reads (thrust for the curve, rpm and current for the plant's ESC
    # telemetry) against the typed published values, to their rounding; thrust_n = kgf × 9.80665.
    rows = _shipped_rows(name)
    assert len(rows) == 201 and min(rows) == 1100 and max(rows) == 1900  # 4 µs steps
    for pwm, (kgf, rpm, current_A) in PUBLISHED_T200[name].items():
        row = rows[pwm]
        assert row["thrust_kgf"] == pytest.approx(kgf, abs=0.5e-4), pwm
        assert row["thrust_n"] == pytest.approx(row["thrust_kgf"] * KGF_N, rel=1e-12), pwm
        assert row["rpm"] == pytest.approx(rpm, abs=0.5) and row["current_a"] == pytest.approx(current_A, abs=0.005)


@pytest.mark.parametrize("name", T200)
def test_curve_reproduces_the_published_thrust(name):
    # The curve (loader, monotone fit, interpolation) gives the published force at the published
    # PWM, to the typed rounding (0.5e-4 kgf = 0.49 mN) plus the fit's POOLED_SLOPE_N steps.
    curve = get_curve(name)
    for pwm, (kgf, _, _) in PUBLISHED_T200[name].items():
        if (name, pwm) in POOLED:
            continue
        assert curve.pwm_us_to_thrust(float(pwm)) == pytest.approx(kgf * KGF_N, abs=0.5e-4 * KGF_N + 1e-5), pwm
        if kgf != 0.0:  # outside the dead band the inverse lands back on the published PWM
            assert curve.thrust_to_pwm_us(curve.pwm_us_to_thrust(float(pwm))) == pytest.approx(pwm, abs=1e-6)


def test_tables_are_shipped_in_the_package():
    # The installed package reads its own copies (package data), nothing outside it.
    package_dir = Path(curves.__file__).resolve().parent
    for name in TABLE_CURVE_NAMES:
        assert table_path(name).parent == package_dir / "data" and table_path(name).is_file()
    with pytest.raises(CurveError, match="not a measured curve"):
        table_path("linear")
