"""Device and session YAML loading, and the default session on the default device."""
import numpy as np
import pytest
import yaml

from robo_teleop.config.device import DEFAULT_DEVICE, load_device_config
from robo_teleop.config.paths import config_dir, load_yaml_dict
from robo_teleop.config.session import DEFAULT_SESSION, load_session
from robo_teleop.core.device.device_backend import SimulatedTouchBackend
from robo_teleop.core.device.haptic_device import TouchParameters, handle_position_to_joints


def test_default_files_are_in_config():
    assert load_yaml_dict(DEFAULT_DEVICE)[0] == config_dir() / 'devices' / 'touch.yaml'
    assert load_yaml_dict(DEFAULT_SESSION)[0] == config_dir() / 'sessions' / 'default.yaml'


def test_device_file_values_reach_the_parameters():
    raw = yaml.safe_load((config_dir() / 'devices' / 'touch.yaml').read_text())
    p = load_device_config()
    assert isinstance(p, TouchParameters)
    assert p.geometry.upper_arm == raw['geometry']['upper_arm']
    assert p.motor.k_t == raw['motor']['k_t']
    assert p.amplifier.current_limit == raw['amplifier']['current_limit']
    assert p.counter_bits == raw['encoder']['counter_bits']
    np.testing.assert_array_equal(p.joint_limits, raw['joint_limits'])
    assert p.potentiometers[2].angle_max == raw['potentiometer']['angle_range'][2][1]
    assert p.rate_hz == 1000.0


def test_device_errors_name_file_and_field(tmp_path):
    raw = yaml.safe_load((config_dir() / 'devices' / 'touch.yaml').read_text())
    del raw['amplifier']['current_limit']
    bad = tmp_path / 'bad.yaml'
    bad.write_text(yaml.safe_dump(raw))
    with pytest.raises(ValueError, match=r'bad\.yaml: device config: missing field '
                                         r'amplifier\.current_limit'):
        load_device_config(bad)
    with pytest.raises(ValueError, match='cannot read'):
        load_device_config(tmp_path / 'missing.yaml')
    bad.write_text('- 1\n- 2\n')
    with pytest.raises(ValueError, match='must hold a mapping'):
        load_device_config(bad)
    bad.write_text('a: [1, 2\n')
    with pytest.raises(ValueError, match='not valid YAML'):
        load_device_config(bad)


def test_session_errors_name_file_segment_and_field(tmp_path):
    bad = tmp_path / 's.yaml'
    bad.write_text('start: [0.19, 0, 0.13]\nsegments:\n  - {type: hold, duration: 1}\n'
                   '  - {type: move, to: [0.2, 0, 0.13], duration: 0, profile: linear}\n')
    with pytest.raises(ValueError, match=r's\.yaml: session: segments\[1\]\.duration must be > 0'):
        load_session(bad)


# -- the default session ---------------------------------------------------------------

PARAMS = load_device_config()
SESSION = load_session()
HALF = np.array([0.035, 0.080, 0.060])       # the workspace box, 70 x 160 x 120 mm


def _targets(dt=0.01):
    ts = np.arange(0.0, SESSION.duration + dt, dt)
    return ts, [SESSION.sample(t) for t in ts]


def test_default_session_shape():
    assert 20.0 <= SESSION.duration <= 30.0
    np.testing.assert_allclose(SESSION.start, PARAMS.home_position, atol=1e-4)  # starts at home
    np.testing.assert_allclose(SESSION.sample(SESSION.duration)[0], PARAMS.home_position,
                               atol=1e-4)                                       # ends at home
    assert 0.08 <= SESSION.max_speed() <= 0.13                                  # ~0.1 m/s
    ts, samples = _targets()
    for t, (p, _, _) in zip(ts, samples):
        assert np.all(np.abs(p - PARAMS.home_position) <= HALF + 1e-9), f'outside at t={t}'
        q = handle_position_to_joints(p, PARAMS.geometry)
        assert np.all(q >= PARAMS.joint_limits[:3, 0]) and np.all(q <= PARAMS.joint_limits[:3, 1])
    clutch = [b[0] for _, _, b in samples]
    assert clutch[0] is False and any(clutch) and clutch[-1] is False
    presses = sum(1 for a, b in zip(clutch, clutch[1:]) if b and not a)
    assert presses == 1
    # the hand moves back (-x) while the clutch is held: a reposition
    held = [p for p, _, b in samples if b[0]]
    assert held[-1][0] < held[0][0] - 0.02
    # after release, a slow push in +x (the wall): the longest move, under 0.02 m/s
    release = max(i for i, c in enumerate(clutch) if c) + 1
    after = [(t, v) for t, (_, v, _) in zip(ts[release:], samples[release:])
             if np.linalg.norm(v) > 1e-9]
    push = [v for t, v in after if v[0] > 0]
    assert push and all(0.0 < v[0] < 0.02 and abs(v[1]) < 1e-12 and abs(v[2]) < 1e-12
                        for v in push[:100])


def test_default_session_runs_on_the_default_device():
    # The hand model follows the whole default session on the simulated device:
    # within the joint limits (no stop touched), a few millimetres behind the target.
    dev = SimulatedTouchBackend(PARAMS, rng=np.random.default_rng(0))
    hand = SESSION.hand
    assert hand is not None
    t, worst = 0.0, 0.0
    dev.step(t)
    while t < SESSION.duration:
        target, velocity, _ = SESSION.sample(t)
        T, twist = dev.handle_pose(), dev.handle_twist()
        dev.apply_hand_force(hand.force(target, T[:3, 3], velocity, twist[:3]),
                             hand.torque(np.eye(3), T[:3, :3], twist[3:]))
        t += 1e-3
        dev.step(t)
        worst = max(worst, float(np.linalg.norm(dev.handle_pose()[:3, 3] - target)))
        q = dev.joint_positions
        assert np.all(q >= PARAMS.joint_limits[:, 0]) and np.all(q <= PARAMS.joint_limits[:, 1])
    assert worst < 2e-3


# -- strictness (issue 25 item 6) ----------------------------------------------------------
def _device(tmp_path, edit):
    raw = yaml.safe_load((config_dir() / 'devices' / 'touch.yaml').read_text())
    edit(raw)
    path = tmp_path / 'device.yaml'
    path.write_text(yaml.safe_dump(raw))
    return path


@pytest.mark.parametrize('edit, match', [
    (lambda r: r['amplifier'].update(current_limt=r['amplifier'].pop('current_limit')),
     r'missing field amplifier\.current_limit'),
    (lambda r: r.update(peak_forse=1.0), r'unknown field\(s\) peak_forse'),
    (lambda r: r['motor'].update(k_e=0.02), r'unknown field\(s\) motor\.k_e'),
    (lambda r: r.pop('peak_force'), r'missing field peak_force'),
    (lambda r: r.update(peak_force=-3.3), r'peak_force must be > 0.0, got -3\.3'),
    (lambda r: r['amplifier'].update(current_limit=0.0),
     r'amplifier\.current_limit must be > 0.0, got 0\.0'),
    (lambda r: r['amplifier'].update(supply_voltage=-12.0),
     r'amplifier\.supply_voltage must be > 0.0'),
])
def test_device_file_misspelled_missing_negative_or_unknown_is_refused(tmp_path, edit, match):
    path = _device(tmp_path, edit)
    with pytest.raises(ValueError, match=match) as info:
        load_device_config(path)
    assert str(path) in str(info.value)
