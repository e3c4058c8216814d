"""The 1 kHz teleoperation loop: scaling, clutch, rate control, bilateral PD, safety."""
from __future__ import annotations

from robo_teleop.ros.base_node import TeleopNode
from robo_teleop.ros.params import Param
from robo_teleop.ros.runner import run_node

NODE_NAME = 'bilateral_controller'


class BilateralController(TeleopNode):
    """The 1 kHz teleoperation loop: scaling, clutch, rate control, bilateral PD, safety."""

    PARAMETERS = (
        Param('rate_hz', 1000.0, 'control loop rate', 'Hz', range=(10.0, 2000.0)),
        Param('mode', 'position', 'operating mode',
              choices=('position', 'rate', 'trajectory', 'hold')),
        Param('scale', 2.0, 'position scaling mu: slave motion per master motion', '',
              range=(0.01, 100.0)),
        Param('master_timeout_s', 0.05, 'hold the slave after this long without master input',
              's', range=(0.001, 10.0)),
    )

    def __init__(self, **node_kwargs) -> None:
        super().__init__(NODE_NAME, **node_kwargs)


def main(args=None) -> int:
    return run_node(BilateralController, NODE_NAME, args)


if __name__ == '__main__':
    raise SystemExit(main())
