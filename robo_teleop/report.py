"""The run report: how well the slave followed, read back from the recorded bag.

    python -m robo_teleop.report runs/demo/bag runs/demo/report

writes PNG plots (tool paths, tracking error, force feedback, loop-period
histogram, latency) and ``metrics.json``. Everything is computed from the
bag alone, decoded with mcap-ros2-support (:func:`robo_teleop.bag.read_bag`):

- tracking error: the commanded tool position FK(q_cmd) (where the controller
  wanted the tool, after scaling, clutch and limits) against the measured one,
  FK of /slave/joint_states (or /slave/ee_pose), at the same instant, in free
  space (commands while the wrist sensor reads over 1 N are left out and
  counted as ``tracking_contact_samples``);
- latency master -> command: a command's receive time minus its header stamp,
  which the controller copies from the master pose it was computed from;
- loop period: the spacing of the commands' receive times (the recorder's
  view: a starved recorder widens it);
- the loop is judged from ``SETTLE_S`` after the last of its streams
  (/master/pose, /slave/joint_command, /slave/joint_states) first arrives: the
  nodes' start-up (imports, discovery, the master joining last) is not
  teleoperation (``judged_from_s`` says where, from the bag's first message);
- the controller's own cycle over the whole run, on its clock
  (``controller_rate_hz``, ``controller_period_*``, ``controller_latency_*``:
  master stamp -> command sent), from its last /teleop/status in the bag;
- latency master -> command at the slave and -> the slave joint state
  computed with it: slave_sim's own run-long figures, likewise
  (``slave_command_latency_*``, ``slave_state_latency_*``);
- the channel's transparency and passivity (:func:`transparency_metrics`): the
  delays seen each way, the free-space force at the hand's speed, the stiffness
  transmitted in contact against the environment's, the drift at the end, the
  ports' energies (``passivity.png``);
- the virtual fixtures, when master_device rendered some: the handle's depth in
  the ``master_base`` forbidden regions over time, the largest force rendered
  (/master/rendered_wrench), the slave tool's clearance from the ``slave_base``
  ones (:func:`fixture_metrics`);
- why tracking suffered, when it did: the physics steps slave_sim dropped
  behind real time (``slave_dropped_steps``, 1 ms each) and the cycles the
  controller's following-error window held the command for the arm
  (``controller_following_cycles``), from their last status;
- ``targets``: each figure against the teleop targets (``TARGETS``). The timing
  ones are for an exchange of 500 Hz to 1 kHz (``loop_rate_set_hz``), the rate
  judged against 95 % of the rate set, the long cycles as a count a minute
  (``controller_periods_over_5ms_per_minute``: a shared host stalls now and then);
  a loop set slower is judged on tracking alone, the others listed under
  ``targets_not_judged`` with the reason. The loop's rate and period are
  judged on the controller's own clock when its status is in the bag; the
  recorder's receive spacing (``loop_*``) then goes under
  ``targets_not_judged`` too (a recorder under the normal scheduler beside a
  real-time loop receives in bursts).
"""
from __future__ import annotations

import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from robo_teleop.bag import read_bag
from robo_teleop.config.robot import load_chain

# Targets the report checks (docs/design.md, "Targets" and the teleop issue). Latency, master
# stamp -> command, is judged where the loop sends it and where the slave receives it;
# the recorder's receive times (its middleware's, ahead of its queue) are shown, not
# judged: a starved recorder's listener is late too, and a starved recorder is no slower loop.
TARGETS = {
    'tracking_rms_mm': 2.0,
    'controller_latency_p50_ms': 1.0,
    'controller_latency_p99_ms': 2.5,
    'slave_command_latency_p50_ms': 1.0,
    'slave_command_latency_p99_ms': 2.5,
    'loop_period_max_ms': 5.0,
    'loop_rate_hz_min': 950.0,
    'controller_periods_over_5ms_per_minute': 5.0,
    'controller_rate_hz_min': 950.0,
}
# The timing targets are for an exchange of 1 kHz, or of 500 Hz and up between 1 kHz local
# loops (the launch script's --exchange-rate-hz): the rates then judged against 95 % of
# the rate set. A loop set slower (--loop-rate-hz) is judged on tracking alone.
JUDGED_RATE_HZ = 1000.0
MIN_JUDGED_RATE_HZ = 500.0
RATE_TARGETS = ('loop_rate_hz_min', 'controller_rate_hz_min')
UNTIMED_TARGETS = ('tracking_rms_mm',)


def _stamp(header) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def load_series(bag: str | Path) -> dict[str, dict[str, np.ndarray]]:
    """The arrays the report needs, per topic: receive times and values."""
    raw: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    counts: dict[str, int] = defaultdict(int)
    # each node's status values over the run: (receive time, values)
    node_status: dict[str, list[tuple[float, dict[str, str]]]] = defaultdict(list)
    for topic, msg, t_ns in read_bag(bag, truncated_ok=True):
        counts[topic] += 1
        t = t_ns * 1e-9
        if topic == '/master/pose':
            p = msg.pose.position
            raw[topic]['t'].append(t)
            raw[topic]['stamp'].append(_stamp(msg.header))
            raw[topic]['p'].append((p.x, p.y, p.z))
        elif topic == '/slave/ee_pose':
            p = msg.pose.position
            raw[topic]['t'].append(t)
            raw[topic]['stamp'].append(_stamp(msg.header))
            raw[topic]['p'].append((p.x, p.y, p.z))
        elif topic == '/slave/joint_states':
            raw[topic]['t'].append(t)
            raw[topic]['q'].append(tuple(msg.position))
            raw[topic]['names'] = list(msg.name)
        elif topic == '/slave/joint_command':
            raw[topic]['t'].append(t)
            raw[topic]['stamp'].append(_stamp(msg.header))
            raw[topic]['q'].append(tuple(msg.position))
            raw[topic]['names'] = list(msg.name)
        elif topic in ('/master/force_feedback', '/master/rendered_wrench',
                       f'{SITE}/master/force_feedback'):
            f = msg.wrench.force
            raw[topic]['t'].append(t)
            raw[topic]['stamp'].append(_stamp(msg.header))
            raw[topic]['f'].append((f.x, f.y, f.z))
        elif topic in ('/master/port_energy', '/slave/port_energy',
                       f'{SITE}/master/port_energy'):
            v = msg.vector
            raw[topic]['t'].append(t)
            raw[topic]['e'].append((v.x, v.y, v.z))
        elif topic in (f'{SITE}/master/pose',):
            p = msg.pose.position
            raw[topic]['t'].append(t)
            raw[topic]['stamp'].append(_stamp(msg.header))
            raw[topic]['p'].append((p.x, p.y, p.z))
        elif topic == '/teleop/mapping' and len(msg.data) == 5:
            raw[topic]['t'].append(t)
            raw[topic]['m'].append(tuple(msg.data))
        elif topic == '/slave/wrench':
            f = msg.wrench.force
            raw[topic]['t'].append(t)
            raw[topic]['f'].append((f.x, f.y, f.z))
        elif topic == '/teleop/status':
            for st in msg.status:
                node_status[st.name.rsplit('/', 1)[-1]].append(
                    (t, {kv.key: kv.value for kv in st.values}))
    series = {topic: {k: (np.asarray(v) if k != 'names' else v) for k, v in d.items()}
              for topic, d in raw.items()}
    series['_counts'] = dict(counts)
    series['_status_history'] = dict(node_status)
    return series


SITE = '/master_site'   # the master site's names behind the link (scripts/launch_teleop.py)
MATCH_WINDOW_S = 0.02   # a command and a tool sample farther apart than this are not compared
CONTACT_N = 1.0         # a wrist force above this is contact: no free-space tracking there


# metrics.json key <- (node, its run-long /teleop/status key)
RUN_LONG_STATUS = (
    ('slave_command_latency_p50_ms', 'slave_sim', 'command_latency_ms_p50'),
    ('slave_command_latency_p99_ms', 'slave_sim', 'command_latency_ms_p99'),
    ('slave_state_latency_p50_ms', 'slave_sim', 'state_latency_ms_p50'),
    ('slave_state_latency_p99_ms', 'slave_sim', 'state_latency_ms_p99'),
    ('controller_rate_hz', 'bilateral_controller', 'run_rate_hz'),
    ('controller_period_p50_ms', 'bilateral_controller', 'run_period_ms_p50'),
    ('controller_period_p99_ms', 'bilateral_controller', 'run_period_ms_p99'),
    ('controller_period_max_ms', 'bilateral_controller', 'run_period_ms_max'),
    ('controller_periods_over_5ms', 'bilateral_controller', 'run_periods_over_5ms'),
    ('controller_cycles', 'bilateral_controller', 'run_cycles'),
    ('controller_latency_p50_ms', 'bilateral_controller', 'run_latency_ms_p50'),
    ('controller_latency_p99_ms', 'bilateral_controller', 'run_latency_ms_p99'),
    # Why tracking suffered, when it did: the simulated world fell behind real time
    # (1 ms a step dropped) and the controller's following-error window waited for it.
    ('slave_dropped_steps', 'slave_sim', 'dropped_steps'),
    ('controller_following_cycles', 'bilateral_controller', 'following_cycles'),
)


def _nearest(t_query: np.ndarray, t_ref: np.ndarray) -> np.ndarray:
    """Index into sorted ``t_ref`` of the sample nearest each ``t_query``."""
    i = np.clip(np.searchsorted(t_ref, t_query), 1, len(t_ref) - 1)
    return np.where(np.abs(t_ref[i - 1] - t_query) <= np.abs(t_ref[i] - t_query), i - 1, i)


LOOP_STREAMS = ('/master/pose', '/slave/joint_command', '/slave/joint_states')
SETTLE_S = 1.0
#: The nodes whose run-long figures (``~/reset_statistics``) the report and the bench read.
RUN_LONG_NODES = ('bilateral_controller', 'slave_sim')


def last_status(series: dict, until: float = np.inf) -> dict[str, dict[str, str]]:
    """Each node's last status values received at or before ``until`` (s)."""
    last = {}
    for node, history in series.get('_status_history', {}).items():
        before = [values for t, values in history if t <= until]
        if before:
            last[node] = before[-1]
    return last


def loop_start(series: dict) -> float | None:
    """Receive time (s) from which the loop is judged: ``SETTLE_S`` after the last of
    its recorded streams began; None with none of them recorded."""
    firsts = [series[k]['t'][0] for k in LOOP_STREAMS
              if k in series and len(series[k].get('t', []))]
    return max(firsts) + SETTLE_S if firsts else None


def compute_metrics(series: dict, *, robot: str = 'puma560',
                    since: float | None = None, until: float | None = None) -> dict:
    """metrics.json's content (SI in the names: _mm, _ms, _hz, _n).

    The loop's figures (period, latency, tracking) cover commands received from
    ``since`` (s, the bag's receive clock; default :func:`loop_start`) to ``until``
    (default: the end), or all of them when fewer than a second's worth fall
    between; the nodes' run-long figures are their last status up to ``until``.
    """
    counts = series['_counts']
    times = [d['t'] for k, d in series.items() if not k.startswith('_') and len(d.get('t', []))]
    t0 = min(t[0] for t in times) if times else 0.0
    t1 = max(t[-1] for t in times) if times else 0.0
    m: dict = {'duration_s': t1 - t0, 'message_counts': counts,
               'rates_hz': {k: v / (t1 - t0) for k, v in counts.items()} if t1 > t0 else {}}
    cmd, ee = series.get('/slave/joint_command'), series.get('/slave/ee_pose')
    since = loop_start(series) if since is None else since
    lo = -np.inf if since is None else since
    hi = np.inf if until is None else until
    if cmd is not None:
        keep = (cmd['t'] >= lo) & (cmd['t'] <= hi)
        if keep.sum() >= 1000:
            cmd = {k: (v[keep] if k != 'names' else v) for k, v in cmd.items()}
            if since is not None:
                m['judged_from_s'] = float(since - t0)
    if cmd is not None and len(cmd['t']) > 10:
        period = np.diff(cmd['t'])
        m.update(loop_rate_hz=float(1.0 / period.mean()),
                 loop_period_p50_ms=float(np.percentile(period, 50) * 1e3),
                 loop_period_p99_ms=float(np.percentile(period, 99) * 1e3),
                 loop_period_max_ms=float(period.max() * 1e3))
        latency = cmd['t'] - cmd['stamp']
        m.update(latency_p50_ms=float(np.percentile(latency, 50) * 1e3),
                 latency_p99_ms=float(np.percentile(latency, 99) * 1e3))
        js = series.get('/slave/joint_states')
        chain = load_chain(robot)
        if js is not None and len(js['t']) > 10:       # the tool from the measured joints
            order = [js['names'].index(n) for n in chain.joint_names]
            tool_t, tool_p = js['t'], chain.fk_batch(js['q'][:, order])[:, :3, 3]
        elif ee is not None and len(ee['t']) > 10:     # else the kinematics node's pose
            tool_t, tool_p = ee['t'], ee['p']
        else:
            tool_t = None
        if tool_t is not None:
            order = [cmd['names'].index(n) for n in chain.joint_names]
            x_cmd = chain.fk_batch(cmd['q'][:, order])[:, :3, 3]
            # the tool's measured position when each command was received (one clock);
            # a command with no measurement near it (the recorder found the two topics
            # at different moments, a gap in the stream) has no tracking error to give
            j = _nearest(cmd['t'], tool_t)
            near = np.abs(tool_t[j] - cmd['t']) <= MATCH_WINDOW_S
            # Tracking is judged in free space (the teleop issue's figure): pressing into
            # a wall, the command is inside it and the tool is not, by design.
            wrench = series.get('/slave/wrench')
            if wrench is not None and len(wrench['t']):
                k = _nearest(cmd['t'], wrench['t'])
                contact = np.linalg.norm(wrench['f'][k], axis=1) > CONTACT_N
                m['tracking_contact_samples'] = int((near & contact).sum())
                near &= ~contact
            err = np.linalg.norm(x_cmd[near] - tool_p[j[near]], axis=1)
            m['tracking_samples'] = int(near.sum())
            if near.any():
                m.update(tracking_rms_mm=float(np.sqrt(np.mean(err ** 2)) * 1e3),
                         tracking_max_mm=float(err.max() * 1e3),
                         tracking_p95_mm=float(np.percentile(err, 95) * 1e3))
            series['_tracking'] = {'t': cmd['t'][near], 'err': err, 'x_cmd': x_cmd}
    # The nodes' own figures over the whole run, from their last status.
    status = last_status(series, hi)
    for metric, node, key in RUN_LONG_STATUS:
        value = status.get(node, {}).get(key)
        if value is not None:
            m[metric] = float(value)
    ff = series.get('/master/force_feedback')
    if ff is not None and len(ff['t']):
        norm = np.linalg.norm(ff['f'], axis=1)
        m.update(force_feedback_max_n=float(norm.max()),
                 force_feedback_mean_n=float(norm.mean()))
    m.update(fixture_metrics(series, status.get('master_device', {}), robot=robot))
    m.update(transparency_metrics(series, robot=robot))
    if (set_hz := status.get('bilateral_controller', {}).get('rate_set_hz')) is not None:
        m['loop_rate_set_hz'] = float(set_hz)
    set_hz = m.get('loop_rate_set_hz', JUDGED_RATE_HZ)
    timed = set_hz >= MIN_JUDGED_RATE_HZ - 0.5
    if m.get('controller_cycles') and m.get('controller_rate_hz'):
        minutes = m['controller_cycles'] / m['controller_rate_hz'] / 60.0
        m['controller_periods_over_5ms_per_minute'] = m.get('controller_periods_over_5ms',
                                                         0.0) / minutes
    checks, not_judged = {}, {}
    for key, bound in TARGETS.items():
        metric = key.removesuffix('_min')
        if metric not in m:
            continue
        if not timed and key not in UNTIMED_TARGETS:
            not_judged[key] = (f'for an exchange of {MIN_JUDGED_RATE_HZ:.0f} Hz or more; this '
                               f'one was set to {m["loop_rate_set_hz"]:g} Hz')
            continue
        if key in RATE_TARGETS:
            bound = bound * set_hz / JUDGED_RATE_HZ
        own = key.replace('loop_', 'controller_', 1)
        if key.startswith('loop_') and own.removesuffix('_min') in m:
            # As for latency: a starved recorder's spacing is no slower loop.
            not_judged[key] = ("the recorder's receive spacing; the loop is judged on the "
                               "controller's own clock (controller_*)")
            continue
        ok = m[metric] >= bound if key.endswith('_min') else m[metric] <= bound
        checks[key] = {'value': m[metric], 'bound': bound, 'ok': bool(ok)}
    m['targets'] = checks
    if not_judged:
        m['targets_not_judged'] = not_judged
    return m


def _p50_p99_ms(x: np.ndarray) -> tuple[float, float]:
    return float(np.percentile(x, 50) * 1e3), float(np.percentile(x, 99) * 1e3)


def transparency_metrics(series: dict, *, robot: str = 'puma560') -> dict:
    """How transparent the channel was (issue 26): the delays seen each way, the force the
    operator felt in free space and at what hand speed, the stiffness transmitted in
    contact, the drift left at the end, and each port's least observed energy.

    - ``delay_master_to_slave_ms_p50/_p99``: a pose's arrival on the slave site (the
      recorder's) minus its stamp; ``delay_slave_to_master_ms_*``: a force feedback's
      arrival on the master site (with the link, its ``/master_site`` name) minus its stamp;
    - ``free_space_force_n_mean/_p95`` while the slave touches nothing (wrist < 1 N), at
      ``free_space_hand_speed_mm_s`` (the hand's mean speed then);
    - ``transmitted_stiffness_n_per_m``: the slope of the master's force against the
      hand's position along the contact's direction, in contact; beside it
      ``environment_stiffness_scaled_n_per_m``, the scene's contact stiffness times the
      scale (what the hand would feel with a rigid coupling), from the scene on status;
    - ``position_drift_mm``: the tool against the mapped hand over the last 0.5 s;
    - ``energy_observed_min_j_master`` / ``_slave``: the least E_obs each port sent.
    """
    m: dict = {}
    for key, topic in (('delay_master_to_slave', '/master/pose'),
                       ('delay_slave_to_master', f'{SITE}/master/force_feedback'
                        if f'{SITE}/master/force_feedback' in series
                        else '/master/force_feedback')):
        d = series.get(topic)
        if d is not None and len(d.get('stamp', [])) > 10:
            m[f'{key}_ms_p50'], m[f'{key}_ms_p99'] = _p50_p99_ms(d['t'] - d['stamp'])
    for port, topic in (('master', f'{SITE}/master/port_energy'
                         if f'{SITE}/master/port_energy' in series else '/master/port_energy'),
                        ('slave', '/slave/port_energy')):
        e = series.get(topic)
        if e is not None and len(e['t']):
            m[f'energy_observed_min_j_{port}'] = float(e['e'][:, 2].min())
    ff = series.get(f'{SITE}/master/force_feedback', series.get('/master/force_feedback'))
    mp = series.get(f'{SITE}/master/pose', series.get('/master/pose'))
    sw = series.get('/slave/wrench')
    if ff is None or mp is None or len(ff['t']) < 10 or len(mp['t']) < 10:
        return m
    k = _nearest(ff['t'], mp['t'])
    x = mp['p'][k]
    f = ff['f']
    contact = np.zeros(len(ff['t']), bool)
    if sw is not None and len(sw['t']):
        contact = np.linalg.norm(sw['f'][_nearest(ff['t'], sw['t'])], axis=1) > CONTACT_N
    free = ~contact
    if free.sum() > 10:
        norm = np.linalg.norm(f[free], axis=1)
        m['free_space_force_n_mean'] = float(norm.mean())
        m['free_space_force_n_p95'] = float(np.percentile(norm, 95))
        v = np.linalg.norm(np.diff(mp['p'], axis=0), axis=1) / np.maximum(np.diff(mp['t']),
                                                                         1e-6)
        mask = free[np.clip(np.searchsorted(ff['t'], mp['t'][1:]), 0, len(free) - 1)]
        if mask.any():
            m['free_space_hand_speed_mm_s'] = float(np.mean(v[mask]) * 1e3)
    if contact.sum() > 50:
        fc, xc = f[contact], x[contact]
        direction = -fc.mean(axis=0)
        if np.linalg.norm(direction) > 0:
            direction = direction / np.linalg.norm(direction)
            depth, push = xc @ direction, -(fc @ direction)
            if np.ptp(depth) > 1e-4:
                m['transmitted_stiffness_n_per_m'] = float(np.polyfit(depth, push, 1)[0])
    status = last_status(series)
    ctrl = status.get('bilateral_controller', {})
    stiffness = status.get('slave_sim', {}).get('contact_stiffness')
    if stiffness is not None and 'scale' in ctrl:
        m['environment_stiffness_scaled_n_per_m'] = float(stiffness) * float(ctrl['scale'])
    js, mapping = series.get('/slave/joint_states'), series.get('/teleop/mapping')
    if js is not None and mapping is not None and len(js['t']) > 100:
        engaged = [row for row in mapping['m'] if row[4]]
        if engaged:
            mu, ox, oy, oz, _ = engaged[-1]
            chain = load_chain(robot)
            order = [js['names'].index(n) for n in chain.joint_names]
            end = js['t'] > js['t'][-1] - 0.5
            tool = chain.fk_batch(js['q'][end][:, order])[:, :3, 3].mean(axis=0)
            hand = mp['p'][mp['t'] > mp['t'][-1] - 0.5].mean(axis=0)
            m['position_drift_mm'] = float(np.linalg.norm(
                tool - (mu * hand - np.array([ox, oy, oz]))) * 1e3)
    return m


def fixture_metrics(series: dict, device_status: dict[str, str], *,
                    robot: str = 'puma560') -> dict:
    """The virtual fixtures of the run (master_device's ``fixtures_file`` on its status):
    how deep the handle went into the ``master_base`` forbidden regions
    (``fixture_penetration_max_mm``; the series ``_fixtures`` for the plot), the largest
    force the device rendered, and how close the slave's tool (FK of the measured joints)
    came to the ``slave_base`` ones (``fixture_slave_clearance_min_mm``: > 0, never in)."""
    m: dict = {}
    rendered = series.get('/master/rendered_wrench')
    if rendered is not None and len(rendered['t']):
        m['rendered_force_max_n'] = float(np.linalg.norm(rendered['f'], axis=1).max())
    name = device_status.get('fixtures_file')
    if not name:
        return m
    from robo_teleop.config.fixtures import load_fixtures
    try:
        fixtures = load_fixtures(name)
    except (OSError, ValueError) as exc:
        m['fixtures_error'] = str(exc)
        return m
    m['fixtures_file'] = name
    forbidden = [f for f in fixtures if f.kind == 'forbidden']
    master = [f for f in forbidden if f.frame == 'master_base']
    mp = series.get('/master/pose')
    if master and mp is not None and len(mp['t']):
        depth = np.array([max(0.0, max(-f.shape.signed_distance(p) for f in master))
                          for p in mp['p']])
        m['fixture_penetration_max_mm'] = float(depth.max() * 1e3)
        series['_fixtures'] = {'t': mp['t'], 'depth': depth}
    slave = [f for f in forbidden if f.frame == 'slave_base']
    js = series.get('/slave/joint_states')
    if slave and js is not None and len(js['t']):
        chain = load_chain(robot)
        order = [js['names'].index(n) for n in chain.joint_names]
        tool = chain.fk_batch(js['q'][:, order])[:, :3, 3]
        m['fixture_slave_clearance_min_mm'] = 1e3 * float(min(
            f.shape.signed_distance(p) for f in slave for p in tool))
    return m


def write_plots(series: dict, out: Path) -> list[Path]:
    """The report's PNGs; returns their paths."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    files = []
    t_base = min((d['t'][0] for k, d in series.items()
                  if not k.startswith('_') and len(d.get('t', []))), default=0.0)

    def save(fig, name):
        path = out / name
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        files.append(path)

    ee, tr, mp = series.get('/slave/ee_pose'), series.get('_tracking'), series.get('/master/pose')
    if ee is not None:
        fig, axes = plt.subplots(1, 3, figsize=(14, 4.5))
        views = ((0, 1, 'top view: x-y'), (0, 2, 'side view: x-z'), (1, 2, 'front view: y-z'))
        for ax, (i, j, name) in zip(axes, views):
            if tr is not None:
                ax.plot(tr['x_cmd'][:, i], tr['x_cmd'][:, j], label='commanded (scaled master)',
                        lw=2.5, alpha=0.5)
            ax.plot(ee['p'][:, i], ee['p'][:, j], label='slave tool', lw=1)
            ax.set(title=name, xlabel='m', ylabel='m', aspect='equal')
            ax.legend(fontsize=8)
        save(fig, 'tool_path.png')
    if mp is not None:
        fig, ax = plt.subplots(figsize=(8, 3.5))
        for i, axis in enumerate('xyz'):
            ax.plot(mp['t'] - t_base, mp['p'][:, i] * 1e3, label=f'master {axis}')
        ax.set(title='master handle position', xlabel='time [s]', ylabel='mm')
        ax.legend(fontsize=8)
        save(fig, 'master_path.png')
    if tr is not None:
        fig, ax = plt.subplots(figsize=(8, 3.5))
        ax.plot(tr['t'] - t_base, tr['err'] * 1e3, lw=0.8)
        ax.axhline(TARGETS['tracking_rms_mm'], color='r', ls='--', label='2 mm target (RMS)')
        ax.set(title='tracking error |FK(q_cmd) - x_slave|', xlabel='time [s]', ylabel='mm')
        ax.legend(fontsize=8)
        save(fig, 'tracking_error.png')
    ff, sw = series.get('/master/force_feedback'), series.get('/slave/wrench')
    if ff is not None or sw is not None:
        fig, ax = plt.subplots(figsize=(8, 3.5))
        if ff is not None:
            ax.plot(ff['t'] - t_base, np.linalg.norm(ff['f'], axis=1), label='master |F| [N]')
        if sw is not None:
            ax.plot(sw['t'] - t_base, np.linalg.norm(sw['f'], axis=1) / 10.0,
                    label='slave contact |F| / 10 [N]', alpha=0.7)
        ax.set(title='force feedback', xlabel='time [s]', ylabel='N')
        ax.legend(fontsize=8)
        save(fig, 'force_feedback.png')
    energies = [(name, series.get(topic)) for name, topic in (
        ('master port', f'{SITE}/master/port_energy'), ('master port', '/master/port_energy'),
        ('slave port', '/slave/port_energy'))]
    energies = [(n, e) for n, e in energies if e is not None and len(e['t'])]
    if energies:
        fig, ax = plt.subplots(figsize=(8, 3.5))
        for name, e in dict(energies).items():
            ax.plot(e['t'] - t_base, e['e'][:, 0] * 1e3, label=f'{name} E_in [mJ]', lw=0.8)
            ax.plot(e['t'] - t_base, e['e'][:, 1] * 1e3, label=f'{name} E_out [mJ]', lw=0.8)
            ax.plot(e['t'] - t_base, e['e'][:, 2] * 1e3, label=f'{name} E_obs [mJ]', lw=1.2)
        ax.axhline(0.0, color='k', lw=0.5)
        ax.set(title='the channel\'s energy (time-domain passivity)', xlabel='time [s]',
               ylabel='mJ')
        ax.legend(fontsize=7, ncol=2)
        save(fig, 'passivity.png')
    fx, rw = series.get('_fixtures'), series.get('/master/rendered_wrench')
    if fx is not None:
        fig, ax = plt.subplots(figsize=(8, 3.5))
        ax.plot(fx['t'] - t_base, fx['depth'] * 1e3, label='handle depth in a forbidden '
                'region [mm]')
        if rw is not None:
            ax.plot(rw['t'] - t_base, np.linalg.norm(rw['f'], axis=1),
                    label='rendered |F| [N]', alpha=0.7)
        ax.set(title='virtual fixtures: penetration and rendered force', xlabel='time [s]')
        ax.legend(fontsize=8)
        save(fig, 'fixtures.png')
    cmd = series.get('/slave/joint_command')
    if cmd is not None and len(cmd['t']) > 10:
        fig, ax = plt.subplots(figsize=(6, 3.5))
        ax.hist(np.diff(cmd['t']) * 1e3, bins=100, log=True)
        ax.set(title='controller command period', xlabel='ms', ylabel='count')
        save(fig, 'loop_period.png')
        fig, ax = plt.subplots(figsize=(6, 3.5))
        ax.hist((cmd['t'] - cmd['stamp']) * 1e3, bins=100, log=True)
        ax.set(title='latency: master stamp -> command received', xlabel='ms', ylabel='count')
        save(fig, 'latency.png')
    return files


def write_report(bag: str | Path, out: str | Path, *, robot: str = 'puma560') -> dict:
    """Read ``bag``, write the plots and metrics.json into ``out``; return the metrics."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    series = load_series(bag)
    metrics = compute_metrics(series, robot=robot)
    metrics['plots'] = [p.name for p in write_plots(series, out)]
    (out / 'metrics.json').write_text(json.dumps(metrics, indent=2, sort_keys=True) + '\n')
    return metrics


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print('usage: python -m robo_teleop.report BAG_DIR REPORT_DIR', file=sys.stderr)
        return 2
    metrics = write_report(argv[0], argv[1])
    print(json.dumps({k: v for k, v in metrics.items() if k != 'message_counts'}, indent=2))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
