"""Time-domain passivity for the delayed channel: the power-network observers and controllers.

The channel between the sites (the link, the two controllers' mapping and scaling) is a
two-port. At each port the network exerts a force on what is attached there and that
thing moves with a velocity:

- the master port: ``F_m`` the force the device renders on the handle (N), ``v_m`` the
  handle's velocity (m/s); the network receives a velocity and returns a force
  (impedance causality);
- the slave port: ``F_s`` the force the tool exerts on the environment (N), ``v_s`` the
  tool's velocity (m/s); the network receives a force and returns a velocity command
  (admittance causality).

Sign convention: the power the network delivers at a port is ``P = F . v`` (W).
``P > 0`` leaves the network (the device pushes the hand along its motion, the tool pushes
into the environment), ``P < 0`` enters it (the hand pushes against the rendered force,
the environment pushes the tool back). :class:`PortEnergy` splits it by sign into two
monotone counters,

    E_in(n)  = E_in(n-1)  + max(-P(n), 0) dt,     E_out(n) = E_out(n-1) + max(P(n), 0) dt

The power network (Ryu and Preusche; Artigas, Ryu, Preusche et al.): energy that leaves at one
port must have entered at the other, so each side observes

    E_obs,m(n) = c_m E_in,s(n - T_sm) - E_out,m(n)
    E_obs,s(n) = c_s E_in,m(n - T_ms) - E_out,s(n)

with ``E_in`` of the far side as its latest packet carried it. ``E_in`` only grows, so an
older value (a delayed, lost or held packet) is smaller: the observer only errs on the
safe side. ``c`` is the power scale: a channel that scales force by ``k_f`` (slave to
master) and motion by ``mu`` (master to slave) turns a slave joule into ``k_f / mu``
master joules (``c_m = k_f / mu``, ``c_s = mu / k_f``); without it, force scaling would
look like an active (or a lossy) channel. Since ``E_obs,m + E_obs,s >= 0`` is the two-port's
passivity (its initial energy zero), keeping each side's observer non-negative at every
step keeps the channel passive whatever the delay, jitter or loss.

The passivity controllers keep ``E_obs >= 0`` by dissipating at most the deficit the
step would open; every step ends on an exact cut, so the guarantee does not depend on the
smoother laws before it:

- :class:`ImpedancePassivityController` (master): the feedback ``F`` is first scaled by
  ``s = min(1, E_obs / reserve_j)`` (a smooth, gradient-like law: the force fades as the
  port's own credit runs low instead of being cut at zero credit, which chattered), then
  a harvesting damper ``-b v`` (``b <= max_damping``, what the device renders) is added
  while this side's credit is below ``reserve_j`` or the far side's known surplus is
  below ``remote_reserve_j``: the hand's work against it is kept here (up to the
  reserve) or sent on with ``E_in``, so the delayed channel has energy to spend before the
  force arrives (the two-layer, tank-and-harvest idea of Franken et al.). Last,
  ``F' = F - alpha v`` with ``alpha = (F . v dt - E_obs) / (|v|^2 dt)`` when positive;
  ``alpha`` renders as a damper up to ``max_damping``; beyond, it is taken off the
  force's component along ``v``, never reversing it; the damper is held within
  ``force_limit`` (the device's peak), so ``|F'| <= max(|F|, force_limit)``. The harvest
  may act on a smoothed velocity (``damping_velocity``: the port's own, from quantised
  positions, spikes at each encoder tick); with ``relay_surplus`` the credit beyond
  ``reserve_j`` is last passed on to the slave, up to what its reserve lacks (energy
  reflection: sent with ``E_in``, taken off this observer);
- :class:`AdmittancePassivityController` (slave): ``v' = v - beta F`` with
  ``beta = (F . v dt - E_obs) / (|F|^2 dt)`` (m/(N s)) when positive: the commanded velocity
  loses exactly its component along the force that would push more energy into the
  environment than the master sent. The position it loses is a drift
  ``d = integral (v - v') dt`` (where the master's mapping puts the tool, minus where it
  is commanded). A motion of the mapping back toward the tool (``v . d < 0``) is first
  absorbed by the drift (the tool waits where it is until the mapping comes back to it,
  which costs no energy); what drift is left is fed back as ``v_d = drift_gain d`` (at
  most ``max_drift_speed``), itself passed through the same controller: free in free
  space, paid for from the observer's surplus in contact.

The constructors' defaults are the bare exact law (no reserve, no harvest, no absorption),
what the nodes run until they opt in; the test bed (:mod:`.delayed_teleop`) runs the full
laws with :data:`DEFAULT_RESERVE_J`, :data:`DEFAULT_REMOTE_RESERVE_J` and drift absorption.
What the master keeps is subtracted from what it sends: :attr:`energy_in_j` is the port's
``E_in`` less :attr:`energy_kept_j` (plus what it relayed, :attr:`energy_relayed_j`), and
its observer counts the kept joules and not the relayed ones (``E_obs,m = c_m E_in,s -
E_out,m + E_kept - E_relayed``), so no joule is credited twice and ``E_obs,m + E_obs,s >=
0`` still bounds the two-port's energy.

The dissipated energy of each controller is counted too (:attr:`energy_dissipated_j`).

>>> master = ImpedancePassivityController()           # the defaults: the bare exact law
>>> master.receive(0.0)                              # the slave has returned nothing yet
>>> master.step(np.array([-1.0, 0, 0]), np.array([0.1, 0, 0]), 0.001)   # hand pushes in
array([-1.,  0.,  0.])
>>> master.energy_in_j                                # 1 N x 0.1 m/s x 1 ms entered
0.0001
>>> master.step(np.array([-1.0, 0, 0]), np.array([-0.1, 0, 0]), 0.001)  # pushed back
array([0., 0., 0.])
>>> master.energy_observed_j, round(master.energy_dissipated_j, 6)
(0.0, 0.0001)
"""
from __future__ import annotations

import math

import numpy as np

from robo_teleop.core.math.validation import (
    as_finite_vector,
    as_non_negative_scalar,
    as_positive_scalar,
)

__all__ = [
    'DEFAULT_REMOTE_RESERVE_J',
    'DEFAULT_RESERVE_J',
    'TOUCH_MAX_DAMPING',
    'AdmittancePassivityController',
    'ImpedancePassivityController',
    'PortEnergy',
]

#: The damping a Touch-class device renders stably (N s/m): docs/performance.md, Targets.
TOUCH_MAX_DAMPING = 4.0
#: The master's own reserve (J, master units): the credit below which the feedback fades
#: and the harvesting damper fills it. 3 mJ is a 1.5 N force held through a 2 mm retreat;
#: the delayed sweep settles with 1.5 to 4 mJ (docs/passivity.md, "The sweep").
DEFAULT_RESERVE_J = 3e-3
#: The far side's surplus (J, master units) the master keeps harvested for it: what lets
#: the slave press into a wall before the delayed force has come back.
DEFAULT_REMOTE_RESERVE_J = 3e-3
#: Drift feedback: its rate (1/s) and top speed (m/s), slow beside the hand's own motion.
DEFAULT_DRIFT_GAIN = 2.0
DEFAULT_MAX_DRIFT_SPEED = 0.05
#: A squared speed or force below this carries no power worth correcting (under 1e-14 W
#: at the loop's forces and speeds), and dividing by it could overflow.
_NEGLIGIBLE_SQUARE = 1e-30


def _dt(dt) -> float:
    return as_positive_scalar(dt, 'dt')


class PortEnergy:
    """The energy through one port, split by the sign of its power into monotone counters.

    ``update(force, velocity, dt)``: ``force`` (3,) N the network exerts at the port,
    ``velocity`` (3,) m/s of the port, ``dt`` s. ``P = force . velocity`` > 0 leaves the
    network (:attr:`energy_out_j` grows), < 0 enters it (:attr:`energy_in_j`). Returns
    ``P`` (W).

    >>> port = PortEnergy()
    >>> port.update(np.array([2.0, 0, 0]), np.array([-0.5, 0, 0]), 0.01)
    -1.0
    >>> port.update(np.array([2.0, 0, 0]), np.array([0.25, 0, 0]), 0.01)
    0.5
    >>> port.energy_in_j, port.energy_out_j
    (0.01, 0.005)
    """

    def __init__(self) -> None:
        self.energy_in_j = 0.0
        self.energy_out_j = 0.0

    def update(self, force, velocity, dt: float) -> float:
        force = as_finite_vector(force, 'force', 3)
        velocity = as_finite_vector(velocity, 'velocity', 3)
        dt = _dt(dt)
        power = float(force @ velocity)
        self._add(power, dt)
        return power

    def _add(self, power: float, dt: float) -> None:
        if power > 0.0:
            self.energy_out_j += power * dt
        else:
            self.energy_in_j -= power * dt


class _PortController:
    """What both sides share: the local counters, the far side's E_in, the bookkeeping."""

    def __init__(self, power_scale: float, enabled: bool, wait_for_remote: bool) -> None:
        self.power_scale = as_positive_scalar(power_scale, 'power_scale')
        for name, flag in (('enabled', enabled), ('wait_for_remote', wait_for_remote)):
            if not isinstance(flag, bool):
                raise ValueError(f'{name} must be a bool, got {flag!r}')
        self.enabled = enabled
        self.port = PortEnergy()
        self.remote_energy_in_j = 0.0
        self.remote_energy_out_j: float | None = None
        self.energy_dissipated_j = 0.0
        # A far side that never sends (no passivity there) must not starve this one.
        self.remote_heard = not wait_for_remote

    @property
    def controlling(self) -> bool:
        """Whether :meth:`step` controls: ``enabled``, and (with ``wait_for_remote``) the far
        side's energy has come at least once; otherwise the port is observed only."""
        return self.enabled and self.remote_heard

    def receive(self, remote_energy_in_j: float, remote_energy_out_j: float | None = None
                ) -> None:
        """The far side's ``E_in`` (J, in its units) from its newest packet, and optionally
        its ``E_out`` (J): with it the master knows the slave's surplus and harvests for it.
        A value below the one held (an older packet overtaking, a restarted peer) is
        ignored: the counters only grow, and keeping the larger one is what that packet
        implied."""
        e = as_non_negative_scalar(remote_energy_in_j, 'remote_energy_in_j')
        out = (None if remote_energy_out_j is None
               else as_non_negative_scalar(remote_energy_out_j, 'remote_energy_out_j'))
        self.remote_heard = True
        # A restarted peer counts from zero again: its joules are credited once it passes
        # the held value, so none is credited twice.
        if e > self.remote_energy_in_j:
            self.remote_energy_in_j = e
        if out is not None and (self.remote_energy_out_j is None
                                or out > self.remote_energy_out_j):
            self.remote_energy_out_j = out

    @property
    def energy_kept_j(self) -> float:
        """J of this port's ``E_in`` kept for its own use, not sent (0 but at the master)."""
        return 0.0

    @property
    def energy_relayed_j(self) -> float:
        """J of this side's credit passed on to the far side (0 but at the master)."""
        return 0.0

    @property
    def energy_in_j(self) -> float:
        """J this port has put into the channel for the far side: the port's ``E_in`` less
        what it kept, plus the credit it relayed. Send it with every packet."""
        return self.port.energy_in_j - self.energy_kept_j + self.energy_relayed_j

    @property
    def energy_out_j(self) -> float:
        """J that left the network at this port."""
        return self.port.energy_out_j

    @property
    def energy_observed_j(self) -> float:
        """``E_obs = c E_in,remote - E_out + E_kept - E_relayed`` (J): >= 0 while the
        controller is enabled."""
        return (self.power_scale * self.remote_energy_in_j - self.port.energy_out_j
                + self.energy_kept_j - self.energy_relayed_j)

    def _surplus(self) -> float:
        return max(self.energy_observed_j, 0.0)


class ImpedancePassivityController(_PortController):
    """The master side's passivity controller: a fading force, a harvesting damper and an
    exact cut.

    ``step(force, velocity, dt, damping_velocity=None)``: ``force`` (3,) N the channel asks
    the device to render (feedback, already saturated to the device's peak), ``velocity``
    (3,) m/s of the handle (the port's: its motion over the step), ``dt`` s -> the force to
    render (3,) N. Observes the port with that force and velocity. ``damping_velocity``
    (3,) m/s, if given, is what the harvesting damper acts on (the driver's low-passed
    velocity: the port's, from quantised positions, spikes at each encoder tick); only
    the hand's work against it is kept, and the exact cut still acts on ``velocity``.

    - ``reserve_j`` (J): below this credit the force is scaled by ``E_obs / reserve_j``
      (:attr:`force_scale`), and the harvesting damper fills the credit back up to it
      from the hand's work (:attr:`energy_kept_j`, never from the feedback's work: the
      slave needs that). 0 (the default, the bare law the nodes run): neither.
    - ``remote_reserve_j`` (J, this side's units): while the far side's surplus as known
      here (what was sent less ``E_out`` of the far side over ``power_scale``; needs the
      far side's ``E_out`` in :meth:`receive`) is below it, the damper harvests for it
      too and sends the joules on. 0 (the default): never.
    - ``max_damping`` N s/m bounds the harvesting damper (:attr:`harvest_damping`) and,
      with it, the damping (:attr:`damping`, the last step's, harvest included); a
      deficit beyond it is cut off the force along the velocity (:attr:`force_cut`, N,
      the last step's), never reversing it.
    - ``force_limit`` N (the device's peak; inf: none): the harvesting damper is reduced
      so that the rendered force stays within it (or within ``|force|`` if that is more),
      so ``|F'| <= max(|force|, force_limit)``.

    ``power_scale`` turns the slave's joules into the master's (``k_f / mu``); ``enabled``
    False observes only (the force passes), and so does ``wait_for_remote`` until the
    slave's first :meth:`receive`.

    >>> pc = ImpedancePassivityController(max_damping=4.0)          # the bare exact law
    >>> pc.receive(0.0005)
    >>> pc.step([-2.0, 0, 0], [-0.5, 0, 0], 0.001)    # 1 mJ wanted, 0.5 mJ there
    array([-1.,  0.,  0.])
    >>> pc.damping, pc.force_cut, pc.energy_observed_j
    (2.0, 0.0, 0.0)
    >>> pc = ImpedancePassivityController(reserve_j=0.001)
    >>> pc.receive(0.0005)                            # half the reserve: half the force
    >>> pc.step([-2.0, 0, 0], [0.0, 0, 0], 0.001), pc.force_scale
    (array([-1.,  0.,  0.]), 0.5)
    >>> pc.step([0.0, 0, 0], [0.1, 0, 0], 0.001)      # free motion refills the reserve
    array([-0.4,  0. ,  0. ])
    >>> round(pc.energy_kept_j, 9), pc.energy_in_j    # 4 N s/m x (0.1 m/s)^2 x 1 ms, kept
    (4e-05, 0.0)
    """

    def __init__(self, *, max_damping: float = TOUCH_MAX_DAMPING, power_scale: float = 1.0,
                 enabled: bool = True, wait_for_remote: bool = False,
                 reserve_j: float = 0.0, remote_reserve_j: float = 0.0,
                 force_limit: float = math.inf, relay_surplus: bool = False) -> None:
        max_damping = as_non_negative_scalar(max_damping, 'max_damping')
        # inf is the documented "no limit"; anything else is a force, finite and > 0.
        if not (isinstance(force_limit, float) and force_limit == math.inf):
            force_limit = as_positive_scalar(force_limit, 'force_limit')
        self.force_limit = float(force_limit)
        reserve_j = as_non_negative_scalar(reserve_j, 'reserve_j')
        remote_reserve_j = as_non_negative_scalar(remote_reserve_j, 'remote_reserve_j')
        if not isinstance(relay_surplus, bool):
            raise ValueError(f'relay_surplus must be a bool, got {relay_surplus!r}')
        super().__init__(power_scale, enabled, wait_for_remote)
        self.max_damping = max_damping
        self.reserve_j = reserve_j
        self.remote_reserve_j = remote_reserve_j
        self.relay_surplus = relay_surplus
        self._relayed = 0.0
        self.damping = 0.0
        self.force_cut = 0.0
        self.force_scale = 1.0
        self.harvest_damping = 0.0
        self._kept = 0.0

    @property
    def energy_kept_j(self) -> float:
        """J of the hand's work against the harvesting damper kept in the reserve."""
        return self._kept

    @property
    def energy_relayed_j(self) -> float:
        """J of this side's credit beyond its reserve passed on to the far side's reserve
        (``relay_surplus``): sent with :attr:`energy_in_j`, taken off the observer."""
        return self._relayed

    def _remote_surplus(self) -> float | None:
        """The far side's surplus as known here (J, this side's units; None without its
        ``E_out``): all that was sent less what left there, an overestimate while the
        newest joules are on their way."""
        if self.remote_energy_out_j is None:
            return None
        return self.energy_in_j - self.power_scale * self.remote_energy_out_j

    def _relay(self) -> None:
        """Pass the credit beyond this side's reserve on to the far side, up to what its
        reserve lacks (energy reflection: the joules the far side put in and this side did
        not spend go back to where the delayed channel needs them, at no drag on the hand).
        """
        remote = self._remote_surplus()
        if remote is None or self.remote_reserve_j <= 0.0:
            return
        amount = min(self.remote_reserve_j - remote, self.energy_observed_j - self.reserve_j)
        if amount > 0.0:
            self._relayed += amount

    def _harvest(self, surplus: float) -> float:
        """The harvesting damper (N s/m): full below half of a reserve, none when full."""
        shortfall = 0.0
        if self.reserve_j > 0.0:
            shortfall = (self.reserve_j - surplus) / self.reserve_j
        remote = self._remote_surplus()
        if self.remote_reserve_j > 0.0 and remote is not None:
            shortfall = max(shortfall, (self.remote_reserve_j - remote) / self.remote_reserve_j)
        # From full at half a reserve to none at a full one: no switching at the brim.
        return self.max_damping * min(max(2.0 * shortfall, 0.0), 1.0)

    def _within_limit(self, force: np.ndarray, velocity: np.ndarray, speed_sq: float,
                      b: float) -> float:
        """The largest damper up to ``b`` that keeps ``|force - b v|`` within the limit."""
        if math.isinf(self.force_limit):
            return b
        limit_sq = self.force_limit ** 2
        along = float(force @ velocity)
        slack = limit_sq - float(force @ force)
        if slack <= 0.0:
            return 0.0          # at the limit already: the damper would push it beyond
        # |f - b v|^2 = limit^2 at the positive root of b^2 |v|^2 - 2 b (f.v) - slack.
        root = (along + math.sqrt(along * along + speed_sq * slack)) / speed_sq
        return min(b, root)

    def step(self, force, velocity, dt: float, damping_velocity=None) -> np.ndarray:
        force = as_finite_vector(force, 'force', 3)
        velocity = as_finite_vector(velocity, 'velocity', 3)
        dt = _dt(dt)
        v_damp = (velocity if damping_velocity is None
                  else as_finite_vector(damping_velocity, 'damping_velocity', 3))
        self.damping = self.force_cut = self.harvest_damping = 0.0
        self.force_scale = 1.0
        speed_sq = float(velocity @ velocity)
        if not self.controlling:
            self.port._add(float(force @ velocity), dt)
            return force
        surplus = self._surplus()
        if self.reserve_j > 0.0 and surplus < self.reserve_j:
            # The force fades with the credit, whatever the motion: a law continuous in
            # the state, where the exact cut alone switched at every reversal.
            self.force_scale = surplus / self.reserve_j
            force = force * self.force_scale
        b = self._harvest(surplus)
        damp_sq = float(v_damp @ v_damp)
        if b > 0.0 and damp_sq > _NEGLIGIBLE_SQUARE:
            # On the smoothed velocity, if given: on the port's own, differenced from two
            # quantised poses, each encoder tick of a handle held still is a velocity
            # spike, and the damper turned it into a click (80 mN per 0.02 mm tick).
            b = self._within_limit(force, v_damp, damp_sq, b)
            self.harvest_damping = b
            force = force - b * v_damp
        else:
            b = 0.0
        power = float(force @ velocity)
        excess = power * dt - surplus
        if excess > 0.0 and speed_sq > _NEGLIGIBLE_SQUARE:
            alpha = excess / (speed_sq * dt)
            room = self.max_damping - b
            # Beyond what a damper renders the device is asked for less force, never for
            # a push.
            self.force_cut = max(alpha - room, 0.0) * math.sqrt(speed_sq)
            force = force - alpha * velocity
            power = float(force @ velocity)
            self.energy_dissipated_j += excess
            b += min(alpha, room)
        self.damping = b
        self.port._add(power, dt)
        if power < 0.0 and self.harvest_damping > 0.0 and self.reserve_j > 0.0:
            # Keep of the hand's work against the harvest what the reserve lacks; the
            # work against the feedback goes on to the slave.
            harvested = min(max(self.harvest_damping * float(v_damp @ velocity), 0.0),
                            -power) * dt
            room = self.reserve_j - self._surplus()
            self._kept += min(harvested, max(room, 0.0))
        if self.relay_surplus:
            self._relay()
        return force


class AdmittancePassivityController(_PortController):
    """The slave side's passivity controller: the commanded velocity, cut and drift-corrected.

    ``step(velocity, force, dt)``: ``velocity`` (3,) m/s the master's mapping commands
    (the change of the tool target over the step), ``force`` (3,) N the tool exerts on
    the environment (measured, at the start of the step), ``dt`` s -> the velocity to
    command (3,) m/s; integrate it into the tool target. The port is observed with that
    force and the commanded velocity (a stiff servo: the tool moves as commanded).
    :attr:`drift` (3,) m is where the mapping puts the tool minus where it was commanded;
    with ``absorb_drift`` (default False, as the nodes run it) a motion of the
    mapping back toward the tool is taken off the drift first (the tool waits, at no
    cost); ``drift_gain`` (1/s) and ``max_drift_speed`` (m/s) feed the rest back.
    ``power_scale`` turns the master's joules into the slave's (``mu / k_f``); ``enabled``
    False observes only, and so does ``wait_for_remote`` until the master's first
    :meth:`receive`.

    >>> pc = AdmittancePassivityController(drift_gain=0.0, absorb_drift=True)
    >>> pc.receive(0.001)                             # the master put 1 mJ in
    >>> pc.step([0.1, 0, 0], [20.0, 0, 0], 0.001)     # 2 mJ would go into the wall
    array([0.05, 0.  , 0.  ])
    >>> pc.drift, pc.energy_observed_j
    (array([5.e-05, 0.e+00, 0.e+00]), 0.0)
    >>> pc.step([-0.03, 0, 0], [20.0, 0, 0], 0.001)   # the mapping comes back: absorbed
    array([0., 0., 0.])
    >>> pc.drift
    array([2.e-05, 0.e+00, 0.e+00])
    """

    def __init__(self, *, drift_gain: float = DEFAULT_DRIFT_GAIN,
                 max_drift_speed: float = DEFAULT_MAX_DRIFT_SPEED, power_scale: float = 1.0,
                 enabled: bool = True, wait_for_remote: bool = False,
                 absorb_drift: bool = False) -> None:
        drift_gain = as_non_negative_scalar(drift_gain, 'drift_gain')
        max_drift_speed = as_non_negative_scalar(max_drift_speed, 'max_drift_speed')
        if not isinstance(absorb_drift, bool):
            raise ValueError(f'absorb_drift must be a bool, got {absorb_drift!r}')
        super().__init__(power_scale, enabled, wait_for_remote)
        self.drift_gain = drift_gain
        self.max_drift_speed = max_drift_speed
        self.absorb_drift = absorb_drift
        self.drift = np.zeros(3)
        self.beta = 0.0

    def step(self, velocity, force, dt: float) -> np.ndarray:
        velocity = as_finite_vector(velocity, 'velocity', 3)
        force = as_finite_vector(force, 'force', 3)
        dt = _dt(dt)
        command = velocity
        drift = self.drift
        if self.controlling and self.absorb_drift:
            size = float(math.sqrt(drift @ drift))
            if size > 0.0:
                toward = -float(velocity @ drift) / size      # m/s, closing the drift
                if toward > 0.0:
                    # The mapping moves back toward the tool: along the drift the tool
                    # waits until the mapping is there (no motion, no energy).
                    command = velocity + (min(toward, size / dt) / size) * drift
                    drift = drift + (velocity - command) * dt
        if self.controlling and self.drift_gain > 0.0:
            correction = self.drift_gain * drift
            speed = float(math.sqrt(correction @ correction))
            if speed > self.max_drift_speed:
                correction = correction * (self.max_drift_speed / speed)
            command = command + correction
        power = float(force @ command)
        self.beta = 0.0
        excess = power * dt - self._surplus()
        force_sq = float(force @ force)
        if self.controlling and excess > 0.0 and force_sq > _NEGLIGIBLE_SQUARE:
            self.beta = excess / (force_sq * dt)
            command = command - self.beta * force
            power = float(force @ command)
            self.energy_dissipated_j += excess
        self.port._add(power, dt)
        if self.controlling:
            self.drift = self.drift + (velocity - command) * dt
        return command

    def reset_drift(self) -> None:
        """Forget the drift (after the mapping is re-aligned: a clutch, a mode change)."""
        self.drift = np.zeros(3)
