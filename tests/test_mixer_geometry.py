"""Thruster geometry: parsing, effectiveness matrix signs, and the mixer CLI.

Frames: body FRD (x forward, y starboard, z down), world NED. Moments are
τ_moment = r × F = (y Fz − z Fy, z Fx − x Fz, x Fy − y Fx) = [K, M, N].
"""

from __future__ import annotations

import copy
import dataclasses
import json
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from mixers.curves import CURVE_NAMES
from mixers.geometry import (
    CONTROLLED_DOF,
    CONTROLLED_LABELS,
    ThrusterConfigError,
    controlled_matrix,
    effectiveness_matrix,
    parse_thrusters,
    select_controlled,
)

REPO = Path(__file__).resolve().parents[1]
VEHICLES = REPO / "auv/config/vehicles"


def load_tables(name: str) -> tuple[list[dict], str]:
    path = VEHICLES / f"{name}.toml"
    with open(path, "rb") as handle:
        return tomllib.load(handle)["thrusters"], str(path)


def thrusters_of(name: str):
    tables, source = load_tables(name)
    return parse_thrusters(tables, source=source)


def wrench_of(name: str, thrust_N: dict[str, float]) -> np.ndarray:
    """6-DOF wrench [X, Y, Z, K, M, N] from named thrusts (others 0)."""
    thrusters = thrusters_of(name)
    f = np.array([thrust_N.get(t.name, 0.0) for t in thrusters])
    return effectiveness_matrix(thrusters) @ f


# --- effectiveness matrix -------------------------------------------------------

def test_paper_effectiveness_matches_hand_derivation():
    # Hand derivation, column j = [a ; r × a], r × a = (y az − z ay, z ax − x az, x ay − y ax):
    # surge_port      r = (0, −0.30, 0), a = +x: X = 1, K = 0, M = z·1 = 0, N = −y·1 = +0.30
    # surge_starboard r = (0, +0.30, 0), a = +x: X = 1,                      N = −0.30
    # heave_front_port      r = (+0.45, −0.25, 0), a = +z: Z = 1, K = y = −0.25, M = −x = −0.45, N = 0
    # heave_front_starboard r = (+0.45, +0.25, 0), a = +z: Z = 1, K = +0.25, M = −0.45
    # heave_rear_port       r = (−0.45, −0.25, 0), a = +z: Z = 1, K = −0.25, M = +0.45
    # heave_rear_starboard  r = (−0.45, +0.25, 0), a = +z: Z = 1, K = +0.25, M = +0.45
    # Y is zero everywhere: no thruster acts along y (sway is unactuated).
    expected = np.array([
        #  sp     ss     hfp    hfs    hrp    hrs
        [1.00,  1.00,  0.00,  0.00,  0.00,  0.00],   # X
        [0.00,  0.00,  0.00,  0.00,  0.00,  0.00],   # Y
        [0.00,  0.00,  1.00,  1.00,  1.00,  1.00],   # Z
        [0.00,  0.00, -0.25,  0.25, -0.25,  0.25],   # K
        [0.00,  0.00, -0.45, -0.45,  0.45,  0.45],   # M
        [0.30, -0.30,  0.00,  0.00,  0.00,  0.00],   # N
    ])
    np.testing.assert_allclose(effectiveness_matrix(thrusters_of("paper")), expected, atol=1e-15)


def test_controlled_rows_are_x_z_k_m_n_and_full_rank():
    # Sway is unactuated on the 2 + 4 layout, so the controlled wrench drops Y and the
    # remaining 5 DOFs must be independently producible (rank 5) on both vehicles.
    assert CONTROLLED_DOF == (0, 2, 3, 4, 5)
    assert CONTROLLED_LABELS == ("X", "Z", "K", "M", "N")
    for name in ("paper", "bluerov"):
        thrusters = thrusters_of(name)
        matrix = effectiveness_matrix(thrusters)
        b = controlled_matrix(thrusters)
        np.testing.assert_array_equal(b, matrix[[0, 2, 3, 4, 5]])
        np.testing.assert_array_equal(select_controlled(matrix[:, 0]), matrix[[0, 2, 3, 4, 5], 0])
        assert np.linalg.matrix_rank(b) == 5
    with pytest.raises(ValueError, match="6 rows"):
        select_controlled(np.zeros((5, 3)))


def test_positive_surge_thrust_gives_positive_x():
    # Both surge thrusters pushing along +x (body forward) accelerate the vehicle forward:
    # X > 0 and, being symmetric about the centre line, no yaw moment.
    tau = wrench_of("paper", {"surge_port": 10.0, "surge_starboard": 10.0})
    np.testing.assert_allclose(tau, [20.0, 0, 0, 0, 0, 0], atol=1e-12)


def test_port_forward_starboard_back_yaws_to_starboard():
    # N = x Fy − y Fx; port thruster (y < 0) forward gives N = +0.30·F, starboard (y > 0)
    # backward gives N = −0.30·(−F) = +0.30·F: positive yaw in FRD turns the nose to starboard.
    tau = wrench_of("paper", {"surge_port": 10.0, "surge_starboard": -10.0})
    np.testing.assert_allclose(tau, [0, 0, 0, 0, 0, 6.0], atol=1e-12)


def test_positive_heave_thrust_pushes_down():
    # Heave axes are +z body (down); with the vehicle level, body z = NED down, so a
    # positive heave command pushes the vehicle deeper, with no net moment.
    tau = wrench_of("paper", {n: 5.0 for n in ("heave_front_port", "heave_front_starboard",
                                               "heave_rear_port", "heave_rear_starboard")})
    np.testing.assert_allclose(tau, [0, 0, 20.0, 0, 0, 0], atol=1e-12)


def test_front_heave_down_pitches_nose_down():
    # M = z Fx − x Fz; front thrusters (x = +0.45) pushing down (+Fz) give M < 0:
    # negative pitch in FRD is nose down, as pushing the bow down must do.
    tau = wrench_of("paper", {"heave_front_port": 10.0, "heave_front_starboard": 10.0})
    np.testing.assert_allclose(tau, [0, 0, 20.0, 0, -9.0, 0], atol=1e-12)


def test_starboard_heave_down_rolls_starboard_down():
    # K = y Fz − z Fy; starboard thrusters (y = +0.25) pushing down give K > 0:
    # positive roll in FRD lowers the starboard side.
    tau = wrench_of("paper", {"heave_front_starboard": 10.0, "heave_rear_starboard": 10.0})
    np.testing.assert_allclose(tau, [0, 0, 20.0, 5.0, 0, 0], atol=1e-12)


def test_tilted_thruster_moment_is_position_cross_axis():
    # A thruster at r = (0.5, 0.2, 0.1) tilted 30° down from +x: a = (cos30, 0, sin30).
    # r × a = (0.2·sin30 − 0.1·0, 0.1·cos30 − 0.5·sin30, 0.5·0 − 0.2·cos30).
    c, s = np.cos(np.pi / 6), np.sin(np.pi / 6)
    tables, _ = load_tables("paper")
    tables = copy.deepcopy(tables[:1])
    tables[0].update(position_m=[0.5, 0.2, 0.1], axis=[c, 0.0, s])
    column = effectiveness_matrix(parse_thrusters(tables, source="tilted.toml"))[:, 0]
    np.testing.assert_allclose(column, [c, 0, s, 0.2 * s, 0.1 * c - 0.5 * s, -0.2 * c], atol=1e-15)


# --- parsing -----------------------------------------------------------------------

def test_parse_paper_fields():
    thrusters = thrusters_of("paper")
    assert [t.name for t in thrusters][:2] == ["surge_port", "surge_starboard"]
    first = thrusters[0]
    assert (first.channel, first.esc_index, first.curve) == (1, 0, "linear")
    assert first.max_forward_N == 250.0 and first.max_reverse_N == 250.0
    assert first.time_constant_s == pytest.approx(0.05)
    with pytest.raises(dataclasses.FrozenInstanceError):
        first.channel = 3  # type: ignore[misc]
    with pytest.raises(ValueError):
        first.axis[0] = 2.0  # arrays are read-only: the record cannot drift after validation
    assert thrusters == thrusters_of("paper") and len(set(thrusters)) == 6  # value equality, hashable


def test_axis_within_tolerance_is_normalised():
    # A unit axis written with rounding (norm 1 + 5e-7) is accepted and made exactly unit.
    tables, _ = load_tables("paper")
    tables = copy.deepcopy(tables)
    tables[2]["axis"] = [0.0, 0.0, 1.0 + 5e-7]
    axis = parse_thrusters(tables, source="x.toml")[2].axis
    assert np.linalg.norm(axis) == pytest.approx(1.0, abs=1e-15)


BAD_FIELDS = [
    # (thruster index, field, bad value, text the message must contain)
    (2, "axis", [1.0, 0.0, 1.0], "unit vector"),
    (2, "axis", [0.0, 0.0], "3 finite numbers"),
    (1, "position_m", [0.0, float("nan"), 0.0], "3 finite numbers"),
    (0, "max_forward_N", 0.0, "> 0"),
    (3, "max_reverse_N", -250.0, "magnitude"),
    (4, "channel", 0, ">= 1"),
    (4, "channel", 1.5, "integer"),
    (5, "esc_index", -1, ">= 0"),
    (1, "time_constant_s", -0.1, ">= 0"),
    (0, "name", "", "non-empty"),
    (0, "curve", "t300", ", ".join(CURVE_NAMES)),
]


@pytest.mark.parametrize("index, field, value, text", BAD_FIELDS)
def test_bad_field_is_named_with_file(index, field, value, text):
    tables, _ = load_tables("paper")
    tables = copy.deepcopy(tables)
    tables[index][field] = value
    with pytest.raises(ThrusterConfigError) as info:
        parse_thrusters(tables, source="vehicles/bad.toml")
    message = str(info.value)
    assert message.startswith("vehicles/bad.toml: ")
    assert f"thrusters[{index}].{field}" in message
    assert text in message
    assert info.value.field == f"thrusters[{index}].{field}"


@pytest.mark.parametrize("field", ["name", "channel", "esc_index"])
def test_duplicates_rejected(field):
    tables, _ = load_tables("paper")
    tables = copy.deepcopy(tables)
    tables[3][field] = tables[1][field]
    with pytest.raises(ThrusterConfigError, match=rf"dup\.toml: thrusters\[3\]\.{field} .*thrusters\[1\]"):
        parse_thrusters(tables, source="dup.toml")


def test_unknown_missing_and_empty():
    tables, _ = load_tables("paper")
    typo = copy.deepcopy(tables)
    typo[0]["max_foward_N"] = typo[0].pop("max_forward_N")
    with pytest.raises(ThrusterConfigError, match=r"thrusters\[0\]\.max_foward_N.*unknown field"):
        parse_thrusters(typo, source="a.toml")
    missing = copy.deepcopy(tables)
    del missing[1]["curve"]
    with pytest.raises(ThrusterConfigError, match=r"thrusters\[1\]\.curve.*missing"):
        parse_thrusters(missing, source="a.toml")
    with pytest.raises(ThrusterConfigError, match=r"a\.toml: thrusters = None"):
        parse_thrusters(None, source="a.toml")


def test_limit_beyond_measured_curve_rejected():
    # A T200 at 16 V produces at most 51.44 N: a 60 N limit would command thrust the
    # thruster cannot give, so it is a configuration error, not a silent clamp.
    tables, _ = load_tables("bluerov")
    tables = copy.deepcopy(tables)
    tables[0]["max_forward_N"] = 60.0
    with pytest.raises(ThrusterConfigError, match=r"thrusters\[0\]\.max_forward_N.*51\.4"):
        parse_thrusters(tables, source="b.toml")


# --- CLI ----------------------------------------------------------------------------

def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(REPO / "tools/mixer.py"), *args],
                          capture_output=True, text=True, timeout=60, cwd=REPO)


def test_cli_json_paper_rank_and_reach():
    done = run_cli("paper", "--json")
    assert done.returncode == 0, done.stderr
    data = json.loads(done.stdout)
    assert data["controlled"]["rank"] == 5
    assert data["effectiveness"]["rank"] == 5  # the Y row is zero
    assert data["warnings"] == []
    assert np.shape(data["allocation"]["matrix"]) == (6, 5)
    # Reach along one axis with the other four held at 0, all limits ±250 N:
    # X: both surge at +250 → 500 N; Z: four heave at +250 → 1000 N;
    # K: starboard heave +250, port −250 → 4·0.25·250 = 250 N·m (Z = M = 0);
    # M: rear +250, front −250 → 4·0.45·250 = 450 N·m; N: port +250, starboard −250 → 2·0.3·250 = 150 N·m.
    expected = {"X": 500.0, "Z": 1000.0, "K": 250.0, "M": 450.0, "N": 150.0}
    for label, value in expected.items():
        assert data["reachable"][label]["positive"] == pytest.approx(value, rel=1e-6)
        assert data["reachable"][label]["negative"] == pytest.approx(-value, rel=1e-6)


def test_cli_text_and_bad_file(tmp_path):
    done = run_cli("bluerov")
    assert done.returncode == 0, done.stderr
    assert "rank 5" in done.stdout and "heave_rear_starboard" in done.stdout
    text = (VEHICLES / "paper.toml").read_text().replace("axis = [0.0, 0.0, 1.0]", "axis = [0.0, 0.0, 2.0]", 1)
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    done = run_cli(str(bad))
    assert done.returncode == 2
    assert str(bad) in done.stderr and "thrusters[2].axis" in done.stderr
    done = run_cli("no_such_vehicle")
    assert done.returncode == 2 and "no_such_vehicle.toml" in done.stderr
