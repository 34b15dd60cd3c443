"""A vehicle file names its own thrust curve: a CSV beside it, or T = k u|u| outside a dead band, tabulated.

Oracles: the formula written out here (not the module's), the CSV's own rows, the shipped T200 16 V curve
(the same table read as a vehicle file's), and the interpolation-error bound h² T''/8 derived by hand.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from auv.config import load_vehicle
from auv.config.validate import ConfigError
from mixers.curves import (
    EDGE_STEP_US,
    MONOTONE_TOLERANCE,
    TableCurve,
    curve_groups,
    curve_of,
    get_curve,
    quadratic_points,
    quadratic_tabulation_error_N,
    table_path,
)

ROOT = Path(__file__).resolve().parents[1]
BLUEROV = (ROOT / "auv" / "config" / "vehicles" / "bluerov.toml").read_text()

K_F, K_R, DB = 50.0, 40.0, 25.0  # N, N, µs


def formula(pwm_us, k_f=K_F, k_r=K_R, db=DB):
    """T = k u |u| for |pwm − 1500| > db, u = (pwm − 1500)/400; 0 inside (written here, independent of mixers)."""
    out = []
    for p in np.atleast_1d(pwm_us):
        u = min(1.0, max(-1.0, (p - 1500.0) / 400.0))
        out.append(0.0 if abs(p - 1500.0) <= db else (k_f if u > 0 else k_r) * u * abs(u))
    return np.array(out)


def _vehicle(tmp_path: Path, curves: str, surge_curve: str = "quad", limits: bool = False,
             name: str = "custom.toml") -> Path:
    """bluerov.toml with ``curves`` prepended to its thrusters and the two surge thrusters on ``surge_curve``
    (their limits left out unless ``limits``)."""
    head, *thrusters = BLUEROV.split("[[thrusters]]")
    for i in (0, 1):
        thrusters[i] = thrusters[i].replace('curve = "t200_16v"', f'curve = "{surge_curve}"')
        if not limits:
            thrusters[i] = thrusters[i].replace("max_forward_N = 51.4\n", "").replace("max_reverse_N = 39.9\n", "")
    text = head + curves + "\n[[thrusters]]" + "[[thrusters]]".join(thrusters)
    path = tmp_path / name
    path.write_text(text)
    return path


QUAD = f'[curves.quad]\nkind = "quadratic"\nk_forward_N = {K_F}\nk_reverse_N = {K_R}\ndeadband_us = {DB}\n'


def _write_csv(path: Path, pwm, thrust) -> None:
    path.write_text("pwm_us,thrust_n\n" + "".join(f"{float(p)!r},{float(f)!r}\n" for p, f in zip(pwm, thrust)))


# ------------------------------------------------------------------------------ the parametric curve

def test_tabulated_quadratic_is_within_the_stated_error_of_the_formula_off_grid():
    points = quadratic_points(K_F, K_R, DB)
    curve = TableCurve.from_points("quad", points)
    bound = quadratic_tabulation_error_N(K_F, K_R)
    # The bound by hand: h² T''/8 with T'' = 2k/400² per µs², h = 1 µs, k the larger gain.
    assert bound == pytest.approx(K_F / (4 * 400.0 ** 2), rel=1e-12) and points.tabulation_error_N == bound
    rng = np.random.default_rng(15)
    pwm = rng.uniform(1100.0, 1900.0, 20000)
    edges = np.array([1500.0 - DB, 1500.0 + DB])
    pwm = pwm[np.min(np.abs(pwm[:, None] - edges[None, :]), axis=1) > EDGE_STEP_US]  # the formula jumps there
    err = np.abs(curve.pwm_us_to_thrust(pwm) - formula(pwm))
    # Measured: 7.8e-5 N at most (the midpoint value of the bound, 7.8125e-5 N); the bound can only be met
    # from below, and a table on a coarser grid or with the wrong gain would be far above it.
    assert err.max() <= bound * (1 + 1e-9)
    assert err.max() >= 0.9 * bound  # the stated error is the real one, not a loose cap
    # On the table's own points it is the formula exactly.
    np.testing.assert_array_equal(np.array(points.thrust_N), formula(np.array(points.pwm_us)))


def test_quadratic_dead_band_edge_and_ends():
    curve = TableCurve.from_points("quad", quadratic_points(K_F, K_R, DB))
    assert curve.deadband_us == (1500.0 - DB, 1500.0 + DB)
    inside = np.linspace(1500.0 - DB, 1500.0 + DB, 101)
    assert np.all(curve.pwm_us_to_thrust(inside) == 0.0)
    # Just past the edge, the formula's jump to k u_db² = 0.195 N (as the T200's 0 → 0.40 N at 1528 → 1532 µs).
    for p in (1500.0 + DB + EDGE_STEP_US, 1500.0 - DB - EDGE_STEP_US):
        assert curve.pwm_us_to_thrust(p) == pytest.approx(formula(p)[0], abs=1e-12)
    assert abs(curve.pwm_us_to_thrust(1500.0 + DB + EDGE_STEP_US) - K_F * (DB / 400.0) ** 2) < 1e-4
    assert curve.pwm_us_to_thrust(1900.0) == K_F and curve.pwm_us_to_thrust(1100.0) == -K_R
    # Limits default from the curve.
    assert (curve.max_forward_N, curve.max_reverse_N) == (K_F, K_R)
    # No dead band: still a table (zero only at 1500 µs), strictly monotone either side.
    c0 = TableCurve.from_points("q0", quadratic_points(K_F, K_R, 0.0))
    assert c0.deadband_us == (1500.0, 1500.0) and c0.pwm_us_to_thrust(1501.0) == pytest.approx(K_F / 400.0 ** 2)


def test_quadratic_round_trips_thrust_pwm_thrust_and_pwm_thrust_pwm():
    curve = TableCurve.from_points("quad", quadratic_points(K_F, K_R, DB))
    rng = np.random.default_rng(7)
    thrust = rng.uniform(-K_R, K_F, 5000)
    back = curve.pwm_us_to_thrust(curve.thrust_to_pwm_us(thrust))
    # Measured: 2.1e-11 N (the two directions interpolate the same points, 1 µs apart); bound 1e-9 N.
    assert np.max(np.abs(back - thrust)) < 1e-9
    # Through the normalised command as the routes use it.
    back_u = curve.normalised_to_thrust(curve.thrust_to_normalised(thrust))
    assert np.max(np.abs(back_u - thrust)) < 1e-9
    # PWM outside the dead band → thrust → PWM (measured 0 µs); and the inverse of the formula there.
    pwm = np.concatenate([rng.uniform(1100.0, 1500.0 - DB - 0.5, 2000), rng.uniform(1500.0 + DB + 0.5, 1900.0, 2000)])
    assert np.max(np.abs(curve.thrust_to_pwm_us(curve.pwm_us_to_thrust(pwm)) - pwm)) < 1e-9
    f = formula(pwm)
    exact = 1500.0 + 400.0 * np.sign(f) * np.sqrt(np.abs(f) / np.where(f > 0, K_F, K_R))
    # Away from the edge the slope is at least dT/dp = 2 k u_db/400 ≥ 0.0125 N/µs, so a thrust error within the
    # tabulation bound moves the PWM by at most bound / slope (6.1e-3 µs; measured 4.9e-3 µs).
    slope_min = 2 * min(K_F, K_R) * ((DB + 0.5) / 400.0) / 400.0
    assert np.max(np.abs(curve.thrust_to_pwm_us(f) - exact)) <= quadratic_tabulation_error_N(K_F, K_R) / slope_min


# ------------------------------------------------------------------------------ through the vehicle file

def test_vehicle_file_quadratic_and_csv_curves(tmp_path):
    t200 = get_curve("t200_16v")
    _write_csv(tmp_path / "meas.csv", t200.measured_pwm_us, t200.measured_thrust_N)
    curves = QUAD + '\n[curves.meas]\ncsv = "meas.csv"\n'
    path = _vehicle(tmp_path, curves)
    text = path.read_text().replace('curve = "t200_16v"', 'curve = "meas"', 1)  # the first heave thruster
    path.write_text(text)
    veh = load_vehicle(str(path))
    surge, heave = veh.thrusters[0], veh.thrusters[2]
    assert surge.curve == "quad" and (surge.max_forward_N, surge.max_reverse_N) == (K_F, K_R)  # from the curve
    assert heave.curve == "meas" and heave.max_forward_N == 51.4  # a limit given is kept as written
    assert veh.curve_files == (str((tmp_path / "meas.csv").resolve()),)
    assert [name for name, _ in veh.curves] == ["quad", "meas"]
    for t in veh.thrusters:
        assert isinstance(curve_of(t), TableCurve)  # every consumer sees a table
    # The CSV curve against its own rows, and equal to the built-in curve read from the same table.
    meas = curve_of(heave)
    np.testing.assert_array_equal(meas.pwm_us_to_thrust(t200.measured_pwm_us), t200.measured_thrust_N)
    grid = np.linspace(1100.0, 1900.0, 4001)
    np.testing.assert_array_equal(meas.pwm_us_to_thrust(grid), t200.pwm_us_to_thrust(grid))
    mid = 0.5 * (t200.measured_pwm_us[:-1] + t200.measured_pwm_us[1:])
    np.testing.assert_allclose(meas.pwm_us_to_thrust(mid),
                               0.5 * (t200.measured_thrust_N[:-1] + t200.measured_thrust_N[1:]), atol=1e-12)
    thrust = np.random.default_rng(3).uniform(-39.9, 51.4, 3000)  # measured 3.6e-14 N
    assert np.max(np.abs(meas.pwm_us_to_thrust(meas.thrust_to_pwm_us(thrust)) - thrust)) < 1e-9
    # Grouped by curve and limits: quad (2), meas (1), t200_16v (3).
    groups = curve_groups(veh.thrusters)
    assert [g.index.tolist() for g in groups] == [[0, 1], [2], [3, 4, 5]]


def test_a_vehicle_with_its_own_curves_flies(tmp_path):
    """The plant's thrusters, the mixer, the lag compensation and the routes' limits all take the table."""
    from autopilot.sim.offline import simulate

    veh = load_vehicle(str(_vehicle(tmp_path, QUAD)))
    res = simulate("bluerov-helix", "mlnn", vehicle=veh, duration_s=10.0, actuators="thrusters").summary()
    # Measured: 0.0657 m over the last 5 s, as with bluerov's own T200s (0.0657 m); bound 0.2 m (three times the
    # loop's 0.066 m floor M ρ1/λ1).
    assert res["diverged_at_s"] is None and res["max_pos_err_last_half_m"] < 0.2
    assert max(res["max_abs_thrust_N"][:2]) <= K_F


def test_a_demo_with_a_csv_curve_replays_from_its_run_directory(tmp_path):
    """The run directory holds the vehicle file's CSV beside its copy (at the path the file names), so replay,
    which loads the copy, reads the same curve: bit for bit, with the original CSV gone."""
    import json

    from autopilot.replay.run import replay_run
    from autopilot.sim.demo import Demo, DemoOptions

    t200 = get_curve("t200_16v")
    (tmp_path / "curves").mkdir()
    _write_csv(tmp_path / "curves" / "meas.csv", t200.measured_pwm_us, t200.measured_thrust_N)
    path = _vehicle(tmp_path, '[curves.meas]\ncsv = "curves/meas.csv"\n', surge_curve="meas")
    run = tmp_path / "run"
    Demo(DemoOptions(scenario="bluerov-helix", vehicle=str(path), duration_s=2.0, run_dir=str(run))).run()
    assert (run / "curves" / "meas.csv").read_bytes() == (tmp_path / "curves" / "meas.csv").read_bytes()
    assert json.loads((run / "config.json").read_text())["vehicle_curve_files"] == ["curves/meas.csv"]
    (tmp_path / "curves" / "meas.csv").unlink()
    r = replay_run(run).result
    assert r["first_divergence"] is None and r["identical"] == r["compared"] >= 190, r


# ------------------------------------------------------------------------------ errors

def _error(path: Path) -> str:
    with pytest.raises(ConfigError) as info:
        load_vehicle(str(path))
    return str(info.value)


def test_missing_csv_names_the_file_the_field_and_the_fix(tmp_path):
    msg = _error(_vehicle(tmp_path, '[curves.quad]\ncsv = "nowhere/my_thruster.csv"\n'))
    assert str(tmp_path / "custom.toml") in msg and "curves.quad.csv" in msg
    assert "no such file" in msg and "relative to this file" in msg


def test_non_monotone_table_is_refused(tmp_path):
    pwm = [1100, 1200, 1300, 1400, 1500, 1600, 1700, 1800, 1900]
    thrust = [-30, -20, -10, -4, 0, 5, 12, 8, 30]  # 12 → 8 N at 1700 → 1800 µs: 2 N moved, > 1 % of 30 N
    _write_csv(tmp_path / "bad.csv", pwm, thrust)
    msg = _error(_vehicle(tmp_path, '[curves.quad]\ncsv = "bad.csv"\n'))
    assert "curves.quad.csv" in msg and "not monotone" in msg and "1700" in msg and "check the sign" in msg
    # A dip the fit moves by less than the tolerance is pooled, as the T200 12 V table's 0.13 N dips are.
    small = list(thrust)
    small[6], small[7] = 12.0, 12.0 - 0.5 * MONOTONE_TOLERANCE * 30  # moved by a quarter of the tolerance
    _write_csv(tmp_path / "ok.csv", pwm, small)
    load_vehicle(str(_vehicle(tmp_path, '[curves.quad]\ncsv = "ok.csv"\n', name="ok.toml")))


def test_short_or_malformed_tables_are_refused(tmp_path):
    _write_csv(tmp_path / "short.csv", [1100, 1500, 1900], [-30, 0, 30])
    msg = _error(_vehicle(tmp_path, '[curves.quad]\ncsv = "short.csv"\n'))
    assert "curves.quad.csv" in msg and "too short" in msg and "at least 5" in msg
    _write_csv(tmp_path / "wide.csv", [1000, 1200, 1500, 1800, 2000], [-30, -10, 0, 10, 30])
    assert "outside 1100–1900" in _error(_vehicle(tmp_path, '[curves.quad]\ncsv = "wide.csv"\n', name="w.toml"))
    _write_csv(tmp_path / "flipped.csv", [1100, 1300, 1500, 1700, 1900], [30, 10, 0, -10, -30])
    msg = _error(_vehicle(tmp_path, '[curves.quad]\ncsv = "flipped.csv"\n', name="f.toml"))
    assert "forward thrust for PWM above 1500" in msg
    (tmp_path / "cols.csv").write_text("pwm,thrust\n1100,-3\n")
    msg = _error(_vehicle(tmp_path, '[curves.quad]\ncsv = "cols.csv"\n', name="c.toml"))
    assert "cols.csv" in msg and "pwm_us and thrust_n" in msg


@pytest.mark.parametrize("field, value, words", [
    ("k_reverse_N", -40.0, "drop the minus sign"),
    ("k_forward_N", 0.0, "must be a finite number > 0"),
    ("deadband_us", 250.0, "within [0, 200]"),
])
def test_bad_parameters_name_the_field(tmp_path, field, value, words):
    text = QUAD.replace(f"{field} = {dict(k_forward_N=K_F, k_reverse_N=K_R, deadband_us=DB)[field]}",
                        f"{field} = {value}")
    msg = _error(_vehicle(tmp_path, text))
    assert "curves.quad" in msg and field in msg and words in msg


def test_names_and_limits_are_checked(tmp_path):
    msg = _error(_vehicle(tmp_path, QUAD, surge_curve="quadd"))
    assert "thrusters[0].curve" in msg and "quadd" in msg and "this file's [curves] tables: quad" in msg
    msg = _error(_vehicle(tmp_path, QUAD.replace("[curves.quad]", "[curves.t200_16v]"), surge_curve="t200_16v",
                          name="s.toml"))
    assert "curves.t200_16v" in msg and "built-in curve" in msg
    msg = _error(_vehicle(tmp_path, QUAD, surge_curve="linear", name="l.toml"))
    assert "thrusters[0].max_forward_N" in msg and "linear curve has no limits of its own" in msg
    msg = _error(_vehicle(tmp_path, QUAD, limits=True, name="lim.toml"))  # 51.4 N asked of a 50 N curve
    assert "thrusters[0].max_forward_N/max_reverse_N" in msg and "at most 50.000 N" in msg
    msg = _error(_vehicle(tmp_path, '[curves.quad]\nkind = "quadratic"\nk_forward_N = 5\nk_reverse_N = 4\ngain = 1\n',
                          name="u.toml"))
    assert "curves.quad.gain" in msg and "unknown field" in msg
    msg = _error(_vehicle(tmp_path, '[curves.quad]\ndeadband_us = 3\n', name="k.toml"))
    assert "curves.quad.csv" in msg and 'kind = "quadratic"' in msg


def test_a_built_in_t200_thruster_may_leave_its_limits_out(tmp_path):
    path = _vehicle(tmp_path, "", surge_curve="t200_16v")
    veh = load_vehicle(str(path))
    cap = TableCurve.from_csv("t200_16v", table_path("t200_16v"))
    assert veh.thrusters[0].max_forward_N == cap.capability_forward_N
    assert veh.thrusters[0].max_reverse_N == cap.capability_reverse_N
    assert veh.thrusters[2].max_forward_N == 51.4 and veh.curves == () and veh.curve_files == ()
    assert math.isclose(cap.capability_forward_N, 51.436, abs_tol=1e-3)
