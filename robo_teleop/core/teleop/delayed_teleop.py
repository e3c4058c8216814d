"""A delayed bilateral teleoperator against a stiff wall: the pure test bed of the passivity.

One axis, the wall's normal ``x`` (m; the environment fills ``x > wall_position``), in
steps of ``dt`` (1 ms, both sites at 1 kHz). Position-force architecture, as the graph:

- the master site: a handle of mass ``hand_mass`` (device and hand) held by the operator,
  a spring-damper pulling it toward a target, ``F_h = k_h (x_target - x_m) - b_h v_m``;
  the device renders the force feedback of the newest backward packet through the
  :class:`ImpedancePassivityController` (fading the force with its credit, harvesting
  the hand's work into its reserve and the slave's, the exact cut last); the handle moves
  by semi-implicit Euler; every step it sends ``x_m`` and the ``E_in`` it passes on;
- the forward link (:class:`LinkModel`): ``round_trip_s / 2`` each way, the jitter (capped
  at the one-way delay: a delay cannot be negative), the loss and its bursts; a lost
  packet leaves the far side holding the last one it got;
- the slave site: the tool target ``mu x_m`` of the newest forward packet, approached at
  most at ``max_slave_speed`` (the controller's velocity limits); its step is the
  velocity the :class:`AdmittancePassivityController` cuts, drift-absorbs and
  drift-corrects; a stiff servo puts the tool where commanded; the wall pushes back with
  ``k_w`` times the penetration; every step it sends the force feedback
  ``saturate(-k_f F_env)`` (the device's peak ``force_limit``) and its port's ``E_in``
  and ``E_out``.

The passivity controllers' power scales follow from the mapping: ``k_f / mu`` at the
master, ``mu / k_f`` at the slave. With ``passivity`` False the controllers only observe
(their energies show what the channel would have needed), the forces and velocities pass.
Everything random is the links' seeds, so a run is repeatable.

>>> run = simulate_delayed_teleop(hand_targets(contacts=1, hold_s=2.0),
...                               DelayedTeleopSettings(round_trip_s=0.1))
>>> bool(run.energy_observed_master.min() >= -1e-9), run.impact_time_s is not None
(True, True)
>>> bool(abs(run.master_force).max() <= 3.3)
True
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, fields

import numpy as np

from robo_teleop.core.math.validation import (
    as_finite_array,
    as_finite_scalar,
    as_non_negative_scalar,
    as_positive_scalar,
)
from robo_teleop.core.teleop.link_model import LinkModel
from robo_teleop.core.teleop.passivity import (
    DEFAULT_DRIFT_GAIN,
    DEFAULT_MAX_DRIFT_SPEED,
    DEFAULT_REMOTE_RESERVE_J,
    DEFAULT_RESERVE_J,
    TOUCH_MAX_DAMPING,
    AdmittancePassivityController,
    ImpedancePassivityController,
)

__all__ = ['DelayedTeleopRun', 'DelayedTeleopSettings', 'hand_targets',
           'simulate_delayed_teleop']

#: The operator's approach: 2 cm before the wall, 1 cm into it, at 5 cm/s.
DEFAULT_START = -0.02
DEFAULT_DEPTH = 0.01
DEFAULT_HAND_SPEED = 0.05


@dataclass(frozen=True)
class DelayedTeleopSettings:
    """The run's settings (SI). Defaults: a Touch-class master (3.3 N peak, 4 N s/m), a
    hand holding the stylus (300 N/m, 4 N s/m; with the handle 0.2 kg), a 3000 N/m wall
    felt as 300 N/m (``force_gain`` 0.1, ``scale`` 1), the issue's channel (100 ms round
    trip, +-20 ms jitter, 5 % loss in 50 ms bursts), the full passivity laws
    (``reserve_j`` and ``remote_reserve_j`` 3 mJ in the master's units, ``absorb_drift``;
    0, 0 and False: the bare exact law, docs/passivity.md)."""

    round_trip_s: float = 0.1
    jitter_s: float = 0.02
    loss: float = 0.05
    burst_s: float = 0.05
    seed: int = 0
    passivity: bool = True
    dt: float = 0.001
    scale: float = 1.0                      # mu: slave motion per master motion
    force_gain: float = 0.1                 # k_f: master force per contact force
    force_limit: float = 3.3                # N, the device's peak
    max_damping: float = TOUCH_MAX_DAMPING  # N s/m
    wall_stiffness: float = 3000.0          # N/m
    wall_position: float = 0.0              # m, slave frame
    hand_mass: float = 0.2                  # kg, handle and hand
    hand_stiffness: float = 300.0           # N/m
    hand_damping: float = 4.0               # N s/m
    max_slave_speed: float = 0.5            # m/s
    drift_gain: float = DEFAULT_DRIFT_GAIN          # 1/s
    max_drift_speed: float = DEFAULT_MAX_DRIFT_SPEED  # m/s
    absorb_drift: bool = True
    reserve_j: float = DEFAULT_RESERVE_J            # J, master units
    remote_reserve_j: float = DEFAULT_REMOTE_RESERVE_J  # J, master units

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in ('passivity', 'absorb_drift'):
                if not isinstance(value, bool):
                    raise ValueError(f'{f.name} must be a bool, got {value!r}')
            elif f.name == 'seed':
                if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                    raise ValueError(f'seed must be an int >= 0, got {value!r}')
            elif f.name == 'wall_position':
                as_finite_scalar(value, f.name)
            elif f.name in ('dt', 'scale', 'force_gain', 'wall_stiffness', 'hand_mass',
                            'max_slave_speed'):
                as_positive_scalar(value, f.name)
            else:
                as_non_negative_scalar(value, f.name)
        if self.loss > 1.0:
            raise ValueError(f'loss must be within [0, 1], got {self.loss!r}')


@dataclass(frozen=True)
class DelayedTeleopRun:
    """A run's time series, one entry per step (N,), SI. Forces along ``x``: the master's
    as rendered (``master_force``) and as received (``feedback_force``), the contact force
    on the wall (``contact_force``, >= 0). Positions: the hand's target, the handle
    (``master_position``), the tool (``slave_position``) and its drift (where the mapping
    puts it minus where it is commanded). Energies (J) per port: observed and dissipated.
    ``impact_time_s``: the first step the tool touches the wall (None: never)."""

    time: np.ndarray
    hand_target: np.ndarray
    master_position: np.ndarray
    master_velocity: np.ndarray
    master_force: np.ndarray
    feedback_force: np.ndarray
    slave_position: np.ndarray
    contact_force: np.ndarray
    drift: np.ndarray
    energy_observed_master: np.ndarray
    energy_observed_slave: np.ndarray
    energy_dissipated_master: np.ndarray
    energy_dissipated_slave: np.ndarray
    impact_time_s: float | None
    settings: DelayedTeleopSettings

    def window(self, start_s: float, end_s: float = math.inf) -> np.ndarray:
        """A boolean mask (N,) of the steps with ``start_s <= t < end_s``."""
        return (self.time >= start_s) & (self.time < end_s)

    def peak_to_peak(self, series: np.ndarray, start_s: float, end_s: float = math.inf
                     ) -> float:
        """``max - min`` of ``series`` (N,) over ``[start_s, end_s)``; 0 for no step."""
        part = series[self.window(start_s, end_s)]
        return float(part.max() - part.min()) if part.size else 0.0


def hand_targets(*, contacts: int = 1, start: float = DEFAULT_START,
                 depth: float = DEFAULT_DEPTH, speed: float = DEFAULT_HAND_SPEED,
                 hold_s: float = 3.0, release_s: float = 1.0, lead_s: float = 0.1,
                 dt: float = 0.001) -> np.ndarray:
    """The operator's target (N,) m, every ``dt`` s: ``lead_s`` at ``start``, then per
    contact a move at ``speed`` (m/s) to ``depth`` (m, past the wall at 0), ``hold_s``
    there, a move back to ``start`` and ``release_s`` there.

    >>> x = hand_targets(contacts=2, hold_s=0.1, release_s=0.1, lead_s=0.0, dt=0.01)
    >>> x.shape, float(x.max()), float(x[-1])
    ((280,), 0.01, -0.02)
    """
    contacts = int(as_non_negative_scalar(contacts, 'contacts'))
    start = as_finite_scalar(start, 'start')
    depth = as_finite_scalar(depth, 'depth')
    speed = as_positive_scalar(speed, 'speed')
    hold_s = as_non_negative_scalar(hold_s, 'hold_s')
    release_s = as_non_negative_scalar(release_s, 'release_s')
    lead_s = as_non_negative_scalar(lead_s, 'lead_s')
    dt = as_positive_scalar(dt, 'dt')
    move = np.linspace(start, depth, max(round(abs(depth - start) / speed / dt), 1) + 1)[1:]
    press = np.concatenate([move, np.full(round(hold_s / dt), depth),
                            move[::-1][1:], [start], np.full(round(release_s / dt), start)])
    return np.concatenate([np.full(round(lead_s / dt), start)] + [press] * contacts)


class _Channel:
    """One way of the link: packets in flight by due time; the newest due one is held."""

    def __init__(self, model: LinkModel, first) -> None:
        self.model = model
        self.flight: deque = deque()
        self.held = first

    def send(self, t: float, packet) -> None:
        due = self.model.admit(t)
        if due is not None:
            self.flight.append((due, packet))

    def deliver(self, t: float):
        flight = self.flight
        while flight and flight[0][0] <= t:
            self.held = flight.popleft()[1]
        return self.held


def simulate_delayed_teleop(hand_target, settings: DelayedTeleopSettings | None = None
                            ) -> DelayedTeleopRun:
    """Run the teleoperator for ``len(hand_target)`` steps: ``hand_target`` (N,) m, the
    operator's target each step (:func:`hand_targets`), ``settings`` the run's.

    Both sites start at rest at ``hand_target[0]`` (the tool at ``mu`` times it), in
    agreement, with empty counters.

    >>> run = simulate_delayed_teleop(np.full(200, -0.01),
    ...                               DelayedTeleopSettings(round_trip_s=0.0, jitter_s=0.0))
    >>> float(run.master_force.max()), float(run.slave_position[-1])
    (0.0, -0.01)
    """
    s = DelayedTeleopSettings() if settings is None else settings
    target = as_finite_array(hand_target, 'hand_target', (None,))
    if target.size == 0:
        raise ValueError('hand_target must hold at least one step')
    n, dt, mu, k_f = target.size, s.dt, s.scale, s.force_gain
    one_way = s.round_trip_s / 2.0
    jitter = min(s.jitter_s, one_way)
    forward = _Channel(LinkModel(one_way, jitter, s.loss, s.burst_s, seed=2 * s.seed),
                       (float(target[0]), 0.0))
    backward = _Channel(LinkModel(one_way, jitter, s.loss, s.burst_s, seed=2 * s.seed + 1),
                        (0.0, 0.0, 0.0))
    master_pc = ImpedancePassivityController(max_damping=s.max_damping,
                                             power_scale=k_f / mu, enabled=s.passivity,
                                             reserve_j=s.reserve_j,
                                             remote_reserve_j=s.remote_reserve_j,
                                             force_limit=s.force_limit)
    slave_pc = AdmittancePassivityController(drift_gain=s.drift_gain,
                                             max_drift_speed=s.max_drift_speed,
                                             power_scale=mu / k_f, enabled=s.passivity,
                                             absorb_drift=s.absorb_drift)
    out = {name: np.empty(n) for name in (
        'master_position', 'master_velocity', 'master_force', 'feedback_force',
        'slave_position', 'contact_force', 'drift', 'energy_observed_master',
        'energy_observed_slave', 'energy_dissipated_master', 'energy_dissipated_slave')}
    x_m, v_m = float(target[0]), 0.0
    x_s = x_nominal = mu * x_m
    slave_step = s.max_slave_speed * dt
    force_vector, motion_vector = np.zeros(3), np.zeros(3)
    impact = None
    for k in range(n):
        t = k * dt
        # -- master site: render the newest feedback, move, send.
        feedback, slave_energy_in, slave_energy_out = backward.deliver(t)
        master_pc.receive(slave_energy_in, slave_energy_out)
        force_vector[0], motion_vector[0] = feedback, v_m
        rendered = float(master_pc.step(force_vector, motion_vector, dt)[0])
        forward.send(t, (x_m, master_pc.energy_in_j))
        out['master_position'][k], out['master_velocity'][k] = x_m, v_m
        out['master_force'][k], out['feedback_force'][k] = rendered, feedback
        hand = s.hand_stiffness * (target[k] - x_m) - s.hand_damping * v_m
        v_m += (hand + rendered) / s.hand_mass * dt
        x_m += v_m * dt
        # -- slave site: follow the newest master position, cut, move, send.
        master_position, master_energy_in = forward.deliver(t)
        slave_pc.receive(master_energy_in)
        step = min(max(mu * master_position - x_nominal, -slave_step), slave_step)
        x_nominal += step
        contact = s.wall_stiffness * max(x_s - s.wall_position, 0.0)
        if impact is None and contact > 0.0:
            impact = t
        force_vector[0], motion_vector[0] = contact, step / dt
        velocity = float(slave_pc.step(motion_vector, force_vector, dt)[0])
        feedback = min(max(-k_f * contact, -s.force_limit), s.force_limit)
        backward.send(t, (feedback, slave_pc.energy_in_j, slave_pc.energy_out_j))
        out['slave_position'][k], out['contact_force'][k] = x_s, contact
        x_s += velocity * dt
        out['drift'][k] = x_nominal - x_s
        out['energy_observed_master'][k] = master_pc.energy_observed_j
        out['energy_observed_slave'][k] = slave_pc.energy_observed_j
        out['energy_dissipated_master'][k] = master_pc.energy_dissipated_j
        out['energy_dissipated_slave'][k] = slave_pc.energy_dissipated_j
    return DelayedTeleopRun(time=np.arange(n) * dt, hand_target=target, impact_time_s=impact,
                            settings=s, **out)
