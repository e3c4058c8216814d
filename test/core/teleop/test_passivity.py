"""The power-network observers and passivity controllers: counters, bounds, conservatism."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robo_teleop.core.teleop.passivity import (
    TOUCH_MAX_DAMPING,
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


reserve = st.sampled_from([0.0, 1e-4, 3e-3])


@settings(max_examples=400)
@given(steps, st.floats(0.0, 10.0), st.floats(0.05, 20.0), reserve, reserve,
       st.sampled_from([float('inf'), 3.3]), st.booleans(), st.booleans())
def test_impedance_controller_keeps_the_observer_non_negative_at_every_step(
        sequence, max_damping, power_scale, reserve_j, remote_reserve_j, force_limit,
        tell_remote_out, relay_surplus):
    pc = ImpedancePassivityController(max_damping=max_damping, power_scale=power_scale,
                                      reserve_j=reserve_j, remote_reserve_j=remote_reserve_j,
                                      force_limit=force_limit, relay_surplus=relay_surplus)
    true, held = remote_counter([(inc, arrives) for _, _, inc, arrives in sequence])
    sent = kept = relayed = 0.0
    for k, ((force, velocity, _, _), e_true, e_held) in enumerate(zip(sequence, true, held)):
        # the far side's E_out, when told: any growing value (it only steers the harvest
        # and the relay)
        pc.receive(e_held, 1e-4 * k if tell_remote_out else None)
        rendered = pc.step(force, velocity, DT)
        assert pc.energy_observed_j >= -TOL
        # conservative: against the far side's true counter too, loss or no loss
        assert (power_scale * e_true - pc.energy_out_j + pc.energy_kept_j
                - pc.energy_relayed_j >= -TOL)
        # what is sent only grows, never counts what was kept, and counts what was relayed
        # once: taken off this side's observer
        assert pc.energy_in_j >= sent - TOL
        sent = pc.energy_in_j
        assert pc.energy_in_j + pc.energy_kept_j - pc.energy_relayed_j == pytest.approx(
            pc.port.energy_in_j)
        # kept only grows, and only up to a full reserve: what is kept was the hand's
        assert pc.energy_kept_j >= kept
        if pc.energy_kept_j > kept:
            assert pc.energy_observed_j <= reserve_j + TOL
        kept = pc.energy_kept_j
        # relayed only grows, only what is beyond this side's reserve
        assert pc.energy_relayed_j >= relayed
        if pc.energy_relayed_j > relayed:
            assert relay_surplus and pc.energy_observed_j >= reserve_j - TOL
        relayed = pc.energy_relayed_j
        assert np.linalg.norm(rendered) <= max(np.linalg.norm(force), force_limit) + 1e-9
        assert 0.0 <= pc.damping <= max_damping + 1e-12
        assert 0.0 <= pc.force_scale <= 1.0
        np.testing.assert_allclose(rendered - pc.force_scale * force,
                                   -(pc.damping + pc.force_cut / max(
                                       np.linalg.norm(velocity), 1e-300)) * velocity,
                                   atol=1e-9)


@settings(max_examples=300)
@given(st.lists(st.tuples(vector, vector, vector, st.floats(0.0, 2e-3), st.booleans()),
                min_size=1, max_size=60), reserve, reserve, st.booleans())
def test_a_damper_on_a_smoothed_velocity_keeps_the_guarantees(sequence, reserve_j,
                                                              remote_reserve_j, relay):
    # The harvest on another velocity than the port's (the driver's low-passed one) may
    # even push the hand: the exact cut on the port's own velocity still holds E_obs.
    pc = ImpedancePassivityController(reserve_j=reserve_j, remote_reserve_j=remote_reserve_j,
                                      force_limit=3.3, relay_surplus=relay)
    true, held = remote_counter([(inc, arrives) for *_, inc, arrives in sequence])
    kept = 0.0
    for k, ((force, velocity, smoothed, _, _), e_held) in enumerate(zip(sequence, held)):
        pc.receive(e_held, 1e-4 * k)
        before = pc.port.energy_in_j
        rendered = pc.step(force, velocity, DT, damping_velocity=smoothed)
        assert pc.energy_observed_j >= -TOL
        # kept only from what entered this step
        assert pc.energy_kept_j - kept <= pc.port.energy_in_j - before + TOL
        kept = pc.energy_kept_j
        assert np.linalg.norm(rendered) <= max(np.linalg.norm(force), 3.3) + 1e-9
        assert 0.0 <= pc.damping <= TOUCH_MAX_DAMPING + 1e-12


def test_the_harvest_on_the_smoothed_velocity_ignores_an_encoder_tick():
    pc = ImpedancePassivityController(reserve_j=0.003, remote_reserve_j=0.003)
    pc.receive(0.003, 0.0)
    tick = np.array([0.02, 0.0, 0.0])                  # 0.02 mm in 1 ms: a tick, held still
    raw = pc.step([-0.5, 0, 0], tick, DT)
    assert raw[0] == pytest.approx(-0.5 - 4.0 * 0.02)  # the damper's click: 80 mN
    pc = ImpedancePassivityController(reserve_j=0.003, remote_reserve_j=0.003)
    pc.receive(0.003, 0.0)
    smooth = pc.step([-0.5, 0, 0], tick, DT, damping_velocity=[0.0025, 0, 0])
    assert smooth[0] == pytest.approx(-0.5 - 4.0 * 0.0025)
    assert pc.energy_observed_j >= 0.0


@settings(max_examples=200)
@given(steps, st.floats(0.05, 20.0), st.floats(0.0, 5.0), st.booleans())
def test_admittance_controller_keeps_the_observer_non_negative_at_every_step(
        sequence, power_scale, drift_gain, absorb_drift):
    pc = AdmittancePassivityController(power_scale=power_scale, drift_gain=drift_gain,
                                       absorb_drift=absorb_drift)
    true, held = remote_counter([(inc, arrives) for _, _, inc, arrives in sequence])
    commanded = sent = np.zeros(3)
    for (force, velocity, _, _), e_true, e_held in zip(sequence, true, held):
        pc.receive(e_held)
        before = np.linalg.norm(pc.drift)
        out = pc.step(velocity, force, DT)
        commanded, sent = commanded + velocity * DT, sent + out * DT
        assert pc.energy_observed_j >= -TOL
        assert power_scale * e_true - pc.energy_out_j >= -TOL
        np.testing.assert_allclose(pc.drift, commanded - sent, atol=1e-9)
        if absorb_drift and drift_gain == 0.0 and pc.beta == 0.0:
            # absorption alone never lengthens the drift, it only takes motion off it
            assert np.linalg.norm(pc.drift) <= before + 1e-12


def test_the_impedance_controller_passes_the_force_while_there_is_surplus():
    pc = ImpedancePassivityController()
    pc.receive(1.0)
    force = np.array([-2.0, 0.5, 0.0])
    np.testing.assert_array_equal(pc.step(force, np.array([-0.1, 0.0, 0.0]), DT), force)
    assert pc.energy_dissipated_j == 0.0 and pc.energy_out_j == pytest.approx(2e-4)


def test_the_damper_is_bounded_and_the_rest_is_cut_off_the_force():
    pc = ImpedancePassivityController(max_damping=4.0, reserve_j=0.0)
    rendered = pc.step([-2.0, 0.0, 0.0], [-0.01, 0.0, 0.0], DT)   # nothing received
    assert pc.damping == 4.0                      # alpha would be 200 N s/m
    assert pc.force_cut == pytest.approx(2.0 - 4.0 * 0.01)
    np.testing.assert_allclose(rendered, [0.0, 0.0, 0.0], atol=1e-15)
    assert pc.energy_dissipated_j == pytest.approx(2.0 * 0.01 * DT)


def test_the_impedance_controller_never_touches_force_across_the_motion():
    pc = ImpedancePassivityController(reserve_j=0.0)
    rendered = pc.step([-1.0, 3.0, 0.0], [-0.1, 0.0, 0.0], DT)
    np.testing.assert_allclose(rendered, [0.0, 3.0, 0.0], atol=1e-15)


def test_power_entering_is_never_cut_by_the_bare_law():
    master, slave = ImpedancePassivityController(reserve_j=0.0), AdmittancePassivityController()
    np.testing.assert_array_equal(master.step([-1.0, 0, 0], [0.2, 0, 0], DT), [-1.0, 0, 0])
    np.testing.assert_array_equal(slave.step([-0.2, 0, 0], [5.0, 0, 0], DT), [-0.2, 0, 0])
    assert master.energy_in_j == pytest.approx(2e-4) and slave.energy_in_j == pytest.approx(1e-3)


def test_a_lost_packet_holds_the_credit_and_an_older_one_does_not_lower_it():
    pc = ImpedancePassivityController(reserve_j=0.0)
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


def test_the_force_fades_with_the_credit_and_the_harvest_refills_it():
    pc = ImpedancePassivityController(reserve_j=0.002, remote_reserve_j=0.0)
    pc.receive(0.001)                                  # half the reserve
    rendered = pc.step([-2.0, 0, 0], [0.0, 0, 0], DT)  # held still: the force is halved
    np.testing.assert_allclose(rendered, [-1.0, 0, 0])
    assert pc.force_scale == pytest.approx(0.5)
    for _ in range(2000):                              # 2 s of free motion at 5 cm/s
        rendered = pc.step(np.zeros(3), [0.05, 0, 0], DT)
    # full: the damper fades out near the brim, the hand's work against it kept, none sent
    assert pc.energy_observed_j == pytest.approx(0.002)
    assert pc.harvest_damping < 1e-6 and abs(rendered[0]) < 1e-7
    assert pc.energy_kept_j == pytest.approx(0.001) and pc.energy_in_j == 0.0
    assert pc.step([-2.0, 0, 0], [0.0, 0, 0], DT)[0] == pytest.approx(-2.0)


def test_the_master_harvests_for_the_slave_while_its_surplus_is_low():
    pc = ImpedancePassivityController(reserve_j=0.0, remote_reserve_j=0.001)
    pc.step(np.zeros(3), [0.05, 0, 0], DT)             # the slave's E_out not told yet
    assert pc.harvest_damping == 0.0
    pc.receive(0.0, 0.0)
    for _ in range(3000):
        pc.step(np.zeros(3), [0.05, 0, 0], DT)
    # sent on (nothing kept), up to the far side's reserve, then the damper is off
    assert pc.energy_kept_j == 0.0
    assert 0.0009 < pc.energy_in_j <= 0.001 + 1e-9 and pc.harvest_damping < 0.4
    pc.receive(0.0, 0.0015)                            # the slave spent it: harvest again
    assert pc.step(np.zeros(3), [0.05, 0, 0], DT)[0] == pytest.approx(-4.0 * 0.05)


def test_the_master_relays_its_credit_beyond_its_reserve_to_the_slave_at_no_drag():
    pc = ImpedancePassivityController(reserve_j=0.001, remote_reserve_j=0.002,
                                      relay_surplus=True)
    pc.receive(0.005)                                  # 5 mJ of credit, the slave's E_out
    pc.step(np.zeros(3), np.zeros(3), DT)              # not told: nothing relayed
    assert pc.energy_relayed_j == 0.0 and pc.energy_observed_j == pytest.approx(0.005)
    pc.receive(0.005, 0.0)
    rendered = pc.step([-1.0, 0, 0], np.zeros(3), DT)  # the hand still: nothing harvested
    # what the slave's reserve lacks, sent on, taken off this side's credit
    assert pc.energy_relayed_j == pytest.approx(0.002)
    assert pc.energy_in_j == pytest.approx(0.002)
    assert pc.energy_observed_j == pytest.approx(0.003)
    np.testing.assert_array_equal(rendered, [-1.0, 0, 0])      # the force is untouched
    pc.step(np.zeros(3), np.zeros(3), DT)              # the slave's reserve is full
    assert pc.energy_relayed_j == pytest.approx(0.002)
    pc.receive(0.005, 0.004)                           # it spent 4 mJ: 2 more go, not 4
    pc.step(np.zeros(3), np.zeros(3), DT)
    assert pc.energy_relayed_j == pytest.approx(0.004)
    assert pc.energy_observed_j == pytest.approx(0.001)       # this side keeps its reserve
    pc.receive(0.005, 0.01)
    pc.step(np.zeros(3), np.zeros(3), DT)
    assert pc.energy_relayed_j == pytest.approx(0.004)
    off = ImpedancePassivityController(reserve_j=0.001, remote_reserve_j=0.002)
    off.receive(0.005, 0.0)
    off.step(np.zeros(3), np.zeros(3), DT)
    assert off.energy_relayed_j == 0.0 and off.energy_in_j == 0.0


def test_the_harvest_keeps_the_rendered_force_within_the_device_peak():
    pc = ImpedancePassivityController(force_limit=3.3, reserve_j=0.001)
    pc.receive(0.00075)                    # 3/4 of the reserve: the damper at 2 N s/m
    rendered = pc.step([0.0, 4.0, 0.0], [-1.0, 0.0, 0.0], DT)
    # 3 N of feedback across the motion and 2 N of damper would be 3.6 N: held at 3.3
    assert np.linalg.norm(rendered) == pytest.approx(3.3)
    assert rendered[1] == pytest.approx(3.0) and 0.0 < pc.harvest_damping < 2.0
    pc = ImpedancePassivityController(force_limit=3.3, reserve_j=0.003)
    pc.receive(0.002)                                  # a force beyond the limit: no damper
    rendered = pc.step([6.0, 0, 0], [-0.5, 0, 0], DT)  # faded to 4 N, still beyond 3.3
    assert pc.harvest_damping == 0.0 and rendered[0] == pytest.approx(4.0)


def test_the_drift_is_absorbed_when_the_mapping_comes_back_at_no_cost():
    pc = AdmittancePassivityController(drift_gain=0.0, absorb_drift=True)
    pc.drift = np.array([0.002, 0.0, 0.0])             # the tool 2 mm short of the mapping
    out = pc.step([-1.0, 0.5, 0.0], [5.0, 0, 0], DT)   # the mapping backs 1 mm, slides 0.5
    np.testing.assert_allclose(out, [0.0, 0.5, 0.0], atol=1e-15)   # the tool only slides
    np.testing.assert_allclose(pc.drift, [0.001, 0.0, 0.0], atol=1e-15)
    assert pc.energy_in_j == 0.0 and pc.energy_out_j == 0.0
    out = pc.step([-2.0, 0, 0], [5.0, 0, 0], DT)       # 2 mm back: 1 absorbed, 1 moved
    np.testing.assert_allclose(out, [-1.0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(pc.drift, 0.0, atol=1e-15)
    off = AdmittancePassivityController(drift_gain=0.0, absorb_drift=False)
    off.drift = np.array([0.002, 0.0, 0.0])
    np.testing.assert_array_equal(off.step([-1.0, 0, 0], [5.0, 0, 0], DT), [-1.0, 0, 0])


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
    (lambda pc: pc.receive(1.0, -1.0), 'remote_energy_out_j must be >= 0'),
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
    ({'reserve_j': -1e-3}, 'reserve_j must be >= 0'),
    ({'remote_reserve_j': float('nan')}, 'remote_reserve_j must be finite'),
    ({'force_limit': 0.0}, 'force_limit must be > 0'),
    ({'force_limit': float('nan')}, 'force_limit must be finite'),
    ({'relay_surplus': 1}, 'relay_surplus must be a bool'),
])
def test_bad_settings_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ImpedancePassivityController(**kwargs)
    with pytest.raises(ValueError, match='drift_gain must be >= 0'):
        AdmittancePassivityController(drift_gain=-1.0)
    with pytest.raises(ValueError, match='absorb_drift must be a bool'):
        AdmittancePassivityController(absorb_drift=1)


def test_the_defaults_are_the_bare_exact_law_the_nodes_use():
    master, slave = ImpedancePassivityController(), AdmittancePassivityController()
    assert (master.reserve_j, master.remote_reserve_j, master.force_limit) == (0.0, 0.0, np.inf)
    assert not master.relay_surplus
    assert not slave.absorb_drift
    master.receive(0.0, 0.0)
    np.testing.assert_array_equal(master.step([-1.0, 0, 0], [0.1, 0, 0], DT), [-1.0, 0, 0])
    assert master.harvest_damping == 0.0 and master.energy_in_j == pytest.approx(1e-4)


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
