"""Haptic rendering of virtual fixtures on the master: a god-object proxy and its coupling.

The god-object (Zilles and Salisbury) is a point that follows the handle but never
enters a forbidden region: each cycle it moves towards the handle with
:func:`~robo_teleop.core.teleop.virtual_fixtures.slide_proxy`, stopping at the first
surface and sliding on it, so a fast handle, a thin box or a jump of centimetres in
one cycle cannot carry it through. A virtual coupling, a spring-damper from the proxy
to the handle, gives the force on the handle:

    F = max(K d - B u . (v_h - v_p), 0) u,    d = |x_p - x_h|,  u = (x_p - x_h) / d

with ``K``, ``B`` the stiffness and damping of the fixture in contact, ``v_p`` the
proxy's velocity over the cycle (zero in the cycle contact begins). Its damping acts
along the spring only, so sliding on a frictionless surface feels no drag, and the
force is clipped at zero so a surface pushes and never pulls (a withdrawing handle
would otherwise be sucked back in).
Coulomb friction uses the friction cone at the proxy: while the handle stays inside
the cone of half-angle ``atan(mu)`` below it, the proxy sticks; outside, it is dragged
to the cone's edge, so the tangential force is at most ``mu`` times the normal one.

A guide adds a spring-damper towards itself across it, free along it:
``F = K (x_g - x_h) - B v_across``. The total is saturated at the device's peak force,
keeping its direction. Stiffness and damping above the device's stable maxima
(``max_stiffness``, ``max_damping`` of config/devices/touch.yaml) are refused.

Passivity is watched at the coupling's port by :class:`CouplingEnergyObserver`
(Hannaford and Ryu): the energy the handle has put in, ``-sum F . v dt``, less what the
springs store, is what the coupling has dissipated; it never goes below zero while the
coupling is passive.

Everything is in ``master_base`` (m, s, N); map ``slave_base`` fixtures first with
:func:`~robo_teleop.core.teleop.virtual_fixtures.slave_to_master_fixtures`.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from robo_teleop.core.device.haptic_device import TouchParameters
from robo_teleop.core.math.validation import (
    as_finite_vector,
    as_non_negative_scalar,
    as_positive_scalar,
)
from robo_teleop.core.teleop.virtual_fixtures import (
    Fixture,
    nearest_free_point,
    slide_proxy,
)

__all__ = [
    'CouplingEnergyObserver',
    'GodObjectRenderer',
    'RenderedForce',
    'saturated_spring_energy',
]


def saturated_spring_energy(stretch: float, *, stiffness: float, peak_force: float) -> float:
    """Energy (J) stored in a spring of ``stiffness`` N/m stretched ``stretch`` m whose
    force saturates at ``peak_force`` N: ``K d^2 / 2`` up to ``d = F_max / K``, then
    ``F_max d - F_max^2 / (2 K)`` (the work the saturated force takes to stretch it).

    >>> saturated_spring_energy(0.005, stiffness=400.0, peak_force=3.3)   # 2 N: below
    0.005
    >>> round(saturated_spring_energy(0.02, stiffness=400.0, peak_force=3.3), 6)
    0.052388
    """
    d = as_non_negative_scalar(stretch, 'stretch')
    k = as_positive_scalar(stiffness, 'stiffness')
    f_max = as_positive_scalar(peak_force, 'peak_force')
    if k * d <= f_max:
        return 0.5 * k * d * d
    return f_max * d - f_max * f_max / (2.0 * k)


@dataclass(frozen=True, eq=False)
class RenderedForce:
    """One rendering cycle: ``force`` (3,) N on the handle (saturated), the ``proxy``
    (3,) m, ``penetration`` m (the handle's distance behind the proxy, 0 when free),
    ``normal`` (3,), the unit direction from the handle to the proxy (zeros when free),
    ``in_contact``, ``saturated`` (the force was cut to the peak), ``stored_energy`` J
    (the coupling's and guides' springs), and ``touching``, the names of the forbidden
    fixtures in contact."""

    force: np.ndarray
    proxy: np.ndarray
    penetration: float
    normal: np.ndarray
    in_contact: bool
    saturated: bool
    stored_energy: float
    touching: tuple[str, ...] = ()


class GodObjectRenderer:
    """God-object rendering of forbidden regions, and guide springs, in ``master_base``.

    ``fixtures`` must all be in ``master_base``, with ``stiffness <= max_stiffness`` N/m
    and ``damping <= max_damping`` N s/m; forces are saturated at ``peak_force`` N.
    Call :meth:`step` once per device cycle.

    >>> from robo_teleop.core.teleop.virtual_fixtures import PlaneShape
    >>> wall = Fixture(shape=PlaneShape(point=[0.2, 0, 0], normal=[-1, 0, 0]),
    ...                kind='forbidden', frame='master_base', stiffness=400.0, damping=4.0)
    >>> r = GodObjectRenderer([wall], peak_force=3.3, max_stiffness=400.0, max_damping=4.0)
    >>> r.step([0.19, 0.0, 0.13], np.zeros(3), dt=0.001).in_contact      # free space
    False
    >>> out = r.step([0.205, 0.0, 0.13], np.zeros(3), dt=0.001)          # 5 mm behind it
    >>> out.force.round(6) + 0.0, out.proxy, round(out.penetration, 6)
    (array([-2.,  0.,  0.]), array([0.2 , 0.  , 0.13]), 0.005)
    >>> r.step([0.25, 0.0, 0.13], np.zeros(3), dt=0.001).force.round(6) + 0.0   # saturated
    array([-3.3,  0. ,  0. ])
    """

    def __init__(self, fixtures: Sequence[Fixture], *, peak_force: float,
                 max_stiffness: float, max_damping: float) -> None:
        self.peak_force = as_positive_scalar(peak_force, 'peak_force')
        self.max_stiffness = as_positive_scalar(max_stiffness, 'max_stiffness')
        self.max_damping = as_non_negative_scalar(max_damping, 'max_damping')
        self._proxy: np.ndarray | None = None
        self._touched: tuple[int, ...] = ()
        self._surface_normal: np.ndarray | None = None
        self.set_fixtures(fixtures)

    @classmethod
    def from_device(cls, fixtures: Sequence[Fixture], params: TouchParameters
                    ) -> GodObjectRenderer:
        """A renderer with the device table's peak force and stable maxima."""
        return cls(fixtures, peak_force=params.peak_force, max_stiffness=params.max_stiffness,
                   max_damping=params.max_damping)

    @property
    def proxy(self) -> np.ndarray | None:
        """The proxy (3,) m, or None before the first :meth:`step` or after :meth:`reset`."""
        return None if self._proxy is None else self._proxy.copy()

    @property
    def fixtures(self) -> tuple[Fixture, ...]:
        """The fixtures rendered, forbidden regions first."""
        return (*self._forbidden, *self._guides)

    def set_fixtures(self, fixtures: Sequence[Fixture]) -> None:
        """Render ``fixtures`` from the next step (after a clutch release moved the mapped
        slave fixtures, say), keeping the proxy; all are checked before any is taken."""
        fixtures = tuple(fixtures)
        for i, f in enumerate(fixtures):
            if not isinstance(f, Fixture):
                raise ValueError(f'fixtures[{i}] must be a Fixture, got {type(f).__name__}')
            label = f'fixtures[{i}] ({f.name or f.shape.shape_name})'
            if f.frame != 'master_base':
                raise ValueError(f'{label} is in {f.frame}: the renderer works in '
                                 f'master_base (map it with slave_to_master_fixtures)')
            if f.stiffness > self.max_stiffness:
                raise ValueError(f'{label}: stiffness {f.stiffness:g} N/m is above the '
                                 f'device\'s stable maximum {self.max_stiffness:g} N/m')
            if f.damping > self.max_damping:
                raise ValueError(f'{label}: damping {f.damping:g} N s/m is above the '
                                 f'device\'s stable maximum {self.max_damping:g} N s/m')
        self._forbidden = tuple(f for f in fixtures if f.kind == 'forbidden')
        self._guides = tuple(f for f in fixtures if f.kind == 'guide')
        self._regions = tuple(f.shape for f in self._forbidden)
        self._touched, self._surface_normal = (), None
        if self._proxy is not None:
            self._proxy = nearest_free_point(self._proxy, self._regions)

    def reset(self, handle_position=None) -> None:
        """Forget the proxy (and any contact); with ``handle_position`` (3,) m, put the
        proxy there, moved out of any region the handle is in."""
        proxy = None
        if handle_position is not None:
            proxy = nearest_free_point(as_finite_vector(handle_position, 'handle_position', 3),
                                       self._regions)
        self._proxy, self._touched, self._surface_normal = proxy, (), None

    def _friction_goal(self, proxy: np.ndarray, handle: np.ndarray):
        """Where the proxy heads with Coulomb friction: None to stick, else the handle
        shifted back along the surface to the friction cone's edge."""
        mu = max((self._forbidden[i].friction for i in self._touched), default=0.0)
        n = self._surface_normal
        if mu == 0.0 or n is None:
            return handle
        gap = handle - proxy
        depth = -float(n @ gap)
        if depth <= 0.0:
            return handle                          # the handle has left the surface
        tangential = gap + depth * n
        slip = float(np.linalg.norm(tangential))
        reach = mu * depth                         # the cone's radius at the handle's depth
        if slip <= reach:
            return None
        return handle - tangential * (reach / slip)

    def step(self, handle_position, handle_velocity, *, dt: float) -> RenderedForce:
        """Move the proxy with the handle at ``handle_position`` (3,) m, moving at
        ``handle_velocity`` (3,) m/s, ``dt`` s (> 0) after the last step, and give the
        force to command. Bad input raises ValueError and changes nothing."""
        h = as_finite_vector(handle_position, 'handle_position', 3)
        v = as_finite_vector(handle_velocity, 'handle_velocity', 3)
        dt = as_positive_scalar(dt, 'dt')
        previous = (nearest_free_point(h, self._regions) if self._proxy is None
                    else self._proxy)
        goal = self._friction_goal(previous, h)
        if goal is None:
            proxy, touched, surface_normal = previous, self._touched, self._surface_normal
        else:
            motion = slide_proxy(previous, goal, self._regions)
            proxy = motion.position
            touched = tuple(dict.fromkeys(motion.touched))
            surface_normal = motion.normals[0] if motion.normals else None
        spring = proxy - h
        d = float(np.linalg.norm(spring))
        in_contact = bool(touched) and d > 0.0
        force = np.zeros(3)
        stored = 0.0
        normal = np.zeros(3)
        if in_contact:
            k = max(self._forbidden[i].stiffness for i in touched)
            b = max(self._forbidden[i].damping for i in touched)
            normal = spring / d
            # The proxy's velocity counts once it is on the surface: its approach through
            # free space in the cycle of first contact is no motion of the surface.
            v_proxy = (proxy - previous) / dt if self._touched else 0.0
            closing = float(normal @ (v - v_proxy))
            force = max(k * d - b * closing, 0.0) * normal
            stored = saturated_spring_energy(d, stiffness=k, peak_force=self.peak_force)
        else:
            touched, surface_normal = (), None
        for guide in self._guides:
            foot = guide.shape.closest_point(h)[0]
            across = foot - h
            force = force + guide.stiffness * across - guide.damping * guide.shape.across(v)
            stored += 0.5 * guide.stiffness * float(across @ across)
        magnitude = float(np.linalg.norm(force))
        saturated = magnitude > self.peak_force
        if saturated:
            force = force * (self.peak_force / magnitude)
        self._proxy, self._touched, self._surface_normal = proxy, touched, surface_normal
        return RenderedForce(force=force, proxy=proxy.copy(), penetration=d if in_contact else 0.0,
                             normal=normal, in_contact=in_contact, saturated=saturated,
                             stored_energy=stored,
                             touching=tuple(self._forbidden[i].name for i in touched))


class CouplingEnergyObserver:
    """Passivity observer (Hannaford and Ryu) on the virtual coupling's port.

    Each cycle, with the force ``F`` (3,) N commanded and the handle velocity ``v``
    (3,) m/s of that cycle, the energy the handle puts in grows by ``-F . v dt``;
    :attr:`dissipated_energy` is that sum less the energy the coupling's springs store
    now: what it has lost. It stays >= 0 while the coupling is passive; below zero, the
    coupling has given out energy it never took in.

    >>> obs = CouplingEnergyObserver()
    >>> for _ in range(10):                       # pushed in at 0.1 m/s against 4 N s/m
    ...     e = obs.update([-0.4, 0.0, 0.0], [0.1, 0.0, 0.0], dt=0.001, stored_energy=0.0)
    >>> round(obs.dissipated_energy, 9)           # J
    0.0004
    >>> obs.update([1.0, 0.0, 0.0], [1.0, 0.0, 0.0], dt=0.001, stored_energy=0.0) < 0.0
    True
    """

    def __init__(self) -> None:
        self.absorbed_energy = 0.0       # J, -sum F . v dt
        self.dissipated_energy = 0.0     # J, absorbed less stored

    def update(self, force, handle_velocity, *, dt: float, stored_energy: float) -> float:
        """Add one cycle of ``dt`` s; ``stored_energy`` J the springs hold after it
        (:attr:`RenderedForce.stored_energy`). Returns :attr:`dissipated_energy`."""
        f = as_finite_vector(force, 'force', 3)
        v = as_finite_vector(handle_velocity, 'handle_velocity', 3)
        dt = as_positive_scalar(dt, 'dt')
        stored = as_non_negative_scalar(stored_energy, 'stored_energy')
        self.absorbed_energy -= float(f @ v) * dt
        self.dissipated_energy = self.absorbed_energy - stored
        return self.dissipated_energy

    def reset(self) -> None:
        """Start over (a new contact session)."""
        self.absorbed_energy = self.dissipated_energy = 0.0

