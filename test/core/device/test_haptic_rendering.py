"""God-object rendering of virtual fixtures, against a simulated handle, and the passivity
observer on its coupling.

The handle is a point mass (the Touch's 0.02 kg at the handle) pushed by a scripted
hand, a spring-damper towards a moving target, and by the rendered force; it is
stepped at the device's 1 kHz (semi-implicit Euler, exact velocities). Some tests
script the handle's positions directly instead (jumps a real hand cannot make).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robo_teleop.config.device import load_device_config
from robo_teleop.core.device.haptic_rendering import (
    CouplingEnergyObserver,
    GodObjectRenderer,
    saturated_spring_energy,
)
from robo_teleop.core.teleop.virtual_fixtures import (
    SKIN,
    BoxShape,
    CylinderShape,
    Fixture,
    LineShape,
    PlaneShape,
    SphereShape,
)

PARAMS = load_device_config()
DT = 1.0 / PARAMS.rate_hz
PEAK = PARAMS.peak_force
K_MAX, B_MAX = PARAMS.max_stiffness, PARAMS.max_damping
HOME = PARAMS.home_position
HANDLE_MASS = PARAMS.handle_mass
#: The operator's hand: a spring-damper (as core.device.virtual_hand's defaults suggest).
HAND_STIFFNESS, HAND_DAMPING = 300.0, 3.0
WALL_X = 0.200
NORMAL = np.array([-1.0, 0.0, 0.0])
#: Penetration allowed beyond the static F/K while the force is not saturated (m).
PENETRATION_ALLOWANCE = 1e-3
#: The rendered force's largest angle from the wall's normal, friction off.
NORMAL_ANGLE_DEG = 5.0
#: Largest tangential force (N) when sliding along a frictionless wall.
SLIDING_DRAG = 0.05


def wall(*, stiffness=K_MAX, damping=B_MAX, friction=0.0) -> Fixture:
    return Fixture(shape=PlaneShape(point=[WALL_X, 0.0, HOME[2]], normal=NORMAL),
                   kind='forbidden', frame='master_base', stiffness=stiffness,
                   damping=damping, friction=friction, name='wall')


def renderer(*fixtures) -> GodObjectRenderer:
    return GodObjectRenderer.from_device(fixtures, PARAMS)


def simulate(r, target, duration, *, external=lambda t: np.zeros(3), hand_axes=(1, 1, 1),
             start=HOME):
    """Run the point-mass handle for ``duration`` s; the hand pulls towards ``target(t)``
    along ``hand_axes``, and ``external(t)`` pushes too. Returns per-cycle records: time,
    handle position, hand force, rendered result, observer energy."""
    x, v = np.array(start, dtype=float), np.zeros(3)
    observer = CouplingEnergyObserver()
    records = []
    prev_target = np.asarray(target(0.0), dtype=float)
    for k in range(round(duration / DT)):
        t = k * DT
        out = r.step(x, v, dt=DT)
        energy = observer.update(out.force, v, dt=DT, stored_energy=out.stored_energy)
        goal = np.asarray(target(t), dtype=float)
        hand = HAND_STIFFNESS * (goal - x) + HAND_DAMPING * ((goal - prev_target) / DT - v)
        prev_target = goal
        hand = hand * hand_axes + external(t)
        records.append((t, x.copy(), hand, out, energy))
        v = v + (out.force + hand) / HANDLE_MASS * DT
        x = x + v * DT
    return records


def ramp_to(end, speed, start=HOME):
    """A target moving from ``start`` straight to ``end`` at ``speed`` m/s, then held."""
    start, end = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
    length = float(np.linalg.norm(end - start))
    return lambda t: start + (end - start) * min(1.0, speed * t / length)


# -- pushing into the wall -----------------------------------------------------------------

@settings(max_examples=8, deadline=None)
@given(depth=st.floats(0.002, 0.008), speed=st.floats(0.03, 0.1))   # a hand's contact speeds
def test_pushing_into_the_wall_penetrates_about_f_over_k_along_the_normal(depth, speed):
    r = renderer(wall())
    travel = WALL_X - HOME[0] + depth
    settle = 0.3                                    # s at the end, for the handle to come to rest
    records = simulate(r, ramp_to(HOME + [travel, 0.0, 0.0], speed), travel / speed + settle)
    touched = [(hand, out) for _, _, hand, out, _ in records if out.in_contact]
    assert touched, 'the hand never reached the wall'
    for hand, out in touched:
        f = np.linalg.norm(out.force)
        if not out.saturated:
            assert out.penetration <= np.linalg.norm(hand) / K_MAX + PENETRATION_ALLOWANCE
        if f > 1e-6:
            angle = math.degrees(math.acos(min(1.0, float(out.force @ NORMAL) / f)))
            assert angle <= NORMAL_ANGLE_DEG
        assert out.proxy[0] <= WALL_X + SKIN
    _, x, hand, out, _ = records[-1]
    # at rest the wall's spring balances the hand: penetration = F / K
    assert out.penetration == pytest.approx(np.linalg.norm(out.force) / K_MAX, rel=1e-9)
    assert out.penetration == pytest.approx(float(hand @ -NORMAL) / K_MAX, rel=1e-3)


@pytest.mark.parametrize('speed', [0.5, 2.0])
def test_a_fast_handle_never_carries_the_proxy_through_the_wall(speed):
    r = renderer(wall())
    steps = round(0.08 / (speed * DT))            # 8 cm of travel, 4 of them behind the wall
    for k in range(steps):
        x = HOME + [WALL_X - 0.04 - HOME[0] + speed * k * DT, 0.0, 0.0]
        out = r.step(x, [speed, 0.0, 0.0], dt=DT)
        assert out.proxy[0] <= WALL_X + SKIN
        assert out.force[0] <= 0.0                 # outward, never pulling in
    assert out.saturated and np.linalg.norm(out.force) == pytest.approx(PEAK)


def test_beyond_the_peak_force_the_force_stays_saturated_and_outward():
    r = renderer(wall())
    depths = np.concatenate([np.linspace(0.0, 0.03, 300), np.linspace(0.03, 0.01, 300)])
    saturated = 0
    for depth, rate in zip(depths, np.gradient(depths, DT)):
        out = r.step(HOME + [WALL_X - HOME[0] + depth, 0.0, 0.0], [rate, 0.0, 0.0], dt=DT)
        f = np.linalg.norm(out.force)
        assert f <= PEAK * (1.0 + 1e-12)
        assert out.force[0] <= 0.0 and abs(out.force[1]) + abs(out.force[2]) < 1e-12
        if K_MAX * depth > 1.01 * PEAK:
            assert out.saturated and f == pytest.approx(PEAK)
            saturated += 1
    assert saturated > 400


@pytest.mark.parametrize('shape', [
    BoxShape(centre=[0.201, 0.0, 0.13], size=[0.002, 0.2, 0.2]),        # 2 mm thin
    BoxShape(centre=[0.2002, 0.0, 0.13], size=[0.0004, 0.05, 0.05]),    # 0.4 mm foil
    SphereShape(centre=[0.21, 0.0, 0.13], radius=0.01),
    CylinderShape(centre=[0.205, 0.0, 0.13], radius=0.005, length=0.1),
], ids=['thin_box', 'foil', 'sphere', 'cylinder'])
@pytest.mark.parametrize('step', [0.0005, 0.05])       # 0.5 m/s, or a 5 cm jump per cycle
def test_a_thin_or_small_region_is_never_passed_through(shape, step):
    r = renderer(Fixture(shape=shape, kind='forbidden', frame='master_base', stiffness=K_MAX,
                         damping=B_MAX))
    r.reset([0.19, 0.0, 0.13])
    x = np.array([0.19, 0.0, 0.13])
    for _ in range(round(0.06 / step)):
        x = x + [step, 0.0, 0.0]
        out = r.step(x, [step / DT, 0.0, 0.0], dt=DT)
        assert shape.signed_distance(out.proxy) >= -SKIN
        assert out.proxy[0] <= 0.2 + 1e-6            # still on the near side
    assert x[0] > 0.235 and out.in_contact and out.force[0] < 0.0   # held back from beyond


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(-0.06, 0.06), st.floats(-0.06, 0.06),
                          st.floats(-0.06, 0.06)), min_size=1, max_size=12),
       st.floats(0.0, 1.0))
def test_random_jumps_never_put_the_proxy_inside_a_box_corner_sphere_or_cylinder(jumps, mu):
    shapes = [BoxShape(centre=[0.2, 0.0, 0.13], size=[0.03, 0.004, 0.03]),
              SphereShape(centre=[0.2, 0.04, 0.13], radius=0.012),
              CylinderShape(centre=[0.2, -0.04, 0.13], radius=0.008, length=0.04)]
    r = renderer(*(Fixture(shape=s, kind='forbidden', frame='master_base', stiffness=K_MAX,
                           damping=B_MAX, friction=mu) for s in shapes))
    r.reset([0.15, 0.0, 0.13])
    for jump in jumps:
        out = r.step(np.array([0.2, 0.0, 0.13]) + jump, np.zeros(3), dt=DT)
        assert all(s.signed_distance(out.proxy) >= -SKIN for s in shapes)
        assert np.linalg.norm(out.force) <= PEAK * (1.0 + 1e-12)


def test_a_box_holds_the_proxy_on_the_face_it_came_through():
    box = BoxShape(centre=[0.2, 0.0, 0.13], size=[0.02, 0.02, 0.02])
    r = renderer(Fixture(shape=box, kind='forbidden', frame='master_base', stiffness=K_MAX,
                         damping=0.0))
    r.reset([0.22, 0.02, 0.15])                      # off the corner, outside
    # inside, nearer the +x face, but the straight path enters through the top (+z)
    out = r.step([0.208, 0.006, 0.139], np.zeros(3), dt=DT)
    np.testing.assert_allclose(out.proxy, [0.208, 0.006, 0.14], atol=1e-12)
    np.testing.assert_allclose(out.force, [0.0, 0.0, K_MAX * 0.001], atol=1e-12)


def test_an_inside_corner_holds_the_proxy_on_both_surfaces():
    floor = BoxShape(centre=[0.2, 0.0, 0.08], size=[0.2, 0.2, 0.1])      # top at z = 0.13
    block = BoxShape(centre=[0.25, 0.0, 0.17], size=[0.1, 0.2, 0.1])     # face at x = 0.2
    r = renderer(*(Fixture(shape=s, kind='forbidden', frame='master_base', stiffness=K_MAX,
                           damping=0.0) for s in (floor, block)))
    r.reset([0.19, 0.0, 0.14])
    handle = np.array([0.202, 0.0, 0.126])              # into both
    out = r.step(handle, np.zeros(3), dt=DT)
    np.testing.assert_allclose(out.proxy, [0.2, 0.0, 0.13], atol=1e-12)   # on the edge
    np.testing.assert_allclose(out.force, K_MAX * (out.proxy - handle), atol=1e-9)
    assert len(out.touching) == 2


# -- sliding and friction ------------------------------------------------------------------

def slide(r, *, depth=0.004, speed=0.1, duration=0.3):
    """Scripted: the handle ``depth`` behind the wall, sliding along y at ``speed``."""
    outs = []
    for k in range(round(duration / DT)):
        x = [WALL_X + depth, speed * k * DT, HOME[2]]
        outs.append(r.step(x, [0.0, speed, 0.0], dt=DT))
    return outs


def test_sliding_along_a_frictionless_wall_feels_no_drag():
    outs = slide(renderer(wall()))[1:]
    assert all(np.linalg.norm(o.force[1:]) < SLIDING_DRAG for o in outs)
    assert all(o.force[0] == pytest.approx(-K_MAX * 0.004) for o in outs)


@pytest.mark.parametrize('mu', [0.3, 0.8])
def test_coulomb_friction_resists_sliding_with_mu_times_the_normal_force(mu):
    outs = slide(renderer(wall(friction=mu, damping=0.0)))
    sliding = outs[len(outs) // 2:]
    for o in sliding:
        normal, tangential = -o.force[0], np.linalg.norm(o.force[1:])
        assert tangential == pytest.approx(mu * normal, rel=1e-6)
        assert o.force[1] < 0.0                      # against the motion
    # and the proxy lags the handle but keeps sliding
    assert sliding[-1].proxy[1] > sliding[0].proxy[1] + 0.01


def test_friction_sticks_below_the_cone_and_the_frictionless_wall_does_not():
    def nudge(mu):
        r = renderer(wall(friction=mu, damping=0.0))
        r.step([WALL_X + 0.004, 0.0, HOME[2]], np.zeros(3), dt=DT)
        return r.step([WALL_X + 0.004, 0.001, HOME[2]], np.zeros(3), dt=DT)  # 1 mm sideways
    stuck, free = nudge(0.5), nudge(0.0)
    assert stuck.proxy[1] == 0.0 and stuck.force[1] == pytest.approx(-K_MAX * 0.001)
    assert free.proxy[1] == pytest.approx(0.001) and abs(free.force[1]) < 1e-12


# -- guides -------------------------------------------------------------------------------

def test_a_line_guide_holds_a_1_n_pull_within_2_5_mm_and_is_free_along_it():
    line = Fixture(shape=LineShape(point=HOME, direction=[0.0, 1.0, 0.0]), kind='guide',
                   frame='master_base', stiffness=K_MAX, damping=B_MAX, name='line')
    r = renderer(line)
    pull = 1.0                                                  # N, along x
    ramp = 0.1                                                  # s, as a hand builds up force
    travel = 0.05                                               # m along the line

    def target(t):
        return HOME + [0.0, min(travel, 0.1 * t), 0.0]

    def lateral(t):
        return np.array([pull * min(1.0, t / ramp), 0.0, 0.0])

    # the hand drives along the line only: the guide alone holds the lateral pull
    records = simulate(r, target, 0.8, external=lateral, hand_axes=(0, 1, 0))
    distances = [line.shape.signed_distance(x) for _, x, _, _, _ in records]
    assert max(distances) <= pull / K_MAX * 1.01
    assert distances[-1] == pytest.approx(pull / K_MAX, rel=0.02)
    assert all(abs(out.force[1]) < 1e-12 for *_, out, _ in records)   # nothing along the line
    assert records[-1][1][1] - HOME[1] == pytest.approx(travel, abs=2e-3)


def test_a_plane_guide_pulls_across_it_only():
    plane = Fixture(shape=PlaneShape(point=HOME, normal=[0.0, 0.0, 1.0]), kind='guide',
                    frame='master_base', stiffness=200.0, damping=2.0)
    out = renderer(plane).step(HOME + [0.01, 0.02, 0.003], [0.1, 0.2, 0.05], dt=DT)
    np.testing.assert_allclose(out.force, [0.0, 0.0, -200.0 * 0.003 - 2.0 * 0.05])
    assert out.stored_energy == pytest.approx(0.5 * 200.0 * 0.003 ** 2)


# -- passivity -----------------------------------------------------------------------------

@settings(max_examples=10, deadline=None)
@given(depth=st.floats(0.002, 0.03), mu=st.floats(0.0, 1.0), damping=st.floats(0.5, B_MAX),
       stiffness=st.floats(50.0, K_MAX))
def test_the_coupling_never_gives_out_more_energy_than_it_took_in(depth, mu, damping,
                                                                 stiffness):
    r = renderer(wall(stiffness=stiffness, damping=damping, friction=mu))
    press = HOME + [WALL_X - HOME[0] + depth, 0.0, 0.0]

    def target(t):               # press in, slide along the wall, pull back out
        if t < 0.3:
            return ramp_to(press, 0.2)(t)
        if t < 0.6:
            return press + [0.0, 0.15 * (t - 0.3), 0.0]
        return press + [-(t - 0.6) * 0.3, 0.045, 0.0]

    records = simulate(r, target, 0.8)
    energies = np.array([e for *_, e in records])
    assert any(out.in_contact for *_, out, _ in records)
    assert energies.min() >= -1e-12
    assert not records[-1][3].in_contact             # it let go


def test_the_observer_catches_an_active_coupling():
    # a negative damper: force along the velocity gives out energy nobody put in
    obs = CouplingEnergyObserver()
    for _ in range(50):
        obs.update([0.2, 0.0, 0.0], [0.1, 0.0, 0.0], dt=DT, stored_energy=0.0)
    assert obs.dissipated_energy == pytest.approx(-50 * 0.2 * 0.1 * DT)
    # a spring that claims to store more than it was given
    obs.reset()
    assert obs.update(np.zeros(3), np.zeros(3), dt=DT, stored_energy=1e-3) < 0.0


def test_the_saturated_spring_stores_the_work_of_its_force():
    k, f_max = K_MAX, PEAK
    d = np.linspace(0.0, 0.03, 30001)
    work = np.concatenate([[0.0], np.cumsum(np.minimum(k * d[1:], f_max) * np.diff(d))])
    stored = [saturated_spring_energy(x, stiffness=k, peak_force=f_max) for x in d]
    np.testing.assert_allclose(stored, work, atol=2e-6)


# -- refusals ------------------------------------------------------------------------------

@pytest.mark.parametrize('change, field', [
    (dict(stiffness=K_MAX + 1.0), 'stiffness'),
    (dict(damping=B_MAX + 0.1), 'damping'),
])
def test_stiffness_or_damping_above_the_device_maxima_are_refused(change, field):
    with pytest.raises(ValueError, match=rf"fixtures\[0\] \(wall\): {field} .* above the "
                                         rf"device's stable maximum"):
        renderer(wall(**change))


def test_slave_base_fixtures_and_non_fixtures_are_refused_and_nothing_changes():
    r = renderer(wall())
    r.step([0.205, 0.0, 0.13], np.zeros(3), dt=DT)
    slave = Fixture(shape=SphereShape(centre=[0.5, 0, 0], radius=0.1), kind='forbidden',
                    frame='slave_base', stiffness=100.0, damping=1.0)
    with pytest.raises(ValueError, match='is in slave_base'):
        r.set_fixtures([wall(), slave])
    with pytest.raises(ValueError, match=r'fixtures\[0\] must be a Fixture'):
        r.set_fixtures(['wall'])
    assert r.fixtures[0].name == 'wall' and len(r.fixtures) == 1
    proxy = r.proxy
    for bad in ([np.nan, 0.0, 0.13], [0.2, 0.0]):
        with pytest.raises(ValueError, match='handle_position'):
            r.step(bad, np.zeros(3), dt=DT)
    with pytest.raises(ValueError, match='dt'):
        r.step([0.21, 0.0, 0.13], np.zeros(3), dt=0.0)
    np.testing.assert_array_equal(r.proxy, proxy)


def test_a_handle_starting_inside_a_region_gets_its_proxy_on_the_nearest_surface():
    r = renderer(wall())
    out = r.step([0.203, 0.01, 0.13], np.zeros(3), dt=DT)
    np.testing.assert_allclose(out.proxy, [WALL_X, 0.01, 0.13])
    assert out.in_contact and out.force[0] == pytest.approx(-K_MAX * 0.003)
