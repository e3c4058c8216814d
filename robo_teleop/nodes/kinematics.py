"""FK of the slave (ee pose, manipulability, singularities) and IK on request."""
from __future__ import annotations

from robo_teleop.ros.base_node import TeleopNode
from robo_teleop.ros.params import Param
from robo_teleop.ros.runner import run_node

NODE_NAME = 'kinematics'


class Kinematics(TeleopNode):
    """FK of the slave (ee pose, manipulability, singularities) and IK on request."""

    PARAMETERS = (
        Param('robot', 'robots/puma560.yaml', 'robot DH table, relative to config/'),
        Param('ik_branch', 'closest', 'which IK solution to return',
              choices=('closest', 'all')),
        Param('marker_rate_hz', 30.0, 'link-frame marker rate', 'Hz', range=(0.0, 100.0)),
    )

    def __init__(self, **node_kwargs) -> None:
        super().__init__(NODE_NAME, **node_kwargs)


def main(args=None) -> int:
    return run_node(Kinematics, NODE_NAME, args)


if __name__ == '__main__':
    raise SystemExit(main())
