"""Wall contact over the link, the whole graph: the runs the passivity test and sweep share.

:func:`run_contacts` runs the scripted contact session (:func:`contact_session`: one
clutch reposition to the default scene's wall, then ten contacts) through the launch
script with the link between the sites (the launch then sets the nodes' watchdogs to
outlast its outages and the drive's command age to allow its delay), and reads the
figures back from the bag: the master port's observed energy, the master's force, its
peak-to-peak a second after the first impact (the tool's contact force over
:data:`IMPACT_N`), the drift after the contacts and the contacts the tool made.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import yaml

from robo_teleop.config.device import load_device_config
from robo_teleop.config.robot import load_chain, load_home_q

PUMA = load_chain('puma560')
ROOT = Path(__file__).resolve().parents[1]
LAUNCH = ROOT / 'scripts' / 'launch_teleop.py'
MU = 2.0                       # the controller's default scale
WALL_X = 0.55                  # the default scene's wall face, slave_base x (m)
SITE = '/master_site'          # the master site's names behind the link
NODES = 'recorder,slave_sim,bilateral_controller,master_device'
ENERGY_FLOOR_J = -1e-6
SETTLE_AFTER_S = 1.0           # after the first impact
SETTLE_WINDOW_S = 0.8          # judged over this long (the hand holds still)
SETTLED_PTP_N = 0.1
DRIFT_MAX_M = 0.005
CONTACTS = 10
# The session pushes once more than the contacts judged: over the link (50 ms loss
# bursts, +-20 ms jitter) a gap now and then outlasts the controller's 0.2 s watchdog (215 ms
# in one CI run), and the hold and re-engagement that follow swallow that push.
PUSHES = CONTACTS + 1
# The tool's contact force (N, /slave/wrench) that makes an impact, and below which a
# contact has ended: the slave's own measure, whatever the master feels (its settled
# force is near 0.5 N, where a threshold on it counted noise as contacts and found the
# first impact a second late).
IMPACT_N = 2.0
RELEASED_N = 0.5
# Over the link the launch sets what the link's outages and delay ask of the nodes
# (scripts/launch_teleop.py, docs/launch.md): master_device's force_timeout_s and the
# controller's master_timeout_s outlast its loss bursts (0.2 s), and slave_sim's
# command_max_age_s allows its delay (each command carries its master pose's stamp).


def contact_session(path: Path, contacts: int = PUSHES) -> Path:
    """The operator: forward, clutch back, then ``contacts`` pushes into the wall."""
    home = load_device_config().home_position
    tool = PUMA.fk(load_home_q('puma560'))[:3, 3]
    x0 = float(home[0])
    y, z = float(home[1]), float(home[2])
    forward, back = x0 + 0.025, x0 - 0.025
    # after the reposition the tool is held 2 x 25 mm ahead of home; the hand meets the
    # wall where 2 (x - back) takes the tool the rest of the way
    touch = back + float(WALL_X - (tool[0] + MU * 0.025)) / MU
    press, clear = touch + 0.007, touch - 0.006     # 14 mm into the wall, 12 mm clear

    def move(x, duration, profile='minimum_jerk'):
        return {'type': 'move', 'to': [x, y, z], 'duration': duration, 'profile': profile}

    def hold(duration):
        return {'type': 'hold', 'duration': duration}
    segments = [hold(1.0), move(forward, 0.6), hold(0.3),
                {'type': 'clutch', 'action': 'press'}, hold(0.2), move(back, 0.8), hold(0.2),
                {'type': 'clutch', 'action': 'release'}, hold(0.5), move(clear, 0.6), hold(0.5),
                move(press, 0.4), hold(2.0), move(clear, 0.4), hold(0.3)]
    for _ in range(contacts - 1):
        segments += [move(press, 0.2), hold(0.2), move(clear, 0.2), hold(0.2)]
    segments += [move(x0 - 0.01, 0.5), hold(2.0)]
    path.write_text(yaml.safe_dump({
        'hand': {'stiffness': 300.0, 'damping': 3.0, 'rotational_stiffness': 0.02,
                 'rotational_damping': 5.0e-4},
        'start': home.tolist(), 'segments': segments}))
    return path


def run_contacts(tmp_path: Path, *, round_trip_ms: float, passivity: bool,
                 jitter_ms: float = 20.0, loss: float = 0.05, burst_ms: float = 50.0,
                 seed: int = 3, contacts: int = PUSHES) -> dict:
    """Run the contact session over the link; the figures the tests judge."""
    from robo_teleop.bag import read_bag
    from robo_teleop.ros.conversions import mapping_to_arrays
    out = tmp_path / 'o'
    delay = round_trip_ms / 2.0
    link = ([] if round_trip_ms == 0 and loss == 0 else
            ['--link-delay-ms', f'{delay}', '--link-jitter-ms', f'{min(jitter_ms, delay)}',
             '--link-loss', f'{loss}', '--link-burst-ms', f'{burst_ms}',
             '--link-seed', f'{seed}'])
    extra = ['--passivity', 'on' if passivity else 'off']
    done = subprocess.run(
        [sys.executable, str(LAUNCH), '--session',
         str(contact_session(tmp_path / 's.yaml', contacts)),
         '--out', str(out), '--no-status', '--nodes', NODES, *link, *extra],
        cwd=ROOT, capture_output=True, text=True, timeout=240)
    if done.returncode != 0:
        raise RuntimeError(f'the launch exited {done.returncode}:\n{done.stdout[-4000:]}'
                           f'{done.stderr[-2000:]}')
    prefix = SITE if link else ''
    energy, force, poses, tool, mappings, clutch, contact = [], [], [], [], [], [], []
    refused = 0
    for topic, msg, t_ns in read_bag(out / 'bag'):
        t = t_ns * 1e-9
        if topic == f'{prefix}/master/port_energy':
            energy.append((t, msg.vector.z))
        elif topic == '/master/rendered_wrench' or topic == f'{prefix}/master/rendered_wrench':
            f = msg.wrench.force
            force.append((t, np.array([f.x, f.y, f.z])))
        elif topic == f'{prefix}/master/pose':
            p = msg.pose.position
            poses.append((t, np.array([p.x, p.y, p.z])))
        elif topic == '/slave/joint_states':
            tool.append((t, PUMA.fk_fast(np.array(msg.position))[:3, 3]))
        elif topic == '/teleop/mapping':
            mappings.append(mapping_to_arrays(msg))
        elif topic == '/slave/wrench':
            f = msg.wrench.force
            contact.append((t, float(np.linalg.norm([f.x, f.y, f.z]))))
        elif topic == f'{prefix}/master/buttons':
            clutch.append((t, bool(msg.buttons[0])))
        elif topic == '/teleop/status':
            for status in msg.status:
                if status.name == '/slave_sim':
                    values = {kv.key: kv.value for kv in status.values}
                    refused = int(values.get('rejected.joint_command', refused))
    t_f = np.array([t for t, _ in force])
    f = np.array([v for _, v in force])
    magnitude = np.linalg.norm(f, axis=1)
    # the first impact: the tool's contact force over IMPACT_N once the clutch is
    # released (the reposition is the session's only clutch; free space from there on)
    clutch.sort()
    release = next(t for (t, now), (_, before) in zip(clutch[1:], clutch) if before and not now)
    t_c = np.array([t for t, _ in contact])
    f_c = np.array([v for _, v in contact])
    after = t_c > release
    impact = float(t_c[after][np.argmax(f_c[after] > IMPACT_N)])
    # contacts: over IMPACT_N after having been under RELEASED_N (a hysteresis)
    contacts_n, touching = 0, False
    for v in f_c[after]:
        if not touching and v > IMPACT_N:
            contacts_n, touching = contacts_n + 1, True
        elif touching and v < RELEASED_N:
            touching = False
    window = (t_f > impact + SETTLE_AFTER_S) & (t_f < impact + SETTLE_AFTER_S + SETTLE_WINDOW_S)
    mu, offset, _ = [m for m in mappings if m[2]][-1]
    # free space at the end: the tool against the mapped hand, once both came to rest (up
    # to the earlier of their last samples: the master site may stop first, its last
    # pose then older than the window behind the tool's)
    t_end = min(tool[-1][0], poses[-1][0])
    end_tool = np.mean([p for t, p in tool if t_end - 1.0 < t < t_end - 0.2], axis=0)
    end_hand = np.mean([p for t, p in poses if t_end - 1.0 < t < t_end - 0.2], axis=0)
    return {
        'energy_min_j': min(e for _, e in energy),
        'force_max_n': float(magnitude.max()),
        'settled_ptp_n': float(np.ptp(f[window][:, 0])) if window.sum() > 10 else np.inf,
        'settled_force_n': float(np.mean(magnitude[window])) if window.sum() else 0.0,
        'settle_samples': int(window.sum()),
        'drift_m': float(np.linalg.norm(end_tool - (mu * end_hand - offset))),
        'contacts_n': contacts_n,
        # the master's force crossing 0.5 N upward: 10 without chatter, if it settles above
        'master_crossings_n': int(np.sum(np.diff((magnitude > 0.5).astype(int)) == 1)),
        # joint commands the drive refused (slave_sim's last status): 0 unless the link's
        # delay outgrows the drive's command age
        'commands_refused_n': refused,
    }


