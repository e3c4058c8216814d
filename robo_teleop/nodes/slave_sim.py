"""The slave arm: PyBullet physics, joint servos, F/T sensor, scene."""
from __future__ import annotations

from robo_teleop.ros.base_node import TeleopNode
from robo_teleop.ros.params import Param
from robo_teleop.ros.runner import run_node

NODE_NAME = 'slave_sim'


class SlaveSim(TeleopNode):
    """The slave arm: PyBullet physics, joint servos, F/T sensor, scene."""

    PARAMETERS = (
        Param('rate_hz', 1000.0, 'physics and publishing rate', 'Hz', range=(10.0, 5000.0)),
        Param('robot', 'robots/puma560.yaml', 'robot DH table, relative to config/'),
        Param('scene', 'scenes/default.yaml', 'scene file, relative to config/'),
        Param('gravity_compensation', True, 'add PyBullet inverse-dynamics gravity torques'),
        Param('command_timeout_s', 0.1, 'hold position after this long without a command', 's',
              range=(0.001, 10.0)),
        Param('gui', False, 'open the PyBullet GUI (needs a display)'),
    )

    def __init__(self, **node_kwargs) -> None:
        super().__init__(NODE_NAME, **node_kwargs)


def main(args=None) -> int:
    return run_node(SlaveSim, NODE_NAME, args)


if __name__ == '__main__':
    raise SystemExit(main())
