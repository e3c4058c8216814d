"""The power-network observers and passivity controllers: counters, bounds, conservatism."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robo_teleop.core.teleop.passivity import (
    AdmittancePassivityController,
    ImpedancePassivityController,
    PortEnergy,
)

DT = 1e-3
TOL = 1e-12
component = st.floats(-5.0, 5.0)
vector = st.lists(component, min_size=3, max_size=3).map(np.array)
steps = st.lists(st.tuples(vector, vector, st.floats(0.0, 2e-3), st.booleans()),
                 min_size=1, max_size=60)


@given(st.lists(st.tuples(vector, vector), min_size=1, max_size=50))
def test_port_counters_are_monotone_and_split_the_net_energy(pairs):
    port, net = PortEnergy(), 0.0
    for force, velocity in pairs:
        before = (port.energy_in_j, port.energy_out_j)
        net += port.update(force, velocity, DT) * DT
        assert port.energy_in_j >= before[0] and port.energy_out_j >= before[1]
    assert port.energy_out_j - port.energy_in_j == pytest.approx(net, abs=1e-9)


def remote_counter(increments):
    """The far side's E_in over time and what arrives of it: lost packets hold."""
    true = np.cumsum([inc for inc, _ in increments])
    held, last = [], 0.0
    for value, arrives in zip(true, (a for _, a in increments)):
        last = value if arrives else last
        held.append(last)
    return true, held


@settings(max_examples=200)
@given(steps, st.floats(0.0, 10.0), st.floats(0.05, 20.0))
def test_impedance_controller_keeps_the_observer_non_negative_at_every_step(
        sequence, max_damping, power_scale):
    pc = ImpedancePassivityController(max_damping=max_damping, power_scale=power_scale)
    true, held = remote_counter([(inc, arrives) for _, _, inc, arrives in sequence])
    for (force, velocity, _, _), e_true, e_held in zip(sequence, true, held):
        pc.receive(e_held)
        rendered = pc.step(force, velocity, DT)
        assert pc.energy_observed_j >= -TOL
        # conservative: against the far side's true counter too, loss or no loss
        assert power_scale * e_true - pc.energy_out_j >= -TOL
        assert np.linalg.norm(rendered) <= np.linalg.norm(force) + 1e-9   # never more
        assert 0.0 <= pc.damping <= max_damping
        np.testing.assert_allclose(rendered - force,
                                   -(pc.damping + pc.force_cut / max(
                                       np.linalg.norm(velocity), 1e-300)) * velocity,
                                   atol=1e-9)


@settings(max_examples=200)
@given(steps, st.floats(0.05, 20.0), st.floats(0.0, 5.0))
def test_admittance_controller_keeps_the_observer_non_negative_at_every_step(
        sequence, power_scale, drift_gain):
    pc = AdmittancePassivityController(power_scale=power_scale, drift_gain=drift_gain)
    true, held = remote_counter([(inc, arrives) for _, _, inc, arrives in sequence])
    commanded = sent = np.zeros(3)
    for (force, velocity, _, _), e_true, e_held in zip(sequence, true, held):
        pc.receive(e_held)
        out = pc.step(velocity, force, DT)
        commanded, sent = commanded + velocity * DT, sent + out * DT
        assert pc.energy_observed_j >= -TOL
        assert power_scale * e_true - pc.energy_out_j >= -TOL
        np.testing.assert_allclose(pc.drift, commanded - sent, atol=1e-9)


def test_the_impedance_controller_passes_the_force_while_there_is_surplus():
    pc = ImpedancePassivityController()
    pc.receive(1.0)
    force = np.array([-2.0, 0.5, 0.0])
    np.testing.assert_array_equal(pc.step(force, np.array([-0.1, 0.0, 0.0]), DT), force)
    assert pc.energy_dissipated_j == 0.0 and pc.energy_out_j == pytest.approx(2e-4)


def test_the_damper_is_bounded_and_the_rest_is_cut_off_the_force():
    pc = ImpedancePassivityController(max_damping=4.0)
    rendered = pc.step([-2.0, 0.0, 0.0], [-0.01, 0.0, 0.0], DT)   # nothing received
    assert pc.damping == 4.0                      # alpha would be 200 N s/m
    assert pc.force_cut == pytest.approx(2.0 - 4.0 * 0.01)
    np.testing.assert_allclose(rendered, [0.0, 0.0, 0.0], atol=1e-15)
    assert pc.energy_dissipated_j == pytest.approx(2.0 * 0.01 * DT)


def test_the_impedance_controller_never_touches_force_across_the_motion():
    pc = ImpedancePassivityController()
    rendered = pc.step([-1.0, 3.0, 0.0], [-0.1, 0.0, 0.0], DT)
    np.testing.assert_allclose(rendered, [0.0, 3.0, 0.0], atol=1e-15)


def test_power_entering_is_never_cut():
    master, slave = ImpedancePassivityController(), AdmittancePassivityController()
    np.testing.assert_array_equal(master.step([-1.0, 0, 0], [0.2, 0, 0], DT), [-1.0, 0, 0])
    np.testing.assert_array_equal(slave.step([-0.2, 0, 0], [5.0, 0, 0], DT), [-0.2, 0, 0])
    assert master.energy_in_j == pytest.approx(2e-4) and slave.energy_in_j == pytest.approx(1e-3)


def test_a_lost_packet_holds_the_credit_and_an_older_one_does_not_lower_it():
    pc = ImpedancePassivityController()
    pc.receive(0.002)
    pc.receive(0.001)                 # an older packet, late
    assert pc.remote_energy_in_j == 0.002
    # held credit: the device may spend exactly it, then no more
    for _ in range(20):
        pc.step([-1.0, 0, 0], [-0.2, 0, 0], DT)
    assert pc.energy_out_j == pytest.approx(0.002) and pc.energy_observed_j >= -TOL


def test_the_admittance_controller_cuts_along_the_force_and_recovers_the_drift_in_free_space():
    pc = AdmittancePassivityController(drift_gain=2.0, max_drift_speed=0.05)
    out = pc.step([0.1, 0.0, 0.0], [20.0, 0.0, 0.0], DT)      # nothing received: stopped
    np.testing.assert_allclose(out, [0.0, 0.0, 0.0], atol=1e-15)
    pc.drift = np.array([0.01, 0.0, 0.0])                     # 1 cm behind
    for _ in range(2000):                                     # 2 s of free space
        pc.step(np.zeros(3), np.zeros(3), DT)
    assert abs(pc.drift[0]) < 0.01 * np.exp(-2.0 * 2.0) * 1.01


def test_observing_only_lets_the_energy_go_negative():
    pc = ImpedancePassivityController(enabled=False)
    force = np.array([-1.0, 0.0, 0.0])
    np.testing.assert_array_equal(pc.step(force, [-0.1, 0, 0], DT), force)
    assert pc.energy_observed_j == pytest.approx(-1e-4)


@pytest.mark.parametrize('call, message', [
    (lambda pc: pc.step([np.nan, 0, 0], [0, 0, 0], DT), 'force contains NaN'),
    (lambda pc: pc.step([0, 0], [0, 0, 0], DT), 'force must have shape'),
    (lambda pc: pc.step([0, 0, 0], [0, 0, 0], 0.0), 'dt must be > 0'),
    (lambda pc: pc.receive(-1.0), 'remote_energy_in_j must be >= 0'),
    (lambda pc: pc.receive(float('inf')), 'remote_energy_in_j must be finite'),
])
def test_bad_input_is_refused_and_changes_nothing(call, message):
    pc = ImpedancePassivityController()
    pc.receive(0.5)
    pc.step([-1.0, 0, 0], [0.1, 0, 0], DT)
    before = dict(vars(pc)), (pc.energy_in_j, pc.energy_out_j)
    with pytest.raises(ValueError, match=message):
        call(pc)
    assert dict(vars(pc)) == before[0] and (pc.energy_in_j, pc.energy_out_j) == before[1]


@pytest.mark.parametrize('kwargs, message', [
    ({'max_damping': -1.0}, 'max_damping must be >= 0'),
    ({'power_scale': 0.0}, 'power_scale must be > 0'),
    ({'enabled': 1}, 'enabled must be a bool'),
])
def test_bad_settings_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ImpedancePassivityController(**kwargs)
    with pytest.raises(ValueError, match='drift_gain must be >= 0'):
        AdmittancePassivityController(drift_gain=-1.0)


def test_waiting_for_the_far_side_observes_only_until_its_first_packet():
    # A far side without passivity never sends: waiting, the port passes what it is given.
    master = ImpedancePassivityController(wait_for_remote=True)
    slave = AdmittancePassivityController(wait_for_remote=True, drift_gain=0.0)
    assert not master.controlling and not slave.controlling
    np.testing.assert_array_equal(master.step([2.0, 0, 0], [0.5, 0, 0], 0.001), [2.0, 0, 0])
    np.testing.assert_array_equal(slave.step([0.1, 0, 0], [20.0, 0, 0], 0.001), [0.1, 0, 0])
    assert master.energy_observed_j < 0.0            # observed all the same
    master.receive(0.0)
    slave.receive(0.0)
    assert master.controlling and slave.controlling
    assert master.step([2.0, 0, 0], [0.5, 0, 0], 0.001)[0] < 2.0
    assert slave.step([0.1, 0, 0], [20.0, 0, 0], 0.001)[0] < 0.1
    off = ImpedancePassivityController(enabled=False, wait_for_remote=True)
    off.receive(0.0)
    assert not off.controlling
    with pytest.raises(ValueError, match='wait_for_remote must be a bool'):
        ImpedancePassivityController(wait_for_remote='yes')
