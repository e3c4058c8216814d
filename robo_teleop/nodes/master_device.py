"""The haptic master device driver: handle pose and twist out, force feedback in."""
from __future__ import annotations

from robo_teleop.ros.base_node import TeleopNode
from robo_teleop.ros.params import Param
from robo_teleop.ros.runner import run_node

NODE_NAME = 'master_device'


class MasterDevice(TeleopNode):
    """The haptic master device driver: handle pose and twist out, force feedback in."""

    PARAMETERS = (
        Param('rate_hz', 1000.0, 'device loop rate', 'Hz', range=(10.0, 2000.0)),
        Param('operator', 'scripted', 'operator input source',
              choices=('scripted', 'replay', 'keyboard', 'joy')),
        Param('session', 'sessions/default.yaml', 'scripted session file, relative to config/'),
        Param('force_timeout_s', 0.1, 'zero the force after this long without a command', 's',
              range=(0.001, 10.0)),
    )

    def __init__(self, **node_kwargs) -> None:
        super().__init__(NODE_NAME, **node_kwargs)


def main(args=None) -> int:
    return run_node(MasterDevice, NODE_NAME, args)


if __name__ == '__main__':
    raise SystemExit(main())
