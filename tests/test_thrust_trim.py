"""The trim (mixers.allocation.trim_thrust_N): one definition, used by the controller's flying start and the plant.

Oracles: the physics of the shipped layouts (four identical vertical thrusters placed symmetrically about
the centre of gravity share the net weight equally, the horizontal ones are idle), the wrench the trim
must produce, and a second least-squares formulation (``numpy.linalg.lstsq``) for an asymmetric plant.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from auv.config import load_vehicle
from autopilot.loop.thrust import hover_trim_N
from hil_plant.physics.thrusters import ThrusterBank
from mixers.allocation import Allocator, hover_wrench, trim_thrust_N
from mixers.geometry import CONTROLLED_DOF, effectiveness_matrix

VEHICLES = ["paper", "bluerov"]


def _vertical(thrusters) -> np.ndarray:
    return np.array([abs(t.axis[2]) == 1.0 for t in thrusters])


@pytest.mark.parametrize("name", VEHICLES)
def test_hover_trim_shares_the_net_weight_over_the_vertical_thrusters(name):
    # 2 + 4 layout: the four vertical thrusters (axis ±z) sit symmetrically about the CG, so the
    # minimum-norm thrust holding the net weight is W/4 on each (sign along its axis) and 0 on the others.
    veh = load_vehicle(name)
    f = hover_trim_N(veh)
    vertical = _vertical(veh.thrusters)
    assert vertical.sum() == 4
    axis_z = np.array([t.axis[2] for t in veh.thrusters])
    np.testing.assert_allclose(f[vertical] * axis_z[vertical], -veh.net_weight_N / 4, rtol=1e-12)
    np.testing.assert_allclose(f[~vertical], 0.0, atol=1e-12)
    # ... and it produces exactly the hover wrench: Z = −W (FRD z is down), everything else 0.
    np.testing.assert_allclose(effectiveness_matrix(veh.thrusters) @ f, [0, 0, -veh.net_weight_N, 0, 0, 0],
                               atol=1e-9)


@pytest.mark.parametrize("name", VEHICLES)
def test_the_controller_and_the_plant_start_from_the_same_trim(name):
    # One definition: the autopilot's flying start and the plant's bank (nominal gains) give the same bits.
    veh = load_vehicle(name)
    bank = ThrusterBank(veh.thrusters)
    f = bank.trim(hover_wrench(veh.net_weight_N))
    assert np.array_equal(hover_trim_N(veh), f)
    assert np.array_equal(bank.thrust_N, f) and np.array_equal(bank.target_N, f)
    assert bank.thrust_N is not f and bank.target_N is not bank.thrust_N  # copies: stepping the lag keeps f


def test_a_weak_thruster_is_trimmed_with_the_plant_gains():
    # The plant's gains scale each thruster's force: the trim still produces the hover wrench with the
    # weak thruster, as the minimum-norm least-squares solution computed a second way (lstsq).
    veh = load_vehicle("paper")
    gains = np.ones(len(veh.thrusters))
    gains[np.flatnonzero(_vertical(veh.thrusters))[0]] = 0.5
    wrench = hover_wrench(veh.net_weight_N)
    f = ThrusterBank(veh.thrusters, gains).trim(wrench)
    E = effectiveness_matrix(veh.thrusters) * gains
    np.testing.assert_allclose(E @ f, wrench, atol=1e-9)
    np.testing.assert_allclose(f, np.linalg.lstsq(E, wrench, rcond=None)[0], atol=1e-9)
    assert not np.allclose(f, hover_trim_N(veh), atol=1.0)  # the nominal trim would not hold it


def test_trim_is_clipped_to_each_thrusters_limits():
    # Asking for more than the thrusters can give: every thrust within its own asymmetric limits,
    # the vertical ones at the reverse limit (the request pushes up, along −z, beyond it).
    veh = load_vehicle("bluerov")
    f = trim_thrust_N(veh.thrusters, hover_wrench(1e4))
    lower = -np.array([t.max_reverse_N for t in veh.thrusters])
    upper = np.array([t.max_forward_N for t in veh.thrusters])
    assert np.all(f >= lower) and np.all(f <= upper)
    vertical = _vertical(veh.thrusters)
    axis_z = np.array([t.axis[2] for t in veh.thrusters])
    at_limit = np.where(axis_z[vertical] > 0, lower[vertical], upper[vertical])
    np.testing.assert_array_equal(f[vertical], at_limit)


@pytest.mark.parametrize("name", VEHICLES)
def test_the_allocator_allocates_the_hover_wrench_to_the_trim(name):
    # The allocator's unsaturated solution of the same request (controlled rows X, Z, K, M, N) is the
    # same least-squares thrust: no sway row is reachable on these layouts, so dropping it changes
    # nothing but rounding. Measured: 1.8e-13 N (paper, 120 N per thruster), 7e-16 N (bluerov);
    # bound 1e-12 N.
    veh = load_vehicle(name)
    assert np.all(effectiveness_matrix(veh.thrusters)[1] == 0.0)  # Y row: no thruster reaches sway
    res = Allocator(veh.thrusters).allocate(hover_wrench(veh.net_weight_N)[list(CONTROLLED_DOF)])
    assert res.feasible and not res.saturated.any()
    np.testing.assert_allclose(res.thrust_N, hover_trim_N(veh), rtol=0, atol=1e-12)


def test_trim_ignores_nothing_of_the_geometry():
    # Moving one vertical thruster aft breaks the symmetry: the trim must change so that the pitch
    # moment stays zero (the wrench equation, not the equal share, is what the trim satisfies).
    veh = load_vehicle("paper")
    j = int(np.flatnonzero(_vertical(veh.thrusters))[0])
    moved = list(veh.thrusters)
    moved[j] = dataclasses.replace(moved[j], position_m=moved[j].position_m + np.array([-0.1, 0.0, 0.0]))
    f = trim_thrust_N(moved, hover_wrench(veh.net_weight_N))
    np.testing.assert_allclose(effectiveness_matrix(moved) @ f, hover_wrench(veh.net_weight_N), atol=1e-9)
    assert not np.allclose(f, hover_trim_N(veh), atol=1e-3)
