"""Position scaling with clutching: the notes' teleoperation mapping.

    x_s,des = mu (x_m - x_clutch) = mu x_m - x_offset,    x_m,des = (x_s + x_offset) / mu

The offset starts at zero (or at whatever aligns the slave with the master at
engagement) and accumulates over clutch presses: while the clutch is held the
slave target stays put; on release the offset is re-chosen so that the
target continues from where it stopped, so re-engaging causes no jump.
Rotation is not scaled and not clutched (the notes): the slave turns about
slave_base axes exactly as the handle turns about master_base axes,
R_s,des = R_m R_align with R_align = R_m,0^T R_s,0 fixed at engagement.
"""
from __future__ import annotations

import numpy as np

from robo_teleop.core.math.validation import as_finite_array, as_finite_scalar, check_rotation

__all__ = ['ClutchedScaling']


class ClutchedScaling:
    """Master position -> slave position target, with scale ``mu`` and a clutch.

    >>> m = ClutchedScaling(mu=2.0)
    >>> m.engage(master=np.zeros(3), slave=np.array([0.5, 0.0, 0.3]))
    >>> m.slave_target(np.array([0.01, 0.0, 0.0]))
    array([0.52, 0.  , 0.3 ])
    >>> m.press_clutch(np.array([0.01, 0.0, 0.0]))
    >>> m.slave_target(np.array([-0.05, 0.0, 0.0]))      # clutched: the slave holds
    array([0.52, 0.  , 0.3 ])
    >>> m.release_clutch(np.array([-0.05, 0.0, 0.0]))
    >>> m.slave_target(np.array([-0.04, 0.0, 0.0]))      # continues from 0.52, no jump
    array([0.54, 0.  , 0.3 ])
    """

    def __init__(self, mu: float, *, alignment=None) -> None:
        self.mu = self._check_mu(mu)
        self.alignment = np.eye(3) if alignment is None else check_rotation(alignment,
                                                                             'alignment')
        self.offset = np.zeros(3)      # x_offset (m, slave frame)
        self.clutched = False
        self._held = np.zeros(3)       # the slave target while clutched

    @staticmethod
    def _check_mu(mu: float) -> float:
        mu = as_finite_scalar(mu, 'mu')
        if mu <= 0:
            raise ValueError(f'mu must be > 0, got {mu}')
        return mu

    def engage(self, master, slave, *, master_rotation=None, slave_rotation=None) -> None:
        """Align: the current master pose maps onto the slave's (at start, after a mode change).

        Position: the offset is chosen so ``master`` maps onto ``slave`` (m).
        Orientation, when both rotations are given: R_align = R_m^T R_s.
        """
        master = as_finite_array(master, 'master', (3,))
        slave = as_finite_array(slave, 'slave', (3,))
        self.offset = self.mu * master - slave
        if master_rotation is not None and slave_rotation is not None:
            self.alignment = (check_rotation(master_rotation, 'master_rotation').T
                              @ check_rotation(slave_rotation, 'slave_rotation'))
        self.clutched = False

    def set_mu(self, mu: float, master) -> None:
        """Change the scale without moving the slave target (the offset absorbs it)."""
        target = self.slave_target(master)
        self.mu = self._check_mu(mu)
        self.offset = self.mu * as_finite_array(master, 'master', (3,)) - target

    def press_clutch(self, master) -> None:
        if not self.clutched:
            self._held = self.slave_target(master)
            self.clutched = True

    def release_clutch(self, master) -> None:
        if self.clutched:
            # x_offset accumulates the master motion made while clutched.
            self.offset = self.mu * as_finite_array(master, 'master', (3,)) - self._held
            self.clutched = False

    def slave_target(self, master) -> np.ndarray:
        """x_s,des (3,) m for the master position ``master`` (3,) m."""
        if self.clutched:
            return self._held.copy()
        return self.mu * np.asarray(master, dtype=float) - self.offset

    def master_target(self, slave) -> np.ndarray:
        """x_m,des = (x_s + x_offset) / mu: where the master should be for slave ``slave``."""
        return (np.asarray(slave, dtype=float) + self.offset) / self.mu

    def slave_orientation(self, master_rotation) -> np.ndarray:
        """R_s,des = R_m R_align: rotation is neither scaled nor clutched."""
        return np.asarray(master_rotation, dtype=float) @ self.alignment
